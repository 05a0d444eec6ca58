"""TensorBoard event files of a training run: the rows of its metrics.jsonl as scalars.

Layout under ``logdir``: ``seed_<seed>/`` per trained seed and ``mean/`` (the mean over the seeds
of each epoch), tags the metric keys (``train/episode_return``, ``critic_loss``, ...), steps the
env steps per seed. View with ``tensorboard --logdir <cell>/tensorboard``.

    python -m experiments.tensorboard <cell> [<cell> ...]

writes the event files of finished cells from their metrics.jsonl (committed results included).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import numbers
import os
import sys
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path

from tensorboardX import SummaryWriter

ID_KEYS = ("env_steps", "seed", "seed_index", "group")  # which row it is, not a metric
MEAN_RUN = "mean"
LOGDIR_NAME = "tensorboard"  # beside metrics.jsonl in a cell folder
_FILE_NUMBERS = itertools.count()


def scalars(record: dict) -> dict[str, float]:
    """The numeric metrics of one metrics.jsonl row (ids, None, booleans and text left out)."""
    return {
        k: float(v)
        for k, v in record.items()
        if k not in ID_KEYS and isinstance(v, numbers.Real) and not isinstance(v, bool)
    }


def mean_over_seeds(rows: list[dict[str, float]]) -> dict[str, float]:
    """Per key, the mean over the rows that have a finite value (a seed may lack a metric)."""
    values: dict[str, list[float]] = defaultdict(list)
    for row in rows:
        for k, v in row.items():
            if math.isfinite(v):
                values[k].append(v)
    return {k: sum(v) / len(v) for k, v in values.items()}


class TensorBoardLogger:
    """Writes metrics.jsonl rows as TensorBoard scalars, one writer per seed plus the mean.

    The first step this logger writes purges later-stepped events left in ``logdir`` by an earlier
    run (TensorBoard hides them): a resumed training run rewrites the epochs after its checkpoint,
    as it does in metrics.jsonl."""

    def __init__(self, logdir: str | os.PathLike, *, flush_secs: int = 30):
        self.logdir = str(logdir)
        self.flush_secs = flush_secs
        self._writers: dict[str, SummaryWriter] = {}
        self._purge_step: int | None = None

    def _writer(self, run: str) -> SummaryWriter:
        if run not in self._writers:
            # tensorboardX names a file by the second it opened: two loggers of one second would
            # share (and truncate) one file without a suffix of their own.
            suffix = f".{os.getpid()}.{next(_FILE_NUMBERS):06d}"  # padded: readers sort by name
            self._writers[run] = SummaryWriter(
                logdir=os.path.join(self.logdir, run),
                flush_secs=self.flush_secs,
                purge_step=self._purge_step,
                filename_suffix=suffix,
            )
        return self._writers[run]

    def write(self, records: Iterable[dict]) -> None:
        """Rows of metrics.jsonl (any number of seeds and epochs): each seed's scalars, then each
        epoch's mean over the seeds given here."""
        rows = list(records)
        for r in rows:
            if not isinstance(r.get("env_steps"), numbers.Integral) or "seed" not in r:
                raise ValueError(
                    f"a metrics row needs an integer 'env_steps' and a 'seed'; got keys "
                    f"{sorted(r)[:6]}"
                )
        if not rows:
            return
        if self._purge_step is None:
            self._purge_step = min(int(r["env_steps"]) for r in rows)
        by_step: dict[int, list[dict[str, float]]] = defaultdict(list)
        for r in rows:
            values = scalars(r)
            writer = self._writer(f"seed_{r['seed']}")
            for key, value in values.items():
                writer.add_scalar(key, value, int(r["env_steps"]))
            by_step[int(r["env_steps"])].append(values)
        for step, step_rows in sorted(by_step.items()):
            writer = self._writer(MEAN_RUN)
            for key, value in mean_over_seeds(step_rows).items():
                writer.add_scalar(key, value, step)
        self.flush()

    def flush(self) -> None:
        for writer in self._writers.values():
            writer.flush()

    def close(self) -> None:
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()

    def __enter__(self) -> TensorBoardLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_from_jsonl(metrics_path: str | os.PathLike, logdir: str | os.PathLike) -> int:
    """All rows of a metrics.jsonl into ``logdir``; returns how many rows."""
    lines = Path(metrics_path).read_text().splitlines()
    rows = [json.loads(line) for line in lines if line.strip()]
    with TensorBoardLogger(logdir) as logger:
        logger.write(rows)
    return len(rows)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.tensorboard", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "cells",
        nargs="+",
        type=Path,
        help="cell folders <folder>/<task>/<variant> holding metrics.jsonl",
    )
    args = parser.parse_args(argv)
    missing = [str(c) for c in args.cells if not (c / "metrics.jsonl").is_file()]
    if missing:
        print(f"error: no metrics.jsonl in {', '.join(missing)}", file=sys.stderr)
        return 2
    for cell in args.cells:
        n = write_from_jsonl(cell / "metrics.jsonl", cell / LOGDIR_NAME)
        print(f"wrote {n} rows to {cell / LOGDIR_NAME}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
