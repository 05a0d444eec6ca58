"""Checkpoints of the whole training state with Orbax, crash-safe.

Layout of ``checkpoint_dir``::

    td3_config.json          the TD3Config (compared on resume)
    run.json                 num_envs, seeds, devices, env sizes (compared on resume)
    <env_steps>/             one Orbax step per checkpoint, at most ``keep`` of them
        counters/ agent/ collect/ [replay/] meta/

A policy file (``save_policy``) is the small, portable part: actors and observation
normalisers of all seeds (leading seed axis) in Flax msgpack; fine-tuning can start from one
(``train(init_from=<file>)``) where the full checkpoint did not travel.

Orbax writes each step into a temporary directory and renames it only once complete, so a
process killed mid-save (kill -9 included) leaves the previous complete step as the latest;
leftover temporaries are deleted when the store is opened again (by this module, one after
the other: Orbax 0.12.13's own ``cleanup_tmp_directories`` removes nested temporaries
concurrently and can fail with FileNotFoundError). Saves are synchronous: the trainer donates
its state buffers to the next epoch, so nothing may still be reading them.
"""

from __future__ import annotations

import json
import os
import shutil
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from pghrl_jax.distributed import barrier, is_main_process
from pghrl_jax.files import write_atomically
from pghrl_jax.td3.config import TD3Config
from pghrl_jax.td3.errors import TrainingDiverged

CONFIG_FILE = "td3_config.json"
RUN_FILE = "run.json"
STATE_ITEMS = ("counters", "agent", "collect")
REPLAY_ITEM = "replay"
META_ITEM = "meta"
ORBAX_TMP_MARKER = ".orbax-checkpoint-tmp"  # in the names of steps Orbax has not finalised


def all_finite(tree) -> jax.Array:
    leaves = [
        jnp.all(jnp.isfinite(x))
        for x in jax.tree_util.tree_leaves(tree)
        if jnp.issubdtype(x.dtype, jnp.inexact)
    ]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.array(True)


def _write_json_atomically(path: str, value: Any) -> None:
    write_atomically(path, json.dumps(value, indent=2, sort_keys=True))


def write_config(directory: str, config: TD3Config) -> None:
    os.makedirs(directory, exist_ok=True)
    _write_json_atomically(os.path.join(directory, CONFIG_FILE), config.to_dict())


def read_config(directory: str) -> TD3Config:
    path = os.path.join(directory, CONFIG_FILE)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path} not found: {directory} is not a TD3 checkpoint directory")
    with open(path) as f:
        return TD3Config.from_dict(json.load(f))


def write_run_info(directory: str, info: dict[str, Any]) -> None:
    os.makedirs(directory, exist_ok=True)
    _write_json_atomically(os.path.join(directory, RUN_FILE), info)


def read_run_info(directory: str) -> dict[str, Any]:
    path = os.path.join(directory, RUN_FILE)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path} not found: {directory} is not a TD3 checkpoint directory")
    with open(path) as f:
        return json.load(f)


def remove_incomplete_steps(directory: str) -> list[str]:
    """Delete step directories a killed save left unfinalised; returns their names."""
    if not os.path.isdir(directory):
        return []
    removed = sorted(n for n in os.listdir(directory) if ORBAX_TMP_MARKER in n)
    for name in removed:
        shutil.rmtree(os.path.join(directory, name), ignore_errors=False)
    return removed


def has_checkpoint(directory: str) -> bool:
    """Whether ``directory`` holds a finished checkpoint: Orbax names a step's folder by its env
    step only once the step is complete (a killed save leaves a temporary name), and the config
    files written beside the steps do not count."""
    return os.path.isdir(directory) and any(
        n.isdigit() and os.path.isdir(os.path.join(directory, n)) for n in os.listdir(directory)
    )


def latest_checkpoint_step(directory: str) -> int:
    """The env step of the newest finished checkpoint in ``directory`` (0 when there is none),
    read off the folder names without opening Orbax."""
    if not os.path.isdir(directory):
        return 0
    steps = [
        int(n)
        for n in os.listdir(directory)
        if n.isdigit() and os.path.isdir(os.path.join(directory, n))
    ]
    return max(steps, default=0)


def _pack(tree) -> dict[str, Any]:
    """Non-empty leaves by flat index: Orbax refuses zero-size arrays, which MJX data holds
    (e.g. ``act`` for a model without actuator state)."""
    leaves = jax.tree_util.tree_leaves(tree)
    return {f"{i:05d}": leaf for i, leaf in enumerate(leaves) if getattr(leaf, "size", 1) != 0}


def _unpack(abstract, restored: dict[str, Any]):
    leaves, treedef = jax.tree_util.tree_flatten(abstract)
    out = []
    for i, leaf in enumerate(leaves):
        key = f"{i:05d}"
        if key in restored:
            out.append(restored[key])
        else:
            sharding = getattr(leaf, "sharding", None)
            empty = jnp.zeros(leaf.shape, leaf.dtype)
            out.append(jax.device_put(empty, sharding) if sharding is not None else empty)
    return jax.tree_util.tree_unflatten(treedef, out)


class CheckpointStore:
    """An Orbax CheckpointManager keyed by env steps (per seed).

    Under several processes (``pghrl_jax.distributed``) every process opens the same (shared)
    directory and takes part in every save and restore: each writes and reads the shards of its
    own devices, process 0 the metadata. A checkpoint restores onto any process count that has
    the same devices along the env axis (``run.json``'s ``num_devices``)."""

    def __init__(self, directory: str, *, keep: int):
        self.directory = os.path.abspath(directory)
        if is_main_process():  # one process deletes, the others wait for it
            remove_incomplete_steps(self.directory)
        barrier(f"checkpoint store {self.directory}")
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep,
            create=True,
            enable_async_checkpointing=False,
            cleanup_tmp_directories=False,
        )
        # Handlers named up front: a store opened on an existing folder (a resume) reads each
        # item's metadata (what `restore` checks saved leaves against) instead of None + a warning.
        handlers = {name: ocp.StandardCheckpointHandler() for name in (*STATE_ITEMS, REPLAY_ITEM)}
        handlers[META_ITEM] = ocp.JsonCheckpointHandler()
        self._manager = ocp.CheckpointManager(
            self.directory, options=options, item_handlers=handlers
        )

    def latest_step(self) -> int | None:
        return self._manager.latest_step()

    def all_steps(self) -> list[int]:
        return list(self._manager.all_steps())

    def save(self, step: int, state, *, save_replay: bool, meta: dict[str, Any]) -> None:
        """Save ``state`` (a TrainingState); refuses non-finite parameters so the last good
        checkpoint is never replaced by a diverged one."""
        if not bool(all_finite(state.agent)):
            raise TrainingDiverged(
                f"refusing to checkpoint non-finite parameters at env step {step}; "
                f"last good checkpoint: {self.latest_step()} in {self.directory}"
            )
        items = {name: ocp.args.StandardSave(_pack(getattr(state, name))) for name in STATE_ITEMS}
        if save_replay:
            items[REPLAY_ITEM] = ocp.args.StandardSave(_pack(state.replay))
        items[META_ITEM] = ocp.args.JsonSave(meta)
        self._manager.save(step, args=ocp.args.Composite(**items), force=True)
        self._manager.wait_until_finished()

    def restore(self, step: int, abstract: dict[str, Any]) -> dict[str, Any]:
        """Restore the named items; ``abstract`` maps item name -> pytree of ShapeDtypeStructs
        (with shardings), plus ``meta`` -> None to read the JSON metadata. A checkpoint written
        before a field was appended to an item (e.g. ``Counters.actor_frozen_train_steps``)
        lacks that item's last leaves: they restore as zeros; any other mismatch is an error."""
        saved = self._manager.item_metadata(step)
        args = {}
        for name, target in abstract.items():
            if name == META_ITEM:
                args[name] = ocp.args.JsonRestore()
                continue
            packed = _pack(target)
            tree = getattr(saved[name], "tree", None) if name in saved.keys() else None
            if isinstance(tree, dict) and set(tree) < set(packed):
                missing = sorted(set(packed) - set(tree))
                if tree and min(missing) < max(tree):
                    raise ValueError(
                        f"checkpoint step {step} in {self.directory}: item {name!r} lacks "
                        f"leaves {missing} in the middle: written by an incompatible version"
                    )
                packed = {k: v for k, v in packed.items() if k in tree}
            args[name] = ocp.args.StandardRestore(packed)
        restored = self._manager.restore(step, args=ocp.args.Composite(**args))
        return {
            name: restored[name] if name == META_ITEM else _unpack(target, restored[name])
            for name, target in abstract.items()
        }

    def close(self) -> None:
        self._manager.close()


def save_policy(path: str, actor_params, normalizer) -> None:
    """Actors and normalisers of all seeds (leading seed axis) as one msgpack file, atomically."""
    from flax import serialization

    write_atomically(
        path,
        serialization.to_bytes(jax.device_get({"actor": actor_params, "normalizer": normalizer})),
    )


def _read_policy_file(path: str) -> dict:
    """The nested dict of arrays a policy file holds; ValueError for a file that is not msgpack."""
    from flax import serialization

    with open(path, "rb") as f:
        raw = f.read()
    try:
        return serialization.msgpack_restore(raw)
    except Exception as exc:  # msgpack raises several types for a file that is not msgpack
        raise ValueError(f"{path}: not a policy file ({exc})") from None


def select_policy_seeds(path: str, out_path: str, seeds) -> None:
    """Write the policy file ``path``'s seeds ``seeds`` (indices on its seed axis, in that order)
    to ``out_path``. Why: a fine-tuning run takes one source seed per seed it trains (or one for
    all), so a short check of a few seeds starts from a file holding just those."""
    from flax import serialization

    stored = _read_policy_file(path)
    held = {int(np.shape(x)[0]) for x in jax.tree_util.tree_leaves(stored)}
    if len(held) != 1:
        raise ValueError(
            f"{path}: leaves disagree on the seed count ({sorted(held)}): not a policy file"
        )
    count, seeds = held.pop(), [int(s) for s in seeds]
    if not seeds or any(not 0 <= s < count for s in seeds):
        raise ValueError(f"{path} holds seeds 0..{count - 1}; asked for {seeds}")
    picked = jax.tree_util.tree_map(lambda x: np.asarray(x)[seeds], stored)
    write_atomically(out_path, serialization.msgpack_serialize(picked))


def policy_template(networks, observation_size: int, num_seeds: int = 1):
    """Abstract (actor, normaliser) with a leading seed axis: the templates ``load_policy`` takes."""
    from pghrl_jax.td3.normalizer import normalizer_init

    actor = jax.eval_shape(lambda k: networks.init(k)[0], jax.random.PRNGKey(0))
    norm = jax.eval_shape(lambda: normalizer_init(observation_size))
    stack = lambda t: jax.tree_util.tree_map(
        lambda x: jax.ShapeDtypeStruct((num_seeds, *x.shape), x.dtype), t
    )  # noqa: E731
    return stack(actor), stack(norm)


def load_policy(path: str, template_actor, template_normalizer):
    """``save_policy``'s actors and normalisers, seed axis kept. The templates (arrays or
    ShapeDtypeStructs, any seed count) fix the structure; every leaf must match their shapes
    past the seed axis, else ValueError (a policy of other network sizes or observations)."""
    from flax import serialization

    template = {"actor": template_actor, "normalizer": template_normalizer}
    zeros = jax.tree_util.tree_map(lambda t: jnp.zeros(t.shape, t.dtype), template)
    stored = _read_policy_file(path)
    # from_bytes drops entries the template lacks (a LayerNorm, say): require the same entries.
    have = {jax.tree_util.keystr(k) for k, _ in jax.tree_util.tree_flatten_with_path(stored)[0]}
    want = {
        jax.tree_util.keystr(k)
        for k, _ in jax.tree_util.tree_flatten_with_path(serialization.to_state_dict(zeros))[0]
    }
    if have != want:
        raise ValueError(
            f"{path}: entries differ from these networks' (only in the file: {sorted(have - want)[:4]}; "
            f"only in the networks: {sorted(want - have)[:4]}): trained with other network sizes or options"
        )
    tree = serialization.from_state_dict(zeros, stored)
    seeds = set()
    for (where, got), want in zip(
        jax.tree_util.tree_flatten_with_path(tree)[0], jax.tree_util.tree_leaves(zeros)
    ):
        got = jnp.asarray(got)
        if got.ndim != want.ndim or got.shape[1:] != want.shape[1:]:
            raise ValueError(
                f"{path}: {jax.tree_util.keystr(where)} has shape {got.shape}, these networks need "
                f"(seeds, {', '.join(map(str, want.shape[1:]))}): trained with other network sizes or observations"
            )
        seeds.add(got.shape[0])
    if len(seeds) != 1:
        raise ValueError(f"{path}: leaves disagree on the number of seeds ({sorted(seeds)})")
    tree = jax.tree_util.tree_map(lambda a, t: jnp.asarray(a, t.dtype), tree, zeros)
    return tree["actor"], tree["normalizer"]
