"""Behaviour cloning of the TD3 actor from demonstrations: supervised (obs -> action) regression.

Generic: it sees arrays of observations and actions, not where they came from. The result is an
actor and an observation normaliser in the trainer's own format (`make_networks`, the running
normaliser fitted once on the demonstrations), so a policy file written from it starts TD3
fine-tuning exactly as a lift policy does (`train(..., init_from=<policy file>)`: actors only,
fresh critics warm up first), and `evaluate` runs it unchanged.

Every seed is trained at once (vmapped) from its own initialisation and minibatch order on the
same demonstrations.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from pghrl_jax.td3.config import TD3Config
from pghrl_jax.td3.evaluate import make_policy
from pghrl_jax.td3.networks import make_networks
from pghrl_jax.td3.normalizer import NormalizerState, normalizer_init, normalizer_update


def _check_demonstrations(
    obs: np.ndarray, actions: np.ndarray, observation_size: int, action_size: int
) -> None:
    if obs.ndim != 2 or actions.ndim != 2 or obs.shape[0] != actions.shape[0]:
        raise ValueError(
            f"demonstrations need obs (N, obs) and actions (N, actions), got {obs.shape} and {actions.shape}"
        )
    if obs.shape[1] != observation_size or actions.shape[1] != action_size:
        raise ValueError(
            f"demonstrations have obs size {obs.shape[1]} and action size {actions.shape[1]}; "
            f"the env has {observation_size} and {action_size}"
        )
    if obs.shape[0] == 0:
        raise ValueError("no demonstration transitions")
    if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(actions))):
        raise ValueError("demonstrations hold NaN or inf")
    if np.any(np.abs(actions) > 1.0 + 1e-6):
        raise ValueError("demonstration actions must lie in [-1, 1] (the actor's tanh range)")


def behavior_cloning(
    config: TD3Config,
    observation_size: int,
    action_size: int,
    obs: np.ndarray,
    actions: np.ndarray,
    seeds: list[int],
    *,
    steps: int,
    batch_size: int = 1024,
    learning_rate: float = 1e-3,
    chunk: int = 500,
    progress: Callable[[int, np.ndarray], None] | None = None,
) -> tuple[dict, NormalizerState, np.ndarray]:
    """Actors (leading seed axis) for an env of these sizes, fitted to ``actions`` (N, A) at
    ``obs`` (N, O) by mean squared error, Adam at ``learning_rate`` with cosine decay to 0 over ``steps`` minibatches.

    The normaliser (when ``config.normalize_observations``) holds the demonstrations' statistics,
    the same for every seed. ``progress(steps_done, loss_per_seed)`` is called every ``chunk``
    steps. Returns (actor params, normaliser, loss per seed and chunk).
    """
    if steps < 1 or batch_size < 1 or chunk < 1:
        raise ValueError(
            f"steps, batch_size and chunk must be >= 1, got {steps}, {batch_size}, {chunk}"
        )
    if not seeds:
        raise ValueError("behavior_cloning needs at least one seed")
    obs = np.asarray(obs, np.float32)
    actions = np.asarray(actions, np.float32)
    _check_demonstrations(obs, actions, observation_size, action_size)
    networks = make_networks(config, observation_size, action_size)
    normalizer = normalizer_update(normalizer_init(obs.shape[1]), jnp.asarray(obs))
    data_obs, data_actions = jnp.asarray(obs), jnp.asarray(actions)
    tx = optax.adam(optax.cosine_decay_schedule(learning_rate, steps))
    policy = make_policy(networks, config)  # the evaluation's and the trainer's own obs -> action

    def loss_fn(params, obs_batch, action_batch):
        predicted = policy(params, normalizer, obs_batch)
        return jnp.mean(jnp.sum((predicted - action_batch) ** 2, axis=-1))

    def init(key):
        params = networks.init(key)[0]
        return params, tx.init(params)

    @jax.jit
    def run_chunk(
        carry, keys, all_obs, all_actions
    ):  # keys (seeds, n, 2); the data as arguments, not constants
        def one_step(carry, key):
            params, opt_state = carry
            idx = jax.random.randint(key, (batch_size,), 0, all_obs.shape[0])
            loss, grads = jax.value_and_grad(loss_fn)(params, all_obs[idx], all_actions[idx])
            updates, opt_state = tx.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        def per_seed(c, k):
            c, losses = jax.lax.scan(one_step, c, k)
            return c, jnp.mean(losses)

        return jax.vmap(per_seed)(carry, keys)

    seed_keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    init_keys, batch_keys = jax.vmap(jax.random.split, out_axes=1)(seed_keys)
    carry = jax.vmap(init)(init_keys)
    losses, done = [], 0
    while done < steps:
        n = min(chunk, steps - done)
        keys = jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, done), n))(batch_keys)
        carry, loss = run_chunk(carry, keys, data_obs, data_actions)
        done += n
        losses.append(np.asarray(loss))
        if progress is not None:
            progress(done, losses[-1])
    params = carry[0]
    stacked_normalizer = jax.tree_util.tree_map(
        lambda x: jnp.repeat(x[None], len(seeds), axis=0), normalizer
    )
    return params, stacked_normalizer, np.stack(losses, axis=1)
