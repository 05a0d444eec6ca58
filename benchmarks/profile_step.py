"""One member count of ``bench_train --profile``: the fused step and every phase timed, the host's
work between epochs, and real epochs traced with ``jax.profiler``.

:func:`profile_members` gives the row of the profile's JSON for one member count;
:class:`HostEpoch` does what ``train`` does on the host after every epoch; :func:`trace_epochs`
records epochs for TensorBoard or Perfetto. The command line: :mod:`benchmarks.profile_train`.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P

from benchmarks.common import compile_concurrently
from benchmarks.profile_phases import PHASES, _median_seconds, _placed, make_phases, state_bytes
from pghrl_jax.distributed import host_values
from pghrl_jax.td3.config import TD3Config
from pghrl_jax.td3.program import AXIS, TD3Program
from pghrl_jax.td3.replay import transition_spec
from pghrl_jax.td3.train import _mean_over_seeds, _raise_if_diverged, _summarize_epoch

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
