"""Bad input to every command (issue 46): refused in one line naming the option or file, exit 2,
no traceback, before any work, and nothing on disk changed (every file hashed before and after).

Each row is (command, argv, what the error line must name); `{name}` in argv is a path of the
workspace below. No row trains, plays or compiles: the commands run in-process through their
`main(argv)`, on tiny fake cells and on the committed lift cell (read only).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments import compare, imitate, play, sweep, validate

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "results" / "2026-12-lift-squeeze-h200" / "lift" / "pghrl_squeeze"
COMMANDS = {
    "sweep": sweep.main,
    "play": play.main,
    "compare": compare.main,
    "imitate": imitate.main,
}
SWEEP_SMALL = [
    "--tasks",
    "relocate",
    "--variants",
    "pghrl",
    "--seeds",
    "2",
    "--episode-length",
    "40",
    "--td3-preset",
    "smoke",
]

SWEEP = [
    # numbers: finite, integers where counted, in range
    (["--seeds", "inf"], "--seeds: expected an integer"),
    (["--seeds", "1e30", "--check-only"], "--seeds must be an integer <="),
    (["--env-steps", "1e30", "--check-only"], "--env-steps must be an integer <="),
    (
        ["--final-eval-episodes", "1e9", "--check-only"],
        "--final-eval-episodes must be an integer <=",
    ),
    (["--align-env-steps", "-5"], "--align-env-steps must be an integer >= 1"),
    (["--align-env-steps", "0"], "--align-env-steps must be an integer >= 1"),
    (["--num-envs", "0"], "--num-envs must be an integer >= 1"),
    (["--first-seed", "-5"], "--first-seed must be an integer >= 0"),
    (["--episode-length", "0"], "--episode-length must be an integer >= 1"),
    (["--eval-every-env-steps", "-1"], "--eval-every-env-steps must be an integer >= 0"),
    (["--max-train-seconds", "nan"], "--max-train-seconds: expected a finite number"),
    (["--max-train-seconds", "inf"], "--max-train-seconds: expected a finite number"),
    (["--max-train-seconds", "-1"], "--max-train-seconds must be a finite number >= 0"),
    (["--defer-capped-evaluation"], "--defer-capped-evaluation defers the evaluation of a task"),
    (["--stall-timeout", "nan"], "--stall-timeout"),
    (["--eval-sizes", "a,b"], "--eval-sizes: expected comma-separated numbers"),
    (["--eval-sizes", "nan,0"], "--eval-sizes: eval sizes are relative to 0.065 m"),
    (["--lift-extra-eval-sizes", "0.6"], "--lift-extra-eval-sizes: eval sizes are relative"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    # --env / --td3 FIELD=VALUE: known, of its type, once
    (["--env", "foo=1"], "--env foo: unknown field of EnvConfig"),
    (["--env", "lift_height=abc"], '--env lift_height="abc": expected a finite number'),
    (["--env", "task=relocate"], "--env task: set by --tasks"),
    (["--env", "episode_length=10"], "--env episode_length: set by --episode-length"),
    (
        ["--env", "obs_noise_std=0.1", "--env", "obs_noise_std=0.2"],
        "--env obs_noise_std is given twice",
    ),
    (["--env", "friction_scale_range=[1,2,3]"], "expected a list of 2 finite numbers"),
    (["--env", "obs_noise_std=NaN"], "--env obs_noise_std=NaN: expected a finite number"),
    (["--td3", "tau=x"], '--td3 tau="x": expected a finite number'),
    (["--td3", "nope=1"], "--td3 nope: unknown field of TD3Config"),
    (["--td3", "batch_size"], "--td3: expected FIELD=VALUE"),
    (["--td3", "batch_size=1.5"], "--td3 batch_size=1.5: expected an integer"),
    (
        ["--td3", "log_every_env_steps=64"],
        "--td3 log_every_env_steps: set by --log-every-env-steps",
    ),
    (
        ["--td3", "checkpoint_every_env_steps=64"],
        "--td3 checkpoint_every_env_steps: set by --checkpoint-every-env-steps",
    ),
    (["--log-every-env-steps", "0"], "--log-every-env-steps must be an integer >= 1"),
    # jax.distributed settings, before JAX would wait on them
    (["--coordinator", "host"], "--coordinator must be HOST:PORT"),
    (
        ["--coordinator", "host:99999", "--num-processes", "2", "--process-id", "0"],
        "--coordinator must be HOST:PORT",
    ),
    (
        ["--coordinator", "host:1234", "--num-processes", "2", "--process-id", "-1"],
        "--process-id must be an integer >= 0",
    ),
    (
        ["--coordinator", "host:1234"],
        "give --coordinator, --num-processes and --process-id together",
    ),
    # output folder: made and removed now (a probe), never the current folder by accident
    (["--out", ""], "--out: expected a path, got an empty one"),
    (
        ["--out", "/proc/pghrl_no_such/x", "--check-only"],
        "--out: cannot write '/proc/pghrl_no_such/x'",
    ),
    (["--out", "{file}/x", "--check-only"], "is a file, not a folder"),
    (["--out", "{file}", "--check-only"], "--out: '{file}' is a file, expected a folder"),
    (["--start-from", ""], "--start-from: expected a path"),
    # input files: read through and shape-checked, named in the message
    (
        ["--out", "{sweep_list_config}", "--check-only"],
        "{sweep_list_config}/config.json is not a sweep's config.json",
    ),
    (
        ["--out", "{sweep_broken_config}", "--check-only"],
        "{sweep_broken_config}/config.json is not valid JSON",
    ),
    (
        ["--out", "{sweep_done_folder}", "--check-only"],
        "{sweep_done_folder}/lift/pghrl/done.json is a folder",
    ),
    (
        ["--out", "{sweep_done_list}", "--check-only"],
        "{sweep_done_list}/lift/pghrl/done.json is not a cell's done.json",
    ),
    (["--out", "{sweep_capped_done}", "--check-only"], "capped, without env_steps"),
    (
        ["--out", "{sweep_empty_eval}", "--report-only"],
        "{sweep_empty_eval}/lift/pghrl/eval.json is not a cell's eval.json",
    ),
    (
        ["--out", "{sweep_bad_metrics}", "--report-only"],
        "{sweep_bad_metrics}/lift/pghrl/metrics.jsonl line 2 is not a JSON object",
    ),
    (["--out", "{tmp}/nothing_here", "--report-only"], "holds no sweep"),
    (
        SWEEP_SMALL + ["--check-only", "--start-from", "{clone}", "--out", "{tmp}/run"],
        "{clone}/relocate/cloned/policy.msgpack: not a policy file, or a truncated one",
    ),
    (SWEEP_SMALL + ["--start-from", "{clone}", "--out", "{tmp}/run"], "or a truncated one"),
    (
        SWEEP_SMALL + ["--check-only", "--out", "{sweep_truncated_lift}"],
        "lift/pghrl/policy.msgpack: not a policy file",
    ),
]

PLAY = [
    (["{committed}", "--episodes", "-5"], "--episodes must be an integer >= 1, got -5"),
    (["{committed}", "--episodes", "1e30"], "--episodes must be an integer <="),
    (["{committed}", "--episodes", "inf"], "--episodes: expected an integer"),
    (["{committed}", "--episodes", "2.5"], "--episodes: expected an integer"),
    (["{committed}", "--seed-index", "-1"], "--seed-index must be an integer >= 0"),
    (["{committed}", "--rng", "-1"], "--rng must be an integer >= 0"),
    (["{committed}", "--width", "0"], "--width must be an integer >= 1"),
    (["{committed}", "--height", "1e9"], "--height must be an integer <="),
    (["{committed}", "--sizes", "nan"], "--sizes"),
    (["{committed}", "--stall-timeout", "nan"], "--stall-timeout"),
    (["{committed}", "--task", "juggle"], "--task: unknown 'juggle'"),
    (["{committed}", "--variant", "magic"], "--variant: unknown 'magic'"),
    (["{committed}", "--td3-preset", "nope"], "--td3-preset: unknown 'nope'"),
    # --video: checked before any episode is played
    (
        ["{committed}", "--video", "{tmp}/x.txt"],
        "--video {tmp}/x.txt: the file must end in .mp4 or .gif",
    ),
    (["{committed}", "--video", "/proc/pghrl_no_such/x.gif"], "--video: cannot write"),
    (["{committed}", "--video", "{file}/x.gif"], "is a file, not a folder"),
    (["{committed}", "--video", "{existing_gif}"], "--video {existing_gif} exists: pass --force"),
    (["{committed}", "--video", "{folder_gif}", "--force"], "is a folder, expected a file name"),
    (
        ["{committed}", "--video", "{committed}/done.json", "--force"],
        "is one of this command's inputs",
    ),
    (
        ["{committed}", "--video", "{tmp}/v.gif", "--physics", "mujoco"],
        "--video films MJX's episodes",
    ),
    (
        [
            "{committed}",
            "--episodes",
            "1",
            "--sizes",
            "0",
            "--video",
            "{tmp}/v.gif",
            "--video-episodes",
            "3",
        ],
        "numbered 0..0",
    ),
    # input files
    (["{tmp}/nothing"], "no policy file"),
    ([""], "source: expected a path"),
    (
        ["{play_truncated}"],
        "{play_truncated}/policy.msgpack: not a policy file, or a truncated one",
    ),
    (["{play_list_config}"], "config.json is not a sweep's config.json"),
    (["{play_broken_config}"], "config.json is not valid JSON"),
    (["{play_done_shape}"], "{play_done_shape}/done.json is not a cell's done.json"),
    (["{play_done_folder}"], "{play_done_folder}/done.json is a folder"),
    (["{play_env_type}"], 'env field lift_height="high": expected a finite number'),
]

COMPARE = [
    # never overwrite an input, nor an existing file without --force
    (
        ["{cell_a}", "{cell_b}", "--json", "{cell_a}/eval.json"],
        "--json {cell_a}/eval.json is one of this command's inputs",
    ),
    (
        ["{cell_a}", "{cell_b}", "--json", "{cell_b}/done.json", "--force"],
        "is one of this command's inputs",
    ),
    (
        ["{cell_a}", "{cell_b}", "--json", "{existing_json}"],
        "--json {existing_json} exists: pass --force",
    ),
    (["{cell_a}", "{cell_b}", "--json", "{tmp}"], "is a folder, expected a file name"),
    (["{cell_a}", "{cell_b}", "--json", "/proc/pghrl_no_such/c.json"], "--json: cannot write"),
    (["{cell_a}", "{cell_b}", "--json", ""], "--json: expected a path"),
    # each cell once
    (["{cell_a}+{cell_a}", "{cell_b}"], "cell {cell_a} is given twice"),
    (["{cell_a}", "{cell_b}", "{cell_a}"], "cell {cell_a} is given twice"),
    (["{cell_a}", "{cell_b}+{cell_a}"], "cell {cell_a} is given twice"),
    # input files
    (
        ["{cell_a}", "{empty_eval}"],
        "{empty_eval}/eval.json is not a cell's eval.json (the top level holds no seeds)",
    ),
    (["{cell_a}", "{list_eval}"], "{list_eval}/eval.json is not a cell's eval.json"),
    (["{cell_a}", "{folder_eval}"], "{folder_eval}/eval.json is a folder"),
    (["{cell_a}", "{broken_eval}"], "{broken_eval}/eval.json is not valid JSON"),
    (["{cell_a}", "{text_success}"], "['success'] must be a list of numbers or nulls"),
    (["{cell_a}", "{list_done}"], "{list_done}/done.json is not a cell's done.json"),
    (["{cell_a}", "{bad_mujoco}"], "{bad_mujoco}/eval_mujoco.json is not a C-engine check"),
    (["{cell_a}", "{other_sizes}"], "share no cube size or physics check"),
    (["{cell_a}"], "give at least two cells"),
    (["{cell_a}", "{tmp}/nothing"], "not a finished cell"),
    (["{cell_a}+", "{cell_b}"], "empty cell path"),
    (["{cell_a}", "{cell_b}", "--bogus"], "unrecognized arguments"),
]

IMITATE = [
    (["--learning-rate", "inf"], "--learning-rate: expected a finite number"),
    (["--learning-rate", "nan"], "--learning-rate: expected a finite number"),
    (["--learning-rate", "0"], "--learning-rate must be a finite number > 0"),
    (["--first-seed", "-5"], "--first-seed must be an integer >= 0, got -5"),
    (["--demo-seed", "-1"], "--demo-seed must be an integer >= 0"),
    (["--seeds", "inf"], "--seeds: expected an integer"),
    (["--seeds", "0"], "--seeds must be an integer >= 1"),
    (["--demos", "1e30"], "--demos must be an integer <="),
    (["--eval-episodes", "0"], "--eval-episodes must be an integer >= 1"),
    (["--steps", "1.5"], "--steps: expected an integer"),
    (["--batch-size", "0"], "--batch-size must be an integer >= 1"),
    (["--dagger-rounds", "-1"], "--dagger-rounds must be an integer >= 0"),
    (["--stall-timeout", "nan"], "--stall-timeout"),
    (["--task", "lift"], "--task: 'lift' is not cloned"),
    (["--td3-preset", "nope"], "--td3-preset: unknown 'nope'"),
    (["--out", "/proc/pghrl_no_such/x"], "--out: cannot write"),
    (["--out", "{file}"], "--out: '{file}' is a file, expected a folder"),
    (["--out", ""], "--out: expected a path"),
    (["--out", "{imitate_done}"], "holds an earlier run's bc.json: pass --force"),
    (["--out", "{imitate_bad_demos}"], "{imitate_bad_demos}/relocate/demos.npz is not a recording"),
    (["--out", "{imitate_bad_demos}", "--force"], "delete it to record it again"),
    (["--bogus"], "unrecognized arguments"),
]

CASES = (
    [("sweep", *c) for c in SWEEP]
    + [("play", *c) for c in PLAY]
    + [("compare", *c) for c in COMPARE]
    + [("imitate", *c) for c in IMITATE]
)


def _write_cell(cell: Path, evals=None, done=None) -> Path:
    cell.mkdir(parents=True)
    evals = (
        {"0": {"0%": {"success": [1.0, 0.0, 1.0]}}, "1": {"0%": {"success": [0.0, None, 1.0]}}}
        if evals is None
        else evals
    )
    (cell / "eval.json").write_text(evals if isinstance(evals, str) else json.dumps(evals))
    (cell / "done.json").write_text(
        json.dumps({"env_steps": 1024, "scene_sha256": "abc"} if done is None else done)
    )
    return cell


def _sweep_folder(root: Path, config: str | None = '{"sweep": {}}') -> Path:
    (root / "lift" / "pghrl").mkdir(parents=True)
    if config is not None:
        (root / "config.json").write_text(config)
    return root / "lift" / "pghrl"


def _play_cell(root: Path, config=None, done=None, policy: bytes | None = None) -> Path:
    """A results folder whose cell links the committed policy (or holds ``policy`` bytes)."""
    cell = root / "lift" / "pghrl_squeeze"
    cell.mkdir(parents=True)
    if policy is None:
        (cell / "policy.msgpack").symlink_to(COMMITTED / "policy.msgpack")
    else:
        (cell / "policy.msgpack").write_bytes(policy)
    saved = (COMMITTED.parent.parent / "config.json").read_text()
    (root / "config.json").write_text(saved if config is None else config)
    if isinstance(done, str):
        (cell / "done.json").write_text(done)
    elif done is not None:  # a folder where the file should be
        (cell / "done.json").mkdir()
    return cell


@pytest.fixture(scope="module")
def ws(tmp_path_factory) -> dict[str, str]:
    """The workspace: tiny fake cells and folders, one per kind of bad file."""
    tmp = tmp_path_factory.mktemp("cli_inputs")
    (tmp / "a_file").write_text("not a folder")
    (tmp / "existing.gif").write_bytes(b"GIF89a")
    (tmp / "folder.gif").mkdir()
    (tmp / "existing.json").write_text("{}")
    paths = {
        "tmp": tmp,
        "file": tmp / "a_file",
        "committed": COMMITTED,
        "existing_gif": tmp / "existing.gif",
        "folder_gif": tmp / "folder.gif",
        "existing_json": tmp / "existing.json",
    }
    # compare
    paths["cell_a"] = _write_cell(tmp / "run1" / "lift" / "pghrl")
    paths["cell_b"] = _write_cell(tmp / "run2" / "lift" / "task_only")
    paths["empty_eval"] = _write_cell(tmp / "empty" / "lift" / "pghrl", evals={})
    paths["list_eval"] = _write_cell(tmp / "list" / "lift" / "pghrl", evals=[1, 2])
    folder_eval = tmp / "folder" / "lift" / "pghrl"
    (folder_eval / "eval.json").mkdir(parents=True)
    paths["folder_eval"] = folder_eval
    paths["broken_eval"] = _write_cell(
        tmp / "broken" / "lift" / "pghrl", evals='{"0": {"0%": {"succ'
    )
    paths["text_success"] = _write_cell(
        tmp / "text" / "lift" / "pghrl", evals={"0": {"0%": {"success": "yes"}}}
    )
    paths["list_done"] = _write_cell(tmp / "listdone" / "lift" / "pghrl", done=[1024])
    paths["bad_mujoco"] = _write_cell(tmp / "mujoco" / "lift" / "pghrl")
    (paths["bad_mujoco"] / "eval_mujoco.json").write_text("{}")
    paths["other_sizes"] = _write_cell(
        tmp / "sizes" / "lift" / "pghrl", evals={"0": {"+5%": {"success": [1.0]}}}
    )
    # sweep
    paths["sweep_list_config"] = _sweep_folder(tmp / "sw_list", '{"sweep": []}').parent.parent
    paths["sweep_broken_config"] = _sweep_folder(tmp / "sw_broken", '{"sweep": {').parent.parent
    (_sweep_folder(tmp / "sw_done_folder", None) / "done.json").mkdir()
    paths["sweep_done_folder"] = tmp / "sw_done_folder"
    (_sweep_folder(tmp / "sw_done_list", None) / "done.json").write_text("[]")
    paths["sweep_done_list"] = tmp / "sw_done_list"
    (_sweep_folder(tmp / "sw_capped", None) / "done.json").write_text('{"capped": true}')
    paths["sweep_capped_done"] = tmp / "sw_capped"
    for name, metrics in (
        ("sweep_empty_eval", ""),
        ("sweep_bad_metrics", '{"env_steps": 1}\n[1]\n'),
    ):
        cell = _sweep_folder(tmp / name)
        (cell / "done.json").write_text('{"seeds": [0]}')
        (cell / "eval.json").write_text(
            "{}" if name == "sweep_empty_eval" else json.dumps({"0": {"0%": {"success": [1.0]}}})
        )
        (cell / "trace.json").write_text('{"0": {}}')
        (cell / "metrics.jsonl").write_text(metrics)
        paths[name] = tmp / name
    truncated = (COMMITTED / "policy.msgpack").read_bytes()[:5000]
    lift = _sweep_folder(tmp / "sw_truncated_lift", None)
    (lift / "done.json").write_text(
        json.dumps({"seeds": [0, 1], "scene_sha256": "x", "env_steps": 1})
    )
    (lift / "policy.msgpack").write_bytes(truncated)
    paths["sweep_truncated_lift"] = tmp / "sw_truncated_lift"
    paths["clone"] = _clone_folder(tmp / "clone", truncated)
    # play
    paths["play_truncated"] = _play_cell(tmp / "p_trunc", policy=truncated)
    paths["play_list_config"] = _play_cell(tmp / "p_list", config="[1, 2]")
    paths["play_broken_config"] = _play_cell(tmp / "p_broken", config='{"td3": ')
    paths["play_done_shape"] = _play_cell(tmp / "p_done", done='{"seeds": "all"}')
    paths["play_done_folder"] = _play_cell(tmp / "p_done_dir", done=True)
    saved = json.loads((COMMITTED.parent.parent / "config.json").read_text())
    saved["env"]["lift"]["lift_height"] = "high"
    paths["play_env_type"] = _play_cell(tmp / "p_env", config=json.dumps(saved))
    # imitate
    done = tmp / "imit_done" / "relocate" / "cloned"
    done.mkdir(parents=True)
    (done / "bc.json").write_text("{}")
    paths["imitate_done"] = done.parent.parent
    bad = tmp / "imit_demos" / "relocate"
    bad.mkdir(parents=True)
    (bad / "demos.npz").write_bytes(b"PK\x03\x04 truncated")
    paths["imitate_bad_demos"] = bad.parent
    return {k: str(v) for k, v in paths.items()}


def _clone_folder(root: Path, policy: bytes) -> Path:
    """An experiments.imitate folder for relocate whose bc.json fits SWEEP_SMALL (a real run would
    start from it) and whose policy file is truncated."""
    from experiments.config import resolve
    from pghrl_jax.envs.scene import scene_fingerprint

    config = resolve(SWEEP_SMALL + ["--out", str(root / "unused")])
    cloned = root / "relocate" / "cloned"
    cloned.mkdir(parents=True)
    (cloned / "policy.msgpack").write_bytes(policy)
    (cloned / "bc.json").write_text(
        json.dumps(
            {
                "config": {"seeds": 2},
                "scene_sha256": scene_fingerprint(),
                "episode_length": 40,
                "td3_config": config.td3().to_dict(),
            }
        )
    )
    return root


def _snapshot(*roots: str) -> dict[str, str]:
    """Every path under ``roots``: a file's sha256, or what else it is."""
    seen = {}
    for root in map(Path, roots):
        for p in sorted([root, *root.rglob("*")]):
            if p.is_symlink() or p.is_dir():
                seen[str(p)] = "link" if p.is_symlink() else "folder"
            else:
                seen[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return seen


def _id(case) -> str:
    command, argv, _ = case
    return f"{command}:{' '.join(a.replace('{', '').replace('}', '') for a in argv)[:60]}"


@pytest.mark.parametrize("command, argv, needle", CASES, ids=[_id(c) for c in CASES])
def test_bad_input_is_refused_in_one_line_and_changes_nothing(command, argv, needle, ws, capsys):
    argv = [a.format(**ws) for a in argv]
    if command in ("sweep", "imitate") and "--out" not in argv:
        argv += ["--out", f"{ws['tmp']}/out"]  # never the default folder under the repository
    # The committed cell is hashed where a row reads it (4.8 MB: not for every row).
    roots = (ws["tmp"], str(COMMITTED)) if command == "play" else (ws["tmp"],)
    before = _snapshot(*roots)
    code = COMMANDS[command](argv)
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    assert "Traceback" not in out + err
    errors = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, err
    assert needle.format(**ws) in errors[0], errors[0]
    assert _snapshot(*roots) == before


def test_debug_shows_the_traceback(ws):
    with pytest.raises(validate.BadInput, match="--first-seed"):
        imitate.main(["--first-seed", "-5", "--out", f"{ws['tmp']}/out", "--debug"])
    with pytest.raises(ValueError, match="is one of this command's inputs"):
        compare.main([ws["cell_a"], ws["cell_b"], "--json", f"{ws['cell_a']}/eval.json", "--debug"])


def test_compare_writes_a_new_file_and_overwrites_only_with_force(ws, tmp_path, capsys):
    out = tmp_path / "nested" / "cmp.json"
    assert compare.main([ws["cell_a"], ws["cell_b"], "--json", str(out)]) == 0
    first = out.read_text()
    assert compare.main([ws["cell_a"], ws["cell_b"], "--json", str(out)]) == 2
    assert "exists: pass --force" in capsys.readouterr().err and out.read_text() == first
    assert compare.main([ws["cell_a"], ws["cell_b"], "--json", str(out), "--force"]) == 0


def test_good_arguments_pass_the_checks(ws, tmp_path):
    config, out, _, _ = imitate.parse(
        [
            "--out",
            str(tmp_path / "imit"),
            "--learning-rate",
            "3e-4",
            "--td3-preset",
            "smoke",
            "--steps",
            "2e3",
        ]
    )
    assert (
        config.steps == 2000 and config.learning_rate == 3e-4 and not (tmp_path / "imit").exists()
    )
    assert imitate.parse(["--out", ws["imitate_done"], "--force"])[
        3
    ]  # an earlier clone, replaced on purpose
    args = play.parse_args([ws["committed"], "--video", str(tmp_path / "v.gif"), "--episodes", "2"])
    assert args.episodes == 2 and not (tmp_path / "v.gif").exists()
    assert (
        validate.parse_int("2e7") == 20_000_000
        and validate.parse_int("12345678901234567") == 12345678901234567
    )


def test_the_sweep_sets_the_td3_intervals_where_it_gives_them(tmp_path):
    """log_every / checkpoint_every: the sweep's value where given (every sweep preset gives a
    log interval; the command line replaces it), else the TD3 preset's."""
    from experiments.config import SweepConfig, resolve
    from pghrl_jax.td3.config import td3_preset

    parallel = td3_preset("parallel")
    td3 = SweepConfig(td3_preset="parallel").td3()
    assert (td3.log_every_env_steps, td3.checkpoint_every_env_steps) == (
        parallel.log_every_env_steps,
        parallel.checkpoint_every_env_steps,
    )
    out = ["--out", str(tmp_path / "sweep")]
    td3 = resolve(["--preset", "gpu", *out]).td3()
    assert (td3.log_every_env_steps, td3.checkpoint_every_env_steps) == (262_144, 1_000_000)
    td3 = resolve(["--preset", "gpu", "--log-every-env-steps", "4096", *out]).td3()
    assert td3.log_every_env_steps == 4096
    td3 = resolve(["--preset", "smoke", "--checkpoint-every-env-steps", "512", *out]).td3()
    assert (td3.log_every_env_steps, td3.checkpoint_every_env_steps) == (256, 512)


def test_a_presets_td3_fields_merge_with_the_command_lines(tmp_path):
    """The gpu preset's own TD3 fields reach the TD3 config; --td3 replaces only the fields it
    names, and the printed plan says which fields differ from the TD3 preset."""
    from experiments.config import resolve

    out = ["--out", str(tmp_path / "sweep")]
    preset = dict(resolve(["--preset", "gpu", *out]).td3_overrides)
    assert preset, "the gpu preset sets TD3 fields of its own"
    config = resolve(["--preset", "gpu", "--td3", "exploration_noise_max=0.5", *out])
    td3 = config.td3()
    assert td3.exploration_noise_max == 0.5
    kept = {k: v for k, v in preset.items() if k != "exploration_noise_max"}
    assert kept and all(getattr(td3, k) == v for k, v in kept.items())
    plan = sweep.describe(config)
    assert "exploration_noise_max=0.5" in plan


def test_the_module_exits_2_in_one_line():
    """`python -m experiments.imitate` (its exit code is the process's, not main's return value)."""
    done = subprocess.run(
        [sys.executable, "-m", "experiments.imitate", "--learning-rate", "inf"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "--learning-rate" in errors[0] and "Traceback" not in done.stderr


def test_shape_errors_say_where(tmp_path):
    path = tmp_path / "eval.json"
    path.write_text(json.dumps({"0": {"0%": {"success": [1, "x"]}}}))
    with pytest.raises(
        validate.BadInput, match=r"\['0'\]\['0%'\]\['success'\]\[1\] must be a number or null"
    ):
        validate.read_json(path, validate.EVAL_JSON)
    assert validate.shape_error({"a": 1}, {"a": int, "b?": str}) is None
    assert validate.shape_error({"a": True}, {"a": int}) == "['a'] must be an integer, got a bool"
