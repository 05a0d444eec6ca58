"""Deterministic tanh actor and an ensemble of Q critics (Flax linen).

The critics are one module vmapped over a leading ensemble axis, so all of them run as one
batched matmul and their parameters are a single stacked pytree.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from pghrl_jax.td3.config import TD3Config


class MLP(nn.Module):
    """Dense layers (LayerNorm optional) computed in ``dtype``; float32 parameters and output."""

    hidden_sizes: Sequence[int]
    output_size: int
    layer_norm: bool = False
    precision: str = "highest"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        precision = jax.lax.Precision[self.precision.upper()]
        dtype = jnp.dtype(self.dtype)
        for size in self.hidden_sizes:
            x = nn.Dense(size, precision=precision, dtype=dtype)(x)
            if self.layer_norm:
                x = nn.LayerNorm(dtype=dtype)(x)  # its statistics in float32 (Flax's rule)
            x = nn.relu(x)
        x = nn.Dense(self.output_size, precision=precision, dtype=dtype)(x)
        return x.astype(jnp.float32)


class Actor(nn.Module):
    """obs -> action in [-1, 1] (envs take actions in [-1, 1])."""

    action_size: int
    hidden_sizes: Sequence[int]
    layer_norm: bool = False
    precision: str = "highest"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        mlp = MLP(self.hidden_sizes, self.action_size, self.layer_norm, self.precision, self.dtype)
        return jnp.tanh(mlp(obs))


class QNetwork(nn.Module):
    hidden_sizes: Sequence[int]
    layer_norm: bool = False
    precision: str = "highest"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs, action], axis=-1)
        return MLP(self.hidden_sizes, 1, self.layer_norm, self.precision, self.dtype)(x)[..., 0]


class CriticEnsemble(nn.Module):
    """(obs, action) -> Q values of shape (num_critics, *batch); each critic has its own init."""

    num_critics: int
    hidden_sizes: Sequence[int]
    layer_norm: bool = False
    precision: str = "highest"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        ensemble = nn.vmap(
            QNetwork,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=self.num_critics,
        )
        return ensemble(self.hidden_sizes, self.layer_norm, self.precision, self.dtype)(obs, action)


_ENSEMBLE_SCOPE = "VmapQNetwork_0"  # where nn.vmap puts the stacked QNetwork parameters


@dataclasses.dataclass(frozen=True)
class TD3Networks:
    actor: Actor
    critic: CriticEnsemble
    observation_size: int
    action_size: int

    def init(self, rng: jax.Array) -> tuple[dict, dict]:
        """Fresh (actor_params, critic_params)."""
        actor_key, critic_key = jax.random.split(rng)
        obs = jnp.zeros((1, self.observation_size), jnp.float32)
        action = jnp.zeros((1, self.action_size), jnp.float32)
        actor_params = self.actor.init(actor_key, obs)
        critic_params = self.critic.init(critic_key, obs, action)
        return actor_params, critic_params

    def act(self, actor_params, obs: jax.Array) -> jax.Array:
        return self.actor.apply(actor_params, obs)

    def q_values(self, critic_params, obs: jax.Array, action: jax.Array) -> jax.Array:
        return self.critic.apply(critic_params, obs, action)

    def first_q(self, critic_params, obs: jax.Array, action: jax.Array) -> jax.Array:
        """Q_1 alone (the actor's objective), from critic 0's slice of the stacked parameters:
        the actor update then runs one critic forward and backward instead of all of them."""
        first = jax.tree.map(lambda x: x[0], critic_params["params"][_ENSEMBLE_SCOPE])
        critic = self.critic
        single = QNetwork(critic.hidden_sizes, critic.layer_norm, critic.precision, critic.dtype)
        return single.apply({"params": first}, obs, action)


def make_networks(config: TD3Config, observation_size: int, action_size: int) -> TD3Networks:
    return TD3Networks(
        actor=Actor(
            action_size,
            tuple(config.actor_hidden_sizes),
            config.layer_norm,
            config.matmul_precision,
            config.network_dtype,
        ),
        critic=CriticEnsemble(
            config.num_critics,
            tuple(config.critic_hidden_sizes),
            config.layer_norm,
            config.matmul_precision,
            config.network_dtype,
        ),
        observation_size=observation_size,
        action_size=action_size,
    )
