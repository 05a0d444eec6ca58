"""MJX physics that hands its solver only the deepest contacts: `EnvConfig.max_contacts`.

MJX computes every declared <pair>'s contacts at every substep (the scene's 38 slots,
`envs.contacts`) and gives the solver four constraint rows for each, touching or not. Its
``max_contact_points`` custom numeric keeps the K contacts of smallest distance after collision
(`mujoco.mjx._src.collision_driver.collision`), so the solver works on K x 4 contact rows
instead of 38 x 4. While at most K contacts touch, every touching contact is kept and the
physics is the scene's up to float32 rounding (a trained lift grasp touches at most 17 slots at
a time in MJX, 18 in the C engine: docs/research_log.md, 2026-12-25); past K, the shallowest touching contacts are left out. MuJoCo's C engine has no
such cap: it always solves every contact.

The env's data stays in the full slot layout, which `ContactLayout`, resets and the C engine's
contact mapping read. `ContactCap.substeps` copies the state into the capped model's layout,
runs the substeps there and scatters the K contacts, and their constraint rows, back into the
full layout: a slot no contact came back to reads as separated (distance 1 m, no force).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from pghrl_jax.envs.contacts import ContactLayout

NUMERIC = "max_contact_points"  # MJX's name for the cap (a <custom><numeric>)
SEPARATED = 1.0  # m: the distance a slot without a contact reads (as a reset's slots)
ROWS = 4  # constraint rows of a pyramidal condim-3 contact
CONTACT_FIELDS = ("dist", "pos", "frame", "includemargin", "friction", "solref")
CONTACT_FIELDS += ("solreffriction", "solimp", "geom1", "geom2", "geom")


def with_numeric(mx: mjx.Model, name: str, value: float) -> mjx.Model:
    """``mx`` with one more custom numeric (MJX reads them at trace time from these static
    fields); the cheap way to cap a model whose arrays already carry an episode's physics."""
    if name in _numeric_names(mx):
        raise ValueError(f"the model already has a numeric {name!r}")
    names = mx.names
    return mx.replace(
        nnumeric=mx.nnumeric + 1,
        numeric_adr=np.append(mx.numeric_adr, len(mx.numeric_data)).astype(np.int32),
        numeric_data=np.append(mx.numeric_data, float(value)),
        name_numericadr=np.append(mx.name_numericadr, len(names)).astype(np.int32),
        names=names + name.encode() + b"\x00",
    )


def _numeric_names(mx) -> list[str]:
    return [mx.names[a:].split(b"\x00", 1)[0].decode() for a in mx.name_numericadr]


@dataclasses.dataclass(frozen=True, eq=False)  # holds arrays: compared and hashed by identity
class ContactCap:
    """The cap's layouts: the capped data's empty pytree, and where its contacts and constraint
    rows land in the full layout."""

    k: int
    capped0: mjx.Data  # empty data of the capped model (its pytree and shapes)
    full0: mjx.Data  # the env's empty data, its slots separated: what an unfilled slot reads
    shared: tuple[bool, ...]  # per data leaf: the same shape in both layouts (state, kinematics)
    pair_of: np.ndarray  # (ngeom, ngeom): the full layout's pair index of a geom pair, else -1
    pair_first: np.ndarray  # (npairs,): a pair's first slot in the full layout
    pair_slots: np.ndarray  # (npairs,): how many slots it has there
    nslot: int  # slots of the full layout
    lead_rows: int  # constraint rows before the contacts' (joint limits): the same in both

    @classmethod
    def build(cls, mx: mjx.Model, full0: mjx.Data, layout: ContactLayout, k: int) -> ContactCap:
        """The cap at ``k`` contacts for the env model ``mx``, its empty data ``full0`` and its
        slot layout."""
        nslot = len(layout.geom)
        if not isinstance(k, int) or not 1 <= k < nslot:
            raise ValueError(f"max_contacts must be an int in [1, {nslot - 1}], got {k!r}")
        if not layout.all_condim3:
            raise ValueError("max_contacts needs condim-3 contacts everywhere (4 rows each)")
        device = jax.local_devices()[0]  # this process's, as the env places its own data
        capped0 = mjx.make_data(with_numeric(mx, NUMERIC, k), device=device)
        full_leaves = jax.tree_util.tree_leaves(full0)
        capped_leaves = jax.tree_util.tree_leaves(capped0)
        shared = tuple(np.shape(a) == np.shape(b) for a, b in zip(full_leaves, capped_leaves))
        ngeom = mx.ngeom
        pair_of = np.full((ngeom, ngeom), -1, np.int32)
        firsts, counts = [], []
        for slot, (g1, g2) in enumerate(np.asarray(layout.geom)):
            if pair_of[g1, g2] < 0:
                pair_of[g1, g2] = len(firsts)
                firsts.append(slot)
                counts.append(0)
            counts[pair_of[g1, g2]] += 1
        # MJX orders constraint rows equality, friction, limits, contacts: the contacts' last.
        lead = int(np.asarray(full0._impl.contact.efc_address).min())
        for d, n in ((full0, nslot), (capped0, k)):
            rows = lead + ROWS * np.arange(n)
            if not np.array_equal(np.asarray(d._impl.contact.efc_address), rows) or (
                d._impl.efc_force.shape[0] != lead + ROWS * n
            ):
                raise ValueError("the contacts' constraint rows are not the last, 4 a contact")
        full0 = full0.tree_replace(
            {
                "_impl.contact.dist": jnp.full_like(full0._impl.contact.dist, SEPARATED),
                "_impl.contact.geom": jnp.asarray(layout.geom, full0._impl.contact.geom.dtype),
                "_impl.contact.geom1": jnp.asarray(
                    layout.geom[:, 0], full0._impl.contact.geom1.dtype
                ),
                "_impl.contact.geom2": jnp.asarray(
                    layout.geom[:, 1], full0._impl.contact.geom2.dtype
                ),
            }
        )
        return cls(
            k=k,
            capped0=capped0,
            full0=full0,
            shared=shared,
            pair_of=pair_of,
            pair_first=np.array(firsts, np.int32),
            pair_slots=np.array(counts, np.int32),
            nslot=nslot,
            lead_rows=lead,
        )

    def model(self, mx: mjx.Model) -> mjx.Model:
        """``mx`` (an episode's model, full layout) with the cap."""
        return with_numeric(mx, NUMERIC, self.k)

    def substeps(self, mx: mjx.Model, data: mjx.Data, n: int) -> mjx.Data:
        """``n`` MJX steps of ``data`` (full layout) under the episode model ``mx`` with the cap;
        the result in the full layout."""
        capped_mx = self.model(mx)
        step = lambda _, d: mjx.step(capped_mx, d)
        return self.to_full(jax.lax.fori_loop(0, n, step, self.to_capped(data)))

    def to_capped(self, data: mjx.Data) -> mjx.Data:
        """``data`` in the capped layout: its state and kinematics; contacts and constraint rows
        empty (every step computes them afresh)."""
        return self._graft(data, self.capped0)

    def slots(self, geom: jax.Array) -> jax.Array:
        """(k,) the full-layout slot of each capped contact (its pair's slots in order, the
        n-th contact of a pair in its n-th slot); nslot where the pair has no slot left."""
        pair = jnp.asarray(self.pair_of)[geom[:, 0], geom[:, 1]]
        same = (pair[:, None] == pair[None, :]) & jnp.tril(jnp.ones((self.k, self.k), bool), -1)
        rank = same.sum(1)
        ok = (pair >= 0) & (rank < jnp.asarray(self.pair_slots)[pair])
        return jnp.where(ok, jnp.asarray(self.pair_first)[pair] + rank, self.nslot)

    def to_full(self, capped: mjx.Data) -> mjx.Data:
        """``capped`` (after its substeps) in the full layout: each contact in its slot, its four
        constraint rows in that slot's rows, the rows before the contacts' in place."""
        contact = capped._impl.contact
        slot = self.slots(contact.geom)
        # Slot s has rows lead + 4 s ... (checked at build); a dropped contact's land past the end.
        rows = (self.lead_rows + ROWS * slot)[:, None] + jnp.arange(ROWS)
        row_of = jnp.concatenate([jnp.arange(self.lead_rows), rows.reshape(-1)])
        full_contact = self.full0._impl.contact
        scatter = lambda base, x, at: base.at[at].set(x.astype(base.dtype), mode="drop")
        # Per-contact values; dim (3 everywhere) and efc_address (the full rows) stay the full's.
        per_slot = {
            f"_impl.contact.{f}": scatter(getattr(full_contact, f), getattr(contact, f), slot)
            for f in CONTACT_FIELDS
        }
        efc = {
            f"_impl.{f}": scatter(getattr(self.full0._impl, f), getattr(capped._impl, f), row_of)
            for f in ("efc_type", "efc_J", "efc_pos", "efc_margin", "efc_frictionloss")
            + ("efc_D", "efc_aref", "efc_force")
        }
        return self._graft(capped, self.full0).tree_replace({**per_slot, **efc})

    def _graft(self, data: mjx.Data, empty: mjx.Data) -> mjx.Data:
        """``empty`` (either layout's) holding ``data``'s (the other's) state and kinematics: the
        leaves of the same shape in both."""
        leaves = jax.tree_util.tree_leaves(data)
        base, treedef = jax.tree_util.tree_flatten(empty)
        return treedef.unflatten([a if s else b for a, b, s in zip(leaves, base, self.shared)])
