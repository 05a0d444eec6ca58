"""One check for "unknown field" in every place that builds a config dataclass from names."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable


def check_known_fields(cls: type, names: Iterable[str]) -> None:
    """ValueError naming the ``names`` that are not fields of dataclass ``cls``, and the valid ones."""
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(names) - known)
    if unknown:
        raise ValueError(
            f"unknown {cls.__name__} field(s) {unknown}; valid fields: {sorted(known)}"
        )
