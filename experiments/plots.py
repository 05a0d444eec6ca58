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
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter

from experiments import stats
from experiments.report.paper import (  # one list of names, orders and colours for tables and plots
    TASK_ERROR_LABELS,
    VARIANT_COLORS,
    ordered,
    variant_color,
    variant_label,
)
from experiments.report.paper import TASK_LABELS as _TABLE_TASK_LABELS

__all__ = [
    "VARIANT_COLORS",
    "plot_learning_curves",
    "plot_reward_evolution",
    "plot_outcome_comparison",
    "plot_q_vew_episodes",
    "plot_success_by_size",
    "make_all_plots",
]

# The tables' task names, lower case: plot titles use them mid-sentence.
TASK_LABELS = {task: name.lower() for task, name in _TABLE_TASK_LABELS.items()}
STAGE_NAMES = {1: "approach", 2: "grasp", 3: "lift / carry / rotate"}
STAGE3_BY_TASK = {"lift": "lift", "relocate": "carry", "align": "rotate"}
STAGE_COLORS = {1: "#f2f2f2", 2: "#fdf1dc", 3: "#e3f1e3"}
GATE_KEYS = (
    ("gate/lambda", "λ pre-grasp (dist < d_grasp)", "#5d6d7e"),
    ("gate/mu", "μ graspable (N(G) ≠ 0)", "#af601a"),
    ("gate/nu", "ν grasp forces (Q_vew > 0)", "#1e8449"),
)
METRIC_LABELS = {
    "task_error": "task error",
    "height_error": "height error [m]",
    "dist_obj_hand": "distance to object centre [m]",
    "q_vew": "grasp quality Q_vew",
    "episode_return": "episode return",
    "dropped": "dropped (0/1)",
}
TASK_ERROR_UNITS = {task: f"{name} [{unit}]" for task, (name, unit) in TASK_ERROR_LABELS.items()}

_label = variant_label
_color = variant_color
_ordered = ordered  # variants in the tables' order


def _n_seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, out_path: str | os.PathLike) -> str:
    out_path = os.fspath(out_path)
    os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
    fig.savefig(out_path, format="png")
    return out_path


def _style(ax: Any) -> None:
    ax.grid(True, alpha=0.3, linewidth=0.6)
    ax.spines["top"].set_visible(False)
    ax.spines["right"].set_visible(False)


def _steps_label(x: float, _pos: Any = None) -> str:
    """Tick label for env steps: 0, 500k, 1.5M."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    if abs(x) >= 1e3:
        return f"{x / 1e3:g}k"
    return f"{x:g}"


def _wall_scale(max_seconds: float) -> tuple[float, str]:
    """Divisor and unit so that wall-clock axes read in s, min or h."""
    if max_seconds > 3 * 3600:
        return 3600.0, "h"
    if max_seconds > 180:
        return 60.0, "min"
    return 1.0, "s"


# --------------------------------------------------------------------------------------------------
# Fig. 5: learning curves
# --------------------------------------------------------------------------------------------------


def plot_learning_curves(
    histories_by_variant: Mapping[str, Sequence[Sequence[Mapping[str, Any]]]],
    out_path: str | os.PathLike,
    title: str | None = None,
    return_key: str = "train/episode_return",
    success_key: str = "eval/success",
    success_label: str = "evaluation success [%]",
) -> str:
    """Mean total reward and success rate vs env steps and vs wall-clock time (paper Fig. 5).

    2x2 panels (rows: reward, success; columns: env steps, wall time). One line per variant: the mean
    across seeds on a common grid with a ±1 std band (:func:`experiments.stats.curve_mean_std`;
    seeds contribute only inside their own logged range). The legend gives the seed count.
    """
    fig = _new_figure(12, 7.5)
    axes = fig.subplots(2, 2, sharex="col")
    variants = _ordered(list(histories_by_variant))
    max_wall = 0.0
    for hs in histories_by_variant.values():
        for h in hs:
            x, _ = stats.curve_points(h, "wall_s", "wall_s")
            if x.size:
                max_wall = max(max_wall, float(x[-1]))
    wall_div, wall_unit = _wall_scale(max_wall)
    handles = []
    partial_seen = False
    for i, variant in enumerate(variants):
        histories = [h for h in histories_by_variant[variant] if h]
        color = _color(variant, i)
        plotted = False
        for row, (key, scale) in enumerate(((return_key, 1.0), (success_key, 100.0))):
            for col, (x_key, x_div) in enumerate((("env_steps", 1.0), ("wall_s", wall_div))):
                x, mean, std, n = stats.curve_mean_std(histories, x_key, key)
                if x.size == 0:
                    continue
                ax = axes[row, col]
                full = n == len(histories)
                # Solid where every seed covers x; thin dotted where some seeds have stopped (or not
                # started) logging, since the mean then jumps as seeds drop in or out.
                ax.plot(x / x_div, np.where(full, scale * mean, np.nan), color=color, linewidth=1.8)
                if not full.all():
                    partial = ~full  # and each such point's neighbours, so the dotted line joins up
                    partial = partial | np.r_[partial[1:], False] | np.r_[False, partial[:-1]]
                    ax.plot(
                        x / x_div,
                        np.where(partial, scale * mean, np.nan),
                        color=color,
                        linewidth=1.0,
                        linestyle=":",
                    )
                    partial_seen = True
                band = np.isfinite(std)
                if band.any():
                    ax.fill_between(
                        x / x_div,
                        scale * (mean - std),
                        scale * (mean + std),
                        where=band,
                        color=color,
                        alpha=0.18,
                        linewidth=0,
                    )
                plotted = True
        if plotted:
            handles.append(
                Patch(
                    facecolor=color,
                    alpha=0.7,
                    label=f"{_label(variant)} ({_n_seeds(len(histories))})",
                )
            )
    axes[0, 0].set_ylabel("mean total reward per episode")
    axes[1, 0].set_ylabel(success_label)
    axes[1, 0].set_xlabel("environment steps")
    axes[1, 1].set_xlabel(f"wall-clock time [{wall_unit}]")
    for ax in axes[1]:
        ax.set_ylim(-3, 103)
    for ax in axes.ravel():
        _style(ax)
    axes[1, 0].xaxis.set_major_formatter(FuncFormatter(_steps_label))
    if handles:
        if partial_seen:
            handles.append(
                Line2D([], [], color="gray", linestyle=":", label="not all seeds cover this range")
            )
        axes[0, 0].legend(handles=handles, loc="best", fontsize=9, framealpha=0.85)
    else:
        for ax in axes.ravel():
            ax.text(
                0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, color="gray"
            )
    fig.suptitle(title or "Learning curves (mean ± 1 std across seeds)", fontsize=13)
    return _save(fig, out_path)


def plot_seed_curves(
    histories_by_variant: Mapping[str, Sequence[Sequence[Mapping[str, Any]]]],
    out_path: str | os.PathLike,
    title: str | None = None,
    return_key: str = "train/episode_return",
    success_key: str = "eval/success",
    success_label: str = "evaluation success [%]",
) -> str:
    """Every seed's own curve, one column per variant (reward on top, success below).

    A mean ± std hides bimodal outcomes (some seeds solve the task, others sit on a plateau);
    this figure shows them.
    """
    variants = _ordered(list(histories_by_variant))
    fig = _new_figure(4.2 * max(len(variants), 1), 6.5)
    axes = fig.subplots(2, max(len(variants), 1), sharex=True, sharey="row", squeeze=False)
    for j, variant in enumerate(variants):
        color = _color(variant, j)
        histories = [h for h in histories_by_variant[variant] if h]
        for row, (key, scale) in enumerate(((return_key, 1.0), (success_key, 100.0))):
            ax = axes[row, j]
            for h in histories:
                x, y = stats.curve_points(h, "env_steps", key)
                if x.size:
                    ax.plot(x, scale * y, color=color, alpha=0.6, linewidth=1.2)
            _style(ax)
        axes[0, j].set_title(f"{_label(variant)} ({_n_seeds(len(histories))})", fontsize=11)
        axes[1, j].set_xlabel("environment steps")
        axes[1, j].xaxis.set_major_formatter(FuncFormatter(_steps_label))
        axes[1, j].set_ylim(-3, 103)
    axes[0, 0].set_ylabel("total reward per episode")
    axes[1, 0].set_ylabel(success_label)
    fig.suptitle(title or "Learning curves per seed", fontsize=13)
    return _save(fig, out_path)


# --------------------------------------------------------------------------------------------------
# Fig. 4: reward evolution of one episode
# --------------------------------------------------------------------------------------------------


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, length), ...]`` of consecutive True runs in a 1-D boolean array."""
    spans, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        elif not m and start is not None:
            spans.append((start, i - start))
            start = None
    if start is not None:
        spans.append((start, len(mask) - start))
    return spans


def _stage_name(stage: int, task: str | None) -> str:
    if stage == 3 and task in STAGE3_BY_TASK:
        return STAGE3_BY_TASK[task]
    return STAGE_NAMES.get(stage, "")


def _shade_stages(
    ax: Any, stage: np.ndarray | None, label: bool = False, task: str | None = None
) -> None:
    """Background colour per stage (1 approach, 2 grasp, 3 task); with ``label``, the stage name
    written inside the axes at the bottom of each span."""
    if stage is None or stage.size == 0:
        return
    stage = np.asarray(np.round(np.nan_to_num(stage)), dtype=int)
    for s in sorted(set(stage.tolist())):
        for start, length in _spans(stage == s):
            ax.axvspan(
                start - 0.5,
                start + length - 0.5,
                color=STAGE_COLORS.get(s, "#eeeeee"),
                zorder=0,
                linewidth=0,
            )
            if label and length >= 3:
                ax.text(
                    start + length / 2 - 0.5,
                    0.015,
                    f"stage {s}\n{_stage_name(s, task)}",
                    transform=ax.get_xaxis_transform(),
                    ha="center",
                    va="bottom",
                    fontsize=8,
                    color="#555555",
                )


def _add_time_axis(ax: Any, control_period_s: float) -> None:
    if control_period_s and control_period_s > 0:
        sec = ax.secondary_xaxis(
            "top", functions=(lambda s: s * control_period_s, lambda t: t / control_period_s)
        )
        sec.set_xlabel(f"time [s] (control period {control_period_s:g} s)", fontsize=8)
        sec.tick_params(labelsize=8)


def plot_reward_evolution(
    trace: Mapping[str, Any],
    out_path: str | os.PathLike,
    title: str | None = None,
    control_period_s: float = 0.05,
    task: str | None = None,
) -> str:
    """Reward of one episode, its weighted terms and the hierarchy's conditions (paper Fig. 4).

    Top: the weighted terms ``reward_w/<term>`` stacked (positive terms above zero, penalties below),
    the total ``reward`` as a black line, stages shaded in the background. Bottom: when each
    condition of the hierarchy holds (λ, μ, ν as bars), with the step each first holds marked by a
    dashed line through both panels, as the paper's text reads Fig. 4 ("satisfied after 21 steps").
    """
    reward = np.asarray(trace.get("reward", []), dtype=float)
    term_keys = [
        k for k in trace if k.startswith("reward_w/")
    ]  # the trace's order (the variant's term order)
    terms = {
        k.split("/", 1)[1]: np.nan_to_num(np.asarray(trace[k], dtype=float)) for k in term_keys
    }
    n_steps = max([reward.size] + [v.size for v in terms.values()] + [1])
    steps = np.arange(n_steps)
    stage = np.asarray(trace["stage"], dtype=float) if "stage" in trace else None

    fig = _new_figure(12, 7)
    ax, gx = fig.subplots(2, 1, sharex=True, height_ratios=[3.2, 1])
    _shade_stages(ax, stage, label=True, task=task)
    _shade_stages(gx, stage)

    cmap_colors = [
        "#4c72b0",
        "#dd8452",
        "#55a868",
        "#c44e52",
        "#8172b3",
        "#937860",
        "#da8bc3",
        "#8c8c8c",
        "#ccb974",
        "#64b5cd",
    ]
    pos_base = np.zeros(n_steps)
    neg_base = np.zeros(n_steps)
    for i, (name, values) in enumerate(terms.items()):
        v = np.zeros(n_steps)
        v[: values.size] = values
        color = cmap_colors[i % len(cmap_colors)]
        pos, neg = np.clip(v, 0, None), np.clip(v, None, 0)
        if np.any(pos > 0):
            ax.fill_between(
                steps,
                pos_base,
                pos_base + pos,
                step="mid",
                color=color,
                alpha=0.75,
                linewidth=0,
                label=name,
            )
            pos_base = pos_base + pos
        if np.any(neg < 0):
            ax.fill_between(
                steps,
                neg_base,
                neg_base + neg,
                step="mid",
                color=color,
                alpha=0.75,
                linewidth=0,
                hatch="//" if np.any(pos > 0) else None,
                label=None if np.any(pos > 0) else name,
            )
            neg_base = neg_base + neg
    if reward.size:
        ax.step(
            np.arange(reward.size),
            reward,
            where="mid",
            color="black",
            linewidth=1.6,
            label="total reward",
        )
    ax.axhline(0, color="black", linewidth=0.6)
    ax.set_ylabel("reward per step (weighted terms stacked)")
    _style(ax)
    ax.legend(
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8,
        title="term",
        title_fontsize=8,
        frameon=False,
    )

    first_steps = {}
    for row, (key, label, color) in enumerate(GATE_KEYS):
        y = len(GATE_KEYS) - 1 - row
        if key not in trace:
            gx.text(0.0, y, "  (not logged)", va="center", fontsize=8, color="gray")
            continue
        on = np.asarray(trace[key], dtype=float) > 0.5
        gx.broken_barh(
            [(s - 0.5, n) for s, n in _spans(on)], (y - 0.35, 0.7), facecolors=color, alpha=0.85
        )
        if on.any():
            first = int(np.argmax(on))
            first_steps[key] = first
            for a in (ax, gx):
                a.axvline(first - 0.5, color=color, linestyle="--", linewidth=1.1, zorder=3)
            ax.text(
                first - 0.5,
                0.97 - 0.07 * row,
                f" {label.split(' ')[0]} = 1 from step {first}",
                transform=ax.get_xaxis_transform(),
                color=color,
                fontsize=8,
                va="top",
                ha="left",
                fontweight="bold",
            )
    gx.set_yticks(range(len(GATE_KEYS)))
    gx.set_yticklabels([g[1] for g in reversed(GATE_KEYS)], fontsize=8)
    gx.set_ylim(-0.6, len(GATE_KEYS) - 0.4)
    gx.set_xlabel("control step")
    gx.set_xlim(-0.5, n_steps - 0.5)
    gx.grid(True, axis="x", alpha=0.3)
    for s in ("top", "right"):
        gx.spines[s].set_visible(False)
    _add_time_axis(ax, control_period_s)
    total = float(np.nansum(reward)) if reward.size else math.nan
    fig.suptitle(title or f"Reward evolution of one episode (return {total:.3g})", fontsize=13)
    return _save(fig, out_path)


# --------------------------------------------------------------------------------------------------
# Fig. 6: outcome comparison per variant
# --------------------------------------------------------------------------------------------------


def _pooled(values: Any) -> np.ndarray:
    if isinstance(values, (list, tuple)) and values and np.ndim(values[0]) > 0:
        return stats.finite(np.concatenate([np.asarray(v, dtype=float).ravel() for v in values]))
    return stats.finite(values)


def plot_outcome_comparison(
    values_by_variant: Mapping[str, Mapping[str, Any]],
    out_path: str | os.PathLike,
    metrics: Sequence[str] = ("task_error", "dist_obj_hand", "q_vew"),
    task: str | None = None,
    title: str | None = None,
) -> str:
    """Box plots of per-episode outcomes per variant, one panel per metric (paper Fig. 6 b-d).

    Boxes: quartiles, whiskers 1.5 IQR, outliers as small dots; the white diamond is the mean.
    Episodes are pooled over seeds; NaN values (``q_vew`` of episodes that never grasped) are left out
    and the count of values behind each box is printed under it.
    """
    variants = _ordered(list(values_by_variant))
    metrics = [m for m in metrics if any(m in values_by_variant[v] for v in variants)] or list(
        metrics
    )
    fig = _new_figure(max(4.2 * len(metrics), 6), 4.8)
    axes = np.atleast_1d(fig.subplots(1, len(metrics)))
    for ax, metric in zip(axes, metrics):
        data, labels, colors = [], [], []
        for i, v in enumerate(variants):
            vals = _pooled(values_by_variant[v].get(metric, []))
            data.append(vals)
            labels.append(f"{_label(v)}\n(n={vals.size})")
            colors.append(_color(v, i))
        nonempty = [d if d.size else np.array([np.nan]) for d in data]
        bp = ax.boxplot(
            nonempty,
            patch_artist=True,
            widths=0.6,
            showfliers=True,
            flierprops={"marker": ".", "markersize": 3, "alpha": 0.4},
            medianprops={"color": "black", "linewidth": 1.2},
        )
        for patch, c in zip(bp["boxes"], colors):
            patch.set_facecolor(c)
            patch.set_alpha(0.55)
            patch.set_edgecolor(c)
        means = [float(d.mean()) if d.size else np.nan for d in data]
        ax.scatter(
            np.arange(1, len(data) + 1),
            means,
            marker="D",
            s=28,
            color="white",
            edgecolor="black",
            zorder=4,
            label="mean",
        )
        ax.set_xticks(np.arange(1, len(data) + 1))
        ax.set_xticklabels(labels, fontsize=9)
        ylabel = (
            TASK_ERROR_UNITS.get(task or "", "task error")
            if metric == "task_error"
            else METRIC_LABELS.get(metric, metric)
        )
        ax.set_ylabel(ylabel)
        ax.set_title(ylabel.split(" [")[0], fontsize=11)
        _style(ax)
        ax.grid(False, axis="x")
    axes[0].legend(loc="best", fontsize=8)
    task_txt = f" — {TASK_LABELS.get(task, task)}" if task else ""
    fig.suptitle(
        title or f"Outcomes per reward variant{task_txt} (episodes pooled over seeds)", fontsize=13
    )
    return _save(fig, out_path)


# --------------------------------------------------------------------------------------------------
# Fig. 7: Q_vew over an episode, per task
# --------------------------------------------------------------------------------------------------


def _is_trace(obj: Any) -> bool:
    return isinstance(obj, Mapping) and ("q_vew" in obj or "reward" in obj)


def plot_q_vew_episodes(
    traces_by_task: Mapping[str, Any],
    out_path: str | os.PathLike,
    control_period_s: float = 0.05,
    title: str | None = None,
) -> str:
    """Grasp quality Q_vew over one episode, one panel per task (paper Fig. 7).

    ``traces_by_task`` is ``{task: trace}`` (one policy per task, stages shaded) or
    ``{task: {variant: trace}}`` (one line per variant, stages of the first variant shaded). Steps
    where Q_vew is NaN (no grasp) show as gaps. Paper Fig. 7 reads it for how steady the grasp stays
    through carrying / rotating.
    """
    tasks = list(traces_by_task)
    fig = _new_figure(12, 2.9 * max(len(tasks), 1) + 0.6)
    axes = np.atleast_1d(fig.subplots(max(len(tasks), 1), 1, squeeze=False)[:, 0])
    for ax, task in zip(axes, tasks):
        entry = traces_by_task[task]
        by_variant = {"": entry} if _is_trace(entry) else dict(entry)
        first = next(iter(by_variant.values()), None)
        if first is not None and "stage" in first:
            _shade_stages(ax, np.asarray(first["stage"], dtype=float), label=True, task=task)
        n_max = 1
        for i, (variant, trace) in enumerate(by_variant.items()):
            q = np.asarray(trace.get("q_vew", []), dtype=float)
            n_max = max(n_max, q.size)
            color = _color(variant, i) if variant else "#1f5fbf"
            ax.plot(
                np.arange(q.size),
                q,
                color=color,
                linewidth=1.6,
                label=_label(variant) if variant else "Q_vew",
            )
        ax.set_xlim(-0.5, n_max - 0.5)
        ax.set_ylabel("Q_vew")
        ax.set_title(TASK_LABELS.get(task, task), fontsize=11, loc="left")
        _style(ax)
        if any(by_variant):
            ax.legend(loc="best", fontsize=8)
        ax.set_ylim(bottom=0)
        ax.margins(y=0.15)
    axes[-1].set_xlabel("control step")
    if len(axes):
        _add_time_axis(axes[0], control_period_s)
    fig.suptitle(title or "Grasp quality Q_vew over one episode", fontsize=13)
    return _save(fig, out_path)


# --------------------------------------------------------------------------------------------------
# Table II as a figure: success per cube size
# --------------------------------------------------------------------------------------------------


def plot_success_by_size(
    success_by_size: Mapping[str, Mapping[str, Sequence[Any]]],
    out_path: str | os.PathLike,
    paper: Mapping[str, Mapping[str, float]] | None = None,
    title: str | None = None,
    training_side: float | None = None,
) -> str:
    """Success rate per cube size and variant: bars = mean of per-seed rates, error bars ±1 std across
    seeds, dots = individual seeds, black outlined ticks = the paper's Table II (``{size: {variant: %}}``).
    ``training_side`` [m], where given, is named in the axis label."""
    from experiments.report import size_sort_key  # local: keeps plotting importable on its own

    variants = _ordered(list(success_by_size))
    sizes = sorted({s for v in variants for s in success_by_size[v]}, key=size_sort_key)
    fig = _new_figure(max(7, 1.7 * len(sizes) + 3), 4.6)
    ax = fig.subplots()
    width = 0.8 / max(len(variants), 1)
    paper_drawn = False
    for i, v in enumerate(variants):
        color = _color(v, i)
        for j, size in enumerate(sizes):
            per_seed = success_by_size[v].get(size)
            if not per_seed:
                continue
            rates = np.array(
                [100.0 * stats.finite(x).mean() for x in per_seed if stats.finite(x).size]
            )
            if rates.size == 0:
                continue
            x = j - 0.4 + width * (i + 0.5)
            err = rates.std(ddof=1) if rates.size > 1 else 0.0
            ax.bar(
                x,
                rates.mean(),
                width * 0.92,
                color=color,
                alpha=0.75,
                yerr=err,
                capsize=3,
                ecolor="#333333",
                label=f"{_label(v)} ({_n_seeds(rates.size)})",
            )
            ax.scatter(np.full(rates.size, x), rates, s=9, color="black", alpha=0.5, zorder=3)
            pv = (paper or {}).get(size, {}).get(v) if paper else None
            if pv is not None:
                ax.hlines(
                    pv,
                    x - width * 0.45,
                    x + width * 0.45,
                    colors="black",
                    linewidth=2.2,
                    zorder=4,
                    label=None if paper_drawn else "paper (Table II)",
                )
                paper_drawn = True
    handles, labels = ax.get_legend_handles_labels()
    seen: dict[str, Any] = {}
    for h, l in sorted(zip(handles, labels), key=lambda hl: hl[1].startswith("paper")):
        seen.setdefault(l, h)
    ax.legend(
        seen.values(),
        seen.keys(),
        fontsize=8,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        frameon=False,
    )
    ax.set_xticks(range(len(sizes)))
    ax.set_xticklabels(
        [f"{s}\n(training)" if size_sort_key(s)[:2] == (0, 0.0) else s for s in sizes]
    )
    side = f" ({training_side} m)" if training_side is not None else ""
    ax.set_xlabel(f"cube side relative to the training size{side}")
    ax.set_ylabel("success [%]")
    ax.set_ylim(0, 105)
    _style(ax)
    ax.grid(False, axis="x")
    fig.suptitle(
        title or "Success per cube size (mean ± std across seeds; dots: seeds)", fontsize=12
    )
    return _save(fig, out_path)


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
