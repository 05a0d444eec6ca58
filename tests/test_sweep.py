"""`python -m experiments.sweep` end to end on CPU (a reduced smoke run), its resume, its errors.

One variant only: each (task, variant) compiles its own training and evaluation programs (~130 s
on 2 cores), and reports comparing variants are tested on synthetic cells (test_stats_report.py).
Every test below reuses the programs that smoke_run compiled, except the relocate cell's (once);
the joint-program tests train two variants in smoke_run's training program.
"""

from __future__ import annotations

import json
import math
import os
import subprocess

import pytest

from experiments import cells, sweep
from experiments.config import resolve

ARGS = [
    "--tasks",
    "lift",
    "--variants",
    "pghrl",
    "--seeds",
    "2",
    "--num-envs",
    "8",
    "--env-steps",
    "512",
    "--eval-every-env-steps",
    "0",
    "--log-every-env-steps",
    "256",
    "--eval-episodes",
    "2",
    "--final-eval-episodes",
    "3",
    "--episode-length",
    "40",
    "--td3",
    "learning_starts=128",
    "--td3",
    "batch_size=32",
    "--no-progress",
    # The filmstrip's rollout program is compiled by play's video test and the main job; here it
    # would only add a compile.
    "--no-render",
]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "run"
    code = sweep.main(ARGS + ["--out", str(out)])
    return out, code


# ---------------------------------------------------------------- the joint program
# Several reward variants in one compiled program give what each variant gives alone. The
# smoke sweep's envs, TD3 config and member count (2 variants x 1 seed against its 1 x 2): the
# same program as smoke_run's, found in the compile cache.
JOINT_VARIANTS = ("pghrl", "task_only")


def _joint_run(variants):
    from pghrl_jax.envs.registry import make_env
    from pghrl_jax.rewards import variant_params
    from pghrl_jax.td3 import MemberGroup, train

    config = resolve(ARGS + ["--out", "unused"])
    env = make_env("lift", episode_length=config.episode_length, **config.train_env_overrides())
    groups = [MemberGroup((0,), variant_params(v)) for v in variants]
    return train(env, config.td3(), num_envs=config.num_envs, total_env_steps=256, groups=groups)


@pytest.fixture(scope="module")
def joint(smoke_run):  # after smoke_run: its compiled training program is reused
    return _joint_run(JOINT_VARIANTS)


def test_each_member_trains_as_its_own_variant_whatever_the_others_run(joint):
    """A member of the joint program learns exactly what it learns when every other member runs
    its variant too: nothing of one variant reaches another. The same compiled program, so bit
    for bit: parameters, physics and logged metrics. Programs of other member counts may
    vectorise the env batch differently (float32 rounding); test_td3 checks those."""
    import jax
    import numpy as np

    for v, (a, b) in zip(JOINT_VARIANTS, joint.group_slices):
        same = _joint_run((v,) * len(JOINT_VARIANTS))
        assert same.group_slices == joint.group_slices
        pick = lambda tree: jax.tree_util.tree_map(lambda x: np.asarray(x)[a:b], tree)  # noqa: E731
        for x, y in zip(
            jax.tree_util.tree_leaves(pick(joint.policy_params)),
            jax.tree_util.tree_leaves(pick(same.policy_params)),
        ):
            np.testing.assert_array_equal(x, y, err_msg=v)
        np.testing.assert_array_equal(
            pick(joint.state.collect.env_state.obs),
            pick(same.state.collect.env_state.obs),
            err_msg=v,
        )
        g = joint.group_slices.index((a, b))
        rows = [r for r in joint.history if r["group"] == g]
        same_rows = [r for r in same.history if r["group"] == g]
        assert rows and len(rows) == len(same_rows)
        for r, s in zip(rows, same_rows):
            for key in ("seed", "env_steps", "train/episode_return", "critic_loss", "q_mean"):
                assert r.get(key) == s.get(key) or (
                    np.isnan(r.get(key)) and np.isnan(s.get(key))
                ), (v, key)
    assert joint.history[-1]["critic_updates"] > 0  # the epoch did learn


def test_variants_differ_in_the_joint_program(joint):
    # Same seeds, different rewards: the task-only members must not be copies of pghrl's.
    import jax
    import numpy as np

    (a0, b0), (a1, b1) = joint.group_slices[:2]
    x = jax.tree_util.tree_leaves(joint.critic_params)[0]
    assert not np.allclose(np.asarray(x)[a0:b0], np.asarray(x)[a1:b1])


def _finite_numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _finite_numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _finite_numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def test_smoke_sweep_writes_a_readable_folder(smoke_run):
    out, code = smoke_run
    assert code == 0
    config = json.loads((out / "config.json").read_text())
    assert config["sweep"]["variants"] == ["pghrl"]
    assert config["td3"]["batch_size"] == 32
    cell = out / "lift" / "pghrl"
    for name in ("metrics.jsonl", "eval.json", "trace.json", "done.json", "policy.msgpack"):
        assert (cell / name).exists(), name
    rows = [json.loads(l) for l in (cell / "metrics.jsonl").read_text().splitlines()]
    assert {r["seed"] for r in rows} == {0, 1}
    assert all(r["env_steps"] > 0 for r in rows)
    evals = json.loads((cell / "eval.json").read_text())
    assert set(evals) == {"0", "1"}
    assert {size: len(m["success"]) for size, m in evals["0"].items()} == {
        "-5%": 3,
        "0%": 3,
        "+5%": 3,
    }
    trace = json.loads((cell / "trace.json").read_text())["0"]
    assert all(
        abs(x - 0.065) < 1e-6 for x in trace["cube_side"]
    )  # the traced episode: training size
    assert all(x in (0.0, 1.0) for m in evals["0"].values() for x in m["success"])
    assert all(m["invalid"] == [0, 0, 0] and len(m["lifted"]) == 3 for m in evals["0"].values())
    summary = json.loads((out / "summary.json").read_text())
    numbers = list(_finite_numbers(summary))
    assert numbers and all(math.isfinite(x) for x in numbers)
    md = (out / "summary.md").read_text()
    assert "PG-H-RL" in md and "Task Only" not in md
    assert summary["tasks"]["lift"]["training_runs"]["pghrl"]["linked_from"] is None  # trained here
    assert "trained in" not in md
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert "learning_curves_lift.png" in pngs and "reward_evolution_lift.png" in pngs
    assert all((out / p).stat().st_size > 1000 for p in pngs)


def test_rerun_skips_finished_cells(smoke_run, capsys):
    out, _ = smoke_run
    before = (out / "lift" / "pghrl" / "metrics.jsonl").read_text()
    assert sweep.main(ARGS + ["--out", str(out), "--no-render", "--no-report"]) == 0
    text = capsys.readouterr().out
    assert text.count("finished earlier: skipped") == 1
    assert (out / "lift" / "pghrl" / "metrics.jsonl").read_text() == before


def test_report_only_rewrites_the_summary_without_training(smoke_run, capsys):
    out, _ = smoke_run
    before = (out / "lift" / "pghrl" / "metrics.jsonl").read_text()
    (out / "summary.md").unlink()
    assert sweep.main(["--report-only", "--out", str(out), "--no-render"]) == 0
    text = capsys.readouterr().out
    assert "] training" not in text and "resuming" not in text
    assert "variants ['pghrl']" in text
    md = (out / "summary.md").read_text()
    assert "PG-H-RL" in md
    assert (out / "lift" / "pghrl" / "metrics.jsonl").read_text() == before


def test_report_only_without_policy_files(smoke_run, tmp_path, capsys):
    # Committed results may drop policy files (results/README.md): the summary is still rewritten
    # and a filmstrip rendered earlier stays listed.
    import shutil

    out = tmp_path / "no_policies"
    shutil.copytree(
        smoke_run[0], out, ignore=shutil.ignore_patterns("checkpoints", "policy.msgpack")
    )
    (out / "filmstrip_lift.png").write_bytes(b"earlier")
    assert sweep.main(["--report-only", "--out", str(out)]) == 0
    assert "kept the earlier filmstrip_lift.png" in capsys.readouterr().out
    assert "filmstrip_lift.png" in (out / "summary.md").read_text()


def test_report_names_cells_linked_from_another_run(smoke_run, tmp_path):
    # Committed results link cells of earlier runs (results/README.md): the report says where.
    import shutil

    out = tmp_path / "linked"
    (out / "lift").mkdir(parents=True)
    shutil.copy(smoke_run[0] / "config.json", out / "config.json")
    (out / "lift" / "pghrl").symlink_to(smoke_run[0] / "lift" / "pghrl")
    assert sweep.main(["--report-only", "--out", str(out), "--no-render"]) == 0
    runs = json.loads((out / "summary.json").read_text())["tasks"]["lift"]["training_runs"]
    assert runs["pghrl"]["linked_from"] == os.path.relpath(
        (smoke_run[0] / "lift" / "pghrl").resolve(), out.resolve()
    )
    assert "| trained in |" in (out / "summary.md").read_text()


def test_sweep_throughput_reads_the_folder(smoke_run, tmp_path):
    from benchmarks import sweep_throughput

    out, _ = smoke_run
    path = tmp_path / "throughput.json"
    sweep_throughput.main([str(out), "--note", "test", "--out", str(path)])
    rows = {r["variant"]: r for r in json.loads(path.read_text())["rows"]}
    assert set(rows) == {"pghrl"}
    for r in rows.values():
        assert r["seeds"] == 2 and r["env_steps_per_seed"] >= 512
        assert r["env_steps_per_s_all_seeds"] > 0


def test_deferred_evaluation_keeps_the_checkpoint_and_evaluates_once(smoke_run, tmp_path, capsys):
    # Same envs and TD3 config as smoke_run: its compiled lift programs are reused.
    out = tmp_path / "deferred"
    a = ARGS + ["--out", str(out), "--no-report"]
    cut = a + ["--max-train-seconds", "0", "--defer-capped-evaluation"]
    assert sweep.main(cut) == 0
    text = capsys.readouterr().out
    cell = out / "lift" / "pghrl"
    assert "evaluation deferred" in text and "no summary yet" in text
    assert (cell / "checkpoints").is_dir() and (cell / "metrics.jsonl").exists()
    for name in ("done.json", "eval.json", "policy.msgpack"):
        assert not (cell / name).exists(), name
    # The next call resumes from the checkpoint, reaches the budget and evaluates once.
    assert sweep.main(a) == 0
    done = json.loads((cell / "done.json").read_text())
    assert not done["capped"] and done["env_steps"] >= 512 and done["training_calls"] == 2
    assert (cell / "eval.json").exists()


@pytest.mark.slow  # about 7 minutes on 2 cores (relocate's programs); train's resume tests cover the core
@pytest.mark.timeout(1800)  # past the suite's per-test limit
def test_capped_cells_record_their_calls_and_fine_tune_start(smoke_run, tmp_path, capsys):
    # Same envs and TD3 config as smoke_run: its compiled lift programs are reused.
    out = tmp_path / "capped"

    def args(tasks):
        a = list(ARGS)
        a[a.index("--tasks") + 1] = tasks
        # relocate's budget as lift's: resuming it is one epoch, not seven (same programs)
        lift_budget = a[a.index("--env-steps") + 1]
        # no summary: nothing here reads it, and each costs ~14 s of plotting on 2 cores
        return a + [
            "--out",
            str(out),
            "--no-render",
            "--no-report",
            "--finetune-env-steps",
            lift_budget,
        ]

    # A time cap of 0 s stops each cell after its first epoch (256 of 512 env steps).
    assert sweep.main(args("lift,relocate") + ["--max-train-seconds", "0"]) == 0
    lift = json.loads((out / "lift" / "pghrl" / "done.json").read_text())
    relocate = json.loads((out / "relocate" / "pghrl" / "done.json").read_text())
    assert (
        lift["capped"]
        and lift["env_steps"] < lift["budget_env_steps"]
        and lift["training_calls"] == 1
    )
    assert relocate["started_from_lift"] == {
        "env_steps": lift["env_steps"],
        "budget_env_steps": 512,
        "capped": True,
        "from": "checkpoint",
    }
    assert "was stopped by the time cap" in capsys.readouterr().out
    # Without the cap the capped lift cell resumes; its done.json sums both calls.
    assert sweep.main(args("lift")) == 0
    resumed = json.loads((out / "lift" / "pghrl" / "done.json").read_text())
    assert not resumed["capped"] and resumed["env_steps"] >= 512 and resumed["training_calls"] == 2
    assert resumed["train_seconds"] > lift["train_seconds"]
    rows = [
        json.loads(l) for l in (out / "lift" / "pghrl" / "metrics.jsonl").read_text().splitlines()
    ]
    steps = [(r["seed"], r["env_steps"]) for r in rows]
    assert len(steps) == len(set(steps))  # no curve row logged twice
    # A call killed by a hard time limit after its checkpoint leaves no done.json: the resumed
    # cell still counts it, from the checkpoint.
    (out / "relocate" / "pghrl" / "done.json").unlink()
    assert sweep.main(args("relocate")) == 0
    relocated = json.loads((out / "relocate" / "pghrl" / "done.json").read_text())
    assert not relocated["capped"] and relocated["training_calls"] == 2
    # ... and it says what its first call started from, not what lift/pghrl has reached since.
    assert relocated["started_from_lift"] == relocate["started_from_lift"]
    assert relocated["train_seconds"] > relocated["compile_seconds"] > 0


@pytest.mark.slow  # relocate's programs (~200 s on 2 cores, shared with the next test)
@pytest.mark.timeout(1800)
def test_fine_tune_from_committed_lift_results_without_checkpoints(smoke_run, tmp_path, capsys):
    # A results folder brought back from a GPU holds policy files, not checkpoints: relocate
    # starts from the lift actors (same envs and TD3 config as above: compiled programs reused).
    import shutil

    out = tmp_path / "from_results"
    shutil.copytree(
        smoke_run[0] / "lift" / "pghrl",
        out / "lift" / "pghrl",
        ignore=shutil.ignore_patterns("checkpoints"),
    )
    a = list(ARGS)
    a[a.index("--tasks") + 1] = "relocate"
    a += [
        "--out",
        str(out),
        "--no-render",
        "--no-report",
        "--td3",
        "critic_warmup_env_steps=64",
        "--finetune-env-steps",
        "256",
    ]
    assert sweep.main(a) == 0
    text = capsys.readouterr().out
    assert "policy.msgpack (actors only: fresh critics learn alone for 64 env steps)" in text
    done = json.loads((out / "relocate" / "pghrl" / "done.json").read_text())
    assert done["started_from_lift"]["from"] == "policy file" and done["env_steps"] >= 256
    # A lift cell trained on another scene (here: one whose done.json says so) is refused up front.
    from pghrl_jax.envs.scene import scene_fingerprint

    lift_done_path = out / "lift" / "pghrl" / "done.json"
    lift_done = json.loads(lift_done_path.read_text())
    assert lift_done["scene_sha256"] == done["scene_sha256"] == scene_fingerprint()
    shutil.rmtree(out / "relocate")
    lift_done_path.write_text(json.dumps({**lift_done, "scene_sha256": "0" * 16}))
    assert sweep.main(a) == 2
    assert "trained on another MJCF scene" in capsys.readouterr().err
    lift_done_path.write_text(json.dumps(lift_done))
    # Seed k fine-tunes lift seed k: a lift cell of other seed numbers is refused.
    other = tmp_path / "other_seeds"
    shutil.copytree(out / "lift", other / "lift")
    b = [str(other) if x == str(out) else x for x in a]
    assert sweep.main(b + ["--first-seed", "1", "--check-only"]) == 2
    assert "seed k fine-tunes lift seed k" in capsys.readouterr().err
    (out / "lift" / "pghrl" / "policy.msgpack").unlink()
    assert sweep.main(a) == 2
    assert (
        "lift/pghrl in" in (err := capsys.readouterr().err)
        and "neither a checkpoint nor a policy file" in err
    )


def write_clone_folder(folder, **record) -> dict:
    """A folder as experiments.imitate writes it for relocate: two seeds of behavior_cloning's
    actors and normalisers (fitted to random pairs in a few steps) and a bc.json (returned)."""
    import numpy as np

    from pghrl_jax.envs.scene import scene_fingerprint
    from pghrl_jax.td3.checkpoint import save_policy
    from pghrl_jax.td3.config import td3_preset
    from pghrl_jax.td3.imitation import behavior_cloning

    (folder / "relocate" / "cloned").mkdir(parents=True)
    rng = np.random.default_rng(0)
    obs, actions = rng.normal(size=(64, 52)), rng.uniform(-1, 1, size=(64, 9))
    params, normalizer, _ = behavior_cloning(
        td3_preset("smoke"), 52, 9, obs, actions, [0, 1], steps=2, batch_size=8
    )
    save_policy(str(folder / "relocate" / "cloned" / "policy.msgpack"), params, normalizer)
    bc = {
        "config": {"seeds": 2, "td3_preset": "smoke"},
        "scene_sha256": scene_fingerprint(),
        "episode_length": 40,
        "td3_config": json.loads(json.dumps(td3_preset("smoke").to_dict())),
        **record,
    }
    (folder / "relocate" / "cloned" / "bc.json").write_text(json.dumps(bc))
    return bc


@pytest.mark.slow  # relocate's programs, as above
@pytest.mark.timeout(1800)
def test_fine_tune_from_a_cloned_policy(smoke_run, tmp_path, capsys):
    # --start-from: relocate starts from FOLDER/relocate/cloned/policy.msgpack (as experiments.imitate
    # writes it: behavior_cloning's actors and normalisers, here fitted to random pairs in a few
    # steps), not from a lift cell.
    import shutil

    from pghrl_jax.td3.config import td3_preset

    clone = tmp_path / "clone"
    bc = write_clone_folder(clone)
    out = tmp_path / "run"
    a = list(ARGS)
    a[a.index("--tasks") + 1] = "relocate"
    a += [
        "--out",
        str(out),
        "--no-render",
        "--td3",
        "critic_warmup_env_steps=64",
        "--finetune-env-steps",
        "256",
        "--start-from",
        str(clone),
    ]
    for broken, needle in [
        ({**bc, "scene_sha256": "0" * 16}, "another MJCF scene"),
        ({**bc, "config": {"seeds": 3, "td3_preset": "smoke"}}, "holds 3 seeds"),
        ({**bc, "episode_length": 150}, "episodes of 150 steps"),
        (
            {**bc, "td3_config": td3_preset("parallel").to_dict()},
            "actor_hidden_sizes [512, 256, 128]",
        ),
        ({"config": {}}, "not a record of experiments.imitate"),
    ]:
        (clone / "relocate" / "cloned" / "bc.json").write_text(json.dumps(broken))
        assert sweep.main(a + ["--check-only"]) == 2 and needle in capsys.readouterr().err
    (clone / "relocate" / "cloned" / "bc.json").write_text(json.dumps(bc))
    assert sweep.main(a) == 0  # no lift cell in the folder: none is needed
    text = capsys.readouterr().out
    assert f"starting from {clone / 'relocate' / 'cloned' / 'policy.msgpack'} (actors only" in text
    done = json.loads((out / "relocate" / "pghrl" / "done.json").read_text())
    assert done["started_from_lift"] == {
        "from": "cloned policy",
        "path": str(clone / "relocate" / "cloned" / "policy.msgpack"),
    }
    assert "cloned from the scripted expert" in (out / "summary.md").read_text()
    (clone / "relocate" / "cloned" / "policy.msgpack").unlink()
    shutil.rmtree(out)
    assert sweep.main(a) == 2 and "holds no policy.msgpack" in capsys.readouterr().err


def test_a_clone_folder_of_some_seeds_starts_a_call_of_that_many(tmp_path):
    # experiments.clone_seeds: seeds [1] of a two-seed clone folder start a one-seed call.
    from experiments import clone_seeds

    source, out = tmp_path / "clone", tmp_path / "seed1"
    bc = write_clone_folder(
        source, rows=[{"seed": 0, "success_pct": 10.0}, {"seed": 1, "success_pct": 20.0}]
    )
    a = list(ARGS)
    a[a.index("--tasks") + 1], a[a.index("--seeds") + 1] = "relocate", "1"
    with pytest.raises(ValueError, match="holds 2 seeds, this call trains 1"):
        cells.cloned_start(resolve(a + ["--start-from", str(source)]), "relocate")
    assert clone_seeds.main([str(source), str(out), "--tasks", "relocate", "--seeds", "1"]) == 0
    record = json.loads((out / "relocate" / "cloned" / "bc.json").read_text())
    assert record["config"]["seeds"] == 1 and record["rows"] == [bc["rows"][1]]
    assert record["selected_from"] == {"folder": str(source), "seeds": [1]}
    assert cells.cloned_start(resolve(a + ["--start-from", str(out)]), "relocate") == str(
        out / "relocate" / "cloned" / "policy.msgpack"
    )
    assert clone_seeds.main([str(source), str(out), "--tasks", "align", "--seeds", "0"]) == 2


def test_a_folder_saved_before_a_new_option_still_resumes(smoke_run, tmp_path, capsys):
    # config.json of folders written before `start_from` existed lack it: it counts at its default.
    import shutil

    copy = tmp_path / "old"
    shutil.copytree(smoke_run[0], copy, ignore=shutil.ignore_patterns("checkpoints"))
    saved = json.loads((copy / "config.json").read_text())
    del saved["sweep"]["start_from"]
    (copy / "config.json").write_text(json.dumps(saved))
    assert sweep.main(ARGS + ["--out", str(copy), "--check-only"]) == 0
    assert sweep.main(ARGS + ["--out", str(copy), "--check-only", "--start-from", "clones/"]) == 2
    assert (
        "start_from: saved None, now 'clones'" in capsys.readouterr().err
    )  # one spelling: normpath


def _tree(root):
    """Paths under root, and each file's modification time (folders' change when the test renames)."""
    return sorted(
        (str(p.relative_to(root)), p.stat().st_mtime_ns if p.is_file() else 0)
        for p in root.rglob("*")
    )


def test_check_only_makes_the_checks_and_writes_nothing(smoke_run, tmp_path, capsys):
    # What a GPU command would do with a folder, told on the CPU machine before a machine start.
    import shutil

    out = smoke_run[0]
    before = _tree(out)
    assert sweep.main(ARGS + ["--out", str(out), "--check-only"]) == 0
    assert "[lift/pghrl] finished earlier: skipped" in capsys.readouterr().out
    copy = tmp_path / "copy"
    shutil.copytree(
        out / "lift" / "pghrl",
        copy / "lift" / "pghrl",
        ignore=shutil.ignore_patterns("checkpoints"),
    )
    shutil.copy(out / "config.json", copy / "config.json")
    relocate = [*ARGS, "--out", str(copy), "--tasks", "relocate", "--check-only"]
    copied = _tree(copy)
    assert sweep.main(relocate) == 0
    assert "policy.msgpack (actors only" in capsys.readouterr().out
    # A refused call (2026-12-16): the folder's saved config was evaluated on other episode counts.
    assert sweep.main(relocate + ["--final-eval-episodes", "5"]) == 2
    assert "final_eval_episodes: saved 3, now 5" in capsys.readouterr().err
    (copy / "lift" / "pghrl" / "done.json").rename(copy / "lift" / "pghrl" / "done.moved")
    # lift trained by the same call: relocate waits for it, no error
    assert sweep.main([*ARGS, "--out", str(copy), "--tasks", "lift,relocate", "--check-only"]) == 0
    text = capsys.readouterr().out
    assert (
        "[lift/pghrl] training" in text
        and "would fine-tune lift/pghrl once this call has trained it" in text
    )
    assert sweep.main(relocate) == 2 and "include lift" in capsys.readouterr().err
    (copy / "lift" / "pghrl" / "done.moved").rename(copy / "lift" / "pghrl" / "done.json")
    assert _tree(out) == before and _tree(copy) == copied  # nothing written anywhere
    absent = tmp_path / "absent"
    assert sweep.main([*ARGS, "--out", str(absent), "--check-only"]) == 0 and not absent.exists()


def test_run_sweep_sh_check_only(smoke_run, tmp_path):
    # The GPU script's CHECK_ONLY mode on the CPU: the sweep's checks on an empty folder with
    # LIFT_FROM applied, nothing trained; exit 2 where the GPU call would be refused.
    import shutil
    import sys

    # a folder linking the cell of an earlier run, as results/2026-12-relocate-align-pbrs-h100 does
    shutil.copytree(
        smoke_run[0] / "lift" / "pghrl",
        tmp_path / "earlier" / "lift" / "pghrl",
        ignore=shutil.ignore_patterns("checkpoints"),
    )
    lift_from = tmp_path / "results"
    (lift_from / "lift").mkdir(parents=True)
    (lift_from / "lift" / "pghrl").symlink_to(os.path.join("..", "..", "earlier", "lift", "pghrl"))
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(
        os.environ,
        PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"],
        LIFT_FROM=str(lift_from),
        SEEDS="2",
    )

    def run(check, jobs):
        return subprocess.run(
            ["bash", "benchmarks/gpu/run_sweep.sh", jobs, "60", "120", "--num-envs", "8"],
            cwd=repo,
            env=dict(env, CHECK_ONLY=check),
            capture_output=True,
            text=True,
            timeout=300,
        )

    ok = run("fresh", "relocate:pghrl")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "policy.msgpack (actors only" in ok.stdout and "all 1 cell(s) pass" in ok.stdout
    missing = run("fresh", "relocate:pghrl+linear")  # no lift/linear in LIFT_FROM
    assert missing.returncode == 2 and "has no lift/linear" in missing.stdout
    assert run("yes", "relocate:pghrl").returncode == 2


def test_a_folder_of_another_scene_does_not_resume(tmp_path):
    record = sweep.run_record(resolve(ARGS + ["--out", str(tmp_path)]))
    sweep.check_or_write_config(tmp_path, record)  # writes config.json
    sweep.check_or_write_config(tmp_path, record)  # same scene: resumes
    other = sweep.run_record(
        resolve(ARGS + ["--out", str(tmp_path), "--tasks", "align", "--variants", "task_only"])
    )
    sweep.check_or_write_config(tmp_path, other)  # another process's cells: both recorded
    saved = json.loads((tmp_path / "config.json").read_text())["sweep"]
    assert saved["tasks"] == [*record["sweep"]["tasks"], "align"]
    assert saved["variants"] == [*record["sweep"]["variants"], "task_only"]
    changed = sweep.run_record(
        resolve(ARGS + ["--out", str(tmp_path), "--final-eval-episodes", "5"])
    )
    with pytest.raises(
        ValueError, match="final_eval_episodes: saved 3, now 5"
    ):  # names both values
        sweep.check_or_write_config(tmp_path, changed)
    for scene in ({"path": "scene_cube.xml", "sha256": "0" * 16}, None):
        old = json.loads((tmp_path / "config.json").read_text())
        if scene is None:
            old.pop("scene")  # written before scenes were recorded
        else:
            old["scene"] = scene
        (tmp_path / "config.json").write_text(json.dumps(old))
        with pytest.raises(ValueError, match="another MJCF scene"):
            sweep.check_or_write_config(tmp_path, record)


def test_capped_cell_without_checkpoints_says_it_starts_over(tmp_path):
    # Results unpacked without their checkpoints: the cell trains again, and the plan says so.
    cell = tmp_path / "lift" / "pghrl"
    cell.mkdir(parents=True)
    (cell / "done.json").write_text(
        json.dumps({"capped": True, "env_steps": 1024, "budget_env_steps": 2048})
    )
    config = resolve(["--out", str(tmp_path)])
    plan = cells.plan_cell(config, "lift", "pghrl", tmp_path)
    assert not plan.skip and not plan.resuming
    said = plan.describe(config)
    assert "checkpoints are gone" in said and "resuming" not in said


def test_drop_rows_after(tmp_path):
    from pghrl_jax.td3.resume import drop_rows_after as _drop_rows_after

    path = tmp_path / "m.jsonl"
    path.write_text(
        "".join(json.dumps({"env_steps": s, "seed": 0}) + "\n" for s in (256, 512, 768))
    )
    _drop_rows_after(str(path), 512)
    assert [json.loads(l)["env_steps"] for l in path.read_text().splitlines()] == [256, 512]
    _drop_rows_after(str(tmp_path / "missing.jsonl"), 0)  # no file: nothing to do


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--tasks", "juggle"], "unknown task"),
        (["--variants", "magic"], "unknown variant"),
        (["--preset", "huge"], "unknown preset"),
        (["--env-steps", "-5"], "env-steps"),
        (["--tasks", "relocate", "--out", "{tmp}/empty"], "include lift"),
        (["--report-only", "--out", "{tmp}/empty"], "holds no sweep"),
        (["--check-only", "--report-only"], "choose one"),
        (["--out", "{file}/x"], "cannot write"),
        (["--eval-sizes=-0.05,0.05"], "include 0"),
        (
            ["--lift-extra-eval-sizes", "0.4"],
            "cube_side_choices",
        ),  # 0.091 m: beyond the hand's span
        (["--max-train-seconds", "-1"], "max-train-seconds"),
        (["--variants", "pghrl_pbrs", "--td3", "gamma=0.95"], "optimal policy"),
        (["--td3", "finetune_freeze_normalizer=true"], "lift trains from scratch"),
    ],
)
def test_bad_input_fails_before_work(argv, needle, capsys, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    argv = [a.replace("{file}", str(blocker)).replace("{tmp}", str(tmp_path)) for a in argv]
    assert sweep.main(argv) == 2
    assert needle in capsys.readouterr().err


def test_config_resolves_presets_and_overrides():
    c = resolve(
        ["--preset", "gpu", "--seeds", "7", "--env-steps", "2e7", "--td3", "batch_size=1024"]
    )
    assert c.seeds == 7 and c.env_steps == 20_000_000 and c.td3().batch_size == 1024
    assert c.td3().normalize_observations  # the parallel preset
    # Optional fields take JSON's null or Python's None; the string 'None' never reaches the config.
    for spelling in ("null", "None", "none"):
        c = resolve(["--preset", "gpu", "--td3", f"finetune_normalizer_count={spelling}"])
        assert c.td3().finetune_normalizer_count is None
    assert (
        resolve(["--preset", "gpu", "--td3", "finetune_normalizer_count=4096"])
        .td3()
        .finetune_normalizer_count
        == 4096
    )


def test_runs_record_the_code_that_made_them(smoke_run, tmp_path):
    from pghrl_jax.provenance import code_record, code_since

    out, _ = smoke_run
    done = json.loads((out / "lift" / "pghrl" / "done.json").read_text())
    config = json.loads((out / "config.json").read_text())
    assert (
        done["code"]["source_sha256"]
        == config["machine"]["code"]["source_sha256"]
        == code_record()["source_sha256"]
    )
    # The hash follows the sources and nothing else; outside git the commit is unknown, not made up.
    (tmp_path / "pghrl_jax").mkdir()
    (tmp_path / "pghrl_jax" / "a.py").write_text("x = 1\n")
    first = code_record(tmp_path)
    (tmp_path / "pghrl_jax" / "a.pyc").write_bytes(b"cache")
    assert code_record(tmp_path) == first and first["git_commit"] is None
    assert code_since(first, tmp_path) == first
    (tmp_path / "pghrl_jax" / "a.py").write_text("x = 2\n")
    assert code_record(tmp_path)["source_sha256"] != first["source_sha256"]
    # A run whose sources changed while it trained keeps the code it started with and says so.
    assert code_since(first, tmp_path) == {**first, "changed_during_run": code_record(tmp_path)}
