"""Rendering ``summary.md`` from the summary data, one function per section.

:func:`render_markdown` takes :func:`experiments.report.build_summary`'s output and lays out what
a reader came for first: the outcome (the verdict sentences), then per task the paper's tables
(:mod:`~experiments.report.tables`) and the training tables
(:mod:`~experiments.report.training_tables`), then the figures; after them how to read the
tables (method notes), and last the run's configuration.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from typing import Any

from experiments.report.formatting import table
from experiments.report.paper import SIGNIFICANCE_LEVEL, TASK_LABELS, variant_label
from experiments.report.tables import (
    anova_table,
    best_run_table,
    chi_square_table,
    metrics_table,
    success_table,
)
from experiments.report.training_tables import (
    learning_efficiency_section,
    per_seed_section,
    training_runs_section,
)

HOW_TO_READ = """\
## How to read this

* **Cells** `m ± s (k/n)`: `m` is the mean over training seeds of each seed's mean over its evaluation
  episodes, `± s` the standard deviation (ddof=1) across seeds (absent with one seed), `k/n` the
  seeds / episodes behind it. Where shown, `[e]` is the standard deviation over the pooled episodes.
  Success rates are in percent.
* **Q_vew** is averaged over an episode's grasping steps; episodes that never grasped have no Q_vew
  and are left out (`n` counts grasped episodes only), so a variant that rarely grasps can still
  show a high Q_vew: read it together with success and drop rate.
* **p-values**: bold means p < {alpha}. Success rates are compared with the N-1 chi-square test on
  counts pooled over seeds and episodes (the paper's Table V); continuous metrics with one-way ANOVA
  on pooled episodes (Table IV). Pooling treats episodes of one policy as independent, which
  overstates significance when seeds differ, so Table IV also gives the ANOVA on per-seed means.
  Comparisons are the paper's: {ref} against each other variant.
* **Best run** (Table VI) is the seed with the highest training-size success, reported on the same
  episodes it was selected on: a ceiling, not an expected result. Its `[std]` is over episodes.
* **Learning efficiency**: first logged point of the success curve that reaches the level (the
  curve is deterministic evaluation, or the training episodes' success where the sweep ran no
  evaluation during training; the section says which), averaged over the seeds that reached it
  (`r/n` reached); `not reached` when none did. Resolution is the logging interval.
* **Paper** columns are the numbers printed in the paper (MuJoCo HAPTIX, MATLAB TD3, one MICO),
  for orientation; the simulator, the trainer and the episode counts differ, so only the ordering
  and rough size of the gaps are comparable. `–` = no data.
"""

#: The method notes' heading: sections added to a written summary go before it.
METHOD_NOTES_HEADING = HOW_TO_READ.splitlines()[0]

Lines = list[str]


# --------------------------------------------------------------------------------------------------
# Outcome, figures, method notes, configuration
# --------------------------------------------------------------------------------------------------


def outcome_lines(summary: Mapping[str, Any]) -> Lines:
    """The verdict sentences, one bullet per task."""
    lines = ["## Outcome", ""]
    if not summary["headline"]:
        lines += ["No cells with evaluation data were given.", ""]
    for h in summary["headline"]:
        lines += [f"* {h['statement']}"]
    return lines + [""]


def figures_lines(figures: Sequence[str]) -> Lines:
    """The figures, embedded by their relative paths."""
    if not figures:
        return []
    lines = ["## Figures", ""]
    for fig in figures:
        lines += [f"![{os.path.basename(fig)}]({fig})", ""]
    return lines


def how_to_read_lines(summary: Mapping[str, Any]) -> Lines:
    """The method notes: what a cell, a p-value, the best run and the paper columns mean."""
    alpha = summary.get("significance_level", SIGNIFICANCE_LEVEL)
    ref_names = sorted({t["reference"] for t in summary["tasks"].values() if t.get("reference")})
    ref = ", ".join(variant_label(r) for r in ref_names) or "the reference variant"
    return [HOW_TO_READ.format(alpha=alpha, ref=ref), ""]


def _config_lines(config: Mapping[str, Any]) -> Lines:
    if not config:
        return ["(no configuration given)", ""]
    flat: list[tuple[str, Any]] = []

    def walk(prefix: str, node: Any) -> None:
        if isinstance(node, Mapping) and node:
            for k, v in node.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            flat.append((prefix, node))

    walk("", config)
    from pghrl_jax.files import jsonable  # here, not at the top: importing the report needs no jax

    rows = []
    for key, value in flat:
        text = json.dumps(jsonable(value, strict=True)) if not isinstance(value, str) else value
        if len(text) > 100:
            text = text[:97] + "..."
        rows.append([f"`{key}`", text.replace("|", "\\|")])
    return table(["setting", "value"], rows)


def config_lines(summary: Mapping[str, Any]) -> Lines:
    """The run's configuration as a flat ``setting | value`` table."""
    return ["## Run configuration", ""] + _config_lines(summary.get("config") or {})


def _curve_source(summary: Mapping[str, Any]) -> str:
    """What the success curves are: evaluation during training, or the training episodes."""
    sweep_cfg = (summary.get("config") or {}).get("sweep", {})
    return (
        "the training episodes' own success (exploration noise on; no evaluation during training)"
        if sweep_cfg.get("eval_every_env_steps") == 0
        else "deterministic evaluation during training"
    )


# --------------------------------------------------------------------------------------------------
# The document
# --------------------------------------------------------------------------------------------------


def task_section(task: str, t: Mapping[str, Any], tp: Mapping[str, Any], source: str) -> Lines:
    """One task's tables, in the paper's order."""
    lines = [f"## {TASK_LABELS.get(task, task)}", ""]
    lines += [
        "Seeds per variant: "
        + ", ".join(f"{variant_label(v)} {n}" for v, n in t["n_cells"].items())
        + ".",
        "",
    ]
    lines += success_table(t, tp, "success")
    lines += success_table(t, tp, "success_strict")
    lines += chi_square_table(t, tp)
    lines += metrics_table(task, t, tp)
    lines += anova_table(task, t, tp)
    lines += best_run_table(task, t, tp)
    lines += learning_efficiency_section(t, source)
    lines += per_seed_section(t, source)
    lines += training_runs_section(t)
    return lines


def render_markdown(summary: Mapping[str, Any], figures: Sequence[str] = ()) -> str:
    """``summary.md`` text from :func:`build_summary`'s output; ``figures`` are relative PNG paths to embed."""
    paper = summary.get("paper") or {}
    source = _curve_source(summary)
    sections = [outcome_lines(summary)]
    for task, t in summary["tasks"].items():
        tp = paper.get(task, {}) if isinstance(paper, Mapping) else {}
        sections.append(task_section(task, t, tp, source))
    sections += [figures_lines(figures), how_to_read_lines(summary), config_lines(summary)]
    lines = ["# Reward-variant sweep: summary", ""]
    for section in sections:
        if section and lines[-1] != "":  # a blank line before every heading
            lines.append("")
        lines += section
    return "\n".join(lines).rstrip() + "\n"
