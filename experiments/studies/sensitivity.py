"""How a trained policy's success depends on each quantity the training randomises, one at a
time: the sensitivity from which training ranges are chosen (which quantities a learned grasp
tolerates, and how far).

Every condition changes one `EnvConfig` field from the scene's physics (hand-cube friction,
cube mass, servo kp, joint damping, observation noise) and plays the cell's seeds on the same
numbered episodes (`experiments.play`'s: the final evaluation's key, the training cube size) in
MuJoCo's C engine (fast on a CPU) or MJX. The policy plays on the scene it was trained on
(`mjcf/archive/` for an earlier one), as `experiments.play` does.

    python -m experiments.studies.sensitivity results/2026-12-25-study-gpu/lift/pghrl_pbrs \
        --seeds 1,3,4 --episodes 128
    python -m experiments.studies.sensitivity <cell> --quantities friction,kp --physics mjx

Prints the table and writes JSON (machine, versions, numbers) to
`benchmarks/results/sensitivity_<platform>.json` (or `--out`).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from experiments import play
from experiments.common import FINAL_EVAL_RNG, comma_choices, print_table, seed_indices, write_json
from experiments.config import TRAINING_SIDE
from pghrl_jax.envs.config import PHYSICS_SCALE_RANGES, EnvConfig
from pghrl_jax.provenance import environment_record

# quantity -> (the EnvConfig fields of one scale s, the scales played by default)
QUANTITIES = {
    "friction": (lambda s: {"fixed_friction_scale": s}, (0.5, 0.6, 0.8, 1.2, 1.4, 2.0)),
    "mass": (lambda s: {"fixed_mass_scale": s}, (0.5, 0.8, 1.2, 2.0)),
    "kp": (lambda s: {"actuator_gain_scale_range": (s, s)}, (0.6, 0.8, 1.2, 1.4)),
    "damping": (lambda s: {"joint_damping_scale_range": (s, s)}, (0.5, 0.8, 1.2, 2.0)),
    "obs_noise": (lambda s: {"obs_noise_std": s}, (0.01, 0.02, 0.05)),
}
# The scene's own physics: EnvConfig's defaults of every physics and noise field (a cell's
# saved env may hold randomisation ranges, a curriculum, noise).
NOMINAL = {
    name: getattr(EnvConfig(), name)
    for name in (
        *PHYSICS_SCALE_RANGES,
        "obs_noise_std",
        "physics_curriculum_successes",
        "fixed_friction_scale",
        "fixed_mass_scale",
        "physics_conditions",
    )
}


def conditions(names) -> list[tuple[str, float | None, dict]]:
    """(quantity, scale, EnvConfig fields) of every condition, nominal first."""
    rows = [("nominal", None, {})]
    for name in names:
        fields, scales = QUANTITIES[name]
        rows += [(name, s, fields(s)) for s in scales]
    return rows


def play_condition(source, seeds, scene, fields: dict, episodes: int, physics: str) -> dict:
    """The seeds' outcomes at one condition (only those seeds played): per-seed success, drops
    and invalid episodes. PlayError for a seed index the policy file does not hold."""
    source = dataclasses.replace(source, env_fields={**source.env_fields, **NOMINAL, **fields})
    args = argparse.Namespace(seed_index=seeds[0], all_seeds=True)
    setup = play.build(source, args, (TRAINING_SIDE,), scene)
    setup = play.select_seeds(setup, seeds, source.policy_path)
    played = play.PHYSICS[physics](setup, episodes, FINAL_EVAL_RNG, [])
    valid = ~played.invalid
    rate = lambda k: [  # noqa: E731
        float(np.mean(played.outcomes[k][i][valid[i]])) if valid[i].any() else float("nan")
        for i in range(len(seeds))
    ]
    success = rate("success")
    return {
        "success_per_seed": success,
        "success": float(np.nanmean(success)),
        "dropped": float(np.nanmean(rate("dropped"))),
        "invalid_episodes": int(played.invalid.sum()),
        "episodes_per_seed": episodes,
    }


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("cell", type=Path, help="a cell folder <results>/<task>/<variant>")
    p.add_argument("--seeds", default="0", help="comma list of seed indices in the policy file")
    p.add_argument("--quantities", default=",".join(QUANTITIES), help=f"of {list(QUANTITIES)}")
    p.add_argument("--episodes", type=int, default=64, help="episodes per seed and condition")
    p.add_argument("--physics", choices=sorted(play.PHYSICS), default="mujoco")
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    names = comma_choices(p, args.quantities, QUANTITIES, "--quantities")
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    seeds = seed_indices(p, args.seeds)
    try:
        source, scene = play.cell_source(args.cell)
    except play.PlayError as exc:
        p.error(str(exc))
    machine = environment_record()
    out = args.out or Path("benchmarks/results") / f"sensitivity_{machine['platform']}.json"
    result = {
        "benchmark": "sensitivity",
        "machine": machine,
        "cell": str(args.cell),
        "seeds": seeds,
        "physics": args.physics,
        "scene": source.scene_sha256,
        "episodes_per_seed": args.episodes,
        "rows": [],
    }
    rows = result["rows"]
    for quantity, scale, fields in conditions(names):
        t0 = time.perf_counter()
        row = {"quantity": quantity, "scale": scale, **fields}
        try:
            row.update(play_condition(source, seeds, scene, fields, args.episodes, args.physics))
        except play.PlayError as exc:
            p.error(str(exc))
        row["seconds"] = time.perf_counter() - t0
        row["vs_nominal_pts"] = 100 * (row["success"] - rows[0]["success"] if rows else 0.0)
        rows.append(row)
        write_json(out, result)  # each condition as it ends: a cut-short run keeps what it measured
        print(f"{quantity} {scale}: success {100 * row['success']:.1f} %", flush=True)
    columns = ["quantity", "scale", "success_%", "vs_nominal", "per_seed_%", "dropped_%", "invalid"]
    table = [
        {
            "quantity": r["quantity"],
            "scale": r["scale"],
            "success_%": round(100 * r["success"], 1),
            "vs_nominal": round(r["vs_nominal_pts"], 1),
            "per_seed_%": "/".join(f"{100 * x:.0f}" for x in r["success_per_seed"]),
            "dropped_%": round(100 * r["dropped"], 1),
            "invalid": r["invalid_episodes"],
        }
        for r in rows
    ]
    print_table(table, columns)
    print("wrote", out)
    return result


if __name__ == "__main__":
    main()
