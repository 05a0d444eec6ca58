"""A scripted expert on lift, relocate and align: can this hand, under the env's limits, do the task?

No learning: per episode the script solves inverse kinematics (`solve_hand_down`, the hand's yaw
fixed square to the cube's faces) for a pose above the cube, a grasp pose and a lift pose, and
moves the arm towards them at the env's speed limits through the env's own actions. Relocation
then carries the cube to the target, alignment turns the hand (from the start of the lift) by
the yaw the cube needs; both re-aim from the held cube at CORRECT_AT (where the hand holds it,
how far it has turned). It reads only what the policy observes (cube and target poses, joint
angles; not the cube's size) and runs the same `MicoGraspEnv`, episode length, random episodes
and success rules as training, so its success rate says how far the tasks are feasible here,
and whether a learner's shortfall (e.g. the issue's 80 % relocation and alignment targets) is
the learner's. A first, untuned script: a floor on what is possible, not a ceiling.

    python -m benchmarks.scripted_expert --tasks lift,relocate,align --episodes 32

Prints a table and writes JSON (machine, versions, episodes, success and errors per task) to
`benchmarks/results/scripted_expert_<platform>.json`.
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import environment_record, print_table, write_json
from pghrl_jax.envs.kinematics import ARM_BOUNDS, grasp_point_pose, solve_hand_down
from pghrl_jax.envs.registry import TASKS, make_env

#: Phase ends, in control steps (0.05 s each): above the cube, down around it, close, lift, then
#: carry / turn until the episode ends.
ABOVE_END, DOWN_END, CLOSE_END, LIFT_END = 30, 50, 70, 90
ABOVE_HEIGHT, GRASP_HEIGHT, LIFT_HEIGHT = 0.10, 0.003, 0.055  # grasp point above the cube centre [m]
OPEN, CLOSE = -1.0, 1.0  # finger velocity actions
CORRECT_AT = (LIFT_END, 115, 135)  # control steps where relocation / alignment re-aim from the held cube


def _wrap(angle: float) -> float:
    """Angle in [-pi, pi): a host-side float twin of `mico._wrap_angle` (jnp, for traced code)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _yaw(rot) -> float:
    """Yaw about world z of a body's x axis, as the env measures the cube's."""
    return math.atan2(rot[1, 0], rot[0, 0])


def _hand_yaw(m, q) -> float:
    return _yaw(grasp_point_pose(m, q)[1])


def _ik(m, target, seed, hand_yaw) -> np.ndarray:
    """`solve_hand_down` from `seed`, each joint then moved by whole turns (the same pose) to
    the value nearest the seed that its limits allow, so the arm takes the short way."""
    q = solve_hand_down(m, np.asarray(target, float), seed, hand_yaw=hand_yaw)
    lo, hi = np.array(ARM_BOUNDS).T
    for j in range(6):
        turns = np.round((seed[j] - q[j]) / (2 * np.pi))
        for k in (turns, turns - np.sign(turns)):
            if k and lo[j] <= q[j] + 2 * np.pi * k <= hi[j]:
                q[j] += 2 * np.pi * k
                break
    return q


class ScriptedExpert:
    """Waypoints for one episode, from its start state; `action(step, q, ...)` follows them."""

    def __init__(self, env, task: str, q_start, cube_pos, target_pos, target_yaw, cube_yaw):
        m = env.mj_model
        self.env, self.task, self.max_delta = env, task, np.asarray(env._max_delta[:6])
        x, y, z = cube_pos
        # The hand's yaw is fixed (the wrist would otherwise spin freely), square to the cube's
        # faces, the nearest such yaw to the start's.
        yaw = cube_yaw + _wrap(4 * (_hand_yaw(m, q_start) - cube_yaw)) / 4
        self.q_above = _ik(m, [x, y, z + ABOVE_HEIGHT], q_start, yaw)
        self.q_grasp = _ik(m, [x, y, z + GRASP_HEIGHT], self.q_above, yaw)
        self.q_lift = _ik(m, [x, y, z + LIFT_HEIGHT], self.q_grasp, yaw)
        self.q_final, self.yaw = self.q_lift, yaw
        self.target_pos, self.target_yaw = np.asarray(target_pos), target_yaw
        if task == "relocate":
            self.q_final = _ik(m, self.target_pos, self.q_lift, yaw)
        elif task == "align":  # turn while lifting: the wrist needs up to 3.6 s for 180 deg
            self.yaw = yaw + _wrap(target_yaw - cube_yaw)
            self.q_final = _ik(m, [x, y, z + LIFT_HEIGHT], self.q_lift, self.yaw)

    def correct(self, q, grasp_point, cube_pos, cube_yaw):
        """Closed-loop re-aim from the held cube (at CORRECT_AT): relocation puts the cube's
        centre, not H, on the target; alignment turns the hand by the yaw the cube still needs."""
        m, grasp_point, cube_pos = self.env.mj_model, np.asarray(grasp_point), np.asarray(cube_pos)
        try:
            if self.task == "relocate":
                self.q_final = _ik(m, self.target_pos + (grasp_point - cube_pos), q, self.yaw)
            elif self.task == "align":
                self.yaw = _hand_yaw(m, q) + _wrap(self.target_yaw - cube_yaw)
                self.q_final = _ik(m, grasp_point, q, self.yaw)
        except RuntimeError:
            pass  # out of reach: keep the previous aim

    def action(self, step: int, q) -> np.ndarray:
        if step < ABOVE_END:
            goal, finger = self.q_above, OPEN
        elif step < DOWN_END:
            goal, finger = self.q_grasp, OPEN
        elif step < CLOSE_END:
            goal, finger = self.q_grasp, CLOSE
        elif step < LIFT_END:
            goal, finger = (self.q_final if self.task == "align" else self.q_lift), CLOSE
        else:
            goal, finger = self.q_final, CLOSE
        arm = np.clip((goal - q) / self.max_delta, -1.0, 1.0)
        return np.concatenate([arm, [finger] * 3]).astype(np.float32)


def run_task(task: str, episodes: int, seed: int, batch: int) -> dict:
    """Scripted episodes of `task` (random starts from `seed`), `batch` envs stepped at once."""
    env = make_env(task, "task_only")
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    length = env.episode_length
    finals, ik_failures, t0 = [], 0, time.perf_counter()
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    for lo in range(0, episodes, batch):
        k = keys[lo:lo + batch]
        state = reset(k)
        data, info = jax.device_get((state.data, state.info))
        experts = []
        for i in range(len(k)):
            obj = data.xpos[i, env._obj_body]
            try:
                experts.append(ScriptedExpert(env, task, data.qpos[i, :6], obj,
                                              info["target_pos"][i], float(info["target_yaw"][i]),
                                              _yaw(data.xmat[i, env._obj_body].reshape(3, 3))))
            except RuntimeError:  # a waypoint out of reach: the episode runs with zero actions
                experts.append(None)
                ik_failures += 1
        for t in range(length):
            q = np.asarray(state.data.qpos[:, :6])
            if t in CORRECT_AT:
                grasp_pt = np.asarray(state.data.site_xpos[:, env._grasp_site])
                obj = np.asarray(state.data.xpos[:, env._obj_body])
                rot = np.asarray(state.data.xmat[:, env._obj_body]).reshape(-1, 3, 3)
                for i, ex in enumerate(experts):
                    if ex is not None:
                        ex.correct(q[i], grasp_pt[i], obj[i], _yaw(rot[i]))
            actions = np.stack([ex.action(t, q[i]) if ex is not None else np.zeros(9, np.float32)
                                for i, ex in enumerate(experts)])
            state = step(state, jnp.asarray(actions))
        m = jax.device_get(state.metrics)
        finals.append({key: np.asarray(m[key]) for key in
                       ("success", "success_strict", "task_error", "dropped", "object_table")})
    got = {key: np.concatenate([f[key] for f in finals]) for key in finals[0]}
    return {
        "task": task, "episodes": episodes, "episode_length": length,
        "success_pct": 100.0 * float(got["success"].mean()),
        "strict_success_pct": 100.0 * float(got["success_strict"].mean()),
        "median_task_error": float(np.median(got["task_error"])),
        "task_error_unit": {"lift": "m (height)", "relocate": "m (position)", "align": "deg (yaw)"}[task],
        "dropped_pct": 100.0 * float(got["dropped"].mean()),
        "on_table_at_end_pct": 100.0 * float(got["object_table"].mean()),
        "ik_failures": ik_failures,
        "seconds": time.perf_counter() - t0,
    }


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default="lift,relocate,align")
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--batch", type=int, default=16, help="envs stepped at once")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="JSON path (default benchmarks/results/)")
    args = p.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    unknown = [t for t in tasks if t not in TASKS]
    if unknown or not tasks:
        p.error(f"unknown task(s) {unknown}; choose from {list(TASKS)}")
    if args.episodes < 1 or args.batch < 1:
        p.error("--episodes and --batch must be at least 1")
    rows = [run_task(t, args.episodes, args.seed, min(args.batch, args.episodes)) for t in tasks]
    print_table(rows, ["task", "episodes", "success_pct", "strict_success_pct", "median_task_error",
                       "task_error_unit", "dropped_pct", "on_table_at_end_pct", "ik_failures", "seconds"])
    machine = environment_record()
    result = {"benchmark": "scripted_expert", "machine": machine, "seed": args.seed, "batch": args.batch,
              "phase_ends_steps": {"above": ABOVE_END, "down": DOWN_END, "close": CLOSE_END, "lift": LIFT_END},
              "rows": rows}
    out = args.out or Path(__file__).parent / "results" / f"scripted_expert_{machine['platform']}.json"
    print("wrote", write_json(out, result))
    return result


if __name__ == "__main__":
    main()
