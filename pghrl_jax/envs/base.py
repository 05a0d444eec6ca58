"""The env interface every task implements and the trainer relies on.

Shaped after MuJoCo Playground's ``MjxEnv``: ``State(data, obs, reward, done, metrics, info)``.
An env is a single, unbatched environment; ``pghrl_jax.envs.wrappers`` batches it and adds the
auto-reset that really re-samples every episode.

Conventions every env follows (the trainer depends on them, nothing else):

- ``done`` is 1.0 when the episode ended at this step, for any reason.
- ``info["truncated"]`` is 1.0 when it ended only because the time limit was reached: the
  learner bootstraps through those steps, not through terminal ones.
- ``info["invalid"]`` is 1.0 when the physics produced non-finite numbers at this step. The env
  then returns finite placeholders (zero obs and reward), sets ``done``; the wrapper resets the
  env, the trainer drops the transition and ``metrics["nan_resets"]`` counts it.
- ``info["rng"]`` is the env's own key, consumed by resets.
- ``metrics`` holds per-step scalars (floats); tasks put success flags, errors, reward terms
  and gates there.
- ``info["params"]`` holds the episode's runtime parameters (``reset``'s ``params``, by default
  ``default_params``; MICO: the reward variant as arrays). The trainer treats them as opaque data
  and keeps them across auto-resets, so one compiled program trains several variants at once.
"""

from __future__ import annotations

import abc
from typing import Any

import jax
from flax import struct


@struct.dataclass
class State:
    data: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]


class Env(abc.ABC):
    """One environment; pure functions of explicit state, jit- and vmap-able."""

    @abc.abstractmethod
    def reset(self, rng: jax.Array, params: Any = None) -> State:
        """A fresh episode; ``params`` (None: ``default_params``) go to ``info["params"]``."""

    @property
    def default_params(self) -> Any:
        """Runtime parameters of an episode (a pytree of arrays); none by default."""
        return {}

    def reset_episode(self, rng: jax.Array, episode: jax.Array, params: Any = None) -> State:
        """Episode number `episode` of a numbered evaluation set (jit- and vmap-able). Envs whose
        episodes come from a discrete choice may use the number to spread a set evenly over it
        (MICO: cube sizes, so that "N episodes per size" is exact); by default a plain reset."""
        del episode
        return self.reset(rng, params)

    def next_episode(self, rng: jax.Array, params: Any, last: State) -> State:
        """The episode that follows ``last`` (a finished episode) in training's auto-reset. An env
        whose next episode depends on how the last one went (a curriculum) overrides this; by
        default a plain reset."""
        del last
        return self.reset(rng, params)

    @abc.abstractmethod
    def step(self, state: State, action: jax.Array) -> State: ...

    @property
    @abc.abstractmethod
    def observation_size(self) -> int: ...

    @property
    @abc.abstractmethod
    def action_size(self) -> int: ...

    @property
    @abc.abstractmethod
    def episode_length(self) -> int: ...

    def check_action(self, action: jax.Array) -> None:
        """Raise a clear error when an action has the wrong trailing shape (checked at trace time)."""
        if action.shape[-1:] != (self.action_size,):
            raise ValueError(
                f"action has shape {tuple(action.shape)}; {type(self).__name__} expects "
                f"(..., {self.action_size}) with values in [-1, 1]"
            )
