"""What the runs write to disk, one way each: values made JSON-ready (:func:`jsonable`) and files
that a reader never sees half written (:func:`write_atomically`, :func:`atomic_file`).

The trainer (checkpoints' config files, policy files, metrics rows dropped on resume) and the
experiment scripts (cell results, config.json, recorded demonstrations, summary.json) use these.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import threading
from collections.abc import Iterator, Mapping
from typing import IO, Any

import numpy as np


def jsonable(value: Any, *, strict: bool = False) -> Any:
    """``value`` as plain JSON data, recursively: mappings as dicts with string keys, dataclass
    instances as dicts of their fields, tuples, lists and numpy arrays as lists, numpy scalars as
    Python numbers and bools; None, strings, bools, ints and floats as they are; anything else
    (a Path, say) as its ``str``.

    Non-finite floats stay floats (``json`` writes them as NaN / Infinity, which Python reads
    back: config records keep an infinite setting) unless ``strict``: then None, for strict
    JSON (summary.json, whose readers need not be Python)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v, strict=strict) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: jsonable(getattr(value, f.name), strict=strict)
            for f in dataclasses.fields(value)
        }
    if isinstance(value, (list, tuple)):
        return [jsonable(v, strict=strict) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist(), strict=strict)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        return None if strict and not math.isfinite(x) else x
    if value is None or isinstance(value, str):
        return value
    return str(value)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[IO[bytes]]:
    """A binary file to write ``path``'s new contents into; once the block ends they replace
    ``path`` at once. Readers (other processes training into the same folder, a resume) see the
    old file or the new one, never part of one, and a writer killed mid-way (kill -9, a power
    cut) leaves the old one: the data go to a temporary file in the same folder, are flushed
    and fsync'd, the temporary file is renamed over ``path`` (``os.replace``, atomic on POSIX)
    and the folder is fsync'd so that the rename itself is on disk (where the platform can open
    a folder). An exception in the block leaves ``path`` untouched and removes the temporary
    file."""
    path = os.fspath(path)
    folder = os.path.dirname(path) or "."
    # Hidden, and unique per process and thread: two writers of one path never share it.
    tmp = os.path.join(
        folder, f".{os.path.basename(path)}.{os.getpid()}.{threading.get_ident()}.tmp"
    )
    try:
        with open(tmp, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise
    _fsync_folder(folder)


def write_atomically(path: str | os.PathLike, data: str | bytes) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` through :func:`atomic_file`."""
    with atomic_file(path) as f:
        f.write(data.encode() if isinstance(data, str) else data)


def _fsync_folder(folder: str) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # platforms (Windows) that cannot open a folder
        return
    try:
        os.fsync(fd)
    except OSError:  # file systems that refuse to fsync a folder
        pass
    finally:
        os.close(fd)


def compact_json(value: Any) -> str:
    """JSON without spaces, for the per-episode files that code reads and people do not (a
    cell's eval and trace files: about 12 % smaller than json.dumps's default)."""
    return json.dumps(value, separators=(",", ":"))
