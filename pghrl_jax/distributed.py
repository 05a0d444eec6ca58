"""One training program over several processes and hosts, with JAX's multi-controller runtime.

Every process runs the same Python program (``jax.distributed``): the training state lives on
one global mesh over every process's devices, each process steps its own devices' envs, and the
collectives that average gradients and sum normaliser statistics cross processes (NCCL between
GPUs, gloo between CPU processes). This module starts the runtime from the usual settings and
holds the few rules the trainer and the sweep follow under it:

- only process 0 writes files (metrics, summaries, plots, config files); ``is_main_process``;
- every process makes the same JAX calls in the same order (collectives, orbax saves), and
  reads values of the global state only through ``host_values``, which gathers shards that
  live on other processes.

Settings, first found wins: ``--coordinator HOST:PORT --num-processes N --process-id I``
(all three; ``--num-processes 1`` forces one process), ``--coordinator auto`` (JAX's cluster
detection: SLURM, Open MPI, Kubernetes, Cloud TPU), then the environment:
``JAX_COORDINATOR_ADDRESS`` with ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` (or without them
on a cluster JAX detects), or a SLURM step or Open MPI job of more than one task. Without any
of these the run is one process.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

AUTO = "auto"  # --coordinator auto: JAX's cluster detection finds coordinator, count and id
ENV_COORDINATOR = "JAX_COORDINATOR_ADDRESS"  # read by jax.distributed.initialize itself
ENV_NUM_PROCESSES = "JAX_NUM_PROCESSES"
ENV_PROCESS_ID = "JAX_PROCESS_ID"
# Task counts of launchers whose variables JAX's cluster detection reads.
CLUSTER_TASK_COUNTS = {"SLURM_STEP_NUM_TASKS": "SLURM", "OMPI_COMM_WORLD_SIZE": "Open MPI"}


@dataclasses.dataclass(frozen=True)
class DistributedSettings:
    """How this process joins the run. ``None`` fields are left to JAX's cluster detection."""

    coordinator: str | None
    num_processes: int | None
    process_id: int | None
    source: str  # where the settings came from, for the log line

    def __post_init__(self):
        count, pid = self.num_processes, self.process_id
        if count is not None and count < 1:
            raise ValueError(f"--num-processes must be >= 1, got {count}")
        if pid is not None and count is not None and not 0 <= pid < count:
            raise ValueError(f"--process-id must be in [0, {count}), got {pid}")


def settings_from(
    args: Any = None, environ: Mapping[str, str] | None = None
) -> DistributedSettings | None:
    """The settings given by ``args`` (attributes ``coordinator``, ``num_processes``,
    ``process_id``; missing ones count as not given) or ``environ``; None for one process."""
    environ = os.environ if environ is None else environ
    given = {k: getattr(args, k, None) for k in ("coordinator", "num_processes", "process_id")}
    if given["num_processes"] == 1:
        return None  # one process, whatever the launcher says
    if given["coordinator"] == AUTO:
        return DistributedSettings(
            None, given["num_processes"], given["process_id"], "cluster detection"
        )
    if any(v is not None for v in given.values()):
        missing = [f"--{k.replace('_', '-')}" for k, v in given.items() if v is None]
        if missing:
            raise ValueError(
                "give --coordinator, --num-processes and --process-id together "
                f"(missing {', '.join(missing)}), or --coordinator auto on a cluster"
            )
        return DistributedSettings(*given.values(), "command line")
    return _settings_from_environment(environ)


def _settings_from_environment(environ: Mapping[str, str]) -> DistributedSettings | None:
    if environ.get(ENV_COORDINATOR):
        count, pid = environ.get(ENV_NUM_PROCESSES), environ.get(ENV_PROCESS_ID)
        if (count is None) != (pid is None):
            raise ValueError(
                f"set {ENV_NUM_PROCESSES} and {ENV_PROCESS_ID} together (or neither, "
                "for a cluster JAX detects)"
            )
        return DistributedSettings(
            environ[ENV_COORDINATOR],
            _int(count, ENV_NUM_PROCESSES),
            _int(pid, ENV_PROCESS_ID),
            "environment",
        )
    for variable, launcher in CLUSTER_TASK_COUNTS.items():
        if _int(environ.get(variable), variable) not in (None, 1):
            return DistributedSettings(
                None, None, None, f"{launcher}, {variable}={environ[variable]}"
            )
    return None


def _int(text: str | None, name: str) -> int | None:
    if text is None:
        return None
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"{name} must be an integer, got {text!r}") from None


def initialize_from(
    args: Any = None, environ: Mapping[str, str] | None = None, *, log=print
) -> int:
    """Start ``jax.distributed`` from ``args`` / ``environ`` (``settings_from``) unless it is
    one process or already started; returns the process count. Must run before anything asks
    JAX for devices."""
    settings = settings_from(args, environ)
    if settings is None:
        return jax.process_count() if jax.distributed.is_initialized() else 1
    if not jax.distributed.is_initialized():
        jax.distributed.initialize(
            settings.coordinator, settings.num_processes, settings.process_id
        )
    log(
        f"jax.distributed ({settings.source}): process {jax.process_index()} of "
        f"{jax.process_count()}, {jax.local_device_count()} of {jax.device_count()} devices here"
    )
    return jax.process_count()


def is_main_process() -> bool:
    """Whether this process writes the run's files (process 0; always true for one process)."""
    return jax.process_index() == 0


def barrier(name: str) -> None:
    """Every process waits here until all have arrived (files process 0 wrote are then there)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def agreed(flag: bool) -> bool:
    """Process 0's ``flag`` on every process: for decisions that change which collectives run
    next (a wall-clock cap reads each process's own clock). Every process must call it."""
    if jax.process_count() == 1:
        return flag
    from jax.experimental import multihost_utils

    return bool(multihost_utils.broadcast_one_to_all(np.asarray(flag, np.bool_)))


def host_values(tree):
    """``tree``'s arrays as numpy on every process. Shards held by other processes are
    gathered (a collective: every process must call this at the same point); local or
    replicated arrays are read directly, as ``jax.device_get`` does."""
    from jax.experimental import multihost_utils

    def one(x):
        if not isinstance(x, jax.Array) or x.is_fully_addressable or x.is_fully_replicated:
            return np.asarray(jax.device_get(x))
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))

    return jax.tree_util.tree_map(one, tree)
