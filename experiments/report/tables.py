"""The paper's tables as markdown, per task: success rates (Table II and strict success), the N-1
chi-square tests (Table V), the outcome measures (Table III), the one-way ANOVAs (Table IV) and
the best run (Table VI), each beside the paper's numbers where it has them.

Each function takes one task's summary data (:func:`experiments.report.summary.task_summary`)
and the paper's numbers for that task, and returns the section's lines ([] when it has no data).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from experiments.report.formatting import (
    DASH,
    fmt,
    fmt_p,
    fmt_p_marked,
    fmt_seed_cell,
    fmt_success_cell,
    table,
)
from experiments.report.grouping import is_training_size
from experiments.report.paper import TASK_ERROR_LABELS, TRAINING_SIZE, variant_label
from experiments.report.summary import task_metrics

Lines = list[str]


def _paper_get(paper: Mapping[str, Any], *keys: str) -> Any:
    node: Any = paper
    for k in keys:
        if not isinstance(node, Mapping) or k not in node:
            return None
        node = node[k]
    return node


def _size_label(size: str) -> str:
    return size + (" (training)" if is_training_size(size) else "")


# --------------------------------------------------------------------------------------------------
# Success (Tables II, V)
# --------------------------------------------------------------------------------------------------


def _unmatched_episodes_note(
    success_by_size: Mapping[str, Mapping[str, Any]], any_invalid: bool = False
) -> Lines:
    """A warning where variants were evaluated on different numbers of episodes at a size: such
    cells cannot have seen the same numbered episodes (evaluations before 2026-12-16, commit
    8e80d08, drew each episode's size at random), so comparisons there are not on common
    episodes."""
    uneven = {
        size: {v: e["episodes"] for v, e in row.items() if e and e.get("episodes")}
        for size, row in success_by_size.items()
    }
    uneven = {size: counts for size, counts in uneven.items() if len(set(counts.values())) > 1}
    if not uneven:
        return []
    sizes = ", ".join(
        f"{size}: " + " / ".join(f"{variant_label(v)} {n}" for v, n in counts.items())
        for size, counts in uneven.items()
    )
    return [
        f"Episode counts differ between variants ({sizes}): those cells were not evaluated on the "
        "same numbered episodes (evaluations before 2026-12-16 drew each episode's cube size at "
        f"random{'; episodes ended by non-finite physics are left out' if any_invalid else ''}), so "
        "their comparisons at those sizes are not on common episodes.",
        "",
    ]


def _success_notes(t: Mapping[str, Any]) -> Lines:
    """Under Table II: unequal episode counts, and episodes left out for non-finite physics."""
    invalid = {v: n for v, n in t.get("invalid_episodes", {}).items() if n}
    lines = _unmatched_episodes_note(t["success"], any_invalid=bool(invalid))
    if invalid:
        lines += [
            "Evaluation episodes ended by non-finite physics, left out of every rate and mean: "
            + ", ".join(f"{variant_label(v)} {n}" for v, n in invalid.items())
            + ".",
            "",
        ]
    return lines


def success_table(t: Mapping[str, Any], tp: Mapping[str, Any], key: str) -> Lines:
    """Table II (``key`` "success", beside the paper's) or the strict success rates per size."""
    if not t[key]:
        return []
    if key == "success":
        title = "Success rate per cube size [%] (paper definition) (Table II)"
    else:
        title = "Strict success rate per cube size [%]"
    has_paper = key == "success" and bool(_paper_get(tp, "success_by_size"))
    paper_col = {
        v: has_paper and _paper_get(tp, "success_by_size", TRAINING_SIZE, v) is not None
        for v in t["variants"]
    }
    header = ["cube side"]
    for v in t["variants"]:
        header.append(variant_label(v))
        if paper_col[v]:
            header.append(f"{variant_label(v)} (paper)")
    rows = []
    for size, row in t[key].items():
        cells_txt = [_size_label(size)]
        for v in t["variants"]:
            cells_txt.append(fmt_success_cell(row.get(v)))
            if paper_col[v]:
                pv = _paper_get(tp, "success_by_size", size, v)
                cells_txt.append(DASH if pv is None else f"{pv}")
        rows.append(cells_txt)
    lines = [f"### {title}", ""] + table(header, rows)
    return lines + (_success_notes(t) if key == "success" else [])


def chi_square_table(t: Mapping[str, Any], tp: Mapping[str, Any]) -> Lines:
    """Table V: N-1 chi-square p-values, the reference against each baseline, per size."""
    reference, baselines = t["reference"], t["baselines"]
    if not (t["chi_square"] and baselines):
        return []
    has_paper = bool(_paper_get(tp, "chi_square_p"))
    paper_col = {
        b: has_paper and _paper_get(tp, "chi_square_p", TRAINING_SIZE, b) is not None
        for b in baselines
    }
    header = ["cube side"]
    for b in baselines:
        header.append(f"{variant_label(reference)} vs {variant_label(b)}: p (chi2)")
        if paper_col[b]:
            header.append("paper p")
    rows = []
    for size, row in t["chi_square"].items():
        r = [_size_label(size)]
        for b in baselines:
            e = row.get(b)
            r.append(DASH if e is None else f"{fmt_p_marked(e['p'])} ({fmt(e['chi2'], 3)})")
            if paper_col[b]:
                r.append(fmt_p(_paper_get(tp, "chi_square_p", size, b)))
        rows.append(r)
    return ["### N-1 chi-square test on success counts (Table V)", ""] + table(header, rows)


# --------------------------------------------------------------------------------------------------
# Outcome measures (Tables III, IV)
# --------------------------------------------------------------------------------------------------


def metrics_table(task: str, t: Mapping[str, Any], tp: Mapping[str, Any]) -> Lines:
    """Table III: continuous outcome measures at the training size, beside the paper's."""
    if not t["metrics"]:
        return []
    paper_col = {
        v: bool(_paper_get(tp, "metrics"))
        and any(_paper_get(tp, "metrics", m, v) is not None for m in t["metrics"])
        for v in t["variants"]
    }
    header = ["metric (training size)"]
    for v in t["variants"]:
        header.append(variant_label(v))
        if paper_col[v]:
            header.append(f"{variant_label(v)} (paper)")
    rows = []
    for metric, row_label, _scale in task_metrics(task):
        if metric not in t["metrics"]:
            continue
        r = [row_label]
        for v in t["variants"]:
            r.append(fmt_seed_cell(t["metrics"][metric].get(v)))
            if paper_col[v]:
                r.append(fmt(_paper_get(tp, "metrics", metric, v)))
        rows.append(r)
    return [
        "### Outcome measures (Table III)",
        "",
        "`mean ± std across seeds [std over episodes] (seeds/values)`",
        "",
    ] + table(header, rows)


def anova_table(task: str, t: Mapping[str, Any], tp: Mapping[str, Any]) -> Lines:
    """Table IV: one-way ANOVA p-values on pooled episodes and on per-seed means."""
    if not t["anova"]:
        return []
    reference, baselines = t["reference"], t["baselines"]
    paper_col = {
        b: bool(_paper_get(tp, "anova_p"))
        and any(_paper_get(tp, "anova_p", m, b) is not None for m in t["anova"])
        for b in baselines
    }
    header = ["metric"]
    for b in baselines:
        header += [
            f"{variant_label(reference)} vs {variant_label(b)}: p (episodes)",
            "p (seed means)",
        ]
        if paper_col[b]:
            header.append("paper p")
    rows = []
    for metric, row_label, _scale in task_metrics(task):
        if metric not in t["anova"]:
            continue
        r = [row_label]
        for b in baselines:
            e = t["anova"][metric].get(b)
            r += (
                [DASH, DASH]
                if e is None
                else [fmt_p_marked(e["p_episodes"]), fmt_p_marked(e["p_seed_means"])]
            )
            if paper_col[b]:
                r.append(fmt_p(_paper_get(tp, "anova_p", metric, b)))
        rows.append(r)
    return ["### One-way ANOVA p-values (Table IV)", ""] + table(header, rows)


# --------------------------------------------------------------------------------------------------
# Best run (Table VI)
# --------------------------------------------------------------------------------------------------


def _paper_best_cells(pb: Mapping[str, Any] | None) -> list[str]:
    if not pb:
        return [DASH, DASH, DASH]
    return [
        f"{pb['success']}",
        f"{fmt(pb['error_mean'])} [{fmt(pb['error_std'], 3)}]",
        f"{fmt(pb['q_vew_mean'])} [{fmt(pb['q_vew_std'], 3)}]",
    ]


def best_run_table(task: str, t: Mapping[str, Any], tp: Mapping[str, Any]) -> Lines:
    """Table VI: each variant's best seed, beside the paper's best run."""
    best = {v: b for v, b in t["best_run"].items() if b}
    if not best:
        return []
    error_name, error_unit = TASK_ERROR_LABELS.get(task, ("task error", ""))
    header = [
        "variant",
        "seed (of n)",
        "success [%]",
        f"mean {error_name} [std] [{error_unit}]",
        "Q_vew [std] (grasped)",
        "strict success [%]",
        "drop rate [%]",
    ]
    has_paper = bool(_paper_get(tp, "best_run"))
    if has_paper:
        header += [
            "paper success [%]",
            f"paper {'object height' if task == 'lift' else 'mean error'} [std]",
            "paper Q_vew [std]",
        ]
    rows = []
    for v, b in best.items():
        r = [
            variant_label(v),
            f"{b['seed']} (of {b['n_seeds_compared']})",
            f"{b['success']:.1f} (n={b['n_episodes']})",
            f"{fmt(b['error_mean'])} [{fmt(b['error_std'], 3)}]",
            f"{fmt(b['q_vew_mean'])} [{fmt(b['q_vew_std'], 3)}] ({b['q_vew_n']})",
            fmt(b["strict_mean"], 3),
            fmt(b["dropped_mean"], 3),
        ]
        if has_paper:
            r += _paper_best_cells(_paper_get(tp, "best_run", v))
        rows.append(r)
    return ["### Best run (Table VI)", ""] + table(header, rows)
