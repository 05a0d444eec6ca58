"""TD3 losses (Fujimoto et al. 2018) as pure functions of parameters and a batch.

Observations arrive already normalised; ``discount`` is 1 - terminated (time-outs keep 1 so
the target bootstraps through them), and gamma is applied here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pghrl_jax.td3.networks import TD3Networks


def td3_target(
    networks: TD3Networks,
    target_actor_params,
    target_critic_params,
    reward: jax.Array,
    discount: jax.Array,
    next_obs: jax.Array,
    noise_key: jax.Array,
    *,
    gamma: float,
    target_noise: float,
    target_noise_clip: float,
    reward_scale: float = 1.0,
) -> jax.Array:
    """Clipped double-Q target with target policy smoothing: r + gamma*d*min_i Q'_i(s', a'),
    a' = clip(pi'(s') + clip(N(0, sigma), -c, c), -1, 1). No gradient flows through it."""
    next_action = networks.act(target_actor_params, next_obs)
    noise = jax.random.normal(noise_key, next_action.shape, next_action.dtype) * target_noise
    noise = jnp.clip(noise, -target_noise_clip, target_noise_clip)
    next_action = jnp.clip(next_action + noise, -1.0, 1.0)
    next_q = jnp.min(networks.q_values(target_critic_params, next_obs, next_action), axis=0)
    target = reward_scale * reward + gamma * discount * next_q
    return jax.lax.stop_gradient(target)


def critic_loss(
    critic_params, networks: TD3Networks, obs: jax.Array, action: jax.Array, target: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Sum over critics of the mean squared TD error; returns (loss, mean Q of critic 0)."""
    q = networks.q_values(critic_params, obs, action)  # (num_critics, batch)
    loss = jnp.sum(jnp.mean((q - target[None]) ** 2, axis=-1))
    return loss, jnp.mean(q[0])


def actor_loss(
    actor_params,
    critic_params,
    networks: TD3Networks,
    obs: jax.Array,
    action: jax.Array | None = None,
    bc_alpha: float | None = None,
) -> jax.Array:
    """Deterministic policy gradient through the first critic: -mean Q_1(s, pi(s)).

    With ``bc_alpha`` (TD3+BC, Fujimoto & Gu 2021): -lambda mean Q_1(s, pi(s)) + mean (pi(s) - a)^2
    over the batch's actions ``a``, lambda = bc_alpha / mean |Q_1(s, pi(s))| (no gradient through
    lambda), so the pull towards the actions in the buffer does not depend on the scale of Q.
    """
    pi = networks.act(actor_params, obs)
    q = networks.first_q(critic_params, obs, pi)
    if bc_alpha is None:
        return -jnp.mean(q)
    lam = bc_alpha / jax.lax.stop_gradient(jnp.mean(jnp.abs(q)) + 1e-8)
    return -lam * jnp.mean(q) + jnp.mean((pi - action) ** 2)
