"""Training throughput read off a finished sweep folder (what the GPU runs actually sustained).

For each cell: env steps/s of all seeds together (median over logged epochs, compile excluded),
per seed, gradient steps/s per seed, compile seconds, and the device from the folder's
config.json. Processes that shared the GPU appear slower; say so with --note.

    python -m benchmarks.sweep_throughput results/2026-12-relocate-align-pbrs-h100 --note "six at once"
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from benchmarks.common import print_table, write_json


def cell_rows(folder: Path) -> list[dict]:
    rows = []
    for done_path in sorted(folder.glob("*/*/done.json")):
        cell = done_path.parent
        done = json.loads(done_path.read_text())
        history = [
            json.loads(l) for l in (cell / "metrics.jsonl").read_text().splitlines() if l.strip()
        ]
        seed0 = [r for r in history if r.get("seed_index") == 0]
        sps = np.array([r["sps_all_seeds"] for r in seed0 if r.get("sps_all_seeds")], float)
        # Gradient steps per second from consecutive log rows (compile and saving included).
        grads = np.array([(r["wall_seconds"], r["gradient_steps"]) for r in seed0], float)
        grad_rate = (
            float(np.median(np.diff(grads[:, 1]) / np.diff(grads[:, 0])))
            if len(grads) > 2
            else None
        )
        n_seeds = len(done["seeds"])
        # A cell resumed in another call may have shared the GPU differently there: one median
        # per call (rows written before calls were numbered count as call 1).
        by_call: dict[int, list[float]] = {}
        for r in seed0:
            if r.get("sps_all_seeds"):
                by_call.setdefault(int(r.get("training_call", 1)), []).append(r["sps_all_seeds"])
        rows.append(
            {
                "task": cell.parent.name,
                "variant": cell.name,
                "seeds": n_seeds,
                "env_steps_per_seed": done["env_steps"],
                "train_seconds": done["train_seconds"],
                "compile_seconds": done["compile_seconds"],
                "env_steps_per_s_all_seeds": float(np.median(sps)) if sps.size else None,
                "env_steps_per_s_per_seed": float(np.median(sps)) / n_seeds if sps.size else None,
                "gradient_steps_per_s_per_seed": grad_rate,
                "env_steps_per_s_all_seeds_by_call": " / ".join(
                    f"{call}: {np.median(v):,.0f}" for call, v in sorted(by_call.items())
                ),
            }
        )
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("folder", type=Path)
    p.add_argument("--note", default="", help="how the cells shared the machine")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if not (args.folder / "config.json").exists():
        raise SystemExit(f"{args.folder} is not a sweep folder (no config.json)")
    config = json.loads((args.folder / "config.json").read_text())
    rows = cell_rows(args.folder)
    if not rows:
        raise SystemExit(f"{args.folder} holds no finished cells")
    print(
        f"sweep {args.folder} on {config['machine']['device']} ({config['machine']['platform']}); {args.note}"
    )
    print_table(rows, list(rows[0]))
    out = args.out or f"benchmarks/results/train_{config['machine']['platform']}_sweep.json"
    write_json(
        out,
        {
            "benchmark": "sweep_throughput",
            "folder": str(args.folder),
            "note": args.note,
            "machine": config["machine"],
            "num_envs_per_seed": config["sweep"]["num_envs"],
            "td3": config["td3"],
            "rows": rows,
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
