"""The README's lift table from a results folder, every number read from its ``summary.json``
and ``physics_summary.json``:

    python -m experiments.report.readme_table results/2026-12-25-study-lift-h200

prints the markdown table that the README's Results section shows (success per cube size, the C
engine beside MJX, held-out physics, env steps to 50 % training success, the paper's Table II).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiments.report.formatting import DASH, fmt_big, table
from experiments.report.paper import PAPER_NUMBERS, ordered, variant_label

SHORT_LABELS = {"pghrl_pbrs": "PBRS (ours)"}  # the README's column names
PAPER_VARIANTS = ("pghrl", "linear", "task_only")
PAPER_HEADER = "paper: PG-H-RL / Linear / Task Only"  # Table II, PAPER_VARIANTS in turn
ROBUSTNESS = ("friction=0.5", "friction=2", "mass=3")


def _pct(x) -> str:
    return f"{float(x):.1f}"


def lift_table(folder: Path) -> list[str]:
    """The table's markdown lines (then a blank line); ValueError for a folder without lift."""
    summary = json.loads((folder / "summary.json").read_text())
    lift = summary.get("tasks", {}).get("lift")
    if lift is None:
        raise ValueError(f"{folder}/summary.json has no lift task")
    physics = json.loads((folder / "physics_summary.json").read_text())
    variants = ordered(lift["variants"])
    success = lift["success"]
    sizes = lambda names, v: " / ".join(_pct(success[s][v]["mean"]) for s in names)  # noqa: E731
    engine = {r["variant"]: r for r in physics["engine"] if r["task"] == "lift"}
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
        [
            f"MuJoCo's C engine (MJX), same {engine[variants[0]]['episodes']} episodes",
            *[
                f"{_pct(100 * engine[v]['mujoco'])} ({_pct(100 * engine[v]['mjx'])})"
                for v in variants
            ],
            DASH,
        ],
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
    labels = [SHORT_LABELS.get(v, variant_label(v)) for v in variants]
    return table(["lift", *labels, PAPER_HEADER], rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folder", type=Path, help="a results folder with summary.json")
    args = p.parse_args(argv)
    try:
        lines = lift_table(args.folder)
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {args.folder}: {exc}", file=sys.stderr)
        return 2
    print("\n".join(lines).rstrip())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
