"""pghrl_jax.files: JSON-ready values and atomic writes (no jax work: milliseconds)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from pghrl_jax.files import atomic_file, jsonable, write_atomically


@dataclasses.dataclass(frozen=True)
class _Config:
    sizes: tuple[int, ...] = (32, 32)
    rate: float = math.inf


def test_jsonable_makes_plain_json_data():
    value = {
        "tuple": (1, (2.5, "a")),
        "np": [np.float32(0.5), np.int64(3), np.bool_(True), np.arange(3)],
        "path": Path("runs/x"),
        "config": _Config(),
        1: None,
    }
    assert jsonable(value) == {
        "tuple": [1, [2.5, "a"]],
        "np": [0.5, 3, True, [0, 1, 2]],
        "path": "runs/x",
        "config": {"sizes": [32, 32], "rate": math.inf},
        "1": None,
    }
    assert type(jsonable(np.int64(3))) is int and type(jsonable(np.bool_(False))) is bool


def test_jsonable_keeps_non_finite_floats_unless_strict():
    values = [math.nan, math.inf, np.float32(-np.inf), 1.0]
    kept = jsonable(values)
    assert math.isnan(kept[0]) and kept[1:] == [math.inf, -math.inf, 1.0]
    assert jsonable(values, strict=True) == [None, None, None, 1.0]
    json.dumps(jsonable(values, strict=True), allow_nan=False)  # strict JSON


def test_write_atomically_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.json"
    write_atomically(path, "old")
    write_atomically(str(path), b"new \xc2\xb1")
    assert path.read_text(encoding="utf-8") == "new ±"
    write_atomically(path, "± text")
    assert path.read_bytes() == "± text".encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_atomic_file_keeps_the_old_file_when_the_writer_fails(tmp_path):
    path = tmp_path / "demos.npz"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_file(path) as f:
        f.write(b"half")
        raise RuntimeError("killed mid-write")
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.npz"]
    with atomic_file(path) as f:
        np.savez_compressed(f, x=np.arange(4))
    with np.load(path) as saved:
        assert saved["x"].tolist() == [0, 1, 2, 3]
