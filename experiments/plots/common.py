"""What every figure of :mod:`experiments.plots` shares: the figure, its axes' style, saving.

A figure is a ``matplotlib.figure.Figure`` on its own Agg canvas (no pyplot: no global figure state,
no display). Tick labels for env steps, the unit of a wall-clock axis, and the tables' variant
order, labels and colours (:mod:`experiments.report.paper`).
"""

from __future__ import annotations

import os
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from experiments.report.paper import TASK_LABELS as _TABLE_TASK_LABELS
from experiments.report.paper import (  # one list of names, orders and colours for tables and plots
    ordered,
    variant_color,
    variant_label,
)

# The tables' task names, lower case: plot titles use them mid-sentence.
TASK_LABELS = {task: name.lower() for task, name in _TABLE_TASK_LABELS.items()}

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
