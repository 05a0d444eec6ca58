"""Tables of the reward-variant sweep, shaped like the paper's Tables II-VI, as ``summary.md`` + ``summary.json``.

Every number in the outcome sentence at the top of ``summary.md`` is computed from the cells passed
in; nothing about who won is written down in advance. The paper's own numbers
(:data:`PAPER_NUMBERS`, from the paper's Tables II-VI) stand beside ours for comparison only.
No jax and no ``pghrl_jax`` types: the sweep hands over plain Python / numpy data. Importing the
report loads no jax; writing the files imports :mod:`pghrl_jax.files` (strict JSON, atomic writes).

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

Modules
-------
* :mod:`~experiments.report.paper`: the paper's numbers, and the task and variant orders, labels
  and colours every table and plot uses.
* :mod:`~experiments.report.grouping`: normalising and grouping the cells; cube-size order.
* :mod:`~experiments.report.summary`: the summary data (``summary.json``), table by table.
* :mod:`~experiments.report.headline`: the verdict sentences and the notes on unequal training.
* :mod:`~experiments.report.formatting`: numbers and p-values as table cells.
* :mod:`~experiments.report.markdown`: ``summary.md`` put together: the outcome, each task's
  tables, the figures, then the method notes and the configuration.
* :mod:`~experiments.report.tables`: the paper's Tables II-VI per task, one function per table.
* :mod:`~experiments.report.training_tables`: learning efficiency, per-seed outcomes and the
  training runs per task.
* :mod:`~experiments.report.write`: writing both files.

Every name below is importable from ``experiments.report`` itself.
"""

from experiments.report.formatting import DASH, fmt_p
from experiments.report.grouping import METRIC_KEYS, group_cells, normalize_cells, size_sort_key
from experiments.report.headline import budget_note, runs_note
from experiments.report.markdown import HOW_TO_READ, render_markdown
from experiments.report.paper import (
    PAPER_NUMBERS,
    REFERENCE_VARIANT,
    SIGNIFICANCE_LEVEL,
    TASK_ERROR_LABELS,
    TASK_LABELS,
    TASK_ORDER,
    TRAINING_SIZE,
    VARIANT_COLORS,
    VARIANT_LABELS,
    VARIANT_ORDER,
)
from experiments.report.summary import (
    EVAL_SUCCESS_KEY,
    SEED_DIAGNOSTICS,
    SUCCESS_THRESHOLDS,
    TRAIN_RETURN_KEY,
    best_cell,
    build_summary,
    matched_budget,
)
from experiments.report.write import write_summary

# The names these helpers had in the single-file module (the tests import them).
_budget_note = budget_note
_runs_note = runs_note
_matched_budget = matched_budget

__all__ = [
    "PAPER_NUMBERS",
    "VARIANT_ORDER",
    "VARIANT_LABELS",
    "VARIANT_COLORS",
    "TASK_ORDER",
    "TASK_LABELS",
    "TRAINING_SIZE",
    "SIGNIFICANCE_LEVEL",
    "normalize_cells",
    "group_cells",
    "size_sort_key",
    "best_cell",
    "build_summary",
    "render_markdown",
    "write_summary",
    "fmt_p",
    # also importable, as in the single-file module
    "REFERENCE_VARIANT",
    "TASK_ERROR_LABELS",
    "METRIC_KEYS",
    "SUCCESS_THRESHOLDS",
    "EVAL_SUCCESS_KEY",
    "TRAIN_RETURN_KEY",
    "SEED_DIAGNOSTICS",
    "HOW_TO_READ",
    "DASH",
]
