"""Where a result came from: the machine and versions, and the code (commit, dirty files) a run used."""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import subprocess
import time
from pathlib import Path

import jax


def environment_record() -> dict:
    """Hardware and versions, written with every number."""
    import importlib.metadata as md

    versions = {}
    for pkg in (
        "jax",
        "jaxlib",
        "mujoco",
        "mujoco-mjx",
        "flax",
        "optax",
        "orbax-checkpoint",
        "numpy",
    ):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    dev = jax.devices()[0]
    return {
        "platform": dev.platform,
        "device": getattr(dev, "device_kind", str(dev)),
        "num_devices": jax.device_count(),
        "host": platform.node(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "versions": versions,
        "matmul_precision": os.environ.get("JAX_DEFAULT_MATMUL_PRECISION"),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "code": code_at_start(),
    }


CODE_DIRS = ("pghrl_jax", "experiments", "benchmarks", "mjcf")


def code_record(root: Path | None = None) -> dict:
    """Which code produced a number: a hash over the project's sources (the GPU machine gets a
    copy of the tree without git history) and, where git is there, the commit and whether
    tracked files differ from it."""
    root = Path(__file__).resolve().parents[1] if root is None else Path(root)
    digest = hashlib.sha256()
    for path in sorted(
        p
        for d in CODE_DIRS
        for p in (root / d).rglob("*")
        if p.suffix in (".py", ".xml", ".sh") and p.is_file()
    ):
        digest.update(
            path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0"
        )
    record = {"source_sha256": digest.hexdigest()[:16], "git_commit": None, "git_dirty": None}
    try:
        git = ["git", "--no-optional-locks", "-C", str(root)]
        top = subprocess.run(
            git + ["rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        lines = top.stdout.split()
        # Only this project's own repository (not one that happens to hold the folder).
        if top.returncode == 0 and len(lines) == 2 and Path(lines[0]).resolve() == root.resolve():
            # Dirty where the hashed sources differ from the commit, not where results were written.
            status = subprocess.run(
                git
                + [
                    "status",
                    "--porcelain",
                    "--untracked-files=no",
                    "--",
                    *CODE_DIRS,
                    ":(exclude)benchmarks/results",
                ],
                capture_output=True,
                text=True,
                timeout=10,
            )
            record.update(git_commit=lines[1], git_dirty=bool(status.stdout.strip()))
    except (OSError, subprocess.SubprocessError):
        pass  # no git on this machine: the source hash stands alone
    return record


@functools.cache
def _first_code_record() -> dict:
    return code_record()


def code_at_start() -> dict:
    """This process's code: the record taken at the first call (a run makes it before it trains,
    when its modules are loaded), so files written hours later name the code that produced them."""
    return dict(_first_code_record())


def code_since(started: dict, root: Path | None = None) -> dict:
    """The code record a run took when it started (its modules were loaded then), for the files it
    writes at the end; where the sources changed while it ran, the record says so under
    ``changed_during_run`` (the code found at the end), instead of naming the later code alone."""
    now = code_record(root)
    if now["source_sha256"] == started["source_sha256"]:
        return started
    return {**started, "changed_during_run": now}
