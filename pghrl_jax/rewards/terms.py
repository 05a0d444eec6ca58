"""Reward components of the paper (section III), each a pure function with its normalisation.

A term's *own* condition is part of its definition and holds in every variant (the finger-closing
penalty applies only before the pre-grasp distance, paper III.B.2; the task term only while the
object is lifted). The hierarchy (paper III.C, eqs. 5-7) is not here: it lives in the gates
(``gates.py``) that a variant attaches to terms.

Formulas (d = ``dist_obj_hand``, constants in ``RewardConfig``):

- ``p_target = -min(d, d_far) / d_far`` in [-1, 0].
- ``p_finger_close = -[d >= d_grasp] * mean_i clip((theta_i - open) / (closed - open), 0, 1)``
  in [-1, 0]: the mean closure fraction of the three fingers, while the hand is not yet at the
  pre-grasp distance. It reads finger angles (state, in the observation), not the closing
  command, so the penalty lasts exactly as long as the fingers stay closed.
- ``p_finger_contact = -[finger touches finger]`` in {-1, 0}, in every stage (III.B.2 states it
  unconditionally).
- ``r_dist = clip(1 - exp(0.1 / d_grasp - 0.1 / max(d, dist_floor)), 0, 1)`` (eq. 4): the
  exponential ``E(d) = exp(0.1 / d)`` normalised by its value at the stage boundary,
  ``1 - E(d_grasp) / E(d)``. It is 0 at d_grasp (continuous with the lambda gate), 0.39 at 4 cm,
  0.74 at 3 cm, 0.95 at 2 cm, -> 1 as d -> 0, never divides by zero. Min-max normalising E between
  d_grasp and 1 cm instead would give 0.006 at 2 cm: nearly no signal in the whole grasp zone.
- ``r_dist_rest = 1 - r_dist`` in [0, 1] (ours): what r_dist lacks of its full credit. A variant
  that pays it under mu pays the approach in full once the cube is graspable (``pghrl_staged``).
- ``r_graspable = 0.1 * [N(G) != 0]`` (eq. 1).
- ``r_vew = Q / (Q + q_vew_ref)`` in [0, 1) (eqs. 2-3), Q = ``q_vew`` with the torque rows
  divided by ``object_half_side``; saturating, so more contacts help but cannot dominate.
- ``r_task = [lifted] * clip(1 - task_error / task_error_scale, 0, 1)`` in [0, 1] (the paper's
  r_obj_height; position error for relocation, yaw error for alignment). The lifted condition
  (``RewardConfig.task_needs_lift``) is the paper's "lifting stage" and keeps pushing or spinning
  the cube on the table from earning task reward; it is the same in every variant, including
  task_only, and does not depend on the physics gates, so comparisons stay fair.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pghrl_jax.grasp_quality import GraspQuality
from pghrl_jax.rewards.config import RewardConfig
from pghrl_jax.types import RewardInputs

F32 = jnp.float32

TERM_NAMES: tuple[str, ...] = (
    "p_target",
    "p_finger_close",
    "p_finger_contact",
    "r_dist",
    "r_dist_rest",
    "r_graspable",
    "r_vew",
    "r_task",
)


def _f32(x) -> jax.Array:
    return jnp.asarray(x, F32)


def target_penalty(dist, config: RewardConfig) -> jax.Array:
    """p_target: linear in the hand-object distance, saturating at -1 beyond d_far."""
    return -jnp.minimum(_f32(dist), config.d_far) / config.d_far


def finger_closure(finger_angles, finger_open, finger_closed) -> jax.Array:
    """Mean closure fraction of the fingers in [0, 1]: 0 at (or beyond) open, 1 at closed."""
    span = _f32(finger_closed) - _f32(finger_open)
    span = jnp.where(jnp.abs(span) > 1e-6, span, 1.0)
    frac = (_f32(finger_angles) - _f32(finger_open)) / span
    return jnp.mean(jnp.clip(frac, 0.0, 1.0), axis=-1)


def finger_close_penalty(inputs: RewardInputs, config: RewardConfig) -> jax.Array:
    """p_finger_close: closing fingers before the pre-grasp distance (III.B.2)."""
    before_pregrasp = _f32(inputs.dist_obj_hand) >= config.d_grasp
    closure = finger_closure(inputs.finger_angles, inputs.finger_open, inputs.finger_closed)
    return -jnp.where(before_pregrasp, closure, 0.0)


def finger_contact_penalty(inputs: RewardInputs) -> jax.Array:
    """p_finger_contact: -1 while any finger link touches another finger's link."""
    return -_f32(inputs.contacts.finger_finger)


def distance_reward(dist, config: RewardConfig) -> jax.Array:
    """r_dist (eq. 4): ``1 - exp(0.1/d_grasp) / exp(0.1/d)`` clipped to [0, 1]."""
    t = config.dist_temperature
    d = jnp.maximum(_f32(dist), config.dist_floor)
    return jnp.clip(1.0 - jnp.exp(t / config.d_grasp - t / d), 0.0, 1.0)


def graspable_reward(quality: GraspQuality, config: RewardConfig) -> jax.Array:
    """r_graspable (eq. 1): the bonus when the grasp matrix has a nontrivial null space."""
    return config.graspable_bonus * _f32(quality.graspable)


def vew_reward(quality: GraspQuality, config: RewardConfig) -> jax.Array:
    """r_vew (eqs. 2-3): saturating normalisation Q / (Q + Q_ref) of the ellipsoid volume."""
    q = jnp.maximum(_f32(quality.q_vew), 0.0)
    return q / (q + config.q_vew_ref)


def task_progress(task_error, task_error_scale) -> jax.Array:
    """1 at zero error, 0 at (or beyond) ``task_error_scale``, linear in between."""
    scale = jnp.maximum(_f32(task_error_scale), 1e-9)
    return jnp.clip(1.0 - _f32(task_error) / scale, 0.0, 1.0)


def task_reward(inputs: RewardInputs, config: RewardConfig) -> jax.Array:
    """r_task (the paper's r_obj_height): task progress, paid while lifted if so configured."""
    progress = task_progress(inputs.task_error, inputs.task_error_scale)
    if config.task_needs_lift:
        progress = jnp.where(inputs.lifted, progress, 0.0)
    return progress


def compute_terms(
    inputs: RewardInputs, quality: GraspQuality, config: RewardConfig
) -> dict[str, jax.Array]:
    """Every raw (unweighted, ungated) term, keyed by ``TERM_NAMES``, float32 scalars."""
    r_dist = distance_reward(inputs.dist_obj_hand, config)
    return {
        "p_target": target_penalty(inputs.dist_obj_hand, config),
        "p_finger_close": finger_close_penalty(inputs, config),
        "p_finger_contact": finger_contact_penalty(inputs),
        "r_dist": r_dist,
        "r_dist_rest": 1.0 - r_dist,
        "r_graspable": graspable_reward(quality, config),
        "r_vew": vew_reward(quality, config),
        "r_task": task_reward(inputs, config),
    }
