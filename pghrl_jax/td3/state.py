"""The training program's state types (pytrees) and what ``train`` returns."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np
from flax import struct

from pghrl_jax.envs.base import State
from pghrl_jax.td3.config import TD3Config
from pghrl_jax.td3.normalizer import NormalizerState
from pghrl_jax.td3.replay import ReplayState


@struct.dataclass
class Counters:
    train_steps: jax.Array  # int32: training steps taken (each = num_envs env steps per seed)
    update_steps: jax.Array  # int32: critic updates taken
    buffer_train_steps: jax.Array  # int32: training steps since this replay buffer started filling
    random_action_train_steps: jax.Array  # int32: steps [0, this) act uniformly at random
    actor_frozen_train_steps: jax.Array  # int32: steps [0, this) update the critic only


@struct.dataclass
class AgentState:
    actor_params: Any
    critic_params: Any
    target_actor_params: Any
    target_critic_params: Any
    actor_opt_state: Any
    critic_opt_state: Any
    normalizer: NormalizerState
    rng: jax.Array


@struct.dataclass
class CollectState:
    env_state: State  # batched over envs, post-reset (see BatchedAutoReset)
    noise_scale: jax.Array  # (num_envs,) exploration std of each env's current episode
    episode_return: jax.Array  # (num_envs,) return so far in each env's current episode
    episode_length: jax.Array  # (num_envs,) int32
    # (num_envs, action_size) unit-variance noise of the last step where it is correlated
    # (TD3Config.exploration_noise_correlation > 0); None for white noise (no state kept).
    noise: jax.Array | None = None


@struct.dataclass
class TrainingState:
    counters: Counters
    agent: AgentState  # leading seed axis
    collect: CollectState  # (seed, env, ...)
    replay: ReplayState  # (seed, capacity, ...); position/size (seed, device)


@dataclasses.dataclass
class TrainResult:
    """Final parameters per seed (leading seed axis), the metric history and the final state."""

    policy_params: Any
    critic_params: Any
    normalizer: NormalizerState
    history: list[dict[str, Any]]
    seeds: tuple[int, ...]
    env_steps: int
    config: TD3Config
    state: TrainingState
    final_eval: dict[str, np.ndarray] | None
    # Calls whose epochs led to this state: this one if it trained, and those whose checkpoints it
    # resumed from (a call killed before its first checkpoint left nothing and is not counted).
    # wall_seconds is the training wall (compiles included; start-up, restoring and the caller's
    # work not) of all those calls, each up to its last checkpoint, this one to its end, and
    # compile_seconds their waiting for compiles, counted the same way; the prior_ fields are the
    # earlier calls' part (0 for a fresh run).
    compile_seconds: float = 0.0
    training_calls: int = 1
    wall_seconds: float = 0.0
    prior_wall_seconds: float = 0.0
    prior_compile_seconds: float = 0.0
    # Members [a, b) of each MemberGroup, in order; the members' env params (leading member axis).
    group_slices: tuple[tuple[int, int], ...] = ()
    env_params: Any = None
    stopped_early: bool = False  # ended by train's should_stop before the budget
