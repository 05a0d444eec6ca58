"""Building the summary: every table of ``summary.md`` as plain data (the content of ``summary.json``).

:func:`build_summary` groups the cells by task and variant and computes, per task, the success
rates per cube size (Table II) with their N-1 chi-square tests (Table V), the outcome measures
(Table III) with their one-way ANOVAs (Table IV), the best run (Table VI), the learning
efficiency (Fig. 5), per-seed outcomes and what each training call did; the verdict sentences
come from :mod:`experiments.report.headline`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from experiments import stats
from experiments.report.grouping import group_cells, normalize_cells, per_seed, size_sort_key
from experiments.report.headline import budget_note, headline, runs_note
from experiments.report.paper import (
    PAPER_NUMBERS,
    REFERENCE_VARIANT,
    SIGNIFICANCE_LEVEL,
    TASK_ERROR_LABELS,
    TRAINING_SIZE,
)

SUCCESS_THRESHOLDS = (0.5, 0.9)
EVAL_SUCCESS_KEY = "eval/success"
TRAIN_RETURN_KEY = "train/episode_return"

#: Training-episode metrics shown per seed when the history has them (diagnose plateaus).
SEED_DIAGNOSTICS = (
    ("train/lifted", "lifted"),
    ("train/graspable", "graspable"),
    ("train/hand_table", "hand on table"),
    ("train/dist_obj_hand", "hand-object dist [m]"),
)

Cells = Sequence[Mapping[str, Any]]


def task_metrics(task: str) -> list[tuple[str, str, float]]:
    """(metric key, row label with unit, scale) for the Table III rows of a task."""
    error_name, error_unit = TASK_ERROR_LABELS.get(task, ("task error", ""))
    rows = [("task_error", f"{error_name} [{error_unit}]" if error_unit else error_name, 1.0)]
    if task == "relocate":  # success counts a cube left on the table under a low target too
        rows.append(("success_lifted", "on target and lifted at the end [%]", 100.0))
        rows.append(("success_dropped", "on target, but dropped back on the table [%]", 100.0))
    if task != "lift":  # the env's height error is measured against the lift task's target
        rows.append(("height_error", "cube bottom vs lift height (0.05 m), abs [m]", 1.0))
    rows += [
        ("dist_obj_hand", "distance to object centre [m]", 1.0),
        ("q_vew", "grasp quality Q_vew (grasped episodes)", 1.0),
        ("dropped", "drop rate [%]", 100.0),
        ("episode_return", "episode return", 1.0),
    ]
    return rows


def _reference_variant(variants: Sequence[str]) -> str | None:
    if not variants:
        return None
    return REFERENCE_VARIANT if REFERENCE_VARIANT in variants else variants[0]


# --------------------------------------------------------------------------------------------------
# Success (Tables II, V)
# --------------------------------------------------------------------------------------------------


def _success_entry(seeds: list[np.ndarray]) -> dict[str, Any]:
    """Seed stats of a 0/1 success array in percent, plus the pooled counts the chi-square uses."""
    entry = stats.seed_stats([100.0 * v for v in seeds])
    successes, episodes = stats.success_counts(seeds)
    entry.update(
        successes=successes,
        episodes=episodes,
        pooled_pct=(100.0 * successes / episodes) if episodes else math.nan,
    )
    return entry


def _success_table(by_variant: Mapping[str, Cells], sizes: Sequence[str], key: str) -> dict:
    """``{size: {variant: success entry}}`` of the 0/1 metric ``key``; sizes without data left out."""
    table = {}
    for size in sizes:
        row = {}
        for v, cs in by_variant.items():
            seeds = per_seed(cs, size, key)
            if seeds:
                row[v] = _success_entry(seeds)
        if row:
            table[size] = row
    return table


def _chi_square(success: Mapping[str, Mapping[str, Any]], reference, baselines) -> dict:
    """Table V: ``{size: {baseline: chi2, p}}``, the reference variant against each baseline."""
    chi = {}
    for size, row in success.items():
        if reference not in row:
            continue
        a = row[reference]
        chi[size] = {}
        for b_name in baselines:
            if b_name not in row:
                continue
            b = row[b_name]
            chi2, p = stats.n1_chi_square(
                a["successes"], a["episodes"], b["successes"], b["episodes"]
            )
            chi[size][b_name] = {"chi2": chi2, "p": p, "significant": bool(p < SIGNIFICANCE_LEVEL)}
    return chi


# --------------------------------------------------------------------------------------------------
# Outcome measures (Tables III, IV)
# --------------------------------------------------------------------------------------------------


def _anova_row(by_variant, metric: str, m_row: Mapping[str, Any], reference, baselines) -> dict:
    """Table IV's row of one metric: the reference against each baseline, on pooled episodes and
    on per-seed means."""
    ref_seeds = per_seed(by_variant[reference], TRAINING_SIZE, metric)
    a_row = {}
    for b_name in baselines:
        b_seeds = per_seed(by_variant[b_name], TRAINING_SIZE, metric)
        if not ref_seeds or not b_seeds:
            continue
        p_ep = stats.anova_p(np.concatenate(ref_seeds), np.concatenate(b_seeds))
        p_seed = stats.anova_p(m_row[reference]["seed_means"], m_row[b_name]["seed_means"])
        a_row[b_name] = {
            "p_episodes": p_ep,
            "p_seed_means": p_seed,
            "significant": bool(p_ep < SIGNIFICANCE_LEVEL),
        }
    return a_row


def _metrics_and_anova(task: str, by_variant, reference, baselines) -> tuple[dict, dict]:
    """Table III (``{metric: {variant: seed stats}}``) and Table IV (``{metric: {baseline: p}}``)."""
    metrics, anova = {}, {}
    for metric, _row_label, scale in task_metrics(task):
        m_row = {}
        for v, cs in by_variant.items():
            seeds = per_seed(cs, TRAINING_SIZE, metric)
            if seeds:
                m_row[v] = stats.seed_stats([scale * x for x in seeds])
        if m_row:
            metrics[metric] = m_row
        if metric == "dropped" or reference is None:
            continue
        a_row = _anova_row(by_variant, metric, metrics.get(metric, {}), reference, baselines)
        if a_row:
            anova[metric] = a_row
    return metrics, anova


# --------------------------------------------------------------------------------------------------
# Best run (Table VI)
# --------------------------------------------------------------------------------------------------


def best_cell(cells: Cells) -> Mapping[str, Any] | None:
    """The seed's cell with the highest training-size success (ties: lower mean task error, then
    lower seed, then variant name); None when no cell was evaluated at the training size. Table VI
    and the filmstrips both pick with it, so a filmstrip shows the run the table calls best."""
    candidates = []
    for c in cells:
        ev = c["eval"].get(TRAINING_SIZE, {})
        if "success" not in ev:
            continue
        success = stats.episode_stats(ev["success"])
        error = stats.episode_stats(ev.get("task_error", []))
        err_key = error["mean"] if math.isfinite(error["mean"]) else math.inf
        candidates.append(
            (
                -(success["mean"] if math.isfinite(success["mean"]) else -1.0),
                err_key,
                c["seed"],
                str(c.get("variant", "")),
                c,
            )
        )
    if not candidates:
        return None
    candidates.sort(key=lambda t: t[:4])
    return candidates[0][4]


def _best_run(cells: Cells) -> dict[str, Any] | None:
    """Table VI's row: the best seed (``best_cell``) and its numbers at the training size."""
    best = best_cell(cells)
    if best is None:
        return None
    candidates = [c for c in cells if "success" in c["eval"].get(TRAINING_SIZE, {})]
    ev = best["eval"][TRAINING_SIZE]
    success = stats.episode_stats(ev["success"])
    out = {
        "seed": best["seed"],
        "n_seeds_compared": len(candidates),
        "success": 100.0 * success["mean"],
        "n_episodes": success["n"],
    }
    for metric, prefix in (
        ("task_error", "error"),
        ("q_vew", "q_vew"),
        ("success_strict", "strict"),
        ("dropped", "dropped"),
    ):
        s = stats.episode_stats(ev.get(metric, []))
        scale = 100.0 if metric in ("success_strict", "dropped") else 1.0
        out[f"{prefix}_mean"] = scale * s["mean"]
        out[f"{prefix}_std"] = scale * s["std"]
        out[f"{prefix}_n"] = s["n"]
    return out


# --------------------------------------------------------------------------------------------------
# Learning curves, seeds and training calls
# --------------------------------------------------------------------------------------------------


def _learning_efficiency(cells: Cells) -> dict[str, Any]:
    """Fig. 5's numbers: first crossing of each success threshold, final curve values, totals."""
    histories = [c["history"] for c in cells if c["history"]]
    out: dict[str, Any] = {"n_seeds_with_history": len(histories)}
    for threshold in SUCCESS_THRESHOLDS:
        out[f"success_{int(round(threshold * 100))}"] = stats.mean_first_crossing(
            histories, threshold, EVAL_SUCCESS_KEY
        )
    for key, name in (
        (EVAL_SUCCESS_KEY, "final_eval_success"),
        (TRAIN_RETURN_KEY, "final_train_return"),
    ):
        finals = []
        for h in histories:
            _, y = stats.curve_points(h, "env_steps", key)
            if y.size:
                finals.append(np.array([y[-1] * (100.0 if key == EVAL_SUCCESS_KEY else 1.0)]))
        out[name] = stats.seed_stats(finals)
    env_steps = [stats.curve_points(h, "env_steps", "env_steps")[0] for h in histories]
    wall = [stats.curve_points(h, "env_steps", "wall_s")[1] for h in histories]
    out["total_env_steps"] = stats.seed_stats([np.array([x[-1]]) for x in env_steps if x.size])
    out["total_wall_s"] = stats.seed_stats([np.array([w[-1]]) for w in wall if w.size])
    return out


def _value_at(history: Sequence[Mapping[str, Any]], x: float, key: str) -> float | None:
    """The last logged ``key`` at or before ``x`` env steps (None if nothing was logged by then)."""
    xs, ys = stats.curve_points(history, "env_steps", key)
    keep = xs <= x
    return float(ys[keep][-1]) if keep.any() else None


def matched_budget(by_variant: Mapping[str, Cells]) -> dict[str, Any]:
    """Curve success of every variant at the largest env-step count that every seed of every
    variant reached: the fair comparison when runs were stopped at different budgets."""
    ends = []
    for cs in by_variant.values():
        for c in cs:
            xs, _ = stats.curve_points(c["history"], "env_steps", EVAL_SUCCESS_KEY)
            if xs.size:
                ends.append(xs[-1])
    if not ends:
        return {}
    common = float(min(ends))
    out: dict[str, Any] = {"env_steps": common, "variants": {}}
    for v, cs in by_variant.items():
        vals = [_value_at(c["history"], common, EVAL_SUCCESS_KEY) for c in cs]
        vals = [np.array([100.0 * x]) for x in vals if x is not None]
        out["variants"][v] = stats.seed_stats(vals)
    return out


def _last_values(cs_history: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    last = {}
    for key in (EVAL_SUCCESS_KEY, TRAIN_RETURN_KEY) + tuple(k for k, _ in SEED_DIAGNOSTICS):
        _, y = stats.curve_points(cs_history, "env_steps", key)
        last[key] = float(y[-1]) if y.size else None
    return last


def _seed_outcomes(cs: Cells) -> list[dict[str, Any]]:
    """Per seed: final curve values (training episodes) and the final evaluation's success."""
    rows = []
    for c in sorted(cs, key=lambda c: c["seed"]):
        ev = c["eval"].get(TRAINING_SIZE, {}).get("success")
        final = _last_values(c["history"])
        rows.append(
            {
                "seed": c["seed"],
                "eval_success_pct": 100.0 * float(np.nanmean(ev))
                if ev is not None and np.isfinite(ev).any()
                else None,
                **final,
            }
        )
    return rows


_TRAINING_KEYS = (
    "env_steps",
    "budget_env_steps",
    "capped",
    "train_seconds",
    "compile_seconds",
    "training_calls",
    "started_from_lift",
)


def _training_runs(cs: Cells) -> dict[str, Any] | None:
    """What each cell's training call did (from the sweep's done.json), shared by its seeds."""
    runs = [c["training"] for c in cs if c.get("training")]
    if not runs:
        return None
    out = {k: runs[0].get(k) for k in _TRAINING_KEYS}
    history = cs[0]["history"]
    sps = [row.get("sps_all_seeds") for row in history if row.get("sps_all_seeds")]
    out["median_env_steps_per_s_all_seeds"] = float(np.median(sps)) if sps else None
    grads = [row.get("gradient_steps") for row in history if row.get("gradient_steps") is not None]
    out["gradient_steps_per_seed"] = max(grads) if grads else None
    out["linked_from"] = cs[0].get("linked_from")
    return out


def _invalid_count(cells: Cells) -> int | None:
    counts = [np.nansum(m["invalid"]) for c in cells for m in c["eval"].values() if "invalid" in m]
    return int(sum(counts)) if counts else None


# --------------------------------------------------------------------------------------------------
# The summary
# --------------------------------------------------------------------------------------------------


def _task_headline(task: str, t: Mapping[str, Any], by_variant) -> dict[str, Any]:
    """The task's verdict, with the notes on unequal training and on cells of other runs."""
    train_success = t["success"].get(TRAINING_SIZE, {})
    seed_success = {v: e["seed_means"] for v, e in train_success.items()}
    h = headline(task, train_success, seed_success)
    for key, note in (
        ("budget_note", budget_note(t["training_runs"])),
        ("runs_note", runs_note(by_variant)),
    ):
        if note:
            h[key] = note
            h["statement"] += " " + note
    return h


def task_summary(task: str, by_variant: Mapping[str, Cells]) -> dict[str, Any]:
    """Every table of one task as plain data."""
    variants = list(by_variant)
    reference = _reference_variant(variants)
    baselines = [v for v in variants if v != reference]
    sizes = sorted(
        {s for cs in by_variant.values() for c in cs for s in c["eval"]}, key=size_sort_key
    )
    t: dict[str, Any] = {
        "variants": variants,
        "reference": reference,
        "baselines": baselines,
        "sizes": sizes,
        "n_cells": {v: len(cs) for v, cs in by_variant.items()},
    }
    for key in ("success", "success_strict"):
        t[key] = _success_table(by_variant, sizes, key)
    t["chi_square"] = _chi_square(t["success"], reference, baselines)
    t["metrics"], t["anova"] = _metrics_and_anova(task, by_variant, reference, baselines)
    t["best_run"] = {v: _best_run(cs) for v, cs in by_variant.items()}
    t["learning_efficiency"] = {v: _learning_efficiency(cs) for v, cs in by_variant.items()}
    t["matched_budget"] = matched_budget(by_variant)
    t["training_runs"] = {v: _training_runs(cs) for v, cs in by_variant.items()}
    t["seed_outcomes"] = {v: _seed_outcomes(cs) for v, cs in by_variant.items()}
    # Episodes ended by non-finite physics: null in every metric of eval.json, counted here
    # (None: eval.json predates the count, and such episodes were dropped unseen).
    t["invalid_episodes"] = {v: _invalid_count(cs) for v, cs in by_variant.items()}
    t["headline"] = _task_headline(task, t, by_variant)
    return t


def build_summary(
    cells: Iterable[Mapping[str, Any]] | Mapping[tuple, Mapping[str, Any]],
    paper_numbers: Mapping[str, Any] | None = None,
    config: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """All tables as plain data (the content of ``summary.json``); see :mod:`experiments.report`
    for ``cells``. ``paper_numbers`` defaults to :data:`PAPER_NUMBERS`."""
    paper = PAPER_NUMBERS if paper_numbers is None else paper_numbers
    grouped = group_cells(normalize_cells(cells))
    summary: dict[str, Any] = {
        "generated_by": "experiments.report",
        "significance_level": SIGNIFICANCE_LEVEL,
        "training_size": TRAINING_SIZE,
        "units": {
            "success": "%",
            "drop rate": "%",
            "task_error": {t: u for t, (_, u) in TASK_ERROR_LABELS.items()},
        },
        "config": dict(config or {}),
        "tasks_present": list(grouped),
        "variants_present": {t: list(v) for t, v in grouped.items()},
        "headline": [],
        "tasks": {},
        "paper": paper,
    }
    for task, by_variant in grouped.items():
        t = task_summary(task, by_variant)
        summary["headline"].append(t["headline"])
        summary["tasks"][task] = t
    return summary
