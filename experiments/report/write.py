"""Writing the summary files: ``summary.md`` and ``summary.json`` in a results folder."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from experiments.report.formatting import jsonable
from experiments.report.markdown import render_markdown
from experiments.report.summary import build_summary


def write_summary(
    results_dir: str | os.PathLike,
    cells: Iterable[Mapping[str, Any]] | Mapping[tuple, Mapping[str, Any]],
    paper_numbers: Mapping[str, Any] | None = None,
    config: Mapping[str, Any] | None = None,
    figures: Sequence[str] = (),
) -> tuple[str, str]:
    """Write ``summary.md`` and ``summary.json`` into ``results_dir``; returns their paths.

    ``paper_numbers`` defaults to :data:`PAPER_NUMBERS` (pass ``{}`` to leave the paper columns out);
    ``config`` is the run's configuration, shown as a table and stored in the JSON; ``figures`` are
    PNG paths relative to ``results_dir`` to embed at the end of the markdown. The JSON is strict
    (NaN written as null).
    """
    os.makedirs(results_dir, exist_ok=True)
    summary = build_summary(cells, paper_numbers, config)
    md_path = os.path.join(results_dir, "summary.md")
    json_path = os.path.join(results_dir, "summary.json")
    with open(md_path, "w", encoding="utf-8") as f:
        f.write(render_markdown(summary, figures))
    with open(json_path, "w", encoding="utf-8") as f:
        json.dump(jsonable(summary), f, indent=2, allow_nan=False)
        f.write("\n")
    return md_path, json_path
