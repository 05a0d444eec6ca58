"""Per-episode physics randomisation and observation noise of the MICO env (EnvConfig fields).

One batched env with every range on is compiled once (reset and auto-reset step) and shared;
a default env's reset and a batched `reset_to` cost one compile each. References come from the
scene's MuJoCo C model (float64) and `mj_setConst`.
"""

from __future__ import annotations

import copy
import dataclasses
import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from pghrl_jax.envs.base import Env, State
from pghrl_jax.envs.config import READY_ARM_POSE, EnvConfig
from pghrl_jax.envs.episode_model import EPISODE_MODEL_FIELDS
from pghrl_jax.envs.kinematics import solve_hand_down
from pghrl_jax.envs.mico import MicoGraspEnv
from pghrl_jax.envs.wrappers import BatchedAutoReset

RANGES = {
    "friction_scale_range": (0.6, 1.4),
    "mass_scale_range": (0.8, 1.5),
    "actuator_gain_scale_range": (0.8, 1.2),
    "joint_damping_scale_range": (0.7, 1.3),
}
SCALE_OF_RANGE = {
    "friction": "friction_scale_range",
    "mass": "mass_scale_range",
    "gain": "actuator_gain_scale_range",
    "damping": "joint_damping_scale_range",
}
NOISE = 0.02
HORIZON = 120  # long enough for the scripted grasp below (85 steps) without a truncation
NUM_ENVS = 6
# The palm's pair and each finger sphere's (<segment>_object, <segment>_object_1 .. _3).
HAND_OBJECT_PAIRS = ("palm_object",) + tuple(
    f"{seg}_{i}_object{k}"
    for seg in ("prox", "dist")
    for i in (1, 2, 3)
    for k in ("", "_1", "_2", "_3")
)


def simple_reward(inputs, params=None):
    """A reward of env outputs only, so these tests do not depend on reward code."""
    r = -inputs.dist_obj_hand
    return r, {"reward/dist": r}


def _one(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


@pytest.fixture(scope="module")
def randomized():
    config = EnvConfig(episode_length=HORIZON, obs_noise_std=NOISE, **RANGES)
    benv = BatchedAutoReset(MicoGraspEnv(config, simple_reward), NUM_ENVS)
    reset, step = jax.jit(benv.reset), jax.jit(benv.step)
    s0 = reset(jax.random.PRNGKey(7))
    return benv, reset, step, s0


# --------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "field, value",
    [
        ("friction_scale_range", (1.2, 0.8)),
        ("friction_scale_range", (0.0, 1.0)),
        ("mass_scale_range", (1.0, 20.0)),
        ("mass_scale_range", (1.0,)),
        ("actuator_gain_scale_range", (float("nan"), 1.0)),
        ("joint_damping_scale_range", 1.0),
        ("fixed_friction_scale", 0.0),
        ("fixed_mass_scale", float("inf")),
        ("obs_noise_std", -0.01),
        ("obs_noise_std", float("nan")),
    ],
)
def test_bad_randomisation_config_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"EnvConfig.{field}"):
        EnvConfig(**{field: value})


def test_scales_physics_only_when_a_range_or_fixed_value_is_set():
    assert not EnvConfig().scales_physics
    assert EnvConfig(joint_damping_scale_range=(0.9, 1.1)).scales_physics
    assert EnvConfig(fixed_mass_scale=1.0).scales_physics  # fixed, even at 1: the program scales


def _config_only_env(**config) -> MicoGraspEnv:
    """A MICO env without its model: enough for the samplers, which read only the config."""
    env = MicoGraspEnv.__new__(MicoGraspEnv)
    env.config = EnvConfig(**config)
    return env


def test_fixed_values_override_the_ranges():
    env = _config_only_env(fixed_friction_scale=0.5, fixed_mass_scale=2.0, **RANGES)
    keys = jax.random.split(jax.random.PRNGKey(0), 200)
    drawn = jax.vmap(env.sample_physics)(keys)
    np.testing.assert_array_equal(np.asarray(drawn["friction"]), 0.5)
    np.testing.assert_array_equal(np.asarray(drawn["mass"]), 2.0)
    for name in ("gain", "damping"):  # no fixed value: still drawn from their ranges
        lo, hi = RANGES[SCALE_OF_RANGE[name]]
        values = np.asarray(drawn[name])
        assert values.min() >= lo and values.max() <= hi and values.std() > 0.05 * (hi - lo)


def test_physics_conditions_take_turns_by_episode_number():
    """Numbered episodes take the (friction, mass) pairs in turn; unnumbered ones draw each pair
    (the other scales still from their ranges)."""
    table = ((1.0, 1.0), (0.5, 1.0), (1.0, 2.0))
    env = _config_only_env(
        physics_conditions=table, actuator_gain_scale_range=(0.8, 1.2), fixed_cube_side=0.065
    )
    keys = jax.random.split(jax.random.PRNGKey(0), 300)
    numbered = jax.vmap(env.sample_physics, in_axes=(0, None, 0))(keys, None, jnp.arange(300))
    pairs = np.stack([np.asarray(numbered["friction"]), np.asarray(numbered["mass"])], 1)
    np.testing.assert_array_equal(pairs, np.asarray(table, np.float32)[np.arange(300) % 3])
    assert np.asarray(numbered["gain"]).std() > 0.05
    drawn = jax.vmap(env.sample_physics)(keys)
    seen = {(float(f), float(m)) for f, m in zip(drawn["friction"], drawn["mass"])}
    assert seen == set(table)
    assert EnvConfig(physics_conditions=((1.0, 1.0),)).scales_physics


@pytest.mark.parametrize(
    "fields, match",
    [
        ({"physics_conditions": ()}, "non-empty"),
        ({"physics_conditions": ((0.5,),)}, "pairs"),
        ({"physics_conditions": ((0.0, 1.0),)}, "pairs"),
        ({"physics_conditions": ((1.0, 1.0),), "fixed_friction_scale": 0.5}, "fixed_friction"),
        ({"physics_conditions": ((1.0, 1.0),), "mass_scale_range": (0.8, 1.2)}, "mass_scale"),
        ({"physics_conditions": ((1.0, 1.0),), "cube_side_choices": (0.06,)}, "cube_side_ch"),
    ],
)
def test_bad_physics_conditions_raise(fields, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig(**fields)


def test_reset_to_refuses_scales_the_config_does_not_apply():
    with pytest.raises(ValueError, match="scales none"):
        _config_only_env()._episode_physics({"friction": 0.5})
    with pytest.raises(ValueError, match="unknown scales"):
        _config_only_env(**RANGES)._episode_physics({"frictoin": 0.5})


# --------------------------------------------------------------------------- curriculum
def test_curriculum_level_shrinks_each_range_towards_nominal():
    env = _config_only_env(**RANGES)
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    full = jax.vmap(env.sample_physics)(keys)
    for level in (0.0, 0.25, 1.0):
        drawn = jax.vmap(lambda k, lv=level: env.sample_physics(k, jnp.float32(lv)))(keys)
        for name, values in drawn.items():
            want = 1.0 + level * (np.asarray(full[name], np.float64) - 1.0)
            np.testing.assert_allclose(np.asarray(values), want, rtol=1e-6, err_msg=name)
    fixed = _config_only_env(fixed_friction_scale=0.5, **RANGES)  # a fixed value stays fixed
    np.testing.assert_array_equal(np.asarray(fixed.sample_physics(keys[0], 0.0)["friction"]), 0.5)


@pytest.mark.parametrize(
    "value, match",
    [
        (-1, "an int >= 0"),
        (2.5, "an int >= 0"),
        (True, "an int >= 0"),
        (5, "nothing is randomised"),
    ],
)
def test_bad_curriculum_config_raises(value, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig(physics_curriculum_successes=value)


def test_next_episode_raises_the_level_after_a_success_only():
    """The level after an episode: +1/N on success, capped at 1; the physics follow it."""
    env = _config_only_env(physics_curriculum_successes=4, **RANGES)
    seen = []
    env._reset = lambda rng, episode, params, level: seen.append(float(level))
    for level, success in ((0.0, 1.0), (0.5, 0.0), (0.9, 1.0), (1.0, 1.0)):
        last = types.SimpleNamespace(
            info={"curriculum_level": jnp.float32(level)}, metrics={"success": jnp.float32(success)}
        )
        env.next_episode(jax.random.PRNGKey(0), {}, last)
    np.testing.assert_allclose(seen, [0.25, 0.5, 1.0, 1.0])
    plain = _config_only_env(**RANGES)  # off: a plain reset, whatever the last episode did
    plain.reset = lambda rng, params: "reset"
    assert plain.next_episode(jax.random.PRNGKey(0), {}, None) == "reset"


def test_auto_reset_hands_the_finished_episode_to_next_episode():
    """BatchedAutoReset starts a finished env's next episode from the state it finished in."""

    class Counting(Env):
        episode_length = observation_size = action_size = 1

        def reset(self, rng, params=None):
            info = {"rng": rng, "params": {}, "episodes": jnp.zeros(())}
            return State(None, jnp.zeros(1), jnp.zeros(()), jnp.zeros(()), {}, info)

        def next_episode(self, rng, params, last):
            fresh = self.reset(rng, params)
            return fresh.replace(info={**fresh.info, "episodes": last.info["episodes"] + 1})

        def step(self, state, action):
            return state.replace(done=jnp.ones(()))  # every step ends an episode

    benv = BatchedAutoReset(Counting(), 3)
    state = benv.reset(jax.random.PRNGKey(0))
    for _ in range(4):
        state = benv.step(state, jnp.zeros((3, 1)))
    np.testing.assert_array_equal(np.asarray(state.info["episodes"]), 4.0)


def test_curriculum_starts_at_the_scene_without_noise(default_reset):
    """A fresh env of the curriculum runs the scene's physics and sees the noise-free
    observation: its first state equals the default env's on the same keys."""
    _, d0 = default_reset
    config = EnvConfig(
        episode_length=HORIZON, obs_noise_std=NOISE, physics_curriculum_successes=3, **RANGES
    )
    s0 = jax.jit(BatchedAutoReset(MicoGraspEnv(config, simple_reward), NUM_ENVS).reset)(
        jax.random.PRNGKey(7)
    )
    np.testing.assert_array_equal(np.asarray(s0.info["curriculum_level"]), 0.0)
    for name, value in s0.info["physics"].items():
        np.testing.assert_array_equal(np.asarray(value), 1.0, err_msg=name)
    np.testing.assert_array_equal(np.asarray(s0.obs), np.asarray(d0.obs))


# --------------------------------------------------------------------------- per episode
def test_scales_are_drawn_per_episode_and_redrawn_on_auto_reset(randomized):
    benv, _, step, s0 = randomized
    first = {k: np.asarray(v) for k, v in s0.info["physics"].items()}
    for name, values in first.items():
        lo, hi = RANGES[SCALE_OF_RANGE[name]]
        assert values.shape == (NUM_ENVS,)
        assert np.all((values >= lo) & (values <= hi)), (name, values)
        assert np.unique(values).size == NUM_ENVS, (name, values)  # one draw per episode
    # Independent streams: the four scales of an episode are not one draw.
    assert not np.allclose(first["gain"], first["damping"])
    # Every episode at its last step: one step truncates all, the auto-reset draws afresh.
    info = dict(s0.info)
    info["step"] = jnp.full((NUM_ENVS,), HORIZON - 1, jnp.int32)
    s1 = step(s0.replace(info=info), jnp.zeros((NUM_ENVS, 9)))
    assert np.all(np.asarray(s1.done) == 1.0)
    for name, values in s1.info["physics"].items():
        lo, hi = RANGES[SCALE_OF_RANGE[name]]
        values = np.asarray(values)
        assert np.all((values >= lo) & (values <= hi)), (name, values)
        assert not np.any(np.isclose(values, first[name])), (name, values, first[name])


# Auto-reset and NaN handling on this compiled step (one MJX step program for both files).
def test_reset_resamples_every_episode(randomized):
    benv, reset, step, _ = randomized
    s0 = reset(jax.random.PRNGKey(1))
    sides = np.asarray(s0.info["cube_half"])
    assert np.unique(np.round(sides, 6)).size == sides.size
    assert np.all((sides > 0.065 / 2 * 0.949) & (sides < 0.065 / 2 * 1.051))
    zeros = jnp.zeros((NUM_ENVS, 9))
    s = step(s0, zeros)
    # Two steps before the horizon: the second ends every episode by truncation.
    s = step(
        s.replace(info={**s.info, "step": jnp.full((NUM_ENVS,), HORIZON - 2, jnp.int32)}), zeros
    )
    s = step(s, zeros)
    assert np.all(np.asarray(s.done) == 1.0)
    assert np.all(np.asarray(s.info["truncated"]) == 1.0)
    assert np.all(np.asarray(s.info["step"]) == 0)  # fresh episodes
    new_sides = np.asarray(s.info["cube_half"])
    assert not np.allclose(new_sides, sides)  # re-sampled, not a cached first state
    new_pos = np.asarray(s.data.qpos[:, 9:12])
    assert not np.allclose(new_pos, np.asarray(s0.data.qpos[:, 9:12]))
    # The final observation of the finished episode is kept for bootstrapping.
    assert not np.allclose(np.asarray(s.info["final_obs"]), np.asarray(s.obs))


def test_nan_in_one_env_is_counted_and_reset(randomized):
    benv, reset, step, _ = randomized
    s = reset(jax.random.PRNGKey(2))
    bad = s.replace(data=s.data.replace(qvel=s.data.qvel.at[2, 0].set(jnp.nan)))
    out = step(bad, jnp.zeros((NUM_ENVS, 9)))
    ref = step(s, jnp.zeros((NUM_ENVS, 9)))
    invalid = np.asarray(out.info["invalid"])
    assert invalid.tolist() == [0, 0, 1, 0, 0, 0]
    assert np.asarray(out.metrics["nan_resets"]).sum() == 1
    assert np.asarray(out.done)[2] == 1.0
    # The episode's cube size survives the placeholders (evaluation sorts episodes by it).
    np.testing.assert_allclose(
        np.asarray(out.metrics["cube_side"]), 2 * np.asarray(s.info["cube_half"]), rtol=1e-6
    )
    for leaf in jax.tree_util.tree_leaves(
        (out.obs, out.reward, out.metrics, out.data.qpos, out.data.qvel)
    ):
        assert np.all(np.isfinite(np.asarray(leaf)))
    keep = [0, 1, 3, 4, 5]
    np.testing.assert_allclose(
        np.asarray(out.obs)[keep], np.asarray(ref.obs)[keep], rtol=1e-5, atol=1e-6
    )


def test_model_fields_follow_the_scales(randomized):
    """model_for's fields against the scene's C model (float64), and the friction MJX actually
    gave the hand-cube contacts it stepped."""
    benv, _, step, s0 = randomized
    env = benv.env
    m = env.mj_model
    pairs = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_PAIR, n) for n in HAND_OBJECT_PAIRS]
    others = np.setdiff1d(np.arange(m.npair), pairs)
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
    servo_dofs = [m.jnt_dofadr[m.actuator_trnid[i, 0]] for i in range(m.nu)]
    for i in range(NUM_ENVS):
        info = _one(s0.info, i)
        f, k, d, ms = (float(info["physics"][n]) for n in ("friction", "gain", "damping", "mass"))
        mx = env.model_for(info)
        pf = np.asarray(mx.pair_friction, np.float64)
        np.testing.assert_allclose(pf[pairs, :2], m.pair_friction[pairs, :2] * f, rtol=1e-6)
        np.testing.assert_allclose(pf[pairs, 2:], m.pair_friction[pairs, 2:], rtol=1e-6)
        np.testing.assert_allclose(pf[others], m.pair_friction[others], rtol=1e-6)  # the table's
        np.testing.assert_allclose(
            np.asarray(mx.actuator_gainprm)[:, 0], m.actuator_gainprm[:, 0] * k, rtol=1e-6
        )
        bias = np.asarray(mx.actuator_biasprm)
        np.testing.assert_allclose(bias[:, 1], m.actuator_biasprm[:, 1] * k, rtol=1e-6)
        np.testing.assert_allclose(bias[:, 2], m.actuator_biasprm[:, 2], rtol=1e-6)  # kv kept
        damping = m.dof_damping.copy()
        damping[servo_dofs] *= d
        np.testing.assert_allclose(np.asarray(mx.dof_damping), damping, rtol=1e-6)
        # Cube density: mass x scale at this size; inertia of that solid cube; invweight0 as
        # MuJoCo's mj_setConst derives it for the same cube.
        half = float(info["cube_half"])
        mass = 0.1 * (2 * half / 0.065) ** 3 * ms
        np.testing.assert_allclose(float(mx.body_mass[b]), mass, rtol=1e-5)
        np.testing.assert_allclose(
            np.asarray(mx.body_inertia[b]), [mass * (2 * half) ** 2 / 6] * 3, rtol=1e-5
        )
        ref = copy.deepcopy(m)
        ref.geom_size[g], ref.body_mass[b] = half, mass
        ref.body_inertia[b] = mass * (2 * half) ** 2 / 6
        mujoco.mj_setConst(ref, mujoco.MjData(ref))
        np.testing.assert_allclose(
            np.asarray(mx.body_invweight0[b]), ref.body_invweight0[b], rtol=1e-4
        )
    # Whatever steps the physics copies EPISODE_MODEL_FIELDS: every field model_for changes.
    arrays = [
        fl.name for fl in dataclasses.fields(mx) if isinstance(getattr(mx, fl.name), jax.Array)
    ]
    changed = {n for n in arrays if not np.array_equal(getattr(mx, n), getattr(env.mjx_model, n))}
    assert {"pair_friction", "actuator_gainprm", "actuator_biasprm", "dof_damping"} <= changed
    assert changed <= set(EPISODE_MODEL_FIELDS), changed - set(EPISODE_MODEL_FIELDS)
    # The contacts MJX stepped carry the episode's friction (pair contacts: pair_friction).
    s1 = step(s0, jnp.zeros((NUM_ENVS, 9)))
    assert np.all(np.asarray(s1.done) == 0.0)
    friction = np.asarray(s1.data._impl.contact.friction)[:, env.contacts.hand_object, :2]
    scale = np.asarray(s0.info["physics"]["friction"])
    np.testing.assert_allclose(
        friction, 1.5 * scale[:, None, None] * np.ones_like(friction), rtol=1e-6
    )


# --------------------------------------------------------------------------- noise, defaults
@pytest.fixture(scope="module")
def default_reset():
    env = MicoGraspEnv(EnvConfig(episode_length=HORIZON), simple_reward)
    return env, jax.jit(BatchedAutoReset(env, NUM_ENVS).reset)(jax.random.PRNGKey(7))


def test_defaults_keep_the_draws_and_the_scene(randomized, default_reset):
    """On the same keys the randomised env draws the same episodes (its extra streams leave the
    pose draws alone) and starts from the same state; its observation differs by noise of the
    asked std and zero mean. The default env steps the scene's own model fields."""
    benv, _, _, s0 = randomized
    default_env, d0 = default_reset
    for key in ("cube_half", "target_pos", "target_yaw"):
        np.testing.assert_array_equal(
            np.asarray(s0.info[key]), np.asarray(d0.info[key]), err_msg=key
        )
    np.testing.assert_array_equal(np.asarray(s0.data.qpos), np.asarray(d0.data.qpos))
    np.testing.assert_array_equal(np.asarray(s0.data.site_xpos), np.asarray(d0.data.site_xpos))
    noise = (np.asarray(s0.obs) - np.asarray(d0.obs)).ravel()
    assert abs(noise.std() / NOISE - 1) < 0.2, noise.std()
    assert abs(noise.mean()) < 4 * NOISE / np.sqrt(noise.size), noise.mean()
    for value in d0.info["physics"].values():
        np.testing.assert_array_equal(np.asarray(value), 1.0)
    env = benv.env
    # Even scales other than 1 in info leave a default env's model as the scene's.
    info = dict(_one(s0.info, 0))
    mx = default_env.model_for(info)
    for name in ("pair_friction", "actuator_gainprm", "actuator_biasprm", "dof_damping"):
        np.testing.assert_array_equal(
            np.asarray(getattr(mx, name)), np.asarray(getattr(env.mjx_model, name)), err_msg=name
        )
    size_only = default_env.model_for({"cube_half": info["cube_half"]})
    np.testing.assert_array_equal(np.asarray(mx.body_mass), np.asarray(size_only.body_mass))


def test_obs_noise_does_not_touch_physics_reward_or_metrics(randomized):
    """The same step from the same state with another episode key: only the observation moves."""
    _, _, step, s0 = randomized
    other = dict(s0.info)
    other["rng"] = jax.random.split(jax.random.PRNGKey(99), NUM_ENVS)
    action = jnp.full((NUM_ENVS, 9), 0.3, jnp.float32)  # not weakly typed: no second compile
    a, b = step(s0, action), step(s0.replace(info=other), action)
    assert np.all(np.asarray(a.done) == 0.0)
    np.testing.assert_array_equal(np.asarray(a.data.qpos), np.asarray(b.data.qpos))
    np.testing.assert_array_equal(np.asarray(a.reward), np.asarray(b.reward))
    for key in a.metrics:
        np.testing.assert_array_equal(
            np.asarray(a.metrics[key]), np.asarray(b.metrics[key]), err_msg=key
        )
    diff = (np.asarray(a.obs) - np.asarray(b.obs)).ravel()
    assert abs(diff.std() / (np.sqrt(2) * NOISE) - 1) < 0.2, diff.std()


# --------------------------------------------------------------------------- physics
@pytest.mark.slow  # a scripted grasp of its own (one more compile)
@pytest.mark.timeout(1800)  # past the suite's per-test limit
def test_low_friction_grasp_holds_worse(randomized):
    """The scripted grasp of tests/test_env.py (close 1.25 s, lift 2 s, hold 1 s) holds the cube up
    at the scene's hand-cube friction and at 0.3 x that friction, where the cube slips further
    down the fingers. (With the 4-iteration solver it fell at 0.3 x: the unconverged contact
    forces, not the friction; docs/research_log.md, 2026-12-23.)"""
    benv, _, step, _ = randomized
    env = benv.env
    m = env.mj_model
    half, xy = 0.0325, np.array([0.02, -0.41])
    q_grasp = solve_hand_down(m, np.array([*xy, half + 0.003]), np.array(READY_ARM_POSE))
    q_lift = solve_hand_down(m, np.array([*xy, half + 0.09]), q_grasp)
    scales = jnp.array([0.3, 1.0] * (NUM_ENVS // 2))
    start = jax.jit(
        jax.vmap(
            lambda f: env.reset_to(
                jax.random.PRNGKey(0),
                half,
                np.array([*xy, half]),
                0.3,
                q_grasp,
                np.full(3, 0.2),
                np.array([*xy, half + 0.05]),
                0.0,
                physics={"friction": f},
            )
        )
    )
    s = start(scales)

    def toward(q_goal):
        q = np.asarray(s.data.qpos[:, :6])
        arm = np.clip((q_goal - q) / np.asarray(env._max_delta[:6]), -1, 1)
        return jnp.asarray(np.concatenate([arm, np.ones((NUM_ENVS, 3))], 1), jnp.float32)

    for t in range(85):
        s = step(s, toward(q_grasp if t < 25 else q_lift))
    assert np.all(np.asarray(s.done) == 0.0)
    height, held = np.asarray(s.metrics["object_height"]), np.asarray(s.metrics["held"])
    low, nominal = np.asarray(scales) == 0.3, np.asarray(scales) == 1.0
    assert np.all(height[nominal] > 0.05) and np.all(held[nominal] == 1.0), height
    assert np.all(height[low] > 0.05) and np.all(held[low] == 1.0), (
        height
    )  # 130 N of squeeze holds it
    # The friction reaches the contacts: the cube ends lower (2.2 mm measured).
    assert height[low].max() < height[nominal].min() - 0.001, height
