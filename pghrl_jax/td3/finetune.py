"""Starting a run from another run: its checkpoint (actors, critics, targets, normaliser) or a
policy file (actors and normalisers), one source seed per member or one for all."""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp

from pghrl_jax.td3 import checkpoint as ckpt
from pghrl_jax.td3.config import TD3Config
from pghrl_jax.td3.normalizer import NormalizerState, normalizer_refit_misfits, normalizer_reweight

ARCHITECTURE_FIELDS = (
    "actor_hidden_sizes",
    "critic_hidden_sizes",
    "layer_norm",
    "num_critics",
    "normalize_observations",
)


def load_finetune_agent(program, init_from: str, num_seeds: int):
    """Actor/critic params, targets and normaliser from the latest checkpoint in ``init_from``."""
    source_config = ckpt.read_config(init_from)
    source_run = ckpt.read_run_info(init_from)
    mismatched = [
        f for f in ARCHITECTURE_FIELDS if getattr(source_config, f) != getattr(program.config, f)
    ]
    if mismatched:
        raise ValueError(
            f"init_from={init_from!r} was trained with a different network/normaliser: "
            + ", ".join(
                f"{f}={getattr(source_config, f)!r} (now {getattr(program.config, f)!r})"
                for f in mismatched
            )
        )
    for field in ("observation_size", "action_size"):
        if source_run[field] != getattr(program.env, field):
            raise ValueError(
                f"init_from={init_from!r} has {field}={source_run[field]}, the env has {getattr(program.env, field)}"
            )
    source_seeds = len(source_run["seeds"])
    _check_source_seeds(init_from, source_seeds, num_seeds)
    store = ckpt.CheckpointStore(init_from, keep=source_config.keep_checkpoints)
    step = store.latest_step()
    if step is None:
        raise FileNotFoundError(f"init_from={init_from!r} holds no complete checkpoint")
    abstract_agent = program.abstract_state(source_seeds).agent
    agent = store.restore(step, {"agent": abstract_agent})["agent"]
    store.close()
    return _per_seed(agent, num_seeds)


def finetune_normalizer(
    normalizer: NormalizerState, config: TD3Config, first_obs: jax.Array
) -> NormalizerState:
    """The source run's normaliser (one per seed), as the config asks: its misfit features refitted
    on the new env's first observations ``first_obs`` (seed, env, obs), then re-weighted."""
    if config.finetune_refit_rms is not None:
        normalizer = jax.vmap(
            lambda n, o: normalizer_refit_misfits(n, o, config.finetune_refit_rms)
        )(normalizer, first_obs)
    if config.finetune_normalizer_count is not None:
        normalizer = jax.vmap(lambda n: normalizer_reweight(n, config.finetune_normalizer_count))(
            normalizer
        )
    return normalizer


def _check_source_seeds(init_from: str, source_seeds: int, num_seeds: int) -> None:
    if source_seeds not in (1, num_seeds):
        raise ValueError(
            f"init_from={init_from!r} holds {source_seeds} seeds; fine-tuning needs 1 (broadcast) or {num_seeds}"
        )


def _per_seed(tree, num_seeds: int):
    """``tree`` (leading seed axis of 1 or ``num_seeds``) with ``num_seeds`` seeds: one source
    seed starts every seed."""
    if jax.tree_util.tree_leaves(tree)[0].shape[0] == num_seeds:
        return tree
    return jax.tree_util.tree_map(lambda x: jnp.repeat(x, num_seeds, axis=0), tree)


def load_finetune_policy(program, path: str, num_seeds: int):
    """Actors and normalisers from a policy file (``checkpoint.save_policy``), one per seed."""
    abstract = program.abstract_state(1).agent
    actor, normalizer = ckpt.load_policy(path, abstract.actor_params, abstract.normalizer)
    _check_source_seeds(path, jax.tree_util.tree_leaves(actor)[0].shape[0], num_seeds)
    return _per_seed((actor, normalizer), num_seeds)


def _join(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *trees)


def finetune_state(program, config: TD3Config, seeds, env_params, sources: list[tuple[str, int]]):
    """A fresh state whose agents start from ``sources``, one ``(path, members)`` per group in
    member order: all policy files (actors and normalisers; fresh critics warm up alone for
    ``config.critic_warmup_env_steps``) or all checkpoint directories (actors, critics, targets)."""
    files = [os.path.isfile(path) for path, _ in sources]
    if any(files) and not all(files):
        raise ValueError(
            f"init_from: mix of policy files and checkpoint directories {[p for p, _ in sources]}; "
            "train them in separate calls"
        )
    if all(files):
        actor, normalizer = _join([load_finetune_policy(program, p, n) for p, n in sources])
        state = program.init(
            seeds,
            env_params,
            random_warmup=False,
            critic_warmup_env_steps=config.critic_warmup_env_steps,
        )
        # The target starts as a copy (a separate buffer: the epoch donates every state buffer).
        agent = state.agent.replace(
            actor_params=actor,
            target_actor_params=jax.tree_util.tree_map(jnp.copy, actor),
            normalizer=finetune_normalizer(normalizer, config, state.collect.env_state.obs),
        )
    else:
        loaded = _join([load_finetune_agent(program, p, n) for p, n in sources])
        state = program.init(seeds, env_params, random_warmup=False)
        agent = state.agent.replace(
            actor_params=loaded.actor_params,
            critic_params=loaded.critic_params,
            target_actor_params=loaded.target_actor_params,
            target_critic_params=loaded.target_critic_params,
            normalizer=finetune_normalizer(loaded.normalizer, config, state.collect.env_state.obs),
        )
    return state.replace(agent=program.place(agent, program.shardings.agent))
