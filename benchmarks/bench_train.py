"""Throughput of the compiled TD3 training step: env steps/s and gradient steps/s.

One training step = every env acts once, the replay buffer takes the batch, and
``updates_per_step`` gradient updates run; an epoch of ``--steps`` of them is one compiled
``lax.scan``. Timed after compilation and one warm-up epoch, with ``learning_starts=0`` so every
timed step updates. For each preset (``paper``: 1 env, batch 256; ``parallel``: thousands of
envs, batch 8192, 4 updates a step) and each number of vmapped seeds.

    python -m benchmarks.bench_train                              # point_mass, CPU-sized defaults
    python -m benchmarks.bench_train --env lift --seeds 1,4       # a MICO task (envs/registry.py)
    python -m benchmarks.bench_train --parallel-envs 4096 --steps 50 --parallel-steps 20

Writes benchmarks/results/train_<platform>.json (device, versions, batch sizes, num_envs, ...).

    python -m benchmarks.bench_train --profile --sweep-preset gpu --members 5,20   # per-phase breakdown

``--profile`` times each phase of the training step (env step, replay insert and sample, critic and
actor updates, normaliser, host sync and logging) as its own program beside the fused step; its
options are benchmarks/profile_train.py's (``--profile --help``).
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from benchmarks.common import compile_concurrently, environment_record, print_table, write_json
from pghrl_jax.td3 import td3_preset
from pghrl_jax.td3.program import get_program


def make_env_by_name(name: str):
    if name == "point_mass":
        from pghrl_jax.envs.point_mass import PointMassReach

        return PointMassReach()
    try:
        from pghrl_jax.envs.registry import make_env
    except ImportError as err:
        raise SystemExit(
            f"--env {name!r} needs pghrl_jax.envs.registry.make_env, which failed to import ({err}); "
            "only 'point_mass' is built into this benchmark"
        ) from err
    return make_env(name)


def prepare(env, preset: str, num_envs: int, num_seeds: int, steps: int, overrides: dict):
    """Build and compile one training epoch; returns what `bench_one` times."""
    config = td3_preset(preset, learning_starts=0, **overrides)
    devices = tuple(jax.local_devices())
    program = get_program(env, config, num_envs, devices)
    state = program.init(list(range(num_seeds)))
    t0 = time.perf_counter()
    epoch = program.compile_epoch(state, steps)
    compile_s = time.perf_counter() - t0
    return config, state, epoch, compile_s


def bench_one(
    prepared, preset: str, num_envs: int, num_seeds: int, steps: int, repeats: int
) -> dict:
    config, state, epoch, compile_s = prepared
    devices = tuple(jax.local_devices())
    state, metrics = epoch(state)  # warm-up
    jax.block_until_ready(metrics)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, metrics = epoch(state)
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - t0)
    seconds = float(np.median(times))
    finite = bool(np.all(np.asarray(metrics["params_finite"])))
    return {
        "preset": preset,
        "num_seeds": num_seeds,
        "num_envs": num_envs,
        "num_devices": len(devices),
        "batch_size": config.batch_size,
        "updates_per_step": config.updates_per_step,
        "buffer_size": config.buffer_size,
        "actor_hidden_sizes": list(config.actor_hidden_sizes),
        "critic_hidden_sizes": list(config.critic_hidden_sizes),
        "matmul_precision": config.matmul_precision,
        "network_dtype": config.network_dtype,
        "steps_timed": steps,
        "repeats": repeats,
        "compile_s": compile_s,
        "step_ms": 1000 * seconds / steps,
        "env_steps_per_s": steps * num_envs * num_seeds / seconds,
        "env_steps_per_s_per_seed": steps * num_envs / seconds,
        "grad_steps_per_s": steps * config.updates_per_step * num_seeds / seconds,
        "params_finite": finite,
    }


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--profile" in argv:
        from benchmarks import profile_train

        return profile_train.main([a for a in argv if a != "--profile"])
    cpu = jax.devices()[0].platform == "cpu"
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="point_mass")
    parser.add_argument("--presets", default="paper,parallel")
    parser.add_argument("--seeds", default="1,4", help="comma-separated numbers of vmapped seeds")
    parser.add_argument("--paper-envs", type=int, default=1)
    parser.add_argument("--parallel-envs", type=int, default=256 if cpu else 4096)
    parser.add_argument(
        "--steps", type=int, default=200 if cpu else 500, help="timed training steps (paper)"
    )
    parser.add_argument(
        "--parallel-steps",
        type=int,
        default=1 if cpu else 50,
        help="timed training steps (parallel)",
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--compare-precision",
        action="store_true",
        help="add a 1-seed row of each preset at matmul_precision=highest where the "
        "preset uses another (the speed TF32 buys)",
    )
    parser.add_argument("--out", default=None)
    parser.add_argument(
        "--profile",
        action="store_true",
        help="per-phase breakdown of the training step instead (benchmarks/profile_train.py; "
        "its options: --profile --help)",
    )
    args = parser.parse_args(argv)

    env = make_env_by_name(args.env)
    cells = []  # (preset, num_envs, num_seeds, steps, overrides)
    for preset in args.presets.split(","):
        num_envs = args.paper_envs if preset == "paper" else args.parallel_envs
        steps = args.steps if preset == "paper" else args.parallel_steps
        for num_seeds in (int(s) for s in args.seeds.split(",")):
            cells.append((preset, num_envs, num_seeds, steps, {}))
        if args.compare_precision and td3_preset(preset).matmul_precision != "highest":
            cells.append((preset, num_envs, 1, steps, {"matmul_precision": "highest"}))
    print(
        f"compiling {len(cells)} training epochs at once ({args.env}; rows print when all are done)",
        flush=True,
    )
    t0 = time.perf_counter()
    prepared = compile_concurrently(
        [lambda c=c: prepare(env, c[0], c[1], c[2], c[3], c[4]) for c in cells]
    )
    print(f"compiled {len(cells)} training epochs in {time.perf_counter() - t0:.0f} s", flush=True)
    rows = []
    columns = [
        "preset",
        "matmul_precision",
        "num_seeds",
        "num_envs",
        "batch_size",
        "updates_per_step",
        "step_ms",
        "env_steps_per_s",
        "env_steps_per_s_per_seed",
        "grad_steps_per_s",
        "compile_s",
    ]
    record = environment_record()
    out = args.out or f"benchmarks/results/train_{record['platform']}.json"
    for (preset, num_envs, num_seeds, steps, _), (prep, _) in zip(cells, prepared):
        row = bench_one(prep, preset, num_envs, num_seeds, steps, args.repeats)
        rows.append(row)
        print_table([row], columns)
        # Written after every row, so a run cut short keeps what it measured.
        write_json(
            out,
            {
                "benchmark": "train",
                "env": args.env,
                "environment": record,
                "results": rows,
                "compile_note": "compile_s measured while all rows' programs compiled at once",
            },
        )
    print()
    print_table(rows, columns)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
