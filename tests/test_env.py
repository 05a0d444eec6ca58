"""MICO model and MJX envs: kinematics, a scripted grasp, MJX vs CPU MuJoCo, resets, errors.

Compiled functions are shared through module-scoped fixtures: one jit of the single-env step
(~30 s to compile on 2 CPU cores). The batched auto-reset step and its NaN handling are tested
in test_env_randomization, on the one batched step program it compiles.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from pghrl_jax.envs.config import READY_ARM_POSE, EnvConfig
from pghrl_jax.envs.contacts import ContactLayout
from pghrl_jax.envs.kinematics import solve_hand_down
from pghrl_jax.envs.mico import MicoGraspEnv
from pghrl_jax.envs.registry import make_env
from pghrl_jax.envs.scene import load_mj_model
from pghrl_jax.envs.wrappers import BatchedAutoReset


def simple_reward(inputs, params=None):
    """A reward that depends only on env outputs, so env tests do not depend on reward code."""
    r = -inputs.dist_obj_hand
    # A potential (for shaping variants) the env must hand back as the next step's prev_potential.
    return r, {
        "reward/dist": r,
        "potential": 10.0 * r,
        "seen_prev_potential": inputs.prev_potential,
    }


# --------------------------------------------------------------------------- kinematics
def dh_forward_kinematics(q):
    """Kinova's DH table for the MICO 6-DOF (mico_m1n6s300.md), written independently."""
    aa = np.pi / 6
    k = np.sin(aa) / np.sin(2 * aa)
    d1, d2, d3, d4, d5, d6, e2 = 0.2755, 0.29, 0.1233, 0.0741, 0.0741, 0.160, 0.0070
    a = [0, d2, 0, 0, 0, 0]
    d = [d1, 0, -e2, -(d3 + k * d4), -(k * d4 + k * d5), -(k * d5 + d6)]
    alpha = [np.pi / 2, np.pi, np.pi / 2, 2 * aa, 2 * aa, np.pi]
    sign = [-1, 1, 1, 1, 1, 1]
    offset = [0, -np.pi / 2, np.pi / 2, 0, -np.pi, np.pi / 2]
    t = np.eye(4)
    for i in range(6):
        th = sign[i] * q[i] + offset[i]
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(alpha[i]), np.sin(alpha[i])
        t = t @ np.array(
            [
                [ct, -st * ca, st * sa, a[i] * ct],
                [st, ct * ca, -ct * sa, a[i] * st],
                [0, sa, ca, d[i]],
                [0, 0, 0, 1],
            ]
        )
    return t


def test_model_loads_with_expected_names():
    m = load_mj_model()
    for j in [f"joint_{i}" for i in range(1, 7)] + [f"finger_joint_{i}" for i in range(1, 4)]:
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) >= 0, j
    for s in ("base", "end_effector", "grasp_point"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) >= 0, s
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object") >= 0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object") >= 0
    mx = mjx.put_model(m, impl="jax")
    d = mjx.make_data(mx)
    assert d._impl.contact.dist.shape == (38,)  # the declared pairs, nothing else
    assert abs(m.body_subtreemass[1] - 4.58) < 0.1  # arm + hand, as in the fact sheet


def test_end_effector_matches_kinova_dh():
    m = load_mj_model()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    lo = np.array([-6.28, 0.88, 0.62, -6.28, -6.28, -6.28])
    hi = np.array([6.28, 5.40, 5.66, 6.28, 6.28, 6.28])
    for _ in range(50):
        q = rng.uniform(lo, hi)
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        ref = dh_forward_kinematics(q)
        site = d.site("end_effector")
        assert np.linalg.norm(site.xpos - ref[:3, 3]) < 2e-3
        rel = site.xmat.reshape(3, 3).T @ ref[:3, :3]
        assert np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1)) < np.deg2rad(1.0)


def test_scene_fingerprint_sees_the_model_not_the_comments(tmp_path):
    import shutil

    from pghrl_jax.envs.scene import MJCF_DIR, SCENE_FILE, scene_fingerprint

    here = scene_fingerprint()
    for f in MJCF_DIR.glob("*.xml"):
        shutil.copy(f, tmp_path / f.name)
    copy = tmp_path / SCENE_FILE
    arm = tmp_path / "mico_m1n6s300.xml"
    text = arm.read_text()
    arm.write_text(text.replace("<worldbody>", "<worldbody>\n  <!-- a new comment -->\n", 1))
    assert scene_fingerprint(copy) == here  # comments and layout do not count
    arm.write_text(
        text.replace('name="grasp_point" pos="0 0 -0.178"', 'name="grasp_point" pos="0 0 -0.148"')
    )
    assert scene_fingerprint(copy) != here  # a moved site does


def test_open_hand_fits_the_cube_at_the_grasp_point():
    """H_xyz is reachable without pressing: with the grasp point at the centre of a training-size
    cube on the table and the fingers open (0.2 rad), no hand link touches the cube at any yaw,
    while 1 cm lower (the hand pushing down) some yaw does touch it."""
    m = load_mj_model()
    d = mujoco.MjData(m)
    obj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
    hand_bodies = {
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b)
        for b in (
            "hand",
            "finger_1",
            "finger_2",
            "finger_3",
            "finger_tip_1",
            "finger_tip_2",
            "finger_tip_3",
        )
    }
    adr = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")]
    centre = np.array([0.02, -0.41, 0.0325])  # training-size cube resting on the table

    def touching(dz, yaw, q):
        q = solve_hand_down(m, centre + [0.0, 0.0, dz], q, hand_yaw=yaw)
        mujoco.mj_resetData(m, d)
        d.qpos[:6], d.qpos[6:9] = q, 0.2
        d.qpos[adr : adr + 7] = [*centre, 1, 0, 0, 0]
        mujoco.mj_forward(m, d)
        hits = [
            c
            for c in d.contact[: d.ncon]
            if c.dist < 0
            and obj in (c.geom1, c.geom2)
            and ({int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])} & hand_bodies)
        ]
        return bool(hits), q

    q, pressed = np.array(READY_ARM_POSE), []
    for yaw in np.arange(0.0, np.pi / 2, 0.1):  # the cube repeats every 90 deg
        hit, q = touching(0.0, yaw, q)
        assert not hit, f"open fingers touch the cube with H at its centre, yaw {yaw:.1f}"
        pressed.append(touching(-0.01, yaw, q)[0])
    assert any(pressed)


def test_pressing_the_cube_down_squeezes_little():
    """What nu_squeeze (pghrl_squeeze) relies on, in CPU MuJoCo: the open hand pushed down onto a
    cube on the table presses it one way (squeeze at least 0.1 below RewardConfig.squeeze_min, 0.7:
    0.32-0.56 over these yaws with the sphere fingers); the held cube's squeeze is checked against
    MJX in test_mjx_contacts_agree_with_cpu_mujoco."""
    from pghrl_jax.grasp_quality import squeeze_ratio
    from pghrl_jax.rewards import RewardConfig

    m = load_mj_model()
    d = mujoco.MjData(m)
    obj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
    adr = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")]
    centre = np.array([0.02, -0.41, 0.0325])
    for yaw in (0.0, 0.4, 0.8, 1.2):
        q0 = solve_hand_down(m, centre + [0.0, 0.0, 0.01], np.array(READY_ARM_POSE), hand_yaw=yaw)
        q1 = solve_hand_down(m, centre + [0.0, 0.0, -0.04], q0, hand_yaw=yaw)  # 4 cm too low
        mujoco.mj_resetData(m, d)
        d.qpos[:6], d.qpos[6:9], d.qpos[adr : adr + 7] = q0, 0.2, [*centre, 1, 0, 0, 0]
        d.ctrl[:6], d.ctrl[6:9] = q0, 0.2
        for t in range(100):  # 1 s: the servo targets slide down over 0.5 s, then hold
            d.ctrl[:6] = q0 + min(1.0, t / 50) * (q1 - q0)
            mujoco.mj_step(m, d)
        frames, forces = [], []
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist < 1e-3 and obj in (c.geom1, c.geom2) and c.geom1 != c.geom2:
                other = c.geom2 if c.geom1 == obj else c.geom1
                if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, other) == "table":
                    continue
                f = np.zeros(6)
                mujoco.mj_contactForce(m, d, i, f)
                frame = c.frame.reshape(3, 3)
                frames.append(frame if c.geom2 == obj else -frame)  # normal into the object
                forces.append(f[:3])
        assert len(frames) >= 3, yaw  # the hand does touch the cube: Q_vew > 0 is possible
        squeeze = float(
            squeeze_ratio(
                jnp.asarray(np.array(frames), jnp.float32),
                jnp.asarray(np.array(forces), jnp.float32),
                jnp.ones(len(frames), bool),
            )
        )
        assert squeeze < RewardConfig().squeeze_min - 0.1, (yaw, squeeze)


def test_scripted_expert_ik_reaches_the_pose_the_short_way(monkeypatch):
    """The scripted expert's IK (pghrl_jax/envs/scripted.py): the grasp point on target (1 mm), the hand down at the
    asked yaw, and every joint within half a turn of its seed (a wrapped solution would swing the
    arm through a full turn)."""
    from pghrl_jax.envs.kinematics import grasp_point_pose
    from pghrl_jax.envs.scripted import _hand_yaw, _ik, _wrap

    m = load_mj_model()
    rng = np.random.default_rng(7)
    seed = np.array(READY_ARM_POSE)
    for _ in range(6):
        target = np.array(
            [rng.uniform(-0.08, 0.08), rng.uniform(-0.48, -0.32), rng.uniform(0.04, 0.2)]
        )
        yaw = _hand_yaw(m, seed) + rng.uniform(-np.pi, np.pi)
        q = _ik(m, target, seed, yaw)
        p, rot = grasp_point_pose(m, q)
        assert np.linalg.norm(p - target) < 1e-3
        assert (
            abs(_wrap(_hand_yaw(m, q) - yaw)) < 1e-2 and rot[2, 2] > 0.999
        )  # hand axis vertical: fingers down
        assert np.all(np.abs(q - seed) <= np.pi + 1e-9), q - seed
        seed = q
    # A solver answer a whole turn away on a joint (the same pose) is brought back near the seed.
    import pghrl_jax.envs.scripted as scripted

    def turned(*args, **kwargs):
        q = solve_hand_down(*args, **kwargs)
        q[5] -= 2 * np.pi
        return q

    monkeypatch.setattr(scripted, "solve_hand_down", turned)
    q = _ik(m, target, seed, yaw)
    assert np.all(np.abs(q - seed) <= np.pi + 1e-9), q - seed
    np.testing.assert_allclose(grasp_point_pose(m, q)[0], target, atol=1e-3)


def test_scripted_expert_lifts_the_cube_by_the_lift_tasks_height():
    """The expert's waypoints (pghrl_jax/envs/scripted.py): the grasp point GRASP_HEIGHT from the cube's centre; on
    lift raised by the task's lift_height from there (the cube rises with it), elsewhere to LIFT_HEIGHT above the
    centre."""
    from types import SimpleNamespace

    from pghrl_jax.envs.kinematics import grasp_point_pose
    from pghrl_jax.envs.scripted import GRASP_HEIGHT, LIFT_HEIGHT, ScriptedExpert

    m = load_mj_model()
    env = SimpleNamespace(
        mj_model=m, _max_delta=np.ones(9), config=SimpleNamespace(lift_height=0.05)
    )
    cube = np.array([0.03, -0.42, 0.0325])
    for task, lift_z in (
        ("lift", cube[2] + GRASP_HEIGHT + 0.05),
        ("relocate", cube[2] + LIFT_HEIGHT),
    ):
        expert = ScriptedExpert(
            env, task, np.array(READY_ARM_POSE), cube, cube + [0.12, 0.0, 0.08], 0.0, 0.3
        )
        assert abs(grasp_point_pose(m, expert.q_grasp)[0][2] - (cube[2] + GRASP_HEIGHT)) < 1e-3, (
            task
        )
        assert abs(grasp_point_pose(m, expert.q_lift)[0][2] - lift_z) < 1e-3, task


# --------------------------------------------------------------------------- scripted grasp
@pytest.fixture(scope="module")
def long_env():
    env = MicoGraspEnv(EnvConfig(episode_length=400), simple_reward)
    return env, jax.jit(env.reset_to), jax.jit(env.step)


def _toward(env, state, q_goal, finger):
    q = np.asarray(state.data.qpos[:6])
    a = np.clip((q_goal - q) / np.asarray(env._max_delta[:6]), -1, 1)
    return jnp.asarray(np.concatenate([a, [finger] * 3]), jnp.float32)


@pytest.fixture(scope="module")
def scripted_grasp(long_env):
    """Hand lowered around a cube (the grasp point at the scripted expert's height, 15 mm below
    the cube's centre), fingers closed, cube lifted 0.08 m, then held 2 s."""
    from pghrl_jax.envs.scripted import GRASP_HEIGHT

    env, reset_to, step = long_env
    m = env.mj_model
    half, xy = 0.0325, np.array([0.02, -0.41])
    q_grasp = solve_hand_down(m, np.array([*xy, half + GRASP_HEIGHT]), np.array(READY_ARM_POSE))
    q_lift = solve_hand_down(m, np.array([*xy, half + 0.09]), q_grasp)
    s = reset_to(
        jax.random.PRNGKey(0),
        half,
        np.array([*xy, half]),
        0.3,
        q_grasp,
        np.full(3, 0.2),
        np.array([*xy, half + 0.05]),
        0.0,
    )
    trace = {"closed": None, "ctrl": []}
    for _ in range(25):
        a = _toward(env, s, q_grasp, 1.0)
        trace["ctrl"].append(a)
        s = step(s, a)
    trace["closed"] = s
    for _ in range(40):
        s = step(s, _toward(env, s, q_lift, 1.0))
    trace["lifted"] = s
    for _ in range(40):  # 2 s at 0.05 s per step
        s = step(s, _toward(env, s, q_lift, 1.0))
    trace["held"] = s
    return trace


def test_scripted_grasp_lifts_and_holds_cube(scripted_grasp):
    closed, lifted, held = (
        scripted_grasp["closed"],
        scripted_grasp["lifted"],
        scripted_grasp["held"],
    )
    assert float(closed.metrics["n_contacts"]) >= 3
    assert float(closed.metrics["graspable"]) == 1.0
    h_lift = float(lifted.metrics["object_height"])
    assert h_lift > 0.05, h_lift
    # The held cube's centre stays within d_grasp (0.05 m) of H, so lambda holds while lifting
    # (the three-finger hand holds it off-axis: 1.5-4.5 cm from H).
    assert float(held.metrics["dist_obj_hand"]) < 0.05, float(held.metrics["dist_obj_hand"])
    h_held = float(held.metrics["object_height"])
    assert float(held.metrics["held"]) == 1.0
    assert h_lift - h_held < 0.01, (h_lift, h_held)  # slips less than 1 cm in 2 s
    assert float(held.metrics["success"]) == 1.0  # bottom 0.05 +- 0.05 m, off the table
    assert float(held.metrics["success_strict"]) in (0.0, 1.0)
    assert float(held.info["invalid"]) == 0.0


def test_env_hands_the_reward_potential_back(long_env):
    env, reset_to, step = long_env
    s0 = reset_to(
        jax.random.PRNGKey(1),
        0.0325,
        np.array([0.0, -0.4, 0.0325]),
        0.0,
        np.array(READY_ARM_POSE),
        np.full(3, 0.2),
        np.array([0.0, -0.4, 0.0825]),
        0.0,
    )
    # the start state's own potential, not 0: no one-off shaping bonus at the first step
    dist0 = float(jnp.linalg.norm(s0.data.xpos[env._obj_body] - s0.data.site_xpos[env._grasp_site]))
    assert float(s0.info["reward_potential"]) == pytest.approx(-10.0 * dist0, rel=1e-5)
    s1 = step(s0, jnp.zeros(9))
    s2 = step(s1, jnp.full(9, 0.5, jnp.float32))  # not weakly typed: no second compile
    assert float(s1.metrics["seen_prev_potential"]) == pytest.approx(
        float(s0.info["reward_potential"])
    )
    assert float(s2.metrics["seen_prev_potential"]) == pytest.approx(float(s1.metrics["potential"]))
    assert float(s2.info["reward_potential"]) == pytest.approx(float(s2.metrics["potential"]))


def test_object_side_gives_the_world_force_on_the_object(long_env):
    """Whichever geom MuJoCo lists first, frame.T @ force is the force on the object and the
    normal points into it (MuJoCo: normal from geom1 to geom2, force on geom2)."""
    from scipy.spatial.transform import Rotation

    from pghrl_jax.envs.contacts import object_side

    rng = np.random.default_rng(5)
    frames = Rotation.random(8, random_state=1).as_matrix()  # rows: normal, t1, t2
    forces = np.concatenate([rng.uniform(0, 5, (8, 1)), rng.normal(0, 2, (8, 2))], -1)
    sign = np.array([1, -1] * 4, np.float64)  # -1: the object is geom1
    fr, fo = map(
        np.asarray, object_side(jnp.asarray(frames), jnp.asarray(forces), jnp.asarray(sign))
    )
    on_object = sign[:, None] * np.einsum(
        "kji,kj->ki", frames, forces
    )  # -force on geom1 where it is geom1
    np.testing.assert_allclose(np.einsum("kji,kj->ki", fr, fo), on_object, atol=1e-6)
    np.testing.assert_allclose(fr[:, 0], sign[:, None] * frames[:, 0])  # normal into the object
    np.testing.assert_allclose(np.linalg.det(fr), 1.0, atol=1e-6)  # still right-handed
    np.testing.assert_allclose(fo[:, 0], forces[:, 0])  # normal force stays positive
    env = long_env[0]
    assert set(np.asarray(env.contacts.hand_object_sign).tolist()) <= {1, -1}


def test_mjx_contacts_agree_with_cpu_mujoco(long_env, scripted_grasp):
    env, _, _ = long_env
    s = scripted_grasp["held"]  # after the 2 s hold: the cube at rest in the hand
    m = env.mj_model
    # The same per-env cube as the MJX state.
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
    m.geom_size[g] = float(s.info["cube_half"])
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(s.data.qpos)
    d.qvel[:] = np.asarray(s.data.qvel)
    d.ctrl[:] = np.asarray(s.data.ctrl)
    d.mocap_pos[:] = np.asarray(s.data.mocap_pos)
    d.qacc_warmstart[:] = np.asarray(s.data.qacc_warmstart)
    mujoco.mj_forward(m, d)
    dx = jax.jit(mjx.forward)(env.model_for(s.info), s.data)
    # The layout (read without running physics) is the one a full mjx.forward produces.
    c = dx._impl.contact
    full = ContactLayout.from_slots(
        m, np.asarray(c.geom), np.asarray(c.dim), np.asarray(c.efc_address)
    )
    for field in dataclasses.fields(ContactLayout):
        np.testing.assert_array_equal(
            getattr(env.contacts, field.name), getattr(full, field.name), err_msg=field.name
        )
    summary, _ = env.contacts.summarize(dx)
    obj = g
    cpu = {}
    for i in range(d.ncon):
        c = d.contact[i]
        if obj in (c.geom1, c.geom2) and c.dist < 1e-3:
            other = c.geom2 if c.geom1 == obj else c.geom1
            f = np.zeros(6)
            mujoco.mj_contactForce(m, d, i, f)
            cpu.setdefault(int(other), []).append((c.pos.copy(), f[0]))
    active = np.asarray(summary.active)
    pos = np.asarray(summary.pos)
    fn = np.asarray(summary.force[:, 0])
    slots = env.contacts.hand_object
    geoms = np.asarray(dx._impl.contact.geom)[slots]
    mjx_by_geom = {}
    for k in np.flatnonzero(active):
        other = int(geoms[k][0] if geoms[k][1] == obj else geoms[k][1])
        mjx_by_geom.setdefault(other, []).append((pos[k], fn[k]))
    # C MuJoCo (margin 0) reports penetrating contacts only; MJX's slots count as touching from
    # 1 mm apart (ACTIVE_DISTANCE): compare the geoms that penetrate.
    dist = np.asarray(dx._impl.contact.dist)[slots]
    penetrating = {
        int(geoms[k][0] if geoms[k][1] == obj else geoms[k][1])
        for k in np.flatnonzero(active & (dist < 0))
    }
    assert penetrating == set(cpu), (penetrating, set(cpu))
    assert set(cpu) <= set(mjx_by_geom)
    total_mjx = sum(f for v in mjx_by_geom.values() for _, f in v)
    assert total_mjx > 1.0  # the fingers squeeze
    # The summed normal force is not a fair comparison: the held cube is statically indeterminate
    # and the solver shares the squeeze among the finger spheres in its own way. What physics fixes is the net force the hand exerts on
    # the held, nearly static cube: its weight. Decoded frames, signs or cone rows that were wrong
    # would break that balance.
    weight = 9.81 * float(m.body_mass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")])
    net_mjx = np.einsum(
        "kji,kj->i", np.asarray(summary.frame)[active], np.asarray(summary.force)[active]
    )
    net_cpu = np.zeros(3)
    for i in range(d.ncon):
        c = d.contact[i]
        if obj in (c.geom1, c.geom2) and c.dist < 1e-3:
            f = np.zeros(6)
            mujoco.mj_contactForce(m, d, i, f)
            net_cpu += (1 if c.geom2 == obj else -1) * c.frame.reshape(3, 3).T @ f[:3]
    # 4 solver iterations leave a residual that grows with the squeeze (measured 0.26 N sideways
    # under 130 N of squeeze); a wrong frame, sign or cone row would be off by the squeeze itself.
    squeeze_n = float(np.sum(fn[active]))
    assert abs(net_mjx[2] - weight) < 0.15 * weight, (net_mjx, weight)
    assert np.linalg.norm(net_mjx[:2]) < 0.01 * squeeze_n, (net_mjx, squeeze_n)
    from pghrl_jax.grasp_quality import squeeze_ratio

    assert float(squeeze_ratio(summary.frame, summary.force, summary.active)) > 0.9  # it is held
    assert abs(net_cpu[2] - weight) < 0.15 * weight, (net_cpu, weight)
    # Each CPU point must lie on the region MJX found for its geom: a sphere's one point, or the
    # box around the palm's box-box points, within 5 mm.
    for geom_id, contacts in mjx_by_geom.items():
        if len(contacts) > 2:  # box-box (the palm): inside the box around MJX's points
            pts = np.array([p for p, _ in contacts])
            for q, _ in cpu.get(geom_id, []):
                assert np.all(q > pts.min(0) - 5e-3) and np.all(q < pts.max(0) + 5e-3), (
                    geom_id,
                    q,
                    pts,
                )
            continue
        a, b = contacts[0][0], contacts[-1][0]
        for q, _ in cpu.get(geom_id, []):
            t = np.clip(np.dot(q - a, b - a) / max(np.dot(b - a, b - a), 1e-12), 0.0, 1.0)
            gap = np.linalg.norm(q - (a + t * (b - a)))
            assert gap < 5e-3, (geom_id, q, a, b, gap)


# --------------------------------------------------------------------------- contact cap
def _net_force_on_cube(env, data):
    summary, _ = env.contacts.summarize(data)
    active = np.asarray(summary.active)
    return np.einsum(
        "kji,kj->i", np.asarray(summary.frame)[active], np.asarray(summary.force)[active]
    ), float(np.sum(np.asarray(summary.force)[active, 0]))


@pytest.mark.parametrize("k", [4, 12])
def test_contact_cap_keeps_the_deepest_contacts_in_their_slots(long_env, scripted_grasp, k):
    """envs.contact_cap: MJX's collision under a cap of k, scattered back into the full layout,
    holds the k contacts the full collision finds deepest, each in one of its pair's slots, and
    every other slot separated; the constraint-row addresses stay the full layout's."""
    from pghrl_jax.envs.contact_cap import SEPARATED, ContactCap

    env = long_env[0]
    s = scripted_grasp["closed"]  # the fingers squeezing the cube on the table: many contacts
    mx = env.model_for(s.info)
    cap = ContactCap.build(env.mjx_model, env._data0, env.contacts, k)
    full = jax.jit(lambda d: mjx.collision(mx, d))(s.data)._impl.contact
    capped = jax.jit(lambda d: cap.to_full(mjx.collision(cap.model(mx), cap.to_capped(d))))
    got = capped(s.data)._impl.contact
    dist, kept = np.asarray(full.dist), np.asarray(got.dist)
    order = np.sort(dist)
    assert order[k - 1] < order[k] < SEPARATED  # no tie at the cap: the k deepest are unique
    deepest = dist <= order[k - 1]
    assert np.sum(kept < SEPARATED) == k
    for first, n in zip(cap.pair_first, cap.pair_slots):
        slots = slice(first, first + n)
        expect = np.sort(np.where(deepest[slots], dist[slots], SEPARATED))
        np.testing.assert_allclose(np.sort(kept[slots]), expect, atol=1e-6)
    single = np.flatnonzero(np.isin(np.arange(len(dist)), cap.pair_first[cap.pair_slots == 1]))
    both = single[deepest[single]]  # one-slot pairs: the same contact point
    np.testing.assert_allclose(np.asarray(got.pos)[both], np.asarray(full.pos)[both], atol=1e-6)
    np.testing.assert_array_equal(np.asarray(got.geom), env.contacts.geom)
    np.testing.assert_array_equal(np.asarray(got.efc_address), np.asarray(full.efc_address))


def test_contact_cap_steps_the_held_cube_as_the_full_solver(long_env, scripted_grasp):
    """A control step under a cap the grasp stays within (20 of 38 slots) is the full solver's
    step up to float32 rounding, and its scattered forces still carry the cube's weight."""
    env, _, step = long_env
    capped = MicoGraspEnv(dataclasses.replace(env.config, max_contacts=20), simple_reward)
    for name in ("closed", "held"):
        s = scripted_grasp[name]
        touching = int(np.sum(np.asarray(s.data._impl.contact.dist) < 1e-3))
        assert 3 <= touching < 20, touching
        a = jnp.asarray(np.r_[np.zeros(6), np.ones(3)], jnp.float32)
        want = step(s, a)
        # The capped env's state carries its count of full-cap steps (here none so far).
        s = s.replace(info={**s.info, "cap_full_steps": jnp.zeros((), jnp.int32)})
        got = jax.jit(capped.step)(s, a)
        np.testing.assert_allclose(got.data.qpos, want.data.qpos, atol=2e-3, err_msg=name)
        for key in ("graspable", "n_contacts", "object_table", "held"):
            assert float(got.metrics[key]) == float(want.metrics[key]), (name, key)
        assert float(got.reward) == pytest.approx(float(want.reward), rel=0.05, abs=1e-3)
        assert float(got.metrics["contact_cap_full"]) == 0.0  # fewer than 20 touch
    weight = 9.81 * float(env.mj_model.body_mass[env._obj_body])
    net, squeeze = _net_force_on_cube(capped, got.data)
    assert abs(net[2] - weight) < 0.15 * weight, (net, weight)
    assert squeeze == pytest.approx(_net_force_on_cube(env, want.data)[1], rel=0.2)
    # Under a cap of 4 the squeeze fills the cap: this step counts as full, 1 of the 25 so far.
    small = MicoGraspEnv(dataclasses.replace(env.config, max_contacts=4), simple_reward)
    closed = scripted_grasp["closed"]
    info = {**closed.info, "cap_full_steps": jnp.zeros((), jnp.int32)}
    assert float(small._count_cap_full(closed.data, info)) == pytest.approx(1 / 25)
    assert int(info["cap_full_steps"]) == 1
    with pytest.raises(ValueError, match="max_contacts"):
        MicoGraspEnv(dataclasses.replace(env.config, max_contacts=38), simple_reward)


def config_only_env(**config) -> MicoGraspEnv:
    """A MICO env without its model: enough for the samplers, which read only the config."""
    env = MicoGraspEnv.__new__(MicoGraspEnv)
    env.config = EnvConfig(**config)
    return env


# --------------------------------------------------------------------------- batched resets
@pytest.fixture(scope="module")
def batched():
    env = MicoGraspEnv(EnvConfig(episode_length=3), simple_reward)
    # Nothing compiled: the batched step's tests use test_env_randomization's compiled step.
    return BatchedAutoReset(env, 6), None, None


def test_fixed_cube_side_sets_consistent_model(batched):
    benv, _, _ = batched
    env = benv.env
    half = jnp.asarray(0.065 * 1.05 / 2)
    mx = env.model_for({"cube_half": half})
    g, b = env._obj_geom, env._obj_body
    np.testing.assert_allclose(np.asarray(mx.geom_size[g]), [half] * 3, rtol=1e-6)
    np.testing.assert_allclose(float(mx.body_mass[b]), 0.1 * 1.05**3, rtol=1e-5)
    np.testing.assert_allclose(
        np.asarray(mx.body_inertia[b]), [0.1 * 1.05**3 * (2 * half) ** 2 / 6] * 3, rtol=1e-5
    )
    fixed = config_only_env(fixed_cube_side=0.06)
    assert float(fixed.sample_cube_half(jax.random.PRNGKey(0))) == pytest.approx(0.03)
    # Numbered evaluation episodes cycle through the size choices (equal counts per size);
    # plain resets draw them.
    choices = config_only_env(cube_side_choices=(0.06, 0.065, 0.07))
    keys = jax.random.split(jax.random.PRNGKey(1), 12)
    numbered = jax.vmap(choices.sample_cube_half)(keys, jnp.arange(12))
    np.testing.assert_allclose(np.asarray(numbered), np.tile([0.03, 0.0325, 0.035], 4), rtol=1e-6)
    drawn = np.asarray(
        jax.vmap(choices.sample_cube_half)(jax.random.split(jax.random.PRNGKey(1), 300))
    )
    counts = [int(np.isclose(drawn, h, rtol=1e-6).sum()) for h in (0.03, 0.0325, 0.035)]
    assert sum(counts) == 300 and min(counts) > 70 and counts != [100, 100, 100]


@pytest.mark.parametrize("task", ["lift", "relocate", "align"])
def test_targets_follow_the_spec(task):
    """tasks.md's targets: lift 0.05 m up in place, relocate 0.12-0.20 m away and 0.05-0.12 m up,
    align 90-180 deg either way in place (checked on wrapped angles, independently in numpy)."""
    env = config_only_env(task=task)
    n = 2000
    keys = jax.random.split(jax.random.PRNGKey(3), 3 * n).reshape(n, 3, 2)
    rng = np.random.default_rng(0)
    half = rng.uniform(0.03, 0.035, n).astype(np.float32)
    obj_pos = np.stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.5, -0.3, n), half], 1).astype(
        np.float32
    )
    yaw = rng.uniform(0, 2 * np.pi, n).astype(np.float32)
    pos, tyaw = jax.vmap(env._sample_target)(
        keys[:, 0], keys[:, 1], jnp.asarray(obj_pos), jnp.asarray(half), jnp.asarray(yaw)
    )
    pos, tyaw = np.asarray(pos, np.float64), np.asarray(tyaw, np.float64)
    d_yaw = np.angle(np.exp(1j * (tyaw - yaw)))  # wrapped to (-pi, pi]
    if task == "lift":
        np.testing.assert_allclose(pos[:, :2], obj_pos[:, :2], atol=1e-7)
        np.testing.assert_allclose(pos[:, 2] - half, 0.05, atol=1e-6)
        np.testing.assert_allclose(d_yaw, 0.0, atol=1e-6)
    elif task == "relocate":
        radius = np.linalg.norm(pos[:, :2] - obj_pos[:, :2], axis=1)
        height = pos[:, 2] - half
        assert radius.min() >= 0.12 - 1e-6 and radius.max() <= 0.20 + 1e-6
        assert height.min() >= 0.05 - 1e-6 and height.max() <= 0.12 + 1e-6
        assert (
            radius.max() - radius.min() > 0.07 and height.max() - height.min() > 0.06
        )  # spans the range
        direction = np.arctan2(*(pos[:, :2] - obj_pos[:, :2]).T[::-1])
        assert np.histogram(direction, bins=8, range=(-np.pi, np.pi))[0].min() > n / 8 * 0.7
        np.testing.assert_allclose(d_yaw, 0.0, atol=1e-6)
    else:
        np.testing.assert_allclose(pos, obj_pos, atol=1e-7)
        assert np.all(np.abs(tyaw) <= np.pi + 1e-6)  # stored wrapped
        magnitude = np.rad2deg(np.abs(d_yaw))
        assert magnitude.min() >= 90 - 1e-3 and magnitude.max() <= 180 + 1e-3
        assert magnitude.max() - magnitude.min() > 85
        assert 0.45 < np.mean(d_yaw > 0) < 0.55  # either way


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"task": "juggle"}, "task"),
        ({"cube_side": -0.01}, "cube_side"),
        ({"episode_length": 0}, "episode_length"),
        ({"sim_dt": 0.003}, "ctrl_dt"),
        ({"fixed_cube_side": 0.5}, "fixed_cube_side"),
        ({"cube_side_rel_range": (0.1, -0.1)}, "cube_side_rel_range"),
        ({"max_contacts": 0}, "max_contacts"),
        ({"max_contacts": 2.5}, "max_contacts"),
    ],
)
def test_bad_config_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        EnvConfig(**kwargs)


def test_bad_action_shape_and_unknown_names(batched):
    benv, _, _ = batched
    # Both checks come first in step, before the state is read: no program is compiled here.
    with pytest.raises(ValueError, match="action has shape"):
        benv.step(None, jnp.zeros((6, 7)))
    with pytest.raises(ValueError, match="expects"):
        benv.env.step(None, jnp.zeros(4))
    with pytest.raises(ValueError, match="unknown task"):
        make_env("juggle")
    with pytest.raises(ValueError, match="unknown EnvConfig field"):
        make_env("lift", cube_sidee=0.05)
