"""TD3 learner tests on the point-mass task (CPU, one device).

Compiled programs are cached per (env instance, config, num_envs, devices), so tests share
module-level env instances and configs to compile each program once.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.sharding import PartitionSpec as P

from pghrl_jax.envs.base import Env, State
from pghrl_jax.envs.point_mass import PointMassConfig, PointMassReach
from pghrl_jax.td3 import TD3Config, TrainingDiverged, evaluate, td3_preset, train
from pghrl_jax.td3 import checkpoint as ckpt
from pghrl_jax.td3.losses import actor_loss, critic_loss, td3_target
from pghrl_jax.td3.normalizer import (
    NormalizerState,
    normalizer_init,
    normalizer_refit_misfits,
    normalizer_reweight,
    normalizer_update,
)
from pghrl_jax.td3.program import TD3Program, _epoch_key, get_program, polyak_update
from pghrl_jax.td3.replay import (
    Transition,
    replay_init,
    replay_insert,
    replay_sample,
    transition_spec,
)

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

ENV = PointMassReach()
# Small and fast: shared by the resume, seed, fine-tune, metrics and evaluate tests.
FAST = td3_preset("smoke", log_every_env_steps=256, save_replay=True)
FAST_ENVS = 4

# Tuned on 2 CPU cores: 4 of 4 seeds reach eval success >= 0.99 at 32k env steps (about 15 s).
LEARN = td3_preset(
    "smoke",
    updates_per_step=2,
    batch_size=128,
    learning_starts=1000,
    actor_hidden_sizes=(64, 64),
    critic_hidden_sizes=(64, 64),
    log_every_env_steps=8000,
)


def leaves_equal(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb)
    )


def max_abs_diff(a, b) -> float:
    return max(
        float(np.max(np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64))))
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b))
    )


def assert_trees_close(a, b, rtol: float) -> None:
    """Leaf by leaf: max |a - b| <= rtol * max |b| + 1e-6 (integer leaves must be equal)."""
    paths = jax.tree_util.tree_flatten_with_path(b)[0]
    for (path, y), x in zip(paths, jax.tree_util.tree_leaves(a)):
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        assert x.shape == y.shape, jax.tree_util.keystr(path)
        err = np.max(np.abs(x - y)) if x.size else 0.0
        assert err <= rtol * (np.max(np.abs(y)) if y.size else 0.0) + 1e-6, (
            jax.tree_util.keystr(path),
            err,
        )


def seed_slice(tree, i):
    """Seed ``i`` of a tree whose every leaf has a leading seed axis, keeping the axis (as numpy
    arrays: for comparisons, without compiling a slice per leaf shape and seed)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[i : i + 1], tree)


# ----- config ------------------------------------------------------------------------------


def test_presets_match_paper_table():
    c = td3_preset("paper")
    assert (c.gamma, c.batch_size, c.buffer_size, c.tau) == (0.99, 256, 1_000_000, 0.005)
    assert (c.actor_learning_rate, c.critic_learning_rate, c.policy_delay) == (1e-3, 1e-3, 2)
    assert (c.exploration_noise_min, c.exploration_noise_max) == (0.1, 0.1)
    assert (c.target_noise, c.target_noise_clip, c.updates_per_step) == (0.2, 0.5, 1)
    p = td3_preset("parallel")
    assert p.batch_size >= 4096 and p.updates_per_step > 1 and p.normalize_observations
    assert p.exploration_noise_max > p.exploration_noise_min
    assert TD3Config.from_json(p.to_json()) == p


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"gamma": 1.0}, "gamma"),
        ({"tau": 0.0}, "tau"),
        ({"batch_size": 0}, "batch_size"),
        ({"batch_size": 2.5}, "batch_size"),
        ({"policy_delay": 0}, "policy_delay"),
        ({"num_critics": 1}, "num_critics"),
        ({"exploration_noise_min": 0.5, "exploration_noise_max": 0.1}, "exploration_noise_max"),
        ({"actor_hidden_sizes": ()}, "actor_hidden_sizes"),
        ({"layer_norm": 1}, "layer_norm"),
        ({"actor_learning_rate": float("nan")}, "actor_learning_rate"),
        ({"batch_size": 512, "buffer_size": 256}, "batch_size"),
        ({"max_grad_norm": -1.0}, "max_grad_norm"),
        ({"bc_alpha": 0.0}, "bc_alpha"),
        ({"finetune_refit_rms": 0.0}, "finetune_refit_rms"),
        ({"finetune_normalizer_count": -1}, "finetune_normalizer_count"),
        ({"finetune_freeze_normalizer": 1}, "finetune_freeze_normalizer"),
        ({"exploration_noise_correlation": 1.0}, "exploration_noise_correlation"),
        ({"exploration_noise_correlation": -0.1}, "exploration_noise_correlation"),
    ],
)
def test_config_errors_name_the_field(overrides, field):
    with pytest.raises(ValueError, match=rf"TD3Config\.{field} "):
        td3_preset("smoke", **overrides)


def test_unknown_preset_and_field_errors():
    with pytest.raises(ValueError, match=r"presets: \['paper', 'parallel', 'smoke'\]"):
        td3_preset("fast")
    with pytest.raises(ValueError, match="unknown TD3Config field"):
        td3_preset("paper", learning_rate=1e-3)


# ----- replay, normaliser, losses ----------------------------------------------------------


def test_replay_insert_drops_invalid_and_wraps():
    buf = replay_init(5, transition_spec(1, 1))

    def batch(values):
        v = jnp.asarray(values, jnp.float32)
        return Transition(
            obs=v[:, None], action=v[:, None], reward=v, next_obs=v[:, None], discount=v
        )

    buf = replay_insert(buf, batch([1, 2, 3]), jnp.array([True, False, True]))
    assert int(buf.size) == 2 and int(buf.position) == 2
    np.testing.assert_array_equal(buf.data.reward[:2], [1, 3])
    buf = replay_insert(buf, batch([4, 5, 6, 7]), jnp.array([True, True, True, True]))
    assert int(buf.size) == 5 and int(buf.position) == 1
    np.testing.assert_array_equal(buf.data.reward, [7, 3, 4, 5, 6])
    sample = replay_sample(buf, jax.random.PRNGKey(0), 1000)
    assert set(np.unique(sample.reward)) == {3.0, 4.0, 5.0, 6.0, 7.0}


def test_normalizer_matches_numpy_with_mask():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, (n, 4)).astype(np.float32) for n in (7, 1, 30)]
    masks = [rng.random(len(b)) > 0.3 for b in batches]
    state = normalizer_init(4)
    for b, m in zip(batches, masks):
        b = b.copy()
        b[~m] = np.nan  # masked rows must not matter, even when non-finite
        state = normalizer_update(state, jnp.asarray(b), jnp.asarray(m))
    kept = np.concatenate([b[m] for b, m in zip(batches, masks)])
    assert float(state.count) == len(kept)
    np.testing.assert_allclose(state.mean, kept.mean(0), rtol=1e-5)
    np.testing.assert_allclose(state.variance, kept.var(0), rtol=1e-4)


def test_normalizer_reweight_is_a_prior_of_that_weight():
    """Source stats re-counted as 50 observations, then 200 new ones: numpy's weighted mixture."""
    rng = np.random.default_rng(1)
    source = rng.normal([0.0, 5.0, 0.08], [1.0, 2.0, 0.001], (5000, 3))
    new = rng.normal([1.0, 5.0, 0.15], [1.0, 0.5, 0.03], (200, 3))
    state = normalizer_update(normalizer_init(3), jnp.asarray(source, jnp.float32))
    tuned = normalizer_update(normalizer_reweight(state, 50), jnp.asarray(new, jnp.float32))
    w = np.array([50.0, 200.0])
    means, variances = (
        np.stack([source.mean(0), new.mean(0)]),
        np.stack([source.var(0), new.var(0)]),
    )
    mean = (w[:, None] * means).sum(0) / w.sum()
    var = (w[:, None] * (variances + (means - mean) ** 2)).sum(0) / w.sum()
    assert float(tuned.count) == 250
    np.testing.assert_allclose(tuned.mean, mean, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(tuned.variance, var, rtol=1e-3)
    # A smaller source keeps its count; 0 starts afresh (only the new data counts).
    assert float(normalizer_reweight(state, 10**9).count) == 5000
    fresh = normalizer_update(normalizer_reweight(state, 0), jnp.asarray(new, jnp.float32))
    np.testing.assert_allclose(fresh.mean, new.mean(0), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(fresh.variance, new.var(0), rtol=1e-3)


def test_normalizer_refit_takes_only_misfit_features_from_the_batch():
    """Feature 0 fits, 1 is shifted by 10 std, 2 is 10x wider: only 1 and 2 take the batch's stats."""
    rng = np.random.default_rng(2)
    source = rng.normal([0.0, 0.0, 0.0], [1.0, 1.0, 0.01], (4000, 3))
    state = normalizer_update(normalizer_init(3), jnp.asarray(source, jnp.float32))
    batch = rng.normal([0.1, 10.0, 0.0], [1.0, 1.0, 0.1], (500, 3)).astype(np.float32)
    refit = normalizer_refit_misfits(state, jnp.asarray(batch), 4.0)
    assert float(refit.count) == 4000
    np.testing.assert_allclose(refit.mean[0], state.mean[0])
    np.testing.assert_allclose(refit.variance[0], state.variance[0])
    np.testing.assert_allclose(refit.mean[1:], batch.mean(0)[1:], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(refit.variance[1:], batch.var(0)[1:], rtol=1e-3)
    # An empty (never updated) normaliser is left alone: its first update sets it anyway.
    empty = normalizer_refit_misfits(normalizer_init(3), jnp.asarray(batch), 4.0)
    assert float(empty.count) == 0 and not np.any(np.asarray(empty.m2))


@pytest.fixture(scope="module")
def fast_program():
    return get_program(ENV, FAST, FAST_ENVS, tuple(jax.local_devices()))


@pytest.fixture(scope="module")
def one_agent(fast_program):
    state = fast_program.init([0])
    return jax.jit(lambda agent: jax.tree_util.tree_map(lambda x: x[0], agent))(state.agent)


def random_batch(n: int, obs_size: int = 6, action_size: int = 2, seed: int = 1) -> Transition:
    k = jax.random.split(jax.random.PRNGKey(seed), 5)
    return Transition(
        obs=jax.random.normal(k[0], (n, obs_size)),
        action=jax.random.uniform(k[1], (n, action_size), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], (n,)),
        next_obs=jax.random.normal(k[3], (n, obs_size)),
        discount=(jax.random.uniform(k[4], (n,)) > 0.2).astype(jnp.float32),
    )


def test_clipped_double_q_target(fast_program, one_agent):
    nets = fast_program.networks
    b = random_batch(32)
    # The target (one program for both noise settings, as in training) and its reference.
    target_fn = jax.jit(
        lambda noise, clip: td3_target(
            nets,
            one_agent.target_actor_params,
            one_agent.target_critic_params,
            b.reward,
            b.discount,
            b.next_obs,
            jax.random.PRNGKey(0),
            gamma=0.9,
            target_noise=noise,
            target_noise_clip=clip,
        )
    )
    target = target_fn(0.0, 0.5)
    q_next = jax.jit(lambda actor, critic, obs: nets.q_values(critic, obs, nets.act(actor, obs)))
    q = np.asarray(
        q_next(one_agent.target_actor_params, one_agent.target_critic_params, b.next_obs)
    )
    assert q.shape == (2, 32) and not np.allclose(q[0], q[1])  # critics initialised differently
    expected = np.asarray(b.reward) + 0.9 * np.asarray(b.discount) * np.minimum(q[0], q[1])
    np.testing.assert_allclose(target, expected, rtol=1e-6, atol=1e-6)
    # Smoothing noise is clipped: with a huge std every perturbed action lands on +-clip or +-1.
    noisy = target_fn(100.0, 0.05)
    assert np.all(np.isfinite(noisy)) and not np.allclose(noisy, target)


class _ScaledQ:
    """Networks whose Q values are ``scale`` times those of ``networks``."""

    def __init__(self, networks, scale: float):
        self.networks, self.scale = networks, scale

    def act(self, params, obs):
        return self.networks.act(params, obs)

    def q_values(self, params, obs, action):
        return self.scale * self.networks.q_values(params, obs, action)

    def first_q(self, params, obs, action):
        return self.scale * self.networks.first_q(params, obs, action)


def test_td3_bc_actor_loss(fast_program, one_agent):
    nets, actor, critic = fast_program.networks, one_agent.actor_params, one_agent.critic_params
    b = random_batch(64)
    # Each loss and gradient is one program (as in training), not one per operation.
    pi = np.asarray(jax.jit(nets.act)(actor, b.obs), np.float64)
    q_pi = jax.jit(lambda p, c: nets.q_values(c, b.obs, nets.act(p, b.obs))[0])
    q = np.asarray(q_pi(actor, critic), np.float64)
    # The actor's Q_1 (critic 0 applied alone) is the ensemble's first output.
    q_first = jax.jit(lambda p, c: nets.first_q(c, b.obs, nets.act(p, b.obs)))(actor, critic)
    np.testing.assert_allclose(q_first, q, rtol=1e-6, atol=1e-6)
    plain = jax.jit(lambda p, c: actor_loss(p, c, nets, b.obs))
    assert float(plain(actor, critic)) == pytest.approx(-q.mean(), rel=1e-5)
    # -alpha/mean|Q| mean Q + mean squared distance to the batch's actions (float64 reference).
    expected = -2.5 / np.abs(q).mean() * q.mean() + np.mean(
        (pi - np.asarray(b.action, np.float64)) ** 2
    )
    loss = lambda p, c: actor_loss(p, c, nets, b.obs, b.action, 2.5)  # noqa: E731
    assert float(jax.jit(loss)(actor, critic)) == pytest.approx(expected, rel=1e-5)
    # The Q term does not depend on Q's scale: a critic 1000 times larger changes nothing.
    scaled = _ScaledQ(nets, 1000.0)
    scaled_loss = jax.jit(lambda p, c: actor_loss(p, c, scaled, b.obs, b.action, 2.5))
    assert float(scaled_loss(actor, critic)) == pytest.approx(expected, rel=1e-5)
    # No gradient through lambda: the gradient is that of the loss with lambda held constant.
    lam = 2.5 / np.abs(q).mean()
    fixed = lambda p: (
        -lam * jnp.mean(nets.q_values(critic, b.obs, nets.act(p, b.obs))[0])  # noqa: E731
        + jnp.mean((nets.act(p, b.obs) - b.action) ** 2)
    )
    grads = jax.jit(jax.grad(loss))(actor, critic), jax.jit(jax.grad(fixed))(actor)
    assert max_abs_diff(*grads) < 1e-6


def test_delayed_actor_and_exact_polyak(fast_program, one_agent):
    update = fast_program.update_fn()
    batch = random_batch(FAST.batch_size)
    key = jax.random.PRNGKey(3)
    after, metrics = update(one_agent, batch, key, False)
    assert leaves_equal(after.actor_params, one_agent.actor_params)
    assert leaves_equal(after.actor_opt_state, one_agent.actor_opt_state)
    assert leaves_equal(after.target_actor_params, one_agent.target_actor_params)
    assert leaves_equal(after.target_critic_params, one_agent.target_critic_params)
    assert not leaves_equal(after.critic_params, one_agent.critic_params)
    assert float(metrics["actor_updated"]) == 0.0

    after2, metrics2 = update(after, batch, key, True)
    assert float(metrics2["actor_updated"]) == 1.0
    assert not leaves_equal(after2.actor_params, after.actor_params)
    tau = FAST.tau
    for target, old, online in (
        (after2.target_actor_params, after.target_actor_params, after2.actor_params),
        (after2.target_critic_params, after.target_critic_params, after2.critic_params),
    ):
        expected = jax.tree_util.tree_map(
            lambda t, o: np.float32(1 - tau) * np.asarray(t) + np.float32(tau) * np.asarray(o),
            old,
            online,
        )
        # Exact up to float32 rounding (XLA may fuse the multiply-add): within a few ulp.
        assert max_abs_diff(target, expected) < 1e-7
        assert max_abs_diff(polyak_update(old, online, tau), target) < 1e-7


def test_policy_delay_counts_in_training(fast_history):
    for record in fast_history:
        assert record["actor_updates"] == record["critic_updates"] // FAST.policy_delay


def _dynamics(obs, action, c=PointMassConfig()):
    pos, vel = obs[..., :2], obs[..., 2:4]
    vel = (1 - c.damping) * vel + c.max_acceleration * c.dt * np.clip(action, -1, 1)
    return np.clip(pos + c.dt * vel, -c.arena, c.arena), vel


def test_time_outs_bootstrap_with_final_obs_and_terminations_do_not():
    """Short episodes that either time out (step 3) or terminate on coming within 0.5 of the goal."""
    c = PointMassConfig(episode_length=3, terminate_on_success=True, success_threshold=0.5)
    cfg = td3_preset("smoke", learning_starts=10_000, buffer_size=1024)
    program = get_program(PointMassReach(c), cfg, 16, tuple(jax.local_devices()))
    state = program.init([0])
    state, _ = program.compile_epoch(state, 6)(state)
    data = jax.tree_util.tree_map(lambda x: np.asarray(x[0]), state.replay.data)
    n = int(state.replay.size[0, 0])
    assert n == 96
    obs, next_obs, discount = data.obs[:n], data.next_obs[:n], data.discount[:n]
    pos, vel = _dynamics(obs, data.action[:n], c)
    # Every stored next obs is the state the transition reached, also at time-outs and terminations.
    np.testing.assert_allclose(next_obs[:, :2], pos, atol=1e-6)
    np.testing.assert_allclose(next_obs[:, 2:4], vel, atol=1e-6)
    np.testing.assert_array_equal(next_obs[:, 4:], obs[:, 4:])
    reached = np.linalg.norm(pos - obs[:, 4:], axis=-1) < c.success_threshold
    assert 0 < reached.sum() < n
    np.testing.assert_array_equal(discount, np.where(reached, 0.0, 1.0))  # time-outs bootstrap
    # Episode bookkeeping: an env's next transition starts from a fresh episode after each end.
    env_step = np.zeros(16, int)
    for t in range(6):
        rows = slice(16 * t, 16 * (t + 1))
        env_step += 1
        ended = reached[rows] | (env_step == 3)
        if t < 5:
            following = slice(16 * (t + 1), 16 * (t + 2))
            cont = ~ended
            np.testing.assert_array_equal(next_obs[rows][cont], obs[following][cont])
            assert np.all(np.any(next_obs[rows][ended] != obs[following][ended], axis=-1))
        env_step[ended] = 0


# ----- training ----------------------------------------------------------------------------


def test_point_mass_learns_to_reach():
    start = time.perf_counter()
    result = train(
        ENV,
        LEARN,
        num_envs=8,
        total_env_steps=32_000,
        seed=0,
        num_seeds=2,
        eval_every_env_steps=32_000,
        eval_episodes=128,
    )
    elapsed = time.perf_counter() - start
    success = np.asarray(result.final_eval["success"])
    print(f"point mass: success per seed {success}, {elapsed:.1f} s")
    assert elapsed < 120
    assert np.all(success > 0.8), success
    assert np.all(np.asarray(result.final_eval["final_distance"]) < 0.1)
    first, last = result.history[0], result.history[-2]
    assert last["train/episode_return"] > first["train/episode_return"]


def drop_compiled_epoch(program: TD3Program, state, length: int) -> None:
    """Forget ``program``'s compiled ``length``-step epoch for states shaped like ``state``, so
    that a test exercises the compile paths with a program the other tests share: compiling it
    again is a look-up in JAX's persistent cache (on by default), not a second XLA compile."""
    program._compiled_epochs.pop(_epoch_key(state, length), None)


def test_an_epoch_is_compiled_in_the_background_to_the_same_program(fast_program):
    # Two seeds' 64-step epoch, the program the vmapped-seed and fine-tune runs use, dropped from
    # the program's caches so that the thread compiles it whatever ran before.
    program, length = fast_program, 64
    state = program.init([0, 1])
    drop_compiled_epoch(program, state, length)
    twin = jax.tree_util.tree_map(jnp.copy, state)
    program.compile_epoch_in_background(state, length)
    (future,) = program._pending_epochs.values()
    epoch = program.compile_epoch(state, length)  # waits for, then uses, the thread's program
    assert epoch is future.result() and not program._pending_epochs
    background, _ = epoch(state)
    foreground, _ = program.epoch_fn(length).lower(twin).compile()(twin)
    assert leaves_equal(background, foreground)
    program.compile_epoch_in_background(background, length)  # already compiled: nothing starts
    assert not program._pending_epochs


def test_a_failed_background_compile_falls_back_to_compiling_in_the_caller(fast_program):
    # One seed's 64-step epoch, fast_run's program, dropped so that the caller must compile it.
    program, length = fast_program, 64
    state = program.init([0])
    drop_compiled_epoch(program, state, length)
    failed = concurrent.futures.Future()
    failed.set_exception(RuntimeError("out of memory while autotuning"))
    program._pending_epochs[_epoch_key(state, length)] = failed
    with pytest.warns(RuntimeWarning, match="background compile of the 64-step epoch failed"):
        epoch = program.compile_epoch(state, length)
    assert not program._pending_epochs
    after, _ = epoch(state)
    assert int(after.counters.train_steps) == length


def test_train_compiles_its_shorter_last_epoch_ahead(fast_program, monkeypatch):
    # FAST's 4 envs x 64 steps per epoch (fast_run's program); 264 steps = 4 epochs and one of 8.
    started = []
    real = TD3Program.compile_epoch_in_background

    def ahead(self, state, length):
        real(self, state, length)
        started.append((length, _epoch_key(state, length) in self._pending_epochs))

    monkeypatch.setattr(TD3Program, "compile_epoch_in_background", ahead)
    drop_compiled_epoch(fast_program, fast_program.init([0]), 8)  # so that a thread compiles it
    result = train(ENV, FAST, num_envs=FAST_ENVS, total_env_steps=1056, seed=0)
    assert started == [(8, True)] and result.env_steps == 1056  # a thread was compiling it
    assert not get_program(ENV, FAST, FAST_ENVS, tuple(jax.local_devices()))._pending_epochs  # used
    assert [r["env_steps"] for r in result.history if r["seed"] == 0] == [256, 512, 768, 1024, 1056]
    train(ENV, FAST, num_envs=FAST_ENVS, total_env_steps=1024, seed=0)  # whole epochs: none ahead
    # A run the wall-clock cap stops after its first epoch would never use it: nothing ahead.
    capped = train(
        ENV, FAST, num_envs=FAST_ENVS, total_env_steps=1056, seed=1, max_wall_seconds=1e-6
    )
    assert capped.env_steps == 256 and started == [(8, True)]


def test_wall_cap_stops_before_an_epoch_that_would_pass_it(monkeypatch):
    # The training loop's clock advances only while an epoch runs: 10 s per 64-step epoch.
    train_module = sys.modules["pghrl_jax.td3.train"]
    clock = [0.0]
    monkeypatch.setattr(train_module, "_now", lambda: clock[0])
    real = TD3Program.compile_epoch

    def compile_epoch(self, state, length):
        epoch = real(self, state, length)

        def timed(s):
            clock[0] += 10.0 * length / 64
            return epoch(s)

        return timed

    monkeypatch.setattr(TD3Program, "compile_epoch", compile_epoch)
    ends = {}
    for cap in (25.0, 40.0, 41.25):
        clock[0] = 0.0
        ends[cap] = train(
            ENV, FAST, num_envs=FAST_ENVS, total_env_steps=1056, seed=0, max_wall_seconds=cap
        ).env_steps
    # FAST's 4 envs: 64 steps (256 env steps) an epoch, the programs of the test above. 25 s:
    # epochs end at 10 and 20 s, a third would end at 30. 40 s: four full epochs, and the
    # shorter fifth (8 steps, 1.25 s at that pace) would end at 41.25. 41.25 s: everything.
    assert ends == {25.0: 512, 40.0: 1024, 41.25: 1056}


def test_evaluations_and_checkpoints_more_often_than_the_log_interval_still_happen(tmp_path):
    # Both happen between compiled epochs; an epoch as long as the log interval (4096 here)
    # would have evaluated and saved only at the end.
    cfg = dataclasses.replace(FAST, log_every_env_steps=4096, checkpoint_every_env_steps=256)
    result = train(
        ENV,
        cfg,
        num_envs=FAST_ENVS,
        total_env_steps=1024,
        seed=0,
        eval_every_env_steps=512,
        eval_episodes=8,  # fast_run's evaluation program
        checkpoint_dir=str(tmp_path / "ckpt"),
    )
    assert sorted({r["env_steps"] for r in result.history if "eval/success" in r}) == [512, 1024]
    assert ckpt.CheckpointStore(str(tmp_path / "ckpt"), keep=2).all_steps() == [768, 1024]


@pytest.fixture(scope="module")
def fast_run(tmp_path_factory):
    """2048 env steps straight through, with metrics, eval and a checkpoint."""
    d = tmp_path_factory.mktemp("fast_run")
    calls = []
    result = train(
        ENV,
        FAST,
        num_envs=FAST_ENVS,
        total_env_steps=2048,
        seed=0,
        eval_every_env_steps=1024,
        eval_episodes=8,
        checkpoint_dir=str(d / "ckpt"),
        metrics_path=str(d / "metrics.jsonl"),
        progress_fn=lambda s, m: calls.append((s, m)),
    )
    return result, d, calls


@pytest.fixture(scope="module")
def fast_history(fast_run):
    return fast_run[0].history


def test_resume_is_bit_for_bit(fast_run, tmp_path):
    straight, _, _ = fast_run
    d = str(tmp_path / "ckpt")
    first = train(
        ENV,
        FAST,
        num_envs=FAST_ENVS,
        total_env_steps=1024,
        checkpoint_dir=d,
        eval_every_env_steps=1024,
        eval_episodes=8,
    )
    assert ckpt.CheckpointStore(d, keep=2).latest_step() == 1024
    assert (first.training_calls, first.prior_wall_seconds, first.prior_compile_seconds) == (
        1,
        0.0,
        0.0,
    )
    again = train(
        ENV, FAST, num_envs=FAST_ENVS, total_env_steps=1024, checkpoint_dir=d, resume=True
    )
    assert again.env_steps == 1024 and again.training_calls == 1  # nothing left to train: no call
    resumed = train(
        ENV,
        FAST,
        num_envs=FAST_ENVS,
        total_env_steps=2048,
        checkpoint_dir=d,
        resume=True,
        eval_every_env_steps=1024,
        eval_episodes=8,
    )
    assert resumed.history[0]["env_steps"] == 1280
    # The checkpoint carries the first call's count and seconds (all a killed call leaves behind).
    assert resumed.training_calls == 2
    assert {r["training_call"] for r in first.history} == {1} and {
        r["training_call"] for r in resumed.history
    } == {2}
    assert (
        0 < resumed.prior_wall_seconds <= first.history[-1]["wall_seconds"]
    )  # taken before saving
    assert resumed.history[0]["wall_seconds"] > resumed.prior_wall_seconds
    assert resumed.prior_compile_seconds == pytest.approx(first.compile_seconds)
    # Both totals count every call: this one's part is what it adds to the first's.
    assert (
        resumed.compile_seconds > resumed.prior_compile_seconds
        and resumed.wall_seconds > resumed.prior_wall_seconds
    )
    assert leaves_equal(resumed.state, straight.state)
    for key in ("success", "episode_return"):
        np.testing.assert_array_equal(resumed.final_eval[key], straight.final_eval[key])


def test_resume_without_saved_replay_refills_before_updating(tmp_path):
    d = str(tmp_path / "ckpt")
    cfg = dataclasses.replace(FAST, save_replay=False)  # host-only field: same compiled program
    first = train(ENV, cfg, num_envs=FAST_ENVS, total_env_steps=512, checkpoint_dir=d)
    assert int(first.state.counters.update_steps) == 65  # warm-up of 64 steps, then 1 update a step
    assert not (tmp_path / "ckpt" / "512" / "replay").exists()
    resumed = train(
        ENV, cfg, num_envs=FAST_ENVS, total_env_steps=1024, checkpoint_dir=d, resume=True
    )
    # A fresh buffer: 64 steps of policy-driven refill, then updates again.
    assert int(resumed.state.replay.size[0, 0]) == 512
    assert int(resumed.state.counters.update_steps) == 130
    assert resumed.history[0]["critic_updates"] == 1


def test_resume_refuses_other_config_and_unasked_overwrite(fast_run):
    _, d, _ = fast_run
    with pytest.raises(FileExistsError, match="resume=True"):
        train(ENV, FAST, num_envs=FAST_ENVS, total_env_steps=2048, checkpoint_dir=str(d / "ckpt"))
    with pytest.raises(ValueError, match="tau"):
        train(
            ENV,
            dataclasses.replace(FAST, tau=0.01),
            num_envs=FAST_ENVS,
            total_env_steps=4096,
            checkpoint_dir=str(d / "ckpt"),
            resume=True,
        )


def test_checkpoint_layout_and_keep_two(fast_run):
    _, d, _ = fast_run
    root = d / "ckpt"
    assert TD3Config.from_dict(json.loads((root / "td3_config.json").read_text())) == FAST
    run = json.loads((root / "run.json").read_text())
    assert run["num_envs"] == FAST_ENVS and run["seeds"] == [0]
    store = ckpt.CheckpointStore(str(root), keep=2)
    assert store.all_steps() == [2048]  # checkpoint_every None: only at the end
    store.close()
    # A folder with only the config files (a call killed before its first checkpoint) has none.
    assert ckpt.has_checkpoint(str(root))
    bare = d / "bare"
    bare.mkdir(exist_ok=True)
    for name in ("td3_config.json", "run.json"):
        (bare / name).write_text((root / name).read_text())
    assert not ckpt.has_checkpoint(str(bare)) and not ckpt.has_checkpoint(str(d / "missing"))


def test_unfinalised_step_is_ignored_and_removed(fast_run, tmp_path):
    """What a kill -9 mid-save leaves (a step directory Orbax never renamed) is not a checkpoint."""
    import shutil

    root = tmp_path / "ckpt"
    shutil.copytree(fast_run[1] / "ckpt", root)
    shutil.copytree(root / "2048", root / "2304.orbax-checkpoint-tmp")
    shutil.copytree(
        root / "2048" / "agent", root / "2304.orbax-checkpoint-tmp" / "agent.orbax-checkpoint-tmp"
    )
    store = ckpt.CheckpointStore(str(root), keep=2)
    assert store.latest_step() == 2048
    assert sorted(p.name for p in root.iterdir()) == ["2048", "run.json", "td3_config.json"]


def test_vmapped_seeds_match_separate_runs(fast_run):
    together = train(ENV, FAST, num_envs=FAST_ENVS, total_env_steps=2048, seed=0, num_seeds=2)
    alone_1 = train(ENV, FAST, num_envs=FAST_ENVS, total_env_steps=2048, seed=1)
    for i, alone in enumerate((fast_run[0], alone_1)):
        # float32 reassociation in batched matmuls drifts by ~1e-6 per update; Adam carries it on.
        for part in ("agent", "collect"):
            assert_trees_close(
                seed_slice(getattr(together.state, part), i), getattr(alone.state, part), 2e-3
            )
        assert_trees_close(seed_slice(together.policy_params, i), alone.policy_params, 1e-4)
    assert together.seeds == (0, 1)


def test_metrics_jsonl_and_progress_fn(fast_run):
    result, d, calls = fast_run
    lines = [json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()]
    assert lines == result.history and len(lines) == 8
    for key in (
        "env_steps",
        "seed",
        "wall_seconds",
        "sps",
        "gradient_steps",
        "critic_loss",
        "actor_loss",
        "train/episode_return",
        "train/success",
        "invalid_transitions",
    ):
        assert key in lines[-1], key
    assert "eval/success" in lines[3] and "eval/success" not in lines[2]
    assert [s for s, _ in calls] == [256 * (i + 1) for i in range(8)]
    assert calls[-1][1]["critic_loss"] == pytest.approx(lines[-1]["critic_loss"])


def test_evaluate_outputs_and_trajectory(fast_run):
    result = fast_run[0]
    out = evaluate(
        ENV,
        result.policy_params,
        result.normalizer,
        num_episodes=5,
        rng=jax.random.PRNGKey(0),
        config=FAST,
        return_trajectory=True,
    )
    assert out["success"].shape == (1,) and out["success/per_episode"].shape == (1, 5)
    assert out["episode_return/per_episode"].shape == (1, 5)
    np.testing.assert_allclose(out["episode_length/per_episode"], 50)
    assert out["trajectory/final_distance"].shape == (1, 50)
    np.testing.assert_allclose(
        out["trajectory/reward"].sum(-1), out["episode_return/per_episode"][:, 0], rtol=1e-5
    )
    np.testing.assert_allclose(
        out["trajectory/final_distance"][:, -1], out["final_distance/per_episode"][:, 0]
    )
    with pytest.raises(ValueError, match="leading seed axis"):
        evaluate(
            ENV,
            jax.tree_util.tree_map(lambda x: x[0], result.policy_params),
            result.normalizer,
            num_episodes=2,
            rng=jax.random.PRNGKey(0),
            config=FAST,
        )
    # Configs that differ only in host-loop fields share the compiled evaluation.
    from pghrl_jax.td3.evaluate import _compiled_evaluate

    misses = _compiled_evaluate.cache_info().misses
    again = evaluate(
        ENV,
        result.policy_params,
        result.normalizer,
        num_episodes=5,
        rng=jax.random.PRNGKey(0),
        config=dataclasses.replace(FAST, critic_warmup_env_steps=64, log_every_env_steps=32),
        return_trajectory=True,
    )
    assert _compiled_evaluate.cache_info().misses == misses
    np.testing.assert_array_equal(again["success/per_episode"], out["success/per_episode"])


def test_evaluate_freezes_finished_episodes(fast_run):
    result = fast_run[0]
    done_at_once = PointMassReach(
        PointMassConfig(terminate_on_success=True, success_threshold=10.0)
    )
    out = evaluate(
        done_at_once,
        result.policy_params,
        result.normalizer,
        num_episodes=4,
        rng=jax.random.PRNGKey(0),
        config=FAST,
        return_trajectory=True,
    )
    np.testing.assert_array_equal(out["episode_length/per_episode"], 1)
    np.testing.assert_array_equal(out["success/per_episode"], 1)
    np.testing.assert_allclose(
        out["episode_return/per_episode"][0, 0], out["trajectory/reward"][0, 0]
    )
    np.testing.assert_array_equal(out["trajectory/alive"][0, 1:], 0)


def test_seeds_batched_flat_match_one_seed_at_a_time():
    # Evaluation and the training step flatten (seed, env) into one env batch. Three seeds with
    # different actors and normalisers on an env with NaN physics: each seed's outputs (means over
    # valid episodes, per-episode rows, the trajectory) must equal an evaluation of that seed alone,
    # and the flat training env step must equal each seed's own batched step.
    import functools

    from pghrl_jax.envs.wrappers import BatchedAutoReset
    from pghrl_jax.td3.evaluate import evaluate_agents, make_policy
    from pghrl_jax.td3.networks import make_networks

    flaky = PointMassReach(PointMassConfig(nan_probability=0.03))
    seeds, episodes = 3, 8
    normalizing = dataclasses.replace(
        FAST, normalize_observations=True
    )  # so each seed's normaliser counts
    networks = make_networks(normalizing, flaky.observation_size, flaky.action_size)
    init = jax.jit(jax.vmap(lambda k: networks.init(k)[0]))  # one program, not one per operation
    params = init(jax.random.split(jax.random.PRNGKey(0), seeds))
    shift = lambda x: x + 0.3 * jnp.arange(seeds).reshape((seeds,) + (1,) * x.ndim).astype(x.dtype)  # noqa: E731
    norm = jax.tree_util.tree_map(shift, normalizer_init(flaky.observation_size))
    rngs = jax.random.split(jax.random.PRNGKey(7), seeds)
    run = jax.jit(
        functools.partial(
            evaluate_agents,
            flaky,
            make_policy(networks, normalizing),
            num_episodes=episodes,
            with_trajectory=True,
        )
    )
    together = run(params, norm, rngs)
    invalid = np.asarray(together["episode_invalid/per_episode"])
    assert invalid.any() and not invalid.all()  # the valid-only means are really exercised
    assert len({tuple(row) for row in np.asarray(together["episode_return/per_episode"])}) == seeds
    for i in range(seeds):
        alone = run(seed_slice(params, i), seed_slice(norm, i), seed_slice(rngs, i))
        assert set(alone) == set(together)
        for key in together:
            np.testing.assert_allclose(
                np.asarray(together[key])[i],
                np.asarray(alone[key])[0],
                atol=1e-5,
                err_msg=f"seed {i}, {key}",
            )
    program = get_program(flaky, FAST, FAST_ENVS, tuple(jax.local_devices()))
    per_seed = jax.jit(jax.vmap(BatchedAutoReset(flaky, FAST_ENVS).step))
    step_flat = jax.jit(program._step_envs)
    state = jax.jit(jax.vmap(BatchedAutoReset(flaky, FAST_ENVS).reset))(
        jax.random.split(jax.random.PRNGKey(3), seeds)
    )
    for t in range(20):
        action = jax.random.uniform(
            jax.random.PRNGKey(t), (seeds, FAST_ENVS, flaky.action_size), minval=-1, maxval=1
        )
        flat = step_flat(state, action)
        assert leaves_equal(flat, per_seed(state, action)), f"step {t}"
        state = flat


def test_finetune_loads_params_with_fresh_buffer(fast_run):
    source = fast_run[0].state.agent
    # 256 env steps refill the fresh buffer; the last of them runs the first update, a critic-only
    # one (policy delay), so actor and targets must still be exactly the loaded ones, per seed.
    tuned = train(
        ENV,
        FAST,
        num_envs=FAST_ENVS,
        total_env_steps=256,
        seed=5,
        num_seeds=2,
        init_from=str(fast_run[1] / "ckpt"),
    )
    agent = tuned.state.agent
    for i in range(2):
        for name in ("actor_params", "target_actor_params", "target_critic_params"):
            assert leaves_equal(seed_slice(getattr(agent, name), i), getattr(source, name)), name
        assert not leaves_equal(seed_slice(agent.critic_params, i), source.critic_params)
    assert int(tuned.state.replay.size[0, 0]) == 256 and int(tuned.state.counters.update_steps) == 1
    assert int(tuned.state.counters.random_action_train_steps) == 0
    with pytest.raises(ValueError, match="actor_hidden_sizes"):
        train(
            ENV,
            dataclasses.replace(FAST, actor_hidden_sizes=(16,)),
            num_envs=FAST_ENVS,
            total_env_steps=8,
            init_from=str(fast_run[1] / "ckpt"),
        )


def test_finetune_from_a_policy_file_warms_the_critic_up_first(fast_run, tmp_path):
    source = fast_run[0].state.agent
    path = str(tmp_path / "policy.msgpack")
    # A source normaliser that saw a million observations (variance 4 in every feature), whose
    # feature 0 sits far from anything the env produces (mean 1000): only that one is refitted.
    n = source.normalizer
    seen = NormalizerState(
        count=jnp.full_like(n.count, 1e6),
        mean=jnp.full_like(n.mean, 0.5).at[..., 0].set(1e3),
        m2=jnp.full_like(n.m2, 4e6),
    )
    ckpt.save_policy(path, source.actor_params, seen)
    # Updates start at training step 63 (0-based; 256 env steps of 4 envs fill the buffer); the
    # actor then stays frozen for 65 more steps (260 env steps): steps 0..127, all 512 env steps
    # of this run, move only the critics and their targets.
    cfg = dataclasses.replace(
        FAST, critic_warmup_env_steps=260, finetune_refit_rms=4.0, finetune_normalizer_count=100
    )
    frozen = train(
        ENV, cfg, num_envs=FAST_ENVS, total_env_steps=512, seed=3, num_seeds=2, init_from=path
    )
    agent = frozen.state.agent
    # The inherited statistics count as 100 observations per seed (FAST does not normalise, so
    # nothing was added): same mean and variance, weight cut.
    np.testing.assert_array_equal(agent.normalizer.count, [100.0, 100.0])
    variance = agent.normalizer.m2 / agent.normalizer.count[:, None]
    np.testing.assert_allclose(variance[:, 1:], 4.0, rtol=1e-6)
    np.testing.assert_allclose(agent.normalizer.mean[:, 1:], 0.5)
    assert np.all(np.abs(agent.normalizer.mean[:, 0]) < 10) and np.all(variance[:, 0] < 4.0)
    assert int(frozen.state.counters.actor_frozen_train_steps) == 128
    assert (
        int(frozen.state.counters.update_steps) > 32
        and int(frozen.state.counters.random_action_train_steps) == 0
    )
    for i in range(2):
        assert leaves_equal(seed_slice(agent.actor_params, i), source.actor_params)
        assert leaves_equal(seed_slice(agent.target_actor_params, i), source.actor_params)
        # Fresh critics (not the source's), and their targets have followed them.
        assert not leaves_equal(seed_slice(agent.critic_params, i), source.critic_params)
    fresh = get_program(ENV, cfg, FAST_ENVS, tuple(jax.local_devices())).init((3, 4)).agent
    assert not leaves_equal(agent.target_critic_params, fresh.target_critic_params)
    assert all(r["actor_updates"] == 0 for r in frozen.history)
    moved = train(
        ENV, cfg, num_envs=FAST_ENVS, total_env_steps=768, seed=3, num_seeds=2, init_from=path
    )
    assert not leaves_equal(seed_slice(moved.state.agent.actor_params, 0), source.actor_params)
    assert moved.history[-1]["actor_updates"] > 0
    for changed in (dict(actor_hidden_sizes=(16,)), dict(layer_norm=True)):
        with pytest.raises(ValueError, match="other network sizes"):
            train(
                ENV,
                dataclasses.replace(FAST, **changed),
                num_envs=FAST_ENVS,
                total_env_steps=8,
                init_from=path,
            )


def test_finetune_can_keep_the_inherited_normaliser_fixed(fast_run, tmp_path):
    source = fast_run[0].state.agent
    path = str(tmp_path / "policy.msgpack")
    n = source.normalizer
    seen = NormalizerState(
        count=jnp.full_like(n.count, 1e3),
        mean=jnp.full_like(n.mean, 0.5),
        m2=jnp.full_like(n.m2, 4e3),
    )
    ckpt.save_policy(path, source.actor_params, seen)
    base = dataclasses.replace(FAST, normalize_observations=True, finetune_normalizer_count=None)
    normalizers = {
        freeze: train(
            ENV,
            dataclasses.replace(base, finetune_freeze_normalizer=freeze),
            num_envs=FAST_ENVS,
            total_env_steps=64,
            seed=3,
            num_seeds=2,
            init_from=path,
        ).state.agent.normalizer
        for freeze in (False, True)
    }
    kept, moved = normalizers[True], normalizers[False]
    np.testing.assert_array_equal(kept.count, [1e3, 1e3])
    np.testing.assert_array_equal(kept.mean, np.full(kept.mean.shape, 0.5, np.float32))
    np.testing.assert_array_equal(kept.m2, np.full(kept.m2.shape, 4e3, np.float32))
    # Without the flag the same run adds its observations (the env's are nowhere near mean 0.5).
    assert np.all(moved.count > 1e3) and not np.allclose(moved.mean, 0.5)
    with pytest.raises(ValueError, match="needs init_from"):
        train(
            ENV,
            dataclasses.replace(base, finetune_freeze_normalizer=True),
            num_envs=FAST_ENVS,
            total_env_steps=8,
        )


def test_policy_seeds_are_selected_in_the_order_asked(tmp_path):
    from pghrl_jax.td3.networks import make_networks

    nets = make_networks(FAST, ENV.observation_size, ENV.action_size)
    template = ckpt.policy_template(nets, ENV.observation_size, num_seeds=3)
    # Every leaf holds its seed's number plus a per-element ramp: seeds are told apart everywhere.
    numbered = (
        lambda t: jax.tree_util.tree_map(  # noqa: E731
            lambda x: (
                jnp.arange(3).reshape(-1, *[1] * (x.ndim - 1))
                + jnp.linspace(0, 0.5, int(np.prod(x.shape[1:]))).reshape(x.shape[1:])
            ).astype(x.dtype),
            t,
        )
    )
    actor, norm = numbered(template[0]), numbered(template[1])
    ckpt.save_policy(str(tmp_path / "all.msgpack"), actor, norm)
    ckpt.select_policy_seeds(str(tmp_path / "all.msgpack"), str(tmp_path / "two.msgpack"), [2, 0])
    got_actor, got_norm = ckpt.load_policy(str(tmp_path / "two.msgpack"), *template)
    pick = lambda t: jax.tree_util.tree_map(lambda x: np.asarray(x)[[2, 0]], t)  # noqa: E731
    assert leaves_equal(got_actor, pick(actor)) and leaves_equal(got_norm, pick(norm))
    with pytest.raises(ValueError, match="holds seeds 0..2"):
        ckpt.select_policy_seeds(str(tmp_path / "all.msgpack"), str(tmp_path / "bad.msgpack"), [3])


def test_checkpoint_without_an_appended_field_restores_it_as_zero(tmp_path, caplog):
    # A checkpoint written before a field was appended to an item (Counters gained
    # actor_frozen_train_steps) still resumes, the new leaf as zero (never frozen), also in a
    # store opened afresh on the folder, as a resumed run opens it (and without Orbax warnings).
    import logging
    import types

    store = ckpt.CheckpointStore(str(tmp_path), keep=2)
    old = types.SimpleNamespace(
        counters={"a": jnp.int32(3), "b": jnp.int32(4)},
        agent={"w": jnp.ones(2)},
        collect={"c": jnp.zeros(2)},
        replay=None,
    )
    store.save(8, old, save_replay=False, meta={"env_steps": 8})
    store.close()
    scalar = jax.ShapeDtypeStruct((), jnp.int32)
    with caplog.at_level(logging.WARNING):
        store = ckpt.CheckpointStore(str(tmp_path), keep=2)
        abstract = {"counters": {"a": scalar, "b": scalar, "c": scalar}, "meta": None}
        restored = store.restore(8, abstract)
    assert [int(restored["counters"][k]) for k in "abc"] == [3, 4, 0]
    assert restored["meta"]["env_steps"] == 8
    assert not [r for r in caplog.records if "could not be restored" in r.getMessage()]
    store.close()


# ----- NaN handling ------------------------------------------------------------------------


def test_invalid_transitions_are_dropped_and_counted():
    flaky = PointMassReach(PointMassConfig(nan_probability=0.05))
    cfg = td3_preset("smoke", learning_starts=64, log_every_env_steps=1024)
    # Two seeds (their envs step as one flat batch): each seed's count and buffer are its own.
    result = train(flaky, cfg, num_envs=FAST_ENVS, total_env_steps=2048, num_seeds=2)
    replay = result.state.replay
    for s, seed in enumerate(result.seeds):
        invalid = sum(r["invalid_transitions"] for r in result.history if r["seed"] == seed)
        assert 40 < invalid < 180  # about 5 % of 2048
        size = int(replay.size[s, 0])
        assert size == 2048 - invalid
        data = jax.tree_util.tree_map(lambda x: np.asarray(x[s, :size]), replay.data)
        assert all(np.all(np.isfinite(x)) for x in jax.tree_util.tree_leaves(data))
        # Placeholders (all-zero next obs) never enter the buffer.
        assert not np.any(np.all(data.next_obs == 0.0, axis=-1))
    assert all(np.all(np.isfinite(x)) for x in jax.tree_util.tree_leaves(result.policy_params))
    assert result.history[-1]["train/nan_resets"] == 0.0  # stats cover valid episodes only


class NaNReward(Env):
    """Point mass whose reward is NaN without flagging invalid: an env bug the guard must catch."""

    def __init__(self):
        self.inner = PointMassReach()

    observation_size = property(lambda self: self.inner.observation_size)
    action_size = property(lambda self: self.inner.action_size)
    episode_length = property(lambda self: self.inner.episode_length)

    def reset(self, rng, params=None) -> State:
        return self.inner.reset(rng, params)

    def step(self, state, action) -> State:
        nstate = self.inner.step(state, action)
        return nstate.replace(reward=nstate.reward * jnp.nan)


def test_nan_params_raise_and_keep_last_good_checkpoint(tmp_path):
    # Updates start at env step 260 (learning_starts), after the checkpoint at 256: the first
    # update reads NaN rewards, so the run must stop naming env step 260.
    d = str(tmp_path / "ckpt")
    cfg = dataclasses.replace(FAST, learning_starts=260, checkpoint_every_env_steps=256)
    env = NaNReward()
    with pytest.raises(
        TrainingDiverged, match=r"after env step 260 .*last good checkpoint: env step 256"
    ):
        train(env, cfg, num_envs=FAST_ENVS, total_env_steps=2048, checkpoint_dir=d)
    store = ckpt.CheckpointStore(d, keep=2)
    assert store.all_steps() == [256]
    program = get_program(env, cfg, FAST_ENVS, tuple(jax.local_devices()))
    agent = store.restore(256, {"agent": program.abstract_state(1).agent})["agent"]
    assert bool(ckpt.all_finite(agent))
    # The store itself refuses to write non-finite parameters.
    bad = program.init([0])
    nan_params = jax.tree_util.tree_map(lambda x: x * jnp.nan, bad.agent.actor_params)
    with pytest.raises(TrainingDiverged, match="refusing to checkpoint"):
        store.save(
            512,
            bad.replace(agent=bad.agent.replace(actor_params=nan_params)),
            save_replay=False,
            meta={},
        )
    assert store.latest_step() == 256


KILL_SCRIPT = textwrap.dedent(
    """
    import sys
    from pghrl_jax.envs.point_mass import PointMassReach
    from pghrl_jax.td3 import td3_preset, train
    cfg = td3_preset("smoke", log_every_env_steps=256, save_replay=True, checkpoint_every_env_steps=256)
    train(PointMassReach(), cfg, num_envs=4, total_env_steps=10**7, checkpoint_dir=sys.argv[1], resume=True)
    """
)


def test_kill_9_mid_training_resumes_from_last_complete_checkpoint(tmp_path):
    """A process that saves (with its replay buffer) after every 256 env steps, so that it spends
    most of its time saving, is SIGKILLed; the directory still resumes from a complete step."""
    d = tmp_path / "ckpt"
    env = dict(os.environ, PYTHONPATH=REPO, JAX_PLATFORMS="cpu")
    proc = subprocess.Popen(
        [sys.executable, "-c", KILL_SCRIPT, str(d)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    deadline = time.time() + 90
    while time.time() < deadline and proc.poll() is None:
        steps = [p for p in d.iterdir() if p.name.isdigit()] if d.exists() else []
        if len(steps) >= 2:
            break
        time.sleep(0.05)
    time.sleep(0.37)  # land somewhere inside the save loop
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stdout.read().decode()[-2000:]
    cfg = dataclasses.replace(FAST, checkpoint_every_env_steps=256)
    store = ckpt.CheckpointStore(str(d), keep=2)
    latest = store.latest_step()
    store.close()
    assert latest is not None and latest >= 256
    result = train(
        ENV,
        cfg,
        num_envs=FAST_ENVS,
        total_env_steps=latest + 256,
        checkpoint_dir=str(d),
        resume=True,
    )
    assert result.env_steps == latest + 256 and result.history[0]["env_steps"] == latest + 256
    assert not [p.name for p in d.iterdir() if "tmp" in p.name]


def test_an_evaluation_compiled_ahead_is_the_one_that_runs():
    """prepare_evaluate compiles evaluate's program in a thread for given shapes; the evaluate
    of those shapes then runs it (not the jitted function) and returns what the jitted one did."""
    from pghrl_jax.td3 import prepare_evaluate
    from pghrl_jax.td3.config import program_config
    from pghrl_jax.td3.evaluate import _compiled_evaluate
    from pghrl_jax.td3.networks import make_networks

    config = td3_preset("smoke")
    networks = make_networks(config, ENV.observation_size, ENV.action_size)
    actors = jax.vmap(lambda k: networks.init(k)[0])(jax.random.split(jax.random.PRNGKey(4), 3))
    norm = jax.tree_util.tree_map(
        lambda x: jnp.stack([x] * 3), normalizer_init(ENV.observation_size)
    )
    rng = jax.random.PRNGKey(11)
    want = evaluate(ENV, actors, norm, num_episodes=7, rng=rng, config=config)
    prepare_evaluate(ENV, config, num_episodes=7, num_agents=3)
    program = _compiled_evaluate(ENV, program_config(config), 7, False)
    (pending,) = program._ahead.values()
    pending.result()
    jitted, program.jitted = program.jitted, None  # a call that skipped the ahead one fails
    try:
        got = evaluate(ENV, actors, norm, num_episodes=7, rng=rng, config=config)
    finally:
        program.jitted = jitted
    for key in want:
        np.testing.assert_array_equal(np.asarray(got[key]), np.asarray(want[key]), err_msg=key)


def test_bfloat16_networks_keep_float32_parameters_and_outputs():
    """network_dtype="bfloat16": the same parameter tree in float32, float32 actions and Q values
    within bf16 rounding of the float32 networks' on the same parameters, and float32 gradients
    of both losses, finite and nonzero."""
    from pghrl_jax.td3.networks import make_networks

    config = dataclasses.replace(FAST, layer_norm=True)
    wide = make_networks(config, ENV.observation_size, ENV.action_size)
    half = make_networks(
        dataclasses.replace(config, network_dtype="bfloat16"),
        ENV.observation_size,
        ENV.action_size,
    )
    actor, critic = wide.init(jax.random.PRNGKey(0))
    assert jax.tree_util.tree_structure(half.init(jax.random.PRNGKey(0))) == (
        jax.tree_util.tree_structure((actor, critic))
    )
    b = random_batch(256, ENV.observation_size, ENV.action_size)
    for f in (
        lambda n: n.act(actor, b.obs),
        lambda n: n.q_values(critic, b.obs, b.action),
        lambda n: n.first_q(critic, b.obs, b.action),
    ):
        want, got = jax.jit(lambda: f(wide))(), jax.jit(lambda: f(half))()
        assert got.dtype == jnp.float32 and got.shape == want.shape
        scale = float(jnp.max(jnp.abs(want)))
        assert float(jnp.max(jnp.abs(got - want))) < 0.05 * scale + 1e-3
        assert not np.array_equal(np.asarray(got), np.asarray(want))  # it did run in bf16
    # The losses' gradients (what Adam then takes) are float32, finite and nonzero.
    target = jnp.ones((256,), jnp.float32)
    critic_grad = jax.jit(jax.grad(lambda c: critic_loss(c, half, b.obs, b.action, target)[0]))(
        critic
    )
    actor_grad = jax.jit(jax.grad(lambda a: actor_loss(a, critic, half, b.obs)))(actor)
    for grads in (critic_grad, actor_grad):
        leaves = jax.tree_util.tree_leaves(grads)
        assert all(g.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(g))) for g in leaves)
        assert any(float(jnp.max(jnp.abs(g))) > 0 for g in leaves)
    with pytest.raises(ValueError, match="network_dtype"):
        td3_preset("smoke", network_dtype="float16")


def test_correlated_exploration_noise_is_a_unit_ar1_process_in_the_training_step():
    """exploration_noise_correlation rho: the actions the training program takes deviate from
    the policy's by noise_scale * n with n an AR(1) process of unit variance and lag-one
    correlation rho (numpy float64 estimates over many envs); rho = 0 keeps no noise state."""
    rho = 0.9
    config = dataclasses.replace(FAST, exploration_noise_correlation=rho, learning_starts=0)
    program = get_program(ENV, config, 4096, tuple(jax.local_devices()))
    state = program.init([0])
    assert state.collect.noise.shape == (1, 4096, ENV.action_size)
    assert (
        get_program(ENV, FAST, FAST_ENVS, tuple(jax.local_devices())).init([0]).collect.noise
        is None
    )

    def three_steps(state):
        """The act phase's unit noise at three consecutive steps (same env states)."""
        agent, collect, out = state.agent, state.collect, []
        one = lambda a, c: program._act(a, c, False)
        for _ in range(3):
            agent, action, _, noise = jax.vmap(one)(agent, collect)
            policy = jax.vmap(lambda a, o: program.policy(a.actor_params, a.normalizer, o))(
                agent, collect.env_state.obs
            )
            out.append((action - policy) / collect.noise_scale[..., None])
            collect = collect.replace(noise=noise)
        return out

    # One device: the program's per-device code runs under shard_map (its keys fold the device in).
    unit_noise = jax.jit(
        jax.shard_map(
            three_steps, mesh=program.mesh, in_specs=(P(),), out_specs=P(), check_vma=False
        )
    )

    # Policy actions of an untrained actor sit well inside [-1, 1]; clipping is rare at scales
    # <= 0.1 (FAST), so (action - policy) / scale is the unit noise itself.
    n0, n1, n2 = (np.asarray(x, np.float64).reshape(-1) for x in unit_noise(state))
    assert abs(np.std(n1) - 1.0) < 0.03 and abs(np.std(n2) - 1.0) < 0.03
    assert abs(np.corrcoef(n0, n1)[0, 1] - rho) < 0.02
    assert abs(np.corrcoef(n0, n2)[0, 1] - rho**2) < 0.03
    # The first step continues the stationary draw stored at init.
    first = np.asarray(state.collect.noise, np.float64).reshape(-1)
    assert abs(np.corrcoef(first, n0)[0, 1] - rho) < 0.02


def test_correlated_noise_trains_and_resumes_bit_for_bit(tmp_path):
    """The noise state is part of the training state: a run checkpointed at 512 env steps and
    resumed to 1024 ends in the state of one that ran straight through."""
    config = dataclasses.replace(FAST, exploration_noise_correlation=0.9)
    kw = dict(num_envs=FAST_ENVS, seed=0)
    straight = train(ENV, config, total_env_steps=1024, **kw)
    d = str(tmp_path / "ckpt")
    train(ENV, config, total_env_steps=512, checkpoint_dir=d, **kw)
    resumed = train(ENV, config, total_env_steps=1024, checkpoint_dir=d, resume=True, **kw)
    assert straight.state.collect.noise.shape == (1, FAST_ENVS, ENV.action_size)
    assert leaves_equal(resumed.state, straight.state)
    # The noise changed the run: white noise (FAST) from the same seed ends elsewhere.
    white = train(ENV, FAST, total_env_steps=1024, **kw)
    assert not leaves_equal(white.state.agent.actor_params, straight.state.agent.actor_params)
