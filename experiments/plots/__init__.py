"""Figures of the reward-variant sweep, after the paper's Figs. 4-7, as PNG files.

Matplotlib only, through the Agg canvas on ``matplotlib.figure.Figure`` objects (no pyplot, so no
global figure state, no display needed, nothing leaks across many calls in one sweep). No jax, no
``pghrl_jax`` imports. Each ``plot_*`` function takes plain data and an output path and returns the
path it wrote.

Inputs (same data model as :mod:`experiments.report`)
------------------------------------------------------
* ``histories_by_variant``: ``{variant: [history, ...one per seed]}``; a history is a list of dict
  rows with ``"env_steps"``, ``"wall_s"``, ``"train/episode_return"``, ``"eval/success"`` (fraction,
  may be missing on some rows).
* ``trace``: one episode, ``{"reward": (T,), "reward_w/<term>": (T,) ..., "gate/lambda": (T,),
  "gate/mu": (T,), "gate/nu": (T,), "stage": (T,) int 1/2/3, "q_vew": (T,) (NaN or 0 when not
  grasping)}``.
* ``values_by_variant``: ``{variant: {metric: 1-D array or list of per-seed arrays}}`` of per-episode
  outcome values (NaNs are dropped and the remaining count is shown).
* ``success_by_size``: ``{variant: {size_label: [per-seed 0/1 arrays]}}``.

Modules
-------
* :mod:`~experiments.plots.common`: the figure, its style and saving; tick labels and units.
* :mod:`~experiments.plots.curves`: learning curves (Fig. 5), across seeds and per seed.
* :mod:`~experiments.plots.episodes`: one episode's reward evolution (Fig. 4) and Q_vew per task
  (Fig. 7), stages shaded.
* :mod:`~experiments.plots.outcomes`: outcome box plots (Fig. 6) and success per cube size.

:func:`make_all_plots` (here) draws them all for a sweep's cells; every ``plot_*`` function is
importable from ``experiments.plots`` itself.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from experiments.plots.common import TASK_LABELS, _label
from experiments.plots.curves import plot_learning_curves, plot_seed_curves
from experiments.plots.episodes import (
    GATE_KEYS,
    STAGE3_BY_TASK,
    STAGE_COLORS,
    STAGE_NAMES,
    _is_trace,
    plot_q_vew_episodes,
    plot_reward_evolution,
)
from experiments.plots.outcomes import (
    METRIC_LABELS,
    TASK_ERROR_UNITS,
    plot_outcome_comparison,
    plot_success_by_size,
)
from experiments.report.paper import VARIANT_COLORS

__all__ = [
    "VARIANT_COLORS",
    "plot_learning_curves",
    "plot_reward_evolution",
    "plot_outcome_comparison",
    "plot_q_vew_episodes",
    "plot_success_by_size",
    "make_all_plots",
    # also importable, as in the single-file module
    "plot_seed_curves",
    "TASK_LABELS",
    "STAGE_NAMES",
    "STAGE3_BY_TASK",
    "STAGE_COLORS",
    "GATE_KEYS",
    "METRIC_LABELS",
    "TASK_ERROR_UNITS",
]


# --------------------------------------------------------------------------------------------------
# Everything for one sweep
# --------------------------------------------------------------------------------------------------


def make_all_plots(
    out_dir: str | os.PathLike,
    cells: Any,
    traces: Mapping[str, Any] | None = None,
    paper_numbers: Mapping[str, Any] | None = None,
    control_period_s: float = 0.05,
    success_label: str = "evaluation success [%]",
    training_side: float | None = None,
) -> list[str]:
    """All figures for a sweep's cells (see :mod:`experiments.report` for ``cells``) into ``out_dir``.

    Per task: ``learning_curves_<task>.png``, ``outcomes_<task>.png``, ``success_by_size_<task>.png``;
    per task with a trace: ``reward_evolution_<task>.png`` (first variant's trace when traces are
    given per variant); ``q_vew_episodes.png`` for all traces. Returns the written paths.
    """
    from experiments.report import PAPER_NUMBERS, TRAINING_SIZE, group_cells

    paper = PAPER_NUMBERS if paper_numbers is None else paper_numbers
    out_dir = os.fspath(out_dir)
    paths = []
    for task, by_variant in group_cells(cells).items():
        task_name = TASK_LABELS.get(task, task)
        histories = {v: [c["history"] for c in cs if c["history"]] for v, cs in by_variant.items()}
        histories = {v: h for v, h in histories.items() if h}
        if histories:
            paths.append(
                plot_learning_curves(
                    histories,
                    os.path.join(out_dir, f"learning_curves_{task}.png"),
                    title=f"Learning curves — {task_name} (mean ± 1 std across seeds)",
                    success_label=success_label,
                )
            )
            paths.append(
                plot_seed_curves(
                    histories,
                    os.path.join(out_dir, f"learning_curves_per_seed_{task}.png"),
                    title=f"Learning curves per seed — {task_name}",
                    success_label=success_label,
                )
            )
        outcomes = {}
        for v, cs in by_variant.items():
            per_metric: dict[str, list] = {}
            for c in cs:
                for m, arr in c["eval"].get(TRAINING_SIZE, {}).items():
                    per_metric.setdefault(m, []).append(arr)
            if per_metric:
                outcomes[v] = per_metric
        if outcomes:
            paths.append(
                plot_outcome_comparison(
                    outcomes, os.path.join(out_dir, f"outcomes_{task}.png"), task=task
                )
            )
        by_size = {}
        for v, cs in by_variant.items():
            sizes: dict[str, list] = {}
            for c in cs:
                for size, ev in c["eval"].items():
                    if "success" in ev:
                        sizes.setdefault(size, []).append(ev["success"])
            if sizes:
                by_size[v] = sizes
        if by_size:
            paths.append(
                plot_success_by_size(
                    by_size,
                    os.path.join(out_dir, f"success_by_size_{task}.png"),
                    paper=(paper.get(task) or {}).get("success_by_size"),
                    title=f"Success per cube size — {task_name}",
                    training_side=training_side,
                )
            )
    if traces:
        for task, entry in traces.items():
            if _is_trace(entry):
                trace, who = entry, ""
            else:
                who, trace = next(iter(entry.items()))
            paths.append(
                plot_reward_evolution(
                    trace,
                    os.path.join(out_dir, f"reward_evolution_{task}.png"),
                    control_period_s=control_period_s,
                    task=task,
                    title=f"Reward evolution of one episode — {TASK_LABELS.get(task, task)}"
                    + (f", {_label(who)}" if who else ""),
                )
            )
        paths.append(
            plot_q_vew_episodes(
                traces,
                os.path.join(out_dir, "q_vew_episodes.png"),
                control_period_s=control_period_s,
            )
        )
    return paths
