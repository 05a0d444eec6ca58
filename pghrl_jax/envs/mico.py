"""MICO grasping envs in MJX: lift, relocate, align (tasks.md), one class, the task as config.

The env owns physics, observations, task errors, success and termination. It does not know
which reward variant runs: it builds `RewardInputs` from the physics, calls the reward function
it was given, and stores the returned per-term breakdown in `State.metrics`. A reward that
returns `metrics["potential"]` (potential-based shaping) gets it back as the next step's
`RewardInputs.prev_potential`; at an episode start that is the start state's own potential.

Every episode re-samples the cube side (per-env MJX model fields, with mass and inertia kept
consistent), the cube pose, the target and the arm's start pose. The cube's side never enters
the observation: the policy has to generalise across sizes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from pghrl_jax import grasp_quality as gq
from pghrl_jax.envs.base import Env, State
from pghrl_jax.envs.config import READY_ARM_POSE, EnvConfig
from pghrl_jax.envs.contact_cap import ContactCap
from pghrl_jax.envs.contacts import ACTIVE_DISTANCE
from pghrl_jax.envs.episode_model import (
    EpisodeModelSpec,
    episode_model_fields,
    episode_physics,
    sample_physics,
)
from pghrl_jax.envs.mujoco_engine import make_stepper
from pghrl_jax.envs.scene import DEFAULT_SCENE, contact_layout, load_mj_model
from pghrl_jax.types import RewardInputs

# (inputs, params) -> (reward, metrics); params are the episode's info["params"] (a variant as data).
RewardFn = Callable[[RewardInputs, Any], tuple[jax.Array, dict[str, jax.Array]]]

ARM_JOINTS = tuple(f"joint_{i}" for i in range(1, 7))
FINGER_JOINTS = tuple(f"finger_joint_{i}" for i in range(1, 4))
FINGER_CLOSED = 1.2  # Kinova's "close" angle (rad)


# fold_in tags of the streams added after the pose draws, so those keep their keys.
_PHYSICS_STREAM, _OBS_NOISE_STREAM = 1, 2


def _yaw_quat(yaw: jax.Array) -> jax.Array:
    return jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)])


def _potential(reward_metrics: dict) -> jax.Array:
    """The reward's shaping potential, handed back as the next step's prev_potential (a reward
    without potential-based shaping has none: 0)."""
    return jnp.asarray(reward_metrics.get("potential", 0.0), jnp.float32)


def _wrap_angle(a: jax.Array) -> jax.Array:
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


class MicoGraspEnv(Env):
    """One MICO arm, one cube, one task. Actions in [-1, 1]^9: 6 arm joint velocities and 3
    finger velocities, as fractions of each joint's speed limit (>0 closes a finger)."""

    # The mjx.Data fields beyond the physics state and the contacts that `finish` (observation,
    # reward, termination) and the scripted expert read: all that MuJoCo's C engine hands back.
    DERIVED_FIELDS_READ = ("xpos", "xmat", "site_xpos")

    def __init__(
        self,
        config: EnvConfig,
        reward_fn: RewardFn,
        default_params: Any = None,
        scene: Path = DEFAULT_SCENE,
    ):
        self.config = config
        self.reward_fn = reward_fn
        self._default_params = {} if default_params is None else default_params
        self.scene = Path(scene).resolve()  # the MJCF file (`envs.scene`)
        m = load_mj_model(config.sim_dt, self.scene)
        self.mj_model = m
        # On this process's device: MJX defaults to jax.devices()[0], process 0's in a multi-process run.
        self.mjx_model = mjx.put_model(m, impl="jax", device=jax.local_devices()[0])
        self.contacts = contact_layout(self.scene, config.sim_dt)
        name = lambda t, n: mujoco.mj_name2id(m, t, n)
        self._obj_body = name(mujoco.mjtObj.mjOBJ_BODY, "object")
        self._grasp_site = name(mujoco.mjtObj.mjOBJ_SITE, "grasp_point")
        jid = [name(mujoco.mjtObj.mjOBJ_JOINT, j) for j in ARM_JOINTS + FINGER_JOINTS]
        self._act_qadr = np.array([m.jnt_qposadr[j] for j in jid])
        self._act_vadr = np.array([m.jnt_dofadr[j] for j in jid])
        obj_joint = name(mujoco.mjtObj.mjOBJ_JOINT, "object_free")
        self._obj_qadr = int(m.jnt_qposadr[obj_joint])
        self._obj_vadr = int(m.jnt_dofadr[obj_joint])
        # Actuator i drives joint jid[i]: check, since the control code relies on it.
        for i, j in enumerate(jid):
            if m.actuator_trnid[i, 0] != j:
                raise ValueError(
                    f"actuator {i} does not drive joint {ARM_JOINTS + FINGER_JOINTS}[{i}]"
                )
        self._ctrl_lo = jnp.asarray(m.actuator_ctrlrange[:, 0], jnp.float32)
        self._ctrl_hi = jnp.asarray(m.actuator_ctrlrange[:, 1], jnp.float32)
        speed = np.array(list(config.arm_speed) + [config.finger_speed] * 3, np.float32)
        self._max_delta = jnp.asarray(speed * config.ctrl_dt)
        self._max_lead = jnp.asarray(
            [config.arm_max_lead] * 6 + [config.finger_max_lead] * 3, jnp.float32
        )
        self._ready = jnp.asarray(READY_ARM_POSE, jnp.float32)
        # What an episode's model changes, and the nominal cube it re-scales (constant density).
        self.episode_spec = EpisodeModelSpec.from_model(m, config, self._act_vadr)
        self._data0 = mjx.make_data(self.mjx_model, device=jax.local_devices()[0])
        self._cap = self.contact_cap()
        self._qpos0 = jnp.asarray(m.qpos0, jnp.float32)
        self._obs_size = int(self._observe_size())

    # ----------------------------------------------------------------- interface
    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return 9

    @property
    def episode_length(self) -> int:
        return self.config.horizon

    @property
    def default_params(self) -> Any:
        return self._default_params

    def contact_cap(self) -> ContactCap | None:
        """The solver's contact cap of ``config.max_contacts`` on this env's model (None: off)."""
        k = self.config.max_contacts
        return (
            None if k is None else ContactCap.build(self.mjx_model, self._data0, self.contacts, k)
        )

    @property
    def _obj_geom(self) -> int:
        return self.episode_spec.cube_geom

    # ----------------------------------------------------------------- model per env
    def model_for(self, info: dict) -> mjx.Model:
        """The MJX model of this episode (``info`` from ``reset``; a size-only ``info``: nominal
        physics): ``episode_model.episode_model_fields`` written into the scene's."""
        return self.mjx_model.replace(
            **episode_model_fields(self.mjx_model, self.episode_spec, info)
        )

    # ----------------------------------------------------------------- reset
    def sample_cube_half(self, rng: jax.Array, episode: jax.Array | None = None) -> jax.Array:
        """Half the cube side: fixed, one of the choices (drawn, or episode number mod the number of
        choices for numbered evaluation episodes: equal counts per size), or drawn from the range."""
        c = self.config
        if c.fixed_cube_side is not None:
            return jnp.asarray(c.fixed_cube_side / 2, jnp.float32)
        if c.cube_side_choices is not None:
            choices = jnp.asarray(c.cube_side_choices, jnp.float32)
            n = len(c.cube_side_choices)
            index = (
                jax.random.randint(rng, (), 0, n) if episode is None else jnp.asarray(episode) % n
            )
            return choices[index] / 2
        lo, hi = c.cube_side_rel_range
        return c.cube_side * (1.0 + jax.random.uniform(rng, (), minval=lo, maxval=hi)) / 2

    def sample_physics(
        self, rng: jax.Array, level: jax.Array | None = None, episode: jax.Array | None = None
    ) -> dict:
        """This episode's physics scales: `episode_model.sample_physics` of this config."""
        return sample_physics(self.config, rng, level, episode)

    def _episode_physics(self, physics: dict | None) -> dict:
        """The scales ``reset_to`` stores: `episode_model.episode_physics` of this config."""
        return episode_physics(self.config, physics)

    def reset(self, rng: jax.Array, params: Any = None) -> State:
        return self._reset(rng, None, params)

    def reset_episode(self, rng: jax.Array, episode: jax.Array, params: Any = None) -> State:
        return self._reset(rng, episode, params)

    def next_episode(self, rng: jax.Array, params: Any, last: State) -> State:
        """With the physics curriculum on, the next episode's level is the last one's, raised by
        1 / physics_curriculum_successes when it ended in success; else a plain reset."""
        c = self.config
        if not c.curriculum:
            return self.reset(rng, params)
        step = last.metrics["success"] / c.physics_curriculum_successes
        level = jnp.minimum(last.info["curriculum_level"] + step, 1.0)
        return self._reset(rng, None, params, level)

    def _reset(
        self,
        rng: jax.Array,
        episode: jax.Array | None,
        params: Any = None,
        level: jax.Array | None = None,
    ) -> State:
        c = self.config
        if c.curriculum and level is None:
            level = jnp.zeros((), jnp.float32)  # a fresh env starts the curriculum
        physics = None  # nominal, unless the config scales physics
        if c.scales_physics:
            physics = self.sample_physics(jax.random.fold_in(rng, _PHYSICS_STREAM), level, episode)
        rng, k_size, k_xy, k_yaw, k_arm, k_fing, k_tgt, k_tgt2 = jax.random.split(rng, 8)
        half = self.sample_cube_half(k_size, episode)
        center = jnp.asarray(c.cube_region_center)
        xy = center + jax.random.uniform(
            k_xy,
            (2,),
            minval=-jnp.asarray(c.cube_region_half),
            maxval=jnp.asarray(c.cube_region_half),
        )
        yaw = jax.random.uniform(k_yaw, (), minval=0.0, maxval=2 * jnp.pi)
        arm = self._ready + jax.random.uniform(
            k_arm, (6,), minval=-c.arm_start_noise, maxval=c.arm_start_noise
        )
        fingers = c.finger_start + jax.random.uniform(k_fing, (3,), minval=0.0, maxval=0.05)
        obj_pos = jnp.concatenate([xy, half[None]])
        target_pos, target_yaw = self._sample_target(k_tgt, k_tgt2, obj_pos, half, yaw)
        return self.reset_to(
            rng, half, obj_pos, yaw, arm, fingers, target_pos, target_yaw, params, physics, level
        )

    def reset_to(
        self,
        rng,
        cube_half,
        obj_pos,
        obj_yaw,
        arm,
        fingers,
        target_pos,
        target_yaw,
        params: Any = None,
        physics: dict | None = None,
        curriculum_level: jax.Array | None = None,
    ) -> State:
        """An episode start from explicit values (scripted tests, demos); `reset` samples them.
        ``physics``: scales by ``episode_model.NOMINAL_PHYSICS``' keys, each 1 unless given.
        ``curriculum_level`` (with the physics curriculum on; None: 1, the full noise)."""
        half, yaw = jnp.asarray(cube_half, jnp.float32), jnp.asarray(obj_yaw, jnp.float32)
        obj_pos = jnp.asarray(obj_pos, jnp.float32)
        target_pos = jnp.asarray(target_pos, jnp.float32)
        target_yaw = jnp.asarray(target_yaw, jnp.float32)
        qpos = self._qpos0.at[self._act_qadr].set(jnp.concatenate([arm, fingers]))
        qpos = qpos.at[self._obj_qadr : self._obj_qadr + 3].set(obj_pos)
        qpos = qpos.at[self._obj_qadr + 3 : self._obj_qadr + 7].set(_yaw_quat(yaw))
        data = self._data0.replace(
            qpos=qpos,
            ctrl=qpos[self._act_qadr],
            mocap_pos=self._data0.mocap_pos.at[0].set(target_pos),
            mocap_quat=self._data0.mocap_quat.at[0].set(_yaw_quat(target_yaw)),
        )
        # Kinematics only: the observation needs poses, not dynamics, and the first mjx.step
        # recomputes collisions and forces. Compiling and running a full mjx.forward here would
        # cost as much again as a control step's substeps, since the auto-reset runs every step.
        # Contact slots of the fresh data are marked as separated (nothing touches at a start).
        data = mjx.kinematics(self.model_for({"cube_half": half}), data)
        data = data.tree_replace({"_impl.contact.dist": jnp.ones_like(data._impl.contact.dist)})
        info = {
            "rng": rng,
            "step": jnp.zeros((), jnp.int32),
            "truncated": jnp.zeros(()),
            "invalid": jnp.zeros(()),
            "cube_half": half,
            "target_pos": target_pos,
            "target_yaw": target_yaw,
            "held_steps": jnp.zeros((), jnp.int32),
            "lifted_ever": jnp.zeros(()),
            "q_vew_sum": jnp.zeros(()),
            "q_vew_count": jnp.zeros(()),
            "reward_potential": jnp.zeros(()),
            "params": self._default_params if params is None else params,
            "physics": self._episode_physics(physics),
        }
        if self.config.curriculum:  # a key only then: other programs keep their pytrees
            level = 1.0 if curriculum_level is None else curriculum_level
            info["curriculum_level"] = jnp.asarray(level, jnp.float32)
        if self._cap is not None:  # likewise: steps at which the contact cap was full
            info["cap_full_steps"] = jnp.zeros((), jnp.int32)
        obs, reward_inputs, metrics = self._evaluate(data, info, jnp.zeros(9), touching=False)
        _, reward_metrics = self.reward_fn(reward_inputs, info["params"])
        info["reward_potential"] = _potential(
            reward_metrics
        )  # Phi(s_0): no one-off first-step bonus
        metrics = self._finish_metrics(
            metrics, info, reward_metrics, jnp.zeros(()), jnp.array(False)
        )
        if self._cap is not None:
            metrics["contact_cap_full"] = jnp.zeros((), jnp.float32)
        # Same pytree as step's metrics (lax.scan needs it), zeroed: no transition happened yet.
        metrics = {k: jnp.zeros_like(v) for k, v in metrics.items()}
        return State(data, obs, jnp.zeros(()), jnp.zeros(()), metrics, info)

    def _sample_target(self, k1, k2, obj_pos, half, yaw):
        c = self.config
        if c.task == "lift":
            pos = obj_pos.at[2].set(half + c.lift_height)
            return pos, yaw
        if c.task == "relocate":
            r = jax.random.uniform(k1, (), minval=c.relocate_radius[0], maxval=c.relocate_radius[1])
            ang, height = jax.random.uniform(k2, (2,)) * jnp.array([2 * jnp.pi, 1.0])
            h = c.relocate_height[0] + height * (c.relocate_height[1] - c.relocate_height[0])
            xy = obj_pos[:2] + r * jnp.array([jnp.cos(ang), jnp.sin(ang)])
            return jnp.concatenate([xy, (half + h)[None]]), yaw
        # align: rotate by 90..180 deg either way, in place.
        lo, hi = np.deg2rad(c.align_delta_deg)
        delta = jax.random.uniform(k1, (), minval=lo, maxval=hi)
        sign = jnp.where(jax.random.bernoulli(k2), 1.0, -1.0)
        return obj_pos, _wrap_angle(yaw + sign * delta)

    # ----------------------------------------------------------------- step
    def step(self, state: State, action: jax.Array) -> State:
        data, action, bad_in = self.control(state, action)
        data = self.substeps(self.model_for(state.info), data)
        return self.finish(state, data, action, bad_in)

    def control(self, state: State, action: jax.Array) -> tuple[mjx.Data, jax.Array, jax.Array]:
        """The clean action and the data with its servo targets set; ``bad_in`` flags a
        non-finite state, replaced by the start pose."""
        self.check_action(action)
        action = jnp.where(jnp.isfinite(action), jnp.clip(action, -1.0, 1.0), 0.0)
        data = state.data
        # Never run physics on non-finite numbers (an env flagged invalid that is stepped again,
        # as in evaluation without auto-reset): MJX's iterative collision and solver loops are
        # not guaranteed to terminate quickly on NaN. Such an env stays flagged invalid.
        bad_in = ~(
            jnp.all(jnp.isfinite(data.qpos))
            & jnp.all(jnp.isfinite(data.qvel))
            & jnp.all(jnp.isfinite(data.ctrl))
        )
        data = data.replace(
            qpos=jnp.where(bad_in, self._qpos0, data.qpos),
            qvel=jnp.where(bad_in, 0.0, data.qvel),
            ctrl=jnp.where(bad_in, self._qpos0[self._act_qadr], data.ctrl),
            qacc_warmstart=jnp.where(bad_in, 0.0, data.qacc_warmstart),
        )
        q = data.qpos[self._act_qadr]
        target = data.ctrl + action * self._max_delta
        target = jnp.clip(target, q - self._max_lead, q + self._max_lead)
        target = jnp.clip(target, self._ctrl_lo, self._ctrl_hi)
        return data.replace(ctrl=target), action, bad_in

    def substeps(self, model: mjx.Model, data: mjx.Data) -> mjx.Data:
        """One control step's MJX substeps (`envs.mujoco_engine` runs MuJoCo's C engine's)."""
        if self._cap is not None:
            return self._cap.substeps(model, data, self.config.n_substeps)
        return jax.lax.fori_loop(0, self.config.n_substeps, lambda _, d: mjx.step(model, d), data)

    def finish(self, state: State, data: mjx.Data, action: jax.Array, bad_in: jax.Array) -> State:
        """Observation, reward, metrics and termination of the data ``substeps`` reached."""
        c = self.config
        invalid = ~(jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel)))
        invalid = invalid | jnp.any(jnp.abs(data.qvel) > c.max_abs_qvel) | bad_in

        info = dict(state.info)
        info["step"] = state.info["step"] + 1
        obs, reward_inputs, metrics = self._evaluate(data, info, action)
        reward, reward_metrics = self.reward_fn(reward_inputs, info["params"])
        info["reward_potential"] = _potential(reward_metrics)

        obj_pos = data.xpos[self._obj_body]
        out_of_bounds = (
            (jnp.linalg.norm(obj_pos[:2] - jnp.asarray(c.cube_region_center)) > 0.6)
            | (obj_pos[2] < -0.05)
            | (obj_pos[2] > 1.0)
        )
        terminated = out_of_bounds | invalid
        truncated = (info["step"] >= self.episode_length) & ~terminated
        done = (terminated | truncated).astype(jnp.float32)

        metrics = self._finish_metrics(metrics, info, reward_metrics, reward, out_of_bounds)
        if self._cap is not None:
            metrics["contact_cap_full"] = self._count_cap_full(data, info)
        # Non-finite physics: finite placeholders everywhere, flagged for the trainer.
        clean = lambda x: jnp.where(invalid, jnp.zeros_like(x), x)
        obs = clean(obs)
        reward = clean(jnp.asarray(reward, jnp.float32))
        metrics = {k: clean(v) for k, v in metrics.items()}
        metrics["nan_resets"] = invalid.astype(jnp.float32)
        # The side is the episode's setting, not physics: kept, so an invalid episode still counts
        # under its cube size.
        metrics["cube_side"] = 2 * info["cube_half"]
        info["truncated"] = truncated.astype(jnp.float32)
        info["invalid"] = invalid.astype(jnp.float32)
        return State(data, obs, reward, done, metrics, info)

    def _count_cap_full(self, data: mjx.Data, info: dict) -> jax.Array:
        """The fraction of the episode's steps so far that ended with every contact the cap keeps
        touching, so that a touching one may have been left out (in the C engine, which has no
        cap: the steps at which such a cap would have been full). Counted in ``info``."""
        touching = jnp.sum(data._impl.contact.dist < ACTIVE_DISTANCE)
        info["cap_full_steps"] = info["cap_full_steps"] + (touching >= self._cap.k)
        return info["cap_full_steps"] / jnp.maximum(info["step"], 1).astype(jnp.float32)

    def batched_stepper(self, physics: str):
        """Something whose ``step(states, actions)`` advances a batch as ``jax.vmap(self.step)``
        does, with ``physics`` "mjx" or "mujoco" (MuJoCo's C engine on the host)."""
        return make_stepper(self, physics)

    @staticmethod
    def _finish_metrics(metrics, info, reward_metrics, reward, out_of_bounds):
        """Move cross-step bookkeeping into ``info`` and add the reward's breakdown."""
        metrics = dict(metrics)
        for key in ("held_steps", "lifted_ever", "q_vew_sum", "q_vew_count"):
            info[key] = metrics.pop("_" + key)
        metrics.update({k: jnp.asarray(v, jnp.float32) for k, v in reward_metrics.items()})
        metrics["reward"] = jnp.asarray(reward, jnp.float32)
        metrics["out_of_bounds"] = jnp.asarray(out_of_bounds, jnp.float32)
        metrics["nan_resets"] = jnp.zeros((), jnp.float32)
        if "curriculum_level" in info:  # the training log's mean level at episode ends
            metrics["curriculum_level"] = info["curriculum_level"]
        return metrics

    # ----------------------------------------------------------------- observe
    def _observe_size(self) -> int:
        state = jax.eval_shape(self.reset, jax.random.PRNGKey(0))
        return state.obs.shape[-1]

    def _evaluate(self, data: mjx.Data, info: dict, action: jax.Array, touching: bool = True):
        """Observation, reward inputs and task metrics of one physics state."""
        c = self.config
        half = info["cube_half"]
        obj_pos = data.xpos[self._obj_body]
        obj_rot = data.xmat[self._obj_body]
        obj_vel = data.qvel[self._obj_vadr : self._obj_vadr + 3]
        grasp_pt = data.site_xpos[self._grasp_site]
        q = data.qpos[self._act_qadr]
        qd = data.qvel[self._act_vadr]
        fingers = q[6:9]

        summary, per_geom_touch = self.contacts.summarize(data)
        # Once per env step: the reward reads this (RewardInputs.quality). A reset, where nothing
        # touches (its contact slots are marked separated), skips the SVD: the result is all zero.
        quality = (
            gq.grasp_quality(
                summary.pos,
                summary.frame,
                summary.active,
                obj_pos,
                half,
                rank_rtol=c.grasp_rank_rtol,
            )
            if touching
            else gq.no_contact_quality()
        )

        # Lowest point of the (possibly tilted) box above the table.
        bottom = obj_pos[2] - half * jnp.sum(jnp.abs(obj_rot[2, :]))
        on_table = summary.object_table
        hand_touch = jnp.any(summary.active)
        lifted = (bottom > 0.01) & ~on_table
        held = hand_touch & ~on_table & (bottom > 0.005)
        held_steps = jnp.where(held, info["held_steps"] + 1, 0)
        lifted_ever = jnp.maximum(info["lifted_ever"], (bottom > 0.02).astype(jnp.float32))
        dropped = (lifted_ever > 0) & on_table

        dist = jnp.linalg.norm(obj_pos - grasp_pt)
        height_error = jnp.abs(bottom - c.lift_height)
        position_error = jnp.linalg.norm(obj_pos - info["target_pos"])
        yaw = jnp.arctan2(obj_rot[1, 0], obj_rot[0, 0])
        yaw_error = jnp.abs(_wrap_angle(yaw - info["target_yaw"]))
        yaw_error_deg = jnp.rad2deg(yaw_error)
        hold_ok = held_steps >= c.strict_hold_steps
        if c.task == "lift":
            task_error, task_error_metric, scale = height_error, height_error, c.lift_height
            success = (height_error < c.lift_success_error) & ~on_table
            strict = (height_error < c.lift_strict_error) & hold_ok
        elif c.task == "relocate":
            task_error, task_error_metric, scale = (
                position_error,
                position_error,
                c.relocate_radius[1] + 0.1,
            )
            success = position_error < c.relocate_success_error
            strict = position_error < c.relocate_strict_error
        else:
            task_error, task_error_metric, scale = yaw_error, yaw_error_deg, jnp.pi
            success = yaw_error_deg < c.align_success_deg
            strict = yaw_error_deg < c.align_strict_deg

        q_vew = quality.q_vew
        grasping = (dist < 0.05) & quality.graspable & (q_vew > 0)
        q_vew_sum = info["q_vew_sum"] + jnp.where(grasping, q_vew, 0.0)
        q_vew_count = info["q_vew_count"] + grasping.astype(jnp.float32)

        reward_inputs = RewardInputs(
            dist_obj_hand=dist,
            finger_angles=fingers,
            finger_open=jnp.asarray(c.finger_start, jnp.float32),
            finger_closed=jnp.asarray(FINGER_CLOSED, jnp.float32),
            finger_action=action[6:9],
            contacts=summary,
            object_center=obj_pos,
            object_half_side=half,
            task_error=task_error,
            task_error_scale=jnp.asarray(scale, jnp.float32),
            lifted=lifted,
            quality=quality,
            prev_potential=info["reward_potential"],
        )

        rel_yaw = _wrap_angle(info["target_yaw"] - yaw)
        t_frac = info["step"].astype(jnp.float32) / self.episode_length
        obs = jnp.concatenate(
            [
                q[:6] - self._ready,
                fingers,
                0.1 * qd,
                grasp_pt,
                obj_pos,
                obj_pos - grasp_pt,
                obj_rot[:, :2].reshape(-1),
                obj_vel,
                info["target_pos"],
                info["target_pos"] - obj_pos,
                jnp.array([jnp.sin(rel_yaw), jnp.cos(rel_yaw)]),
                per_geom_touch,
                t_frac[None],
            ]
        ).astype(jnp.float32)
        if c.obs_noise_std > 0:  # a Python branch: without noise the program stays as it was
            # Its own stream of the episode's key and step, never shared with physics or reward.
            stream = jax.random.fold_in(info["rng"], _OBS_NOISE_STREAM)
            key = jax.random.fold_in(stream, info["step"])
            std = c.obs_noise_std * info["curriculum_level"] if c.curriculum else c.obs_noise_std
            obs = obs + std * jax.random.normal(key, obs.shape, jnp.float32)

        f = lambda x: jnp.asarray(x, jnp.float32)
        metrics = {
            "success": f(success),
            "success_strict": f(strict),
            "task_error": f(task_error_metric),
            "height_error": f(height_error),
            "position_error": f(position_error),
            "yaw_error_deg": f(yaw_error_deg),
            "dist_obj_hand": f(dist),
            "q_vew": f(q_vew),
            # Mean Q_vew over the episode's grasping steps so far (0 with grasp_steps = 0).
            "q_vew_grasp_mean": q_vew_sum / jnp.maximum(q_vew_count, 1.0),
            "grasp_steps": q_vew_count,
            "graspable": f(quality.graspable),
            "n_contacts": f(quality.n_contacts),
            "grasp_rank": f(quality.rank),
            "isotropy": f(quality.isotropy),
            "lifted": f(lifted),
            "held": f(held),
            "dropped": f(dropped),
            "object_table": f(on_table),
            "finger_finger": f(summary.finger_finger),
            "hand_table": f(summary.hand_table),
            "object_height": f(bottom),
            "cube_side": f(2 * half),
            "_held_steps": held_steps,
            "_lifted_ever": lifted_ever,
            "_q_vew_sum": q_vew_sum,
            "_q_vew_count": q_vew_count,
        }
        return obs, reward_inputs, metrics
