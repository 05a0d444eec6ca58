"""The phases of one joint TD3 training step, each as its own compiled program (``bench_train
--profile``).

:data:`PHASES` names them and says what each covers; :func:`make_phases` builds them on a
:class:`~pghrl_jax.td3.program.TD3Program`'s mesh (same ``shard_map``, members vmapped, the
program's own functions), each with an empty twin that measures the host's cost of calling it.
:func:`_median_seconds` times a call; :func:`state_bytes` sizes a training state. The command line
and its description: :mod:`benchmarks.profile_train`.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

from pghrl_jax.td3 import checkpoint as ckpt
from pghrl_jax.td3.normalizer import normalizer_update
from pghrl_jax.td3.program import AXIS, TD3Program, _device_key, transition_of
from pghrl_jax.td3.replay import replay_insert, replay_sample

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
        agent, action, scale_key, noise = jax.vmap(program._act, in_axes=(0, 0, None))(
            agent, collect, random_phase
        )
        return (agent.normalizer, agent.rng, noise), action, scale_key

    def normalizer(norm, obs):
        return jax.vmap(lambda n, o: normalizer_update(n, o, axis_name=AXIS))(norm, obs)

    def env_step(env_state, action):
        return program._step_envs(env_state, action)

    def record(collect, replay, action, nstate, scale_key):
        collect, replay, metrics = jax.vmap(program._record)(
            collect, _local_replay(replay), action, nstate, scale_key, collect.noise
        )
        bookkeeping = (collect.noise_scale, collect.episode_return, collect.episode_length)
        return bookkeeping, _global_replay(replay), metrics

    def insert(replay, obs, action, nstate):
        def one(replay, obs, action, nstate):  # the insert of TD3Program._record
            transition = transition_of(obs, action, nstate)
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
