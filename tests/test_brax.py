"""The Brax adapter (pghrl_jax.brax_env): Brax's env protocol, the done / truncation / invalid
mapping, the re-sampling auto-reset, and Brax's PPO and SAC on the point mass and (PPO) on MICO
lift. Skipped where Brax is not installed (``pip install -e ".[brax]"``)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax")

from brax.envs.base import Env as BraxBaseEnv  # noqa: E402
from brax.envs.base import State as BraxState  # noqa: E402
from brax.envs.wrappers import training as brax_training  # noqa: E402
from brax.training.agents.ppo import networks as ppo_networks  # noqa: E402
from brax.training.agents.ppo import train as ppo  # noqa: E402
from brax.training.agents.sac import networks as sac_networks  # noqa: E402
from brax.training.agents.sac import train as sac  # noqa: E402

from pghrl_jax.brax_env import (  # noqa: E402
    BraxEnv,
    ResampleAutoReset,
    wrap_for_training,
)
from pghrl_jax.envs.point_mass import PointMassReach  # noqa: E402

N = 3  # envs in a batch


def _wrapped(kind: str, env: BraxEnv):
    if kind == "ours":
        return wrap_for_training(env, episode_length=env.episode_length)
    return brax_training.wrap(env, episode_length=env.episode_length)


def _rollout(wrapped, steps: int, seed: int = 0):
    """``steps`` zero-action steps of ``N`` envs; the states after reset and after each step."""
    reset, step = jax.jit(wrapped.reset), jax.jit(wrapped.step)
    state = reset(jax.random.split(jax.random.PRNGKey(seed), N))
    states = [state]
    for _ in range(steps):
        state = step(state, jnp.zeros((N, wrapped.action_size)))
        states.append(state)
    return states


def test_the_adapter_is_a_brax_env_of_the_envs_sizes():
    inner = PointMassReach(episode_length=4)
    env = BraxEnv(inner)
    assert isinstance(env, BraxBaseEnv)
    assert (env.observation_size, env.action_size, env.episode_length) == (6, 2, 4)
    assert env.backend == "jax" and env.unwrapped is env
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    assert isinstance(state, BraxState)
    assert state.obs.shape == (6,) and state.reward.shape == () and state.done.shape == ()
    assert set(state.info) == {"invalid"}
    assert {"success", "end_success", "nan_resets", "end_nan_resets"} <= set(state.metrics)
    # pipeline_state is the env's whole State: its key, step counter and params travel with it.
    assert int(state.pipeline_state.data.step) == 0 and "rng" in state.pipeline_state.info
    nstate = jax.jit(env.step)(state, jnp.ones(2))
    assert nstate.obs.shape == (6,) and float(nstate.done) == 0.0
    assert int(nstate.pipeline_state.data.step) == 1
    # Brax's wrappers' own entries survive a step.
    tagged = state.replace(info={**state.info, "steps": jnp.ones(())}, metrics={**state.metrics})
    assert float(env.step(tagged, jnp.ones(2)).info["steps"]) == 1.0


@pytest.mark.parametrize("kind", ["ours", "brax"])
def test_episodes_end_at_the_envs_time_limit_as_truncations(kind):
    """Through both wraps (jit + vmap): done and truncation at exactly step 4, then a new
    episode; the env's own time-limit done would give Brax truncation 0 there."""
    env = BraxEnv(PointMassReach(episode_length=4))
    wrapped = _wrapped(kind, env)
    states = _rollout(wrapped, 9)
    assert states[0].obs.shape == (N, 6)
    assert {"steps", "truncation", "episode_metrics", "episode_done"} <= set(states[0].info)
    done = np.array([s.done for s in states[1:]])
    truncation = np.array([s.info["truncation"] for s in states[1:]])
    steps = np.array([s.info["steps"] for s in states[1:]])
    expected = np.array([0, 0, 0, 1, 0, 0, 0, 1, 0], np.float32)[:, None] * np.ones(N)
    np.testing.assert_array_equal(done, expected)
    np.testing.assert_array_equal(truncation, expected)
    np.testing.assert_array_equal(steps[:, 0], [1, 2, 3, 4, 1, 2, 3, 4, 1])
    # The env's own step counter restarts with the episode (its observation of time is right).
    np.testing.assert_array_equal(states[5].pipeline_state.data.step, np.ones(N))
    # Episode metrics: length and the end value of a metric (its value at the last step).
    ended = states[4]
    np.testing.assert_array_equal(ended.info["episode_metrics"]["length"], np.full(N, 4.0))
    np.testing.assert_allclose(
        ended.info["episode_metrics"]["end_final_distance"], ended.metrics["final_distance"]
    )
    assert np.all(ended.info["episode_metrics"]["final_distance"] > ended.metrics["final_distance"])


@pytest.mark.parametrize("kind", ["ours", "brax"])
def test_a_termination_is_done_without_truncation(kind):
    env = BraxEnv(
        PointMassReach(episode_length=4, success_threshold=10.0, terminate_on_success=True)
    )
    states = _rollout(_wrapped(kind, env), 2)
    for s in states[1:]:
        np.testing.assert_array_equal(s.done, np.ones(N))
        np.testing.assert_array_equal(s.info["truncation"], np.zeros(N))
        np.testing.assert_array_equal(s.info["steps"], np.ones(N))


@pytest.mark.parametrize("kind", ["ours", "brax"])
def test_non_finite_physics_ends_the_episode_and_is_counted(kind):
    """Every step blows up: done, counted in nan_resets, the next obs a finite fresh start;
    ``wrap_for_training`` marks the step as truncation (dropped from the losses), Brax's stock
    wrap as a terminal step."""
    env = BraxEnv(PointMassReach(episode_length=4, nan_probability=1.0))
    states = _rollout(_wrapped(kind, env), 2)
    for s in states[1:]:
        np.testing.assert_array_equal(s.done, np.ones(N))
        np.testing.assert_array_equal(s.info["invalid"], np.ones(N))
        np.testing.assert_array_equal(s.metrics["nan_resets"], np.ones(N))
        np.testing.assert_array_equal(s.info["episode_metrics"]["nan_resets"], np.ones(N))
        assert np.all(np.isfinite(s.obs)) and np.any(s.obs != 0.0)
        expected = np.ones(N) if kind == "ours" else np.zeros(N)
        np.testing.assert_array_equal(s.info["truncation"], expected)


def test_resample_auto_reset_draws_new_episodes_where_brax_replays_the_first():
    env = BraxEnv(PointMassReach(episode_length=2))
    ours = _rollout(_wrapped("ours", env), 6)
    stock = _rollout(_wrapped("brax", env), 6)
    goals = lambda states: np.array([s.pipeline_state.data.goal for s in states])  # noqa: E731
    # The same first episodes (same keys), then: Brax's goals never change, ours every 2 steps
    # (states 0-1 are episode 1, 2-3 episode 2, 4-5 episode 3).
    np.testing.assert_array_equal(goals(ours)[:2], goals(stock)[:2])
    assert np.all(goals(stock) == goals(stock)[0])
    g = goals(ours)
    assert np.all(g[1] != g[2]) and np.all(g[3] != g[4]) and np.all(g[5] != g[6])
    np.testing.assert_array_equal(g[2], g[3])
    # The fresh episode's obs is its own start: it shows the new goal.
    np.testing.assert_array_equal(ours[2].obs[:, 4:6], g[2])
    assert isinstance(_wrapped("ours", env), ResampleAutoReset)


def test_params_are_fixed_per_adapter_and_survive_auto_reset():
    env = BraxEnv(PointMassReach(episode_length=2), params={"w": jnp.full((2,), 7.0)})
    states = _rollout(_wrapped("ours", env), 3)
    for s in states:
        np.testing.assert_array_equal(s.pipeline_state.info["params"]["w"], np.full((N, 2), 7.0))
    assert BraxEnv(PointMassReach()).params == PointMassReach().default_params


def test_wrap_for_training_refuses_what_would_mislead():
    env = BraxEnv(PointMassReach(episode_length=4))
    with pytest.raises(ValueError, match="episode_length 5"):
        wrap_for_training(env, episode_length=5)
    with pytest.raises(ValueError, match="action_repeat"):
        wrap_for_training(env, episode_length=4, action_repeat=2)
    with pytest.raises(ValueError, match="randomization_fn"):
        wrap_for_training(env, randomization_fn=lambda sys, rng: (sys, None))
    with pytest.raises(TypeError):
        BraxEnv(env)
    with pytest.raises(KeyError, match="no_such_metric"):
        BraxEnv(PointMassReach(), end_metrics=("no_such_metric",)).reset(jax.random.PRNGKey(0))
    # A pghrl_jax Env is wrapped with its defaults.
    assert isinstance(wrap_for_training(PointMassReach(episode_length=4)).unwrapped, BraxEnv)


def _finite(metrics: dict) -> bool:
    return all(np.all(np.isfinite(np.asarray(v))) for v in metrics.values())


def test_brax_ppo_trains_on_the_point_mass():
    env = BraxEnv(PointMassReach(episode_length=5, nan_probability=0.02))
    progress = []
    make_policy, params, metrics = ppo.train(
        env,
        num_timesteps=80,
        episode_length=env.episode_length,
        wrap_env_fn=wrap_for_training,
        num_envs=4,
        batch_size=4,
        num_minibatches=2,
        unroll_length=5,
        num_updates_per_batch=1,
        num_evals=2,
        num_eval_envs=4,
        normalize_observations=True,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks,
            policy_hidden_layer_sizes=(8,),
            value_hidden_layer_sizes=(8,),
        ),
        progress_fn=lambda step, m: progress.append(step),
    )
    assert progress == [0, 80]
    assert _finite(metrics)
    for key in ("eval/episode_reward", "eval/episode_end_success", "eval/episode_nan_resets"):
        assert key in metrics
    assert 0.0 < metrics["eval/avg_episode_length"] <= 5.0
    normalizer, policy, value = params
    assert normalizer.mean.shape == (6,)
    assert policy["params"]["hidden_0"]["kernel"].shape == (6, 8)
    assert policy["params"]["hidden_1"]["kernel"].shape == (8, 4)  # mean and scale per action
    assert value["params"]["hidden_1"]["kernel"].shape == (8, 1)
    action, _ = make_policy(params, deterministic=True)(jnp.zeros((3, 6)), jax.random.PRNGKey(0))
    assert action.shape == (3, 2) and np.all(np.abs(action) <= 1.0)


def test_brax_sac_trains_on_the_point_mass():
    env = BraxEnv(PointMassReach(episode_length=5, nan_probability=0.02))
    make_policy, params, metrics = sac.train(
        env,
        num_timesteps=64,
        episode_length=env.episode_length,
        wrap_env_fn=wrap_for_training,
        num_envs=4,
        batch_size=8,
        min_replay_size=16,
        grad_updates_per_step=1,
        num_evals=2,
        num_eval_envs=4,
        normalize_observations=True,
        network_factory=functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=(8,)),
    )
    assert _finite(metrics)
    assert metrics["training/buffer_current_size"] > 16
    assert "eval/episode_end_success" in metrics and "training/critic_loss" in metrics
    normalizer, policy = params
    assert normalizer.mean.shape == (6,)
    assert policy["params"]["hidden_0"]["kernel"].shape == (6, 8)
    assert policy["params"]["hidden_1"]["kernel"].shape == (8, 4)
    action, _ = make_policy(params, deterministic=True)(jnp.zeros((3, 6)), jax.random.PRNGKey(0))
    assert action.shape == (3, 2)


def test_brax_ppo_trains_on_mico_lift_with_a_reward_variant():
    """One training program at tiny shapes: 2 envs, 3-step episodes, the Task Only variant as
    runtime params; the training episodes' metrics come back through Brax's logger."""
    from pghrl_jax.envs.registry import make_env
    from pghrl_jax.rewards import variant_params

    mico = make_env("lift", episode_length=3)
    env = BraxEnv(mico, variant_params("task_only"), end_metrics=("success", "cube_side"))
    assert env.backend == "mjx"
    episodes = []
    make_policy, params, metrics = ppo.train(
        env,
        num_timesteps=6,
        episode_length=env.episode_length,
        wrap_env_fn=wrap_for_training,
        num_envs=2,
        batch_size=2,
        num_minibatches=1,
        unroll_length=3,
        num_updates_per_batch=1,
        num_evals=1,
        num_eval_envs=2,
        run_evals=False,
        log_training_metrics=True,
        normalize_observations=True,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks,
            policy_hidden_layer_sizes=(4,),
            value_hidden_layer_sizes=(4,),
        ),
        progress_fn=lambda step, m: episodes.append(m) if "episode/length" in m else None,
    )
    assert _finite(metrics) and "training/policy_loss" in metrics
    assert episodes, "no training episode finished"
    ep = episodes[-1]
    assert ep["episode/length"] == 3.0  # the env's own time limit, no termination
    assert _finite(ep)
    # The cube side at the episode's end: one of the sampled sizes, not a sum over steps.
    side = mico.config.cube_side
    assert 0.9 * side < ep["episode/end_cube_side"] < 1.1 * side
    normalizer, policy, _ = params
    obs = mico.observation_size
    assert normalizer.mean.shape == (obs,)
    assert policy["params"]["hidden_0"]["kernel"].shape == (obs, 4)
    assert policy["params"]["hidden_1"]["kernel"].shape == (4, 2 * mico.action_size)
