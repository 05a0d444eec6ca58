"""A sweep's training: every unfinished cell of a task (``train_task``), the cells at one resume
point trained as one compiled program, each cell a group of members (``train_cells``); then the
final evaluation and the physics checks (``experiments.checks``) and each cell's files
(``experiments.results.write_cell``). Also the rule that ends a task once its training success
has plateaued (``plateau_rule``) and the cells' TensorBoard event files."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from experiments import watchdog
from experiments.cells import CellPlan, plan_cell, resume_step
from experiments.checks import (
    eval_allowance,
    final_episodes,
    final_evaluation,
    physics_checks,
    prepare_evaluations,
)
from experiments.common import log
from experiments.config import SweepConfig
from experiments.results import capped, write_cell
from pghrl_jax.files import write_atomically


def train_task(config: SweepConfig, task: str, out: Path) -> bool:
    """Every unfinished cell of ``task``: cells at the same resume point (and, fine-tuning, from
    the same kind of start) train as one program, each cell its own group of members. False when
    a batch was cut by the time cap and its evaluation deferred (``defer_capped_evaluation``):
    nothing after it runs in this call."""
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
        if not train_cells(config, task, batch, out, code):
            return False
    return True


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
) -> bool:
    """Train ``plans`` as one program, then evaluate and write their cells; False (nothing
    evaluated or written but the checkpoints and metrics) when the time cap cut the training and
    ``config.defer_capped_evaluation`` is on."""
    from pghrl_jax import td3
    from pghrl_jax.envs.registry import make_env
    from pghrl_jax.envs.scene import scene_fingerprint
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
    prepare_evaluations(config, task, td3.stack_group_params(env, groups))
    records_fn, loggers = _tensorboard(config, out, task, plans)
    t0 = time.time()
    try:
        with watchdog.phase(f"[{task}] training"):  # one beat per epoch (progress_fn)
            if config.learner != "td3":  # Brax's PPO or SAC: the same result fields, files
                from experiments.brax_learner import train_brax

                result = train_brax(
                    config, task, env, groups, plans, records_fn=records_fn, beat=watchdog.beat
                )
            else:
                result = _train_td3(config, task, env, td3_config, groups, records_fn)
    finally:
        for logger in loggers:
            logger.close()
    train_seconds = time.time() - t0
    if config.defer_capped_evaluation and capped(config, task, result):
        log(
            f"[{task}] {', '.join(p.variant for p in plans)}: stopped by the time cap at "
            f"{result.env_steps:,} of {config.budget(task):,} env steps per seed after "
            f"{train_seconds:.0f} s; checkpoint kept, evaluation deferred to the call that "
            "finishes the budget (re-run the same command to resume)"
        )
        return False
    episodes = final_episodes(config, task)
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
    return True


def _train_td3(config: SweepConfig, task: str, env, td3_config, groups, records_fn):
    from pghrl_jax import td3

    return td3.train(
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
