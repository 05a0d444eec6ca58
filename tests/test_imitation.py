"""Behaviour cloning (pghrl_jax/td3/imitation.py), the expert's recording, and experiments/imitate.py's
episode filter."""

import jax
import numpy as np
import pytest

from experiments.imitate import demonstration_pairs
from pghrl_jax.td3.config import td3_preset
from pghrl_jax.td3.evaluate import make_policy
from pghrl_jax.td3.imitation import behavior_cloning
from pghrl_jax.td3.networks import make_networks

TEACHER = np.random.default_rng(0).normal(size=(6, 3))


@pytest.fixture(scope="module")
def short_relocate():
    """One 8-step relocation env for the rollout tests: its compiled reset/step are shared."""
    from pghrl_jax.envs.registry import make_env

    return make_env("relocate", "task_only", episode_length=8)


def teacher_data(n, seed=0):
    """A nonlinear teacher in the actor's range; observations on another scale than 1 (the
    normaliser must take it out) and one constant feature (std 0)."""
    obs = np.random.default_rng(seed).normal(size=(n, 6)) * 5.0 + 3.0
    obs[:, -1] = 2.0
    actions = np.tanh(np.sin((obs - 3.0) / 5.0) @ TEACHER)
    return obs.astype(np.float32), actions.astype(np.float32)


def test_behavior_cloning_fits_a_teacher_on_held_out_inputs():
    config = td3_preset("smoke", actor_hidden_sizes=(64, 64), normalize_observations=True)
    obs, actions = teacher_data(4000)
    test_obs, test_actions = teacher_data(500, seed=1)  # inputs not trained on
    params, normalizer, losses = behavior_cloning(
        config,
        6,
        3,
        obs,
        actions,
        [0, 1],
        steps=1500,
        batch_size=256,
        learning_rate=3e-3,
        chunk=500,
    )
    assert losses.shape == (2, 3) and np.all(losses[:, -1] < 0.2 * losses[:, 0])
    np.testing.assert_allclose(np.asarray(normalizer.mean[0]), obs.mean(0), rtol=1e-4, atol=1e-4)
    policy = make_policy(make_networks(config, 6, 3), config)
    baseline = np.mean(np.sum((test_actions - test_actions.mean(0)) ** 2, -1))  # predict the mean
    for i in range(2):
        p_i = jax.tree_util.tree_map(lambda x: x[i], params)
        n_i = jax.tree_util.tree_map(lambda x: x[i], normalizer)
        predicted = np.asarray(policy(p_i, n_i, test_obs))
        assert np.mean(np.sum((predicted - test_actions) ** 2, -1)) < 0.05 * baseline
    # Seeds differ (their initialisation and minibatches): compare a kernel, not a zero-initialised bias.
    kernel = next(x for x in jax.tree_util.tree_leaves(params) if x.ndim == 3)
    assert not np.allclose(kernel[0], kernel[1])


@pytest.mark.parametrize(
    "bad, match",
    [
        (lambda o, a: (o[:, :5], a), "obs size 5"),
        (lambda o, a: (o, a * 2.0), r"\[-1, 1\]"),
        (lambda o, a: (np.where(o > 7, np.nan, o), a), "NaN"),
        (lambda o, a: (o[:0], a[:0]), "no demonstration"),
        (lambda o, a: (o, a[:-1]), "need obs"),
    ],
)
def test_behavior_cloning_rejects_bad_demonstrations(bad, match):
    obs, actions = bad(*teacher_data(50))
    with pytest.raises(ValueError, match=match):
        behavior_cloning(td3_preset("smoke"), 6, 3, obs, actions, [0], steps=1)


def test_demonstration_pairs_keep_live_steps_of_successful_episodes():
    demos = {
        "obs": np.arange(3 * 4 * 2, dtype=np.float32).reshape(3, 4, 2),
        "actions": np.zeros((3, 4, 1), np.float32),
        "alive": np.array([[1, 1, 1, 1], [1, 1, 0, 0], [1, 1, 1, 1]], np.float32),
        "success": np.array([1.0, 1.0, 0.0]),
        "ik_failed": np.array([False, False, False]),
    }
    obs, actions, kept = demonstration_pairs(demos, successful_only=True)
    assert kept == 2 and obs.shape == (6, 2) and actions.shape == (6, 1)
    np.testing.assert_array_equal(obs[-1], demos["obs"][1, 1])
    assert demonstration_pairs(demos, successful_only=False)[2] == 3
    demos["ik_failed"] = np.array([True, True, False])
    with pytest.raises(ValueError, match="no demonstration"):
        demonstration_pairs(demos, successful_only=True)


def test_scripted_rollout_records_what_the_policy_saw_and_sent(monkeypatch, short_relocate):
    from pghrl_jax.envs.scripted import ABOVE_END, OPEN, batched_reset_and_step, rollout

    env = short_relocate
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    got = rollout(env, keys, batch=2, record=True)
    assert got["obs"].shape == (2, 8, env.observation_size) and got["actions"].shape == (
        2,
        8,
        env.action_size,
    )
    np.testing.assert_allclose(
        got["obs"][:, 0], np.asarray(batched_reset_and_step(env)[0](keys).obs), atol=1e-6
    )
    assert np.all(got["alive"] == 1.0) and not got["ik_failed"].any()
    assert np.all(np.abs(got["actions"]) <= 1.0) and np.all(
        got["actions"][:, : min(8, ABOVE_END), 6:] == OPEN
    )
    assert np.any(
        np.abs(got["actions"][:, :, :6]) > 0.1
    )  # the arm moves towards its first waypoint
    # The recorded actions replayed through the env reproduce the recorded observations.
    reset, step = batched_reset_and_step(env)  # the functions rollout compiled
    state = reset(keys)
    for t in range(7):
        state = step(state, got["actions"][:, t])
        np.testing.assert_allclose(np.asarray(state.obs), got["obs"][:, t + 1], atol=1e-4)
        if t == 2:
            after_third = jax.device_get(state.metrics)
    np.testing.assert_allclose(
        got["task_error"], np.asarray(step(state, got["actions"][:, 7]).metrics["task_error"])
    )
    # An episode that ends early (env 0 after its third step): its later steps are not alive, and
    # its final metrics are those of the step it ended at.
    import jax.numpy as jnp

    import pghrl_jax.envs.scripted as scripted

    def ending_step(state, action):
        new = step(state, action)
        return new.replace(
            done=jnp.where((new.info["step"] == 3) & (jnp.arange(2) == 0), 1.0, new.done)
        )

    monkeypatch.setattr(scripted, "batched_reset_and_step", lambda env: (reset, ending_step))
    ended = rollout(env, keys, batch=2, record=True)
    assert ended["alive"].tolist() == [[1, 1, 1, 0, 0, 0, 0, 0], [1] * 8]
    for key in ("task_error", "success", "dropped"):
        assert ended[key][0] == pytest.approx(float(after_third[key][0])), key
        assert ended[key][1] == pytest.approx(float(got[key][1])), key


def test_dagger_rollout_follows_the_policy_and_records_the_experts_labels(short_relocate):
    # rollout(policy=...): the policy drives (replaying its actions reproduces the observations),
    # the recorded actions are the expert's labels, and episodes are numbered across batches.
    from pghrl_jax.envs.scripted import OPEN, batched_reset_and_step, rollout

    env = short_relocate
    keys = jax.random.split(
        jax.random.PRNGKey(3), 4
    )  # two batches of the size the other test compiled
    seen = []

    def drive(obs, episodes):
        seen.append(episodes.tolist())
        return np.tile(np.linspace(-0.3, 0.3, env.action_size, dtype=np.float32), (len(obs), 1)) * (
            1 + episodes[:, None]
        )

    got = rollout(env, keys, batch=2, record=True, policy=drive)
    expert = rollout(env, keys, batch=2, record=True)
    assert seen == [[0, 1]] * 8 + [[2, 3]] * 8
    np.testing.assert_allclose(got["obs"][:, 0], expert["obs"][:, 0], atol=1e-6)
    np.testing.assert_allclose(
        got["actions"][:, 0], expert["actions"][:, 0]
    )  # same start, same expert
    assert np.all(
        got["actions"][:, :, 6:] == OPEN
    )  # the expert's label, not the policy's finger actions
    # the expert labels where the policy took the arm, not where it would have gone itself
    assert not np.allclose(got["actions"][:, 1:, :6], expert["actions"][:, 1:, :6], atol=1e-3)
    reset, step = batched_reset_and_step(env)
    state = reset(keys[:2])
    for t in range(7):
        state = step(state, drive(np.asarray(state.obs), np.arange(2)))
        np.testing.assert_allclose(np.asarray(state.obs), got["obs"][:2, t + 1], atol=1e-4)


def test_clone_driver_drives_episode_i_with_seed_i_mod_seeds():
    from types import SimpleNamespace

    from experiments.imitate import clone_driver

    config = td3_preset("smoke", actor_hidden_sizes=(16,), normalize_observations=True)
    obs, actions = teacher_data(64)
    params, normalizer, _ = behavior_cloning(
        config, 6, 3, obs, actions, [0, 1], steps=2, batch_size=8
    )
    drive = clone_driver(
        config, SimpleNamespace(observation_size=6, action_size=3), params, normalizer
    )
    got = drive(obs[:5], np.arange(3, 8))
    policy = make_policy(make_networks(config, 6, 3), config)
    for row, episode in enumerate(range(3, 8)):
        p, n = jax.tree_util.tree_map(lambda x: x[episode % 2], (params, normalizer))
        np.testing.assert_allclose(
            got[row], np.asarray(policy(p, n, obs[row : row + 1]))[0], rtol=1e-5, atol=1e-6
        )


def test_dagger_round_is_recorded_once_and_reused_only_for_the_same_run(
    short_relocate, tmp_path, monkeypatch
):
    import dataclasses

    import pghrl_jax.envs.scripted as scripted
    from experiments.imitate import ImitateConfig, dagger_round

    env = short_relocate
    config = ImitateConfig(
        task="relocate",
        demos=2,
        seeds=2,
        td3_preset="smoke",
        steps=2,
        dagger_episodes=4,
        expert_batch=2,
    )
    td3_config = td3_preset("smoke")
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(32, env.observation_size)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(32, env.action_size)).astype(np.float32)
    params, normalizer, _ = behavior_cloning(
        td3_config,
        env.observation_size,
        env.action_size,
        obs,
        actions,
        [0, 1],
        steps=2,
        batch_size=8,
    )
    fits = []

    def fitted():
        fits.append(1)
        return td3_config, params, normalizer

    path = tmp_path / "dagger_0.npz"
    first = dagger_round(config, env, path, 0, fitted)
    assert len(fits) == 1 and first["obs"].shape == (4, 8, env.observation_size) and path.exists()
    again = dagger_round(
        dataclasses.replace(config, eval_episodes=7, dagger_rounds=4), env, path, 0, fitted
    )
    assert len(fits) == 1  # the same run's round: read back, no fit
    np.testing.assert_array_equal(again["actions"], first["actions"])
    dagger_round(
        dataclasses.replace(config, steps=3), env, path, 0, fitted
    )  # other clones drove it
    assert len(fits) == 2
    monkeypatch.setattr(
        scripted, "EXPERT_SETTINGS", {**scripted.EXPERT_SETTINGS, "correct_at": [1, 2, 3]}
    )
    dagger_round(
        dataclasses.replace(config, steps=3), env, path, 0, fitted
    )  # another expert labelled it
    assert len(fits) == 3
    second = dagger_round(
        config, env, tmp_path / "dagger_1.npz", 1, fitted
    )  # other starts than round 0's
    assert not np.allclose(second["obs"][:, 0], first["obs"][:, 0])
