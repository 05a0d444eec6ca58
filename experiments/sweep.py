"""`python -m experiments.sweep`: the paper's study end to end.

Trains every reward variant on every task over several seeds (the seeds of one task x variant
are vmapped into one compiled program), evaluates the final policies at fixed cube sizes, and
writes a results folder a person can read without code:

    <out>/config.json                       resolved config, versions, device
    <out>/<task>/<variant>/metrics.jsonl    learning curve rows, one per seed and epoch (log/eval/checkpoint)
    <out>/<task>/<variant>/checkpoints/     orbax checkpoints (resume, fine-tuning)
    <out>/<task>/<variant>/eval.json        per seed, per size: per-episode metrics
    <out>/<task>/<variant>/trace.json       per-step reward terms and gates of one episode per seed
    <out>/<task>/<variant>/done.json        what the run did: env steps, calls, seconds, code
    <out>/<task>/<variant>/started_from_lift.json   (relocate/align) the lift cell it started from
                                            (or, with --start-from, the cloned policy)
    <out>/summary.md, summary.json, *.png   tables beside the paper's, plots

Re-running the same command into the same folder skips finished cells and resumes unfinished
ones from their last checkpoint; Ctrl-C leaves a resumable folder.

This module is the command line: ``main``, the checks of the files a call reads
(``input_problems``), ``--check-only``, the folder's config record (config.json and its lock) and
joining a jax.distributed run. The rest lives beside it, each module importing only those above
it: ``experiments.cells`` (what a call does with each cell, where relocate/align start),
``experiments.checks`` (the final evaluation, held-out physics, the C-engine check),
``experiments.results`` (a cell's files, the summary), ``experiments.training`` (the training;
``experiments.brax_learner`` for ``--learner brax_ppo`` / ``brax_sac``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: offscreen rendering

from experiments import validate, watchdog
from experiments.cells import cells_in_training_order, lift_cell_problems, lift_start, plan_cell
from experiments.common import CELL, POLICY_FILE, log
from experiments.config import SweepConfig, resolve, size_label
from experiments.results import write_results
from experiments.training import train_task
from pghrl_jax.envs.config import TASKS
from pghrl_jax.files import jsonable, write_atomically
from pghrl_jax.rewards import VARIANTS

IGNORED_IN_CONFIG_MATCH = (
    "progress",
    "render",
    "max_train_seconds",
    "defer_capped_evaluation",
    "variants",
    "tasks",
    "out",
    "report_only",
    "report",
    "check_only",
    "tensorboard",
    "stop_on_plateau",
    "stall_timeout",
)


def run_record(config: SweepConfig) -> dict:
    import jax

    from pghrl_jax.envs.scene import DEFAULT_SCENE, scene_fingerprint
    from pghrl_jax.provenance import environment_record
    from pghrl_jax.rewards import RewardConfig

    return {
        "sweep": config.to_dict(),
        "scene": {"path": DEFAULT_SCENE.name, "sha256": scene_fingerprint()},
        # The actor and normaliser of every cell (a Brax learner's policy is converted to it).
        "td3": config.td3().to_dict(),
        **({"brax": config.brax().to_dict()} if config.learner != "td3" else {}),
        "env": {t: jsonable(config.env_config(t).__dict__) for t in config.tasks},
        "reward": jsonable(dataclasses.asdict(RewardConfig())),
        "machine": environment_record(),
        "jax_devices": [str(d) for d in jax.devices()],
    }


def check_or_write_config(out: Path, record: dict) -> None:
    """Write ``record`` as the folder's config.json, or check it against the saved one (resume).

    Several processes may train cells into one folder at once (benchmarks/gpu/run_sweep.sh): a
    lock serialises their read-merge-write, so the saved tasks, variants and env configs are those
    of every process; machine, versions and TD3 config are the last process's (all processes of a
    folder share them: the check below)."""
    import fcntl

    from pghrl_jax.distributed import is_main_process

    if not is_main_process():  # process 0 of a jax.distributed run writes; the others check
        if (out / "config.json").exists():
            check_saved_config(out, json.loads((out / "config.json").read_text()), record)
        return
    with open(out / ".config.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        _check_or_write_config(out, record)


def _check_or_write_config(out: Path, record: dict) -> None:
    path = out / "config.json"
    if path.exists():
        old = json.loads(path.read_text())
        check_saved_config(out, old, record)
        record = dict(
            record,
            resumed_at=time.strftime("%Y-%m-%dT%H:%M:%S"),
            first_started=old.get("first_started"),
        )
        # Processes training other tasks or variants into this folder recorded theirs: keep them all.
        record["env"] = {**old.get("env", {}), **record.get("env", {})}
        sweep = dict(record["sweep"])
        for key in ("tasks", "variants"):
            sweep[key] = list(
                dict.fromkeys([*old.get("sweep", {}).get(key, []), *sweep.get(key, [])])
            )
        record["sweep"] = sweep
    else:
        record = dict(record, first_started=time.strftime("%Y-%m-%dT%H:%M:%S"))
    write_atomically(path, json.dumps(record, indent=2))


def check_saved_config(out: Path, old: dict, record: dict) -> None:
    """ValueError when ``record`` (this call) would not resume the sweep saved in ``out``. Fields
    a folder's config.json lacks (added to SweepConfig after it was written) count at their
    defaults, which is what the code that wrote it did."""
    saved = {**jsonable(SweepConfig().to_dict()), **old.get("sweep", {})}
    a = {k: v for k, v in saved.items() if k not in IGNORED_IN_CONFIG_MATCH}
    b = {k: v for k, v in jsonable(record["sweep"]).items() if k not in IGNORED_IN_CONFIG_MATCH}
    if a != b:
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        values = ", ".join(f"{k}: saved {a.get(k)!r}, now {b.get(k)!r}" for k in diff)
        raise ValueError(
            f"{out} holds a sweep with a different config ({values}); "
            "use another --out or the same options to resume"
        )
    old_scene, new_scene = old.get("scene", {}).get("sha256"), record["scene"]["sha256"]
    if old_scene != new_scene:
        raise ValueError(
            f"{out} holds a sweep trained on another MJCF scene (sha256 {old_scene or 'not recorded'}, "
            f"now {new_scene}): its checkpoints would resume on a different model; use another --out"
        )


def describe(config: SweepConfig) -> str:
    lines = [
        f"pghrl_jax sweep, preset {config.preset!r}: "
        f"{'checking (--check-only)' if config.check_only else 'writing to'} {Path(config.out).resolve()}",
        f"  tasks {list(config.tasks)} x variants {list(config.variants)} x {config.seeds} seeds "
        f"(seeds {config.first_seed}..{config.first_seed + config.seeds - 1}; "
        + (
            "a task's variants and seeds train in one program)"
            if config.learner == "td3"
            else f"{config.learner}: each seed of each variant in a Brax call of its own)"
        ),
        f"  budget per seed: lift {config.env_steps:,} env steps; relocate {config.budget('relocate'):,}, "
        f"align {config.budget('align'):,}"
        f" (fine-tuned from {'the cloned policies in ' + config.start_from if config.start_from else 'lift'})"
        + (
            ", each ending early once its training success plateaus"
            if config.stop_on_plateau
            else ""
        )
        + "; "
        f"{config.num_envs} envs; TD3 preset {config.td3_preset!r}"
        + (
            " with " + ", ".join(f"{k}={v}" for k, v in config.td3_overrides)
            if config.td3_overrides
            else ""
        )
        + (" (the actor's; Brax keeps no checkpoints)" if config.learner != "td3" else ""),
        f"  final evaluation: {config.final_eval_episodes} episodes per seed and size at sizes "
        + ", ".join(size_label(s) for s in config.sizes_for("lift"))
        + " (lift)",
    ]
    if config.env_overrides:
        lines.append(
            "  training envs: "
            + ", ".join(f"{k}={v}" for k, v in config.env_overrides)
            + " (the final evaluation uses the scene's own physics)"
        )
    if config.heldout_physics:
        lines.append(
            f"  held-out physics (robustness curve, training size) for "
            f"{', '.join(config.heldout_physics_tasks)}: {', '.join(config.heldout_physics)}"
        )
    if "mujoco" in config.final_eval_physics:
        lines.append(
            f"  MuJoCo's C engine beside MJX: {config.mujoco_eval_episodes} episodes per seed and"
            f" physics condition for " + ", ".join(config.final_eval_physics_tasks)
        )
    td3 = config.td3()
    bc_alpha = td3.bc_alpha
    if config.start_from and bc_alpha is None and {"relocate", "align"} & set(config.tasks):
        lines.append(
            "  note: plain TD3 undid a cloned relocation grasp (docs/research_log.md);"
            " --td3 bc_alpha=2.5 (TD3+BC) kept it"
        )
    elif bc_alpha is not None:
        lines.append(
            f"  TD3+BC: the actor also regresses onto the buffer's actions (bc_alpha {bc_alpha}),"
            " every task of this call"
        )
    if td3.finetune_freeze_normalizer:
        lines.append(
            "  the inherited observation normaliser stays fixed while fine-tuning (finetune_freeze_normalizer)"
        )
    return "\n".join(lines)


def saved_config(out: Path, render: bool) -> SweepConfig:
    """The sweep config saved in ``out``, covering every finished cell found there."""
    saved = json.loads((out / "config.json").read_text())["sweep"]
    saved["td3_overrides"] = tuple(saved.get("td3_overrides", {}).items())
    saved["env_overrides"] = tuple(saved.get("env_overrides", {}).items())
    saved["brax_overrides"] = tuple(saved.get("brax_overrides", {}).items())
    known = {f.name for f in dataclasses.fields(SweepConfig)}
    values = {k: v for k, v in saved.items() if k in known}
    values.update(render=render, progress=False, report_only=True, report=True)
    return with_found_cells(SweepConfig(**values), out)


def with_found_cells(config: SweepConfig, out: Path) -> SweepConfig:
    """``config`` with tasks and variants set to the finished cells in ``out`` (several processes
    may have trained different tasks or variants into one folder; a summary covers them all)."""
    found = [(t, v) for t in TASKS for v in VARIANTS if (out / t / v / "done.json").exists()]
    if not found:
        return config
    return dataclasses.replace(
        config,
        tasks=tuple(dict.fromkeys(t for t, _ in found)),
        variants=tuple(dict.fromkeys(v for _, v in found)),
    )


def input_problems(config: SweepConfig, out: Path) -> list[str]:
    """Every file this call reads before it trains (or, with --report-only, summarises), read
    through and shape-checked: the folder's config.json, the cells' done.json, the policy files
    and clone records relocate/align start from, and the finished cells' results. One line per
    bad file, naming it: a real run and --check-only stop on the same list."""
    problems = []

    def check(fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except validate.BadInput as exc:
            problems.append(str(exc))
            return None

    if (out / "config.json").exists():
        check(
            validate.read_json,
            out / "config.json",
            validate.SWEEP_CONFIG_JSON,
            "a sweep's config.json",
        )
    cells = (
        [(t, v) for t in TASKS for v in VARIANTS if (out / t / v / "done.json").exists()]
        if config.report_only
        else cells_in_training_order(config)
    )
    starts_from_lift = not config.start_from and not config.report_only
    finetuned = {v for t, v in cells if t != "lift"} if starts_from_lift else set()
    dones = {}
    for task, variant in sorted(set(cells) | {("lift", v) for v in finetuned}):
        cell = out / task / variant
        if (cell / "done.json").exists():
            dones[task, variant] = check(_done_record, cell / "done.json")
        if config.report_only and (cell / "done.json").exists():
            check(_finished_cell, cell)
            if config.render and (cell / POLICY_FILE).exists():  # the filmstrip plays one
                check(validate.policy_file, cell / POLICY_FILE)
    for variant in sorted(finetuned):  # the lift policy files relocate/align start from
        done, policy = dones.get(("lift", variant)), out / "lift" / variant / POLICY_FILE
        trained_again = "lift" in config.tasks and (done is None or done.get("capped"))
        if (
            done is not None
            and not trained_again
            and lift_start(out, variant) == (str(policy), "policy file")
        ):
            check(validate.policy_file, policy)
    for task in [t for t in ("relocate", "align") if t in config.tasks and config.start_from]:
        folder = Path(config.start_from) / task / CELL
        if (folder / "bc.json").exists():  # missing files: cloned_start says how to make them
            check(
                validate.read_json,
                folder / "bc.json",
                validate.BC_JSON,
                "a record of experiments.imitate",
            )
        if (folder / POLICY_FILE).exists():
            check(validate.policy_file, folder / POLICY_FILE)
    return problems


def _done_record(path: Path) -> dict:
    """A cell's done.json; a capped one must say where the cap stopped it (the plan reports it)."""
    done = validate.read_json(path, validate.DONE_JSON, "a cell's done.json")
    if done.get("capped") and not {"env_steps", "budget_env_steps"} <= set(done):
        raise validate.BadInput(
            f"{path} is not a cell's done.json (capped, without env_steps and budget_env_steps)"
        )
    return done


def _finished_cell(cell: Path) -> None:
    """The files --report-only reads of a finished cell, shape-checked."""
    evals = validate.read_json(cell / "eval.json", validate.EVAL_JSON, "a cell's eval.json")
    trace = validate.read_json(
        cell / "trace.json", validate.Each(dict, "seeds"), "a cell's trace.json"
    )
    missing = sorted(set(evals) - set(trace))
    if missing:
        raise validate.BadInput(
            f"{cell / 'trace.json'} has no trace of seeds {missing} (eval.json has them)"
        )
    path = cell / "metrics.jsonl"
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise validate.BadInput(f"cannot read {path}: {exc.strerror or exc}") from None
    for number, line in enumerate(lines, 1):
        try:
            row = json.loads(line) if line.strip() else {}
        except json.JSONDecodeError:
            row = None
        if not isinstance(row, dict):
            raise validate.BadInput(f"{path} line {number} is not a JSON object")
    if (cell / "eval_mujoco.json").exists():
        validate.read_json(
            cell / "eval_mujoco.json",
            {**validate.EVAL_MUJOCO_JSON, "p_value": (validate.NUMBER, None)},
            "a C-engine check (eval_mujoco.json)",
        )
    if (cell / "eval_heldout.json").exists():
        validate.read_json(
            cell / "eval_heldout.json", validate.EVAL_HELDOUT_JSON, "a held-out physics check"
        )
        if not all("0%" in per_size for per_size in evals.values()):
            raise validate.BadInput(
                f"{cell / 'eval.json'} has no 0% entry for every seed (eval_heldout.json compares with it)"
            )


def check_only(config: SweepConfig, out: Path) -> int:
    """--check-only: the checks of a training call, without training or writing; 2 if one fails."""
    problems = []
    if (out / "config.json").exists():
        try:
            check_saved_config(
                out, json.loads((out / "config.json").read_text()), run_record(config)
            )
        except ValueError as exc:
            problems.append(str(exc))
    lift_trained_here = set()  # variants whose lift cell this call trains (or resumes) first
    for task, variant in cells_in_training_order(config):
        if task != "lift" and variant in lift_trained_here and not config.start_from:
            # what relocate/align start from is not there yet
            log(f"[{task}/{variant}] would fine-tune lift/{variant} once this call has trained it")
            continue
        try:
            plan = plan_cell(config, task, variant, out)
        except RuntimeError as exc:
            problems.append(str(exc))
            continue
        log(plan.describe(config))
        if task == "lift" and not plan.skip:
            lift_trained_here.add(variant)
    for problem in problems:
        print(f"error: {problem}", file=sys.stderr)
    log(f"--check-only: {len(problems)} problem(s); nothing trained or written in {out}")
    return 2 if problems else 0


def join_distributed(argv) -> None:
    """jax.distributed from the command line or the environment, before JAX picks devices; says
    whom it waits for first (an unreachable coordinator waits), and a failure in one line."""
    from experiments.config import build_parser
    from pghrl_jax.distributed import initialize_from, settings_from

    args = build_parser().parse_args(argv)
    settings = settings_from(args)
    if settings is not None:  # print, not log: JAX must not start before it has joined
        print(
            f"jax.distributed ({settings.source}): joining {settings.coordinator or 'the cluster'}'s "
            "coordinator; this waits until every process of the run has joined",
            flush=True,
        )
    try:
        initialize_from(args, log=log)
    except (RuntimeError, OSError) as exc:  # jaxlib's errors: unreachable, timed out, refused
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise validate.BadInput(f"--coordinator: cannot join the run ({first})") from None


def main(argv=None) -> int:
    try:
        config = resolve(
            argv
        )  # every argument first: nothing below may wait or compile on a bad one
        join_distributed(argv)
        out = Path(config.out)
        if config.report_only and not (out / "config.json").exists():
            raise validate.BadInput(f"--report-only: {out} holds no sweep (no config.json)")
        problems = input_problems(config, out)
        if config.report_only and not problems:
            config = saved_config(out, render=config.render)
    except ValueError as exc:
        return validate.refuse(exc, argv)
    if problems:
        for problem in problems:
            print(f"error: {problem}", file=sys.stderr)
        return validate.EXIT_BAD_INPUT
    if config.report_only:
        log(
            f"pghrl_jax sweep: summarising the finished cells in {out.resolve()} (--report-only): "
            f"tasks {list(config.tasks)}, variants {list(config.variants)}"
        )
        with watchdog.Watchdog("experiments.sweep", config.stall_timeout, log=log):
            write_results(config, out)
        return 0
    problems = lift_cell_problems(config, out)
    if problems:
        print(
            "error: relocate and align start from "
            + (
                f"the cloned policies in --start-from {config.start_from}:"
                if config.start_from
                else "the lift policy: include lift in --tasks, or train lift into this folder first:"
            )
            + "\n  "
            + "\n  ".join(problems),
            file=sys.stderr,
        )
        return 2
    log(describe(config))
    if config.check_only:
        return check_only(config, out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        check_or_write_config(out, run_record(config))
    except ValueError as exc:
        return validate.refuse(exc, argv)
    log(
        json.dumps(
            {"sweep": config.to_dict(), "td3": config.td3().to_dict()}, indent=1, default=str
        )
    )
    with watchdog.Watchdog("experiments.sweep", config.stall_timeout, log=log):
        try:
            finished = all(
                train_task(config, task, out)
                for task in [t for t in ("lift", "relocate", "align") if t in config.tasks]
            )  # all() stops at a task whose evaluation was deferred
        except KeyboardInterrupt:
            log(f"\ninterrupted: {out} is resumable; run the same command again to continue")
            return 130
        if not finished:
            log(f"{out} is resumable: run the same command again to continue (no summary yet)")
            return 0
        if config.report:
            write_results(with_found_cells(config, out), out)
        else:
            log(
                f"--no-report: summarise later with `python -m experiments.sweep --report-only --out {out}`"
            )
    finished = [
        (t, v) for t, v in cells_in_training_order(config) if (out / t / v / POLICY_FILE).exists()
    ]
    if finished:
        task, variant = finished[0]
        log(
            f"watch a trained policy: python -m experiments.play {out / task / variant} --video {task}_{variant}.gif"
            + (f"\nlearning curves: tensorboard --logdir {out}" if config.tensorboard else "")
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
