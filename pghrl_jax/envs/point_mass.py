"""A 2-D point mass that must reach a random goal: a fast pure-JAX task for learner tests.

It follows every convention of ``pghrl_jax.envs.base`` (done, truncated, invalid, rng,
metrics), so the trainer's paths for time-outs, terminations and NaN transitions can be
exercised in milliseconds instead of MJX compile times. ``nan_probability`` simulates a physics
blow-up: the state turns NaN, the env flags ``invalid`` and returns finite placeholders.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from pghrl_jax.envs.base import Env, State
from pghrl_jax.fields import check_known_fields


@dataclasses.dataclass(frozen=True)
class PointMassConfig:
    episode_length: int = 50
    dt: float = 0.1
    damping: float = 0.15  # fraction of velocity lost per step
    max_acceleration: float = 2.5  # action 1.0 accelerates by this (units/s^2)
    arena: float = 1.0  # positions live in [-arena, arena]^2
    goal_range: float = 0.8  # goals are drawn in [-goal_range, goal_range]^2
    success_threshold: float = 0.1
    action_cost: float = 0.01
    terminate_on_success: bool = (
        False  # end the episode (terminated, not truncated) on reaching the goal
    )
    nan_probability: float = 0.0  # per-step chance of a simulated physics blow-up

    def __post_init__(self):
        if self.episode_length < 1:
            raise ValueError(
                f"PointMassConfig.episode_length must be >= 1, got {self.episode_length}"
            )
        if not 0.0 <= self.nan_probability <= 1.0:
            raise ValueError(
                f"PointMassConfig.nan_probability must be in [0, 1], got {self.nan_probability}"
            )
        if not 0.0 < self.goal_range <= self.arena:
            raise ValueError("PointMassConfig.goal_range must be in (0, arena]")


@struct.dataclass
class PointMassData:
    pos: jax.Array  # (2,)
    vel: jax.Array  # (2,)
    goal: jax.Array  # (2,)
    step: jax.Array  # int32 (): control steps taken this episode


class PointMassReach(Env):
    """``PointMassReach(config)`` or ``PointMassReach(**PointMassConfig fields)``."""

    def __init__(self, config: PointMassConfig | None = None, **overrides):
        check_known_fields(PointMassConfig, overrides)
        self.config = dataclasses.replace(config or PointMassConfig(), **overrides)

    @property
    def observation_size(self) -> int:
        return 6

    @property
    def action_size(self) -> int:
        return 2

    @property
    def episode_length(self) -> int:
        return self.config.episode_length

    def reset(self, rng: jax.Array, params=None) -> State:
        c = self.config
        rng, pos_key, goal_key = jax.random.split(rng, 3)
        data = PointMassData(
            pos=jax.random.uniform(pos_key, (2,), minval=-c.arena, maxval=c.arena),
            vel=jnp.zeros((2,)),
            goal=jax.random.uniform(goal_key, (2,), minval=-c.goal_range, maxval=c.goal_range),
            step=jnp.zeros((), jnp.int32),
        )
        distance = jnp.linalg.norm(data.pos - data.goal)
        zero = jnp.zeros(())
        metrics = {
            "final_distance": distance,
            "success": (distance < c.success_threshold).astype(jnp.float32),
            "nan_resets": zero,
        }
        info = {
            "rng": rng,
            "truncated": zero,
            "invalid": zero,
            "params": {} if params is None else params,
        }
        return State(
            data=data, obs=self._obs(data), reward=zero, done=zero, metrics=metrics, info=info
        )

    def step(self, state: State, action: jax.Array) -> State:
        self.check_action(action)
        c = self.config
        d = state.data
        rng, nan_key = jax.random.split(state.info["rng"])
        a = jnp.clip(action, -1.0, 1.0)
        vel = (1.0 - c.damping) * d.vel + c.max_acceleration * c.dt * a
        pos = jnp.clip(d.pos + c.dt * vel, -c.arena, c.arena)
        blow_up = jax.random.uniform(nan_key) < c.nan_probability
        pos = jnp.where(blow_up, jnp.nan, pos)
        step = d.step + 1

        invalid = ~(jnp.all(jnp.isfinite(pos)) & jnp.all(jnp.isfinite(vel)))
        distance = jnp.linalg.norm(pos - d.goal)
        reward = -distance - c.action_cost * jnp.sum(a**2)
        reached = distance < c.success_threshold
        time_up = step >= c.episode_length
        terminated = (reached & c.terminate_on_success) | invalid
        done = terminated | time_up

        data = PointMassData(pos=pos, vel=vel, goal=d.goal, step=step)
        obs = self._obs(data)
        # Finite placeholders on a blow-up, as base.py prescribes.
        data = jax.tree_util.tree_map(lambda x: jnp.where(invalid, jnp.zeros_like(x), x), data)
        obs = jnp.where(invalid, 0.0, obs)
        reward = jnp.where(invalid, 0.0, reward)
        distance = jnp.where(invalid, 0.0, distance)
        f = lambda b: b.astype(jnp.float32)  # noqa: E731
        metrics = {
            "final_distance": distance,
            "success": f(reached & ~invalid),
            "nan_resets": f(invalid),
        }
        info = {
            "rng": rng,
            "truncated": f(time_up & ~terminated),
            "invalid": f(invalid),
            "params": state.info["params"],
        }
        return State(data=data, obs=obs, reward=reward, done=f(done), metrics=metrics, info=info)

    @staticmethod
    def _obs(d: PointMassData) -> jax.Array:
        return jnp.concatenate([d.pos, d.vel, d.goal])
