"""MuJoCo's C engine as the MICO env's physics (envs/mujoco_engine.py) beside MJX: the same state at
reset, the same contacts one step on from the same state, a scripted lift in both, the episode's
model in the C engine, physics settings, and evaluation through a batched stepper.

Module-scoped fixtures share the compiled programs (the MJX step of the scripted expert's
`batched_reset_and_step`, the engine's `control` / `finish`): about 2 minutes on 2 CPU cores.
"""

from __future__ import annotations

import copy
import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from pghrl_jax.envs.contacts import ACTIVE_DISTANCE
from pghrl_jax.envs.episode_model import EPISODE_MODEL_FIELDS, hand_object_pairs
from pghrl_jax.envs.mujoco_engine import MujocoEngine, make_stepper
from pghrl_jax.envs.mujoco_host import HostStepper
from pghrl_jax.envs.point_mass import PointMassReach
from pghrl_jax.envs.registry import make_env
from pghrl_jax.envs.scripted import batched_reset_and_step, rollout
from pghrl_jax.envs.solver_settings import SolverSettings
from pghrl_jax.td3.config import td3_preset
from pghrl_jax.td3.evaluate import evaluate
from pghrl_jax.td3.evaluate_engine import evaluate_with_physics, resolve_stepper
from pghrl_jax.td3.networks import make_networks
from pghrl_jax.td3.normalizer import normalizer_init

# Two of experiments/studies/scripted_expert.py's lift starts (seed 0), lifted in both engines.
KEYS = jax.random.split(jax.random.PRNGKey(0), 32)[:2]


@pytest.fixture(scope="module")
def lift():
    env = make_env("lift", "task_only")
    reset, mjx_step = batched_reset_and_step(env)
    return env, reset, mjx_step, MujocoEngine(env, workers=2)


@pytest.fixture(scope="module")
def side_by_side(lift):
    """The scripted lift stepped by MJX; every step's start state is also stepped once by the C
    engine, so the two are compared from the same state (closed loop they drift apart)."""
    env, _, mjx_step, engine = lift
    summarize = jax.jit(jax.vmap(lambda d: env.contacts.summarize(d)[0]))
    steps = []

    def both(states, actions):
        pair = [mjx_step(states, actions), engine.step(states, actions)]
        steps.append([jax.device_get((s.data._impl.contact.dist, summarize(s.data))) for s in pair])
        return pair[0]

    return rollout(env, KEYS, len(KEYS), step_fn=both), steps


def test_reset_state_is_the_same_in_the_c_engine(lift):
    """C MuJoCo's kinematics and collisions of a reset state give the observation MJX's did."""
    env, reset, _, engine = lift
    states = reset(KEYS)
    data = engine.forward(states)
    observe = jax.jit(jax.vmap(lambda d, info: env._evaluate(d, info, jnp.zeros(9))[0]))
    np.testing.assert_allclose(
        np.asarray(observe(data, states.info)), np.asarray(states.obs), atol=2e-5
    )
    c = data._impl.contact
    touching = np.asarray(c.dist) < ACTIVE_DISTANCE
    assert touching[:, env.contacts.object_table].any(1).all()  # the cube rests on the table
    assert not touching[:, env.contacts.hand_object].any()  # and nothing else touches it


def _pushes(summary, e, geom_of) -> dict:
    """Normal force (N) on the cube from each touching hand geom pair in env ``e``."""
    out = {}
    for j in np.flatnonzero(summary.active[e]):
        out[geom_of[j]] = out.get(geom_of[j], 0.0) + float(summary.force[e, j, 0])
    return out


def test_first_steps_of_contact_agree(lift, side_by_side):
    """From the same state, one control step of each engine gives each hand geom the same push on
    the cube (within 10 % + 0.5 N), the same total squeeze and points within 1 mm over the first 6 steps
    the hand pushes (> 0.5 N; points of contacts pushing > 0.5 N). (Where a contact starts or ends, 4 solver iterations share the
    force among the spheres a little differently: up to 0.45 N measured.)"""
    env, _, _, engine = lift
    _, steps = side_by_side
    geom_of = [tuple(engine.slots.geom[s]) for s in env.contacts.hand_object]
    for e in range(len(KEYS)):
        hand_force = [float(np.sum(m[1].force[e, :, 0] * m[1].active[e])) for m, _ in steps]
        first = [t for t, f in enumerate(hand_force) if f > 0.5][:6]
        assert len(first) == 6, e
        for t in first:
            sm, sc = steps[t][0][1], steps[t][1][1]
            pm, pc = _pushes(sm, e, geom_of), _pushes(sc, e, geom_of)
            for g in set(pm) | set(pc):
                fm, fc = pm.get(g, 0.0), pc.get(g, 0.0)
                assert abs(fm - fc) < 0.1 * max(fm, fc) + 0.5, (e, t, g, pm, pc)
            fc = float(np.sum(sc.force[e, :, 0] * sc.active[e]))
            assert abs(hand_force[t] - fc) < 0.1 * hand_force[t] + 0.7, (e, t, hand_force[t], fc)
            for k in np.flatnonzero(sc.active[e] & (sc.force[e, :, 0] > 0.5)):  # pushing
                same = [j for j in np.flatnonzero(sm.active[e]) if geom_of[j] == geom_of[k]]
                gap = min(np.linalg.norm(sm.pos[e, j] - sc.pos[e, k]) for j in same)
                assert gap < 1e-3, (e, t, k, gap)


def test_scripted_lift_succeeds_in_both_engines(lift, side_by_side):
    env, _, _, engine = lift
    in_mjx, _ = side_by_side
    in_c = rollout(env, KEYS, len(KEYS), step_fn=engine.step)
    for got in (in_mjx, in_c):
        assert not got["ik_failed"].any()
        np.testing.assert_array_equal(got["success"], 1.0)
        np.testing.assert_array_equal(got["dropped"], 0.0)
    assert engine.physics_steps > 0 and engine.contacts_dropped == 0


def _loop_map_contacts(spec, m, d, out, i: int) -> tuple[int, int]:
    """The reference: contact by contact, each pair's slots taken shallowest first; returns the
    contacts dropped and those MJX lists the other way round."""
    near = [k for k in range(d.ncon) if d.contact.dist[k] < spec.active_distance]
    pair_of = lambda k: tuple(sorted(int(g) for g in d.contact.geom[k]))
    near.sort(key=lambda k: (pair_of(k), d.contact.dist[k]))
    dropped, flips, used = 0, 0, {}
    for k in near:
        pair = pair_of(k)
        rank = used[pair] = used.get(pair, -1) + 1
        if rank >= len(spec.pair_slots[pair]):
            dropped += 1
            continue
        slot = spec.pair_slots[pair][rank]
        frame, f6 = d.contact.frame[k].reshape(3, 3).copy(), np.zeros(6)
        if d.contact.exclude[k] == 0:
            mujoco.mj_contactForce(m, d, k, f6)
        force = f6[:3].copy()
        if d.contact.geom[k][0] != spec.slot_geom[slot][0]:
            frame[:2], force[2], flips = -frame[:2], -force[2], flips + 1
        out["dist"][i, slot], out["pos"][i, slot] = d.contact.dist[k], d.contact.pos[k]
        out["frame"][i, slot], out["force"][i, slot] = frame, force
        out["friction"][i, slot] = d.contact.friction[k]
    return dropped, flips


def test_contact_mapping_matches_a_per_contact_loop(lift):
    """Every env step of the scripted lift in the C engine: the host's slot mapping (array
    operations) writes what a contact-by-contact loop writes, bit for bit, grasps included."""
    env, _, _, engine = lift
    touching, flipped = [], []
    steppers = engine._pool._steppers

    def checked(stepper):
        # The scene lists every pair as MJX does; with each slot's geoms swapped, every contact
        # takes the other-way-round branch.
        swapped = HostStepper(
            dataclasses.replace(stepper.spec, slot_geom=stepper.spec.slot_geom[:, ::-1])
        )

        def both(m, d, out, i):
            for target in (swapped, stepper):
                ref = {k: v.copy() for k, v in out.items()}
                want, flips = _loop_map_contacts(target.spec, m, d, ref, i)
                # The class's method: the instance's own is this wrapper.
                assert HostStepper._map_contacts(target, m, d, out, i) == want
                for key in ref:
                    np.testing.assert_array_equal(out[key][i], ref[key][i], err_msg=key)
                flipped.append(flips)
            touching.append(int(np.sum(out["dist"][i] < ACTIVE_DISTANCE)))
            return want

        return both

    for stepper in steppers:
        stepper._map_contacts = checked(stepper)
    try:
        rollout(env, KEYS, len(KEYS), step_fn=engine.step)
    finally:
        for stepper in steppers:
            del stepper._map_contacts
    assert max(touching) >= 10  # the grasp's contacts, not just the cube on the table
    assert sum(flipped) > 0  # and pairs that MJX lists the other way round


def test_the_fields_the_env_reads_step_as_every_field_does(lift):
    """The C engine handing back only the state and the fields the env reads, in MJX's float
    dtype, gives every step of the scripted lift the same observation, reward, metrics and state
    as handing back every field in float64, bit for bit."""
    env, _, _, engine = lift
    full = MujocoEngine(env, workers=2, out_fields="all")
    assert set(engine._out_fields) < set(full._out_fields)
    steps = []

    def both(states, actions):
        a, b = engine.step(states, actions), full.step(states, actions)
        for name in ("obs", "reward", "done", "metrics", "info"):
            for x, y in zip(
                jax.tree_util.tree_leaves(getattr(a, name)),
                jax.tree_util.tree_leaves(getattr(b, name)),
            ):
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=name)
        for f in (*engine._out_fields, "ctrl"):
            np.testing.assert_array_equal(getattr(a.data, f), getattr(b.data, f), err_msg=f)
        steps.append(float(jnp.max(a.metrics["n_contacts"])))
        return a

    got = rollout(env, KEYS, len(KEYS), step_fn=both)
    np.testing.assert_array_equal(got["success"], 1.0)  # through grasp and lift
    assert max(steps) >= 4
    with pytest.raises(ValueError, match="out_fields"):
        MujocoEngine(env, out_fields="some")


def test_worker_processes_step_as_threads_do(lift):
    """The host side on 2 worker processes gives the threads' states bit for bit, over the
    scripted lift's first steps; a worker's error names it."""
    env, reset, _, threads = lift
    procs = MujocoEngine(env, workers=2, parallel="processes")
    try:
        states = reset(KEYS)
        actions = jnp.zeros((len(KEYS), env.action_size)).at[:, 6:].set(1.0)  # close the fingers
        a = b = states
        for _ in range(3):
            a, b = threads.step(a, actions), procs.step(b, actions)
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert procs.physics_steps == 3 * len(KEYS) * env.config.n_substeps
        with pytest.raises(RuntimeError, match="C-engine worker 0"):
            procs._pool.run({}, {"time": np.zeros(2)}, 1)  # no fields: the worker raises
    finally:
        procs.close()
    assert not any(p.is_alive() for p in procs._pool._procs)


def test_episode_model_reaches_the_c_model(lift):
    """Each env's MjModel has its episode's fields exactly, and MuJoCo's own mj_setConst, run on
    the size, mass and inertia alone, derives the same invweight0 and subtree mass as model_for."""
    env, reset, _, engine = lift
    # As many envs as KEYS: the reset and the field program compiled for them serve here too.
    states = reset(jax.random.split(jax.random.PRNGKey(3), len(KEYS)))
    fields = jax.device_get(engine._episode_fields(states.info))
    halves = np.asarray(states.info["cube_half"])
    assert len(set(halves.tolist())) == len(KEYS)  # a cube size each
    g = mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "object")
    b = mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_BODY, "object")
    for i, half in enumerate(halves):
        m = engine.episode_model(fields, i)
        for f in EPISODE_MODEL_FIELDS:
            np.testing.assert_array_equal(getattr(m, f), fields[f][i], err_msg=f)
        np.testing.assert_allclose(m.geom_size[g], half, rtol=1e-6)
        fresh = copy.deepcopy(engine.base_model)  # only size, mass and inertia from MJX
        fresh.geom_size[g], fresh.body_mass[b] = (
            fields["geom_size"][i][g],
            fields["body_mass"][i][b],
        )
        fresh.body_inertia[b] = fields["body_inertia"][i][b]
        mujoco.mj_setConst(fresh, mujoco.MjData(fresh))
        np.testing.assert_allclose(
            fresh.body_invweight0[b], fields["body_invweight0"][i][b], rtol=1e-4
        )
        np.testing.assert_allclose(
            fresh.body_subtreemass[b], fields["body_subtreemass"][i][b], rtol=1e-6
        )


def test_physics_settings_change_a_copy_and_check_their_values():
    m = make_env("lift", "task_only").mj_model
    s = SolverSettings(
        solver="CG",
        iterations=12,
        cone="elliptic",
        impratio=5.0,
        islands=False,
        hand_condim=4,
        hand_solref=(0.01, 1.0),
        hand_margin=0.001,
        finger_armature=0.005,
    )
    changed = s.apply(m)
    pairs = hand_object_pairs(m).tolist()
    others = [p for p in range(m.npair) if p not in pairs]
    assert len(pairs) == 1 + 6 * 4 and changed.opt.iterations == 12 and changed.opt.impratio == 5.0
    assert changed.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert changed.opt.solver == mujoco.mjtSolver.mjSOL_CG != m.opt.solver
    assert changed.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ISLAND
    np.testing.assert_array_equal(changed.pair_dim[pairs], 4)
    np.testing.assert_array_equal(changed.pair_dim[others], m.pair_dim[others])
    np.testing.assert_allclose(changed.pair_solref[pairs], [[0.01, 1.0]] * len(pairs))
    fingers = [m.jnt_dofadr[m.joint(f"finger_joint_{k}").id] for k in (1, 2, 3)]
    np.testing.assert_array_equal(changed.dof_armature[fingers], 0.005)
    rest = np.setdiff1d(np.arange(m.nv), fingers)
    np.testing.assert_array_equal(changed.dof_armature[rest], m.dof_armature[rest])
    assert m.opt.iterations != 12 and np.all(m.pair_margin == 0)  # the original is untouched
    np.testing.assert_array_equal(m.dof_armature[fingers], 0.02)
    assert s.changes()["hand_condim"] == 4 and SolverSettings().changes() == {}
    for bad, field in (
        ({"cone": "round"}, "cone"),
        ({"solver": "PGS"}, "solver"),
        ({"hand_condim": 5}, "hand_condim"),
        ({"iterations": 0}, "iterations"),
        ({"hand_solimp": (0.9, 0.95)}, "hand_solimp"),
        ({"finger_armature": 0.0}, "finger_armature"),
    ):
        with pytest.raises(ValueError, match=field):
            SolverSettings(**bad)


def _axis_ends(m, g):
    """A capsule's two segment ends (body frame)."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.geom_quat[g])
    axis = rot.reshape(3, 3)[:, 2]  # a capsule's segment runs along its z
    return m.geom_pos[g] + np.outer([-1.0, 1.0], m.geom_size[g][1] * axis)


def _cube_pairs(m, g):
    obj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
    return int(
        np.sum(
            ((m.pair_geom1 == g) & (m.pair_geom2 == obj))
            | ((m.pair_geom2 == g) & (m.pair_geom1 == obj))
        )
    )


def test_finger_geometry_the_mjcf_and_its_refits():
    """The MJCF's finger segments are 4 spheres of the drawn capsule's radius from one end of its
    segment to the other, each in its own cube pair and read by the contact layout as the
    segment; refits over the same segment: one capsule (the earlier MJCF's fingers), n spheres,
    or the capsule's box; masses unchanged and the tip piece in the table pairs."""
    m = make_env("lift", "task_only").mj_model
    gid = lambda mm, n: mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_GEOM, n)
    vis = gid(m, "finger_dist_2_vis")
    ends = _axis_ends(m, vis)
    pieces = [
        gid(m, n)
        for n in ("finger_dist_2", "finger_dist_2_1", "finger_dist_2_2", "finger_dist_2_3")
    ]
    for k, g in enumerate(pieces):
        assert (
            m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
            and m.geom_size[g][0] == m.geom_size[vis][0]
        )
        assert _cube_pairs(m, g) == 1
        dist = np.linalg.norm(ends - m.geom_pos[g], axis=1)
        length = np.linalg.norm(ends[1] - ends[0])
        np.testing.assert_allclose(np.sort(dist), np.sort([k, 3 - k]) / 3 * length, atol=1e-6)
    assert _cube_pairs(m, vis) == 0 and m.geom_contype[vis] == 0
    layout = make_env("lift", "task_only").contacts
    assert len(layout.hand_object) == 4 + 6 * 4  # the palm's 4 box-box slots and every sphere's
    assert sorted(set(layout.hand_object_geom.tolist())) == list(range(7))
    assert len(layout.finger_finger) == 3 and len(layout.hand_table) == 3
    table, tip = gid(m, "table"), pieces[-1]
    pairs = set(zip(m.pair_geom1.tolist(), m.pair_geom2.tolist()))
    assert (table, tip) in pairs and (table, pieces[0]) not in pairs

    capsules = SolverSettings(finger_shape="capsule").apply(m)
    cap = gid(capsules, "finger_dist_2")
    assert (
        capsules.geom_type[cap] == mujoco.mjtGeom.mjGEOM_CAPSULE
        and gid(capsules, "finger_dist_2_1") < 0
    )
    np.testing.assert_allclose(_axis_ends(capsules, cap), _axis_ends(m, vis), atol=1e-9)
    assert capsules.npair == m.npair - 6 * 3 and _cube_pairs(capsules, cap) == 1
    assert (gid(capsules, "table"), cap) in set(
        zip(capsules.pair_geom1.tolist(), capsules.pair_geom2.tolist())
    )
    np.testing.assert_allclose(capsules.body_mass, m.body_mass)
    from pghrl_jax.envs.contacts import FINGER_GEOMS
    from pghrl_jax.envs.scene import archived_scene

    old = mujoco.MjModel.from_xml_path(str(archived_scene("4da6c507c3d62532")))
    assert capsules.npair == old.npair
    for name in FINGER_GEOMS:  # the capsule scene's fingers, as the archive keeps them
        a, b = gid(capsules, name), gid(old, name)
        for field in ("geom_type", "geom_size", "geom_pos", "geom_quat", "geom_bodyid"):
            np.testing.assert_allclose(
                getattr(capsules, field)[a], getattr(old, field)[b], atol=1e-12, err_msg=name
            )
    boxes = SolverSettings(finger_shape="box").apply(m)
    r, h = capsules.geom_size[cap][:2]
    assert boxes.geom_type[cap] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(boxes.geom_size[cap], [r, r, h + r])
    three = SolverSettings(finger_spheres=3).apply(m)
    assert (
        three.ngeom == m.ngeom - 6
        and three.npair == m.npair - 6
        and three.opt.timestep == m.opt.timestep
    )
    mid = three.geom_pos[gid(three, "finger_dist_2_1")]
    np.testing.assert_allclose(mid, _axis_ends(m, vis).mean(0), atol=1e-9)
    with pytest.raises(ValueError, match="finger_spheres"):
        SolverSettings(finger_spheres=1)
    with pytest.raises(ValueError, match="exclude"):
        SolverSettings(finger_spheres=3, finger_shape="capsule")


def test_unknown_physics_and_envs_without_a_c_engine_are_refused():
    with pytest.raises(ValueError, match="unknown physics"):
        make_stepper(make_env("lift", "task_only"), "bullet")
    with pytest.raises(ValueError, match="only 'mjx'"):
        resolve_stepper(PointMassReach(), "mujoco")
    with pytest.raises(TypeError, match="MicoGraspEnv"):
        MujocoEngine(PointMassReach())


def _point_mass_agents():
    """The point mass, the smoke TD3 config, two random actors, their normalisers, a key."""
    env = PointMassReach()
    config = td3_preset("smoke")
    networks = make_networks(config, env.observation_size, env.action_size)
    actors = jax.vmap(lambda k: networks.init(k)[0])(jax.random.split(jax.random.PRNGKey(1), 2))
    norm = jax.tree_util.tree_map(
        lambda x: jnp.stack([x, x]), normalizer_init(env.observation_size)
    )
    return env, config, actors, norm, jax.random.PRNGKey(7)


def test_evaluate_with_a_stepper_matches_evaluate():
    """The host loop runs evaluate's episodes with its bookkeeping: equal results (point mass)."""
    env, config, actors, norm, rng = _point_mass_agents()
    want = evaluate(env, actors, norm, num_episodes=5, rng=rng, config=config)
    got = evaluate_with_physics(
        env, actors, norm, num_episodes=5, rng=rng, config=config, physics="mjx"
    )
    assert set(got) == set(want)
    for key in want:
        np.testing.assert_allclose(
            np.asarray(got[key]), np.asarray(want[key]), rtol=1e-5, atol=1e-6, err_msg=key
        )


def test_an_episode_is_the_same_in_evaluations_of_any_size():
    """Episode k of 3 is episode k of 5 (the C-engine check pairs its episodes with the first of a
    larger MJX evaluation), and each agent may take its own params (point mass)."""
    env, config, actors, norm, rng = _point_mass_agents()
    want = evaluate(env, actors, norm, num_episodes=5, rng=rng, config=config)
    run = functools.partial(
        evaluate_with_physics, env, actors, norm, rng=rng, config=config, physics="mjx"
    )
    key = "episode_return/per_episode"
    got = np.asarray(run(num_episodes=3, agent_env_params={})[key])
    assert got.shape == (2, 3)
    np.testing.assert_allclose(got, np.asarray(want[key])[:, :3], rtol=1e-5)
    assert len(np.unique(got.round(3))) == got.size  # distinct episodes, not one repeated
    with pytest.raises(ValueError, match="not both"):
        run(num_episodes=3, env_params={}, agent_env_params={})


def test_engine_agreement_appends_a_policy_seed_beside_the_others():
    """``--append`` with another policy seed at the same setting keeps the earlier seed's row
    and replaces only the row it makes again."""
    from experiments.studies.engine_agreement import _appended

    def policy_row(seed, success):
        return {
            "setting": "mjcf",
            "policy": "p.msgpack",
            "policy_seed": seed,
            "friction_scale": 1.0,
            "mjx_success_pct": success,
        }

    def run(rows):
        base = {"benchmark": "engine_agreement", "seed": 0, "machine": {}, "settings": {"mjcf": {}}}
        return {**base, "expert": [], "hold": [], "open_loop": [], "policy": rows}

    previous = run([policy_row(0, 96.0), policy_row(1, 99.5)])
    merged = _appended(previous, run([]), ("p.msgpack", 1, 1.0))
    assert merged["policy"] == [policy_row(0, 96.0)]  # seed 1 runs again: its row goes
    merged = _appended(previous, run([]), ("p.msgpack", 2, 1.0))
    assert [r["policy_seed"] for r in merged["policy"]] == [0, 1]


def test_engine_agreement_counts_the_touching_contacts_of_every_step():
    """A policy row's stepper histograms, per env and step, the slots within ACTIVE_DISTANCE."""
    from types import SimpleNamespace

    from experiments.studies.engine_agreement import _Stepper
    from pghrl_jax.envs.contacts import ACTIVE_DISTANCE

    def states(dist):
        contact = SimpleNamespace(dist=np.asarray(dist))
        return SimpleNamespace(data=SimpleNamespace(_impl=SimpleNamespace(contact=contact)))

    steps = iter([[[0.0, 1.0, -0.002], [1.0, 1.0, 1.0]], [[ACTIVE_DISTANCE, 0.0, 0.0005]] * 2])
    stepper = _Stepper(lambda s, a: states(next(steps)))
    for _ in range(2):
        stepper.step(None, None)
    # step 1: 2 and 0 touching; step 2: 2 and 2 (ACTIVE_DISTANCE itself is apart)
    assert stepper.touching.tolist() == [1, 0, 3]
