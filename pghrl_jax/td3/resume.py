"""Checkpoints of a run's member groups: one store per group, saved and resumed together.

A group is a set of members (seeds) that shares files, e.g. one cell of a sweep; several groups
train in one program (``MemberGroup``). Each group's store holds only its members' slice of the
state (and the shared counters), so a cell's folder reads the same whether it trained alone or
beside other cells, and resumes either way.
"""

from __future__ import annotations

import dataclasses
import json
import os

import jax
import jax.numpy as jnp

from pghrl_jax.distributed import is_main_process
from pghrl_jax.files import write_atomically
from pghrl_jax.td3 import checkpoint as ckpt
from pghrl_jax.td3.config import HOST_ONLY_FIELDS, TD3Config
from pghrl_jax.td3.state import TrainingState


@dataclasses.dataclass(frozen=True)
class Prior:
    """What the calls before this one did, read from the checkpoint it resumes from: a killed call
    writes no summary of its own, so its checkpoints carry the count and the seconds."""

    training_calls: int = 0
    wall_seconds: float = 0.0
    compile_seconds: float = 0.0


def member_slice(state: TrainingState, start: int, stop: int) -> TrainingState:
    """Members ``start:stop`` of ``state`` (counters are shared)."""
    cut = lambda tree: jax.tree_util.tree_map(lambda x: x[start:stop], tree)
    return state.replace(
        agent=cut(state.agent), collect=cut(state.collect), replay=cut(state.replay)
    )


class GroupStores:
    """One ``CheckpointStore`` per member group; ``slices[i]`` are group i's members."""

    def __init__(self, directories: list[str], slices: list[tuple[int, int]], keep: int):
        self.stores = [ckpt.CheckpointStore(d, keep=keep) for d in directories]
        self.slices = slices

    @property
    def directory(self) -> str:
        return ", ".join(s.directory for s in self.stores)

    def latest_step(self) -> int | None:
        steps = {s.directory: s.latest_step() for s in self.stores}
        if len(set(steps.values())) > 1:
            raise ValueError(
                f"the groups' checkpoints are at different env steps ({steps}): "
                "train them in separate calls"
            )
        return next(iter(steps.values()))

    def save(self, step: int, state: TrainingState, *, save_replay: bool, meta: dict) -> None:
        for store, (a, b) in zip(self.stores, self.slices):
            store.save(step, member_slice(state, a, b), save_replay=save_replay, meta=meta)

    def write_config(self, config: TD3Config, run_infos: list[dict] | None = None) -> None:
        if not is_main_process():  # one process writes; every one reads them on resume
            return
        for i, store in enumerate(self.stores):
            ckpt.write_config(store.directory, config)
            if run_infos is not None:
                ckpt.write_run_info(store.directory, run_infos[i])

    def close(self) -> None:
        for store in self.stores:
            store.close()


def drop_rows_after(metrics_path: str, env_steps: int) -> None:
    """Forget curve rows logged after the state training continues from (a run killed after its
    last checkpoint logged them; the resumed run logs those env steps again)."""
    if not os.path.exists(metrics_path):
        return
    with open(metrics_path) as f:
        lines = [line for line in f if line.strip()]
    keep = [line for line in lines if json.loads(line).get("env_steps", 0) <= env_steps]
    if len(keep) != len(lines):
        write_atomically(metrics_path, "".join(keep))


def _check_resumable(directory: str, config: TD3Config, run_info: dict) -> TD3Config:
    saved_config = ckpt.read_config(directory)
    diff = {
        f.name: (getattr(saved_config, f.name), getattr(config, f.name))
        for f in dataclasses.fields(TD3Config)
        if getattr(saved_config, f.name) != getattr(config, f.name)
        and f.name not in HOST_ONLY_FIELDS
    }
    if diff:
        raise ValueError(f"cannot resume {directory}: TD3Config differs (saved, now): {diff}")
    saved_run = ckpt.read_run_info(directory)
    if saved_run != run_info:
        keys = set(saved_run) | set(run_info)
        diff = {
            k: (saved_run.get(k), run_info.get(k))
            for k in keys
            if saved_run.get(k) != run_info.get(k)
        }
        raise ValueError(f"cannot resume {directory}: run settings differ (saved, now): {diff}")
    return saved_config


def restore_for_resume(
    program, stores: GroupStores, step: int, config: TD3Config, run_infos: list[dict]
):
    """The training state at ``step`` from every group's store, members in group order."""
    parts, meta, counters, save_replay = [], None, None, None
    for store, run_info in zip(stores.stores, run_infos):
        saved_config = _check_resumable(store.directory, config, run_info)
        save_replay = saved_config.save_replay
        abstract = program.abstract_state(len(run_info["seeds"]))
        items = {name: getattr(abstract, name) for name in ckpt.STATE_ITEMS}
        if save_replay:
            items[ckpt.REPLAY_ITEM] = abstract.replay
        items[ckpt.META_ITEM] = None
        restored = store.restore(step, items)
        counters = restored["counters"] if counters is None else counters
        meta = restored[ckpt.META_ITEM] if meta is None else meta
        replay = restored[ckpt.REPLAY_ITEM] if save_replay else None
        parts.append((restored["agent"], restored["collect"], replay))
    join = lambda trees: jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *trees)
    num_members = sum(len(r["seeds"]) for r in run_infos)
    agent = program.place(join([p[0] for p in parts]), program.shardings.agent)
    collect = program.place(join([p[1] for p in parts]), program.shardings.collect)
    if save_replay:
        replay = program.place(join([p[2] for p in parts]), program.shardings.replay)
    else:
        # No buffer saved: start a fresh one and wait for it to refill before updating again.
        replay = program.empty_replay(num_members)
        counters = program.place(
            counters.replace(buffer_train_steps=jnp.zeros((), jnp.int32)),
            program.shardings.counters,
        )
    state = TrainingState(counters=counters, agent=agent, collect=collect, replay=replay)
    # Checkpoints written before the call count was kept were written by at least one call.
    prior = Prior(
        training_calls=int(meta.get("training_calls", 1)),
        wall_seconds=float(meta["wall_seconds"]),
        compile_seconds=float(meta.get("compile_seconds", 0.0)),
    )
    return state, prior


def save(
    stores: GroupStores,
    state: TrainingState,
    config: TD3Config,
    env_steps: int,
    prior: Prior,
    wall_seconds: float,
    compile_seconds: float,
) -> None:
    meta = {
        "env_steps": env_steps,
        "train_steps": int(state.counters.train_steps),
        "wall_seconds": prior.wall_seconds + wall_seconds,
        "compile_seconds": prior.compile_seconds + compile_seconds,
        "training_calls": prior.training_calls + 1,
    }
    stores.save(env_steps, state, save_replay=config.save_replay, meta=meta)
