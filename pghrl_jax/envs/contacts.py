"""Contact slots of the MICO scene, decoded from MJX data into a `ContactSummary`.

MJX computes a fixed list of contact slots (one block per declared <pair>), in an order fixed at
compile time. `ContactLayout` reads that order once from the model and then picks out, with
static index arrays, the hand-object slots (for the grasp matrix), the finger-finger slots and
the table slots. Forces are decoded from the pyramidal-cone constraint forces exactly as
`mujoco.mjx._src.support.contact_force` does, but vectorised over the chosen slots.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from pghrl_jax.types import ContactSummary

HAND_GEOMS = (
    "palm",
    "finger_prox_1",
    "finger_prox_2",
    "finger_prox_3",
    "finger_dist_1",
    "finger_dist_2",
    "finger_dist_3",
)
FINGER_GEOMS = HAND_GEOMS[1:]
# A contact counts as real when its signed distance is below this (m): penetrating, or within
# 1 mm, which the solver already treats as touching with MuJoCo's default solimp.
ACTIVE_DISTANCE = 1e-3


def hand_piece(name: str | None) -> tuple[str, int] | None:
    """(hand geom, k) of a collision geom named ``<hand geom>`` (k = 0) or ``<hand geom>_<k>``
    (the k-th collision sphere of a finger segment); None for any other geom."""
    if name in HAND_GEOMS:
        return name, 0
    base, _, k = (name or "").rpartition("_")
    return (base, int(k)) if base in HAND_GEOMS and k.isdigit() else None


def hand_geom_index(name: str | None) -> int | None:
    """The HAND_GEOMS index a geom counts as (see `hand_piece`); None for any other geom."""
    piece = hand_piece(name)
    return None if piece is None else HAND_GEOMS.index(piece[0])


@dataclasses.dataclass(frozen=True)
class ContactLayout:
    """Static slot indices, computed once from a compiled model."""

    hand_object: np.ndarray  # slot ids, hand geom vs object
    hand_object_geom: np.ndarray  # the hand geom (index into HAND_GEOMS) of each of those
    hand_object_sign: np.ndarray  # +1 where MJX's normal already points hand -> object
    finger_finger: np.ndarray
    object_table: np.ndarray
    hand_table: np.ndarray
    efc_rows: np.ndarray  # (nslot, 4) pyramid rows of each slot (condim 3)
    all_condim3: bool
    geom: np.ndarray  # (nslot, 2) each slot's geom pair, in MJX's order

    @classmethod
    def from_model(cls, m: mujoco.MjModel, mx: mjx.Model) -> ContactLayout:
        """The layout of ``mx``'s slots. Which geoms each slot holds is set when MJX's collision
        is traced; a program returning only that is all but empty once compiled (about 1 s on a
        CPU, against 20 s for the mjx.forward this once compiled). ``make_data`` already holds
        the slots' condims and constraint rows. tests/test_env.py checks all three against a
        full mjx.forward."""
        d = mjx.make_data(mx, device=jax.local_devices()[0])
        geom = np.asarray(jax.jit(lambda mx, d: mjx.collision(mx, d)._impl.contact.geom)(mx, d))
        return cls.from_slots(
            m, geom, np.asarray(d._impl.contact.dim), np.asarray(d._impl.contact.efc_address)
        )

    @classmethod
    def from_slots(
        cls, m: mujoco.MjModel, geom: np.ndarray, dim: np.ndarray, efc_address: np.ndarray
    ) -> ContactLayout:
        """The layout from each slot's geom pair (nslot, 2), condim and first constraint row."""
        gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
        obj, table = gid("object"), gid("table")
        index = {
            g: hand_geom_index(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g))
            for g in range(m.ngeom)
        }
        hand_ids = {g: i for g, i in index.items() if i is not None}
        finger_ids = {g for g, i in hand_ids.items() if i > 0}
        ho, ho_geom, ho_sign, ff, ot, ht = [], [], [], [], [], []
        for slot, (g0, g1) in enumerate(geom):
            pair = {int(g0), int(g1)}
            if obj in pair and (pair - {obj}) & set(hand_ids):
                hand = (pair - {obj}).pop()
                ho.append(slot)
                ho_geom.append(hand_ids[hand])
                ho_sign.append(1.0 if int(g0) == hand else -1.0)
            elif pair <= finger_ids and len(pair) == 2:
                ff.append(slot)
            elif pair == {obj, table}:
                ot.append(slot)
            elif table in pair and (pair - {table}) & set(hand_ids):
                ht.append(slot)
        if not ho or not ot:
            raise ValueError("scene has no hand-object or object-table contact pairs")
        rows = efc_address[:, None] + np.arange(4)[None]
        return cls(
            hand_object=np.array(ho),
            hand_object_geom=np.array(ho_geom),
            hand_object_sign=np.array(ho_sign, dtype=np.float32),
            finger_finger=np.array(ff, dtype=int),
            object_table=np.array(ot),
            hand_table=np.array(ht, dtype=int),
            efc_rows=rows,
            all_condim3=bool(np.all(dim == 3)),
            geom=np.asarray(geom, np.int32),
        )

    def forces(self, d: mjx.Data) -> jax.Array:
        """(nslot, 3) contact forces in each slot's contact frame (normal, t1, t2), N."""
        c = d._impl.contact
        pyr = d._impl.efc_force[self.efc_rows]  # (nslot, 4)
        normal = pyr.sum(-1)
        t1 = (pyr[:, 0] - pyr[:, 1]) * c.friction[:, 0]
        t2 = (pyr[:, 2] - pyr[:, 3]) * c.friction[:, 1]
        valid = jnp.asarray(self.efc_rows[:, 0] >= 0)
        return jnp.stack([normal, t1, t2], -1) * valid[:, None]

    def summarize(self, d: mjx.Data) -> tuple[ContactSummary, jax.Array]:
        """The reward-facing summary, and per hand-geom contact flags (for observations)."""
        c = d._impl.contact
        touching = c.dist < ACTIVE_DISTANCE
        force = self.forces(d)
        ho = self.hand_object
        frame, ho_force = object_side(c.frame[ho], force[ho], jnp.asarray(self.hand_object_sign))
        active = touching[ho]
        summary = ContactSummary(
            pos=c.pos[ho],
            frame=frame,
            force=ho_force,
            active=active,
            finger_finger=jnp.any(touching[self.finger_finger])
            if len(self.finger_finger)
            else jnp.array(False),
            object_table=jnp.any(touching[self.object_table]),
            hand_table=jnp.any(touching[self.hand_table])
            if len(self.hand_table)
            else jnp.array(False),
        )
        per_geom = (
            jnp.zeros(len(HAND_GEOMS))
            .at[jnp.asarray(self.hand_object_geom)]
            .max(active.astype(jnp.float32))
        )
        return summary, per_geom


def object_side(frame: jax.Array, force: jax.Array, sign: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Contact frames and forces as the object sees them, whichever geom MuJoCo put first.

    MuJoCo's frame normal points from geom1 to geom2 and ``force`` (normal, t1, t2) acts on geom2.
    Where the object is geom1 (``sign = -1``) the force on it is ``-frame.T @ force``; flipping the
    normal and the first tangent (the frame stays right-handed) turns that into
    ``frame'.T @ (f_n, f_t1, -f_t2)``. Either way the result has the normal from the hand into the
    object and ``frame.T @ force`` = the world force on the object.
    """
    ones = jnp.ones_like(sign)
    frame = frame * jnp.stack([sign, sign, ones], -1)[:, :, None]
    force = force * jnp.stack([ones, ones, sign], -1)
    return frame, force
