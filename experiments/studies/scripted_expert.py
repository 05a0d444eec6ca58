"""A scripted expert on lift, relocate and align: can this hand, under the env's limits, do the task?

No learning: `pghrl_jax.envs.scripted` (inverse-kinematics waypoints followed at the env's speed
limits through the env's own actions; it reads only what the policy observes) runs the same
`MicoGraspEnv`, episode length, random episodes and success rules as training, so its success
rate says how far the tasks are feasible here, and whether a learner's shortfall (e.g. the
issue's 80 % relocation and alignment targets) is the learner's. A simple script, tuned once (the
grasp height, `scripted.GRASP_HEIGHT`): a floor on what is possible, not a ceiling.

    python -m experiments.studies.scripted_expert --tasks lift,relocate,align --episodes 32
    python -m experiments.studies.scripted_expert --tasks relocate --episodes 64 --batch 32 \
        --grasp-heights 0.003,-0.008,-0.015,-0.02 --out benchmarks/results/scripted_expert_grasp_cpu.json

Prints a table and writes JSON (machine, versions, episodes, success and errors per task) to
`benchmarks/results/scripted_expert_<platform>.json`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import numpy as np

from experiments.common import print_table, write_json
from pghrl_jax.envs.registry import TASKS, make_env
from pghrl_jax.envs.scripted import EXPERT_SETTINGS, GRASP_HEIGHT, rollout
from pghrl_jax.provenance import environment_record

# Where the JSON goes without --out: the repository's benchmarks/results/.
DEFAULT_OUT_DIR = Path(__file__).resolve().parents[2] / "benchmarks" / "results"


def summarize(
    task: str,
    got: dict[str, np.ndarray],
    episode_length: int,
    seconds: float,
    grasp_height: float = GRASP_HEIGHT,
) -> dict:
    """One table row of `rollout`'s outcomes."""
    return {
        "task": task,
        "grasp_height_m": grasp_height,
        "episodes": len(got["success"]),
        "episode_length": episode_length,
        "success_pct": 100.0 * float(got["success"].mean()),
        "strict_success_pct": 100.0 * float(got["success_strict"].mean()),
        "median_task_error": float(np.median(got["task_error"])),
        "task_error_unit": {"lift": "m (height)", "relocate": "m (position)", "align": "deg (yaw)"}[
            task
        ],
        "dropped_pct": 100.0 * float(got["dropped"].mean()),
        "on_table_at_end_pct": 100.0 * float(got["object_table"].mean()),
        "ik_failures": int(got["ik_failed"].sum()),
        "seconds": seconds,
    }


def run_task(
    task: str, episodes: int, seed: int, batch: int, grasp_height: float = GRASP_HEIGHT
) -> dict:
    """Scripted episodes of `task` (random starts from `seed`, the same for every grasp height),
    `batch` envs stepped at once."""
    env = make_env(task, "task_only")
    t0 = time.perf_counter()
    got = rollout(
        env, jax.random.split(jax.random.PRNGKey(seed), episodes), batch, grasp_height=grasp_height
    )
    return summarize(task, got, env.episode_length, time.perf_counter() - t0, grasp_height)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default="lift,relocate,align")
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--batch", type=int, default=16, help="envs stepped at once")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--grasp-heights",
        default=str(GRASP_HEIGHT),
        help="grasp point above the cube's centre [m], comma-separated: one row per task and height",
    )
    p.add_argument("--out", type=Path, default=None, help="JSON path (default benchmarks/results/)")
    args = p.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    unknown = [t for t in tasks if t not in TASKS]
    if unknown or not tasks:
        p.error(f"unknown task(s) {unknown}; choose from {list(TASKS)}")
    if args.episodes < 1 or args.batch < 1:
        p.error("--episodes and --batch must be at least 1")
    try:
        heights = [float(h) for h in args.grasp_heights.split(",") if h]
    except ValueError:
        p.error(f"--grasp-heights: not a comma-separated list of numbers: {args.grasp_heights!r}")
    if not heights or any(not -0.03 < h < 0.03 for h in heights):
        p.error(
            f"--grasp-heights must be within (-0.03, 0.03) m of the cube's centre, got {args.grasp_heights!r}"
        )
    rows = [
        run_task(t, args.episodes, args.seed, min(args.batch, args.episodes), h)
        for t in tasks
        for h in heights
    ]
    print_table(
        rows,
        [
            "task",
            "grasp_height_m",
            "episodes",
            "success_pct",
            "strict_success_pct",
            "median_task_error",
            "task_error_unit",
            "dropped_pct",
            "on_table_at_end_pct",
            "ik_failures",
            "seconds",
        ],
    )
    machine = environment_record()
    result = {
        "benchmark": "scripted_expert",
        "machine": machine,
        "seed": args.seed,
        "batch": args.batch,
        "expert": EXPERT_SETTINGS,
        "rows": rows,
    }
    out = args.out or DEFAULT_OUT_DIR / f"scripted_expert_{machine['platform']}.json"
    print("wrote", write_json(out, result))
    return result


if __name__ == "__main__":
    main()
