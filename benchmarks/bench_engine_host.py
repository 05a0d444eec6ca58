"""The C-engine check's host side: MuJoCo's C engine stepping a batch of MICO envs on threads or
on worker processes, the same states and actions for each, measured in one run.

    python -m benchmarks.bench_engine_host                          # CPU defaults
    python -m benchmarks.bench_engine_host --batches 256,2048 --workers 16 --steps 5

Each row: control steps of the whole batch per second (the env's jitted control and finish
included, as `MujocoEngine.step` runs them), the host's share, and the ratio to the threads row of
the same batch. The processes' first step (their model caches filling) is left out of the timing,
as the threads' is.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp

from benchmarks.common import environment_record, print_table, write_json
from pghrl_jax.envs.mujoco_engine import MujocoEngine
from pghrl_jax.envs.registry import make_env


def measure(env, batch: int, workers: int, kind: str, steps: int) -> dict:
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    actions = jnp.zeros((batch, env.action_size)).at[:, 6:].set(1.0)  # fingers closing
    t0 = time.perf_counter()
    engine = MujocoEngine(env, workers=workers, parallel=kind)
    start = time.perf_counter() - t0
    try:
        states = engine.step(states, actions)  # compiles control/finish, fills the model caches
        jax.block_until_ready(states.obs)
        engine.host_seconds = 0.0
        t0 = time.perf_counter()
        for _ in range(steps):
            states = engine.step(states, actions)
        jax.block_until_ready(states.obs)
        seconds = time.perf_counter() - t0
    finally:
        engine.close()
    return {
        "batch": batch,
        "parallel": kind,
        "workers": workers,
        "control_steps": steps,
        "env_steps_per_s": batch * steps / seconds,
        "us_per_env_step": 1e6 * seconds / (batch * steps),
        "host_share": engine.host_seconds / seconds,
        "pool_start_s": start,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", default="64", help="comma list of batch sizes")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--steps", type=int, default=5, help="timed control steps per row")
    p.add_argument("--out", default="benchmarks/results/engine_host_cpu.json")
    args = p.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",") if b.strip()]
    if not batches or min(batches) < 1 or args.workers < 1 or args.steps < 1:
        p.error("--batches, --workers and --steps must be positive")
    env = make_env("lift", "pghrl")
    rows = []
    for batch in batches:
        for kind in ("threads", "processes"):
            rows.append(measure(env, batch, args.workers, kind, args.steps))
        base = rows[-2]["env_steps_per_s"]
        for row in rows[-2:]:
            row["vs_threads"] = row["env_steps_per_s"] / base
    print_table(
        rows,
        [
            "batch",
            "parallel",
            "workers",
            "env_steps_per_s",
            "us_per_env_step",
            "host_share",
            "vs_threads",
            "pool_start_s",
        ],
    )
    write_json(args.out, {"environment": environment_record(), "rows": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # the worker processes import this module: keep main() behind the guard
    raise SystemExit(main())
