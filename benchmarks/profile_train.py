"""Where one step of the joint TD3 training program spends its time (``bench_train --profile``).

Every phase of the fused training step (``TD3Program._train_step``) runs as its own compiled
program on the shapes and device mesh the real step uses (same ``shard_map``, members vmapped,
the program's own functions), timed with ``block_until_ready`` after a warm-up call, median of
``--repeats`` calls; beside them the fused step itself (a compiled epoch of ``--steps`` steps,
per step), all in one run, so every phase gets its share of the fused step:

- ``act``: the actor and exploration noise for every env of every member (``_act``; includes
  the normaliser update, also timed alone as ``normalizer``);
- ``env_step``: the batched env step of all members' envs (``_step_envs``, MJX for MICO);
- ``record``: transitions into the replay buffers, episode bookkeeping and metrics
  (``_record``; includes ``replay_insert``, also timed alone);
- ``replay_sample``: one batch per member (``replay_sample``), ``updates_per_step`` a step;
- ``critic_update``: one TD3 update off the policy-delay step (``update``: target, critic
  gradients, Adam), ``updates_per_step`` a step;
- ``actor_update``: what a policy-delay update adds (actor gradient, Adam, both target nets):
  ``update`` on a delay step (``delay_update_s``, its own program) minus ``critic_update``,
  ``updates_per_step / policy_delay`` a step;
- ``finite_check``: the per-step all-finite check of every member's parameters;
- ``host_sync_logging``: the host's work between two epochs (``train``'s metrics transfer,
  divergence check, per-member rows, JSON and TensorBoard writes), per epoch and per step of an
  epoch of ``log_every_env_steps`` (the GPU idles meanwhile).

The buffers are marked full (their contents are zeros) so that sampling gathers from the whole
capacity, as in most of a run; ``learning_starts`` is 0 so that every step updates. The phases
run after the fused step's timing, on its (advanced) state. ``unaccounted`` is the fused step
minus the sum of the top-level phases: negative where fusing saves, positive where the fused
program adds work (loop carries, copies) the phases do not. ``ovh`` is the call time of an
empty program with a phase's arguments (the host's cost of calling it, which the fused step pays
once an epoch); at CPU-check shapes it and per-op costs dominate, and the shares mean little.

    python -m benchmarks.bench_train --profile --tiny --task point_mass     # CPU check, 15-45 s
    python -m benchmarks.bench_train --profile --tiny --task lift           # CPU, MJX compiles
    python -m benchmarks.bench_train --profile --sweep-preset gpu --members 5,20 --trace runs/trace
    python -m benchmarks.bench_train --profile --sweep-preset gpu --members 5,20 --check-only

``--sweep-preset gpu`` takes the sweep preset's env (physics randomisation, observation noise),
num_envs per member (2,048), TD3 preset and overrides (``parallel``, log interval 262,144),
variants and seeds per variant: 5 members are its first variant x 5 seeds, 20 its four variants x
5 seeds, as the sweep's joint programs (a variant is data: which one changes no shape). ``--trace DIR`` records ``--trace-epochs`` real epochs
(the compiled epoch program and the host work between them) per member count with
``jax.profiler.trace`` under ``DIR/members_<M>`` (TensorBoard's profile plugin or Perfetto).
``--check-only`` builds the env and program and prints the shapes and state sizes, compiling
nothing. Writes benchmarks/results/train_profile_<platform>.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time

import jax
import jax.numpy as jnp

from benchmarks.common import environment_record, print_table, write_json
from benchmarks.profile_phases import PHASES, state_bytes
from benchmarks.profile_step import profile_members, trace_epochs
from pghrl_jax.td3 import td3_preset
from pghrl_jax.td3.config import TD3Config
from pghrl_jax.td3.program import TD3Program, get_program
from pghrl_jax.td3.train import _epoch_env_steps

# The phase programs and their table: profile_phases.py; one member count timed (and traced):
# profile_step.py. Here: the command line, the env and config it builds, the report.
DEFAULT_VARIANTS = ("pghrl_squeeze", "pghrl", "linear", "task_only")
TINY = dict(
    num_envs=4,
    members="1,2",
    steps=2,
    repeats=3,
    td3=(
        ("batch_size", 32),
        ("buffer_size", 512),
        ("actor_hidden_sizes", (16, 16)),
        ("critic_hidden_sizes", (16, 16)),
        ("log_every_env_steps", 64),
    ),
)


def parse_args(argv=None) -> argparse.Namespace:
    from experiments.config import override_parser

    p = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_train --profile",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--task", default=None, help="lift, relocate, align or point_mass (default lift)"
    )
    p.add_argument(
        "--members", default=None, help="comma-separated member counts (default 5,20; tiny 1,2)"
    )
    p.add_argument(
        "--num-envs", type=int, default=None, help="envs per member (default 2048; tiny 4)"
    )
    p.add_argument("--td3-preset", default=None, help="TD3 preset (default parallel)")
    p.add_argument(
        "--td3",
        type=override_parser("--td3"),
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a TD3Config field (repeatable; JSON values)",
    )
    p.add_argument(
        "--env",
        type=override_parser("--env"),
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override an EnvConfig field on top of the preset's (repeatable; JSON values), "
        "e.g. max_contacts=20",
    )
    p.add_argument(
        "--sweep-preset",
        default=None,
        help="take env, num_envs, TD3 config and variants from this experiments.config preset (gpu)",
    )
    p.add_argument(
        "--variants",
        default=None,
        help="comma list, member i gets variants[i // seeds-per-variant]",
    )
    p.add_argument("--seeds-per-variant", type=int, default=None, help="default 5")
    p.add_argument(
        "--steps", type=int, default=None, help="training steps per timed fused epoch (default 8)"
    )
    p.add_argument("--repeats", type=int, default=None, help="timed calls per program (default 3)")
    p.add_argument(
        "--tiny",
        action="store_true",
        help="tiny shapes for a CPU check (4 envs, members 1,2, batch 32, 16-unit networks)",
    )
    p.add_argument(
        "--check-only",
        action="store_true",
        help="build env and program, print shapes and state sizes; compile and time nothing",
    )
    p.add_argument(
        "--trace",
        default=None,
        metavar="DIR",
        help="also record --trace-epochs real epochs per member count with jax.profiler.trace",
    )
    p.add_argument("--trace-epochs", type=int, default=3)
    p.add_argument(
        "--no-tensorboard", action="store_true", help="host phase without TensorBoard writes"
    )
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    tiny = args.tiny
    if args.members is None:
        args.members = TINY["members"] if tiny else "5,20"
    if args.steps is None:
        args.steps = TINY["steps"] if tiny else 8
    if args.repeats is None:
        args.repeats = TINY["repeats"] if tiny else 3
    if args.task is None:
        args.task = "lift"
    args.member_counts = [int(m) for m in args.members.split(",")]
    if min(args.member_counts) < 1 or args.steps < 1 or args.repeats < 1 or args.trace_epochs < 1:
        p.error("--members, --steps, --repeats and --trace-epochs must be >= 1")
    args.td3_overrides = dict(TINY["td3"]) if tiny else {}
    args.td3_overrides.update(args.td3)  # (field, value) pairs, parsed as the sweep parses them
    args.env_overrides = dict(args.env)
    return args


def build(args):
    """(env, TD3 config, num_envs per member, variants, seeds per variant, settings record)."""
    from pghrl_jax.envs.registry import make_env

    variants, seeds_per_variant, env_overrides, episode_length = DEFAULT_VARIANTS, 5, {}, None
    num_envs, config = 2048, None
    if args.sweep_preset is not None:
        from experiments.config import PRESETS, SweepConfig

        if args.sweep_preset not in PRESETS:
            raise SystemExit(
                f"--sweep-preset: unknown {args.sweep_preset!r}; choose from {sorted(PRESETS)}"
            )
        sweep = SweepConfig(**dict(PRESETS[args.sweep_preset], preset=args.sweep_preset))
        variants, seeds_per_variant = sweep.variants, sweep.seeds
        env_overrides, episode_length, num_envs = (
            sweep.train_env_overrides(),
            sweep.episode_length,
            sweep.num_envs,
        )
        config = sweep.td3()
        if args.td3_preset is not None and args.td3_preset != sweep.td3_preset:
            config = None  # an explicit preset wins
    if config is None:
        config = td3_preset(args.td3_preset or "parallel")
    if args.tiny:
        num_envs = TINY["num_envs"]
    num_envs = args.num_envs or num_envs
    variants = tuple(args.variants.split(",")) if args.variants else tuple(variants)
    seeds_per_variant = args.seeds_per_variant or seeds_per_variant
    # Every step updates (no random warm-up): the phases of a step in the bulk of a run.
    config = dataclasses.replace(config, learning_starts=0, **args.td3_overrides)  # validated there
    if args.task == "point_mass":
        if args.env_overrides:
            raise SystemExit("--env overrides EnvConfig fields of the MICO tasks, not point_mass")
        env = make_env("point_mass")
        env_overrides, variants = {}, ()
    else:
        extra = {} if episode_length is None else {"episode_length": episode_length}
        env_overrides = {**env_overrides, **args.env_overrides}
        env = make_env(args.task, **extra, **env_overrides)
    settings = {
        "task": args.task,
        "sweep_preset": args.sweep_preset,
        "env_overrides": env_overrides,
        "episode_length": env.episode_length,
        "variants": list(variants),
        "seeds_per_variant": seeds_per_variant,
        "tiny": args.tiny,
    }
    return env, config, num_envs, variants, seeds_per_variant, settings


def member_params(env, variants, seeds_per_variant: int, members: int):
    """Env params with a leading member axis: member i trains variants[i // seeds_per_variant]
    (cyclic), as the sweep's joint program does; None (the env's defaults) without variants."""
    if not variants:
        return None, []
    from pghrl_jax.rewards import variant_params

    names = [variants[(i // seeds_per_variant) % len(variants)] for i in range(members)]
    trees = [variant_params(n) for n in names]
    return jax.tree_util.tree_map(
        lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees
    ), names


# ----- output ----------------------------------------------------------------------------------


def table_rows(results: list[dict]) -> tuple[list[dict], list[str]]:
    """One row per phase; per member count its ms per step and share of the fused step; the
    ratio of the last count's time to the first's."""
    counts = [r["members"] for r in results]
    rows, columns = [], ["phase", "part_of", "calls/step"]
    for m in counts:
        columns += [f"ms/step@{m}", f"share@{m}", f"ovh@{m}"]
    if len(counts) > 1:
        columns.append(f"x({counts[-1]}/{counts[0]})")
    names = [n for n in PHASES if any(n in r["phases"] for r in results)]
    for name in names + ["sum_of_phases", "unaccounted", "fused_step"]:
        row = {"phase": name}
        for r in results:
            if name in r["phases"]:
                ph = r["phases"][name]
                row["part_of"], row["calls/step"] = (
                    ph["part_of"] or "",
                    round(ph["calls_per_step"], 4),
                )
                seconds = ph["seconds_per_step"]
                if ph.get("call_overhead_s") is not None:
                    row[f"ovh@{r['members']}"] = 1000 * ph["call_overhead_s"]
            else:
                seconds = r[f"{name}_s"]
            row[f"ms/step@{r['members']}"] = 1000 * seconds
            row[f"share@{r['members']}"] = f"{100 * seconds / r['fused_step_s']:.1f}%"
        if len(counts) > 1:
            first, last = row[f"ms/step@{counts[0]}"], row[f"ms/step@{counts[-1]}"]
            row[columns[-1]] = last / first if first > 0 else None
        rows.append(row)
    return rows, columns


def check_only(
    program: TD3Program, env, config: TD3Config, args, epoch_steps: int, settings: dict
) -> None:
    print(
        f"check only: {settings['task']} (obs {env.observation_size}, action {env.action_size}), "
        f"{program.num_envs} envs per member on {program.num_devices} device(s), batch {config.batch_size}, "
        f"{config.updates_per_step} updates per step, policy delay {config.policy_delay}, "
        f"buffer {config.buffer_size:,} per member, networks {config.actor_hidden_sizes} / "
        f"{config.critic_hidden_sizes} in {config.network_dtype}, matmul precision "
        f"{config.matmul_precision}; an epoch of the run "
        f"is {epoch_steps} steps; timing {args.steps}-step fused epochs, {args.repeats} repeats"
    )
    for m in args.member_counts:
        size = state_bytes(program._state_shapes(m))
        _, names = member_params(env, settings["variants"], settings["seeds_per_variant"], m)
        print(
            f"  {m} members ({m * program.num_envs:,} envs): state {size['total'] / 2**30:.2f} GiB "
            f"(replay {size['replay'] / 2**30:.2f}, env {size['env_state'] / 2**30:.2f}, "
            f"agents {size['agent'] / 2**30:.3f}); phases hold about one more env state"
            + (f"; variants {sorted(set(names))}" if names else "")
        )


def main(argv=None) -> None:
    args = parse_args(argv)
    env, config, num_envs, variants, seeds_per_variant, settings = build(args)
    devices = tuple(jax.local_devices())
    program = get_program(env, config, num_envs, devices)
    epoch_steps = max(
        1,
        math.ceil(
            _epoch_env_steps(config, None, config.checkpoint_every_env_steps is not None) / num_envs
        ),
    )
    if args.check_only:
        check_only(program, env, config, args, epoch_steps, settings)
        return
    record = environment_record()
    out = args.out or f"benchmarks/results/train_profile_{record['platform']}.json"
    payload = {
        "benchmark": "train_profile",
        "environment": record,
        "settings": settings,
        "td3_config": config.to_dict(),
        "results": [],
    }
    results = []
    for m in args.member_counts:
        env_params, names = member_params(env, variants, seeds_per_variant, m)
        row, state = profile_members(program, env, config, m, env_params, names, args, epoch_steps)
        results.append(row)
        payload["results"] = results
        write_json(out, payload)  # after every member count: a run cut short keeps what it measured
        print(
            f"[{m} members] fused step {1000 * row['fused_step_s']:.3g} ms, "
            f"{row['env_steps_per_s']:,.0f} env steps/s (all members)",
            flush=True,
        )
        if args.trace:
            directory = os.path.join(args.trace, f"members_{m}")
            t0 = time.perf_counter()
            try:
                state = trace_epochs(
                    program,
                    state,
                    args.steps,
                    args.trace_epochs,
                    list(range(m)),
                    num_envs,
                    directory,
                    not args.no_tensorboard,
                )
                row["trace_dir"] = directory
                print(
                    f"[{m} members] traced {args.trace_epochs} epochs of {args.steps} steps into {directory} "
                    f"({time.perf_counter() - t0:.1f} s)",
                    flush=True,
                )
            except Exception as error:  # the timings stand without the trace (no CUPTI, say)
                row["trace_error"] = repr(error)
                print(f"[{m} members] trace failed: {error!r}", flush=True)
            write_json(out, payload)
        del state
    rows, columns = table_rows(results)
    print()
    print(
        f"{settings['task']}: {num_envs} envs per member, batch {config.batch_size}, "
        f"{config.updates_per_step} updates/step, {record['device']}"
    )
    print_table(rows, columns)
    print(
        "ovh: ms per call of an empty program with the phase's arguments, the host's cost of calling it, "
        "included in ms/step (the fused step pays it once an epoch)"
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
