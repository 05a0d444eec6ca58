"""Tables of the reward-variant sweep, shaped like the paper's Tables II-VI, as ``summary.md`` + ``summary.json``.

Every number in the outcome sentence at the top of ``summary.md`` is computed from the cells passed
in; nothing about who won is written down in advance. The paper's own numbers
(:data:`PAPER_NUMBERS`, from the paper's Tables II-VI) stand beside ours for comparison only.
No jax, no ``pghrl_jax`` imports: the sweep hands over plain Python / numpy data.

Data model (what :func:`write_summary` / :func:`build_summary` take)
---------------------------------------------------------------------
``cells``: a list of dicts, one per trained (task, variant, seed)::

    {
      "task":    "lift" | "relocate" | "align",
      "variant": "pghrl" | "linear" | "task_only" | "pghrl_soft" | <any other name>,
      "seed":    int,
      "eval": {                         # per cube-side label, e.g. "-15%", "-5%", "0%", "+5%", "+15%"
          "0%": {                       # 1-D float arrays, one value per evaluation episode
              "success":        (n_episodes,) 0/1  paper definition of success
              "success_strict": (n_episodes,) 0/1  strict success (tasks.md)
              "task_error":     (n_episodes,) m (lift height, relocate position) or deg (align yaw)
              "height_error":   (n_episodes,) m
              "dist_obj_hand":  (n_episodes,) m, grasp point H_xyz to object centre at the end
              "q_vew":          (n_episodes,) mean Q_vew over the episode's grasping steps; NaN when
                                              the episode never grasped (dropped from Q_vew stats,
                                              and the count of grasped episodes is shown)
              "dropped":        (n_episodes,) 0/1
              "episode_return": (n_episodes,)
          },
          ...
      },
      "history": [                      # learning curve, one dict per logged point (optional)
          {"env_steps": int, "wall_s": float, "train/episode_return": float,
           "eval/success": float in [0, 1] (may be missing on some rows), ...},
          ...
      ],
      "training":    {...},             # the sweep's done.json (optional)
      "linked_from": str | None,        # a cell linked in from another run: its path relative
                                        # to the results folder, <run>/<task>/<variant>; None
                                        # when trained in this folder (optional)
    }

A mapping ``{(task, variant, seed): {"eval": ..., "history": ...}}`` is accepted too. Missing metric
keys, sizes, variants or tasks are allowed: the corresponding rows or columns are left out or shown
as "–". A cell whose ``eval`` is directly ``{metric: array}`` (no size level) is read as the training
size ``"0%"``. Relocation and alignment are normally evaluated at ``"0%"`` only.

Choices (the paper leaves them open)
------------------------------------
* Success per size (Table II): mean over seeds of the per-seed success rate, ± the std across seeds,
  with ``(seeds / episodes)``. Significance (Table V, the headline) uses the N-1 chi-square test on
  success counts pooled over seeds and episodes, as the paper did.
* Continuous metrics (Table III) at the training size ``"0%"``: mean of seed means ± std across seeds,
  ``[std over pooled episodes]``. One-way ANOVA (Table IV) on pooled episodes (the paper's test) and,
  as a conservative check that does not treat episodes of one policy as independent, on per-seed means.
* Comparisons are the paper's: the reference variant (``pghrl``, or the first variant present when it
  is absent) against each other variant.
* Best run (Table VI): per task and variant, the seed with the highest training-size success (ties:
  lower mean task error, then lower seed). Selecting and reporting on the same episodes flatters the
  best run; it is a ceiling, not an expected outcome.
* Learning efficiency: the first logged point of the success curve (deterministic evaluation, or the
  training episodes' success when the sweep ran none) at >= 50 % / 90 %, in env steps and wall
  seconds, averaged over the seeds that reached it (with the count that did).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from experiments import stats

__all__ = [
    "PAPER_NUMBERS",
    "VARIANT_ORDER",
    "VARIANT_LABELS",
    "TASK_ORDER",
    "TRAINING_SIZE",
    "SIGNIFICANCE_LEVEL",
    "normalize_cells",
    "group_cells",
    "size_sort_key",
    "build_summary",
    "render_markdown",
    "write_summary",
]

SIGNIFICANCE_LEVEL = 0.05
TRAINING_SIZE = "0%"
REFERENCE_VARIANT = "pghrl"
VARIANT_ORDER = ("pghrl", "linear", "task_only", "pghrl_soft", "pghrl_pbrs", "pghrl_squeeze")
VARIANT_LABELS = {
    "pghrl": "PG-H-RL",
    "linear": "Linear Summed",
    "task_only": "Task Only",
    "pghrl_soft": "PG-H-RL soft",
    "pghrl_pbrs": "PG-H-RL shaped (PBRS)",
    "pghrl_squeeze": "PG-H-RL squeeze-gated",
}
TASK_ORDER = ("lift", "relocate", "align")
TASK_LABELS = {
    "lift": "Basic grasping (lift)",
    "relocate": "Relocation",
    "align": "Alignment",
}
TASK_ERROR_LABELS = {
    "lift": ("height error", "m"),
    "relocate": ("position error", "m"),
    "align": ("yaw error", "deg"),
}
SUCCESS_THRESHOLDS = (0.5, 0.9)
EVAL_SUCCESS_KEY = "eval/success"
TRAIN_RETURN_KEY = "train/episode_return"

# The paper's numbers (MuJoCo HAPTIX, TD3, one MICO), copied from its Tables II-VI. Success rates in percent; None where the paper has no entry.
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

METRIC_KEYS = (
    "success",
    "success_strict",
    "task_error",
    "height_error",
    "dist_obj_hand",
    "q_vew",
    "dropped",
    "episode_return",
)


# --------------------------------------------------------------------------------------------------
# Cells: normalising and grouping
# --------------------------------------------------------------------------------------------------


def size_sort_key(label: str) -> tuple[int, float, str]:
    """Sort key for cube-size labels: numeric percentages ("-15%", "0%", "+5%") in order, then others."""
    text = str(label).strip()
    if text.lower() in ("original", "train", "training", "nominal"):
        return (0, 0.0, text)
    try:
        return (0, float(text.rstrip("%").replace("+", "")), text)
    except ValueError:
        return (1, 0.0, text)


def _is_training_size(label: str) -> bool:
    key = size_sort_key(label)
    return key[0] == 0 and key[1] == 0.0


def normalize_cells(
    cells: Iterable[Mapping[str, Any]] | Mapping[tuple, Mapping[str, Any]],
) -> list[dict[str, Any]]:
    """Cells as a list of ``{"task", "variant", "seed", "eval": {size: {metric: ndarray}}, "history"}``.

    Accepts the list form or a ``{(task, variant, seed): {...}}`` mapping (see the module docstring);
    per-episode values become 1-D float arrays; an ``eval`` without a size level is filed under "0%".
    """
    if isinstance(cells, Mapping):
        items = []
        for key, value in cells.items():
            task, variant, seed = key
            items.append({"task": task, "variant": variant, "seed": seed, **dict(value)})
    else:
        items = [dict(c) for c in cells]
    out = []
    for cell in items:
        evaluation = cell.get("eval") or {}
        if any(k in METRIC_KEYS for k in evaluation):
            evaluation = {TRAINING_SIZE: evaluation}
        eval_arrays = {
            str(size): {
                str(m): np.asarray(v, dtype=float).ravel() for m, v in (metrics or {}).items()
            }
            for size, metrics in evaluation.items()
        }
        out.append(
            {
                "task": str(cell["task"]),
                "variant": str(cell["variant"]),
                "seed": int(cell["seed"]),
                "eval": eval_arrays,
                "history": list(cell.get("history") or []),
                "training": dict(cell.get("training") or {}),
                "linked_from": cell.get("linked_from"),  # another folder's cell: another run
            }
        )
    return out


def _ordered(names: Iterable[str], preferred: Sequence[str]) -> list[str]:
    names = set(names)
    return [n for n in preferred if n in names] + sorted(n for n in names if n not in preferred)


def group_cells(cells: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """``{task: {variant: [cell, ...sorted by seed]}}`` with tasks and variants in the paper's order."""
    cells = normalize_cells(cells)
    grouped: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for task in _ordered((c["task"] for c in cells), TASK_ORDER):
        task_cells = [c for c in cells if c["task"] == task]
        grouped[task] = {}
        for variant in _ordered((c["variant"] for c in task_cells), VARIANT_ORDER):
            grouped[task][variant] = sorted(
                (c for c in task_cells if c["variant"] == variant), key=lambda c: c["seed"]
            )
    return grouped


def _per_seed(cells: Sequence[Mapping[str, Any]], size: str, metric: str) -> list[np.ndarray]:
    """The metric's per-episode array of each seed that has it at this size."""
    return [
        c["eval"][size][metric] for c in cells if size in c["eval"] and metric in c["eval"][size]
    ]


def _label(variant: str) -> str:
    return VARIANT_LABELS.get(variant, variant)


# --------------------------------------------------------------------------------------------------
# Building the summary (pure data)
# --------------------------------------------------------------------------------------------------


def _success_entry(per_seed: list[np.ndarray]) -> dict[str, Any]:
    """Seed stats of a 0/1 success array in percent, plus the pooled counts the chi-square uses."""
    entry = stats.seed_stats([100.0 * v for v in per_seed])
    successes, episodes = stats.success_counts(per_seed)
    entry.update(
        successes=successes,
        episodes=episodes,
        pooled_pct=(100.0 * successes / episodes) if episodes else math.nan,
    )
    return entry


def _task_metrics(task: str) -> list[tuple[str, str, float]]:
    """(metric key, row label with unit, scale) for the Table III rows of a task."""
    error_name, error_unit = TASK_ERROR_LABELS.get(task, ("task error", ""))
    rows = [("task_error", f"{error_name} [{error_unit}]" if error_unit else error_name, 1.0)]
    if task == "relocate":  # success counts a cube left on the table under a low target too
        rows.append(("success_lifted", "on target and lifted at the end [%]", 100.0))
        rows.append(("success_dropped", "on target, but dropped back on the table [%]", 100.0))
    if task != "lift":  # the env's height error is measured against the lift task's target
        rows.append(("height_error", "cube bottom vs lift height (0.05 m), abs [m]", 1.0))
    rows += [
        ("dist_obj_hand", "distance to object centre [m]", 1.0),
        ("q_vew", "grasp quality Q_vew (grasped episodes)", 1.0),
        ("dropped", "drop rate [%]", 100.0),
        ("episode_return", "episode return", 1.0),
    ]
    return rows


def _invalid_count(cells: Sequence[Mapping[str, Any]]) -> int | None:
    counts = [np.nansum(m["invalid"]) for c in cells for m in c["eval"].values() if "invalid" in m]
    return int(sum(counts)) if counts else None


def _reference_variant(variants: Sequence[str]) -> str | None:
    if not variants:
        return None
    return REFERENCE_VARIANT if REFERENCE_VARIANT in variants else variants[0]


def best_cell(cells: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The seed's cell with the highest training-size success (ties: lower mean task error, then
    lower seed, then variant name); None when no cell was evaluated at the training size. Table VI
    and the filmstrips both pick with it, so a filmstrip shows the run the table calls best."""
    candidates = []
    for c in cells:
        ev = c["eval"].get(TRAINING_SIZE, {})
        if "success" not in ev:
            continue
        success = stats.episode_stats(ev["success"])
        error = stats.episode_stats(ev.get("task_error", []))
        err_key = error["mean"] if math.isfinite(error["mean"]) else math.inf
        candidates.append(
            (
                -(success["mean"] if math.isfinite(success["mean"]) else -1.0),
                err_key,
                c["seed"],
                str(c.get("variant", "")),
                c,
            )
        )
    if not candidates:
        return None
    candidates.sort(key=lambda t: t[:4])
    return candidates[0][4]


def _best_run(cells: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """Table VI's row: the best seed (``best_cell``) and its numbers at the training size."""
    best = best_cell(cells)
    if best is None:
        return None
    candidates = [c for c in cells if "success" in c["eval"].get(TRAINING_SIZE, {})]
    ev = best["eval"][TRAINING_SIZE]
    success = stats.episode_stats(ev["success"])
    out = {
        "seed": best["seed"],
        "n_seeds_compared": len(candidates),
        "success": 100.0 * success["mean"],
        "n_episodes": success["n"],
    }
    for metric, prefix in (
        ("task_error", "error"),
        ("q_vew", "q_vew"),
        ("success_strict", "strict"),
        ("dropped", "dropped"),
    ):
        s = stats.episode_stats(ev.get(metric, []))
        scale = 100.0 if metric in ("success_strict", "dropped") else 1.0
        out[f"{prefix}_mean"] = scale * s["mean"]
        out[f"{prefix}_std"] = scale * s["std"]
        out[f"{prefix}_n"] = s["n"]
    return out


def _learning_efficiency(cells: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    histories = [c["history"] for c in cells if c["history"]]
    out: dict[str, Any] = {"n_seeds_with_history": len(histories)}
    for threshold in SUCCESS_THRESHOLDS:
        out[f"success_{int(round(threshold * 100))}"] = stats.mean_first_crossing(
            histories, threshold, EVAL_SUCCESS_KEY
        )
    for key, name in (
        (EVAL_SUCCESS_KEY, "final_eval_success"),
        (TRAIN_RETURN_KEY, "final_train_return"),
    ):
        finals = []
        for h in histories:
            _, y = stats.curve_points(h, "env_steps", key)
            if y.size:
                finals.append(np.array([y[-1] * (100.0 if key == EVAL_SUCCESS_KEY else 1.0)]))
        out[name] = stats.seed_stats(finals)
    env_steps = [stats.curve_points(h, "env_steps", "env_steps")[0] for h in histories]
    wall = [stats.curve_points(h, "env_steps", "wall_s")[1] for h in histories]
    out["total_env_steps"] = stats.seed_stats([np.array([x[-1]]) for x in env_steps if x.size])
    out["total_wall_s"] = stats.seed_stats([np.array([w[-1]]) for w in wall if w.size])
    return out


def _value_at(history: Sequence[Mapping[str, Any]], x: float, key: str) -> float | None:
    """The last logged ``key`` at or before ``x`` env steps (None if nothing was logged by then)."""
    xs, ys = stats.curve_points(history, "env_steps", key)
    keep = xs <= x
    return float(ys[keep][-1]) if keep.any() else None


def _matched_budget(by_variant: Mapping[str, Sequence[Mapping[str, Any]]]) -> dict[str, Any]:
    """Curve success of every variant at the largest env-step count that every seed of every
    variant reached: the fair comparison when runs were stopped at different budgets."""
    ends = []
    for cs in by_variant.values():
        for c in cs:
            xs, _ = stats.curve_points(c["history"], "env_steps", EVAL_SUCCESS_KEY)
            if xs.size:
                ends.append(xs[-1])
    if not ends:
        return {}
    common = float(min(ends))
    out: dict[str, Any] = {"env_steps": common, "variants": {}}
    for v, cs in by_variant.items():
        vals = [_value_at(c["history"], common, EVAL_SUCCESS_KEY) for c in cs]
        vals = [np.array([100.0 * x]) for x in vals if x is not None]
        out["variants"][v] = stats.seed_stats(vals)
    return out


#: Training-episode metrics shown per seed when the history has them (diagnose plateaus).
SEED_DIAGNOSTICS = (
    ("train/lifted", "lifted"),
    ("train/graspable", "graspable"),
    ("train/hand_table", "hand on table"),
    ("train/dist_obj_hand", "hand-object dist [m]"),
)


def _last_values(cs_history: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    last = {}
    for key in (EVAL_SUCCESS_KEY, TRAIN_RETURN_KEY) + tuple(k for k, _ in SEED_DIAGNOSTICS):
        _, y = stats.curve_points(cs_history, "env_steps", key)
        last[key] = float(y[-1]) if y.size else None
    return last


def _seed_outcomes(cs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per seed: final curve values (training episodes) and the final evaluation's success."""
    rows = []
    for c in sorted(cs, key=lambda c: c["seed"]):
        ev = c["eval"].get(TRAINING_SIZE, {}).get("success")
        final = _last_values(c["history"])
        rows.append(
            {
                "seed": c["seed"],
                "eval_success_pct": 100.0 * float(np.nanmean(ev))
                if ev is not None and np.isfinite(ev).any()
                else None,
                **final,
            }
        )
    return rows


def _training_runs(cs: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """What each cell's training call did (from the sweep's done.json), shared by its seeds."""
    runs = [c["training"] for c in cs if c.get("training")]
    if not runs:
        return None
    r = runs[0]
    out = {
        k: r.get(k)
        for k in (
            "env_steps",
            "budget_env_steps",
            "capped",
            "train_seconds",
            "compile_seconds",
            "training_calls",
            "started_from_lift",
        )
    }
    sps = [row.get("sps_all_seeds") for row in cs[0]["history"] if row.get("sps_all_seeds")]
    out["median_env_steps_per_s_all_seeds"] = float(np.median(sps)) if sps else None
    grads = [
        row.get("gradient_steps")
        for row in cs[0]["history"]
        if row.get("gradient_steps") is not None
    ]
    out["gradient_steps_per_seed"] = max(grads) if grads else None
    out["linked_from"] = cs[0].get("linked_from")
    return out


def _budget_note(runs: Mapping[str, Mapping[str, Any] | None]) -> str | None:
    """Says which variants stopped short of their budget (time cap): a headline comparing them
    with fully trained ones compares unequal training, and the reader must know it."""
    short = {
        v: r
        for v, r in runs.items()
        if r
        and r.get("capped")
        and r.get("env_steps")
        and r.get("budget_env_steps")
        and r["env_steps"] < r["budget_env_steps"]
    }
    if not short:
        return None
    steps = lambda r: f"{r['env_steps'] / 1e6:.2f}M of {r['budget_env_steps'] / 1e6:.0f}M"  # noqa: E731
    if (
        len(short) == len([r for r in runs.values() if r])
        and len({r["env_steps"] for r in short.values()}) == 1
    ):
        return (
            f"Every variant stopped at {steps(next(iter(short.values())))} env steps per seed (time cap): "
            "these are readings at equal, unfinished training."
        )
    parts = ", ".join(f"{_label(v)} at {steps(r)}" for v, r in short.items())
    return (
        f"Unequal training: {parts} env steps per seed stopped by the time cap; the others ran their "
        "budget (Learning efficiency compares all at matched env steps)."
    )


def _runs_note(by_variant: Mapping[str, Sequence[Mapping[str, Any]]]) -> str | None:
    """Says which variants were trained in another run (cells linked in from other folders).
    Runs of one config differ by more than episodes do (seeds diverge: GPU sums are not bitwise
    reproducible), so pooled-episode p-values between runs overstate the evidence."""
    sources = {v: cs[0].get("linked_from") for v, cs in by_variant.items() if cs}
    # <run folder>/<task>/<variant>: cells of one other folder share its run folder
    runs = {os.path.dirname(os.path.dirname(src)) if src else None for src in sources.values()}
    if len(runs) < 2:
        return None
    parts = ", ".join(f"{_label(v)} from `{src}`" for v, src in sources.items() if src)
    here = [_label(v) for v, src in sources.items() if not src]
    where = f"; {', '.join(here)} here" if here else ""
    return (
        f"These variants were trained in different runs ({parts}{where}): between runs the seed is what "
        "varies, so read the seed-level p-values; pooled-episode p-values overstate the evidence."
    )


def _headline(
    task: str, success_at_train: Mapping[str, Mapping[str, Any]], seed_success: Mapping[str, list]
) -> dict[str, Any]:
    """Winner by pooled training-size success, and whether it beats every other variant (N-1 chi-square)."""
    present = [v for v, e in success_at_train.items() if e["episodes"] > 0]
    label = TASK_LABELS.get(task, task)
    result: dict[str, Any] = {"task": task, "variants": present}
    if not present:
        result["statement"] = f"**{label}**: no training-size ({TRAINING_SIZE}) success data."
        return result
    rates = {v: success_at_train[v]["pooled_pct"] for v in present}
    best_rate = max(rates.values())
    ranked = sorted(present, key=lambda v: -rates[v])
    leaders = [v for v in ranked if rates[v] == best_rate]
    winner = leaders[0]
    n_txt = lambda v: (
        f"{success_at_train[v]['n_seeds']} seeds, {success_at_train[v]['episodes']} episodes"
    )  # noqa: E731
    comparisons = []
    for other in ranked:
        if other == winner:
            continue
        a, b = success_at_train[winner], success_at_train[other]
        chi2, p = stats.n1_chi_square(a["successes"], a["episodes"], b["successes"], b["episodes"])
        p_seed = stats.anova_p(seed_success[winner], seed_success[other])
        comparisons.append(
            {
                "variant": other,
                "success_pct": rates[other],
                "chi2": chi2,
                "p": p,
                "significant": bool(p < SIGNIFICANCE_LEVEL),
                "p_seed_means": p_seed,
            }
        )
    result.update(
        winner=winner,
        winner_success_pct=best_rate,
        tied_with=leaders[1:],
        ranking=ranked,
        comparisons=comparisons,
    )
    result["significant_vs_all"] = bool(comparisons) and all(c["significant"] for c in comparisons)

    if len(present) == 1:
        result["statement"] = (
            f"**{label}**: only {_label(winner)} was run ({best_rate:.1f} % success at the training size, {n_txt(winner)}); "
            "there is nothing to compare it with."
        )
        return result
    if best_rate == 0.0:
        result["statement"] = (
            f"**{label}**: no variant succeeded in any training-size episode; there is no winner."
        )
        return result
    if len(leaders) > 1:
        names = ", ".join(_label(v) for v in leaders)
        result["statement"] = (
            f"**{label}**: tie at {best_rate:.1f} % training-size success between {names}; no winner."
        )
        return result

    def describe(cs: list[dict[str, Any]]) -> str:
        return ", ".join(
            f"{_label(c['variant'])} ({c['success_pct']:.1f} %, p = {fmt_p(c['p'])})" for c in cs
        )

    better = [c for c in comparisons if c["significant"]]
    unclear = [c for c in comparisons if not c["significant"]]
    test = f"N-1 chi-square on pooled episodes, p < {SIGNIFICANCE_LEVEL}"
    text = f"**{label}**: **{_label(winner)}** has the highest success at the training size, {best_rate:.1f} % ({n_txt(winner)})."
    if not unclear:
        text += (
            f" It is significantly better ({test}) than every other variant: {describe(better)}."
        )
    elif not better:
        text += f" Its lead is **not significant** ({test}) against any other variant: {describe(unclear)}; on this evidence the variants cannot be told apart."
    else:
        text += f" It is significantly better ({test}) than {describe(better)}, but **not** significantly better than {describe(unclear)}."
    seed_parts = [
        f"{_label(c['variant'])} p = {fmt_p(c['p_seed_means'])}"
        for c in comparisons
        if math.isfinite(c["p_seed_means"])
    ]
    if seed_parts:
        text += (
            " Seed-level check (one-way ANOVA on per-seed success rates, few samples): "
            + ", ".join(seed_parts)
            + "."
        )

    # The paper's claim: PG-H-RL significantly above both of its baselines (Tables II, V).
    paper_baselines = [v for v in ("linear", "task_only") if v in present]
    if REFERENCE_VARIANT in present and paper_baselines:
        a = success_at_train[REFERENCE_VARIANT]
        failed = []
        for b_name in paper_baselines:
            b = success_at_train[b_name]
            _, p = stats.n1_chi_square(a["successes"], a["episodes"], b["successes"], b["episodes"])
            if not (rates[REFERENCE_VARIANT] > rates[b_name] and p < SIGNIFICANCE_LEVEL):
                failed.append(b_name)
        result["paper_claim_reproduced"] = not failed
        names = " and ".join(_label(v) for v in paper_baselines)
        if not failed:
            # The paper's test pools episodes; a lead carried by one or two seeds passes it.
            p_seeds = {
                b: stats.anova_p(seed_success[REFERENCE_VARIANT], seed_success[b])
                for b in paper_baselines
            }
            weak = [
                b for b, p in p_seeds.items() if not (math.isfinite(p) and p < SIGNIFICANCE_LEVEL)
            ]
            untestable = [b for b, p in p_seeds.items() if not math.isfinite(p)]
            result["paper_claim_seed_level"] = None if untestable else not weak
            text += f" The paper's claim (PG-H-RL significantly above {names}) is **reproduced** by the paper's test"
            if untestable:
                text += (
                    " on pooled episodes; a per-seed test is not possible here (too few seeds, or no "
                    "spread between them) against "
                    + " and ".join(_label(b) for b in untestable)
                    + "."
                )
            elif weak:
                text += (
                    " on pooled episodes, but **not at the seed level** (per-seed success rates: "
                    + ", ".join(f"{_label(b)} p = {fmt_p(p_seeds[b])}" for b in weak)
                    + "): the lead rests on a few seeds."
                )
            else:
                text += " and at the seed level."
        else:
            text += (
                f" The paper's claim (PG-H-RL significantly above {names}) is **not reproduced** against "
                + " and ".join(_label(v) for v in failed)
                + "."
            )
    result["statement"] = text
    return result


def build_summary(
    cells: Iterable[Mapping[str, Any]] | Mapping[tuple, Mapping[str, Any]],
    paper_numbers: Mapping[str, Any] | None = None,
    config: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """All tables as plain data (the content of ``summary.json``); see the module docstring for ``cells``."""
    paper = PAPER_NUMBERS if paper_numbers is None else paper_numbers
    grouped = group_cells(normalize_cells(cells))
    summary: dict[str, Any] = {
        "generated_by": "experiments.report",
        "significance_level": SIGNIFICANCE_LEVEL,
        "training_size": TRAINING_SIZE,
        "units": {
            "success": "%",
            "drop rate": "%",
            "task_error": {t: u for t, (_, u) in TASK_ERROR_LABELS.items()},
        },
        "config": dict(config or {}),
        "tasks_present": list(grouped),
        "variants_present": {t: list(v) for t, v in grouped.items()},
        "headline": [],
        "tasks": {},
        "paper": paper,
    }
    for task, by_variant in grouped.items():
        variants = list(by_variant)
        reference = _reference_variant(variants)
        baselines = [v for v in variants if v != reference]
        sizes = sorted(
            {s for cs in by_variant.values() for c in cs for s in c["eval"]}, key=size_sort_key
        )
        t: dict[str, Any] = {
            "variants": variants,
            "reference": reference,
            "baselines": baselines,
            "sizes": sizes,
        }
        n_cells = {v: len(cs) for v, cs in by_variant.items()}
        t["n_cells"] = n_cells

        for key in ("success", "success_strict"):
            table = {}
            for size in sizes:
                row = {}
                for v, cs in by_variant.items():
                    per_seed = _per_seed(cs, size, key)
                    if per_seed:
                        row[v] = _success_entry(per_seed)
                if row:
                    table[size] = row
            t[key] = table

        chi = {}
        for size, row in t["success"].items():
            if reference not in row:
                continue
            a = row[reference]
            chi[size] = {}
            for b_name in baselines:
                if b_name not in row:
                    continue
                b = row[b_name]
                chi2, p = stats.n1_chi_square(
                    a["successes"], a["episodes"], b["successes"], b["episodes"]
                )
                chi[size][b_name] = {
                    "chi2": chi2,
                    "p": p,
                    "significant": bool(p < SIGNIFICANCE_LEVEL),
                }
        t["chi_square"] = chi

        metrics, anova = {}, {}
        for metric, _row_label, scale in _task_metrics(task):
            m_row = {}
            for v, cs in by_variant.items():
                per_seed = _per_seed(cs, TRAINING_SIZE, metric)
                if per_seed:
                    m_row[v] = stats.seed_stats([scale * x for x in per_seed])
            if m_row:
                metrics[metric] = m_row
            if metric == "dropped" or reference is None:
                continue
            ref_seeds = _per_seed(by_variant[reference], TRAINING_SIZE, metric)
            a_row = {}
            for b_name in baselines:
                b_seeds = _per_seed(by_variant[b_name], TRAINING_SIZE, metric)
                if not ref_seeds or not b_seeds:
                    continue
                p_ep = stats.anova_p(np.concatenate(ref_seeds), np.concatenate(b_seeds))
                p_seed = stats.anova_p(
                    metrics[metric][reference]["seed_means"], metrics[metric][b_name]["seed_means"]
                )
                a_row[b_name] = {
                    "p_episodes": p_ep,
                    "p_seed_means": p_seed,
                    "significant": bool(p_ep < SIGNIFICANCE_LEVEL),
                }
            if a_row:
                anova[metric] = a_row
        t["metrics"] = metrics
        t["anova"] = anova

        t["best_run"] = {v: _best_run(cs) for v, cs in by_variant.items()}
        t["learning_efficiency"] = {v: _learning_efficiency(cs) for v, cs in by_variant.items()}
        t["matched_budget"] = _matched_budget(by_variant)
        t["training_runs"] = {v: _training_runs(cs) for v, cs in by_variant.items()}
        t["seed_outcomes"] = {v: _seed_outcomes(cs) for v, cs in by_variant.items()}
        # Episodes ended by non-finite physics: null in every metric of eval.json, counted here
        # (None: eval.json predates the count, and such episodes were dropped unseen).
        t["invalid_episodes"] = {v: _invalid_count(cs) for v, cs in by_variant.items()}

        train_success = t["success"].get(TRAINING_SIZE, {})
        seed_success = {v: e["seed_means"] for v, e in train_success.items()}
        t["headline"] = _headline(task, train_success, seed_success)
        budget = _budget_note(t["training_runs"])
        if budget:
            t["headline"]["budget_note"] = budget
            t["headline"]["statement"] += " " + budget
        runs_note = _runs_note(by_variant)
        if runs_note:
            t["headline"]["runs_note"] = runs_note
            t["headline"]["statement"] += " " + runs_note
        summary["headline"].append(t["headline"])
        summary["tasks"][task] = t
    return summary


# --------------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------------

DASH = "–"


def _finite(x: Any) -> bool:
    return (
        x is not None
        and isinstance(x, (int, float, np.floating, np.integer))
        and math.isfinite(float(x))
    )


def _fmt(x: Any, digits: int = 4) -> str:
    """Significant-figure format; NaN/None as a dash."""
    if not _finite(x):
        return DASH
    x = float(x)
    if x != 0 and (abs(x) >= 1e6 or abs(x) < 1e-4):
        return f"{x:.{max(digits - 1, 1)}e}"
    return f"{x:.{digits}g}"


def fmt_p(p: Any) -> str:
    """A p-value for tables: 3 significant figures, scientific below 1e-3; NaN/None as a dash."""
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return DASH
    p = float(p)
    if p == 0.0:
        return "0"
    return f"{p:.2e}" if p < 1e-3 else f"{p:.3g}"


def _fmt_p_marked(p: Any) -> str:
    text = fmt_p(p)
    return f"**{text}**" if _finite(p) and float(p) < SIGNIFICANCE_LEVEL else text


def _fmt_big(x: Any) -> str:
    if not _finite(x):
        return DASH
    x = float(x)
    if abs(x) >= 1e6:
        return f"{x / 1e6:.3g}M"
    if abs(x) >= 1e3:
        return f"{x / 1e3:.3g}k"
    return f"{x:.3g}"


def _fmt_seed_cell(
    entry: Mapping[str, Any] | None,
    digits: int = 4,
    with_episode_std: bool = True,
    with_counts: bool = True,
) -> str:
    """``mean ± std_seeds [std_episodes] (seeds/episodes)`` from a :func:`stats.seed_stats` entry."""
    if not entry or entry.get("n_episodes", 0) == 0:
        return DASH
    text = _fmt(entry["mean"], digits)
    if _finite(entry["std_seeds"]):
        text += f" ± {_fmt(entry['std_seeds'], 2)}"
    if with_episode_std:
        text += f" [{_fmt(entry['std_episodes'], 2)}]"
    if with_counts:
        text += f" ({entry['n_seeds']}/{entry['n_episodes']})"
    return text


def _fmt_success_cell(entry: Mapping[str, Any] | None) -> str:
    if not entry or entry.get("episodes", 0) == 0:
        return DASH
    text = f"{entry['mean']:.1f}"
    if _finite(entry["std_seeds"]):
        text += f" ± {entry['std_seeds']:.1f}"
    return text + f" ({entry['n_seeds']}/{entry['episodes']})"


def _unmatched_episodes_note(
    success_by_size: Mapping[str, Mapping[str, Any]], any_invalid: bool = False
) -> list[str]:
    """A warning where variants were evaluated on different numbers of episodes at a size: such
    cells cannot have seen the same numbered episodes (evaluations before 2026-12-16, commit
    8e80d08, drew each episode's size at random), so comparisons there are not on common
    episodes."""
    uneven = {
        size: {v: e["episodes"] for v, e in row.items() if e and e.get("episodes")}
        for size, row in success_by_size.items()
    }
    uneven = {size: counts for size, counts in uneven.items() if len(set(counts.values())) > 1}
    if not uneven:
        return []
    sizes = ", ".join(
        f"{size}: " + " / ".join(f"{_label(v)} {n}" for v, n in counts.items())
        for size, counts in uneven.items()
    )
    return [
        f"Episode counts differ between variants ({sizes}): those cells were not evaluated on the "
        "same numbered episodes (evaluations before 2026-12-16 drew each episode's cube size at "
        f"random{'; episodes ended by non-finite physics are left out' if any_invalid else ''}), so "
        "their comparisons at those sizes are not on common episodes.",
        "",
    ]


def _paper_get(paper: Mapping[str, Any], *keys: str) -> Any:
    node: Any = paper
    for k in keys:
        if not isinstance(node, Mapping) or k not in node:
            return None
        node = node[k]
    return node


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines + [""]


def _config_lines(config: Mapping[str, Any]) -> list[str]:
    if not config:
        return ["(no configuration given)", ""]
    flat: list[tuple[str, Any]] = []

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, Mapping) and node:
            for k, v in node.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            flat.append((prefix, node))

    walk("", config)
    rows = []
    for key, value in flat:
        text = json.dumps(_jsonable(value)) if not isinstance(value, str) else value
        if len(text) > 100:
            text = text[:97] + "..."
        rows.append([f"`{key}`", text.replace("|", "\\|")])
    return _table(["setting", "value"], rows)


HOW_TO_READ = """\
## How to read this

* **Cells** `m ± s (k/n)`: `m` is the mean over training seeds of each seed's mean over its evaluation
  episodes, `± s` the standard deviation (ddof=1) across seeds (absent with one seed), `k/n` the
  seeds / episodes behind it. Where shown, `[e]` is the standard deviation over the pooled episodes.
  Success rates are in percent.
* **Q_vew** is averaged over an episode's grasping steps; episodes that never grasped have no Q_vew
  and are left out (`n` counts grasped episodes only), so a variant that rarely grasps can still
  show a high Q_vew: read it together with success and drop rate.
* **p-values**: bold means p < {alpha}. Success rates are compared with the N-1 chi-square test on
  counts pooled over seeds and episodes (the paper's Table V); continuous metrics with one-way ANOVA
  on pooled episodes (Table IV). Pooling treats episodes of one policy as independent, which
  overstates significance when seeds differ, so Table IV also gives the ANOVA on per-seed means.
  Comparisons are the paper's: {ref} against each other variant.
* **Best run** (Table VI) is the seed with the highest training-size success, reported on the same
  episodes it was selected on: a ceiling, not an expected result. Its `[std]` is over episodes.
* **Learning efficiency**: first logged point of the success curve that reaches the level (the
  curve is deterministic evaluation, or the training episodes' success where the sweep ran no
  evaluation during training; the section says which), averaged over the seeds that reached it
  (`r/n` reached); `not reached` when none did. Resolution is the logging interval.
* **Paper** columns are the numbers printed in the paper (MuJoCo HAPTIX, MATLAB TD3, one MICO),
  for orientation; the simulator, the trainer and the episode counts differ, so only the ordering
  and rough size of the gaps are comparable. `–` = no data.
"""


def render_markdown(summary: Mapping[str, Any], figures: Sequence[str] = ()) -> str:
    """``summary.md`` text from :func:`build_summary`'s output; ``figures`` are relative PNG paths to embed."""
    paper = summary.get("paper") or {}
    alpha = summary.get("significance_level", SIGNIFICANCE_LEVEL)
    lines = ["# Reward-variant sweep: summary", ""]
    lines += ["## Outcome", ""]
    if not summary["headline"]:
        lines += ["No cells with evaluation data were given.", ""]
    for h in summary["headline"]:
        lines += [f"* {h['statement']}"]
    lines += [""]
    ref_names = sorted({t["reference"] for t in summary["tasks"].values() if t.get("reference")})
    lines += [
        HOW_TO_READ.format(
            alpha=alpha, ref=", ".join(_label(r) for r in ref_names) or "the reference variant"
        ),
        "",
    ]
    lines += ["## Run configuration", ""] + _config_lines(summary.get("config") or {})

    sweep_cfg = (summary.get("config") or {}).get("sweep", {})
    source = (
        "the training episodes' own success (exploration noise on; no evaluation during training)"
        if sweep_cfg.get("eval_every_env_steps") == 0
        else "deterministic evaluation during training"
    )
    for task, t in summary["tasks"].items():
        variants, reference, baselines = t["variants"], t["reference"], t["baselines"]
        tp = paper.get(task, {}) if isinstance(paper, Mapping) else {}
        lines += [f"## {TASK_LABELS.get(task, task)}", ""]
        lines += [
            "Seeds per variant: "
            + ", ".join(f"{_label(v)} {n}" for v, n in t["n_cells"].items())
            + ".",
            "",
        ]

        for key, title, table_name in (
            ("success", "Success rate per cube size [%] (paper definition)", "Table II"),
            ("success_strict", "Strict success rate per cube size [%]", None),
        ):
            if not t[key]:
                continue
            has_paper = key == "success" and bool(_paper_get(tp, "success_by_size"))
            header = ["cube side"]
            for v in variants:
                header.append(_label(v))
                if has_paper and _paper_get(tp, "success_by_size", TRAINING_SIZE, v) is not None:
                    header.append(f"{_label(v)} (paper)")
            rows = []
            for size, row in t[key].items():
                cells_txt = [size + (" (training)" if _is_training_size(size) else "")]
                for v in variants:
                    cells_txt.append(_fmt_success_cell(row.get(v)))
                    if (
                        has_paper
                        and _paper_get(tp, "success_by_size", TRAINING_SIZE, v) is not None
                    ):
                        pv = _paper_get(tp, "success_by_size", size, v)
                        cells_txt.append(DASH if pv is None else f"{pv}")
                rows.append(cells_txt)
            lines += [f"### {title}" + (f" ({table_name})" if table_name else ""), ""] + _table(
                header, rows
            )
            if key == "success":
                invalid = {v: n for v, n in t.get("invalid_episodes", {}).items() if n}
                lines += _unmatched_episodes_note(t[key], any_invalid=bool(invalid))
                if invalid:
                    lines += [
                        "Evaluation episodes ended by non-finite physics, left out of every rate and mean: "
                        + ", ".join(f"{_label(v)} {n}" for v, n in invalid.items())
                        + ".",
                        "",
                    ]

        if t["chi_square"] and baselines:
            has_paper = bool(_paper_get(tp, "chi_square_p"))
            header = ["cube side"]
            for b in baselines:
                header.append(f"{_label(reference)} vs {_label(b)}: p (chi2)")
                if has_paper and _paper_get(tp, "chi_square_p", TRAINING_SIZE, b) is not None:
                    header.append("paper p")
            rows = []
            for size, row in t["chi_square"].items():
                r = [size + (" (training)" if _is_training_size(size) else "")]
                for b in baselines:
                    e = row.get(b)
                    r.append(
                        DASH if e is None else f"{_fmt_p_marked(e['p'])} ({_fmt(e['chi2'], 3)})"
                    )
                    if has_paper and _paper_get(tp, "chi_square_p", TRAINING_SIZE, b) is not None:
                        r.append(fmt_p(_paper_get(tp, "chi_square_p", size, b)))
                rows.append(r)
            lines += ["### N-1 chi-square test on success counts (Table V)", ""] + _table(
                header, rows
            )

        if t["metrics"]:
            header = ["metric (training size)"]
            for v in variants:
                header.append(_label(v))
                if _paper_get(tp, "metrics") and any(
                    _paper_get(tp, "metrics", m, v) is not None for m in t["metrics"]
                ):
                    header.append(f"{_label(v)} (paper)")
            rows = []
            for metric, row_label, _scale in _task_metrics(task):
                if metric not in t["metrics"]:
                    continue
                r = [row_label]
                for v in variants:
                    r.append(_fmt_seed_cell(t["metrics"][metric].get(v)))
                    if _paper_get(tp, "metrics") and any(
                        _paper_get(tp, "metrics", m, v) is not None for m in t["metrics"]
                    ):
                        r.append(_fmt(_paper_get(tp, "metrics", metric, v)))
                rows.append(r)
            lines += [
                "### Outcome measures (Table III)",
                "",
                "`mean ± std across seeds [std over episodes] (seeds/values)`",
                "",
            ]
            lines += _table(header, rows)

        if t["anova"]:
            header = ["metric"]
            for b in baselines:
                header += [f"{_label(reference)} vs {_label(b)}: p (episodes)", "p (seed means)"]
                if _paper_get(tp, "anova_p") and any(
                    _paper_get(tp, "anova_p", m, b) is not None for m in t["anova"]
                ):
                    header.append("paper p")
            rows = []
            for metric, row_label, _scale in _task_metrics(task):
                if metric not in t["anova"]:
                    continue
                r = [row_label]
                for b in baselines:
                    e = t["anova"][metric].get(b)
                    r += (
                        [DASH, DASH]
                        if e is None
                        else [_fmt_p_marked(e["p_episodes"]), _fmt_p_marked(e["p_seed_means"])]
                    )
                    if _paper_get(tp, "anova_p") and any(
                        _paper_get(tp, "anova_p", m, b) is not None for m in t["anova"]
                    ):
                        r.append(fmt_p(_paper_get(tp, "anova_p", metric, b)))
                rows.append(r)
            lines += ["### One-way ANOVA p-values (Table IV)", ""] + _table(header, rows)

        best = {v: b for v, b in t["best_run"].items() if b}
        if best:
            error_name, error_unit = TASK_ERROR_LABELS.get(task, ("task error", ""))
            header = [
                "variant",
                "seed (of n)",
                "success [%]",
                f"mean {error_name} [std] [{error_unit}]",
                "Q_vew [std] (grasped)",
                "strict success [%]",
                "drop rate [%]",
            ]
            has_paper = bool(_paper_get(tp, "best_run"))
            if has_paper:
                header += [
                    "paper success [%]",
                    f"paper {'object height' if task == 'lift' else 'mean error'} [std]",
                    "paper Q_vew [std]",
                ]
            rows = []
            for v, b in best.items():
                r = [
                    _label(v),
                    f"{b['seed']} (of {b['n_seeds_compared']})",
                    f"{b['success']:.1f} (n={b['n_episodes']})",
                    f"{_fmt(b['error_mean'])} [{_fmt(b['error_std'], 3)}]",
                    f"{_fmt(b['q_vew_mean'])} [{_fmt(b['q_vew_std'], 3)}] ({b['q_vew_n']})",
                    _fmt(b["strict_mean"], 3),
                    _fmt(b["dropped_mean"], 3),
                ]
                if has_paper:
                    pb = _paper_get(tp, "best_run", v)
                    if pb:
                        r += [
                            f"{pb['success']}",
                            f"{_fmt(pb['error_mean'])} [{_fmt(pb['error_std'], 3)}]",
                            f"{_fmt(pb['q_vew_mean'])} [{_fmt(pb['q_vew_std'], 3)}]",
                        ]
                    else:
                        r += [DASH, DASH, DASH]
                rows.append(r)
            lines += ["### Best run (Table VI)", ""] + _table(header, rows)

        eff = t["learning_efficiency"]
        if any(e["n_seeds_with_history"] for e in eff.values()):
            header = ["variant"]
            for th in SUCCESS_THRESHOLDS:
                pct = int(round(th * 100))
                header += [f"env steps to {pct} %", f"wall s to {pct} %"]
            header += [
                "final curve success [%]",
                "final train return",
                "env steps run",
                "wall s run",
            ]
            rows = []
            for v, e in eff.items():
                if not e["n_seeds_with_history"]:
                    continue
                r = [_label(v)]
                for th in SUCCESS_THRESHOLDS:
                    c = e[f"success_{int(round(th * 100))}"]
                    for key in ("env_steps", "wall_s"):
                        cc = c[key]
                        if cc["n_reached"] == 0:
                            r.append(f"not reached (0/{cc['n_seeds']})")
                        else:
                            sd = f" ± {_fmt_big(cc['std'])}" if cc["std"] is not None else ""
                            r.append(
                                f"{_fmt_big(cc['mean'])}{sd} ({cc['n_reached']}/{cc['n_seeds']})"
                            )
                fs, fr = e["final_eval_success"], e["final_train_return"]
                r.append(_fmt_seed_cell(fs, 3, with_episode_std=False, with_counts=False))
                r.append(_fmt_seed_cell(fr, 4, with_episode_std=False, with_counts=False))
                r.append(_fmt_big(e["total_env_steps"]["mean"]))
                r.append(_fmt_big(e["total_wall_s"]["mean"]))
                rows.append(r)
            lines += [
                "### Learning efficiency (Fig. 5)",
                "",
                f"Curves: {source}. `mean ± std over the seeds that reached it (reached/seeds)`; "
                "final values: mean ± std across seeds; wall seconds include compilation and depend "
                "on what else shared the machine (see Training runs): compare env steps first.",
                "",
            ]
            lines += _table(header, rows)
            mb = t.get("matched_budget") or {}
            if mb.get("variants") and len(mb["variants"]) > 1:
                lines += [
                    "",
                    f"Curve success at the same budget, {_fmt_big(mb['env_steps'])} env steps per seed "
                    "(the most that every seed of every variant reached):",
                    "",
                ]
                lines += _table(
                    ["variant", "success [%] at matched env steps"],
                    [
                        [_label(v), _fmt_seed_cell(e, 3, with_episode_std=False)]
                        for v, e in mb["variants"].items()
                    ],
                )
        seed_rows = t.get("seed_outcomes") or {}
        if any(seed_rows.values()):
            shown = [
                (k, name)
                for k, name in SEED_DIAGNOSTICS
                if any(r.get(k) is not None for rs in seed_rows.values() for r in rs)
            ]
            lines += [
                "",
                "### Per seed",
                "",
                "Final evaluation success at the training size; the last point of the success curve "
                f"({source}); and the training episodes' values at their last step (means over the "
                "last logged epoch's episodes; flags as fractions of episodes): bimodal outcomes and "
                "plateaus show here.",
                "",
            ]
            rows = []
            for v, rs in seed_rows.items():
                for r in rs:
                    rows.append(
                        [
                            _label(v),
                            str(r["seed"]),
                            _fmt(r["eval_success_pct"], 3),
                            _fmt(
                                None
                                if r.get(EVAL_SUCCESS_KEY) is None
                                else 100 * r[EVAL_SUCCESS_KEY],
                                3,
                            ),
                            _fmt(r.get(TRAIN_RETURN_KEY), 4),
                        ]
                        + [_fmt(r.get(k), 3) for k, _ in shown]
                    )
            lines += _table(
                [
                    "variant",
                    "seed",
                    "final eval success [%]",
                    "final curve success [%]",
                    "final train return",
                ]
                + [name for _, name in shown],
                rows,
            )
        runs = {v: r for v, r in (t.get("training_runs") or {}).items() if r}
        if runs:
            lines += [
                "",
                "### Training runs",
                "",
                "One compiled program per variant trains all its seeds together; env steps are per seed. "
                "Runs that shared a GPU with other processes show lower env steps/s.",
                "",
            ]
            rows = []
            linked = any(r.get("linked_from") for r in runs.values())
            for v, r in runs.items():
                rows.append(
                    [
                        _label(v),
                        _fmt_big(r["env_steps"]),
                        _fmt_big(r["budget_env_steps"]),
                        "yes" if r["capped"] else "no",
                        _fmt_big(r["train_seconds"]),
                        _fmt_big(r["compile_seconds"]),
                        _fmt_big(r["median_env_steps_per_s_all_seeds"]),
                        _fmt_big(r["gradient_steps_per_seed"]),
                    ]
                    + (
                        [f"`{r['linked_from']}`" if r.get("linked_from") else "this folder"]
                        if linked
                        else []
                    )
                )
            lines += _table(
                [
                    "variant",
                    "env steps run",
                    "budget",
                    "stopped by time cap",
                    "train wall s",
                    "compile s",
                    "env steps/s (all seeds, median)",
                    "gradient steps per seed",
                ]
                + (["trained in"] if linked else []),
                rows,
            )
            notes = []
            for v, r in runs.items():
                if (r.get("training_calls") or 1) > 1:
                    notes.append(
                        f"{_label(v)} was trained in {r['training_calls']} calls (resumed from checkpoints "
                        "without the replay buffer); seconds are summed over them."
                    )
                lift = r.get("started_from_lift")
                if lift and lift.get("from") == "cloned policy":
                    notes.append(
                        f"{_label(v)} started from the actor cloned from the scripted expert "
                        f"(`{lift.get('path')}`; actors only: fresh critics)."
                    )
                elif lift:
                    capped = " (stopped by the time cap)" if lift.get("capped") else ""
                    start = (
                        " (actors only, from its policy file: fresh critics)"
                        if lift.get("from") == "policy file"
                        else ""
                    )
                    notes.append(
                        f"{_label(v)} started from its lift policy at {_fmt_big(lift.get('env_steps'))} "
                        f"env steps{capped}{start}."
                    )
            if notes:
                lines += [""] + [f"* {n}" for n in notes]

    if figures:
        lines += ["## Figures", ""]
        for fig in figures:
            lines += [f"![{os.path.basename(fig)}]({fig})", ""]
    return "\n".join(lines).rstrip() + "\n"


# --------------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------------


def _jsonable(obj: Any) -> Any:
    """Strict-JSON version of ``obj``: numpy to Python, NaN/inf to None, tuples to lists."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if obj is None or isinstance(obj, (int, str)):
        return obj
    return str(obj)


def write_summary(
    results_dir: str | os.PathLike,
    cells: Iterable[Mapping[str, Any]] | Mapping[tuple, Mapping[str, Any]],
    paper_numbers: Mapping[str, Any] | None = None,
    config: Mapping[str, Any] | None = None,
    figures: Sequence[str] = (),
) -> tuple[str, str]:
    """Write ``summary.md`` and ``summary.json`` into ``results_dir``; returns their paths.

    ``paper_numbers`` defaults to :data:`PAPER_NUMBERS` (pass ``{}`` to leave the paper columns out);
    ``config`` is the run's configuration, shown as a table and stored in the JSON; ``figures`` are
    PNG paths relative to ``results_dir`` to embed at the end of the markdown. The JSON is strict
    (NaN written as null).
    """
    os.makedirs(results_dir, exist_ok=True)
    summary = build_summary(cells, paper_numbers, config)
    md_path = os.path.join(results_dir, "summary.md")
    json_path = os.path.join(results_dir, "summary.json")
    with open(md_path, "w", encoding="utf-8") as f:
        f.write(render_markdown(summary, figures))
    with open(json_path, "w", encoding="utf-8") as f:
        json.dump(_jsonable(summary), f, indent=2, allow_nan=False)
        f.write("\n")
    return md_path, json_path
