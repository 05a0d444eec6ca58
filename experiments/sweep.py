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
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: offscreen rendering

import numpy as np

from experiments import validate, watchdog
from experiments.common import (
    CELL,
    FINAL_EVAL_RNG,
    eval_entry,
    float32_tolist,
    from_json_values,
    jsonable,
    log,
    write_atomically,
)
from experiments.config import TRAINING_SIDE, SweepConfig, heldout_fields, resolve, size_label
from pghrl_jax.envs.config import TASKS
from pghrl_jax.rewards import VARIANTS

TRACE_KEYS_PREFIX = (
    "reward",
    "gate/",
    "stage",
    "q_vew",
    "dist_obj_hand",
    "object_height",
    "success",
    "cube_side",
)
IGNORED_IN_CONFIG_MATCH = (
    "progress",
    "render",
    "max_train_seconds",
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

    from pghrl_jax.envs.mico import scene_fingerprint, scene_path
    from pghrl_jax.provenance import environment_record
    from pghrl_jax.rewards import RewardConfig

    return {
        "sweep": config.to_dict(),
        "scene": {"path": scene_path().name, "sha256": scene_fingerprint()},
        "td3": config.td3().to_dict(),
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
        f"(seeds {config.first_seed}..{config.first_seed + config.seeds - 1}; a task's variants and seeds train "
        "in one program)",
        f"  budget per seed: lift {config.env_steps:,} env steps; relocate {config.budget('relocate'):,}, "
        f"align {config.budget('align'):,}"
        f" (fine-tuned from {'the cloned policies in ' + config.start_from if config.start_from else 'lift'})"
        + (
            ", each ending early once its training success plateaus"
            if config.stop_on_plateau
            else ""
        )
        + "; "
        f"{config.num_envs} envs; TD3 preset {config.td3_preset!r}",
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
            f"  lift's held-out physics: {', '.join(config.heldout_physics)} (training size)"
        )
    if "mujoco" in config.final_eval_physics:
        lines.append(
            f"  MuJoCo's C engine beside MJX: {config.mujoco_eval_episodes} episodes per seed for "
            + ", ".join(config.final_eval_physics_tasks)
        )
    td3 = config.td3()
    bc_alpha = td3.bc_alpha
    if config.start_from and bc_alpha is None and {"relocate", "align"} & set(config.tasks):
        lines.append(
            "  note: plain TD3 undid the cloned relocation grasp in the 2026-12-18 CPU check"
            " (95 % -> 7 %, one seed); --td3 bc_alpha=2.5 (TD3+BC) kept it"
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


@dataclasses.dataclass(frozen=True)
class CellPlan:
    """What a call does with one cell, decided from the folder before anything is built:
    ``run_cell`` acts on it, ``--check-only`` prints it (a GPU command's refusals show on the CPU
    machine first, not after a machine start)."""

    task: str
    variant: str
    skip: bool = False  # finished earlier
    previous: dict | None = None  # done.json of a cell the time cap stopped (kept until replaced)
    resuming: bool = False  # a finished checkpoint of this cell exists
    lift_done: dict | None = None  # relocate/align: the lift cell's done.json
    init_from: str | None = None  # relocate/align: the lift checkpoint or policy file
    start_kind: str | None = None  # "checkpoint" or "policy file"

    def describe(self, config: SweepConfig) -> str:
        name = f"[{self.task}/{self.variant}]"
        if self.skip:
            return f"{name} finished earlier: skipped"
        lines = []
        if self.previous is not None:
            then = (
                "resuming"
                if self.resuming
                else "its checkpoints are gone, so it trains again from the start"
            )
            lines.append(
                f"{name} was stopped at {self.previous['env_steps']:,} env steps by the time cap: {then}"
            )
        if self.lift_done is not None and self.lift_done.get("capped") and self.previous is None:
            lines.append(
                f"{name} note: lift/{self.variant} was stopped by the time cap at "
                f"{self.lift_done['env_steps']:,} of {self.lift_done['budget_env_steps']:,} env steps; "
                "fine-tuning from there"
            )
        fresh = not self.resuming
        lines.append(
            f"{name} {'resuming' if self.resuming else 'training'}: {config.budget(self.task):,} env steps per seed"
            + (f", starting from {self.init_from}" if self.init_from and fresh else "")
            + (
                f" (actors only: fresh critics learn alone for {config.td3().critic_warmup_env_steps:,} env steps)"
                if self.start_kind == "policy file" and fresh
                else ""
            )
        )
        return "\n".join(lines)


def plan_cell(config: SweepConfig, task: str, variant: str, out: Path) -> CellPlan:
    """The cell's plan; RuntimeError when a relocate/align cell has no usable lift cell to start from."""
    from pghrl_jax.td3.checkpoint import has_checkpoint

    cell = out / task / variant
    previous = None
    if (cell / "done.json").exists():
        previous = json.loads((cell / "done.json").read_text())
        if not previous.get("capped"):
            return CellPlan(task, variant, skip=True)
    lift_done, init_from, start_kind = None, None, None
    if task != "lift" and config.start_from:
        try:
            init_from, start_kind = cloned_start(config, task), "policy file"
        except ValueError as exc:
            raise RuntimeError(
                f"{task}/{variant} starts from --start-from {config.start_from}, but {exc}"
            ) from None
    elif task != "lift":
        try:
            lift_done, (init_from, start_kind) = usable_lift_cell(config, out, variant)
        except ValueError as exc:
            raise RuntimeError(f"{task}/{variant} fine-tunes the lift policy, but {exc}") from None
    # Only a finished checkpoint resumes: a call killed before its first one left config files
    # there, and this call starts over from the lift policy (train ignores init_from on resume).
    return CellPlan(
        task,
        variant,
        previous=previous,
        resuming=has_checkpoint(str(cell / "checkpoints")),
        lift_done=lift_done,
        init_from=init_from,
        start_kind=start_kind,
    )


def resume_step(config: SweepConfig, plan: CellPlan, out: Path) -> int:
    """The env step a cell continues from (0: fresh): cells train together only from one step."""
    from pghrl_jax.td3.checkpoint import latest_checkpoint_step

    return (
        latest_checkpoint_step(str(out / plan.task / plan.variant / "checkpoints"))
        if plan.resuming
        else 0
    )


def train_task(config: SweepConfig, task: str, out: Path) -> None:
    """Every unfinished cell of ``task``: cells at the same resume point (and, fine-tuning, from
    the same kind of start) train as one program, each cell its own group of members."""
    from pghrl_jax.provenance import code_at_start

    code = code_at_start()  # the code this process loaded, before the cells train
    plans = [plan_cell(config, task, v, out) for v in config.variants]
    for plan in plans:
        log(plan.describe(config))
    batches: dict[tuple, list[CellPlan]] = {}
    for plan in plans:
        if not plan.skip:
            key = (resume_step(config, plan, out), plan.start_kind if not plan.resuming else None)
            batches.setdefault(key, []).append(plan)
    for (step, _), batch in sorted(batches.items(), key=lambda kv: -kv[0][0]):
        if len(batches) > 1:
            log(
                f"[{task}] training {', '.join(p.variant for p in batch)} together"
                + (f" from env step {step:,}" if step else "")
            )
        train_cells(config, task, batch, out, code)


def _tensorboard(config: SweepConfig, out: Path, task: str, plans: list[CellPlan]):
    """records_fn writing each cell's rows to <cell>/tensorboard (None when turned off)."""
    if not config.tensorboard:
        return None, []
    from experiments.tensorboard import TensorBoardLogger

    loggers = [TensorBoardLogger(str(out / task / p.variant / "tensorboard")) for p in plans]

    def write(records):
        for i, logger in enumerate(loggers):
            logger.write([r for r in records if r["group"] == i])

    return write, loggers


def train_cells(
    config: SweepConfig, task: str, plans: list[CellPlan], out: Path, code: dict
) -> None:
    from pghrl_jax import td3
    from pghrl_jax.envs.mico import scene_fingerprint
    from pghrl_jax.envs.registry import make_env
    from pghrl_jax.rewards import variant_params

    td3_config = config.td3()
    scene = scene_fingerprint()
    seeds = tuple(range(config.first_seed, config.first_seed + config.seeds))
    groups = []
    for plan in plans:
        cell = out / task / plan.variant
        cell.mkdir(parents=True, exist_ok=True)
        start_path = cell / "started_from_lift.json"  # what the first call started from
        if plan.lift_done is not None and not plan.resuming:
            write_atomically(
                start_path,
                json.dumps(
                    {
                        **{
                            k: plan.lift_done.get(k)
                            for k in ("env_steps", "budget_env_steps", "capped")
                        },
                        "from": plan.start_kind,
                    }
                ),
            )
        elif plan.init_from is not None and not plan.resuming:  # --start-from
            write_atomically(
                start_path, json.dumps({"from": "cloned policy", "path": plan.init_from})
            )
        groups.append(
            td3.MemberGroup(
                seeds,
                variant_params(plan.variant),
                str(cell / "checkpoints"),
                str(cell / "metrics.jsonl"),
                plan.init_from,
            )
        )
    # One env for every variant: the variant is data (env_params), so one program trains them all.
    env = make_env(task, episode_length=config.episode_length, **config.train_env_overrides())
    records_fn, loggers = _tensorboard(config, out, task, plans)
    t0 = time.time()
    try:
        with watchdog.phase(f"[{task}] training"):  # one beat per epoch (progress_fn)
            result = td3.train(
                env,
                td3_config,
                num_envs=config.num_envs,
                total_env_steps=config.budget(task),
                groups=groups,
                eval_env=env,
                eval_every_env_steps=config.eval_every_env_steps or None,
                eval_episodes=config.eval_episodes,
                resume=True,
                progress=config.progress,
                progress_fn=watchdog.beat,
                records_fn=records_fn,
                max_wall_seconds=config.max_train_seconds,
                should_stop=plateau_rule(config.budget(task)) if config.stop_on_plateau else None,
            )
    finally:
        for logger in loggers:
            logger.close()
    train_seconds = time.time() - t0
    episodes = config.final_eval_episodes * len(config.eval_sides(task))
    with watchdog.phase(
        f"[{task}] final evaluation ({episodes} episodes per seed, {len(result.seeds)} members)",
        allowance=eval_allowance(result, episodes, env.episode_length),
    ):
        res = final_evaluation(config, task, result)
    for plan, (a, b) in zip(plans, result.group_slices):
        write_cell(
            config,
            plan,
            out,
            result,
            res,
            a,
            b,
            scene,
            code,
            train_seconds,
            [p.variant for p in plans],
        )
    physics_checks(config, task, plans, out, result)


def eval_allowance(result, episodes: int, episode_length: int) -> float:
    """Seconds an evaluation of ``episodes`` per member may take at 3x the env steps/s training
    ran at (training steps also update the networks: an evaluation step is cheaper). The
    evaluation is one compiled call with no beat inside, so the watchdog allows this much."""
    rows = [r for r in result.history if r.get("sps_all_seeds")]
    if not rows:
        return 0.0
    steps = len(result.seeds) * episodes * episode_length
    return 3.0 * steps / float(rows[-1]["sps_all_seeds"])


def final_evaluation(config: SweepConfig, task: str, result) -> dict:
    """Every member's final evaluation in one program: the same numbered episodes for all."""
    import jax

    from pghrl_jax import td3
    from pghrl_jax.envs.registry import make_env

    sides = config.eval_sides(task)
    # Numbered episodes take the sizes in turn (equal counts), training size first: episode 0 is the
    # one traced for the reward-evolution plots.
    in_turn = tuple(sorted(sides, key=lambda side: side != TRAINING_SIDE))
    eval_env = make_env(task, episode_length=config.episode_length, cube_side_choices=in_turn)
    res = td3.evaluate(
        eval_env,
        result.policy_params,
        result.normalizer,
        num_episodes=config.final_eval_episodes * len(sides),
        rng=jax.random.PRNGKey(FINAL_EVAL_RNG),
        config=config.td3(),
        return_trajectory=True,
        env_params=result.env_params,
    )
    return jax.device_get(res)


def physics_checks(
    config: SweepConfig, task: str, plans: list[CellPlan], out: Path, result
) -> None:
    """Lift's held-out physics (eval_heldout.json) and the C-engine check (eval_mujoco.json) of
    every cell, at the training size, on the final evaluation's episodes."""
    import jax

    from pghrl_jax import td3
    from pghrl_jax.envs.registry import make_env

    heldout = config.heldout_physics if task == "lift" else ()
    use_mujoco = "mujoco" in config.final_eval_physics and task in config.final_eval_physics_tasks
    if not heldout and not use_mujoco:
        return
    rng = jax.random.PRNGKey(FINAL_EVAL_RNG)
    n = config.final_eval_episodes
    per_cell = {p.variant: {} for p in plans}
    for spec in heldout:
        env = make_env(
            task,
            episode_length=config.episode_length,
            fixed_cube_side=TRAINING_SIDE,
            **heldout_fields(spec),
        )
        with watchdog.phase(
            f"[{task}] held-out physics {spec} ({n} episodes per seed)",
            allowance=eval_allowance(result, n, env.episode_length),
        ):
            res = jax.device_get(
                td3.evaluate(
                    env,
                    result.policy_params,
                    result.normalizer,
                    num_episodes=n,
                    rng=rng,
                    config=config.td3(),
                    env_params=result.env_params,
                )
            )
        for plan, (a, b) in zip(plans, result.group_slices):
            per_cell[plan.variant][spec] = {
                str(result.seeds[i]): eval_entry(res, i, np.ones(n, bool)) for i in range(a, b)
            }
    from pghrl_jax.distributed import is_main_process

    for plan in plans:
        if heldout and is_main_process():
            write_atomically(
                out / task / plan.variant / "eval_heldout.json", json.dumps(per_cell[plan.variant])
            )
    if use_mujoco:
        for plan, (a, b) in zip(plans, result.group_slices):
            with watchdog.phase(f"[{task}/{plan.variant}] C-engine check"):
                check = engine_check(config, task, plan.variant, result, a, b)
            if is_main_process():
                write_atomically(out / task / plan.variant / "eval_mujoco.json", json.dumps(check))
            log(
                f"[{task}/{plan.variant}] MuJoCo C engine: {check['mujoco_success']:.3f} against MJX "
                f"{check['mjx_success']:.3f} on the same {check['episodes']} episodes per seed "
                f"(paired exact McNemar p = {check['p_value']:.3g})"
            )


def engine_check(config: SweepConfig, task: str, variant: str, result, a: int, b: int) -> dict:
    """Members [a, b) on the same episodes (training size) in MJX and in MuJoCo's C engine."""
    import jax

    from experiments.stats import mcnemar_exact
    from pghrl_jax.envs.registry import make_env
    from pghrl_jax.rewards import variant_params
    from pghrl_jax.td3.evaluate_engine import evaluate_with_physics

    env = make_env(task, episode_length=config.episode_length, fixed_cube_side=TRAINING_SIDE)
    n, rng = config.mujoco_eval_episodes, jax.random.PRNGKey(FINAL_EVAL_RNG)
    members = lambda tree: jax.tree_util.tree_map(lambda x: x[a:b], tree)
    actor, normalizer = members(result.policy_params), members(result.normalizer)
    params = variant_params(variant)
    out = {}
    for physics in ("mjx", "mujoco"):
        with watchdog.phase(f"{physics}: {n} episodes per seed at the training size"):
            res = jax.device_get(
                evaluate_with_physics(
                    env,
                    actor,
                    normalizer,
                    num_episodes=n,
                    rng=rng,
                    config=config.td3(),
                    physics=physics,
                    env_params=params,
                    progress=config.progress,
                )
            )
        out[physics] = {
            str(result.seeds[a + j]): eval_entry(res, j, np.ones(n, bool)) for j in range(b - a)
        }
    pairs = [
        (x, y)
        for s in out["mjx"]
        for x, y in zip(out["mjx"][s]["success"], out["mujoco"][s]["success"])
        if x is not None and y is not None
    ]
    mjx, mujoco = (np.array([p[i] for p in pairs], float) for i in (0, 1))
    return {
        "episodes": n,
        "physics": out,
        "mjx_success": float(mjx.mean()),
        "mujoco_success": float(mujoco.mean()),
        "difference": float(mujoco.mean() - mjx.mean()),
        "p_value": mcnemar_exact(
            int(np.sum((mjx > 0.5) & (mujoco < 0.5))), int(np.sum((mjx < 0.5) & (mujoco > 0.5)))
        ),
        "test": "exact McNemar on the paired episodes, pooled over seeds",
    }


def write_cell(
    config: SweepConfig,
    plan: CellPlan,
    out: Path,
    result,
    res: dict,
    a: int,
    b: int,
    scene: str,
    code: dict,
    train_seconds: float,
    together: list[str],
) -> None:
    """One cell's files from members [a, b) of a (possibly joint) training call."""
    import jax

    from pghrl_jax.distributed import barrier, host_values, is_main_process
    from pghrl_jax.provenance import code_since
    from pghrl_jax.td3.checkpoint import save_policy

    task, variant = plan.task, plan.variant
    cell = out / task / variant
    sizes, sides = config.sizes_for(task), config.eval_sides(task)
    side_per_ep = np.asarray(res["cube_side/per_episode"])  # (members, episodes)
    seeds = result.seeds[a:b]
    evals, traces = {}, {}
    for i, seed in zip(range(a, b), seeds):
        per_size = {}
        for rel, side in zip(sizes, sides):
            mask = np.isclose(side_per_ep[i], side, atol=1e-5)
            per_size[size_label(rel)] = eval_entry(res, i, mask)
        evals[str(seed)] = per_size
        traces[str(seed)] = {
            k[len("trajectory/") :]: float32_tolist(v[i])
            for k, v in res.items()
            if k.startswith("trajectory/") and k[len("trajectory/") :].startswith(TRACE_KEYS_PREFIX)
        }
    members = lambda tree: jax.tree_util.tree_map(lambda x: x[a:b], tree)
    # Every process of a jax.distributed run reads the members; process 0 writes the files.
    actor, normalizer = host_values((members(result.policy_params), members(result.normalizer)))
    writer = is_main_process()
    if writer:
        save_policy(str(cell / "policy.msgpack"), actor, normalizer)
        write_atomically(cell / "eval.json", json.dumps(evals))
        write_atomically(cell / "trace.json", json.dumps(traces))
    success0 = [_mean_or_nan(evals[s]["0%"]["success"]) for s in evals]
    earlier = plan.previous or {}
    reached_budget = result.env_steps >= config.budget(task)
    done = {
        "env_steps": result.env_steps,
        "budget_env_steps": config.budget(task),
        "capped": not reached_budget and not result.stopped_early,
        "stopped_on_plateau": bool(result.stopped_early),
        # Summed over the training calls this cell took (resumes lose the replay buffer), from
        # the checkpoints: a call killed by a hard time limit after one left no done.json.
        # Training-loop wall, each earlier call up to its last checkpoint; shared by the cells
        # that trained together (trained_with).
        "train_seconds": result.wall_seconds,
        "compile_seconds": result.compile_seconds,
        "training_calls": result.training_calls,
        "trained_with": [v for v in together if v != variant],
        "seeds": list(seeds),
        "success_at_training_size": success0,
        "scene_sha256": scene,
        "code": code_since(code),
    }
    if task != "lift":
        start_path = cell / "started_from_lift.json"
        done["started_from_lift"] = (
            json.loads(start_path.read_text())
            if start_path.exists()
            else earlier.get("started_from_lift")
        )
    if writer:
        write_atomically(cell / "done.json", json.dumps(done, indent=2))
    barrier(f"cell {task}/{variant}")  # the next task plans from these files, on every process
    # A capped cell says so here: its log line is often all a user reads of a GPU call.
    reached = (
        f"stopped by the time cap at {done['env_steps']:,} of {done['budget_env_steps']:,} env steps"
        f" per seed (re-run to resume)"
        if done["capped"]
        else f"{done['env_steps']:,} env steps per seed"
        + (" (training success had plateaued)" if done["stopped_on_plateau"] else "")
    )
    log(
        f"[{task}/{variant}] done in {train_seconds:.0f} s, {reached}; success at 0% per seed: "
        + ", ".join(f"{x:.2f}" for x in success0)
    )


def plateau_rule(budget: int):
    """Stop once the training success (mean over members) has not beaten its earlier best by
    PLATEAU_DELTA over the last PLATEAU_WINDOW log rows, and at least PLATEAU_MIN_FRACTION of the
    budget ran."""

    def should_stop(history: list[dict]) -> bool:
        steps = sorted({r["env_steps"] for r in history})
        if not steps or len(steps) <= PLATEAU_WINDOW:
            return False
        if steps[-1] < PLATEAU_MIN_FRACTION * budget:
            return False
        curve = [
            np.mean(
                [
                    r["train/success"]
                    for r in history
                    if r["env_steps"] == s and r.get("train/success") is not None
                ]
                or [np.nan]
            )
            for s in steps
        ]
        before, window = np.nanmax(curve[:-PLATEAU_WINDOW]), np.nanmax(curve[-PLATEAU_WINDOW:])
        return bool(np.isfinite(before) and window < before + PLATEAU_DELTA)

    return should_stop


PLATEAU_WINDOW = 8  # log rows (the gpu preset: 8 x 262k = 2.1M env steps per seed)
PLATEAU_DELTA = 0.01
PLATEAU_MIN_FRACTION = 0.25


def load_policy(path: Path, template_actor, template_normalizer, seed_index: int):
    """One seed's actor params and normaliser from a cell's policy file."""
    import jax

    from pghrl_jax.td3.checkpoint import load_policy as load_all

    actor, normalizer = load_all(str(path), template_actor, template_normalizer)
    pick = lambda x: jax.tree_util.tree_map(lambda a: a[seed_index], x)
    return pick(actor), pick(normalizer)


def _mean_or_nan(values) -> float:
    """Mean of the finite values; NaN (without numpy's empty-slice warning) when there are none,
    as for a cube size that no episode of a tiny evaluation drew."""
    finite = [float(x) for x in values if x is not None and np.isfinite(x)]
    return float(np.mean(finite)) if finite else float("nan")


def lift_start(out: Path, variant: str) -> tuple[str, str] | None:
    """Where relocate/align start: the lift cell's checkpoint (actors, critics, targets) when it
    is on this machine, else its policy file (actors and normalisers; fresh critics warm up
    first): checkpoints are too big to bring back from a GPU machine, policy files are
    committed with the results. None when the cell has neither."""
    from pghrl_jax.td3.checkpoint import has_checkpoint

    lift = out / "lift" / variant
    ckpt_dir = lift / "checkpoints"
    if has_checkpoint(str(ckpt_dir)):
        return str(ckpt_dir), "checkpoint"
    if (lift / "policy.msgpack").exists():
        return str(lift / "policy.msgpack"), "policy file"
    return None


def derived_outcomes(metrics: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-episode outcomes read off the recorded ones (NaN, an invalid episode, stays NaN).

    A relocation succeeds on position error alone, so a cube dropped back onto the table right
    under a low target counts: ``success_dropped`` (on target, lifted once, on the table at the
    end) names those episodes from ``dropped``, which every eval.json records;
    ``success_lifted`` (on target and off the table at the end) needs ``lifted``, recorded since
    2026-12-16 (commit fecb501).
    """
    derived = {}
    if "success" in metrics and "lifted" in metrics:
        derived["success_lifted"] = metrics["success"] * metrics["lifted"]
    if "success" in metrics and "dropped" in metrics:
        derived["success_dropped"] = metrics["success"] * metrics["dropped"]
    return derived


def load_cells(config: SweepConfig, out: Path) -> tuple[list[dict], dict]:
    from experiments.report import best_cell

    cells, traces = [], {}
    for task in config.tasks:
        for variant in config.variants:
            cell = out / task / variant
            if not (cell / "done.json").exists():
                continue
            evals = json.loads((cell / "eval.json").read_text())
            trace = json.loads((cell / "trace.json").read_text())
            rows = [
                json.loads(l)
                for l in (cell / "metrics.jsonl").read_text().splitlines()
                if l.strip()
            ]
            training = json.loads((cell / "done.json").read_text())
            # A cell linked in from another folder was trained in another run (report: runs_note).
            real = cell.resolve()
            linked_from = (
                None
                if real == out.resolve() / task / variant
                else os.path.relpath(real, out.resolve())
            )
            for seed, per_size in evals.items():
                history = [
                    {**r, "wall_s": r.get("wall_seconds")}
                    for r in rows
                    if str(r.get("seed")) == seed
                ]
                if not any("eval/success" in r for r in history):
                    # No deterministic evaluation during training: curves use the training
                    # episodes' success (exploration noise on); config.json says so.
                    for r in history:
                        if r.get("train/success") is not None:
                            r["eval/success"] = r["train/success"]
                evaluation = {
                    size: {k: from_json_values(v) for k, v in m.items()}
                    for size, m in per_size.items()
                }
                for m in evaluation.values():
                    m.update(derived_outcomes(m))
                cells.append(
                    {
                        "task": task,
                        "variant": variant,
                        "seed": int(seed),
                        "training": training,
                        "linked_from": linked_from,
                        "eval": evaluation,
                        "history": history,
                    }
                )
            # Trace of the variant's best seed, by Table VI's rule (report.best_cell), so the plotted
            # episode is the run the table and the filmstrip show when they pick this variant.
            best = best_cell([c for c in cells if c["task"] == task and c["variant"] == variant])
            best_seed = str(best["seed"]) if best is not None else next(iter(evals))
            traces.setdefault(task, {})[variant] = {
                k: np.asarray(v, dtype=float) for k, v in trace[best_seed].items()
            }
    return cells, traces


def write_results(config: SweepConfig, out: Path) -> None:
    from experiments import report
    from pghrl_jax.distributed import is_main_process

    if not is_main_process():  # process 0 of a jax.distributed run writes the summary
        return

    with watchdog.phase("reading the cells"):
        cells, traces = load_cells(config, out)
    if not cells:
        log("no finished cells yet: nothing to summarise")
        return
    figures = []
    try:
        from experiments import plots

        label = (
            "evaluation success [%]"
            if config.eval_every_env_steps
            else "training-episode success [%] (exploration on)"
        )
        with watchdog.phase("plots"):
            figures = plots.make_all_plots(
                str(out), cells, traces=traces, control_period_s=0.05, success_label=label
            )
        figures = [os.path.relpath(f, out) for f in figures]  # summary.md links relative to itself
    except ImportError as exc:
        log(
            f"plots skipped: matplotlib is not importable ({exc}); run `python -m experiments.sweep "
            f"--out {out} ...` again on a machine with matplotlib to draw them"
        )
    if config.render:
        with watchdog.phase("filmstrip"):
            figures += render_best(config, out, cells)
    record = json.loads((out / "config.json").read_text())
    # Several processes may have trained into this folder: show what the summary covers.
    record["sweep"] = dict(
        record.get("sweep", {}), tasks=list(config.tasks), variants=list(config.variants)
    )
    with watchdog.phase("summary"):
        md, js = report.write_summary(str(out), cells, config=record, figures=figures)
        from experiments.physics_report import append_to_summary

        append_to_summary(out, config.tasks, config.variants)
    log(f"wrote {md} and {js}")


def render_best(config: SweepConfig, out: Path, cells: list[dict]) -> list[str]:
    from experiments.render import RenderUnavailable, render_filmstrip
    from experiments.report import best_cell
    from experiments.report.paper import variant_label
    from pghrl_jax.envs.registry import make_env
    from pghrl_jax.td3.checkpoint import policy_template
    from pghrl_jax.td3.evaluate import make_policy
    from pghrl_jax.td3.networks import make_networks

    figures = []
    for task in config.tasks:
        best = best_cell(
            [c for c in cells if c["task"] == task]
        )  # Table VI's pick, over all variants
        if best is None:
            continue
        variant, seed = best["variant"], best["seed"]
        path = out / f"filmstrip_{task}.png"
        policy_path = out / task / variant / "policy.msgpack"
        if not policy_path.exists():  # results kept without it
            if path.exists():
                figures.append(path.name)
                log(
                    f"kept the earlier {path.name}, rendered from the run that was best then: the best run "
                    f"now is {task}/{variant} seed {seed}, which has no policy file to render"
                )
            else:
                log(f"filmstrip skipped for {task}: {task}/{variant} has no policy file")
            continue
        try:
            env = make_env(
                task, variant, episode_length=config.episode_length, fixed_cube_side=TRAINING_SIDE
            )
            networks = make_networks(config.td3(), env.observation_size, env.action_size)
            policy = make_policy(networks, config.td3())
            seeds = json.loads((out / task / variant / "done.json").read_text())["seeds"]
            template = policy_template(networks, env.observation_size, len(seeds))
            params, normalizer = load_policy(policy_path, *template, seeds.index(seed))
            render_filmstrip(
                env,
                policy,
                params,
                normalizer,
                path,
                seed=seed,
                label=f"{variant_label(variant)} seed {seed}, the best run at the training size",
            )
            figures.append(path.name)
            log(f"rendered {path.name} ({task}, best run: {variant} seed {seed})")
        except RenderUnavailable as exc:
            log(f"filmstrip skipped for {task}: {exc}")
    return figures


def saved_config(out: Path, render: bool) -> SweepConfig:
    """The sweep config saved in ``out``, covering every finished cell found there."""
    saved = json.loads((out / "config.json").read_text())["sweep"]
    saved["td3_overrides"] = tuple(saved.get("td3_overrides", {}).items())
    saved["env_overrides"] = tuple(saved.get("env_overrides", {}).items())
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


def usable_lift_cell(config: SweepConfig, out: Path, variant: str) -> tuple[dict, tuple[str, str]]:
    """lift/<variant>'s done.json and where relocate/align start from it (``lift_start``);
    ValueError saying why it cannot be fine-tuned: unfinished, trained with other seed numbers
    (seed k fine-tunes lift seed k; a one-seed lift cell starts every seed), on another MJCF scene
    (its policy would see observations it never saw), or with neither a checkpoint nor a policy file."""
    from pghrl_jax.envs.mico import scene_fingerprint

    done_path = out / "lift" / variant / "done.json"
    if not done_path.exists():
        raise ValueError(f"lift/{variant} in {out} is not finished (no done.json)")
    done = json.loads(done_path.read_text())
    seeds = list(range(config.first_seed, config.first_seed + config.seeds))
    if "seeds" in done and len(done["seeds"]) > 1 and list(done["seeds"]) != seeds:
        raise ValueError(
            f"lift/{variant} in {out} was trained with seeds {done['seeds']}, this call trains "
            f"seeds {seeds} (--seeds, --first-seed): seed k fine-tunes lift seed k (a one-seed "
            "lift cell would start every seed)"
        )
    if done.get("scene_sha256") != scene_fingerprint():
        raise ValueError(
            f"lift/{variant} in {out} was trained on another MJCF scene than mjcf/ now holds "
            "(done.json scene_sha256); retrain lift on this scene first"
        )
    start = lift_start(out, variant)
    if start is None:
        raise ValueError(
            f"lift/{variant} in {out} has neither a checkpoint nor a policy file to fine-tune from"
        )
    return done, start


#: TD3Config fields a cloned actor was fitted under that must hold for the fine-tuning too: the
#: network (else the file does not load) and what the actor's inputs are (else it loads, and sees
#: inputs it was not fitted on).
CLONE_FIELDS = ("actor_hidden_sizes", "layer_norm", "normalize_observations", "normalizer_clip")


def cloned_start(config: SweepConfig, task: str) -> str:
    """The policy file relocate/align start from with --start-from; ValueError saying why it cannot:
    missing, cloned for another scene or episode length (it would see observations it never saw:
    the observation holds the episode's elapsed fraction), under another actor or normaliser, or
    with another number of seeds than this call trains (one cloned seed would start every seed;
    seed k of this call starts from the k-th cloned seed)."""
    from pghrl_jax.envs.mico import scene_fingerprint

    folder = Path(config.start_from) / task / CELL
    policy, record = folder / "policy.msgpack", folder / "bc.json"
    if not policy.exists() or not record.exists():
        raise ValueError(
            f"{folder} holds no policy.msgpack and bc.json (make them with "
            f"`python -m experiments.imitate --task {task} --out {config.start_from}`)"
        )
    try:
        bc = json.loads(record.read_text())
        scene, seeds, cloned_td3 = bc["scene_sha256"], bc["config"]["seeds"], bc["td3_config"]
        length = bc["episode_length"]
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{record} is not a record of experiments.imitate ({exc!r})") from None
    if scene != scene_fingerprint():
        raise ValueError(
            f"{record} was cloned on another MJCF scene than mjcf/ now holds (scene_sha256)"
        )
    if length != config.env_config(task).horizon:
        raise ValueError(
            f"{policy} was cloned on episodes of {length} steps, this call's {task} episodes have "
            f"{config.env_config(task).horizon}"
        )
    if seeds not in (1, config.seeds):
        raise ValueError(f"{policy} holds {seeds} seeds, this call trains {config.seeds}")
    ours = jsonable(config.td3().to_dict())
    differ = [f for f in CLONE_FIELDS if cloned_td3.get(f) != ours[f]]
    if differ:
        raise ValueError(
            f"{policy} was cloned under another actor or normaliser: "
            + ", ".join(f"{f} {cloned_td3.get(f)!r} (now {ours[f]!r})" for f in differ)
        )
    return str(policy)


def lift_cell_problems(config: SweepConfig, out: Path) -> list[str]:
    """relocate/align without lift in this call start from lift cells already in the folder (or,
    with --start-from, from cloned policies): what is wrong with them, before anything is compiled."""
    if config.start_from:
        problems = []
        for task in [t for t in ("relocate", "align") if t in config.tasks]:
            try:
                cloned_start(config, task)
            except ValueError as exc:
                problems.append(str(exc))
        return problems
    if "lift" in config.tasks or not {"relocate", "align"} & set(config.tasks):
        return []
    problems = []
    for variant in config.variants:
        try:
            usable_lift_cell(config, out, variant)
        except ValueError as exc:
            problems.append(str(exc))
    return problems


def cells_in_training_order(config: SweepConfig) -> list[tuple[str, str]]:
    """(task, variant) in the order a call trains them: lift first (relocate/align fine-tune it)."""
    return [
        (t, v) for t in ("lift", "relocate", "align") if t in config.tasks for v in config.variants
    ]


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
            if config.render and (cell / "policy.msgpack").exists():  # the filmstrip plays one
                check(validate.policy_file, cell / "policy.msgpack")
    for variant in sorted(finetuned):  # the lift policy files relocate/align start from
        done, policy = dones.get(("lift", variant)), out / "lift" / variant / "policy.msgpack"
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
        if (folder / "policy.msgpack").exists():
            check(validate.policy_file, folder / "policy.msgpack")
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
            for task in [t for t in ("lift", "relocate", "align") if t in config.tasks]:
                train_task(config, task, out)
        except KeyboardInterrupt:
            log(f"\ninterrupted: {out} is resumable; run the same command again to continue")
            return 130
        if config.report:
            write_results(with_found_cells(config, out), out)
        else:
            log(
                f"--no-report: summarise later with `python -m experiments.sweep --report-only --out {out}`"
            )
    finished = [
        (t, v)
        for t, v in cells_in_training_order(config)
        if (out / t / v / "policy.msgpack").exists()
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
