"""Cells, the report's input: normalising the forms a caller may pass, and grouping them.

A cell is one trained (task, variant, seed) with its per-episode evaluation and learning curve;
the package docstring (:mod:`experiments.report`) describes the shapes accepted.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from experiments.report.paper import TASK_ORDER, TRAINING_SIZE, VARIANT_ORDER, ordered

#: Per-episode metrics an evaluation may hold; an ``eval`` keyed by them has no size level.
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


def size_sort_key(label: str) -> tuple[int, float, str]:
    """Sort key for cube-size labels: numeric percentages ("-15%", "0%", "+5%") in order, then others."""
    text = str(label).strip()
    if text.lower() in ("original", "train", "training", "nominal"):
        return (0, 0.0, text)
    try:
        return (0, float(text.rstrip("%").replace("+", "")), text)
    except ValueError:
        return (1, 0.0, text)


def is_training_size(label: str) -> bool:
    """Whether a cube-size label names the training size ("0%", "original", ...)."""
    key = size_sort_key(label)
    return key[0] == 0 and key[1] == 0.0


def _as_list(
    cells: Iterable[Mapping[str, Any]] | Mapping[tuple, Mapping[str, Any]],
) -> list[dict[str, Any]]:
    """The list form of ``cells``: a ``{(task, variant, seed): {...}}`` mapping unrolled."""
    if not isinstance(cells, Mapping):
        return [dict(c) for c in cells]
    items = []
    for key, value in cells.items():
        task, variant, seed = key
        items.append({"task": task, "variant": variant, "seed": seed, **dict(value)})
    return items


def _eval_arrays(evaluation: Mapping[str, Any]) -> dict[str, dict[str, np.ndarray]]:
    """``{size: {metric: 1-D float array}}``; an ``eval`` without a size level is filed under "0%"."""
    if any(k in METRIC_KEYS for k in evaluation):
        evaluation = {TRAINING_SIZE: evaluation}
    return {
        str(size): {str(m): np.asarray(v, dtype=float).ravel() for m, v in (metrics or {}).items()}
        for size, metrics in evaluation.items()
    }


def normalize_cells(
    cells: Iterable[Mapping[str, Any]] | Mapping[tuple, Mapping[str, Any]],
) -> list[dict[str, Any]]:
    """Cells as a list of ``{"task", "variant", "seed", "eval": {size: {metric: ndarray}}, "history"}``.

    Accepts the list form or a ``{(task, variant, seed): {...}}`` mapping (see the package
    docstring); per-episode values become 1-D float arrays; an ``eval`` without a size level is
    filed under "0%".
    """
    return [
        {
            "task": str(cell["task"]),
            "variant": str(cell["variant"]),
            "seed": int(cell["seed"]),
            "eval": _eval_arrays(cell.get("eval") or {}),
            "history": list(cell.get("history") or []),
            "training": dict(cell.get("training") or {}),
            "linked_from": cell.get("linked_from"),  # another folder's cell: another run
        }
        for cell in _as_list(cells)
    ]


def group_cells(cells: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """``{task: {variant: [cell, ...sorted by seed]}}`` with tasks and variants in the paper's order."""
    cells = normalize_cells(cells)
    grouped: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for task in ordered((c["task"] for c in cells), TASK_ORDER):
        task_cells = [c for c in cells if c["task"] == task]
        grouped[task] = {}
        for variant in ordered((c["variant"] for c in task_cells), VARIANT_ORDER):
            grouped[task][variant] = sorted(
                (c for c in task_cells if c["variant"] == variant), key=lambda c: c["seed"]
            )
    return grouped


def per_seed(cells: Sequence[Mapping[str, Any]], size: str, metric: str) -> list[np.ndarray]:
    """The metric's per-episode array of each seed that has it at this size."""
    return [
        c["eval"][size][metric] for c in cells if size in c["eval"] and metric in c["eval"][size]
    ]
