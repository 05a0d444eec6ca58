"""Build envs by name: the MICO tasks with a reward variant, and the point-mass test task."""

from __future__ import annotations

import dataclasses

from pghrl_jax.envs.base import Env
from pghrl_jax.envs.config import TASKS, EnvConfig

ENV_NAMES = TASKS + ("point_mass",)


def make_env(task: str, variant: str = "pghrl", reward_config=None, **env_overrides) -> Env:
    """A single (unbatched) env. `env_overrides` are `EnvConfig` fields (validated there)."""
    if task == "point_mass":
        from pghrl_jax.envs.point_mass import PointMassReach

        return PointMassReach(**env_overrides)
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose one of {ENV_NAMES}")
    fields = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(env_overrides) - fields)
    if unknown:
        raise ValueError(f"unknown EnvConfig field(s) {unknown}; valid fields: {sorted(fields)}")
    from pghrl_jax.envs.mico import MicoGraspEnv
    from pghrl_jax.rewards import make_reward_fn

    config = EnvConfig(task=task, **env_overrides)
    return MicoGraspEnv(config, make_reward_fn(variant, reward_config))
