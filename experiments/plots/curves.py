"""Learning curves (paper Fig. 5): the mean across seeds with a ±1 std band, and every seed's own.

Reward and success against env steps and wall-clock time; histories as in :mod:`experiments.plots`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter

from experiments import stats
from experiments.plots.common import (
    _color,
    _label,
    _n_seeds,
    _new_figure,
    _ordered,
    _save,
    _steps_label,
    _style,
    _wall_scale,
)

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
