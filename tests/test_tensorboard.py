"""experiments.tensorboard: metrics.jsonl rows read back from the event files, with the record
framing (length, masked CRC-32C) checked as TensorBoard's reader checks it."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from tensorboardX.crc32c import crc32c
from tensorboardX.proto.event_pb2 import Event, SessionLog

from experiments import tensorboard


def _masked_crc(data: bytes) -> int:
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def read_events(run_dir) -> list[Event]:
    """Every event of every event file in ``run_dir``, in file order."""
    events = []
    for path in sorted(run_dir.glob("events.out.tfevents.*")):
        raw, pos = path.read_bytes(), 0
        while pos < len(raw):
            header = raw[pos : pos + 8]
            (length,) = struct.unpack("<Q", header)
            assert struct.unpack("<I", raw[pos + 8 : pos + 12])[0] == _masked_crc(header)
            data = raw[pos + 12 : pos + 12 + length]
            assert struct.unpack("<I", raw[pos + 12 + length : pos + 16 + length])[
                0
            ] == _masked_crc(data)
            events.append(Event.FromString(data))
            pos += 16 + length
    return events


def read_scalars(run_dir) -> dict[str, dict[int, float]]:
    out: dict[str, dict[int, float]] = {}
    for event in read_events(run_dir):
        for value in event.summary.value:
            out.setdefault(value.tag, {})[event.step] = value.simple_value
    return out


def _row(env_steps, seed, seed_index, ret, loss, success):
    return {
        "env_steps": env_steps,
        "seed": seed,
        "seed_index": seed_index,
        "group": 0,  # which cell of a batched training call: an id, not a metric
        "wall_seconds": 1.5 * env_steps,
        "train/episode_return": ret,
        "critic_loss": loss,
        "eval/success": success,
        "note": "text",
    }


ROWS = [  # two epochs of two seeds; seed 7 has no evaluation at the first epoch
    _row(512, 3, 0, -10.0, 0.5, 0.25),
    _row(512, 7, 1, -20.0, 0.25, None),
    _row(1024, 3, 0, -5.0, 0.125, 0.5),
    _row(1024, 7, 1, -7.0, 0.375, 1.0),
]


def test_rows_round_trip_per_seed_and_mean(tmp_path):
    with tensorboard.TensorBoardLogger(tmp_path / "tb") as logger:
        logger.write(ROWS[:2])  # one epoch per call, as training writes them
        logger.write(ROWS[2:])
    assert sorted(p.name for p in (tmp_path / "tb").iterdir()) == ["mean", "seed_3", "seed_7"]
    for seed in (3, 7):
        got = read_scalars(tmp_path / "tb" / f"seed_{seed}")
        mine = [r for r in ROWS if r["seed"] == seed]
        assert set(got) == {"wall_seconds", "train/episode_return", "critic_loss", "eval/success"}
        for key in got:
            want = {r["env_steps"]: r[key] for r in mine if r[key] is not None}
            assert got[key] == pytest.approx(want, rel=1e-7)  # simple_value is a float32
    mean = read_scalars(tmp_path / "tb" / "mean")
    assert mean["train/episode_return"] == pytest.approx({512: -15.0, 1024: -6.0})
    assert mean["critic_loss"] == pytest.approx({512: 0.375, 1024: 0.25})
    assert mean["eval/success"] == pytest.approx({512: 0.25, 1024: 0.75})  # the seed that has it


def test_a_second_logger_purges_the_epochs_it_rewrites(tmp_path):
    """A resumed run starts a new logger at its first new epoch: TensorBoard hides the earlier
    run's events from that step on (the START marker tensorboardX writes at that step)."""
    with tensorboard.TensorBoardLogger(tmp_path) as logger:
        logger.write(ROWS)
    with tensorboard.TensorBoardLogger(tmp_path) as logger:
        logger.write([_row(1024, 3, 0, -4.0, 0.0625, 0.75)])
    starts = [
        e.step
        for e in read_events(tmp_path / "seed_3")
        if e.HasField("session_log") and e.session_log.status == SessionLog.START
    ]
    assert starts == [512, 1024]


def test_jsonl_conversion_and_bad_rows(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in ROWS) + "\n")
    assert tensorboard.main([str(tmp_path)]) == 0
    got = read_scalars(tmp_path / tensorboard.LOGDIR_NAME / "seed_7")
    assert got["critic_loss"] == pytest.approx({512: 0.25, 1024: 0.375})
    assert np.isclose(got["eval/success"][1024], 1.0) and 512 not in got["eval/success"]
    assert tensorboard.main([str(tmp_path / "nowhere")]) == 2
    with pytest.raises(ValueError, match="env_steps"):
        tensorboard.TensorBoardLogger(tmp_path / "bad").write([{"seed": 0, "critic_loss": 1.0}])
