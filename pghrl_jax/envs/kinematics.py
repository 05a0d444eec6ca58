"""Inverse kinematics on CPU MuJoCo for start poses and scripted controllers (not traced)."""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.optimize import least_squares

ARM_BOUNDS = (
    (-2 * np.pi, 2 * np.pi),
    (0.8727, 5.4105),
    (0.6109, 5.6723),
    (-2 * np.pi, 2 * np.pi),
    (-2 * np.pi, 2 * np.pi),
    (-2 * np.pi, 2 * np.pi),
)


def grasp_point_pose(m: mujoco.MjModel, q_arm: np.ndarray, fingers: float = 0.2):
    """World position of the `grasp_point` site and the hand's z axis at arm angles q_arm."""
    d = mujoco.MjData(m)
    d.qpos[:6] = q_arm
    d.qpos[6:9] = fingers
    mujoco.mj_kinematics(m, d)
    hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand")
    return d.site("grasp_point").xpos.copy(), d.xmat[hand].reshape(3, 3).copy()


def solve_hand_down(
    m: mujoco.MjModel, target: np.ndarray, q_init: np.ndarray, hand_yaw: float | None = None
) -> np.ndarray:
    """Arm angles putting the grasp point at `target` with the fingers pointing straight down.

    `hand_yaw` (rad), if given, also fixes the direction of the hand's x axis in the table plane.
    Raises RuntimeError when the residual exceeds 1 mm (target out of reach).
    """
    lo, hi = np.array(ARM_BOUNDS).T

    def residual(q):
        p, r = grasp_point_pose(m, q)
        res = [100 * (p - target), r[:, 2] - np.array([0.0, 0.0, 1.0])]
        if hand_yaw is not None:
            res.append(r[:2, 0] - np.array([np.cos(hand_yaw), np.sin(hand_yaw)]))
        return np.concatenate(res)

    sol = least_squares(
        residual, np.clip(q_init, lo + 1e-3, hi - 1e-3), bounds=(lo, hi), xtol=1e-12, ftol=1e-12
    )
    p, _ = grasp_point_pose(m, sol.x)
    if np.linalg.norm(p - target) > 1e-3:
        raise RuntimeError(f"IK did not reach {target} (error {np.linalg.norm(p - target):.4f} m)")
    return sol.x
