"""``train``: the host loop around the compiled TD3 program (``program.py``).

It builds or restores the state, runs compiled epochs, logs one row per member and epoch,
evaluates, checkpoints, and stops at the budget or a wall-clock cap. Members are seeds, or several
groups of seeds (``MemberGroup``: e.g. one reward variant each) trained in one program; each group
keeps its own checkpoints and metrics file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from pghrl_jax.distributed import agreed, host_values, is_main_process
from pghrl_jax.envs.base import Env
from pghrl_jax.td3.config import TD3Config
from pghrl_jax.td3.errors import TrainingDiverged
from pghrl_jax.td3.evaluate import PER_EPISODE_SUFFIX, TRAJECTORY_PREFIX
from pghrl_jax.td3.finetune import finetune_state
from pghrl_jax.td3.program import EPISODE_END_PREFIX, get_program
from pghrl_jax.td3.resume import GroupStores, Prior, drop_rows_after, restore_for_resume, save
from pghrl_jax.td3.state import TrainResult

EVAL_STREAM = 0xE7A1  # folded into a seed's key to derive its evaluation keys


@dataclasses.dataclass(frozen=True)
class MemberGroup:
    """Members trained in one program that share files: one sweep cell (a variant's seeds).

    ``env_params``: the env runtime params of every member of the group (unbatched; None: the
    env's defaults). ``init_from``: the run or policy file its members start from."""

    seeds: tuple[int, ...]
    env_params: Any = None
    checkpoint_dir: str | None = None
    metrics_path: str | None = None
    init_from: str | None = None


def _params_record(params) -> list:
    """Env params as nested lists, saved with the run so a resume cannot change them silently."""
    return [np.asarray(x).tolist() for x in jax.tree_util.tree_leaves(params)]


def stack_group_params(env: Env, groups: Sequence[MemberGroup]):
    """Every member's env params (a leading member axis), the groups' members in order."""
    trees = []
    for g in groups:
        params = env.default_params if g.env_params is None else g.env_params
        trees.append(
            jax.tree_util.tree_map(
                lambda x, n=len(g.seeds): jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x)),
                params,
            )
        )
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *trees)


def _resolve_groups(
    groups, seed, num_seeds, checkpoint_dir, metrics_path, init_from
) -> list[MemberGroup]:
    if groups is None:
        if num_seeds < 1:
            raise ValueError(f"num_seeds must be >= 1, got {num_seeds}")
        return [
            MemberGroup(
                tuple(seed + i for i in range(num_seeds)),
                None,
                checkpoint_dir,
                metrics_path,
                init_from,
            )
        ]
    if (checkpoint_dir, metrics_path, init_from, num_seeds) != (None, None, None, 1):
        raise ValueError(
            "with groups, pass checkpoint_dir / metrics_path / init_from per MemberGroup"
        )
    groups = list(groups)
    if not groups or any(len(g.seeds) < 1 for g in groups):
        raise ValueError(
            "groups must be a non-empty list of MemberGroup with at least one seed each"
        )
    for field in ("checkpoint_dir", "init_from"):
        given = [getattr(g, field) is not None for g in groups]
        if any(given) and not all(given):
            raise ValueError(f"MemberGroup.{field} must be set for every group or for none")
    dirs = [g.checkpoint_dir for g in groups if g.checkpoint_dir is not None]
    if len(set(map(os.path.abspath, dirs))) != len(dirs):
        raise ValueError("every MemberGroup needs a checkpoint_dir of its own")
    return groups


def _crossed(previous: int, current: int, every: int | None) -> bool:
    return every is not None and current // every > previous // every


def _finite_or_none(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _summarize_epoch(metrics: dict[str, np.ndarray], seed_index: int) -> dict[str, Any]:
    """Per-seed record of one epoch from the per-step metrics (shape (steps, seeds))."""
    m = {k: v[:, seed_index] for k, v in metrics.items()}
    critic_updates = float(m["critic_updates"].sum())
    actor_updates = float(m["actor_updates"].sum())
    episodes = float(m["episodes"].sum())

    def ratio(num: float, den: float) -> float | None:
        return _finite_or_none(num / den) if den > 0 else None

    record = {
        "critic_loss": ratio(float(m["critic_loss_sum"].sum()), critic_updates),
        "q_mean": ratio(float(m["q_mean_sum"].sum()), critic_updates),
        "actor_loss": ratio(float(m["actor_loss_sum"].sum()), actor_updates),
        "critic_updates": int(critic_updates),
        "actor_updates": int(actor_updates),
        "invalid_transitions": int(m["invalid_transitions"].sum()),
        "train/episodes": int(episodes),
        "train/episode_return": ratio(float(m["episode_return_sum"].sum()), episodes),
        "train/episode_length": ratio(float(m["episode_length_sum"].sum()), episodes),
    }
    for key, values in m.items():
        if key.startswith(EPISODE_END_PREFIX):
            record["train/" + key[len(EPISODE_END_PREFIX) :]] = ratio(float(values.sum()), episodes)
    return record


def _eval_summary(results: dict[str, np.ndarray], seed_index: int) -> dict[str, Any]:
    return {
        "eval/" + k: _finite_or_none(v[seed_index])
        for k, v in results.items()
        if not k.endswith(PER_EPISODE_SUFFIX) and not k.startswith(TRAJECTORY_PREFIX)
    }


def _eval_keys(seeds: Sequence[int], env_steps: int) -> jax.Array:
    return jnp.stack(
        [
            jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(s), EVAL_STREAM), env_steps)
            for s in seeds
        ]
    )


def _run_info(env: Env, num_envs: int, seeds: Sequence[int], num_devices: int) -> dict[str, Any]:
    return {
        "env": type(env).__name__,
        "observation_size": env.observation_size,
        "action_size": env.action_size,
        "num_envs": num_envs,
        "seeds": list(seeds),
        "num_devices": num_devices,
    }


def _epoch_env_steps(
    config: TD3Config, eval_every_env_steps: int | None, checkpointing: bool
) -> int:
    """Env steps per compiled epoch: the log interval, or the evaluation or (when checkpointing)
    checkpoint interval where that is shorter. Why: both happen only between epochs, so an epoch
    longer than their interval would skip some of them without a word (an evaluation every 16k env
    steps under the gpu preset's 262k log interval came only at the end)."""
    checkpoint_every = config.checkpoint_every_env_steps if checkpointing else None
    return min(i for i in (config.log_every_env_steps, eval_every_env_steps, checkpoint_every) if i)


def train(
    env: Env,
    config: TD3Config,
    *,
    num_envs: int,
    total_env_steps: int,
    seed: int = 0,
    num_seeds: int = 1,
    groups: Sequence[MemberGroup] | None = None,
    eval_env: Env | None = None,
    eval_every_env_steps: int | None = None,
    eval_episodes: int = 16,
    checkpoint_dir: str | None = None,
    resume: bool = False,
    init_from: str | None = None,
    metrics_path: str | None = None,
    progress: bool = False,
    progress_fn: Callable[[int, dict[str, Any]], None] | None = None,
    records_fn: Callable[[list[dict[str, Any]]], None] | None = None,
    devices: Sequence[jax.Device] | None = None,
    member_shards: int = 1,
    max_wall_seconds: float | None = None,
    should_stop: Callable[[list[dict[str, Any]]], bool] | None = None,
) -> TrainResult:
    """Train TD3 agents in one program: seeds ``seed .. seed+num_seeds-1``, or the members of
    ``groups`` (each group its seeds, env params, checkpoints, metrics file and start).

    ``total_env_steps`` is per member, rounded up to whole training steps of ``num_envs``.
    Evaluation (on ``eval_env``, or ``env`` when None) runs when the env-step count crosses a
    multiple of ``eval_every_env_steps`` and at the end; checkpoints likewise with
    ``config.checkpoint_every_env_steps`` and at the end. ``resume`` continues from the latest
    complete checkpoint in the checkpoint directories when there is one (else starts fresh);
    ``max_wall_seconds`` ends training at the epoch boundary after which the next epoch, at the
    last epoch's pace, would end past that many seconds of this call's training loop (counted
    after start-up and restoring; then saves and evaluates as at the end; the first epoch always
    runs). ``init_from`` starts from another run's params and normaliser with a fresh buffer and
    optimiser and no random-action warm-up (ignored when ``resume`` finds a checkpoint): a
    checkpoint directory gives actors, critics and targets; a policy file
    (``checkpoint.save_policy``) gives actors and normalisers only, and the fresh critics then
    learn alone for ``config.critic_warmup_env_steps`` before the actors move. ``records_fn``
    gets every epoch's metric rows (one per member, with its ``group``), e.g. for TensorBoard;
    ``should_stop(rows so far)`` True ends training there as at the budget (``stopped_early``).

    ``devices`` (default ``jax.devices()``: every process's, under ``jax.distributed``) form the
    mesh; ``member_shards`` > 1 splits the members over that many device groups (``TD3Program``).
    Under several processes every process calls ``train`` alike; only process 0 writes metrics
    files and config files, calls ``records_fn`` and shows the progress bar; the checkpoint
    directories must be shared by all. The returned params and normalisers are readable on
    every process, the returned ``state`` is the global (sharded) one.
    """
    if total_env_steps < 1:
        raise ValueError(f"total_env_steps must be >= 1, got {total_env_steps}")
    groups = _resolve_groups(groups, seed, num_seeds, checkpoint_dir, metrics_path, init_from)
    starting = groups[0].init_from is not None
    if config.finetune_freeze_normalizer and not starting:
        raise ValueError(
            "finetune_freeze_normalizer keeps an inherited normaliser fixed: it needs init_from "
            "(a run from scratch would never normalise)"
        )
    if eval_every_env_steps is not None and eval_every_env_steps < 1:
        raise ValueError(f"eval_every_env_steps must be None or >= 1, got {eval_every_env_steps}")
    if eval_episodes < 1:
        raise ValueError(f"eval_episodes must be >= 1, got {eval_episodes}")
    checkpointing = groups[0].checkpoint_dir is not None
    if resume and not checkpointing:
        raise ValueError("resume=True needs a checkpoint_dir")
    devices = tuple(jax.devices() if devices is None else devices)
    seeds = tuple(s for g in groups for s in g.seeds)
    num_seeds = len(seeds)
    bounds = np.cumsum([0] + [len(g.seeds) for g in groups])
    slices = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
    group_of = np.repeat(np.arange(len(groups)), [len(g.seeds) for g in groups])
    env_params = stack_group_params(env, groups)
    program = get_program(env, config, num_envs, devices, member_shards)
    program.check_members(num_seeds)
    eval_env = env if eval_env is None else eval_env
    if (eval_env.observation_size, eval_env.action_size) != (env.observation_size, env.action_size):
        raise ValueError("eval_env must have the same observation and action sizes as env")
    evaluating = eval_every_env_steps is not None

    store = None
    state = None
    prior = Prior()
    # Devices along the env axis: a checkpoint resumes on any process count or member split of them.
    run_infos = [_run_info(env, num_envs, g.seeds, program.num_devices) for g in groups]
    for info, (a, b) in zip(run_infos, slices):
        info["env_params"] = _params_record(jax.tree_util.tree_map(lambda x: x[a], env_params))
    if checkpointing:
        store = GroupStores(
            [g.checkpoint_dir for g in groups], slices, keep=config.keep_checkpoints
        )
        latest = store.latest_step()
        if latest is not None:
            if not resume:
                raise FileExistsError(
                    f"{store.directory} already holds checkpoints (latest at env step {latest}); "
                    "pass resume=True to continue it or use an empty directory"
                )
            state, prior = restore_for_resume(program, store, latest, config, run_infos)
            store.write_config(config)  # host-only fields may have changed
    if state is None:
        if starting:
            state = finetune_state(
                program, config, seeds, env_params, [(g.init_from, len(g.seeds)) for g in groups]
            )
        else:
            state = program.init(seeds, env_params)
        if store is not None:
            store.write_config(config, run_infos)

    train_steps = int(state.counters.train_steps)
    total_train_steps = math.ceil(total_env_steps / num_envs)
    steps_per_epoch = max(
        1, math.ceil(_epoch_env_steps(config, eval_every_env_steps, store is not None) / num_envs)
    )
    history: list[dict[str, Any]] = []
    final_eval = None
    compile_seconds = 0.0
    epochs_run = 0
    start_wall = _now()
    last_saved = (
        train_steps if store is not None and store.latest_step() == train_steps * num_envs else None
    )
    last_eval_results = None
    last_eval_at = None
    writer = is_main_process()  # one process writes the run's files
    bar = _progress_bar(progress and writer, total_train_steps * num_envs, train_steps * num_envs)
    metrics_files = []
    for g in groups:
        opened = g.metrics_path is not None and writer
        if opened:
            drop_rows_after(g.metrics_path, train_steps * num_envs)
        metrics_files.append(open(g.metrics_path, "a") if opened else None)
    # A shorter last epoch is a program of its own: compiled while the epochs run (started after
    # the first one, not beside the first program's compile), not at the end.
    remainder = (total_train_steps - train_steps) % steps_per_epoch
    last_epoch_pending = bool(remainder) and total_train_steps - train_steps > steps_per_epoch
    seconds_per_step = 0.0  # the last epoch's pace
    stopped_early = False

    def passes_cap(steps: int) -> bool:
        """Whether ``steps`` more training steps at the last epoch's pace would end past the cap."""
        return (
            max_wall_seconds is not None
            and _now() - start_wall + steps * seconds_per_step > max_wall_seconds
        )

    def next_epoch_passes_cap() -> bool:
        """Process 0's answer on every process: they all stop at the same epoch."""
        next_length = min(steps_per_epoch, total_train_steps - train_steps)
        return agreed(next_length > 0 and passes_cap(next_length))

    try:
        while train_steps < total_train_steps:
            length = min(steps_per_epoch, total_train_steps - train_steps)
            t0 = _now()
            epoch = program.compile_epoch(state, length)
            t1 = _now()
            compile_seconds += t1 - t0
            state, metrics = epoch(state)
            state = program.conform(state)
            metrics = host_values(metrics)
            t2 = _now()
            previous_env_steps = train_steps * num_envs
            train_steps += length
            env_steps = train_steps * num_envs
            _raise_if_diverged(metrics, seeds, train_steps - length, num_envs, store)
            seconds_per_step = (t2 - t1) / length
            if last_epoch_pending:
                # Not for a run the wall-clock cap will stop first (by this epoch's pace): it
                # would never use the program, and its compile would outlive the run.
                if not passes_cap(total_train_steps - train_steps):
                    program.compile_epoch_in_background(state, remainder)
                last_epoch_pending = False

            if next_epoch_passes_cap():
                # The next epoch would end past the wall-clock budget: end here as if this were
                # the last epoch (final checkpoint and evaluation included); resumable later.
                total_train_steps = train_steps
            final = train_steps == total_train_steps
            eval_results = None
            if evaluating and (
                final or _crossed(previous_env_steps, env_steps, eval_every_env_steps)
            ):
                eval_fn = program.evaluate_fn(eval_env, eval_episodes)
                eval_results = host_values(
                    eval_fn(
                        state.agent.actor_params,
                        state.agent.normalizer,
                        _eval_keys(seeds, env_steps),
                        env_params,
                    )
                )
                last_eval_results, last_eval_at = eval_results, env_steps
            if store is not None and (
                final or _crossed(previous_env_steps, env_steps, config.checkpoint_every_env_steps)
            ):
                save(store, state, config, env_steps, prior, _now() - start_wall, compile_seconds)
                last_saved = train_steps
            if not final and next_epoch_passes_cap():
                # This boundary's periodic evaluation or checkpoint used the time: end here (the
                # final checkpoint and evaluation below are only made where these were not).
                total_train_steps = train_steps
            epochs_run += 1

            wall = prior.wall_seconds + _now() - start_wall
            sps = length * num_envs / max(t2 - t1, 1e-9)
            gradient_steps = int(state.counters.update_steps)
            records = []
            for i, s in enumerate(seeds):
                record = {
                    "env_steps": env_steps,
                    "seed": s,
                    "seed_index": i - slices[group_of[i]][0],  # within its group (cell)
                    "group": int(group_of[i]),
                    "wall_seconds": wall,
                    "training_call": prior.training_calls + 1,  # 1 + the calls before (resumes)
                    "sps": sps,
                    "sps_all_seeds": sps * num_seeds,
                    "gradient_steps": gradient_steps,
                    **_summarize_epoch(metrics, i),
                }
                if eval_results is not None:
                    record.update(_eval_summary(eval_results, i))
                records.append(record)
            history.extend(records)
            for record in records:
                file = metrics_files[record["group"]]
                if file is not None:
                    file.write(json.dumps(record, allow_nan=False) + "\n")
            for file in metrics_files:
                if file is not None:
                    file.flush()
            if records_fn is not None and writer:
                records_fn(records)
            summary = _mean_over_seeds(records)
            if progress_fn is not None:
                progress_fn(env_steps, summary)
            _update_bar(bar, length * num_envs, summary, config.success_metric)
            stopping = should_stop is not None and train_steps < total_train_steps
            if stopping and agreed(should_stop(history)):  # process 0's rule for all
                stopped_early = True  # the final checkpoint and evaluation follow, as at the budget
                break
        if store is not None and last_saved != train_steps:
            save(
                store,
                state,
                config,
                train_steps * num_envs,
                prior,
                _now() - start_wall,
                compile_seconds,
            )
        if evaluating:
            if last_eval_at == train_steps * num_envs:
                final_eval = last_eval_results
            else:
                eval_fn = program.evaluate_fn(eval_env, eval_episodes)
                final_eval = host_values(
                    eval_fn(
                        state.agent.actor_params,
                        state.agent.normalizer,
                        _eval_keys(seeds, train_steps * num_envs),
                        env_params,
                    )
                )
    finally:
        for file in metrics_files:
            if file is not None:
                file.close()
        if bar is not None:
            bar.close()
        if store is not None:
            store.close()
    wall_seconds = _now() - start_wall

    return TrainResult(
        policy_params=program.replicated(state.agent.actor_params),
        critic_params=program.replicated(state.agent.critic_params),
        normalizer=program.replicated(state.agent.normalizer),
        history=history,
        seeds=seeds,
        env_steps=train_steps * num_envs,
        config=config,
        state=state,
        final_eval=final_eval,
        compile_seconds=prior.compile_seconds + compile_seconds,
        training_calls=prior.training_calls + (1 if epochs_run else 0),
        wall_seconds=prior.wall_seconds + wall_seconds,
        prior_wall_seconds=prior.wall_seconds,
        prior_compile_seconds=prior.compile_seconds,
        group_slices=tuple(slices),
        env_params=env_params,
        stopped_early=stopped_early,
    )


def _now() -> float:
    """The training loop's clock (a function of its own so that tests can drive it)."""
    return time.perf_counter()


def _raise_if_diverged(metrics, seeds, first_train_step: int, num_envs: int, store) -> None:
    finite = np.asarray(metrics["params_finite"])  # (steps, seeds)
    if finite.all():
        return
    step_index, seed_index = np.argwhere(~finite)[0]
    env_step = (first_train_step + int(step_index) + 1) * num_envs
    last_good = store.latest_step() if store is not None else None
    where = (
        f"; last good checkpoint: env step {last_good} in {store.directory}"
        if store is not None
        else ""
    )
    raise TrainingDiverged(
        f"non-finite parameters after env step {env_step} (training step {first_train_step + int(step_index) + 1}, "
        f"seed {seeds[seed_index]}){where}"
    )


def _mean_over_seeds(records: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in records[0]:
        if key in ("seed", "seed_index"):
            continue
        values = [r[key] for r in records if isinstance(r.get(key), (int, float))]
        if values:
            out[key] = float(np.mean(values))
    return out


def _progress_bar(enabled: bool, total: int, initial: int):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="env-step", unit_scale=True, dynamic_ncols=True)


def _update_bar(bar, advance: int, summary: dict[str, Any], success_metric: str) -> None:
    if bar is None:
        return
    postfix = {"sps": f"{summary.get('sps', float('nan')):.0f}"}
    if summary.get("train/episode_return") is not None:
        postfix["return"] = f"{summary['train/episode_return']:.3g}"
    key = "eval/" + success_metric
    if key in summary:
        postfix[success_metric] = f"{summary[key]:.3f}"
    bar.set_postfix(postfix, refresh=False)
    bar.update(advance)
