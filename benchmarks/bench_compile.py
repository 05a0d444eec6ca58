"""Host cost of building the MICO programs: trace, lower and compile seconds of one training epoch
and one evaluation, at the small batches the tests and the CPU sweeps use, for 1 and 3 reward
variants in one program (the sweep trains a task's variants together), with the persistent
compilation cache cold (empty) and warm (the same programs compiled once before, in another process).

On a CPU these seconds, not the physics, are most of a short run's wall time (the test suite, the
smoke sweep); on the GPU host they are time the GPU idles. Each phase is timed on its own, in a
fresh process (programs are cached per process):

    python -m benchmarks.bench_compile                     # lift, 2 seeds x 8 envs, 4 eval episodes
    python -m benchmarks.bench_compile --variants 1,3 --cache cold,warm
    python -m benchmarks.bench_compile --task relocate --seeds 5 --num-envs 16

To compare two versions of the code (a shared CPU's speed drifts by the minute: alternate them on one
machine), give a checkout of the other:

    git worktree add /tmp/old <commit> && python -m benchmarks.bench_compile --baseline /tmp/old

Writes benchmarks/results/compile_<platform>.json (device, versions, code hashes, batch sizes).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import code_record, environment_record, print_table, write_json
from pghrl_jax.envs.registry import make_env
from pghrl_jax.td3 import TD3Config
from pghrl_jax.td3.program import get_program


def time_phases(name: str, jitted, *args) -> dict:
    """Seconds to trace, lower, compile and run ``jitted(*args)`` once, each phase on its own."""
    t0 = time.perf_counter()
    traced = jitted.trace(*args)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    t4 = time.perf_counter()
    return {
        "program": name,
        "trace_s": t1 - t0,
        "lower_s": t2 - t1,
        "compile_s": t3 - t2,
        "run_s": t4 - t3,
        "total_s": t4 - t0,
    }


def sample(args) -> list[dict]:
    """One sample of both programs, in this process: ``args.variants`` variants x ``args.seeds``."""
    from pghrl_jax.rewards import VARIANTS, stack_params, variant_params

    env = make_env(args.task, episode_length=args.episode_length)
    config = TD3Config(batch_size=32, buffer_size=4096, learning_starts=64)
    program = get_program(env, config, args.num_envs, tuple(jax.local_devices()))
    names = list(VARIANTS)[: args.variants]
    members = [s for _ in names for s in range(args.seeds)]
    params = stack_params([variant_params(n) for n in names for _ in range(args.seeds)])
    state = program.init(members, params)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in members])
    eval_fn = program.evaluate_fn(env, args.eval_episodes)
    return [
        time_phases(
            "evaluation", eval_fn, state.agent.actor_params, state.agent.normalizer, keys, params
        ),
        # Last: the epoch donates (consumes) the state.
        time_phases("training epoch", program.epoch_fn(args.epoch_steps), state),
    ]


def sample_in_subprocess(root: Path, args, cache: Path | None = None) -> list[dict]:
    """One sample in a fresh process running the code of the checkout at ``root`` (this file
    drives it; its own imports resolve to that checkout's packages), with the compile cache at
    ``cache`` (None: off)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sample.json"
        command = [
            sys.executable,
            str(Path(__file__).resolve()),
            "--sample-to",
            str(out),
            *(f"--{k.replace('_', '-')}={getattr(args, k)}" for k in SHAPE_ARGS),
        ]
        env = dict(
            os.environ, PYTHONPATH=str(root), PGHRL_COMPILE_CACHE=str(cache) if cache else "off"
        )
        done = subprocess.run(command, cwd=root, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"sample in {root} failed ({done.returncode}):\n{done.stderr[-3000:]}")
        return json.loads(out.read_text())


SHAPE_ARGS = (
    "task",
    "seeds",
    "variants",
    "num_envs",
    "epoch_steps",
    "eval_episodes",
    "episode_length",
)
COLUMNS = [
    "code",
    "variants",
    "cache",
    "program",
    "trace_s",
    "lower_s",
    "compile_s",
    "run_s",
    "total_s",
]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", default="lift", choices=("lift", "relocate", "align"))
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument(
        "--variants", type=int, default=1, help=argparse.SUPPRESS
    )  # one sample's count
    parser.add_argument(
        "--variant-counts", default="1,3", help="reward variants per program, e.g. 1,3"
    )
    parser.add_argument(
        "--cache",
        default="off",
        help="comma list of off, cold, warm (cold then warm share one fresh cache folder)",
    )
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument(
        "--epoch-steps", type=int, default=16, help="training steps in the epoch's scan"
    )
    parser.add_argument("--eval-episodes", type=int, default=4)
    parser.add_argument("--episode-length", type=int, default=40)
    parser.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="a checkout of other code (e.g. `git worktree add /tmp/old <commit>`): "
        "samples alternate between it and this checkout, and the table gives ratios",
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=None,
        help="samples of each version (default: 2 with --baseline, else 1)",
    )
    parser.add_argument("--sample-to", type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if args.rounds is None:
        args.rounds = 2 if args.baseline is not None else 1
    for name in (*SHAPE_ARGS[1:], "rounds"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.sample_to is not None:  # a child of sample_in_subprocess, in the checkout it is to time
        import pghrl_jax

        if not Path(pghrl_jax.__file__).resolve().is_relative_to(Path.cwd().resolve()):
            raise SystemExit(
                f"pghrl_jax was imported from {pghrl_jax.__file__}, not from {Path.cwd()}"
            )
        args.sample_to.write_text(json.dumps(sample(args)))
        return
    here = Path(__file__).resolve().parents[1]
    versions = [("current", here)]
    if args.baseline is not None:
        if not (args.baseline / "pghrl_jax").is_dir():
            parser.error(
                f"--baseline {args.baseline} is not a checkout of this project (no pghrl_jax/)"
            )
        versions.insert(0, ("baseline", args.baseline.resolve()))
    records = {
        label: code_record(root) for label, root in versions
    }  # the code, not its timing: once
    counts = [int(x) for x in args.variant_counts.split(",")]
    modes = [m.strip() for m in args.cache.split(",")]
    if any(m not in ("off", "cold", "warm") for m in modes) or (
        "warm" in modes and "cold" not in modes
    ):
        parser.error("--cache: off, cold, warm (warm needs cold first)")
    rows = []
    for r in range(args.rounds):
        for label, root in versions:
            for n in counts:
                args.variants = n
                with tempfile.TemporaryDirectory() as cache_dir:
                    for mode in modes:
                        print(
                            f"round {r + 1}/{args.rounds}: {label} ({root}), {n} variant(s), cache {mode}",
                            flush=True,
                        )
                        cache = None if mode == "off" else Path(cache_dir)
                        for row in sample_in_subprocess(root, args, cache):
                            row.update(
                                code=label,
                                round=r,
                                root=str(root),
                                code_record=records[label],
                                variants=n,
                                cache=mode,
                            )
                            rows.append(row)
                            print_table([row], COLUMNS)
    shapes = {k: getattr(args, k) for k in SHAPE_ARGS if k != "variants"}
    summary = []
    for program, n, mode in dict.fromkeys((r["program"], r["variants"], r["cache"]) for r in rows):
        entry = {"program": program, "variants": n, "cache": mode}
        for label, _ in versions:
            mine = [
                r
                for r in rows
                if (r["program"], r["variants"], r["cache"]) == (program, n, mode)
                and r["code"] == label
            ]
            for phase in ("trace_s", "compile_s", "total_s"):
                entry[f"{label}_{phase}"] = float(np.median([r[phase] for r in mine]))
        if args.baseline is not None:
            for phase in ("trace_s", "compile_s", "total_s"):
                entry[f"ratio_{phase}"] = entry[f"current_{phase}"] / entry[f"baseline_{phase}"]
        summary.append(entry)
    print()
    print_table(summary, list(summary[0]))
    record = environment_record()
    out = args.out or f"benchmarks/results/compile_{record['platform']}.json"
    write_json(
        out,
        {
            "benchmark": "compile",
            "environment": record,
            "shapes": shapes,
            "summary": summary,
            "results": rows,
            "note": "each sample in a fresh process; with a baseline, the versions "
            "alternate on the same machine; medians over rounds",
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
