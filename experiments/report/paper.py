"""The paper's numbers and the one home of the names every table and plot uses.

What is here: the paper's own results (:data:`PAPER_NUMBERS`, Tables II-VI of Jung et al.), the
conventions the tables share with the paper (significance level, training size, reference
variant), and the task and variant orders, labels and colours that :mod:`experiments.report`,
:mod:`experiments.plots` and :mod:`experiments.sweep` all read from here. Plain data, no numpy.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

SIGNIFICANCE_LEVEL = 0.05
TRAINING_SIZE = "0%"
REFERENCE_VARIANT = "pghrl"

VARIANT_ORDER = (
    "pghrl",
    "linear",
    "task_only",
    "pghrl_soft",
    "pghrl_pbrs",
    "pghrl_squeeze",
    "pghrl_off_table",
    "pghrl_staged",
)
VARIANT_LABELS = {
    "pghrl": "PG-H-RL",
    "linear": "Linear Summed",
    "task_only": "Task Only",
    "pghrl_soft": "PG-H-RL soft",
    "pghrl_pbrs": "PG-H-RL shaped (PBRS)",
    "pghrl_squeeze": "PG-H-RL squeeze-gated",
    "pghrl_off_table": "PG-H-RL squeeze-gated, off the table",
    "pghrl_staged": "PG-H-RL staged (off the table, approach kept)",
}
VARIANT_COLORS = {
    "pghrl": "#1f5fbf",
    "linear": "#e07b00",
    "task_only": "#2a9d3a",
    "pghrl_soft": "#8e44ad",
    "pghrl_pbrs": "#c0392b",
    "pghrl_squeeze": "#d35400",
    "pghrl_off_table": "#6d4c41",
    "pghrl_staged": "#008b8b",
}
#: Colours of variants not in :data:`VARIANT_COLORS`, by their index in a plot.
EXTRA_COLORS = ("#c0392b", "#7f8c8d", "#b8860b", "#17becf")

TASK_ORDER = ("lift", "relocate", "align")
TASK_LABELS = {
    "lift": "Basic grasping (lift)",
    "relocate": "Relocation",
    "align": "Alignment",
}
#: (name, unit) of each task's error, in table rows and axis labels.
TASK_ERROR_LABELS = {
    "lift": ("height error", "m"),
    "relocate": ("position error", "m"),
    "align": ("yaw error", "deg"),
}


def variant_label(variant: str) -> str:
    """The variant's name in tables and plots (its key when it has no label)."""
    return VARIANT_LABELS.get(variant, variant)


def variant_color(variant: str, index: int = 0) -> str:
    """The variant's colour; one of :data:`EXTRA_COLORS` by ``index`` when it has none."""
    return VARIANT_COLORS.get(variant, EXTRA_COLORS[index % len(EXTRA_COLORS)])


def ordered(names: Iterable[str], preferred: Sequence[str] = VARIANT_ORDER) -> list[str]:
    """The distinct ``names`` in ``preferred``'s order, then the others sorted."""
    names = set(names)
    return [n for n in preferred if n in names] + sorted(n for n in names if n not in preferred)


# The paper's numbers (MuJoCo HAPTIX, TD3, one MICO), copied from its Tables II-VI. Success rates
# in percent; None where the paper has no entry.
PAPER_NUMBERS: dict[str, Any] = {
    "source": "Jung et al., Physics-Guided Hierarchical Reward Mechanism for Learning-Based Robotic "
    "Grasping (MuJoCo HAPTIX, TD3, Kinova MICO); Tables II-VI",
    "lift": {
        # Table II: success over multiple training runs [%]
        "success_by_size": {
            "-5%": {"pghrl": 45, "linear": 25, "task_only": 27},
            "0%": {"pghrl": 63, "linear": 20, "task_only": 30},
            "+5%": {"pghrl": 54, "linear": 28, "task_only": 28},
        },
        # Table III: averages over the evaluation trials (training size). The paper's "Error of
        # Height" is our lift task_error.
        "metrics": {
            "task_error": {"pghrl": 0.0726, "linear": 0.0449, "task_only": 0.0414},
            "dist_obj_hand": {"pghrl": 0.0913, "linear": 0.1253, "task_only": 0.1846},
            "q_vew": {"pghrl": 27.8171, "linear": 9.7428, "task_only": 10.3109},
        },
        # Table IV: one-way ANOVA p, PG-H-RL vs each baseline
        "anova_p": {
            "task_error": {"linear": 4.3311e-29, "task_only": 1.561e-20},
            "dist_obj_hand": {"linear": 2.8393e-06, "task_only": 3.2394e-48},
            "q_vew": {"linear": 8.2321e-43, "task_only": 1.8412e-35},
        },
        # Table V: N-1 chi-square p on success, PG-H-RL vs each baseline
        "chi_square_p": {
            "-5%": {"linear": 0.0031, "task_only": 0.0082},
            "0%": {"linear": 7.4848e-10, "task_only": 3.05771e-13},
            "+5%": {"linear": 0.0018, "task_only": 0.0018},
        },
        # Table VI: best run. For lift the paper's column is "Object height" [m] (it is not clear
        # whether that is the height or its error); error_* holds it.
        "best_run": {
            "pghrl": {
                "success": 91,
                "error_mean": 0.0911,
                "error_std": 0.0257,
                "q_vew_mean": 29.3330,
                "q_vew_std": 9.3449,
            },
            "linear": {
                "success": 76,
                "error_mean": 0.0987,
                "error_std": 0.0421,
                "q_vew_mean": 25.5575,
                "q_vew_std": 10.9779,
            },
            "task_only": {
                "success": 57,
                "error_mean": 0.0570,
                "error_std": 0.0250,
                "q_vew_mean": 18.9022,
                "q_vew_std": 14.9108,
            },
        },
    },
    "relocate": {
        "best_run": {
            "pghrl": {
                "success": 44,
                "error_mean": 0.1324,
                "error_std": 0.0916,
                "q_vew_mean": 27.5305,
                "q_vew_std": 10.6220,
            },
            "linear": {
                "success": 27,
                "error_mean": 0.1551,
                "error_std": 0.0826,
                "q_vew_mean": 15.6718,
                "q_vew_std": 11.6193,
            },
            "task_only": {
                "success": 29,
                "error_mean": 0.1691,
                "error_std": 0.1081,
                "q_vew_mean": 15.3582,
                "q_vew_std": 13.3574,
            },
        },
    },
    "align": {
        # The paper trained no Linear Summed policy for alignment.
        "best_run": {
            "pghrl": {
                "success": 45,
                "error_mean": 25.0995,
                "error_std": 24.2733,
                "q_vew_mean": 11.8740,
                "q_vew_std": 2.6859,
            },
            "linear": None,
            "task_only": {
                "success": 15,
                "error_mean": 74.1100,
                "error_std": 47.7846,
                "q_vew_mean": 4.8435,
                "q_vew_std": 4.0635,
            },
        },
    },
}
