"""The host side of `envs.mujoco_engine`: a batch of envs stepped by MuJoCo's C engine, each on its
episode's MjModel, with its contacts mapped into MJX's slots. Numpy and MuJoCo only (no JAX), so
that worker processes start quickly.

The work per env is Python around `mj_step` (copies, checks, the contact mapping) and holds the
GIL: threads do not spread it over a host's cores, processes do. `HostPool` runs a batch's chunks
on threads (in this process) or on worker processes, chunk k always on worker k, so each worker's
cache of episode models keeps serving the same envs.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import math
import multiprocessing
import os
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

# The state `mj_step` starts from (mjx.Data's leading fields); the rest is computed by it.
INPUT_FIELDS = (
    "time",
    "qpos",
    "qvel",
    "act",
    "history",
    "qacc_warmstart",
    "plugin_state",
    "ctrl",
    "qfrc_applied",
    "xfrc_applied",
    "eq_active",
    "mocap_pos",
    "mocap_quat",
    "userdata",
)
FULL_WARNINGS = (mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL)
MODEL_CACHE = 4096  # episode models kept per stepper (an evaluation's envs keep theirs 100+ steps)


@dataclasses.dataclass(frozen=True)
class HostSpec:
    """What stepping needs, picklable: the reporting model, MJX's contact slots, the outputs."""

    base: mujoco.MjModel  # contacts reported within active_distance, auto-reset off
    episode_fields: tuple[str, ...]  # the MjModel fields each episode sets
    slot_geom: np.ndarray  # (nslot, 2) each MJX slot's geom pair
    slot_friction: np.ndarray  # (nslot, 5)
    pair_slots: dict  # (g_lo, g_hi) -> slot ids in MJX's order
    out_fields: tuple[str, ...]  # the mjx.Data fields C MuJoCo also has
    forces: bool  # decode contact forces (mj_contactForce)
    active_distance: float
    out_dtype: str = "float64"  # of the outputs: MJX's float dtype, which they are cast to anyway


class HostStepper:
    """Steps envs one after another on one MjData; caches each episode's MjModel."""

    def __init__(self, spec: HostSpec):
        self.spec = spec
        self.data = mujoco.MjData(spec.base)
        self._models: collections.OrderedDict = collections.OrderedDict()
        # Views of the MjData's fixed-size arrays, taken once: MuJoCo never moves them, and an
        # attribute lookup per field and env was most of the Python time of a step.
        d = self.data
        self._inputs = tuple((f, getattr(d, f)) for f in INPUT_FIELDS[1:])
        self._outputs = tuple((f, getattr(d, f)) for f in spec.out_fields)

    def episode_model(self, fields: dict, i: int) -> mujoco.MjModel:
        """Env ``i``'s MjModel: the episode fields of ``fields`` (batched arrays) written in,
        derived constants (`mj_setConst`) recomputed, then the fields written again so both
        engines use the same numbers (mj_setConst also recomputes two of them)."""
        names = self.spec.episode_fields
        key = b"".join(np.ascontiguousarray(fields[f][i]).tobytes() for f in names)
        if key in self._models:
            self._models.move_to_end(key)
            return self._models[key]
        m = copy.deepcopy(self.spec.base)
        for f in names:
            getattr(m, f)[:] = fields[f][i]
        mujoco.mj_setConst(m, mujoco.MjData(m))
        for f in names:
            getattr(m, f)[:] = fields[f][i]
        self._models[key] = m
        while len(self._models) > MODEL_CACHE:
            self._models.popitem(last=False)
        return m

    def empty_outputs(self, batch: int) -> dict:
        """The outputs of ``batch`` envs before stepping: the out fields, and each contact slot
        separated (its frame the identity, the scene's friction)."""
        spec, d = self.spec, self.data
        nslot, dt = len(spec.slot_geom), np.dtype(spec.out_dtype)
        out = {f: np.zeros((batch,) + np.shape(getattr(d, f)), dt) for f in spec.out_fields}
        out.update(
            dist=np.ones((batch, nslot), dt),
            pos=np.zeros((batch, nslot, 3), dt),
            frame=np.tile(np.eye(3, dtype=dt), (batch, nslot, 1, 1)),
            force=np.zeros((batch, nslot, 3), dt),
            friction=np.tile(spec.slot_friction.astype(dt), (batch, 1, 1)),
        )
        return out

    def run(self, fields: dict, inputs: dict, substeps: int) -> tuple[dict, int]:
        """``substeps`` mj_steps (0: mj_forward) of every env in ``inputs`` (batched arrays);
        returns the outputs (batched) and how many C contacts found no free MJX slot."""
        d = self.data
        batch = len(inputs["time"])
        out = self.empty_outputs(batch)
        dropped = 0
        outputs = [(out[f], view) for f, view in self._outputs]
        for i in range(batch):
            m = self.episode_model(fields, i)
            d.time = float(inputs["time"][i])
            for f, view in self._inputs:
                view[...] = inputs[f][i]
            full = [d.warning[w].number for w in FULL_WARNINGS]
            if substeps == 0:
                mujoco.mj_forward(m, d)
            for _ in range(substeps):
                mujoco.mj_step(m, d)
                if not math.isfinite(float(d.qpos.sum() + d.qvel.sum())):
                    break  # non-finite: finish flags the env invalid; no physics on NaN
            if [d.warning[w].number for w in FULL_WARNINGS] != full:
                raise RuntimeError(
                    "MuJoCo's contact or constraint buffer overflowed: "
                    "raise <size memory> in the MJCF"
                )
            for target, view in outputs:
                target[i] = view
            dropped += self._map_contacts(m, d, out, i)
        return out, dropped

    def _map_contacts(self, m, d, out, i: int) -> int:
        """Env ``i``'s C contacts into MJX's slots; returns how many found no free slot. Each
        pair's contacts fill its slots shallowest first (the contact list read as arrays)."""
        spec = self.spec
        if d.ncon == 0:
            return 0
        con = d.contact
        dist, geom = con.dist, con.geom.astype(int)
        near = np.flatnonzero(dist < spec.active_distance)
        if near.size == 0:
            return 0
        lo, hi = geom[near].min(1), geom[near].max(1)
        by_pair = np.lexsort((dist[near], hi, lo))  # by pair, then by depth
        order, lo, hi = near[by_pair], lo[by_pair], hi[by_pair]
        starts = np.flatnonzero(np.r_[True, (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])])
        frames, positions, frictions, excluded = con.frame, con.pos, con.friction, con.exclude
        dropped, f6 = 0, np.zeros(6)
        for start, stop in zip(starts, [*starts[1:], order.size]):
            pair = (int(lo[start]), int(hi[start]))
            slots = spec.pair_slots.get(pair)
            if slots is None:
                names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in pair]
                raise RuntimeError(f"C MuJoCo made a contact {names} that MJX has no slot for")
            dropped += max(0, stop - start - len(slots))
            for slot, k in zip(slots, order[start:stop]):
                frame, force = frames[k].reshape(3, 3).copy(), np.zeros(3)
                if excluded[k] == 0 and spec.forces:
                    mujoco.mj_contactForce(m, d, int(k), f6)
                    force = f6[:3].copy()
                # MJX lists the pair the other way round: its geom2 gets the force, its normal points
                # to it (contacts.object_side has the algebra).
                if geom[k, 0] != spec.slot_geom[slot][0]:
                    frame[:2] *= -1.0
                    force[2] *= -1.0
                out["dist"][i, slot], out["pos"][i, slot] = dist[k], positions[k]
                out["frame"][i, slot], out["force"][i, slot] = frame, force
                # The episode's friction (it may be randomised).
                out["friction"][i, slot] = frictions[k]
        return dropped


class HostPool:
    """``workers`` steppers, on threads or worker processes ("threads" / "processes"), each
    taking the same chunk of every batch."""

    def __init__(self, spec: HostSpec, workers: int, kind: str):
        if kind not in ("threads", "processes"):
            raise ValueError(f"kind must be 'threads' or 'processes', got {kind!r}")
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers, self.kind = workers, kind
        if kind == "threads":
            self._steppers = [HostStepper(spec) for _ in range(workers)]
            self._threads = ThreadPoolExecutor(workers) if workers > 1 else None
        else:
            # spawn: the parent runs JAX's threads, which a fork would copy mid-flight.
            ctx = multiprocessing.get_context("spawn")
            self._conns, self._procs = [], []
            for _ in range(workers):
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_serve, args=(child,), daemon=True)
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
            # The spec (its MjModel) goes after every start: a spawned child reads its start
            # arguments only once it has imported the parent's main module (seconds: JAX and
            # all), so arguments this large made each start wait for the one before; started
            # first, the workers import at the same time (8 workers: 44 s before, H200 host).
            for conn in self._conns:
                conn.send(spec)

    def run(self, fields: dict, inputs: dict, substeps: int) -> tuple[dict, int]:
        """Every env of the batch stepped; the outputs in batch order and the dropped contacts."""
        batch = len(inputs["time"])
        chunks = [c for c in np.array_split(np.arange(batch), min(self.workers, batch)) if c.size]
        part = lambda tree, c: {k: v[c[0] : c[-1] + 1] for k, v in tree.items()}  # noqa: E731
        if self.kind == "threads":
            work = lambda k: self._steppers[k].run(  # noqa: E731
                part(fields, chunks[k]), part(inputs, chunks[k]), substeps
            )
            ks = range(len(chunks))
            results = list(self._threads.map(work, ks)) if self._threads else [work(0)]
        else:
            for k, c in enumerate(chunks):
                self._conns[k].send((part(fields, c), part(inputs, c), substeps))
            results = [self._receive(k) for k in range(len(chunks))]
        outs = [r[0] for r in results]
        merged = {key: np.concatenate([o[key] for o in outs]) for key in outs[0]}
        return merged, sum(r[1] for r in results)

    def _receive(self, k: int):
        try:
            status, payload = self._conns[k].recv()
        except EOFError:
            code = self._procs[k].exitcode
            raise RuntimeError(f"C-engine worker {k} died (exit code {code})") from None
        if status == "error":
            raise RuntimeError(f"C-engine worker {k}: {payload}")
        return payload

    def close(self) -> None:
        if self.kind == "threads":
            if self._threads is not None:
                self._threads.shutdown()
            return
        for conn in self._conns:
            try:
                conn.send(None)
                conn.close()
            except OSError:
                pass
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()


def _serve(conn) -> None:
    """A worker process: takes its HostSpec, then steps the chunks it is sent until None."""
    try:
        stepper = HostStepper(conn.recv())
    except EOFError:
        return
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        try:
            conn.send(("ok", stepper.run(*job)))
        except Exception as exc:  # the parent raises it, naming the worker
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


def default_pool(workers: int | None = None, kind: str | None = None) -> tuple[int, str]:
    """The host's cores, as processes where there are 4 or more (threads on fewer: a process's
    start and copies cost more than two cores win back)."""
    cores = os.cpu_count() or 1
    workers = workers or cores
    return workers, kind or ("processes" if cores >= 4 and workers > 1 else "threads")
