"""A batch of MICO env states stepped with MuJoCo's C engine (`mj_step`) instead of MJX.

`MujocoEngine(env).step(states, actions)` mirrors `jax.vmap(env.step)`: the env's own jitted
`control` and `finish` run before and after, and only the substeps differ. Between them, each
env's state goes to the host, is stepped `n_substeps` times by `mj_step` on its episode's
`MjModel` (its `EPISODE_MODEL_FIELDS` from `episode_model_fields`, then `mj_setConst`), and
comes back as MJX data: the state `mj_step` advances (`STEPPED_FIELDS`), the fields the env reads
(`DERIVED_FIELDS_READ`) in MJX's float dtype, or with ``out_fields="all"`` every public
`mjx.Data` field C MuJoCo also has in float64, and its contacts mapped
into MJX's fixed slots (each C contact into a slot of its geom pair, its `mj_contactForce` encoded
in the pyramid rows `ContactLayout` decodes). `envs.mujoco_host` does the host side, on worker
processes where the host has 4 cores or more (threads elsewhere), one `MjData` per worker.

C MuJoCo reports contacts within `ACTIVE_DISTANCE` more (its pairs' gap raised by it: the band's
contacts stay out of the constraints), since the env counts a slot within that distance as
touching, as MJX reports it. C MuJoCo's auto-reset on bad accelerations is off:
non-finite physics reaches `finish`, which flags the env invalid as it does under MJX.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from pghrl_jax.envs.contacts import ACTIVE_DISTANCE
from pghrl_jax.envs.episode_model import EPISODE_MODEL_FIELDS, episode_model_fields
from pghrl_jax.envs.mujoco_host import (
    INPUT_FIELDS,
    HostPool,
    HostSpec,
    HostStepper,
    default_pool,
)


def forces_decodable(env) -> bool:
    """Whether ContactLayout decodes ``env``'s contact forces (pyramidal cone, condim 3)."""
    return env.mj_model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and env.contacts.all_condim3


@dataclasses.dataclass(frozen=True)
class SlotMap:
    """MJX's contact slots: each slot's geom pair and the slots of each (sorted) pair."""

    geom: np.ndarray  # (nslot, 2)
    friction: np.ndarray  # (nslot, 5)
    pair_slots: dict  # (g_lo, g_hi) -> slot ids in MJX's order

    @classmethod
    def from_env(cls, env) -> SlotMap:
        c = jax.jit(lambda mx, d: mjx.collision(mx, d)._impl.contact)(env.mjx_model, env._data0)
        geom = np.asarray(c.geom)
        pairs = collections.defaultdict(list)
        for slot, (g0, g1) in enumerate(geom):
            pairs[(min(g0, g1), max(g0, g1))].append(slot)
        return cls(geom, np.asarray(c.friction), dict(pairs))


# The state `mj_step` advances and the next step starts from (the other inputs it leaves as given).
STEPPED_FIELDS = ("time", "qpos", "qvel", "act", "qacc_warmstart")


class MujocoEngine:
    """Steps batches of ``env`` states (a `MicoGraspEnv`) with MuJoCo's C engine on the host.
    ``out_fields``: "env" (the state and the fields the env reads, in MJX's dtype: a fifth of the
    bytes from the workers) or "all" (every field both engines have, in float64)."""

    def __init__(
        self,
        env,
        workers: int | None = None,
        forces: bool = True,
        parallel: str | None = None,
        out_fields: str = "env",
    ):
        if out_fields not in ("env", "all"):
            raise ValueError(f"out_fields must be 'env' or 'all', got {out_fields!r}")
        for name in (
            "control",
            "finish",
            "episode_spec",
            "contacts",
            "mj_model",
            "mjx_model",
            "DERIVED_FIELDS_READ",
        ):
            if not hasattr(env, name):
                raise TypeError(
                    f"MujocoEngine needs a MicoGraspEnv-like env; "
                    f"{type(env).__name__} has no {name!r}"
                )
        m = env.mj_model
        if m.nplugin or m.nhistory:
            raise ValueError(
                "MujocoEngine: the scene has plugins or delays, whose state it does not carry"
            )
        if forces and not forces_decodable(env):
            raise ValueError(
                "MujocoEngine: ContactLayout decodes only pyramidal condim-3 forces; this model "
                "has another cone or condim (pass forces=False to step without contact forces)"
            )
        self.env, self.forces = env, forces
        self.slots = SlotMap.from_env(env)
        fields = lambda info: episode_model_fields(env.mjx_model, env.episode_spec, info)
        self._episode_fields = jax.jit(jax.vmap(fields))
        # One program before the substeps, one after: on a CPU a call costs more than its work.
        self._control = jax.jit(
            lambda s, a: (jax.vmap(env.control)(s, a), jax.vmap(fields)(s.info))
        )
        self._finish = jax.jit(
            lambda s, data, out, action, bad_in: jax.vmap(env.finish)(
                s, self._fill(data, out), action, bad_in
            )
        )
        self._fill_jit = jax.jit(self._fill)
        base = _reporting_model(m)
        probe = mujoco.MjData(base)
        wanted = (*STEPPED_FIELDS, *env.DERIVED_FIELDS_READ) if out_fields == "env" else None
        self._out_fields = tuple(
            f.name
            for f in dataclasses.fields(mjx.Data)
            if f.name != "_impl"
            and (wanted is None or f.name in wanted)
            and np.size(getattr(probe, f.name, None)) == np.size(getattr(env._data0, f.name))
        )
        spec = HostSpec(
            base=base,
            episode_fields=EPISODE_MODEL_FIELDS,
            slot_geom=self.slots.geom,
            slot_friction=self.slots.friction,
            pair_slots=self.slots.pair_slots,
            out_fields=self._out_fields,
            forces=forces,
            active_distance=ACTIVE_DISTANCE,
            # MJX's own float dtype, which the values are cast to on the device anyway ("all":
            # the C engine's float64, as it computed them).
            out_dtype=np.dtype(env._data0.qpos.dtype).name if out_fields == "env" else "float64",
        )
        self.workers, self.parallel = default_pool(workers, parallel)
        self._pool = HostPool(spec, self.workers, self.parallel)
        self._local = HostStepper(spec)  # episode_model for callers that inspect the C models
        self.base_model = base  # the scene as the C engine steps it (reporting contacts early)
        self.contacts_dropped = 0  # C contacts beyond their pair's MJX slots (the shallowest go)
        self.physics_steps = 0
        self.host_seconds = 0.0  # spent in the C engine's substeps and the copies around them

    def episode_model(self, fields: dict, i: int) -> mujoco.MjModel:
        """Env ``i``'s MjModel for the episode fields ``fields`` (batched host arrays), as the
        workers build it (`mujoco_host.HostStepper.episode_model`)."""
        return self._local.episode_model(fields, i)

    def close(self) -> None:
        """Stop the worker processes (threads: nothing to stop)."""
        self._pool.close()

    # ------------------------------------------------------------ stepping
    def step(self, states, actions):
        """``jax.vmap(env.step)(states, actions)`` with C-engine substeps."""
        batch = states.obs.shape[0]
        if actions.shape[:1] != (batch,):
            raise ValueError(
                f"actions have shape {tuple(actions.shape)}; expected ({batch}, action size)"
            )
        (data, action, bad_in), fields = self._control(states, actions)
        inputs, fields = jax.device_get(({f: getattr(data, f) for f in INPUT_FIELDS}, fields))
        out = self._run(fields, inputs, self.env.config.n_substeps)
        return self._finish(states, data, out, action, bad_in)

    def forward(self, states):
        """The states' data recomputed by C MuJoCo's `mj_forward` (no time passes): what the C
        engine sees in them (kinematics, contacts, forces), e.g. to compare with MJX's."""
        fields = jax.device_get(self._episode_fields(states.info))
        inputs = jax.device_get({f: getattr(states.data, f) for f in INPUT_FIELDS})
        return self._fill_jit(states.data, self._run(fields, inputs, 0))

    def _run(self, fields: dict, inputs: dict, substeps: int) -> dict:
        t0 = time.perf_counter()
        fields = {f: np.asarray(v) for f, v in fields.items()}
        inputs = {f: np.asarray(v) for f, v in inputs.items()}
        out, dropped = self._pool.run(fields, inputs, substeps)
        self.contacts_dropped += dropped
        self.physics_steps += len(inputs["time"]) * substeps
        self.host_seconds += time.perf_counter() - t0
        return out

    def _fill(self, data, out: dict):
        """MJX data holding the C engine's state ``out`` (traced: runs inside ``_finish``)."""
        cast = lambda x, like: jnp.reshape(jnp.asarray(x), like.shape).astype(like.dtype)
        data = data.replace(**{f: cast(out[f], getattr(data, f)) for f in self._out_fields})
        c = data._impl.contact
        return data.tree_replace(
            {
                "_impl.contact.dist": cast(out["dist"], c.dist),
                "_impl.contact.pos": cast(out["pos"], c.pos),
                "_impl.contact.frame": cast(out["frame"], c.frame),
                "_impl.contact.friction": cast(out["friction"], c.friction),
                "_impl.efc_force": self._efc_force(out, data._impl.efc_force),
            }
        )

    def _efc_force(self, out: dict, like: jax.Array) -> jax.Array:
        """The (batch, nslot, 3) contact-frame forces as pyramid rows that ContactLayout decodes
        back to them (normal = the rows' sum, tangent j = mu_j times the difference of its pair);
        the other rows 0."""
        efc = jnp.zeros(like.shape, like.dtype)
        if not self.forces:
            return efc
        force, mu = jnp.asarray(out["force"]), jnp.asarray(out["friction"])[..., :2]
        mu = jnp.where(mu > 0, mu, 1.0)
        fn, t1, t2 = (
            force[..., 0] / 4,
            force[..., 1] / (2 * mu[..., 0]),
            force[..., 2] / (2 * mu[..., 1]),
        )
        rows = self.env.contacts.efc_rows
        valid = rows[:, 0] >= 0
        pyramid = jnp.stack([fn + t1, fn - t1, fn + t2, fn - t2], -1).astype(like.dtype)
        return efc.at[:, rows[valid]].set(pyramid[:, valid])


class MjxStepper:
    """``jax.vmap(env.step)``, jitted: the MJX counterpart of `MujocoEngine`."""

    def __init__(self, env):
        self.env = env
        self._step = jax.jit(jax.vmap(env.step))

    def step(self, states, actions):
        return self._step(states, actions)


@functools.lru_cache(maxsize=8)
def make_stepper(env, physics: str):
    """The batched stepper of ``env`` for ``physics`` ("mjx" or "mujoco"), one per env and name."""
    if physics == "mjx":
        return MjxStepper(env)
    if physics == "mujoco":
        return MujocoEngine(env)
    raise ValueError(f"unknown physics {physics!r}; choose 'mjx' or 'mujoco'")


def _reporting_model(m: mujoco.MjModel) -> mujoco.MjModel:
    """``m`` with C MuJoCo's auto-reset off and contacts reported within ACTIVE_DISTANCE."""
    m = copy.deepcopy(m)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    if m.ngeom and np.any(m.geom_contype | m.geom_conaffinity):
        raise ValueError(
            "MujocoEngine maps only <pair> contacts; the scene has geoms colliding by contype"
        )
    # MuJoCo 4: a pair's contacts are detected within margin + gap, constrained within margin.
    m.pair_gap[:] += ACTIVE_DISTANCE
    return m
