"""The robustness curve: success against the hand-cube friction and the cube mass scales (training
size), one line per variant, MJX solid and MuJoCo's C engine dashed, each point the mean of the
seeds' rates with the seeds' spread."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from experiments.plots.common import _color, _label, _new_figure, _ordered, _save, _style

# The curve's two axes: the condition kind of a robustness row and the axis label.
AXES = {"friction": "hand-cube friction scale", "mass": "cube mass scale"}


def plot_robustness(rows: Sequence[dict], out_path: str | os.PathLike, task: str) -> str | None:
    """``rows``: `experiments.physics_report.robustness_rows` of one task (``kind`` "nominal",
    "friction" or "mass", ``scale``, per-seed ``seed_success`` / ``mujoco_seed_success``).
    The nominal point (scale 1) belongs to both axes. None when no row varies a scale."""
    kinds = [k for k in AXES if any(r["kind"] == k for r in rows)]
    if not kinds:
        return None
    variants = _ordered(sorted({r["variant"] for r in rows}))
    fig = _new_figure(4.2 * len(kinds) + 1.8, 3.8)
    axes = np.atleast_1d(fig.subplots(1, len(kinds), sharey=True))
    for ax, kind in zip(axes, kinds):
        for i, variant in enumerate(variants):
            mine = [r for r in rows if r["variant"] == variant and r["kind"] in (kind, "nominal")]
            mine.sort(key=lambda r: r["scale"])
            for engine, style in (("seed_success", "-o"), ("mujoco_seed_success", "--s")):
                points = [(r["scale"], r[engine]) for r in mine if r.get(engine)]
                if not points:
                    continue
                x = np.array([p[0] for p in points])
                rates = [100.0 * np.asarray(p[1], float) for p in points]
                mean = np.array([r.mean() for r in rates])
                spread = np.array([r.std(ddof=1) if r.size > 1 else 0.0 for r in rates])
                name = "MJX" if engine == "seed_success" else "MuJoCo C"
                ax.errorbar(
                    x,
                    mean,
                    yerr=spread,
                    fmt=style,
                    color=_color(variant, i),
                    markersize=4,
                    capsize=2,
                    linewidth=1.4,
                    label=f"{_label(variant)}, {name}",
                )
        ax.axvline(1.0, color="#999999", linewidth=0.8, linestyle=":")
        ax.set_xscale("log")
        ticks = sorted({r["scale"] for r in rows if r["kind"] in (kind, "nominal")})
        ax.set_xticks(ticks)
        ax.set_xticklabels([f"{t:g}x" for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel(AXES[kind] + " (training: 1x)")
        ax.set_ylim(0, 105)
        _style(ax)
    axes[0].set_ylabel("success [%] (mean of seeds, ±1 std)")
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.suptitle(f"{task}: success under held-out physics, training size", fontsize=10)
    path = _save(fig, out_path)
    return path
