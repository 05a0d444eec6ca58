"""The training tables as markdown, per task: learning efficiency (Fig. 5) with the success at a
matched budget, per-seed outcomes, and what each variant's training call did.

Each function takes one task's summary data (:func:`experiments.report.summary.task_summary`)
and returns the section's lines ([] when it has no data).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from experiments.report.formatting import fmt, fmt_big, fmt_seed_cell, table
from experiments.report.paper import variant_label
from experiments.report.summary import (
    EVAL_SUCCESS_KEY,
    SEED_DIAGNOSTICS,
    SUCCESS_THRESHOLDS,
    TRAIN_RETURN_KEY,
)

Lines = list[str]


# --------------------------------------------------------------------------------------------------
# Learning efficiency (Fig. 5), per seed
# --------------------------------------------------------------------------------------------------


def _crossing_cell(cc: Mapping[str, Any]) -> str:
    if cc["n_reached"] == 0:
        return f"not reached (0/{cc['n_seeds']})"
    sd = f" ± {fmt_big(cc['std'])}" if cc["std"] is not None else ""
    return f"{fmt_big(cc['mean'])}{sd} ({cc['n_reached']}/{cc['n_seeds']})"


def _efficiency_row(v: str, e: Mapping[str, Any]) -> list[str]:
    r = [variant_label(v)]
    for th in SUCCESS_THRESHOLDS:
        c = e[f"success_{int(round(th * 100))}"]
        r += [_crossing_cell(c[key]) for key in ("env_steps", "wall_s")]
    fs, fr = e["final_eval_success"], e["final_train_return"]
    r.append(fmt_seed_cell(fs, 3, with_episode_std=False, with_counts=False))
    r.append(fmt_seed_cell(fr, 4, with_episode_std=False, with_counts=False))
    r.append(fmt_big(e["total_env_steps"]["mean"]))
    r.append(fmt_big(e["total_wall_s"]["mean"]))
    return r


def _matched_budget_lines(t: Mapping[str, Any]) -> Lines:
    """Curve success of every variant at the env steps every seed reached."""
    mb = t.get("matched_budget") or {}
    if not (mb.get("variants") and len(mb["variants"]) > 1):
        return []
    lines = [
        "",
        f"Curve success at the same budget, {fmt_big(mb['env_steps'])} env steps per seed "
        "(the most that every seed of every variant reached):",
        "",
    ]
    return lines + table(
        ["variant", "success [%] at matched env steps"],
        [
            [variant_label(v), fmt_seed_cell(e, 3, with_episode_std=False)]
            for v, e in mb["variants"].items()
        ],
    )


def learning_efficiency_section(t: Mapping[str, Any], source: str) -> Lines:
    """Fig. 5's numbers: env steps and seconds to 50 % / 90 % success, final values, budgets."""
    eff = t["learning_efficiency"]
    if not any(e["n_seeds_with_history"] for e in eff.values()):
        return []
    header = ["variant"]
    for th in SUCCESS_THRESHOLDS:
        pct = int(round(th * 100))
        header += [f"env steps to {pct} %", f"wall s to {pct} %"]
    header += ["final curve success [%]", "final train return", "env steps run", "wall s run"]
    rows = [_efficiency_row(v, e) for v, e in eff.items() if e["n_seeds_with_history"]]
    lines = [
        "### Learning efficiency (Fig. 5)",
        "",
        f"Curves: {source}. `mean ± std over the seeds that reached it (reached/seeds)`; "
        "final values: mean ± std across seeds; wall seconds include compilation and depend "
        "on what else shared the machine (see Training runs): compare env steps first.",
        "",
    ]
    return lines + table(header, rows) + _matched_budget_lines(t)


def per_seed_section(t: Mapping[str, Any], source: str) -> Lines:
    """Each seed's final evaluation success, last curve point and last training-episode values."""
    seed_rows = t.get("seed_outcomes") or {}
    if not any(seed_rows.values()):
        return []
    shown = [
        (k, name)
        for k, name in SEED_DIAGNOSTICS
        if any(r.get(k) is not None for rs in seed_rows.values() for r in rs)
    ]
    lines = [
        "",
        "### Per seed",
        "",
        "Final evaluation success at the training size; the last point of the success curve "
        f"({source}); and the training episodes' values at their last step (means over the "
        "last logged epoch's episodes; flags as fractions of episodes): bimodal outcomes and "
        "plateaus show here.",
        "",
    ]
    rows = []
    for v, rs in seed_rows.items():
        for r in rs:
            curve = r.get(EVAL_SUCCESS_KEY)
            rows.append(
                [
                    variant_label(v),
                    str(r["seed"]),
                    fmt(r["eval_success_pct"], 3),
                    fmt(None if curve is None else 100 * curve, 3),
                    fmt(r.get(TRAIN_RETURN_KEY), 4),
                ]
                + [fmt(r.get(k), 3) for k, _ in shown]
            )
    header = [
        "variant",
        "seed",
        "final eval success [%]",
        "final curve success [%]",
        "final train return",
    ]
    return lines + table(header + [name for _, name in shown], rows)


# --------------------------------------------------------------------------------------------------
# Training runs
# --------------------------------------------------------------------------------------------------


def _training_notes(runs: Mapping[str, Mapping[str, Any]]) -> Lines:
    """Bullets under the training-runs table: resumed calls, and where fine-tuning started."""
    notes = []
    for v, r in runs.items():
        if (r.get("training_calls") or 1) > 1:
            notes.append(
                f"{variant_label(v)} was trained in {r['training_calls']} calls (resumed from checkpoints "
                "without the replay buffer); seconds are summed over them."
            )
        lift = r.get("started_from_lift")
        if lift and lift.get("from") == "cloned policy":
            notes.append(
                f"{variant_label(v)} started from the actor cloned from the scripted expert "
                f"(`{lift.get('path')}`; actors only: fresh critics)."
            )
        elif lift:
            capped = " (stopped by the time cap)" if lift.get("capped") else ""
            start = (
                " (actors only, from its policy file: fresh critics)"
                if lift.get("from") == "policy file"
                else ""
            )
            notes.append(
                f"{variant_label(v)} started from its lift policy at {fmt_big(lift.get('env_steps'))} "
                f"env steps{capped}{start}."
            )
    return [""] + [f"* {n}" for n in notes] if notes else []


def training_runs_section(t: Mapping[str, Any]) -> Lines:
    """What each variant's training call did: env steps, budget, time cap, seconds, throughput."""
    runs = {v: r for v, r in (t.get("training_runs") or {}).items() if r}
    if not runs:
        return []
    lines = [
        "",
        "### Training runs",
        "",
        "One compiled program per variant trains all its seeds together; env steps are per seed. "
        "Runs that shared a GPU with other processes show lower env steps/s.",
        "",
    ]
    linked = any(r.get("linked_from") for r in runs.values())
    rows = []
    for v, r in runs.items():
        row = [
            variant_label(v),
            fmt_big(r["env_steps"]),
            fmt_big(r["budget_env_steps"]),
            "yes" if r["capped"] else "no",
            fmt_big(r["train_seconds"]),
            fmt_big(r["compile_seconds"]),
            fmt_big(r["median_env_steps_per_s_all_seeds"]),
            fmt_big(r["gradient_steps_per_seed"]),
        ]
        if linked:
            row.append(f"`{r['linked_from']}`" if r.get("linked_from") else "this folder")
        rows.append(row)
    header = [
        "variant",
        "env steps run",
        "budget",
        "stopped by time cap",
        "train wall s",
        "compile s",
        "env steps/s (all seeds, median)",
        "gradient steps per seed",
    ]
    return lines + table(header + (["trained in"] if linked else []), rows) + _training_notes(runs)
