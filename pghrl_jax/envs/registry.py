"""Build envs by name: the MICO tasks with a reward variant, and the point-mass test task."""

from __future__ import annotations

import functools
from pathlib import Path

from pghrl_jax.envs.base import Env
from pghrl_jax.envs.config import TASKS, EnvConfig
from pghrl_jax.envs.scene import DEFAULT_SCENE
from pghrl_jax.fields import check_known_fields

ENV_NAMES = TASKS + ("point_mass",)


def make_env(
    task: str,
    variant: str = "pghrl",
    reward_config=None,
    *,
    scene: Path | str | None = None,
    **env_overrides,
) -> Env:
    """A single (unbatched) env. `env_overrides` are `EnvConfig` fields (validated there).
    `variant` only sets the env's `default_params`; `train`/`evaluate` take any variant's
    `rewards.variant_params` as `env_params`, so `make_env(task)` serves every variant.
    ``scene``: the MICO env's MJCF file (None: `envs.scene.DEFAULT_SCENE`).

    Envs are immutable, so equal arguments return the same MICO env object: compiled training
    and evaluation programs (cached per env) are then shared, e.g. by a sweep's cells and the
    tests of one process."""
    if task == "point_mass":
        from pghrl_jax.envs.point_mass import PointMassReach

        if scene is not None:
            raise ValueError("point_mass has no MJCF scene")
        return PointMassReach(**env_overrides)
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose one of {ENV_NAMES}")
    check_known_fields(EnvConfig, env_overrides)
    overrides = tuple(
        sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in env_overrides.items())
    )
    scene = Path(DEFAULT_SCENE if scene is None else scene).resolve()
    return _mico_env(task, variant, reward_config, overrides, scene)


@functools.lru_cache(maxsize=16)
def _mico_env(task: str, variant: str, reward_config, overrides: tuple, scene: Path) -> Env:
    """``scene`` (the MJCF file, resolved) is part of the key: another scene's env is another
    env."""
    from pghrl_jax.envs.mico import MicoGraspEnv
    from pghrl_jax.rewards import RewardConfig, compute_reward, variant_params

    config = EnvConfig(task=task, **dict(overrides))
    reward_config = RewardConfig() if reward_config is None else reward_config

    def reward_fn(inputs, params):
        return compute_reward(params, inputs, reward_config)

    # The variant is data (info["params"]): a program traced for one variant trains any other.
    return MicoGraspEnv(config, reward_fn, variant_params(variant, reward_config), scene=scene)
