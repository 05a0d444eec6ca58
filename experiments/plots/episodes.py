"""One episode over time: its reward and the hierarchy's conditions (paper Fig. 4), and the grasp
quality Q_vew per task (paper Fig. 7).

Stages shaded in the background (1 approach, 2 grasp, 3 the task's own), a time axis in seconds
above the control steps; traces as in :mod:`experiments.plots`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from experiments.plots.common import TASK_LABELS, _color, _label, _new_figure, _save, _style

STAGE_NAMES = {1: "approach", 2: "grasp", 3: "lift / carry / rotate"}
STAGE3_BY_TASK = {"lift": "lift", "relocate": "carry", "align": "rotate"}
STAGE_COLORS = {1: "#f2f2f2", 2: "#fdf1dc", 3: "#e3f1e3"}
GATE_KEYS = (
    ("gate/lambda", "λ pre-grasp (dist < d_grasp)", "#5d6d7e"),
    ("gate/mu", "μ graspable (N(G) ≠ 0)", "#af601a"),
    ("gate/nu", "ν grasp forces (Q_vew > 0)", "#1e8449"),
)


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
