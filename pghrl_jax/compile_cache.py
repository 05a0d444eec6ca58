"""JAX's persistent compilation cache, on by default, so a second run skips XLA compiles.

Location: ``$PGHRL_COMPILE_CACHE`` if set (``off`` disables it), else
``${XDG_CACHE_HOME:-~/.cache}/pghrl_jax/jax``. Clear it with ``rm -rf`` on that folder.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

ENV_VAR = "PGHRL_COMPILE_CACHE"
OFF = ("off", "0", "false", "no", "")


def cache_dir() -> Path | None:
    """The cache folder this process uses, or None when turned off."""
    value = os.environ.get(ENV_VAR)
    if value is not None:
        return None if value.strip().lower() in OFF else Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pghrl_jax" / "jax"


def enable_compile_cache(path: str | Path | None = None) -> Path | None:
    """Point JAX's persistent cache at ``path`` (default: ``cache_dir()``); returns the folder."""
    folder = Path(path) if path is not None else cache_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a read-only home: run without the cache, and say so
        raise RuntimeError(
            f"cannot create the compile cache {folder} ({exc}); "
            f"set {ENV_VAR}=off or to a writable folder"
        ) from None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    # Every program counts: the MJX programs take seconds, the small ones add up in tests.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
