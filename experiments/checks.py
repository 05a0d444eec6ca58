"""The evaluations after a task's training, each on the same numbered episodes for every member
(``FINAL_EVAL_RNG``): the final evaluation at the call's cube sizes (``final_evaluation``), the
held-out physics (eval_heldout.json: the robustness curve) and MuJoCo's C engine beside MJX with
its paired exact McNemar test (eval_mujoco.json) (``physics_checks``, ``engine_check``), and the
time the watchdog allows a compiled evaluation that beats nowhere inside (``eval_allowance``)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from experiments import watchdog
from experiments.cells import CellPlan
from experiments.common import FINAL_EVAL_RNG, eval_entry, log
from experiments.config import TRAINING_SIDE, SweepConfig
from pghrl_jax.files import compact_json, write_atomically


def eval_allowance(result, episodes: int, episode_length: int) -> float:
    """Seconds an evaluation of ``episodes`` per member may take at 3x the env steps/s training
    ran at (training steps also update the networks: an evaluation step is cheaper). The
    evaluation is one compiled call with no beat inside, so the watchdog allows this much."""
    rows = [r for r in result.history if r.get("sps_all_seeds")]
    if not rows:
        return 0.0
    steps = len(result.seeds) * episodes * episode_length
    return 3.0 * steps / float(rows[-1]["sps_all_seeds"])


def final_episodes(config: SweepConfig, task: str) -> int:
    """The final evaluation's episodes per member: ``final_eval_episodes`` at every size."""
    return config.final_eval_episodes * len(config.eval_sides(task))


def _final_env(config: SweepConfig, task: str):
    """The final evaluation's env: numbered episodes take the sizes in turn (equal counts),
    training size first (episode 0 is the one traced for the reward-evolution plots)."""
    from pghrl_jax.envs.registry import make_env

    in_turn = tuple(sorted(config.eval_sides(task), key=lambda side: side != TRAINING_SIDE))
    return make_env(task, episode_length=config.episode_length, cube_side_choices=in_turn)


def _physics_env(config: SweepConfig, task: str):
    """The physics checks' env: the training size, the conditions in turn."""
    from pghrl_jax.envs.registry import make_env

    return make_env(task, episode_length=config.episode_length, **config.physics_env_fields(task))


def _physics_plan(config: SweepConfig, task: str) -> tuple[int, bool]:
    """(MJX episodes per physics condition, whether the C engine runs); 0: no physics checks."""
    heldout = len(config.physics_conditions(task)) > 1
    use_mujoco = "mujoco" in config.final_eval_physics and task in config.final_eval_physics_tasks
    if not heldout and not use_mujoco:
        return 0, False
    per = max(config.final_eval_episodes, config.mujoco_eval_episodes if use_mujoco else 0)
    return per, use_mujoco


def _overlaps_training() -> bool:
    """Whether a compile on the host overlaps training (which then runs on an accelerator)."""
    import jax

    return jax.default_backend() != "cpu"


def prepare_evaluations(config: SweepConfig, task: str, env_params) -> None:
    """Compile the final evaluation's program and the physics checks' MJX program in background
    threads while the task trains on an accelerator (``env_params``: every member's, as training
    stacks them), and run the C-engine check's first step (its programs, its worker processes),
    so that none waits for its compile afterwards. Not where training runs on
    the CPU: there training needs the cores (research log, 2026-12-24)."""
    import jax

    from pghrl_jax import td3

    if not _overlaps_training():
        return
    members = int(jax.tree_util.tree_leaves(env_params)[0].shape[0])
    td3.prepare_evaluate(
        _final_env(config, task),
        config.td3(),
        num_episodes=final_episodes(config, task),
        num_agents=members,
        return_trajectory=True,
        env_params=env_params,
    )
    per, use_mujoco = _physics_plan(config, task)
    count = len(config.physics_conditions(task))
    if per:
        td3.prepare_evaluate(
            _physics_env(config, task),
            config.td3(),
            num_episodes=per * count,
            num_agents=members,
            env_params=env_params,
        )
    if use_mujoco:
        from pghrl_jax.td3.evaluate_engine import prepare_with_physics

        prepare_with_physics(
            _physics_env(config, task),
            config.td3(),
            num_episodes=config.mujoco_eval_episodes * count,
            num_agents=members,
            physics="mujoco",
            agent_env_params=env_params,
        )


def final_evaluation(config: SweepConfig, task: str, result) -> dict:
    """Every member's final evaluation in one program: the same numbered episodes for all."""
    import jax

    from pghrl_jax import td3

    res = td3.evaluate(
        _final_env(config, task),
        result.policy_params,
        result.normalizer,
        num_episodes=final_episodes(config, task),
        rng=jax.random.PRNGKey(FINAL_EVAL_RNG),
        config=config.td3(),
        return_trajectory=True,
        env_params=result.env_params,
    )
    return jax.device_get(res)


def physics_checks(
    config: SweepConfig, task: str, plans: list[CellPlan], out: Path, result
) -> None:
    """The held-out physics (eval_heldout.json, the robustness curve) and the C-engine check
    (eval_mujoco.json) of every cell, at the training size: one MJX program runs every member on
    every condition of ``config.physics_conditions`` (numbered episodes take them in turn), and
    the C engine runs the first of those episodes again, all members in one batch."""
    from pghrl_jax.distributed import is_main_process

    conditions = config.physics_conditions(task)
    heldout = len(conditions) > 1
    per, use_mujoco = _physics_plan(config, task)
    if not per:
        return
    labels = [label for label, _ in conditions]
    with watchdog.phase(
        f"[{task}] MJX at {len(labels)} physics conditions ({per} episodes each per seed)",
        allowance=eval_allowance(result, per * len(labels), config.env_config(task).horizon),
    ):
        mjx = _physics_evaluation(config, task, result, "mjx", per * len(labels))
    if heldout:
        for plan, (a, b) in zip(plans, result.group_slices):
            curve = {
                label: {
                    str(result.seeds[i]): eval_entry(mjx, i, _episodes_of(c, per, len(labels)))
                    for i in range(a, b)
                }
                for c, label in enumerate(labels)
            }
            if is_main_process():
                write_atomically(
                    out / task / plan.variant / "eval_heldout.json", compact_json(curve)
                )
    if not use_mujoco:
        return
    n = config.mujoco_eval_episodes
    with watchdog.phase(
        f"[{task}] MuJoCo C engine at {len(labels)} physics conditions ({n} episodes each per seed)"
    ):
        mujoco = _physics_evaluation(config, task, result, "mujoco", n * len(labels))
    for plan, (a, b) in zip(plans, result.group_slices):
        check = engine_check(labels, mjx, mujoco, n, [str(s) for s in result.seeds], a, b)
        if is_main_process():
            write_atomically(out / task / plan.variant / "eval_mujoco.json", compact_json(check))
        log(
            f"[{task}/{plan.variant}] MuJoCo C engine: {check['mujoco_success']:.3f} against MJX "
            f"{check['mjx_success']:.3f} on the same {n} episodes per seed "
            f"(paired exact McNemar p = {check['p_value']:.3g})"
            + "".join(
                f"; {label} {c['mujoco_success']:.3f} / {c['mjx_success']:.3f}"
                for label, c in check.get("heldout", {}).items()
            )
        )


def _episodes_of(condition: int, per: int, count: int, within: int | None = None) -> np.ndarray:
    """Mask of the numbered episodes (of ``per * count``) at ``condition``; ``within``: of the
    first ``within * count`` only."""
    index = np.arange(per * count)
    mask = index % count == condition
    return mask if within is None else mask & (index < within * count)


def _physics_evaluation(config: SweepConfig, task: str, result, physics: str, episodes: int):
    """Every member's evaluation at the physics conditions, in MJX (one compiled program) or in
    MuJoCo's C engine (stepped from the host, the members' envs as one batch)."""
    import jax

    from pghrl_jax import td3
    from pghrl_jax.td3.evaluate_engine import evaluate_with_physics

    env = _physics_env(config, task)
    rng = jax.random.PRNGKey(FINAL_EVAL_RNG)
    common = dict(num_episodes=episodes, rng=rng, config=config.td3())
    if physics == "mjx":
        res = td3.evaluate(
            env, result.policy_params, result.normalizer, env_params=result.env_params, **common
        )
    else:
        engine = env.batched_stepper(physics)
        host0, clock = engine.host_seconds, _StepClock()
        res = evaluate_with_physics(
            env,
            result.policy_params,
            result.normalizer,
            physics=engine,
            agent_env_params=result.env_params,
            progress=config.progress,
            on_step=clock.beat,
            **common,
        )
        log(
            f"[{task}] C engine: first step {clock.first:.1f} s (with any compiles), then "
            f"{clock.rest:.1f} s for {clock.steps - 1} steps; "
            f"{engine.host_seconds - host0:.1f} s in all on {engine.workers} host {engine.parallel}"
        )
    return jax.device_get(res)


class _StepClock:
    """The watchdog's beat after every control step, and where the steps' time went: the first
    (compiling the engine's programs) and the rest."""

    def __init__(self):
        self.start, self.first, self.rest, self.steps = time.perf_counter(), 0.0, 0.0, 0

    def beat(self) -> None:
        watchdog.beat()
        now, self.steps = time.perf_counter() - self.start, self.steps + 1
        if self.steps == 1:
            self.first = now
        self.rest = now - self.first


def engine_check(
    labels: list[str], mjx: dict, mujoco: dict, n: int, seeds: list[str], a: int, b: int
) -> dict:
    """eval_mujoco.json of members [a, b): at the nominal condition (the top-level record) and at
    each held-out one ("heldout"), the same ``n`` episodes per seed in MJX and the C engine. The
    C engine ran the first ``n * len(labels)`` of MJX's numbered episodes."""
    records = {}
    per_mjx = mjx["episode_invalid/per_episode"].shape[1] // len(labels)
    for c, label in enumerate(labels):
        physics = {
            "mjx": {
                seeds[i]: eval_entry(mjx, i, _episodes_of(c, per_mjx, len(labels), within=n))
                for i in range(a, b)
            },
            "mujoco": {
                seeds[i]: eval_entry(mujoco, i, _episodes_of(c, n, len(labels)))
                for i in range(a, b)
            },
        }
        records[label] = _paired(physics, n)
    nominal = records.pop(labels[0])
    return {**nominal, "heldout": records} if records else nominal


def _paired(physics: dict, n: int) -> dict:
    """Success in both engines on the same episodes, and the paired exact McNemar test."""
    from experiments.stats import mcnemar_exact

    pairs = [
        (x, y)
        for s in physics["mjx"]
        for x, y in zip(physics["mjx"][s]["success"], physics["mujoco"][s]["success"])
        if x is not None and y is not None
    ]
    mjx, mujoco = (np.array([p[i] for p in pairs], float) for i in (0, 1))
    return {
        "episodes": n,
        "physics": physics,
        "mjx_success": float(mjx.mean()) if pairs else float("nan"),
        "mujoco_success": float(mujoco.mean()) if pairs else float("nan"),
        "difference": float(mujoco.mean() - mjx.mean()) if pairs else float("nan"),
        "p_value": mcnemar_exact(
            int(np.sum((mjx > 0.5) & (mujoco < 0.5))), int(np.sum((mjx < 0.5) & (mujoco > 0.5)))
        ),
        "test": "exact McNemar on the paired episodes, pooled over seeds",
    }
