"""experiments.play on the committed squeeze-gated lift policy: the table, the video, and the
one-line refusals (another scene, no GL backend)."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments import play

ROOT = Path(__file__).resolve().parents[1]


def committed_lift_cell() -> Path:
    """The committed squeeze-gated lift cell, wherever its results folder is named."""
    cells = sorted(ROOT.glob("results/*/lift/pghrl_squeeze/policy.msgpack"))
    if not cells:
        pytest.fail("no committed results/*/lift/pghrl_squeeze/policy.msgpack to play")
    return cells[0].parent


def copied_cell(tmp_path: Path, edit_config=None) -> Path:
    """The committed cell in a results folder of its own under tmp_path (its config edited)."""
    cell = committed_lift_cell()
    config = json.loads((cell.parent.parent / "config.json").read_text())
    if edit_config is not None:
        edit_config(config)
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "config.json").write_text(json.dumps(config))
    dest = tmp_path / "res" / "lift" / "pghrl_squeeze"
    dest.mkdir(parents=True)
    for name in ("policy.msgpack", "done.json"):
        shutil.copy(cell / name, dest / name)
    return dest


@pytest.mark.slow  # 136 s of a cold 2-core suite: two programs of the archived scene compile
def test_plays_the_committed_lift_cell_with_a_gif(tmp_path, capsys):
    """Seed 0 of the committed cell plays as its eval.json says it does at the training size (16
    episodes here, 200 there: within one episode for success, two for strict success), and the
    video holds its frames."""
    from PIL import Image

    cell = committed_lift_cell()
    episodes = 16
    video = tmp_path / "lift.gif"
    argv = [str(cell), "--episodes", str(episodes), "--sizes", "0", "--video", str(video)]
    assert play.main(argv + ["--width", "64", "--height", "48"]) == 0
    out = capsys.readouterr().out
    row = re.search(
        rf"^\s*0%\s+65\.00\s+{episodes}\s+0\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)$", out, re.M
    )
    assert row is not None, out
    success, strict, dropped = map(float, row.groups())
    saved = json.loads((cell / "eval.json").read_text())["0"]["0%"]
    one = 100.0 / episodes
    assert abs(success - 100 * np.mean(saved["success"])) <= one + 1e-6, (success, out)
    assert abs(strict - 100 * np.mean(saved["success_strict"])) <= 2 * one + 1e-6, (strict, out)
    assert abs(dropped - 100 * np.mean(saved["dropped"])) <= one + 1e-6, (dropped, out)
    assert re.search(r"^filmed episode 0: (success|no success)", out, re.M), out
    with Image.open(video) as gif:
        assert gif.size == (64, 48) and gif.n_frames > 1


def test_the_film_shows_every_step_then_holds_the_outcome(tmp_path):
    """play's video of the episodes it was handed (no program compiles): every step's frame, then
    half a second on the outcome, at the env's control rate."""
    import types

    from PIL import Image

    from experiments.render import Trajectory, open_renderer
    from pghrl_jax.envs.registry import make_env

    env = make_env("lift", episode_length=4)
    qpos = np.tile(env.mj_model.qpos0, (4, 1))
    qpos[1:, 2] += np.linspace(0.0, 0.1, 3)  # a joint turns: every step's frame differs
    films = [
        Trajectory(
            0.0325, qpos, np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), np.r_[0, 0, 1], 3
        )
    ]
    setup = types.SimpleNamespace(env=env, seed_labels=["seed 0"], film_index=0)
    args = types.SimpleNamespace(video_episodes=[0], video=str(tmp_path / "f.gif"), camera="front")
    renderer = open_renderer(env.mj_model, 64, 48, shadows=False)
    play.write_film(setup, types.SimpleNamespace(films=films), args, renderer)
    fps, hold = 1.0 / env.config.ctrl_dt, round(1.0 / env.config.ctrl_dt / 2)
    with Image.open(tmp_path / "f.gif") as gif:
        assert gif.size == (64, 48) and gif.n_frames >= 3  # Pillow merges repeated frames
        shown = 0.0
        for i in range(gif.n_frames):
            gif.seek(i)
            shown += gif.info["duration"]
    assert abs(shown - 1000.0 * (4 + hold) / fps) <= gif.n_frames  # ms, rounded per frame


def test_refuses_a_policy_trained_on_another_scene(tmp_path, capsys):
    def other_scene(config):
        config["scene"]["sha256"] = "0123456789abcdef"

    cell = copied_cell(tmp_path, other_scene)
    (cell / "done.json").unlink()  # the config alone names the scene here
    assert play.main([str(cell), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "0123456789abcdef" in err[0], err


def test_refuses_bad_arguments_in_one_line(tmp_path, capsys):
    cell = copied_cell(tmp_path)
    assert play.main([str(tmp_path / "nothing")]) == 2
    assert "no policy file" in capsys.readouterr().err
    assert (
        play.main(
            [
                str(cell),
                "--episodes",
                "2",
                "--sizes",
                "0",
                "--video-episodes",
                "2",
                "--video",
                str(tmp_path / "v.gif"),
            ]
        )
        == 2
    )
    assert "numbered 0..1" in capsys.readouterr().err
    assert play.main([str(cell / "policy.msgpack"), "--task", "lift", "--td3-preset", "smoke"]) == 2
    assert "network sizes" in capsys.readouterr().err  # the smoke preset's networks are smaller


def test_without_a_gl_backend_says_so_in_one_line(tmp_path):
    """No display for GLFW: the renderer cannot start, and play stops before any compile."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(MUJOCO_GL="glfw", JAX_PLATFORMS="cpu", PYTHONWARNINGS="ignore")
    argv = [
        sys.executable,
        "-m",
        "experiments.play",
        str(committed_lift_cell()),
        "--episodes",
        "1",
        "--video",
        str(tmp_path / "v.gif"),
    ]
    done = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "MUJOCO_GL=egl" in errors[0], done.stderr
    assert not (tmp_path / "v.gif").exists()


def test_a_policy_of_an_archived_scene_plays_on_that_scene(tmp_path):
    """The committed cells were trained on the capsule-finger scene that mjcf/archive/ keeps:
    check_scene names its scene file, whose fingerprint is the recorded one, and a scene whose
    copy was edited is refused."""
    from pghrl_jax.envs.scene import MJCF_DIR, SCENE_FILE, scene_fingerprint

    source = play.resolve_source(play.parse_args([str(committed_lift_cell())]))
    here = scene_fingerprint()
    archived = play.check_scene(source)
    if source.scene_sha256 == here:
        assert archived is None
        return
    assert archived == MJCF_DIR / "archive" / source.scene_sha256 / SCENE_FILE
    from pghrl_jax.envs.registry import make_env

    assert scene_fingerprint(archived) == source.scene_sha256
    old_env = make_env("lift", "task_only", scene=archived)
    # make_env's cache is keyed by the scene too: the archived scene's env stays its own.
    assert make_env("lift", "task_only").mj_model.ngeom != old_env.mj_model.ngeom
    edited = tmp_path / "mjcf"
    shutil.copytree(MJCF_DIR, edited, ignore=shutil.ignore_patterns("archive"))
    shutil.copytree(archived.parent, edited / "archive" / source.scene_sha256)
    arm = edited / "archive" / source.scene_sha256 / "mico_m1n6s300.xml"
    arm.write_text(arm.read_text().replace('pos="0 0 -0.178"', 'pos="0 0 -0.148"'))
    with pytest.raises(play.PlayError, match="edited"):
        play.check_scene(source, edited)


def test_sensitivity_conditions_are_valid_env_configs_and_bad_arguments_exit():
    """Every condition of the sensitivity study is a valid EnvConfig over the scene's physics
    (a misspelt field would only fail mid-run), one quantity changed each; bad input exits 2."""
    from experiments.studies import sensitivity
    from pghrl_jax.envs.config import EnvConfig

    rows = sensitivity.conditions(list(sensitivity.QUANTITIES))
    assert rows[0][0] == "nominal" and len(rows) == 1 + sum(
        len(s) for _, s in sensitivity.QUANTITIES.values()
    )
    nominal = EnvConfig(**sensitivity.NOMINAL)
    assert not nominal.scales_physics and nominal.obs_noise_std == 0
    for quantity, scale, fields in rows[1:]:
        config = EnvConfig(**{**sensitivity.NOMINAL, **fields})
        changed = {
            f.name
            for f in dataclasses.fields(EnvConfig)
            if getattr(config, f.name) != getattr(nominal, f.name)
        }
        assert changed == set(fields), (quantity, scale)
    for argv in (["x", "--quantities", "gravity"], ["x", "--episodes", "0"], ["x", "--seeds", "a"]):
        with pytest.raises(SystemExit) as exc:
            sensitivity.main(argv)
        assert exc.value.code == 2


def test_sensitivity_writes_each_condition_and_its_table(tmp_path, monkeypatch, capsys):
    """The study's bookkeeping on the committed lift cell, its episodes faked: every condition
    in the JSON with its gap to nominal, the table printed."""
    from experiments.studies import sensitivity

    fake = iter([0.9, 0.5, 0.95])
    monkeypatch.setattr(
        sensitivity,
        "play_condition",
        lambda *a: {
            "success_per_seed": [s := next(fake)],
            "success": s,
            "dropped": 0.0,
            "invalid_episodes": 0,
            "episodes_per_seed": 4,
        },
    )
    cell = Path(__file__).resolve().parents[1] / "results/2026-12-25-study-gpu"
    out = tmp_path / "s.json"
    argv = [str(cell / "lift/pghrl_pbrs"), "--quantities", "obs_noise", "--out", str(out)]
    monkeypatch.setitem(
        sensitivity.QUANTITIES, "obs_noise", (lambda s: {"obs_noise_std": s}, (0.01, 0.05))
    )
    result = sensitivity.main(argv)
    rows = json.loads(out.read_text())["rows"]
    assert [r["scale"] for r in rows] == [None, 0.01, 0.05] == [r["scale"] for r in result["rows"]]
    np.testing.assert_allclose([r["vs_nominal_pts"] for r in rows], [0.0, -40.0, 5.0])
    assert "vs_nominal" in capsys.readouterr().out


def test_exploration_counts_episodes_that_ever_grasp_and_refuses_bad_input(tmp_path, monkeypatch):
    """The exploration study's bookkeeping on the committed lift cell, its rollouts faked: an
    episode counts as graspable / lifted when any of its steps is; each noise gets the runtime
    correlation and std asked for; bad input exits 2 before anything runs."""
    from experiments.studies import exploration

    seen = []

    def fake_rollout_fn(setup, episodes):
        def run(actor, normalizer, key, correlation, std):
            seen.append((float(correlation), float(std)))
            steps = np.zeros((5, episodes))
            grasped = steps.copy()
            grasped[3, : int(std * 10)] = 1.0  # std 0.2: 2 of 8 episodes, at one step
            lifted = steps.copy()
            lifted[4, :1] = float(correlation > 0)
            height = steps.copy()
            height[2] = np.linspace(0.0, 0.007, episodes)  # the cube's bottom, m
            metrics = {"graspable": grasped, "lifted": lifted, "success": steps}
            return {**metrics, "invalid": steps, "object_height": height}

        return run

    monkeypatch.setattr(exploration, "rollout_fn", fake_rollout_fn)
    cell = Path(__file__).resolve().parents[1] / "results/2026-12-25-study-gpu"
    out = tmp_path / "e.json"
    argv = [str(cell / "lift/pghrl_pbrs"), "--seeds", "1", "--episodes", "8"]
    result = exploration.main(
        [*argv, "--correlations", "0,0.9", "--stds", "0.2", "--out", str(out)]
    )
    assert seen == [(0.0, pytest.approx(0.2)), (pytest.approx(0.9), pytest.approx(0.2))]
    rows = json.loads(out.read_text())["rows"]
    assert rows == result["rows"] and [r["seed"] for r in rows] == ["seed 1", "seed 1"]
    assert [r["graspable_ever"] for r in rows] == [0.25, 0.25]
    assert [r["lifted_ever"] for r in rows] == [0.0, 0.125]
    assert rows[0]["cube_bottom_max_mm_median"] == pytest.approx(3.5)
    for bad in (["--correlations", "1"], ["--stds", "x"], ["--seeds", "9"], ["--episodes", "0"]):
        with pytest.raises(SystemExit) as exc:
            exploration.main([*argv, *bad])
        assert exc.value.code == 2
