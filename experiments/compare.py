"""Compare finished cells of one task from any results folders: ``python -m experiments.compare``.

A sweep's summary tests its variants against each other inside one folder. Claims across runs
(a cell retrained on another card, a variant against a baseline trained in another run) need
the same tests on cells from different folders; this command makes them from the cells' own
``eval.json`` and writes what it found, so a number quoted in the README has a file behind it.

    python -m experiments.compare results/2026-12-lift-squeeze-h200/lift/pghrl_squeeze \
        results/2026-12-refit-and-squeeze-h100/lift/pghrl_squeeze \
        --json results/comparisons/squeeze_lift_runs.json

The first cell is compared with each of the others, at every cube size both were evaluated at,
and under every physics check both have (``eval_mujoco.json``: the same episodes in MJX and in
MuJoCo's C engine; ``eval_heldout.json``: held-out friction or mass, in MJX): success pooled
over episodes (N-1 chi-square, the paper's test) and the per-seed success rates (one-way ANOVA
on seed means: the test to read between runs, where the seed is what varies).

Cells joined by ``+`` form one group whose seeds are all of theirs, for one configuration run
from several starts in separate folders (e.g. fine-tuning from two seeds of a clone):

    python -m experiments.compare runs/a/relocate/pghrl+runs/b/relocate/pghrl \
        runs/c/relocate/task_only+runs/d/relocate/task_only
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments import stats, validate
from experiments.common import from_json_values
from experiments.report import fmt_p


def physics_conditions(path: Path) -> dict[str, list[np.ndarray]]:
    """Per-seed success under a cell's physics checks, keyed by condition: ``C engine`` and
    ``MJX (C-engine episodes)`` from ``eval_mujoco.json`` (and ``C engine <spec>`` per held-out
    physics it ran), ``MJX <spec>`` per condition of the robustness curve (eval_heldout.json)."""
    out: dict[str, list[np.ndarray]] = {}
    seeds = lambda per_seed: [_success(per_seed[s]) for s in per_seed]  # noqa: E731
    if (path / "eval_mujoco.json").exists():
        check = validate.read_json(
            path / "eval_mujoco.json",
            validate.EVAL_MUJOCO_JSON,
            "a C-engine check (eval_mujoco.json)",
        )
        out["C engine"] = seeds(check["physics"]["mujoco"])
        out["MJX (C-engine episodes)"] = seeds(check["physics"]["mjx"])
        for spec, record in check.get("heldout", {}).items():
            out[f"C engine {spec}"] = seeds(record["physics"]["mujoco"])
    if (path / "eval_heldout.json").exists():
        heldout = validate.read_json(
            path / "eval_heldout.json",
            validate.EVAL_HELDOUT_JSON,
            "a held-out physics check (eval_heldout.json)",
        )
        for spec, per_seed in heldout.items():
            out[f"MJX {spec}"] = seeds(per_seed)
    return out


def _success(entry: dict) -> np.ndarray:
    return from_json_values(entry["success"])


def load_cell(path: Path) -> dict[str, Any]:
    """A finished cell's per-seed success per size and physics check, and what ran (from
    ``done.json``)."""
    if not (path / "eval.json").exists():
        raise ValueError(
            f"{path} is not a finished cell (no eval.json): give <folder>/<task>/<variant>"
        )
    evals = validate.read_json(path / "eval.json", validate.EVAL_JSON, "a cell's eval.json")
    done = (
        validate.read_json(path / "done.json", validate.DONE_JSON, "a cell's done.json")
        if (path / "done.json").exists()
        else {}
    )
    sizes = list(next(iter(evals.values())).keys()) if evals else []
    success = {
        size: [_success(evals[s][size]) for s in evals if size in evals[s]] for size in sizes
    }
    success.update(physics_conditions(path))
    return {
        "path": str(path),
        "task": path.parent.name,
        "variant": path.name,
        "seeds": list(evals),
        "env_steps": done.get("env_steps"),
        "scene_sha256": done.get("scene_sha256"),
        "success": success,
    }


def load_group(spec: str) -> dict[str, Any]:
    """``spec`` is one cell, or cells joined by ``+``: their seeds pooled into one group, at the sizes
    every one of them has (seeds renamed ``<cell path>:<seed>``)."""
    parts = [Path(p) for p in spec.split("+")]
    if any(str(p) in ("", ".") for p in parts):
        raise ValueError(f"'{spec}': an empty cell path around '+'")
    cells = [load_cell(p) for p in parts]
    if len(cells) == 1:
        return cells[0]
    tasks = sorted({c["task"] for c in cells})
    if len(tasks) > 1:
        raise ValueError(
            f"'{spec}' joins cells of different tasks {tasks}: success means different things"
        )
    sizes = [s for s in cells[0]["success"] if all(s in c["success"] for c in cells)]
    variants = sorted({c["variant"] for c in cells})
    scenes = {c["scene_sha256"] for c in cells}
    steps = {c["env_steps"] for c in cells}
    return {
        "path": spec,
        "task": tasks[0],
        "variant": "+".join(variants),
        "seeds": [f"{c['path']}:{s}" for c in cells for s in c["seeds"]],
        "env_steps": steps.pop() if len(steps) == 1 else sorted(steps, key=str),
        "scene_sha256": scenes.pop() if len(scenes) == 1 else sorted(scenes, key=str),
        "success": {size: [x for c in cells for x in c["success"][size]] for size in sizes},
    }


def compare(first: dict[str, Any], other: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per size (or physics check) both cells have: pooled and per-seed success, and both
    tests' p-values."""
    rows = []
    for size in [s for s in first["success"] if s in other["success"]]:
        a, b = first["success"][size], other["success"][size]
        sa, na = stats.success_counts(a)
        sb, nb = stats.success_counts(b)
        chi2, p = stats.n1_chi_square(sa, na, sb, nb)
        seeds_a, seeds_b = stats.seed_stats(a), stats.seed_stats(b)
        rows.append(
            {
                "size": size,
                "first_pct": 100.0 * sa / na if na else math.nan,
                "first_successes": sa,
                "first_episodes": na,
                "other_pct": 100.0 * sb / nb if nb else math.nan,
                "other_successes": sb,
                "other_episodes": nb,
                "chi2": chi2,
                "p_pooled_episodes": p,
                "first_seed_means_pct": [100.0 * m for m in seeds_a["seed_means"]],
                "other_seed_means_pct": [100.0 * m for m in seeds_b["seed_means"]],
                "p_seed_means": stats.anova_p(seeds_a["seed_means"], seeds_b["seed_means"]),
            }
        )
    return rows


def table(first: dict[str, Any], other: dict[str, Any], rows: Sequence[dict[str, Any]]) -> str:
    head = (
        f"{first['path']} (A) against {other['path']} (B)\n"
        f"{'size or physics':>24} {'A %':>7} {'B %':>7} {'episodes A/B':>13} {'p pooled':>9} {'p seeds':>8}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['size']:>24} {r['first_pct']:7.1f} {r['other_pct']:7.1f} "
            f"{r['first_episodes']:>6}/{r['other_episodes']:<6} {fmt_p(r['p_pooled_episodes']):>9} "
            f"{fmt_p(r['p_seed_means']):>8}"
        )
    return "\n".join(lines)


INPUT_FILES = (
    "eval.json",
    "done.json",
    "eval_mujoco.json",
    "eval_heldout.json",
)  # what load_cell reads


def input_files(cell: Path) -> list[Path]:
    """The files ``load_cell`` reads of a cell (an output must be none of them)."""
    return [cell / name for name in INPUT_FILES if (cell / name).exists()]


def check_cells_once(specs: Sequence[str]) -> None:
    """Each cell in one argument only: a cell twice in a group counts its seeds twice, and one in
    two groups is compared with itself."""
    seen: dict[str, str] = {}
    for spec in specs:
        for part in spec.split("+"):
            key = os.path.realpath(part)
            if key in seen:
                where = f"in '{spec}'" if seen[key] == spec else f"in '{seen[key]}' and '{spec}'"
                raise validate.BadInput(
                    f"cell {part} is given twice ({where}): its seeds would count twice"
                )
            seen[key] = spec


def main(argv: Sequence[str] | None = None) -> int:
    parser = validate.Parser(
        prog=validate.prog("experiments.compare"), description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "cells",
        nargs="+",
        help="cell folders <folder>/<task>/<variant>, or several joined by "
        "'+' (one group, their seeds pooled); the first is compared with each of the others",
    )
    parser.add_argument(
        "--json", type=validate.path_type, help="write the comparison here (a new file, or --force)"
    )
    parser.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    validate.add_debug(parser)
    try:
        args = parser.parse_args(argv)
        if len(args.cells) < 2:
            raise validate.BadInput("give at least two cells to compare")
        check_cells_once(args.cells)
        cells = [load_group(c) for c in args.cells]
        if args.json is not None:
            inputs = [
                f
                for spec in args.cells
                for part in spec.split("+")
                for f in input_files(Path(part))
            ]
            validate.output_file(args.json, "--json", force=args.force, inputs=inputs)
    except ValueError as exc:
        return validate.refuse(exc, argv)
    tasks = {c["task"] for c in cells}
    if len(tasks) > 1:
        print(
            f"error: the cells belong to different tasks {sorted(tasks)}: success means different things",
            file=sys.stderr,
        )
        return 2
    as_list = lambda v: v if isinstance(v, list) else [v]  # noqa: E731  (a group may list several)
    scenes = {
        s for c in cells for s in as_list(c["scene_sha256"]) if s is not None
    }  # None: not recorded
    if len(scenes) > 1:
        print(f"note: the cells were trained on different MJCF scenes {sorted(map(str, scenes))}")
    first = cells[0]
    comparisons = [{"other": other["path"], "rows": compare(first, other)} for other in cells[1:]]
    for other, c in zip(cells[1:], comparisons):
        if not c["rows"]:  # an empty table would read as a comparison
            print(
                f"error: {first['path']} and {other['path']} share no cube size or physics check to compare",
                file=sys.stderr,
            )
            return 2
    for other, c in zip(cells[1:], comparisons):
        print(table(first, other, c["rows"]))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        strip = lambda c: {k: v for k, v in c.items() if k != "success"}  # noqa: E731
        record = {
            "command": "python -m experiments.compare " + " ".join(map(str, args.cells)),
            "tests": "N-1 chi-square on success pooled over episodes; one-way ANOVA on per-seed success rates",
            "python": platform.python_version(),
            "cells": [strip(c) for c in cells],
            "first": first["path"],
            "comparisons": comparisons,
        }
        args.json.write_text(json.dumps(record, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
