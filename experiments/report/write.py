"""Writing the summary files: ``summary.md`` and ``summary.json`` in a results folder."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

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
    # Here, not at the top: importing the report needs no jax (pghrl_jax sets jax up).
    from pghrl_jax.files import jsonable, write_atomically

    os.makedirs(results_dir, exist_ok=True)
    summary = build_summary(cells, paper_numbers, config)
    md_path = os.path.join(results_dir, "summary.md")
    json_path = os.path.join(results_dir, "summary.json")
    write_atomically(md_path, render_markdown(summary, figures))
    text = json.dumps(jsonable(summary, strict=True), indent=2, allow_nan=False)
    write_atomically(json_path, text + "\n")
    return md_path, json_path
