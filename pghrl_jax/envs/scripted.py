"""A scripted expert on lift, relocate and align: inverse-kinematics waypoints, no learning.

Per episode the script solves inverse kinematics (`solve_hand_down`, the hand's yaw fixed square
to the cube's faces) for a pose above the cube, a grasp pose and a lift pose, and moves the arm
towards them at the env's speed limits through the env's own actions. Relocation then carries
the cube to the target, alignment turns the hand (from the start of the lift) by the yaw the cube
needs; both re-aim from the held cube at CORRECT_AT (where the hand holds it, how far it has
turned). It reads only what the policy observes (cube and target poses, joint angles; not the
cube's size). Host-side (scipy IK per episode), so it runs at tens of episodes per second, not
thousands: a feasibility check (`experiments/studies/scripted_expert.py`) and a demonstration source
(`experiments/imitate.py`), not a training-time component.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from pghrl_jax.envs.kinematics import ARM_BOUNDS, grasp_point_pose, solve_hand_down

#: Phase ends, in control steps (0.05 s each): above the cube, down around it, close, lift, then
#: carry / turn until the episode ends.
ABOVE_END, DOWN_END, CLOSE_END, LIFT_END = 30, 50, 70, 90
# Grasp point above the cube centre [m]. The grasp is 15 mm below the centre: the fingers close
# around the cube's lower half and drop it less while carrying (the heights tried, and how the
# choice did on other starts: docs/research_log.md, "a lower grasp for the scripted expert").
ABOVE_HEIGHT, GRASP_HEIGHT, LIFT_HEIGHT = 0.10, -0.015, 0.055
OPEN, CLOSE = -1.0, 1.0  # finger velocity actions
CORRECT_AT = (
    LIFT_END,
    115,
    135,
)  # control steps where relocation / alignment re-aim from the held cube
FINAL_METRICS = ("success", "success_strict", "task_error", "dropped", "object_table")
#: What defines the expert's behaviour, saved with every recording of it (a changed expert is not
#: the one a saved recording came from).
EXPERT_SETTINGS = {
    "phase_ends": [ABOVE_END, DOWN_END, CLOSE_END, LIFT_END],
    "correct_at": list(CORRECT_AT),
    "heights_m": {"above": ABOVE_HEIGHT, "grasp": GRASP_HEIGHT, "lift": LIFT_HEIGHT},
}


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

    def __init__(
        self,
        env,
        task: str,
        q_start,
        cube_pos,
        target_pos,
        target_yaw,
        cube_yaw,
        grasp_height: float = GRASP_HEIGHT,
    ):
        m = env.mj_model
        self.env, self.task, self.max_delta = env, task, np.asarray(env._max_delta[:6])
        x, y, z = cube_pos
        # The hand's yaw is fixed (the wrist would otherwise spin freely), square to the cube's
        # faces, the nearest such yaw to the start's.
        yaw = cube_yaw + _wrap(4 * (_hand_yaw(m, q_start) - cube_yaw)) / 4
        self.q_above = _ik(m, [x, y, z + ABOVE_HEIGHT], q_start, yaw)
        self.q_grasp = _ik(m, [x, y, z + grasp_height], self.q_above, yaw)
        # Lift raises the cube by the task's own height (the grasp point moves with it); relocation
        # and alignment lift the grasp point to LIFT_HEIGHT above the cube's start, clear of the table.
        lift_z = z + grasp_height + env.config.lift_height if task == "lift" else z + LIFT_HEIGHT
        self.q_lift = _ik(m, [x, y, lift_z], self.q_grasp, yaw)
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


@functools.lru_cache(maxsize=8)
def batched_reset_and_step(env):
    """jit(vmap) of `env.reset` and `env.step`, compiled once per env (and batch size)."""
    return jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


def rollout(
    env,
    keys,
    batch: int,
    record: bool = False,
    progress=None,
    policy=None,
    grasp_height: float = GRASP_HEIGHT,
    step_fn=None,
) -> dict[str, np.ndarray]:
    """Scripted episodes of `env`'s task from `env.reset(key)` for each of `keys`, `batch` envs
    stepped at once (the env does not auto-reset: each episode's final metrics are its own).

    With `policy` ((obs (B, O), episode numbers (B,)) -> actions (B, A)) the policy drives the
    env instead and the expert only labels (DAgger): its waypoints come from the same start and
    re-aim at CORRECT_AT from the states the policy reached; `actions` are then the expert's,
    the final metrics the policy's. `grasp_height` moves the expert's grasp (the benchmark's sweep).
    `step_fn` ((states, actions) -> states, as `jax.vmap(env.step)`) steps the batch instead of
    MJX, e.g. `env.batched_stepper("mujoco").step` for MuJoCo's C engine.

    Returns per episode the final `metrics` (success, success_strict, task_error, dropped,
    object_table) and `ik_failed` (a waypoint out of reach: that episode ran with zero actions,
    or, with `policy`, has zero labels).
    With `record`, also `obs` (episodes, steps, obs) seen before each action, `actions`
    (episodes, steps, actions) and `alive` (episodes, steps): 1 while the episode had not ended
    before that step (a terminated episode's later steps are no demonstration).
    """
    task = env.config.task
    reset, step = batched_reset_and_step(env)
    step = step if step_fn is None else step_fn
    length = env.episode_length
    finals = []
    for lo in range(0, len(keys), batch):
        k = keys[lo : lo + batch]
        state = reset(k)
        data, info = jax.device_get((state.data, state.info))
        experts, obs, actions, alive = [], [], [], []
        ended = np.zeros(len(k), bool)
        final = {key: np.zeros(len(k), np.float32) for key in FINAL_METRICS}
        for i in range(len(k)):
            obj = data.xpos[i, env._obj_body]
            try:
                experts.append(
                    ScriptedExpert(
                        env,
                        task,
                        data.qpos[i, :6],
                        obj,
                        info["target_pos"][i],
                        float(info["target_yaw"][i]),
                        _yaw(data.xmat[i, env._obj_body].reshape(3, 3)),
                        grasp_height,
                    )
                )
            except RuntimeError:  # a waypoint out of reach: the episode runs with zero actions
                experts.append(None)
        for t in range(length):
            q = np.asarray(state.data.qpos[:, :6])
            if t in CORRECT_AT:
                grasp_pt = np.asarray(state.data.site_xpos[:, env._grasp_site])
                obj = np.asarray(state.data.xpos[:, env._obj_body])
                rot = np.asarray(state.data.xmat[:, env._obj_body]).reshape(-1, 3, 3)
                for i, ex in enumerate(experts):
                    if ex is not None:
                        ex.correct(q[i], grasp_pt[i], obj[i], _yaw(rot[i]))
            actions_t = np.stack(
                [
                    ex.action(t, q[i]) if ex is not None else np.zeros(9, np.float32)
                    for i, ex in enumerate(experts)
                ]
            )
            if record:
                obs.append(np.asarray(state.obs))
                actions.append(actions_t)
                alive.append(~ended)
            if policy is not None:
                actions_t = np.asarray(
                    policy(np.asarray(state.obs), np.arange(lo, lo + len(k))), np.float32
                )
            state = step(state, jnp.asarray(actions_t))
            newly = (np.asarray(state.done) > 0) & ~ended  # keep each episode's metrics at its end
            if newly.any() or t == length - 1:
                m = jax.device_get(state.metrics)
                take = newly | (~ended & (t == length - 1))
                for key in FINAL_METRICS:
                    final[key] = np.where(take, np.asarray(m[key]), final[key])
            ended |= newly
        got = dict(final)
        got["ik_failed"] = np.array([ex is None for ex in experts])
        if record:
            got.update(
                obs=np.stack(obs, 1),
                actions=np.stack(actions, 1),
                alive=np.stack(alive, 1).astype(np.float32),
            )
        finals.append(got)
        if progress is not None:
            progress(len(k))
    return {key: np.concatenate([f[key] for f in finals]) for key in finals[0]}
