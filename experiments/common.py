"""Names shared by the experiment scripts (sweep, imitate, play, the studies) and the
benchmarks: a cell's policy file, the final evaluation's episodes, eval.json's per-episode
layout, a JSON writer, a timer of jitted calls and a table printer. JSON-ready values and atomic
writes live one layer down, in :mod:`pghrl_jax.files` (the trainer writes with them too)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

POLICY_FILE = "policy.msgpack"  # a cell's actors and normalisers, all seeds (td3.save_policy)
CELL = "cloned"  # experiments.imitate lays OUT/<task>/cloned/ out as a sweep cell <folder>/<task>/<variant>/

# Per-episode metrics kept for the report (env metric name -> report name).
EVAL_METRICS = {
    "success": "success",
    "success_strict": "success_strict",
    "task_error": "task_error",
    "height_error": "height_error",
    "dist_obj_hand": "dist_obj_hand",
    "q_vew_grasp_mean": "q_vew",
    "dropped": "dropped",
    "episode_return": "episode_return",
    "position_error": "position_error",
    "yaw_error_deg": "yaw_error_deg",
    "lifted": "lifted",  # off the table at the end: a relocation "carried", not pushed, to its target
}
FINAL_EVAL_RNG = 20261213  # the final evaluation's key: every cell (and experiments.imitate) on the same episodes


def from_json_values(values) -> np.ndarray:
    """eval.json's per-episode values as floats: null (an invalid episode) reads as NaN."""
    return np.asarray([np.nan if x is None else x for x in values], float)


def float32_tolist(values) -> list:
    """`values` (nested lists) as the float32s the evaluation computed, each in the fewest digits
    that read back as that float32 (0.065, not float64's 0.06499999761581421): eval.json and
    trace.json a third smaller, nothing lost. NaN stays NaN; callers that want null map it first."""
    a = np.asarray(values, dtype=np.float32)
    if a.ndim == 0:
        return float(str(a[()]))
    if a.ndim == 1:
        return [float(str(x)) for x in a]
    return [float32_tolist(x) for x in a]


def eval_entry(res: dict, seed_index: int, mask: np.ndarray) -> dict[str, list]:
    """eval.json's per-episode outcomes of seed `seed_index` in `td3.evaluate`'s result `res`, for
    the episodes in `mask`. Episodes ended by non-finite physics hold placeholders: null in every
    metric (left out of rates and means) and counted under "invalid"."""
    invalid = np.asarray(res["episode_invalid/per_episode"][seed_index], dtype=float)[mask] > 0.5
    entry = {"invalid": invalid.astype(int).tolist()}
    for src, dst in EVAL_METRICS.items():
        key = f"{src}/per_episode"
        if key in res:
            v = np.asarray(res[key][seed_index], dtype=float)[mask]
            if src == "q_vew_grasp_mean":  # NaN where the episode never grasped
                steps = np.asarray(res["grasp_steps/per_episode"][seed_index], dtype=float)[mask]
                v = np.where(steps > 0, v, np.nan)
            v = np.where(invalid, np.nan, v)
            entry[dst] = [None if not np.isfinite(x) else x for x in float32_tolist(v)]
    return entry


def log(msg: str) -> None:
    """Print on process 0 only (a multi-process run's other processes stay quiet)."""
    import jax

    if jax.process_index() == 0:
        print(msg, flush=True)


def comma_choices(parser, text: str, choices, option: str) -> list[str]:
    """The names of a comma list ``text``, each one of ``choices``; else ``parser.error`` (exit 2)
    naming ``option``, what is unknown and the choices."""
    names = [n for n in text.split(",") if n]
    unknown = [n for n in names if n not in choices]
    if unknown or not names:
        parser.error(f"{option}: unknown {unknown}; choose from {list(choices)}")
    return names


def seed_indices(parser, text: str, option: str = "--seeds") -> list[int]:
    """The indices of a comma list ``text`` (seed indices in a policy file, >= 0); else
    ``parser.error`` (exit 2) naming ``option``."""
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        parser.error(f"{option}: expected comma-separated seed indices, got {text!r}")
    if not seeds or min(seeds) < 0:
        parser.error(f"{option}: expected indices >= 0, got {text!r}")
    return seeds


def write_json(path: str | Path, payload: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, default=float))
    return path


def time_fn(fn, *args, repeats: int = 3) -> float:
    """Median wall seconds of a jitted call, after one warm-up (compile) call."""
    import time

    import jax

    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def print_table(rows: list[dict], columns: list[str]) -> None:
    widths = [max(len(c), *(len(_fmt(r.get(c))) for r in rows)) for c in columns]
    print("  ".join(c.rjust(w) for c, w in zip(columns, widths)))
    for r in rows:
        print("  ".join(_fmt(r.get(c)).rjust(w) for c, w in zip(columns, widths)))


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:,.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    return str(v)
