"""Deterministic-policy evaluation on fresh episodes, for every seed at once.

``num_episodes`` envs are reset with their own keys and episode numbers (``Env.reset_episode``)
and stepped exactly ``env.episode_length`` times without auto-reset; an env that finishes early
is frozen (its state stops advancing), so each metric reported is the env's value at the step
its episode ended.
"""

from __future__ import annotations

import concurrent.futures
import functools
import warnings

import jax
import jax.numpy as jnp

from pghrl_jax.envs.base import Env
from pghrl_jax.td3 import ahead
from pghrl_jax.td3.config import TD3Config, program_config
from pghrl_jax.td3.networks import TD3Networks, make_networks
from pghrl_jax.td3.normalizer import NormalizerState, normalize, normalizer_init

TRAJECTORY_PREFIX = "trajectory/"
PER_EPISODE_SUFFIX = "/per_episode"


def make_policy(networks: TD3Networks, config: TD3Config):
    """(actor_params, normalizer, obs) -> deterministic action."""

    def policy(actor_params, normalizer: NormalizerState, obs: jax.Array) -> jax.Array:
        if config.normalize_observations:
            obs = normalize(normalizer, obs, config.normalizer_clip)
        return networks.act(actor_params, obs)

    return policy


def per_agent(tree, num_agents: int):
    """``tree`` with a leading agent axis, the same values for every agent."""
    return jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(jnp.asarray(x), (num_agents,) + jnp.shape(x)), tree
    )


def broadcast_params(env: Env, env_params, num_agents: int):
    """``env_params`` with a leading agent axis: the env's defaults for every agent when None."""
    if env_params is not None:
        return jax.tree_util.tree_map(jnp.asarray, env_params)
    return per_agent(env.default_params, num_agents)


def evaluate_agents(
    env: Env,
    policy,
    actor_params,
    normalizer: NormalizerState,
    rngs: jax.Array,
    env_params=None,
    *,
    num_episodes: int,
    with_trajectory: bool = False,
) -> dict[str, jax.Array]:
    """Every agent's evaluation; jit-able. ``actor_params``, ``normalizer``, ``rngs`` and
    ``env_params`` (each agent's env runtime params, e.g. its reward variant; None: the env's
    defaults) carry a leading agent axis (S). Keys: each metric and ``episode_return``, ``episode_length``,
    ``episode_invalid`` as means over valid episodes (S,) plus ``<key>/per_episode`` (S,
    num_episodes); with ``with_trajectory``, ``trajectory/<key>`` (S, episode_length) per step of
    episode 0 (metrics, ``reward``, ``alive``).

    The time scan is outermost and the S x num_episodes envs step as one flat batch inside it:
    vmapping a whole ``lax.scan`` over agents instead makes JAX re-batch the scanned env step,
    which cost most of this program's trace time on the CPU (profiled)."""
    num_agents = rngs.shape[0]
    total = num_agents * num_episodes

    def per_agent(x):
        return jnp.reshape(x, (num_agents, num_episodes) + x.shape[1:])

    # Numbered episodes: an env may spread them evenly over a discrete choice (Env.reset_episode).
    # One flat vmap here too: nesting it (agents, then episodes) re-batches the reset's kinematics.
    keys = jax.vmap(lambda k: jax.random.split(k, num_episodes))(rngs)
    episodes = jnp.tile(jnp.arange(num_episodes), num_agents)
    params = broadcast_params(env, env_params, num_agents)
    params = jax.tree_util.tree_map(lambda x: jnp.repeat(x, num_episodes, axis=0), params)
    state = jax.vmap(env.reset_episode)(
        jnp.reshape(keys, (total,) + keys.shape[2:]), episodes, params
    )
    if "invalid" not in state.info:
        raise KeyError(
            f"{type(env).__name__}.reset must put info['invalid'] (see pghrl_jax/envs/base.py)"
        )
    zeros = jnp.zeros((total,), jnp.float32)
    carry = (state, jnp.ones((total,), jnp.float32), zeros, zeros, state.metrics, zeros)
    act = jax.vmap(policy)  # over agents; each agent's policy takes its episodes as a batch

    def step(carry, _):
        state, alive, ep_return, ep_length, final_metrics, ep_invalid = carry
        action = jnp.reshape(act(actor_params, normalizer, per_agent(state.obs)), (total, -1))
        nstate = jax.vmap(env.step)(state, action)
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
        next_alive = alive * (1.0 - nstate.done)
        state = keep_live(nstate, state)
        trace = {}
        if with_trajectory:
            first = lambda x: per_agent(x)[:, 0]  # episode 0 of every agent
            trace = {k: first(v) for k, v in nstate.metrics.items()}
            trace["reward"] = first(nstate.reward)
            trace["alive"] = first(alive)
        return (state, next_alive, ep_return, ep_length, final_metrics, ep_invalid), trace

    (_, _, ep_return, ep_length, final_metrics, ep_invalid), trace = jax.lax.scan(
        step, carry, None, length=env.episode_length
    )
    per_episode = dict(final_metrics)
    per_episode["episode_return"] = ep_return
    per_episode["episode_length"] = ep_length
    ep_invalid = per_agent(ep_invalid)
    valid = 1.0 - ep_invalid
    num_valid = jnp.sum(valid, axis=1)
    out: dict[str, jax.Array] = {}
    for key, values in per_episode.items():
        values = per_agent(values.astype(jnp.float32))
        # Invalid episodes hold placeholders; means are over valid episodes (NaN if none).
        out[key] = jnp.sum(jnp.where(valid > 0, values, 0.0), axis=1) / jnp.where(
            num_valid > 0, num_valid, jnp.nan
        )
        out[key + PER_EPISODE_SUFFIX] = values
    out["episode_invalid"] = jnp.mean(ep_invalid, axis=1)
    out["episode_invalid" + PER_EPISODE_SUFFIX] = ep_invalid
    for key, values in trace.items():
        out[TRAJECTORY_PREFIX + key] = jnp.swapaxes(values, 0, 1)  # (steps, S) -> (S, steps)
    return out


class _Evaluation:
    """`evaluate`'s jitted program, and the programs compiled ahead for given argument shapes
    (``compile_in_background``, `td3.ahead`): a call with those shapes runs the finished one."""

    def __init__(self, jitted):
        self.jitted = jitted
        self._ahead: dict[tuple, concurrent.futures.Future] = {}

    def __call__(self, *args):
        key = ahead.tree_signature(args)
        pending = self._ahead.get(key)
        compiled = None if pending is None else ahead.take(pending, "the evaluation")
        if compiled is not None:
            try:
                return compiled(*args)
            except (TypeError, ValueError) as error:  # arguments it was not compiled for
                warnings.warn(
                    f"the evaluation compiled ahead does not take these arguments ({error!r}); "
                    "compiling it now",
                    RuntimeWarning,
                    stacklevel=2,
                )
        self._ahead.pop(key, None)
        return self.jitted(*args)

    def compile_in_background(self, *abstract_args) -> None:
        """Compile for these shapes (ShapeDtypeStructs or arrays) in a thread."""
        key = ahead.tree_signature(abstract_args)
        if key not in self._ahead:
            jitted = self.jitted
            self._ahead[key] = ahead.compile_in_background(
                lambda: jitted.lower(*abstract_args).compile(), "compile-eval"
            )


@functools.lru_cache(maxsize=16)
def _compiled_evaluate(env: Env, config: TD3Config, num_episodes: int, with_trajectory: bool):
    networks = make_networks(config, env.observation_size, env.action_size)
    policy = make_policy(networks, config)
    agents = functools.partial(
        evaluate_agents, env, policy, num_episodes=num_episodes, with_trajectory=with_trajectory
    )

    def same_episodes(actor_params, normalizer, rng, env_params):  # every agent gets the same key
        num_agents = jax.tree_util.tree_leaves(actor_params)[0].shape[0]
        return agents(
            actor_params,
            normalizer,
            jnp.broadcast_to(rng, (num_agents,) + rng.shape),
            broadcast_params(env, env_params, num_agents),
        )

    return _Evaluation(jax.jit(same_episodes))


def prepare_evaluate(
    env: Env,
    config: TD3Config,
    *,
    num_episodes: int,
    num_agents: int,
    return_trajectory: bool = False,
    env_params=None,
) -> None:
    """Start compiling the program of a later ``evaluate(env, ..., num_episodes=...,
    return_trajectory=..., env_params=...)`` of ``num_agents`` agents, in a background thread:
    e.g. before training, so that the final evaluation finds it compiled. The agents' actor and
    normaliser are given by shape only (this config's networks); ``env_params`` as ``evaluate``
    takes them (a leading agent axis; None: the env's defaults). A later call of other shapes
    compiles as usual."""
    if num_episodes < 1 or num_agents < 1:
        raise ValueError(
            f"num_episodes and num_agents must be >= 1, got {num_episodes}, {num_agents}"
        )
    networks = make_networks(config, env.observation_size, env.action_size)
    stack = lambda tree: jax.tree_util.tree_map(  # noqa: E731
        lambda x: jax.ShapeDtypeStruct((num_agents, *x.shape), x.dtype), tree
    )
    actor = stack(jax.eval_shape(lambda k: networks.init(k)[0], jax.random.PRNGKey(0)))
    normalizer = stack(jax.eval_shape(lambda: normalizer_init(env.observation_size)))
    rng = jax.eval_shape(lambda: jax.random.PRNGKey(0))
    params = broadcast_params(env, env_params, num_agents)
    fn = _compiled_evaluate(env, program_config(config), int(num_episodes), bool(return_trajectory))
    fn.compile_in_background(actor, normalizer, rng, params)


def evaluate(
    env: Env,
    policy_params,
    normalizer_state: NormalizerState,
    *,
    num_episodes: int,
    rng: jax.Array,
    config: TD3Config,
    return_trajectory: bool = False,
    env_params=None,
) -> dict[str, jax.Array]:
    """Evaluate every seed's deterministic policy on the same ``num_episodes`` fresh episodes.

    ``env_params``: each seed's env runtime params (leading seed axis; e.g. stacked
    ``rewards.variant_params``), so several variants evaluate in one program; None: the env's.

    ``policy_params`` and ``normalizer_state`` carry a leading seed axis (as in ``TrainResult``).
    All seeds see the same initial states (common random numbers), so differences between
    seeds or variants are not noise from different episodes. Returns arrays with a leading seed
    axis: ``<metric>`` (S,), ``<metric>/per_episode`` (S, num_episodes), and with
    ``return_trajectory`` ``trajectory/<metric>`` (S, episode_length) for episode 0.
    """
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    _check_seed_axis(env, config, policy_params)
    fn = _compiled_evaluate(env, program_config(config), int(num_episodes), bool(return_trajectory))
    if env_params is None:
        num = jax.tree_util.tree_leaves(policy_params)[0].shape[0]
        env_params = broadcast_params(env, None, num)
    return fn(policy_params, normalizer_state, rng, env_params)


def _check_seed_axis(env: Env, config: TD3Config, policy_params) -> None:
    networks = make_networks(config, env.observation_size, env.action_size)
    expected = jax.eval_shape(lambda k: networks.init(k)[0], jax.random.PRNGKey(0))
    exp_shapes = [x.shape for x in jax.tree_util.tree_leaves(expected)]
    got_shapes = [tuple(x.shape) for x in jax.tree_util.tree_leaves(policy_params)]
    ok = len(exp_shapes) == len(got_shapes) and all(
        len(g) == len(e) + 1 and g[1:] == e for g, e in zip(got_shapes, exp_shapes)
    )
    if not ok or len({g[0] for g in got_shapes}) != 1:
        raise ValueError(
            "policy_params do not match the actor of this config with a leading seed axis: expected "
            f"(num_seeds, *shape) for shapes {exp_shapes}, got {got_shapes} "
            "(stack a single agent with jax.tree_util.tree_map(lambda x: x[None], params))"
        )
