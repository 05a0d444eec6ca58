"""The evaluations after a task's training, each on the same numbered episodes for every member
(``FINAL_EVAL_RNG``): the final evaluation at the call's cube sizes (``final_evaluation``), lift's
held-out physics (eval_heldout.json) and MuJoCo's C engine beside MJX with its paired exact
McNemar test (eval_mujoco.json) (``physics_checks``, ``engine_check``), and the time the watchdog
allows a compiled evaluation that beats nowhere inside (``eval_allowance``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments import watchdog
from experiments.cells import CellPlan
from experiments.common import FINAL_EVAL_RNG, eval_entry, log
from experiments.config import TRAINING_SIDE, SweepConfig, heldout_fields
from pghrl_jax.files import write_atomically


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
