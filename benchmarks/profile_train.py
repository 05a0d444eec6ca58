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
import json
import math
import os
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

from benchmarks.common import compile_concurrently, environment_record, print_table, write_json
from pghrl_jax.distributed import host_values
from pghrl_jax.td3 import checkpoint as ckpt
from pghrl_jax.td3 import td3_preset
from pghrl_jax.td3.config import TD3Config
from pghrl_jax.td3.normalizer import normalizer_update
from pghrl_jax.td3.program import AXIS, TD3Program, _device_key, get_program
from pghrl_jax.td3.replay import Transition, replay_insert, replay_sample, transition_spec
from pghrl_jax.td3.train import (
    _epoch_env_steps,
    _mean_over_seeds,
    _raise_if_diverged,
    _summarize_epoch,
)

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

# name: (part of, what); the order of the table.
PHASES = {
    "act": (None, "actor + exploration noise for all envs (_act; normaliser update included)"),
    "normalizer": ("act", "observation normaliser update (normalizer_update)"),
    "env_step": (None, "batched env step of all members' envs (_step_envs)"),
    "record": (None, "replay insert + episode bookkeeping + metrics (_record)"),
    "replay_insert": ("record", "replay insert alone (replay_insert)"),
    "replay_sample": (None, "one batch per member (replay_sample)"),
    "critic_update": (None, "TD3 update off the delay step (update: target, critic grads, Adam)"),
    "actor_update": (
        None,
        "added on a delay step: actor grads, Adam, target nets (update - critic)",
    ),
    "finite_check": (None, "all-finite check of every member's parameters (ckpt.all_finite)"),
    "host_sync_logging": (None, "host work between epochs, per step of an epoch (train's loop)"),
}


def parse_args(argv=None) -> argparse.Namespace:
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
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a TD3Config field (repeatable; JSON values)",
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
    for text in args.td3:
        if "=" not in text:
            p.error(f"--td3 expects FIELD=VALUE, got {text!r}")
        key, value = text.split("=", 1)
        try:
            value = json.loads(value)
        except json.JSONDecodeError:
            pass
        args.td3_overrides[key.strip()] = tuple(value) if isinstance(value, list) else value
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
        env = make_env("point_mass")
        env_overrides, variants = {}, ()
    else:
        extra = {} if episode_length is None else {"episode_length": episode_length}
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


def _nbytes(tree) -> int:
    return int(
        sum(np.prod(x.shape) * np.dtype(x.dtype).itemsize for x in jax.tree_util.tree_leaves(tree))
    )


def state_bytes(state) -> dict:
    return {
        "replay": _nbytes(state.replay),
        "env_state": _nbytes(state.collect.env_state),
        "agent": _nbytes(state.agent),
        "total": _nbytes(state),
    }


# ----- the phase programs ----------------------------------------------------------------------


def _local_replay(replay):
    """Replay pointers carry a device axis, of size 1 inside shard_map (as in ``_local_epoch``)."""
    return replay.replace(position=replay.position[:, 0], size=replay.size[:, 0])


def _global_replay(replay):
    return replay.replace(position=replay.position[:, None], size=replay.size[:, None])


class Phase:
    """One phase as its own jitted ``shard_map`` program over the training program's mesh, and its
    empty twin: a program of the same arguments that computes nothing, whose call time is what
    calling a program with these arguments costs the host (the fused step pays it once an epoch)."""

    def __init__(self, program: TD3Program, fn, in_specs, out_specs, donate=(), twin=True):
        self.jitted = jax.jit(
            jax.shard_map(
                fn, mesh=program.mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False
            ),
            donate_argnums=donate,
        )
        self.compiled = None
        self.recompiled = False
        self.twin = (
            Phase(program, lambda *args: jnp.zeros((), jnp.float32), in_specs, P(), twin=False)
            if twin
            else None
        )

    def compile(self, *placeholders):
        self.compiled = self.jitted.lower(*placeholders).compile()
        if self.twin is not None:
            self.twin.compile(*placeholders)
        return self

    def __call__(self, *args):
        try:
            return self.compiled(*args)
        except (TypeError, ValueError):
            # Compiled on placeholders whose types (weak types, say) differ from the real inputs':
            # compile once more on these. Donated inputs are untouched by the refused call.
            if self.recompiled:
                raise
            self.compiled = self.jitted.lower(*args).compile()
            self.recompiled = True
            return self.compiled(*args)


def make_phases(program: TD3Program) -> dict[str, Phase]:
    specs = program.specs
    envs, rep = P(None, AXIS), P()  # (member, env or batch, ...) sharded; per member replicated
    c = program.config

    # Each returns what its phase makes, not the pass-through rest of its inputs: a program of its
    # own would copy those (the fused step's loop carry does not).
    def act(agent, collect, random_phase):
        agent, action, scale_key = jax.vmap(program._act, in_axes=(0, 0, None))(
            agent, collect, random_phase
        )
        return (agent.normalizer, agent.rng), action, scale_key

    def normalizer(norm, obs):
        return jax.vmap(lambda n, o: normalizer_update(n, o, axis_name=AXIS))(norm, obs)

    def env_step(env_state, action):
        return program._step_envs(env_state, action)

    def record(collect, replay, action, nstate, scale_key):
        collect, replay, metrics = jax.vmap(program._record)(
            collect, _local_replay(replay), action, nstate, scale_key
        )
        bookkeeping = (collect.noise_scale, collect.episode_return, collect.episode_length)
        return bookkeeping, _global_replay(replay), metrics

    def insert(replay, obs, action, nstate):
        def one(replay, obs, action, nstate):  # the transition as _record builds it
            terminated = nstate.done * (1.0 - nstate.info["truncated"])
            transition = Transition(
                obs=obs,
                action=action,
                reward=nstate.reward,
                next_obs=nstate.info["final_obs"],
                discount=1.0 - terminated,
            )
            return replay_insert(replay, transition, nstate.info["invalid"] < 0.5)

        return _global_replay(jax.vmap(one)(_local_replay(replay), obs, action, nstate))

    def sample(replay, rng):
        def one(replay, rng):  # the keys as _sample_and_update splits them
            _, sample_key, _ = jax.random.split(rng, 3)
            return replay_sample(replay, _device_key(sample_key), program.local_batch)

        return jax.vmap(one)(_local_replay(replay), rng)

    def update(agent, batch, is_delay_step, actor_frozen):
        def one(agent, batch):
            rng, _, target_key = jax.random.split(agent.rng, 3)
            return program.update(
                agent.replace(rng=rng), batch, target_key, is_delay_step, actor_frozen
            )

        return jax.vmap(one)(agent, batch)

    def finite(agent):
        return jax.vmap(ckpt.all_finite)(agent)

    phases = {
        "act": Phase(program, act, (rep, specs.collect, rep), (rep, envs, rep)),
        "env_step": Phase(program, env_step, (envs, envs), envs),
        "record": Phase(
            program,
            record,
            (specs.collect, specs.replay, envs, envs, rep),
            (envs, specs.replay, rep),
            donate=(1,),
        ),
        "replay_insert": Phase(
            program, insert, (specs.replay, envs, envs, envs), specs.replay, donate=(0,)
        ),
        "replay_sample": Phase(program, sample, (specs.replay, rep), envs),
        "update": Phase(program, update, (rep, envs, rep, rep), (rep, rep), donate=(0,)),
        "finite_check": Phase(program, finite, (rep,), rep),
    }
    if c.normalize_observations and not c.finetune_freeze_normalizer:
        phases["normalizer"] = Phase(program, normalizer, (rep, envs), rep)
    return phases


def _placed(program: TD3Program, tree, spec):
    sharding = NamedSharding(program.mesh, spec)
    return jax.tree_util.tree_map(lambda x: jax.device_put(x, sharding), tree)


def _median_seconds(call, repeats: int):
    """Median wall seconds of ``call()`` (blocked on its result) after one warm-up call; and the
    last result."""
    out = call()
    jax.block_until_ready(out)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = call()
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


# ----- the host's work between epochs ----------------------------------------------------------


class HostEpoch:
    """What ``train`` does on the host after every epoch, on the metrics of an epoch of
    ``epoch_steps`` steps: the program cache lookup, the metrics transfer, the divergence check,
    a row per member (JSON line and TensorBoard scalars) and the progress summary."""

    def __init__(self, program: TD3Program, seeds, num_envs: int, tensorboard: bool):
        self.program, self.seeds, self.num_envs = program, list(seeds), num_envs
        self.tmp = tempfile.TemporaryDirectory(prefix="profile_train_")
        self.lines = open(os.path.join(self.tmp.name, "metrics.jsonl"), "a")
        self.logger = None
        if tensorboard:
            try:
                from experiments.tensorboard import TensorBoardLogger

                self.logger = TensorBoardLogger(os.path.join(self.tmp.name, "tensorboard"))
            except ImportError:
                pass
        self.env_steps = 0

    def __call__(self, state, metrics, length: int):
        program = self.program
        program.compile_epoch(state, length)  # a cache hit, as every epoch of train
        state = program.conform(state)
        metrics = host_values(metrics)
        _raise_if_diverged(metrics, self.seeds, 0, self.num_envs, None)
        self.env_steps += length * self.num_envs
        gradient_steps = int(state.counters.update_steps)
        records = []
        for i, s in enumerate(self.seeds):
            records.append(
                {
                    "env_steps": self.env_steps,
                    "seed": s,
                    "seed_index": i,
                    "group": 0,
                    "gradient_steps": gradient_steps,
                    **_summarize_epoch(metrics, i),
                }
            )
        for record in records:
            self.lines.write(json.dumps(record, allow_nan=False) + "\n")
        self.lines.flush()
        if self.logger is not None:
            self.logger.write(records)
        _mean_over_seeds(records)
        return records

    def close(self):
        self.lines.close()
        if self.logger is not None:
            self.logger.close()
        self.tmp.cleanup()


def _tiled(metrics, epoch_steps: int):
    """Fresh device arrays shaped like an epoch of ``epoch_steps`` steps' metrics (a jax.Array
    caches its host copy, so every timed transfer needs new ones)."""

    def tile(x):
        reps = math.ceil(epoch_steps / x.shape[0])
        return jnp.copy(jnp.concatenate([x] * reps)[:epoch_steps])

    return jax.block_until_ready(jax.jit(lambda m: jax.tree_util.tree_map(tile, m))(metrics))


# ----- one member count ------------------------------------------------------------------------


def profile_members(
    program: TD3Program,
    env,
    config: TD3Config,
    members: int,
    env_params,
    member_names,
    args,
    epoch_steps: int,
) -> tuple[dict, object]:
    """Times every phase and the fused step for ``members`` members; (row, final state)."""
    M, U, steps, repeats = members, config.updates_per_step, args.steps, args.repeats
    seeds = list(range(M))
    state = program.init(seeds, env_params)
    size = state.replay.size  # mark the buffers full: sampling gathers from the whole capacity
    state = state.replace(
        replay=state.replay.replace(
            size=jax.device_put(
                np.full(size.shape, program.local_capacity, np.int32), size.sharding
            )
        )
    )
    memory = state_bytes(state)

    phases = make_phases(program)
    envs = P(None, AXIS)
    action0 = _placed(program, jnp.zeros((M, program.num_envs, env.action_size), jnp.float32), envs)
    spec = transition_spec(env.observation_size, env.action_size)
    batch0 = _placed(
        program,
        jax.tree_util.tree_map(
            lambda x: jnp.zeros((M, config.batch_size) + x.shape, x.dtype), spec
        ),
        envs,
    )
    flag = jnp.asarray(False)
    a, cl = state.agent, state.collect
    jobs = {
        "fused": lambda: program.compile_epoch(state, steps),
        "act": lambda: phases["act"].compile(a, cl, flag),
        "env_step": lambda: phases["env_step"].compile(cl.env_state, action0),
        "record": lambda: phases["record"].compile(cl, state.replay, action0, cl.env_state, a.rng),
        "replay_insert": lambda: phases["replay_insert"].compile(
            state.replay, cl.env_state.obs, action0, cl.env_state
        ),
        "replay_sample": lambda: phases["replay_sample"].compile(state.replay, a.rng),
        "update": lambda: phases["update"].compile(a, batch0, flag, flag),
        "finite_check": lambda: phases["finite_check"].compile(a),
    }
    if "normalizer" in phases:
        jobs["normalizer"] = lambda: phases["normalizer"].compile(a.normalizer, cl.env_state.obs)
    print(
        f"[{M} members] compiling the fused {steps}-step epoch and {len(jobs) - 1} phase programs at once",
        flush=True,
    )
    t0 = time.perf_counter()
    results = compile_concurrently(list(jobs.values()))
    compile_s = {name: s for name, (_, s) in zip(jobs, results)}
    print(f"[{M} members] compiled in {time.perf_counter() - t0:.1f} s", flush=True)
    epoch = results[0][0]

    # The fused step: the compiled epoch (donates its state), per step.
    holder = {"state": state}

    def fused():
        holder["state"], metrics = epoch(holder["state"])
        return metrics

    epoch_s, metrics = _median_seconds(fused, repeats)
    state = holder.pop("state")
    fused_step_s = epoch_s / steps
    per_call: dict[str, float] = {}
    overhead: dict[str, float] = {}  # the empty twin's call with the same arguments

    def twin(name, *args, phase=None):
        overhead[name], _ = _median_seconds(lambda: phases[phase or name].twin(*args), repeats)

    per_call["act"], (_, action, scale_key) = _median_seconds(
        lambda: phases["act"](state.agent, state.collect, flag), repeats
    )
    twin("act", state.agent, state.collect, flag)
    if "normalizer" in phases:
        per_call["normalizer"], _ = _median_seconds(
            lambda: phases["normalizer"](state.agent.normalizer, state.collect.env_state.obs),
            repeats,
        )
        twin("normalizer", state.agent.normalizer, state.collect.env_state.obs)
    per_call["env_step"], nstate = _median_seconds(
        lambda: phases["env_step"](state.collect.env_state, action), repeats
    )
    twin("env_step", state.collect.env_state, action)

    replay = {"r": state.replay}  # donated and threaded through the calls
    state = state.replace(replay=None)

    def rec():
        collect, replay["r"], m = phases["record"](
            state.collect, replay["r"], action, nstate, scale_key
        )
        return collect, m

    per_call["record"], _ = _median_seconds(rec, repeats)
    twin("record", state.collect, replay["r"], action, nstate, scale_key)

    def ins():
        replay["r"] = phases["replay_insert"](
            replay["r"], state.collect.env_state.obs, action, nstate
        )
        return replay["r"].position

    per_call["replay_insert"], _ = _median_seconds(ins, repeats)
    twin("replay_insert", replay["r"], state.collect.env_state.obs, action, nstate)
    nstate = None  # an env state's worth of memory
    # A new key every call: the same rows twice would gather from the cache.
    rngs = iter(
        [
            jax.device_put(jax.random.split(k, M), state.agent.rng.sharding)
            for k in jax.random.split(jax.random.PRNGKey(1), repeats + 1)
        ]
    )

    def smp():
        return phases["replay_sample"](replay["r"], next(rngs))

    per_call["replay_sample"], batch = _median_seconds(smp, repeats)
    twin("replay_sample", replay["r"], state.agent.rng)
    state = state.replace(replay=replay.pop("r"))

    trained = {"a": jax.tree_util.tree_map(jnp.copy, state.agent)}  # donated and threaded
    for name, delay in (("critic_update", False), ("delay_update", True)):
        delay_flag = jnp.asarray(delay)

        def upd(delay_flag=delay_flag):
            trained["a"], m = phases["update"](trained["a"], batch, delay_flag, flag)
            return m

        per_call[name], m = _median_seconds(upd, repeats)
        assert float(np.mean(np.asarray(m["actor_updated"]))) == float(delay)
    twin("critic_update", trained["a"], batch, flag, flag, phase="update")
    batch = trained = None
    # Not a program of its own (update's actor step is a closure): the difference of two that are;
    # at tiny shapes it is within the noise and may come out <= 0.
    delay_update_s = per_call.pop("delay_update")
    per_call["actor_update"] = delay_update_s - per_call["critic_update"]
    per_call["finite_check"], _ = _median_seconds(
        lambda: phases["finite_check"](state.agent), repeats
    )
    twin("finite_check", state.agent)

    host = HostEpoch(program, seeds, program.num_envs, tensorboard=not args.no_tensorboard)
    host_times = []
    try:
        for _ in range(repeats + 1):
            tiled = _tiled(metrics, epoch_steps)
            t0 = time.perf_counter()
            host(state, tiled, steps)
            host_times.append(time.perf_counter() - t0)
    finally:
        host.close()
    host_epoch_s = float(np.median(host_times[1:]))
    per_call["host_sync_logging"] = host_epoch_s

    calls = {
        "act": 1,
        "normalizer": 1,
        "env_step": 1,
        "record": 1,
        "replay_insert": 1,
        "replay_sample": U,
        "critic_update": U,
        "actor_update": U / config.policy_delay,
        "finite_check": 1,
        "host_sync_logging": 1 / epoch_steps,
    }
    rows = {}
    for name, (part_of, what) in PHASES.items():
        if name not in per_call:
            continue
        per_step = per_call[name] * calls[name]
        rows[name] = {
            "seconds_per_call": per_call[name],
            "calls_per_step": calls[name],
            "seconds_per_step": per_step,
            "share_of_fused": per_step / fused_step_s,
            "call_overhead_s": overhead.get(name),
            "part_of": part_of,
            "what": what,
        }
    top = sum(r["seconds_per_step"] for r in rows.values() if r["part_of"] is None)
    total_envs = M * program.num_envs
    recompiled = [n for n, ph in phases.items() if ph.recompiled]
    row = {
        "members": M,
        "member_variants": member_names,
        "num_envs_per_member": program.num_envs,
        "total_envs": total_envs,
        "num_devices": program.num_devices,
        "batch_size": config.batch_size,
        "updates_per_step": U,
        "policy_delay": config.policy_delay,
        "buffer_size": config.buffer_size,
        "observation_size": env.observation_size,
        "action_size": env.action_size,
        "steps_per_fused_epoch": steps,
        "log_epoch_steps": epoch_steps,
        "repeats": repeats,
        "fused_step_s": fused_step_s,
        "env_steps_per_s": total_envs / fused_step_s,
        "updates_per_s": U * M / fused_step_s,
        "host_sync_logging_per_epoch_s": host_epoch_s,
        "delay_update_s": delay_update_s,
        "sum_of_phases_s": top,
        "unaccounted_s": fused_step_s - top,
        "unaccounted_share": (fused_step_s - top) / fused_step_s,
        "phases": rows,
        "compile_s": compile_s,
        "compile_note": "measured while all of this row's programs compiled at once",
        "recompiled_on_real_inputs": recompiled,
        "state_bytes": memory,
        "params_finite": bool(np.all(np.asarray(metrics["params_finite"]))),
    }
    return row, state


def trace_epochs(
    program: TD3Program,
    state,
    length: int,
    epochs: int,
    seeds,
    num_envs: int,
    directory: str,
    tensorboard: bool,
):
    """``epochs`` real training epochs (the compiled epoch, then train's host work) under
    ``jax.profiler.trace(directory)``, after one untraced warm-up epoch."""
    epoch = program.compile_epoch(state, length)
    host = HostEpoch(program, seeds, num_envs, tensorboard)
    try:
        state, metrics = epoch(state)
        host(state, metrics, length)
        Path(directory).mkdir(parents=True, exist_ok=True)
        with jax.profiler.trace(directory):
            for i in range(epochs):
                with jax.profiler.StepTraceAnnotation("train_epoch", step_num=i):
                    with jax.profiler.TraceAnnotation("epoch_dispatch"):
                        state, metrics = epoch(state)
                    with jax.profiler.TraceAnnotation("host_sync_logging"):
                        host(state, metrics, length)
            jax.block_until_ready(state)
    finally:
        host.close()
    return state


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
        f"{config.critic_hidden_sizes}, matmul precision {config.matmul_precision}; an epoch of the run "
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
