"""The C-engine check's host side: MuJoCo's C engine stepping a batch of MICO envs on threads or
on worker processes, the same states and actions for each, measured in one run.

    python -m benchmarks.bench_engine_host                          # CPU defaults
    python -m benchmarks.bench_engine_host --batches 256,2048 --workers 16 --steps 5

Each row: control steps of the whole batch per second (the env's jitted control and finish
included, as `MujocoEngine.step` runs them), the host's share, the bytes a worker hands back per
env, and the ratio to the batch's first row (threads, the first of ``--out-fields``): "env" hands
back the state and the fields the env reads in MJX's dtype, "all" every field in float64. The
processes' first step (their model caches filling) is left out of the timing, as the threads' is.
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


def measure(env, batch: int, workers: int, kind: str, steps: int, out_fields: str) -> dict:
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    actions = jnp.zeros((batch, env.action_size)).at[:, 6:].set(1.0)  # fingers closing
    t0 = time.perf_counter()
    engine = MujocoEngine(env, workers=workers, parallel=kind, out_fields=out_fields)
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
        "out_fields": out_fields,
        "bytes_per_env": out_bytes_per_env(engine),
        "control_steps": steps,
        "env_steps_per_s": batch * steps / seconds,
        "us_per_env_step": 1e6 * seconds / (batch * steps),
        "host_share": engine.host_seconds / seconds,
        "pool_start_s": start,
    }


def out_bytes_per_env(engine) -> int:
    """The bytes of one env's outputs, as a worker process sends them back."""
    return sum(a.nbytes for a in engine._local.empty_outputs(1).values())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", default="64", help="comma list of batch sizes")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--steps", type=int, default=5, help="timed control steps per row")
    p.add_argument("--out-fields", default="env,all", help="comma list of env, all")
    p.add_argument("--out", default="benchmarks/results/engine_host_cpu.json")
    args = p.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",") if b.strip()]
    if not batches or min(batches) < 1 or args.workers < 1 or args.steps < 1:
        p.error("--batches, --workers and --steps must be positive")
    out_fields = [f for f in args.out_fields.split(",") if f.strip()]
    if not out_fields or any(f not in ("env", "all") for f in out_fields):
        p.error(f"--out-fields: a comma list of env, all; got {args.out_fields!r}")
    env = make_env("lift", "pghrl")
    rows = []
    for batch in batches:
        first = len(rows)
        for fields in out_fields:
            for kind in ("threads", "processes"):
                rows.append(measure(env, batch, args.workers, kind, args.steps, fields))
        for row in rows[first:]:
            row["vs_first"] = row["env_steps_per_s"] / rows[first]["env_steps_per_s"]
    print_table(
        rows,
        [
            "batch",
            "parallel",
            "workers",
            "out_fields",
            "bytes_per_env",
            "env_steps_per_s",
            "us_per_env_step",
            "host_share",
            "vs_first",
            "pool_start_s",
        ],
    )
    write_json(args.out, {"environment": environment_record(), "rows": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # the worker processes import this module: keep main() behind the guard
    raise SystemExit(main())
