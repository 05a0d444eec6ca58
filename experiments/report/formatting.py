"""Values as the summary writes them: table cells of ``summary.md``.

Numbers to significant figures, p-values, large counts (``12.3k``, ``6M``), the ``mean ± std
[std over episodes] (seeds/episodes)`` cells and markdown tables. ``summary.json``'s strict JSON
(NaN and infinities as null) is ``pghrl_jax.files.jsonable(..., strict=True)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from experiments.report.paper import SIGNIFICANCE_LEVEL

DASH = "–"


def finite(x: Any) -> bool:
    """Whether ``x`` is a finite number (None, NaN, infinities and non-numbers are not)."""
    return (
        x is not None
        and isinstance(x, (int, float, np.floating, np.integer))
        and math.isfinite(float(x))
    )


def fmt(x: Any, digits: int = 4) -> str:
    """Significant-figure format; NaN/None as a dash."""
    if not finite(x):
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


def fmt_p_marked(p: Any) -> str:
    """:func:`fmt_p`, in bold where significant."""
    text = fmt_p(p)
    return f"**{text}**" if finite(p) and float(p) < SIGNIFICANCE_LEVEL else text


def fmt_big(x: Any) -> str:
    """Counts and seconds: 3 significant figures with k / M."""
    if not finite(x):
        return DASH
    x = float(x)
    if abs(x) >= 1e6:
        return f"{x / 1e6:.3g}M"
    if abs(x) >= 1e3:
        return f"{x / 1e3:.3g}k"
    return f"{x:.3g}"


def fmt_seed_cell(
    entry: Mapping[str, Any] | None,
    digits: int = 4,
    with_episode_std: bool = True,
    with_counts: bool = True,
) -> str:
    """``mean ± std_seeds [std_episodes] (seeds/episodes)`` from a :func:`stats.seed_stats` entry."""
    if not entry or entry.get("n_episodes", 0) == 0:
        return DASH
    text = fmt(entry["mean"], digits)
    if finite(entry["std_seeds"]):
        text += f" ± {fmt(entry['std_seeds'], 2)}"
    if with_episode_std:
        text += f" [{fmt(entry['std_episodes'], 2)}]"
    if with_counts:
        text += f" ({entry['n_seeds']}/{entry['n_episodes']})"
    return text


def fmt_success_cell(entry: Mapping[str, Any] | None) -> str:
    """``mean ± std_seeds (seeds/episodes)`` of a success entry, in percent to one decimal."""
    if not entry or entry.get("episodes", 0) == 0:
        return DASH
    text = f"{entry['mean']:.1f}"
    if finite(entry["std_seeds"]):
        text += f" ± {entry['std_seeds']:.1f}"
    return text + f" ({entry['n_seeds']}/{entry['episodes']})"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A markdown table's lines, then a blank line."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return lines + [""]
