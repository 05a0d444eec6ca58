"""Where MJX and MuJoCo's C engine agree: the scripted expert, a held cube and a trained policy,
stepped by both engines from the same episodes, per solver setting (`SolverSettings`, applied at
run time to the model both engines are built from).

Per setting: the scripted expert's success and drops on each task's episodes in MJX and in the C
engine (`pghrl_jax.envs.mujoco_engine`); the hold, a scripted lift held still for 2 s (slip of
the cube, drops, the hand's squeeze at the end); with `--policy`, a trained policy's success in
both; and each engine's speed on this machine.

    python -m experiments.studies.engine_agreement --tasks lift,relocate,align --episodes 64 --settings mjcf
    python -m experiments.studies.engine_agreement --tasks lift --settings mjcf,condim_4 --hold-episodes 16 \
        --policy results/2026-12-25-study-gpu/lift/pghrl/policy.msgpack \
        --policy-episodes 32 --open-loop --x64 mjcf

Prints tables and writes JSON (machine, versions, settings, numbers) to
`benchmarks/results/engine_agreement_<platform>.json`.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from experiments.common import POLICY_FILE, print_table, write_json
from pghrl_jax.envs.contacts import ACTIVE_DISTANCE
from pghrl_jax.envs.episode_model import episode_model_fields
from pghrl_jax.envs.mujoco_engine import MujocoEngine, forces_decodable
from pghrl_jax.envs.registry import TASKS, make_env
from pghrl_jax.envs.scripted import LIFT_END, batched_reset_and_step, rollout
from pghrl_jax.envs.solver_settings import SolverSettings, env_with_settings
from pghrl_jax.provenance import environment_record

# Where the JSON goes without --out: the repository's benchmarks/results/.
DEFAULT_OUT_DIR = Path(__file__).resolve().parents[2] / "benchmarks" / "results"
DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)  # MuJoCo's
STIFF = (0.95, 0.99, 0.001, 0.5, 2.0)  # solimp 0.95-0.99 over 1 mm: the MJCF's hand-cube pairs
SETTINGS = {
    "mjcf": SolverSettings(),
    "islands_off": SolverSettings(islands=False),
    "iterations_4": SolverSettings(iterations=4, ls_iterations=4),  # the scene before 2026-12-23
    "iterations_6": SolverSettings(iterations=6, ls_iterations=6),
    "iterations_8": SolverSettings(iterations=8, ls_iterations=8),
    "iterations_12": SolverSettings(iterations=12, ls_iterations=12),
    "ls_4": SolverSettings(ls_iterations=4),  # the MJCF's 8 Newton iterations, 4 line-search ones
    "cg_24": SolverSettings(solver="CG", iterations=24),  # CG: no Hessian, more iterations
    "iterations_16": SolverSettings(iterations=16, ls_iterations=16),
    # 16 Newton iterations, the MJCF's 8 line-search ones: the cap that the pinch-out at friction
    # 0.3x hits at 8 (a fingertip deep in the cube; converged in 9, docs/research_log.md).
    "newton_16": SolverSettings(iterations=16),
    # The finger armature before 2026-12-24 (the MJCF's is 0.02: mico_m1n6s300.xml says why).
    "finger_armature_0.002": SolverSettings(finger_armature=0.002),
    "iterations_20": SolverSettings(iterations=20, ls_iterations=20),
    "elliptic": SolverSettings(cone="elliptic"),
    "elliptic_impratio_10": SolverSettings(cone="elliptic", impratio=10.0),
    # Elliptic cones keep trained grasps at friction 2-3x, where the MJCF's pyramidal ones drop
    # half (docs/research_log.md, 2026-12-24); with 16 iterations for their low-friction failures.
    "elliptic_newton_16": SolverSettings(cone="elliptic", iterations=16),
    "condim_4": SolverSettings(hand_condim=4),
    "condim_6": SolverSettings(hand_condim=6),
    "solimp_stiff": SolverSettings(hand_solimp=STIFF),
    "solimp_0.99": SolverSettings(hand_solimp=(0.99, 0.999, 0.001, 0.5, 2.0)),
    "solimp_stiff_condim_4": SolverSettings(hand_solimp=STIFF, hand_condim=4),
    "solimp_stiff_elliptic": SolverSettings(hand_solimp=STIFF, cone="elliptic"),
    "solimp_stiff_elliptic_impratio_3": SolverSettings(
        hand_solimp=STIFF, cone="elliptic", impratio=3.0
    ),
    "solimp_stiff_wide": SolverSettings(hand_solimp=(0.95, 0.99, 0.005, 0.5, 2.0)),
    "solimp_0.98": SolverSettings(hand_solimp=(0.98, 0.995, 0.001, 0.5, 2.0)),
    "solref_k20000": SolverSettings(hand_solref=(-20000.0, -280.0)),
    "solref_k80000": SolverSettings(hand_solref=(-80000.0, -560.0)),
    "solref_damped": SolverSettings(hand_solref=(0.02, 2.0)),
    "margin_1mm": SolverSettings(hand_margin=0.001),
    # The archived scene (mjcf/archive/4da6c507c3d62532): capsule fingers, MuJoCo's default solimp.
    "capsules": SolverSettings(finger_shape="capsule", hand_solimp=DEFAULT_SOLIMP),
    "spheres_default_solimp": SolverSettings(hand_solimp=DEFAULT_SOLIMP),
    "box_fingers": SolverSettings(finger_shape="box"),
    "spheres_2": SolverSettings(finger_spheres=2),
    # MJX's solver on the deepest K contacts (envs.contact_cap): lift grasps touch up to 17-18.
    "contacts_24": SolverSettings(max_contacts=24),
    "contacts_20": SolverSettings(max_contacts=20),
    "contacts_16": SolverSettings(max_contacts=16),
    "spheres_3": SolverSettings(finger_spheres=3),
    "spheres_4": SolverSettings(finger_spheres=4),
    "spheres_3_solimp_stiff": SolverSettings(finger_spheres=3, hand_solimp=STIFF),
    "box_fingers_elliptic_impratio_10": SolverSettings(
        finger_shape="box", cone="elliptic", impratio=10.0
    ),
}
# The hold: 0.5 s after the expert's lift phase (the cube has settled), then 2 s held still.
HOLD_START, HOLD_STEPS = LIFT_END + 10, 40
OPEN_LOOP_FIELDS = ("time", "qpos", "qvel", "ctrl", "qacc_warmstart", "mocap_pos", "mocap_quat")


@dataclasses.dataclass(frozen=True)
class Run:
    """Which engines run and on how many threads the C engine steps."""

    threads: int = 1
    engines: tuple[str, ...] = ("mjx", "mujoco")


@functools.cache
def engines(env, run: Run) -> dict:
    """The engines' batched steps for ``env``: MJX's (the scripted expert's own jit), C MuJoCo's."""
    out = {}
    if "mjx" in run.engines:
        out["mjx"] = batched_reset_and_step(env)[1]
    if "mujoco" in run.engines:
        engine = MujocoEngine(env, workers=run.threads, forces=forces_decodable(env))
        out["mujoco"] = engine.step
    return out


def _gap(row: dict, key: str, name: str) -> None:
    """``row[name]``: MJX's ``key`` minus the C engine's, where both ran."""
    if row.get(f"mjx_{key}") is not None and row.get(f"mujoco_{key}") is not None:
        row[name] = row[f"mjx_{key}"] - row[f"mujoco_{key}"]


@functools.cache
def setting_env(
    task: str,
    settings: SolverSettings,
    episode_length: int | None = None,
    friction: float | None = None,
):
    """The task's env with ``settings`` (one per task, setting, length and hand-cube friction
    scale: compiled once)."""
    fixed = {} if friction is None else {"fixed_friction_scale": friction}
    env = make_env(task, "task_only", episode_length=episode_length, **fixed)
    return env if not settings.changes() else env_with_settings(env, settings)


def expert_rows(
    name: str, settings: SolverSettings, tasks, episodes: int, seed: int, run: Run
) -> list[dict]:
    """The scripted expert on each task's ``episodes`` starts (the same keys for every engine)."""
    rows = []
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    for task in tasks:
        env = setting_env(task, settings)
        row = {"setting": name, "task": task, "episodes": episodes}
        for engine, step in engines(env, run).items():
            t0 = time.perf_counter()
            got = rollout(env, keys, episodes, step_fn=step)
            row.update(
                {
                    f"{engine}_success_pct": 100 * float(got["success"].mean()),
                    f"{engine}_strict_pct": 100 * float(got["success_strict"].mean()),
                    f"{engine}_dropped_pct": 100 * float(got["dropped"].mean()),
                    f"{engine}_seconds": time.perf_counter() - t0,
                }
            )
            row[f"{engine}_per_episode_success"] = got["success"].astype(int).tolist()
        _gap(row, "success_pct", "gap_pts")
        rows.append(row)
        print(
            f"  {name} {task}: success MJX {row.get('mjx_success_pct')} %,"
            f" C {row.get('mujoco_success_pct')} %",
            flush=True,
        )
    return rows


def hold_row(
    name: str, settings: SolverSettings, episodes: int, seed: int, run: Run
) -> tuple[dict, dict]:
    """Scripted lifts held still for HOLD_STEPS steps: slip of the cube (height lost), drops and
    the hand's total normal force at the end, over the episodes held when the hold starts. Also
    returns MJX's states where the hold starts (host arrays), for the open-loop hold."""
    env = setting_env("lift", settings, episode_length=HOLD_START + HOLD_STEPS)
    fields = jax.jit(
        jax.vmap(lambda info: episode_model_fields(env.mjx_model, env.episode_spec, info))
    )
    start = {}
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    squeeze = jax.jit(jax.vmap(lambda d: (_squeeze(env, d), _depth(env, d))))
    row = {"setting": name, "episodes": episodes, "hold_s": HOLD_STEPS * env.config.ctrl_dt}
    for engine, step in engines(env, run).items():
        trace = []

        def recording(states, actions, step=step, trace=trace, engine=engine):
            states = step(states, actions)
            trace.append(
                jax.device_get(
                    (states.metrics["object_height"], states.metrics["held"], squeeze(states.data))
                )
            )
            if engine == "mjx" and len(trace) == HOLD_START:
                start.update(jax.device_get({f: getattr(states.data, f) for f in OPEN_LOOP_FIELDS}))
                start.update(fields=jax.device_get(fields(states.info)), held=trace[-1][1] > 0)
            return states

        rollout(env, keys, episodes, step_fn=recording)
        h0, held0, _ = trace[HOLD_START - 1]
        h1, held1, (force1, depth1) = trace[-1]
        ok = held0 > 0
        slip = 1e3 * (h0 - h1)[ok]
        row.update(
            {
                f"{engine}_held_at_start": int(ok.sum()),
                f"{engine}_slip_mm_median": float(np.median(slip)) if ok.any() else None,
                f"{engine}_slip_mm_max": float(np.max(slip)) if ok.any() else None,
                f"{engine}_dropped_in_hold": int((ok & (held1 == 0)).sum()),
                f"{engine}_squeeze_n_end": float(np.mean(force1[ok & (held1 > 0)]))
                if (ok & (held1 > 0)).any() and forces_decodable(env)
                else None,
            }
        )
        row[f"{engine}_depth_mm_end"] = (
            float(np.median(1e3 * depth1[ok & (held1 > 0)])) if (ok & (held1 > 0)).any() else None
        )
        row[f"{engine}_slip_mm_per_episode"] = np.round(1e3 * (h0 - h1), 2).tolist()
    _gap(row, "slip_mm_median", "slip_gap_mm")
    print(
        f"  {name} hold: slip MJX {row.get('mjx_slip_mm_median')} mm,"
        f" C {row.get('mujoco_slip_mm_median')} mm",
        flush=True,
    )
    return row, start


def open_loop_row(name: str, settings: SolverSettings, start: dict, run: Run, x64: bool) -> dict:
    """From MJX's states where the closed-loop hold starts, HOLD_STEPS steps of physics with the
    controls frozen, in each engine (and, with ``x64``, in float64 MJX): the same start and inputs,
    so what differs is the physics. Slip (mm) and penetrating hand-cube contacts at the end."""
    env = setting_env("lift", settings, episode_length=HOLD_START + HOLD_STEPS)
    held = np.asarray(start["held"])
    row = {"setting": name, "episodes": int(held.sum()), "hold_s": HOLD_STEPS * env.config.ctrl_dt}
    results = {"mjx": mjx_open_loop(env, start)}
    results["mujoco"] = c_open_loop(
        engines(env, Run(run.threads, ("mujoco",)))["mujoco"].__self__, start
    )
    if x64:
        results["mjx_float64"] = _x64_open_loop(name, start)
    for engine, (slip, contacts) in results.items():
        slip, contacts = np.asarray(slip)[held], np.asarray(contacts)[held]
        row.update(
            {
                f"{engine}_slip_mm_median": float(np.median(slip)),
                f"{engine}_slip_mm_max": float(np.max(slip)),
                f"{engine}_contacts_end": float(np.mean(contacts)),
                f"{engine}_slip_mm_per_episode": np.round(slip, 2).tolist(),
            }
        )
    print(
        f"  {name} open-loop hold: slip MJX {row['mjx_slip_mm_median']:.2f} mm,"
        f" C {row['mujoco_slip_mm_median']:.2f} mm"
        + (f", float64 MJX {row['mjx_float64_slip_mm_median']:.2f} mm" if x64 else ""),
        flush=True,
    )
    return row


def mjx_open_loop(env, start: dict) -> tuple[np.ndarray, np.ndarray]:
    """MJX: each env on its episode model from its start state, HOLD_STEPS control steps of
    substeps at frozen controls; the cube's fall (mm) and penetrating hand contacts at the end."""
    b, ho, n = env._obj_body, env.contacts.hand_object, HOLD_STEPS * env.config.n_substeps

    def one(fields, state):
        mx = env.mjx_model.replace(**fields)
        d = mjx.forward(mx, env._data0.replace(**state))
        z0 = d.xpos[b, 2]
        d = mjx.forward(mx, jax.lax.fori_loop(0, n, lambda _, d: mjx.step(mx, d), d))
        return 1e3 * (z0 - d.xpos[b, 2]), jnp.sum(d._impl.contact.dist[ho] < 0)

    dtype = env._data0.qpos.dtype  # float64 under JAX_ENABLE_X64
    state = {f: jnp.asarray(start[f], dtype) for f in OPEN_LOOP_FIELDS}
    fields = {
        f: jnp.asarray(v, getattr(env.mjx_model, f).dtype) for f, v in start["fields"].items()
    }
    return jax.device_get(jax.jit(jax.vmap(one))(fields, state))


def c_open_loop(engine: MujocoEngine, start: dict) -> tuple[np.ndarray, np.ndarray]:
    """`mjx_open_loop` in C MuJoCo, on the engine's episode models."""
    env = engine.env
    b, n = env._obj_body, HOLD_STEPS * env.config.n_substeps
    hand = {int(g) for s in env.contacts.hand_object for g in engine.slots.geom[s]} - {
        int(env._obj_geom)
    }
    slip, contacts = [], []
    for i in range(len(start["qpos"])):
        m = engine.episode_model(start["fields"], i)
        d = mujoco.MjData(m)
        d.time = float(start["time"][i])
        for f in OPEN_LOOP_FIELDS[1:]:
            getattr(d, f)[...] = start[f][i]
        mujoco.mj_forward(m, d)
        z0 = d.xpos[b, 2]
        for _ in range(n):
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
        slip.append(1e3 * (z0 - d.xpos[b, 2]))
        contacts.append(
            sum(
                1
                for k in range(d.ncon)
                if d.contact[k].dist < 0
                and int(env._obj_geom) in d.contact[k].geom
                and set(d.contact[k].geom.tolist()) & hand
            )
        )
    return np.array(slip), np.array(contacts)


def _x64_open_loop(name: str, start: dict) -> tuple[np.ndarray, np.ndarray]:
    """`mjx_open_loop` in float64, in a child process (x64 is process-wide in JAX)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "start.npz"
        np.savez(
            path,
            **{f: start[f] for f in OPEN_LOOP_FIELDS},
            **{"field_" + f: v for f, v in start["fields"].items()},
        )
        env = dict(os.environ, JAX_ENABLE_X64="1")
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "experiments.studies.engine_agreement",
                "--settings",
                name,
                "--x64-open-loop",
                str(path),
            ],
            env=env,
            capture_output=True,
            text=True,
            check=False,
        )
    if out.returncode != 0:
        raise RuntimeError(f"the float64 MJX open-loop hold failed:\n{out.stderr[-2000:]}")
    got = json.loads(out.stdout.strip().splitlines()[-1])
    return np.array(got["slip"]), np.array(got["contacts"])


def _x64_child(name: str, path: Path) -> None:
    if not jax.config.jax_enable_x64:
        raise SystemExit(
            "--x64-open-loop runs with JAX_ENABLE_X64=1 (engine_agreement starts it so)"
        )
    raw = np.load(path)
    start = {f: raw[f] for f in OPEN_LOOP_FIELDS}
    start["fields"] = {k[len("field_") :]: raw[k] for k in raw.files if k.startswith("field_")}
    env = setting_env("lift", SETTINGS[name], episode_length=HOLD_START + HOLD_STEPS)
    slip, contacts = mjx_open_loop(env, start)
    print(
        json.dumps({"slip": np.asarray(slip).tolist(), "contacts": np.asarray(contacts).tolist()})
    )


def _squeeze(env, data):
    summary, _ = env.contacts.summarize(data)
    return jnp.sum(summary.force[:, 0] * summary.active)


def _depth(env, data):
    """The deepest hand-cube penetration (m; 0 without contact)."""
    return jnp.maximum(-jnp.min(data._impl.contact.dist[env.contacts.hand_object]), 0.0)


def friction_scale(friction: float | None) -> float:
    """The hand-cube friction scale a policy row records (None, the scene's own: 1)."""
    return 1.0 if friction is None else friction


def policy_row(
    name: str,
    settings: SolverSettings,
    path: Path,
    seed_index: int,
    episodes: int,
    seed: int,
    run: Run,
    friction: float | None = None,
) -> dict:
    """A trained lift policy (one seed of a results folder's policy.msgpack) in both engines,
    at the hand-cube friction scale ``friction`` (None: the scene's)."""
    from pghrl_jax.td3.checkpoint import load_policy, policy_template
    from pghrl_jax.td3.config import TD3Config
    from pghrl_jax.td3.evaluate_engine import evaluate_with_physics
    from pghrl_jax.td3.networks import make_networks

    folder = path.parent.parent.parent
    config = TD3Config.from_dict(json.loads((folder / "config.json").read_text())["td3"])
    task = path.parent.parent.name
    env = setting_env(task, settings, friction=friction)
    networks = make_networks(config, env.observation_size, env.action_size)
    actor, norm = load_policy(str(path), *policy_template(networks, env.observation_size))
    pick = lambda t: jax.tree_util.tree_map(lambda x: x[seed_index : seed_index + 1], t)
    row = {"setting": name, "policy": str(path), "policy_seed": seed_index, "episodes": episodes}
    row["friction_scale"] = friction_scale(friction)
    for engine, step in engines(env, run).items():
        t0 = time.perf_counter()
        stepper = _Stepper(step)
        got = evaluate_with_physics(
            env,
            pick(actor),
            pick(norm),
            num_episodes=episodes,
            rng=jax.random.PRNGKey(seed),
            config=config,
            physics=stepper,
        )
        row[f"{engine}_touching_histogram"] = stepper.touching.tolist()
        row.update(
            {
                f"{engine}_success_pct": 100 * float(got["success"][0]),
                f"{engine}_dropped_pct": 100 * float(got["dropped"][0]),
                f"{engine}_invalid_pct": 100 * float(got["episode_invalid"][0]),
                f"{engine}_seconds": time.perf_counter() - t0,
            }
        )
        row[f"{engine}_per_episode_success"] = (
            np.asarray(got["success/per_episode"][0]).astype(int).tolist()
        )
    _gap(row, "success_pct", "gap_pts")
    print(
        f"  {name} policy: success MJX {row.get('mjx_success_pct')} %, C "
        f"{row.get('mujoco_success_pct')} %; invalid MJX {row.get('mjx_invalid_pct')} %, C "
        f"{row.get('mujoco_invalid_pct')} %; touching contacts at most "
        + ", ".join(f"{e} {len(row[f'{e}_touching_histogram']) - 1}" for e in engines(env, run)),
        flush=True,
    )
    return row


class _Stepper:
    """An engine's batched step that also counts, every control step of every env, the contact
    slots touching at its end (within ACTIVE_DISTANCE): how many a contact cap must keep."""

    def __init__(self, step):
        self._step = step
        self.touching = np.zeros(0, int)  # histogram: env steps with 0, 1, ... touching slots

    def step(self, states, actions):
        out = self._step(states, actions)
        n = np.sum(np.asarray(out.data._impl.contact.dist) < ACTIVE_DISTANCE, axis=1)
        counts = np.bincount(n)
        size = max(len(counts), len(self.touching))
        self.touching = np.pad(self.touching, (0, size - len(self.touching)))
        self.touching[: len(counts)] += counts
        return out


def speed_row(batch: int, steps: int, run: Run) -> dict:
    """Each engine's speed on a lift batch (zero actions, after a warm-up): whole env steps, the
    C engine's share of them (its substeps and copies), and `mujoco.rollout` of the same physics
    alone on as many threads (what the C engine's physics could run at without the env)."""
    env = make_env("lift", "task_only")
    reset, _ = batched_reset_and_step(env)
    states = reset(jax.random.split(jax.random.PRNGKey(0), batch))
    actions = jnp.zeros((batch, env.action_size))
    sub = env.config.n_substeps
    row = {"batch": batch, "control_steps": steps, "substeps": sub, "threads": run.threads}
    for engine, step in engines(env, run).items():
        s = jax.block_until_ready(step(states, actions))
        host0 = getattr(step.__self__, "host_seconds", 0.0) if engine == "mujoco" else 0.0
        t0 = time.perf_counter()
        for _ in range(steps):
            s = step(s, actions)
        jax.block_until_ready(s)
        seconds = time.perf_counter() - t0
        rate = batch * steps / seconds
        row.update(
            {
                f"{engine}_control_steps_per_s": rate,
                f"{engine}_physics_steps_per_s": rate * sub,
                f"{engine}_episodes_per_s": rate / env.episode_length,
            }
        )
        if engine == "mujoco":
            row["mujoco_host_share"] = (step.__self__.host_seconds - host0) / seconds
            row["rollout_physics_steps_per_s"] = _rollout_rate(
                step.__self__, states, steps * sub, run.threads
            )
    return row


def _rollout_rate(engine: MujocoEngine, states, nstep: int, threads: int) -> float:
    """Physics steps per second of `mujoco.rollout` from ``states`` on their episode models."""
    from mujoco import rollout as mj_rollout

    fields = jax.device_get(engine._episode_fields(states.info))
    batch = states.obs.shape[0]
    models = [engine.episode_model(fields, i) for i in range(batch)]
    data = mujoco.MjData(models[0])
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    init = np.empty((batch, mujoco.mj_stateSize(models[0], spec)))
    qpos, ctrl = np.asarray(states.data.qpos), np.asarray(states.data.ctrl)
    for i in range(batch):
        data.qpos[:], data.qvel[:], data.ctrl[:] = qpos[i], 0.0, ctrl[i]
        mujoco.mj_getState(models[i], data, init[i], spec)
    control = np.repeat(ctrl[:, None], nstep, axis=1)
    datas = [mujoco.MjData(models[0]) for _ in range(threads)]
    mj_rollout.rollout(models, datas, init, control[:, :2])  # warm the pool
    t0 = time.perf_counter()
    mj_rollout.rollout(models, datas, init, control)
    return batch * nstep / (time.perf_counter() - t0)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default="lift,relocate,align")
    p.add_argument("--episodes", type=int, default=64, help="scripted-expert episodes per task")
    p.add_argument("--settings", default="mjcf", help=f"comma-separated, of {list(SETTINGS)}")
    p.add_argument("--hold-episodes", type=int, default=16, help="0: no hold test")
    p.add_argument(
        "--open-loop",
        action="store_true",
        help="also the hold with frozen controls from MJX's states",
    )
    p.add_argument(
        "--x64",
        default="",
        help="settings (comma-separated) whose open-loop hold runs in float64 MJX too",
    )
    p.add_argument("--x64-open-loop", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument(
        "--policy",
        type=Path,
        default=None,
        help=f"a results folder's <task>/<variant>/{POLICY_FILE}",
    )
    p.add_argument("--policy-seed", type=int, default=0, help="seed index in the policy file")
    p.add_argument("--policy-episodes", type=int, default=32)
    p.add_argument(
        "--policy-friction", type=float, default=None, help="hand-cube friction scale (default 1)"
    )
    p.add_argument("--speed-steps", type=int, default=10, help="0: no speed measurement")
    p.add_argument("--threads", type=int, default=1, help="C engine threads")
    p.add_argument(
        "--engines",
        default="mjx,mujoco",
        help="comma-separated: mjx, mujoco (C MuJoCo alone is fast)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="JSON path (default benchmarks/results/)")
    p.add_argument(
        "--append", action="store_true", help="add to --out's rows (same seed, episodes)"
    )
    args = p.parse_args(argv)
    if args.x64_open_loop is not None:
        return _x64_child(args.settings, args.x64_open_loop)
    tasks = [t for t in args.tasks.split(",") if t]
    names = [s for s in args.settings.split(",") if s]
    if not tasks or any(t not in TASKS for t in tasks):
        p.error(f"--tasks: choose from {list(TASKS)}, got {args.tasks!r}")
    if not names or any(n not in SETTINGS for n in names):
        p.error(f"--settings: choose from {list(SETTINGS)}, got {args.settings!r}")
    if args.episodes < 0 or args.hold_episodes < 0 or args.policy_episodes < 1 or args.threads < 1:
        p.error("--policy-episodes and --threads must be >= 1, --episodes and --hold-episodes >= 0")
    if args.policy_friction is not None and not args.policy_friction > 0:
        p.error(f"--policy-friction must be > 0, got {args.policy_friction}")
    if any(n not in names for n in args.x64.split(",") if n):
        p.error(f"--x64: name settings of --settings, got {args.x64!r}")
    if args.policy is not None and not args.policy.is_file():
        p.error(f"--policy: no file {args.policy}")
    chosen = tuple(e for e in args.engines.split(",") if e)
    if not chosen or any(e not in ("mjx", "mujoco") for e in chosen):
        p.error(f"--engines: choose from mjx, mujoco; got {args.engines!r}")
    run = Run(args.threads, chosen)
    machine = environment_record()
    out = args.out or DEFAULT_OUT_DIR / f"engine_agreement_{machine['platform']}.json"
    result = {
        "benchmark": "engine_agreement",
        "machine": machine,
        "seed": args.seed,
        "threads": args.threads,
        "engines": list(chosen),
        "settings": {n: SETTINGS[n].changes() for n in names},
        "expert": [],
        "hold": [],
        "open_loop": [],
        "policy": [],
    }
    if args.append and out.exists():
        policy = None
        if args.policy is not None:  # a policy row is one policy seed at one friction
            policy = (str(args.policy), args.policy_seed, friction_scale(args.policy_friction))
        result = _appended(json.loads(out.read_text()), result, policy)
    for name in names:
        print(f"setting {name}: {SETTINGS[name].changes() or 'the MJCF as it is'}", flush=True)
        _run_setting(name, args, tasks, run, result)
        write_json(out, result)  # each setting's rows as they come: a long run keeps them
        _free_programs()
    if args.speed_steps and args.episodes:  # its batch: --episodes
        # The C engine on 1 thread and on --threads: what the pool buys on this machine.
        result["speed"] = [
            speed_row(args.episodes, args.speed_steps, Run(t, run.engines))
            for t in sorted({1, args.threads})
        ]
    _print(result)
    print("wrote", write_json(out, result))
    return result


COLUMNS = {
    "expert": "setting task episodes mjx_success_pct mujoco_success_pct gap_pts mjx_strict_pct"
    " mujoco_strict_pct mjx_dropped_pct mujoco_dropped_pct",
    "hold": "setting episodes mjx_held_at_start mujoco_held_at_start mjx_slip_mm_median"
    " mujoco_slip_mm_median mjx_slip_mm_max mujoco_slip_mm_max mjx_dropped_in_hold"
    " mujoco_dropped_in_hold mjx_squeeze_n_end mujoco_squeeze_n_end mjx_depth_mm_end"
    " mujoco_depth_mm_end",
    "open_loop": "setting episodes mjx_slip_mm_median mujoco_slip_mm_median"
    " mjx_float64_slip_mm_median mjx_contacts_end mujoco_contacts_end mjx_float64_contacts_end",
    "policy": "setting episodes mjx_success_pct mujoco_success_pct gap_pts mjx_dropped_pct"
    " mujoco_dropped_pct",
    "speed": "batch threads mjx_control_steps_per_s mujoco_control_steps_per_s"
    " mjx_physics_steps_per_s mujoco_physics_steps_per_s mujoco_host_share"
    " rollout_physics_steps_per_s",
}


def _run_setting(name: str, args, tasks, run: Run, result: dict) -> None:
    """One setting's rows (expert, hold, open-loop hold, policy) into ``result``."""
    settings = SETTINGS[name]
    if args.episodes:
        result["expert"] += expert_rows(name, settings, tasks, args.episodes, args.seed, run)
    if args.hold_episodes:
        row, start = hold_row(name, settings, args.hold_episodes, args.seed, run)
        result["hold"].append(row)
        if args.open_loop and start:
            x64 = name in args.x64.split(",")
            result["open_loop"].append(open_loop_row(name, settings, start, run, x64))
    if args.policy is not None:
        result["policy"].append(
            policy_row(
                name,
                settings,
                args.policy,
                args.policy_seed,
                args.policy_episodes,
                args.seed,
                run,
                args.policy_friction,
            )
        )


def _free_programs() -> None:
    """Drop a setting's envs, engines and compiled programs: several settings in one process
    otherwise ran a 2-core, 23 GB machine out of memory."""
    setting_env.cache_clear()
    engines.cache_clear()
    batched_reset_and_step.cache_clear()
    jax.clear_caches()


def _appended(previous: dict, result: dict, policy: tuple | None = None) -> dict:
    """``previous`` (a results file) with this run's settings added; rows this run makes again
    are replaced: a setting's expert, hold and open-loop rows, and its policy row of the same
    ``policy`` (file, seed index, friction scale; another seed's row stays). Each run's machine
    record is kept."""
    if previous.get("seed") != result["seed"] or previous.get("benchmark") != result["benchmark"]:
        raise ValueError("--append: the file holds another benchmark or seed; write a new one")
    names = set(result["settings"])
    merged = dict(previous)
    merged["settings"] = {**previous["settings"], **result["settings"]}
    for section in ("expert", "hold", "open_loop"):
        merged[section] = [r for r in previous.get(section, []) if r["setting"] not in names]

    def same_policy(r) -> bool:
        return (
            r["setting"] in names and (r["policy"], r["policy_seed"], r["friction_scale"]) == policy
        )

    merged["policy"] = [r for r in previous.get("policy", []) if not same_policy(r)]
    merged["appended_runs"] = previous.get("appended_runs", []) + [
        {"machine": result["machine"], "settings": sorted(names)}
    ]
    return merged


def _print(result: dict) -> None:
    for section, columns in COLUMNS.items():
        if result.get(section):
            print_table(result[section], columns.split())


if __name__ == "__main__":
    main()
