"""The README's results tables from a results folder, every number read from its ``summary.json``
and ``physics_summary.json``:

    python -m experiments.report.readme_table results/2026-12-25-study-gpu

prints the markdown tables that the README's Results section shows: lift (success per cube size,
the C engine beside MJX, held-out physics, env steps to 50 % training success, the paper's Table
II), then each fine-tuned task the folder holds (success, per-seed range, task error, the C
engine, the env steps trained, the paper's best runs of Table VI).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiments.report.formatting import DASH, fmt_big, table
from experiments.report.paper import PAPER_NUMBERS, TASK_ERROR_LABELS, ordered, variant_label

SHORT_LABELS = {"pghrl_pbrs": "PBRS (ours)"}  # the README's column names
PAPER_VARIANTS = ("pghrl", "linear", "task_only")
PAPER_HEADER = "paper: PG-H-RL / Linear / Task Only"  # Table II, PAPER_VARIANTS in turn
PAPER_BEST_HEADER = "paper, best run: PG-H-RL / Linear / Task Only"  # Table VI
ROBUSTNESS = ("friction=0.5", "friction=2", "mass=3")


def _pct(x) -> str:
    return f"{float(x):.1f}"


def _cells(summary: dict, task: str) -> dict:
    """``task``'s part of a summary; ValueError when the folder has none."""
    cells = summary.get("tasks", {}).get(task)
    if cells is None:
        raise ValueError(f"summary.json has no {task} task")
    return cells


def _engine_row(physics: dict, task: str, variants: list[str]) -> list[str]:
    """The C engine's success beside MJX's on the same episodes, per variant."""
    engine = {r["variant"]: r for r in physics["engine"] if r["task"] == task}
    return [
        f"MuJoCo's C engine (MJX), same {engine[variants[0]]['episodes']} episodes",
        *[f"{_pct(100 * engine[v]['mujoco'])} ({_pct(100 * engine[v]['mjx'])})" for v in variants],
        DASH,
    ]


def _labels(variants: list[str]) -> list[str]:
    return [SHORT_LABELS.get(v, variant_label(v)) for v in variants]


def lift_table(summary: dict, physics: dict) -> list[str]:
    """The lift table's markdown lines (then a blank line); ValueError for a folder without lift."""
    lift = _cells(summary, "lift")
    variants = ordered(lift["variants"])
    success = lift["success"]
    sizes = lambda names, v: " / ".join(_pct(success[s][v]["mean"]) for s in names)  # noqa: E731
    robust = {
        (r["variant"], r["physics"]): r["success"]
        for r in physics["robustness"]
        if r["task"] == "lift"
    }
    reach = lift["learning_efficiency"]
    paper = PAPER_NUMBERS["lift"]["success_by_size"]
    paper_sizes = "; ".join(
        " / ".join(str(paper[s][v]) for s in ("-5%", "0%", "+5%")) for v in PAPER_VARIANTS
    )
    rows = [
        ["cube -5 / 0 / +5 %", *[sizes(("-5%", "0%", "+5%"), v) for v in variants], paper_sizes],
        [
            "cube -15 / +15 % (never trained on)",
            *[sizes(("-15%", "+15%"), v) for v in variants],
            DASH,
        ],
        _engine_row(physics, "lift", variants),
        [
            "friction 0.5x / 2x, mass 3x (MJX)",
            *[" / ".join(_pct(100 * robust[(v, c)]) for c in ROBUSTNESS) for v in variants],
            DASH,
        ],
        [
            "env steps to 50 % training success",
            *[fmt_big(reach[v]["success_50"]["env_steps"]["mean"]) for v in variants],
            DASH,
        ],
    ]
    return table(["lift", *_labels(variants), PAPER_HEADER], rows)


def finetune_table(summary: dict, physics: dict, task: str) -> list[str]:
    """``task``'s (relocate, align) table lines (then a blank line); ValueError without it."""
    cells = _cells(summary, task)
    variants = ordered(cells["variants"])
    success = cells["success"]["0%"]
    runs = cells["training_runs"]
    name, unit = TASK_ERROR_LABELS[task]
    scale, unit = (100.0, "cm") if unit == "m" else (1.0, unit)
    error = cells["metrics"]["task_error"]
    best = PAPER_NUMBERS[task]["best_run"]
    paper_best = " / ".join(
        str(best[v]["success"]) if best.get(v) else DASH for v in PAPER_VARIANTS
    )

    def trained(v: str) -> str:
        r = runs[v]
        cut = " (time cap)" if r.get("capped") else ""
        return f"{fmt_big(r['env_steps'])} of {fmt_big(r['budget_env_steps'])}{cut}"

    rows = [
        ["success at the training size", *[_pct(success[v]["mean"]) for v in variants], paper_best],
        [
            "seeds, lowest-highest",
            *[
                f"{_pct(min(success[v]['seed_means']))}-{_pct(max(success[v]['seed_means']))}"
                for v in variants
            ],
            DASH,
        ],
        [f"{name}, {unit}", *[f"{scale * error[v]['mean']:.1f}" for v in variants], DASH],
        _engine_row(physics, task, variants),
        ["env steps per seed", *[trained(v) for v in variants], DASH],
    ]
    return table([task, *_labels(variants), PAPER_BEST_HEADER], rows)


def readme_tables(folder: Path) -> list[str]:
    """Lift's table, then those of the fine-tuned tasks the folder's summary holds."""
    summary = json.loads((folder / "summary.json").read_text())
    physics = json.loads((folder / "physics_summary.json").read_text())
    lines = lift_table(summary, physics)
    for task in ("relocate", "align"):
        if task in summary.get("tasks", {}):
            lines += finetune_table(summary, physics, task)
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folder", type=Path, help="a results folder with summary.json")
    args = p.parse_args(argv)
    try:
        lines = readme_tables(args.folder)
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {args.folder}: {exc}", file=sys.stderr)
        return 2
    print("\n".join(lines).rstrip())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
