"""Shared helpers for benchmarks: hardware/version records, timing, JSON output."""

from __future__ import annotations

import os
import time

from experiments.common import comma_choices, print_table, time_fn, write_json  # noqa: F401
from pghrl_jax.provenance import code_at_start, code_record, code_since, environment_record  # noqa: F401


def compile_concurrently(jobs, max_workers: int | None = None) -> list[tuple[object, float]]:
    """Ahead-of-time compile several programs at once on the host's cores.

    ``jobs``: callables that each return a compiled program (for example
    ``lambda: jax.jit(f).lower(*args).compile()``). XLA compiles with the GIL released, so on a
    16-core GPU host several MJX programs compile in about the time of the slowest; timing then
    runs one program at a time. Returns ``(result, seconds)`` per job, in order.
    """
    from concurrent.futures import ThreadPoolExecutor

    def run(job):
        t0 = time.perf_counter()
        result = job()
        return result, time.perf_counter() - t0

    workers = max_workers or min(len(jobs), os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=max(workers, 1)) as pool:
        return list(pool.map(run, jobs))
