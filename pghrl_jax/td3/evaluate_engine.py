"""Deterministic-policy evaluation through a batched stepper (the env's), stepped from the host.

`evaluate` compiles the whole evaluation into one program around `jax.vmap(env.step)`. This runs
the same episodes (same keys, `Env.reset_episode`, the same bookkeeping and result layout) but
advances them with `stepper.step(states, actions)`, anything that mirrors `jax.vmap(env.step)`:
for MICO, `env.batched_stepper("mujoco")` steps the physics with MuJoCo's C engine. The trainer
side knows only that interface; what a physics name means is the env's business.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, Protocol

import jax
import jax.numpy as jnp

from pghrl_jax.envs.base import Env, State
from pghrl_jax.td3 import ahead
from pghrl_jax.td3.config import TD3Config, program_config
from pghrl_jax.td3.evaluate import PER_EPISODE_SUFFIX, _check_seed_axis, make_policy, per_agent
from pghrl_jax.td3.networks import make_networks
from pghrl_jax.td3.normalizer import NormalizerState, normalizer_init


class BatchedStepper(Protocol):
    def step(self, states: State, actions: jax.Array) -> State: ...


def resolve_stepper(env: Env, physics: str | BatchedStepper) -> BatchedStepper:
    """``physics`` as a stepper: one given as such, or a name the env's ``batched_stepper``
    knows ("mjx" works for every env: its jitted ``jax.vmap(env.step)``)."""
    if not isinstance(physics, str):
        if not callable(getattr(physics, "step", None)):
            raise TypeError(
                "physics must be a name or have step(states, actions); "
                f"got {type(physics).__name__}"
            )
        return physics
    if hasattr(env, "batched_stepper"):
        return env.batched_stepper(physics)
    if physics == "mjx":
        return _VmapStepper(env)
    raise ValueError(
        f"{type(env).__name__} has no batched_stepper: physics {physics!r} unavailable (only 'mjx')"
    )


class _VmapStepper:
    def __init__(self, env: Env):
        self.step = jax.jit(jax.vmap(env.step))


def evaluate_with_physics(
    env: Env,
    policy_params,
    normalizer_state: NormalizerState,
    *,
    num_episodes: int,
    rng: jax.Array,
    config: TD3Config,
    physics: str | BatchedStepper = "mujoco",
    env_params: Any = None,
    agent_env_params: Any = None,
    progress: bool = False,
    on_step: Callable[[], None] | None = None,
) -> dict[str, jax.Array]:
    """`pghrl_jax.td3.evaluate.evaluate`'s episodes and result layout (``<metric>`` (S,),
    ``<metric>/per_episode`` (S, num_episodes), ``episode_return``, ``episode_length``,
    ``episode_invalid``; means over valid episodes), stepped by ``physics``. ``env_params``
    (unbatched; None: the env's defaults) are every episode's runtime params, or
    ``agent_env_params`` each agent's (a leading agent axis, as `evaluate` takes them).
    Episode k is the same episode in a set of any size (JAX's partitionable keys: a split's first
    keys do not depend on its count), so these episodes pair with the first ``num_episodes`` of a
    larger `evaluate`. ``on_step`` is called after every control step (a watchdog's beat)."""
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    if env_params is not None and agent_env_params is not None:
        raise ValueError(
            "give env_params (every agent's) or agent_env_params (each agent's), not both"
        )
    _check_seed_axis(env, config, policy_params)
    stepper = resolve_stepper(env, physics)
    fns = _programs(env, program_config(config), int(num_episodes))
    num_agents = jax.tree_util.tree_leaves(policy_params)[0].shape[0]
    if agent_env_params is None:
        params = env.default_params if env_params is None else env_params
        agent_env_params = per_agent(params, num_agents)
    pending = _PREPARED.pop((stepper, fns, num_agents), None)
    if pending is not None:  # its warm-up must be done before this loop steps the stepper
        ahead.take(pending, "the evaluation's warm-up")
    state = fns.reset(rng, num_agents, agent_env_params)
    carry = fns.start(state)
    steps = range(env.episode_length)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(
            steps,
            desc=f"evaluating ({physics if isinstance(physics, str) else 'stepper'})",
            unit="step",
        )
    for _ in steps:
        action = fns.act(policy_params, normalizer_state, carry[0].obs)
        carry = fns.advance(carry, stepper.step(carry[0], action))
        if on_step is not None:
            on_step()
    return fns.results(carry, num_agents)


# (stepper, programs, agents) -> the warm-up prepare_with_physics started; taken by the evaluation.
_PREPARED: dict[tuple, Any] = {}


def prepare_with_physics(
    env: Env,
    config: TD3Config,
    *,
    num_episodes: int,
    num_agents: int,
    physics: str | BatchedStepper = "mujoco",
    agent_env_params: Any = None,
) -> None:
    """Start a later ``evaluate_with_physics(env, ..., num_episodes=..., physics=...,
    agent_env_params=...)`` of ``num_agents`` agents in a background thread: its first control
    step, with this config's freshly initialised actor, compiles every program the evaluation
    runs (reset, the policy, the stepper's own, the bookkeeping, the results) and starts the
    stepper's workers, e.g. while training runs on an accelerator. The evaluation waits for it
    (one step of work) and finds its programs compiled; a failed warm-up only warns."""
    if num_episodes < 1 or num_agents < 1:
        raise ValueError(
            f"num_episodes and num_agents must be >= 1, got {num_episodes}, {num_agents}"
        )
    stepper = resolve_stepper(env, physics)
    fns = _programs(env, program_config(config), int(num_episodes))
    networks = make_networks(config, env.observation_size, env.action_size)
    if agent_env_params is None:
        agent_env_params = per_agent(env.default_params, num_agents)

    def first_step():
        actor = per_agent(networks.init(jax.random.PRNGKey(0))[0], num_agents)
        normalizer = per_agent(normalizer_init(env.observation_size), num_agents)
        carry = fns.start(fns.reset(jax.random.PRNGKey(0), num_agents, agent_env_params))
        action = fns.act(actor, normalizer, carry[0].obs)
        carry = fns.advance(carry, stepper.step(carry[0], action))
        jax.block_until_ready(fns.results(carry, num_agents))

    key = (stepper, fns, int(num_agents))
    if key not in _PREPARED:
        _PREPARED[key] = ahead.compile_in_background(first_step, "prepare-physics-eval")


@functools.lru_cache(maxsize=16)
def _programs(env: Env, config: TD3Config, num_episodes: int):
    """The jitted pieces of one evaluation: reset, act, bookkeeping after a step, results."""
    networks = make_networks(config, env.observation_size, env.action_size)
    policy = make_policy(networks, config)
    return _Programs(env, policy, num_episodes)


class _Programs:
    def __init__(self, env: Env, policy, num_episodes: int):
        self.num_episodes = num_episodes
        self.reset = jax.jit(functools.partial(_reset, env, num_episodes), static_argnums=1)
        self.start = jax.jit(_start)
        self.act = jax.jit(functools.partial(_act, policy, num_episodes))
        self.advance = jax.jit(_advance)
        self.results = jax.jit(functools.partial(_results, num_episodes), static_argnums=1)


def _reset(env: Env, num_episodes: int, rng, num_agents: int, agent_params) -> State:
    """Every agent's episodes from the same ``rng``, numbered as `evaluate_agents` numbers them;
    ``agent_params`` with a leading agent axis."""
    total = num_agents * num_episodes
    keys = jax.random.split(rng, num_episodes)
    keys = jnp.reshape(
        jnp.broadcast_to(keys, (num_agents,) + keys.shape), (total,) + keys.shape[1:]
    )
    episodes = jnp.tile(jnp.arange(num_episodes), num_agents)
    batched = jax.tree_util.tree_map(
        lambda x: jnp.repeat(jnp.asarray(x), num_episodes, axis=0), agent_params
    )
    state = jax.vmap(env.reset_episode)(keys, episodes, batched)
    if "invalid" not in state.info:
        raise KeyError(
            f"{type(env).__name__}.reset must put info['invalid'] (see pghrl_jax/envs/base.py)"
        )
    return state


def _start(state: State):
    zeros = jnp.zeros(state.obs.shape[:1], jnp.float32)
    return state, jnp.ones_like(zeros), zeros, zeros, state.metrics, zeros


def _act(policy, num_episodes: int, actor_params, normalizer, obs):
    num_agents = jax.tree_util.tree_leaves(actor_params)[0].shape[0]
    obs = jnp.reshape(obs, (num_agents, num_episodes) + obs.shape[1:])
    return jnp.reshape(
        jax.vmap(policy)(actor_params, normalizer, obs), (num_agents * num_episodes, -1)
    )


def _advance(carry, nstate: State):
    """`evaluate_agents`' step bookkeeping: a finished episode is frozen at the step it ended."""
    state, alive, ep_return, ep_length, final_metrics, ep_invalid = carry
    live = alive > 0.5

    def keep_live(new, old):
        return jax.tree_util.tree_map(
            lambda n, o: jnp.where(jnp.reshape(live, live.shape + (1,) * (n.ndim - 1)), n, o),
            new,
            old,
        )

    ep_return = ep_return + alive * nstate.reward
    ep_length = ep_length + alive
    final_metrics = keep_live(nstate.metrics, final_metrics)
    ep_invalid = jnp.where(live, nstate.info["invalid"], ep_invalid)
    return (
        keep_live(nstate, state),
        alive * (1.0 - nstate.done),
        ep_return,
        ep_length,
        final_metrics,
        ep_invalid,
    )


def _results(num_episodes: int, carry, num_agents: int) -> dict[str, jax.Array]:
    _, _, ep_return, ep_length, final_metrics, ep_invalid = carry
    per_agent = lambda x: jnp.reshape(x, (num_agents, num_episodes) + x.shape[1:])  # noqa: E731
    per_episode = dict(final_metrics, episode_return=ep_return, episode_length=ep_length)
    ep_invalid = per_agent(ep_invalid)
    valid = 1.0 - ep_invalid
    num_valid = jnp.sum(valid, axis=1)
    out = {}
    for key, values in per_episode.items():
        values = per_agent(values.astype(jnp.float32))
        out[key] = jnp.sum(jnp.where(valid > 0, values, 0.0), axis=1) / jnp.where(
            num_valid > 0, num_valid, jnp.nan
        )
        out[key + PER_EPISODE_SUFFIX] = values
    out["episode_invalid"] = jnp.mean(ep_invalid, axis=1)
    out["episode_invalid" + PER_EPISODE_SUFFIX] = ep_invalid
    return out
