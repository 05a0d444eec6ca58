"""Outcomes per reward variant: per-episode values as box plots (paper Fig. 6 b-d), and success
per cube size against the paper's Table II.

Episodes pooled over seeds for the boxes; per-seed rates for the bars. Inputs as in
:mod:`experiments.plots`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from experiments import stats
from experiments.plots.common import (
    TASK_LABELS,
    _color,
    _label,
    _n_seeds,
    _new_figure,
    _ordered,
    _save,
    _style,
)
from experiments.report.paper import TASK_ERROR_LABELS

METRIC_LABELS = {
    "task_error": "task error",
    "height_error": "height error [m]",
    "dist_obj_hand": "distance to object centre [m]",
    "q_vew": "grasp quality Q_vew",
    "episode_return": "episode return",
    "dropped": "dropped (0/1)",
}
TASK_ERROR_UNITS = {task: f"{name} [{unit}]" for task, (name, unit) in TASK_ERROR_LABELS.items()}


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
