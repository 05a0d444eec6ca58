"""`python -m benchmarks.bench_train --profile` at its tiniest, on the point-mass task (CPU, ~30 s)."""

from __future__ import annotations

import json
import math

import pytest

from benchmarks import bench_train, profile_train


@pytest.mark.slow  # nine programs compiled for a benchmark tool (~60 s on 2 cores)
def test_profile_writes_every_phase_and_a_trace(tmp_path, capsys):
    out = tmp_path / "profile.json"
    bench_train.main(
        [
            "--profile",
            "--tiny",
            "--task",
            "point_mass",
            "--members",
            "2",
            "--out",
            str(out),
            "--trace",
            str(tmp_path / "trace"),
            "--trace-epochs",
            "1",
        ]
    )
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["benchmark"] == "train_profile"
    assert data["environment"]["platform"] == "cpu" and data["environment"]["versions"]["jax"]
    (row,) = data["results"]
    assert row["members"] == 2 and row["total_envs"] == 2 * row["num_envs_per_member"]
    assert (
        row["batch_size"] == 32
        and row["updates_per_step"] == data["td3_config"]["updates_per_step"]
    )
    assert row["fused_step_s"] > 0 and row["env_steps_per_s"] > 0 and row["params_finite"]
    assert set(row["phases"]) == set(profile_train.PHASES)
    for name, phase in row["phases"].items():
        assert math.isfinite(phase["share_of_fused"]), name
        assert phase["seconds_per_step"] == phase["seconds_per_call"] * phase["calls_per_step"]
        if name == "actor_update":  # a difference of two programs: within the noise at these shapes
            assert row["delay_update_s"] > 0
        else:
            assert phase["seconds_per_call"] > 0, name
            assert phase["share_of_fused"] > 0, name
        assert name in printed
    assert math.isclose(row["sum_of_phases_s"] + row["unaccounted_s"], row["fused_step_s"])
    assert row["recompiled_on_real_inputs"] == []
    assert list((tmp_path / "trace" / "members_2").rglob("*.xplane.pb"))
