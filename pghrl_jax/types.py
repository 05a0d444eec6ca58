"""Data passed across layer boundaries: what an env hands to a reward function.

The env computes these from physics; rewards read them and nothing else, so reward code never
touches MJX and env code never knows which reward variant runs.
"""

from __future__ import annotations

import jax
from flax import struct

from pghrl_jax.grasp_quality import GraspQuality


@struct.dataclass
class ContactSummary:
    """Hand-object contacts in fixed-size padded arrays (one row per candidate contact slot).

    Slots whose ``active`` is False hold stale geometry and zero force and must be ignored.
    """

    pos: jax.Array  # (m, 3) world contact points
    frame: jax.Array  # (m, 3, 3) rows: normal (from hand geom into the object), tangent, tangent
    force: jax.Array  # (m, 3) contact force in the contact frame (normal, tangent, tangent), N
    active: jax.Array  # (m,) bool: penetrating or within the contact margin, and on the object
    finger_finger: jax.Array  # () bool: any finger link touches another finger's link
    object_table: jax.Array  # () bool: the object touches the table
    hand_table: jax.Array  # () bool: a hand geom (palm or finger) touches the table


@struct.dataclass
class RewardInputs:
    """Everything a reward variant may look at for one env and one control step."""

    dist_obj_hand: jax.Array  # () m, grasp point H_xyz to object centre
    finger_angles: jax.Array  # (3,) rad, proximal finger joints
    finger_open: jax.Array  # () rad, the "open" finger angle (pre-shape)
    finger_closed: jax.Array  # () rad, the finger angle treated as fully closed
    finger_action: jax.Array  # (3,) in [-1, 1], >0 closes
    contacts: ContactSummary
    object_center: jax.Array  # (3,) world
    object_half_side: jax.Array  # () m, length scale for grasp-matrix torque rows
    task_error: jax.Array  # () task error: m (lift height, relocate position) or rad (align yaw)
    task_error_scale: jax.Array  # () error at which the task term reaches zero (m or rad)
    lifted: jax.Array  # () bool: object bottom above the table by a clear margin
    # grasp_quality(contacts ...), computed once per step by the env (which reports it as task
    # metrics too); rewards read it instead of recomputing the SVD.
    quality: GraspQuality
    # The reward's potential at the previous step (its metrics["potential"], handed back by the
    # env; at an episode start the start state's own). 0 for variants without potential terms.
    prev_potential: jax.Array
