"""What a sweep writes from its evaluations, and reads back: a trained cell's files
(``write_cell``: policy.msgpack, eval.json, trace.json, done.json), the finished cells of a
results folder as the report's rows (``load_cells``, with the outcomes ``derived_outcomes``
reads off the recorded ones), and the folder's summary.md, summary.json, plots and filmstrips
(``write_results``, ``render_best``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from experiments import watchdog
from experiments.cells import CellPlan
from experiments.common import (
    POLICY_FILE,
    eval_entry,
    float32_tolist,
    from_json_values,
    log,
)
from experiments.config import TRAINING_SIDE, SweepConfig, size_label
from pghrl_jax.files import compact_json, write_atomically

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
        save_policy(str(cell / POLICY_FILE), actor, normalizer)
        write_atomically(cell / "eval.json", compact_json(evals))
        write_atomically(cell / "trace.json", compact_json(traces))
    success0 = [_mean_or_nan(evals[s]["0%"]["success"]) for s in evals]
    earlier = plan.previous or {}
    done = {
        "env_steps": result.env_steps,
        "budget_env_steps": config.budget(task),
        "capped": capped(config, task, result),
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
        "learner": config.learner,
        # A Brax learner's settings, networks, normaliser and per-seed env steps
        # (experiments.brax_learner.BraxResult.cell_records).
        **getattr(result, "cell_records", {}).get(variant, {}),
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
        " per seed"
        + (
            " (re-run to resume)"
            if config.learner == "td3"
            else " (Brax cells keep no checkpoints: a re-run trains it again from the start)"
        )
        if done["capped"]
        else f"{done['env_steps']:,} env steps per seed"
        + (" (training success had plateaued)" if done["stopped_on_plateau"] else "")
    )
    log(
        f"[{task}/{variant}] done in {train_seconds:.0f} s, {reached}; success at 0% per seed: "
        + ", ".join(f"{x:.2f}" for x in success0)
    )


def capped(config: SweepConfig, task: str, result) -> bool:
    """Training ended by the time cap: neither the budget reached nor a plateau stop."""
    return result.env_steps < config.budget(task) and not result.stopped_early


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


def derived_outcomes(metrics: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-episode outcomes read off the recorded ones (NaN, an invalid episode, stays NaN).

    A relocation succeeds on position error alone, so a cube dropped back onto the table right
    under a low target counts: ``success_dropped`` (on target, lifted once, on the table at the
    end) names those episodes from ``dropped``, which every eval.json records;
    ``success_lifted`` (on target and off the table at the end) needs ``lifted``, which the
    oldest eval.json files lack (docs/research_log.md, "what a code review found").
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
                str(out),
                cells,
                traces=traces,
                control_period_s=0.05,
                success_label=label,
                training_side=TRAINING_SIDE,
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
        policy_path = out / task / variant / POLICY_FILE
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
