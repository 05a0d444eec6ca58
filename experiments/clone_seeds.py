"""A folder of cloned policies (``experiments.imitate``) holding only some of their seeds.

The sweep's ``--start-from`` starts seed k of a call from the k-th cloned seed, or every seed from
a folder's only seed; a short check of one seed (the CPU's, say) starts from a folder this writes:

    python -m experiments.clone_seeds runs/imitate_dagger runs/clone_seed0 --tasks relocate --seeds 0
    python -m experiments.sweep --start-from runs/clone_seed0 --tasks relocate --seeds 1 ...

Each task's ``policy.msgpack`` keeps the chosen seeds in the order given, and its ``bc.json`` the
source's record with ``config.seeds`` set to their count, the source's rows of those seeds, and
``selected_from`` (source folder and seeds) added.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiments.common import CELL, POLICY_FILE
from pghrl_jax.td3.checkpoint import select_policy_seeds


def select(source: Path, out: Path, tasks: list[str], seeds: list[int]) -> None:
    """Write ``out/<task>/cloned/`` for each task from ``source``'s; ValueError saying what is missing."""
    for task in tasks:
        src, dst = source / task / CELL, out / task / CELL
        if not (src / POLICY_FILE).is_file() or not (src / "bc.json").is_file():
            raise ValueError(
                f"{src} holds no {POLICY_FILE} and bc.json (a folder of experiments.imitate?)"
            )
        record = json.loads((src / "bc.json").read_text())
        dst.mkdir(parents=True, exist_ok=True)
        select_policy_seeds(str(src / POLICY_FILE), str(dst / POLICY_FILE), seeds)
        rows = {row.get("seed"): row for row in record.get("rows", [])}
        record["config"] = {**record["config"], "seeds": len(seeds)}
        record["rows"] = [rows[s] for s in seeds if s in rows]
        record["selected_from"] = {"folder": str(source), "seeds": seeds}
        (dst / "bc.json").write_text(json.dumps(record, indent=2))
        print(f"{dst}: seeds {seeds} of {src}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("source", type=Path, help="folder of experiments.imitate (holds <task>/cloned/)")
    p.add_argument("out", type=Path)
    p.add_argument("--tasks", default="relocate,align", help="comma list")
    p.add_argument("--seeds", required=True, help="comma list of seed indices, e.g. 0 or 0,2")
    args = p.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
        select(
            args.source, args.out, [t.strip() for t in args.tasks.split(",") if t.strip()], seeds
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
