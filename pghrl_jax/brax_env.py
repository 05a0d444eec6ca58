"""Any pghrl_jax env as a Brax env, for Brax's PPO and SAC (``pip install -e ".[brax]"``).

``BraxEnv(env, params)`` wraps one ``pghrl_jax.envs.base.Env`` (``MicoGraspEnv`` of any task,
``PointMassReach``) as a ``brax.envs.base.Env``; ``wrap_for_training`` is the ``wrap_env_fn``
to give Brax's trainers::

    from brax.training.agents.ppo import train as ppo
    env = BraxEnv(make_env("lift"), variant_params("task_only"))
    make_policy, params, metrics = ppo.train(
        env, num_timesteps=..., episode_length=env.episode_length, wrap_env_fn=wrap_for_training
    )

Data flows envs -> this module: no env module imports Brax. How this project's conventions
(``pghrl_jax/envs/base.py``) map onto Brax's:

- **State.** ``pipeline_state`` is the env's whole ``State`` (physics data, its ``info`` with the
  episode's cube size, physics scales, targets, step counter, key and runtime params). Brax's
  wrappers restore or replace ``pipeline_state`` as one pytree, so a reset always resets all of
  it together. ``obs``, ``reward`` and ``metrics`` are the env's.
- **Time limit: Brax's.** As Brax's envs do, the adapter's ``done`` is 1 only for terminations
  (cube out of bounds, non-finite physics, a task's success termination); the env's own
  time-limit ``done`` (where its ``info["truncated"]`` is 1) is withheld, and Brax's
  ``EpisodeWrapper`` ends the episode at ``episode_length`` steps with
  ``info["truncation"] = 1 - done``. With ``episode_length == env.episode_length`` (which
  ``wrap_for_training`` requires) an episode lasts exactly as long as in this project's trainer,
  ``truncation`` is 1 exactly where the env's ``truncated`` is, and PPO and SAC mask those
  transitions rather than treat the time-out as terminal. (Passing the env's time-limit ``done``
  through would break this: ``EpisodeWrapper`` sets ``truncation = 1 - done``, 0 there.)
- **Non-finite physics.** The env's ``info["invalid"]`` is ``info["invalid"]`` here; the env
  has already ended the episode (``done`` 1) and zeroed obs and reward. ``wrap_for_training``
  also sets ``truncation`` on those steps, so PPO and SAC drop the transition from their losses
  (this project's TD3 drops it too); under Brax's stock ``wrap`` it counts as a terminal step of
  reward 0. Either way the metric ``nan_resets`` counts it (1 in the episode's sum).
- **Metrics.** Brax sums every metric over an episode (``info["episode_metrics"]``, the eval's
  ``eval/episode_<name>``). This project's evaluation reports each metric's value at the step
  the episode ended; the adapter adds that as ``end_<name>`` (the metric times the env's own
  ``done``, summed: the end value), for the metrics named in ``end_metrics`` (None: all).
- **Runtime params** (a MICO env's reward variant, ``rewards.variant_params(name)``) are fixed
  per adapter: every reset gets ``params`` (None: ``env.default_params``). One adapter, one
  variant; several variants are several adapters of the same env (their programs are separate).
- **Auto-reset.** Brax's ``AutoResetWrapper`` (in ``brax.envs.training.wrap``) returns a
  finished env to the FIRST state that env had after ``reset``, not to a new episode: each env
  of the batch replays one cube size, pose, target, physics-scale draw and random stream (the
  observation noise, the point mass's blow-ups) for the whole run, so training sees only
  ``num_envs`` distinct episodes, and the physics curriculum (``Env.next_episode``) never
  advances. ``ResampleAutoReset`` (in ``wrap_for_training``) instead starts every finished env on
  a fresh episode, ``env.next_episode`` with a new key, as ``envs.wrappers.BatchedAutoReset``
  does. It also keeps no copy of the first state.
- Brax's ``randomization_fn`` (domain randomisation through ``env.sys``) has no counterpart:
  these envs draw their own per-episode physics (``EnvConfig``'s scale ranges); and
  ``action_repeat`` must be 1 (a MICO control step already spans ``EnvConfig.n_substeps``).

Brax's stock ``brax.envs.training.wrap(BraxEnv(env), episode_length=env.episode_length)`` runs
too (same episode lengths and time-limit truncation), with the first-state auto-reset and
non-finite steps as terminal ones described above. Importing this module also gives jax the
``device_put_replicated`` that Brax's trainers call (see below).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env as _BraxEnvBase
from brax.envs.base import State as BraxState
from brax.envs.base import Wrapper
from brax.envs.wrappers import training as brax_training

from pghrl_jax.envs.base import Env

END_PREFIX = "end_"


# The mesh axis of Brax's pmaps (``_PMAP_AXIS_NAME`` in its PPO and SAC): replicated arrays on a
# mesh of that name carry the sharding of Brax's pmap outputs, so the functions Brax feeds both
# (its training epoch, its evaluator's unroll) are traced and compiled once for them, not twice.
BRAX_PMAP_AXIS = "i"


def _device_put_replicated(x, devices):
    """``jax.device_put_replicated`` (removed in jax 0.10) by JAX's documented replacement:
    ``x`` stacked along a new leading axis, one slice per device."""
    sharding = jax.sharding.NamedSharding(
        jax.sharding.Mesh(np.array(devices), (BRAX_PMAP_AXIS,)),
        jax.sharding.PartitionSpec(BRAX_PMAP_AXIS),
    )
    return jax.tree_util.tree_map(
        lambda y: jax.device_put(jnp.stack([jnp.asarray(y)] * len(devices)), sharding), x
    )


# Brax 0.14.2's PPO and SAC (the newest Brax) still call jax.device_put_replicated, which jax
# 0.10 removed (an AttributeError at the start of training): provide it where jax lacks it.
if not hasattr(jax, "device_put_replicated"):
    jax.device_put_replicated = _device_put_replicated


class BraxEnv(_BraxEnvBase):
    """``env`` (unbatched) as a Brax env with runtime params ``params`` (None: the env's
    defaults). ``end_metrics``: the metrics also reported as ``end_<name>``, their value at
    the episode's last step (None: every metric; ``()``: none)."""

    def __init__(self, env: Env, params: Any = None, *, end_metrics: Sequence[str] | None = None):
        if not isinstance(env, Env):
            raise TypeError(f"BraxEnv wraps a pghrl_jax Env, got {type(env).__name__}")
        self.env = env
        self.params = env.default_params if params is None else params
        self.end_metrics = None if end_metrics is None else tuple(end_metrics)

    # ----------------------------------------------------------------- Brax's interface
    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def backend(self) -> str:
        """MJX envs (the MICO tasks): "mjx"; pure-JAX envs: "jax"."""
        return "mjx" if hasattr(self.env, "mjx_model") else "jax"

    @property
    def episode_length(self) -> int:
        """The env's own time limit: the ``episode_length`` to give Brax's trainers."""
        return self.env.episode_length

    def reset(self, rng: jax.Array) -> BraxState:
        return self._to_brax(self.env.reset(rng, self.params))

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        # Brax's wrappers keep their own entries in info and metrics (EvalWrapper's "reward"):
        # carried over, as Brax's envs do.
        nstate = self._to_brax(self.env.step(state.pipeline_state, action))
        return nstate.replace(
            metrics={**state.metrics, **nstate.metrics}, info={**state.info, **nstate.info}
        )

    # ----------------------------------------------------------------- for ResampleAutoReset
    def next_episode(self, rng: jax.Array, last) -> BraxState:
        """The episode that follows ``last`` (a ``pipeline_state`` whose episode finished):
        ``Env.next_episode`` with ``rng`` and that episode's own params."""
        return self._to_brax(self.env.next_episode(rng, last.info["params"], last))

    # ----------------------------------------------------------------- mapping
    def _to_brax(self, s) -> BraxState:
        truncated = s.info["truncated"]
        # The env's time limit is Brax's EpisodeWrapper's to apply: only terminations end here.
        terminated = s.done * (1.0 - truncated)
        metrics = dict(s.metrics)
        names = tuple(s.metrics) if self.end_metrics is None else self.end_metrics
        for name in names:
            if name not in s.metrics:
                raise KeyError(
                    f"end_metrics names {name!r}; {type(self.env).__name__} has metrics "
                    f"{sorted(s.metrics)}"
                )
            metrics[END_PREFIX + name] = s.metrics[name] * s.done
        return BraxState(
            pipeline_state=s,
            obs=s.obs,
            reward=s.reward,
            done=terminated,
            metrics=metrics,
            info={"invalid": s.info["invalid"]},
        )


def _unwrapped_adapter(env: _BraxEnvBase) -> BraxEnv:
    adapter = env.unwrapped
    if not isinstance(adapter, BraxEnv):
        raise TypeError(f"expected a wrapped BraxEnv, got {type(adapter).__name__}")
    return adapter


class InvalidAsTruncation(brax_training.EpisodeWrapper):
    """Brax's ``EpisodeWrapper`` (step count, time limit, episode metrics) that also marks the
    steps of non-finite physics (``info["invalid"]``) as ``truncation``: PPO and SAC then leave
    them out of their losses instead of learning a terminal reward of 0."""

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        state = super().step(state, action)
        state.info["truncation"] = jnp.maximum(state.info["truncation"], state.info["invalid"])
        return state


def _select(done: jax.Array, fresh, old):
    def pick(a, b):
        d = jnp.reshape(done, done.shape + (1,) * (a.ndim - done.ndim))
        return jnp.where(d > 0.5, a, b)

    return jax.tree_util.tree_map(pick, fresh, old)


class ResampleAutoReset(Wrapper):
    """Auto-reset of a batched ``BraxEnv`` (outermost, in place of Brax's ``AutoResetWrapper``)
    that starts every finished env on a fresh episode (``BraxEnv.next_episode`` with a key split
    from the env's own), where Brax's returns it to its first state.

    As Brax's: ``step`` returns the fresh episode's ``pipeline_state`` and ``obs`` where ``done``,
    and ``reward``, ``done``, ``metrics`` and ``info`` of the transition that happened; the next
    ``step`` zeroes ``info["steps"]`` of the envs that were done."""

    def __init__(self, env: _BraxEnvBase):
        super().__init__(env)
        self._adapter = _unwrapped_adapter(env)

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        if "steps" in state.info:
            steps = state.info["steps"]
            state.info.update(steps=jnp.where(state.done > 0.5, jnp.zeros_like(steps), steps))
        state = state.replace(done=jnp.zeros_like(state.done))
        nstate = self.env.step(state, action)
        inner = nstate.pipeline_state
        keys = jax.vmap(jax.random.split)(inner.info["rng"])
        inner = inner.replace(info={**inner.info, "rng": keys[:, 0]})
        nstate = nstate.replace(pipeline_state=inner)
        fresh = jax.vmap(self._adapter.next_episode)(keys[:, 1], inner)
        return nstate.replace(
            pipeline_state=_select(nstate.done, fresh.pipeline_state, inner),
            obs=_select(nstate.done, fresh.obs, nstate.obs),
        )


def wrap_for_training(
    env: _BraxEnvBase | Env,
    episode_length: int | None = None,
    action_repeat: int = 1,
    randomization_fn=None,
) -> Wrapper:
    """``brax.envs.training.wrap`` for these envs, to give Brax's trainers as ``wrap_env_fn``:
    ``ResampleAutoReset(InvalidAsTruncation(VmapWrapper(env)))``. ``env``: a ``BraxEnv`` or a
    pghrl_jax ``Env`` (wrapped with its default params). ``episode_length`` (None: the env's)
    must be the env's own; ``action_repeat`` must be 1 and ``randomization_fn`` None (see the
    module's docstring)."""
    if isinstance(env, Env):
        env = BraxEnv(env)
    adapter = _unwrapped_adapter(env)
    if episode_length is None:
        episode_length = adapter.episode_length
    if episode_length != adapter.episode_length:
        raise ValueError(
            f"episode_length {episode_length} differs from the env's own time limit "
            f"({adapter.episode_length}): episodes would end at another step than the env's "
            "truncation (set the env's episode_length instead)"
        )
    if action_repeat != 1:
        raise ValueError(
            f"action_repeat must be 1, got {action_repeat}: the env's time limit counts its own "
            "control steps (a MICO step already spans EnvConfig.n_substeps physics steps)"
        )
    if randomization_fn is not None:
        raise ValueError(
            "randomization_fn is not supported: these envs draw their own per-episode physics "
            "(EnvConfig's scale ranges), and have no Brax System to randomise"
        )
    env = brax_training.VmapWrapper(env)
    env = InvalidAsTruncation(env, episode_length, action_repeat)
    return ResampleAutoReset(env)
