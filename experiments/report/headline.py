"""The verdict sentences at the top of ``summary.md``, computed from the data.

:func:`headline` names the variant with the highest training-size success, says whether it beats
every other variant (N-1 chi-square on pooled episodes, with a seed-level check) and whether the
paper's claim is reproduced; :func:`budget_note` and :func:`runs_note` add what a reader must
know before trusting a comparison (unequal training, cells of other runs).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

from experiments import stats
from experiments.report.formatting import fmt_p
from experiments.report.paper import (
    REFERENCE_VARIANT,
    SIGNIFICANCE_LEVEL,
    TASK_LABELS,
    TRAINING_SIZE,
    variant_label,
)

#: The baselines of the paper's claim: PG-H-RL significantly above both (Tables II, V).
PAPER_BASELINES = ("linear", "task_only")


def budget_note(runs: Mapping[str, Mapping[str, Any] | None]) -> str | None:
    """Says which variants stopped short of their budget (time cap): a headline comparing them
    with fully trained ones compares unequal training, and the reader must know it."""
    short = {
        v: r
        for v, r in runs.items()
        if r
        and r.get("capped")
        and r.get("env_steps")
        and r.get("budget_env_steps")
        and r["env_steps"] < r["budget_env_steps"]
    }
    if not short:
        return None
    steps = lambda r: f"{r['env_steps'] / 1e6:.2f}M of {r['budget_env_steps'] / 1e6:.0f}M"  # noqa: E731
    if (
        len(short) == len([r for r in runs.values() if r])
        and len({r["env_steps"] for r in short.values()}) == 1
    ):
        return (
            f"Every variant stopped at {steps(next(iter(short.values())))} env steps per seed (time cap): "
            "these are readings at equal, unfinished training."
        )
    parts = ", ".join(f"{variant_label(v)} at {steps(r)}" for v, r in short.items())
    return (
        f"Unequal training: {parts} env steps per seed stopped by the time cap; the others ran their "
        "budget (Learning efficiency compares all at matched env steps)."
    )


def runs_note(by_variant: Mapping[str, Sequence[Mapping[str, Any]]]) -> str | None:
    """Says which variants were trained in another run (cells linked in from other folders).
    Runs of one config differ by more than episodes do (seeds diverge: GPU sums are not bitwise
    reproducible), so pooled-episode p-values between runs overstate the evidence."""
    sources = {v: cs[0].get("linked_from") for v, cs in by_variant.items() if cs}
    # <run folder>/<task>/<variant>: cells of one other folder share its run folder
    runs = {os.path.dirname(os.path.dirname(src)) if src else None for src in sources.values()}
    if len(runs) < 2:
        return None
    parts = ", ".join(f"{variant_label(v)} from `{src}`" for v, src in sources.items() if src)
    here = [variant_label(v) for v, src in sources.items() if not src]
    where = f"; {', '.join(here)} here" if here else ""
    return (
        f"These variants were trained in different runs ({parts}{where}): between runs the seed is what "
        "varies, so read the seed-level p-values; pooled-episode p-values overstate the evidence."
    )


def _comparisons(winner: str, ranked: Sequence[str], success, rates, seed_success) -> list[dict]:
    """The winner against every other variant: N-1 chi-square on pooled episodes, and one-way
    ANOVA on per-seed success rates."""
    comparisons = []
    for other in ranked:
        if other == winner:
            continue
        a, b = success[winner], success[other]
        chi2, p = stats.n1_chi_square(a["successes"], a["episodes"], b["successes"], b["episodes"])
        p_seed = stats.anova_p(seed_success[winner], seed_success[other])
        comparisons.append(
            {
                "variant": other,
                "success_pct": rates[other],
                "chi2": chi2,
                "p": p,
                "significant": bool(p < SIGNIFICANCE_LEVEL),
                "p_seed_means": p_seed,
            }
        )
    return comparisons


def _no_winner_statement(label: str, present, leaders, best_rate: float, n_txt) -> str | None:
    """The statement where there is no winner to test: one variant, no success, or a tie."""
    winner = leaders[0]
    if len(present) == 1:
        return (
            f"**{label}**: only {variant_label(winner)} was run ({best_rate:.1f} % success at the training size, {n_txt(winner)}); "
            "there is nothing to compare it with."
        )
    if best_rate == 0.0:
        return (
            f"**{label}**: no variant succeeded in any training-size episode; there is no winner."
        )
    if len(leaders) > 1:
        names = ", ".join(variant_label(v) for v in leaders)
        return f"**{label}**: tie at {best_rate:.1f} % training-size success between {names}; no winner."
    return None


def _winner_text(label: str, winner: str, best_rate: float, n_txt, comparisons) -> str:
    """The winner's sentence: against which variants its lead is significant, and the seed check."""

    def describe(cs: list[dict[str, Any]]) -> str:
        return ", ".join(
            f"{variant_label(c['variant'])} ({c['success_pct']:.1f} %, p = {fmt_p(c['p'])})"
            for c in cs
        )

    better = [c for c in comparisons if c["significant"]]
    unclear = [c for c in comparisons if not c["significant"]]
    test = f"N-1 chi-square on pooled episodes, p < {SIGNIFICANCE_LEVEL}"
    text = f"**{label}**: **{variant_label(winner)}** has the highest success at the training size, {best_rate:.1f} % ({n_txt(winner)})."
    if not unclear:
        text += (
            f" It is significantly better ({test}) than every other variant: {describe(better)}."
        )
    elif not better:
        text += f" Its lead is **not significant** ({test}) against any other variant: {describe(unclear)}; on this evidence the variants cannot be told apart."
    else:
        text += f" It is significantly better ({test}) than {describe(better)}, but **not** significantly better than {describe(unclear)}."
    seed_parts = [
        f"{variant_label(c['variant'])} p = {fmt_p(c['p_seed_means'])}"
        for c in comparisons
        if math.isfinite(c["p_seed_means"])
    ]
    if seed_parts:
        text += (
            " Seed-level check (one-way ANOVA on per-seed success rates, few samples): "
            + ", ".join(seed_parts)
            + "."
        )
    return text


def _seed_level_text(baselines: Sequence[str], seed_success, result: dict[str, Any]) -> str:
    """Whether a reproduced claim holds on per-seed success rates too (the paper's test pools
    episodes; a lead carried by one or two seeds passes it); sets ``paper_claim_seed_level``."""
    p_seeds = {
        b: stats.anova_p(seed_success[REFERENCE_VARIANT], seed_success[b]) for b in baselines
    }
    weak = [b for b, p in p_seeds.items() if not (math.isfinite(p) and p < SIGNIFICANCE_LEVEL)]
    untestable = [b for b, p in p_seeds.items() if not math.isfinite(p)]
    result["paper_claim_seed_level"] = None if untestable else not weak
    if untestable:
        return (
            " on pooled episodes; a per-seed test is not possible here (too few seeds, or no "
            "spread between them) against "
            + " and ".join(variant_label(b) for b in untestable)
            + "."
        )
    if weak:
        return (
            " on pooled episodes, but **not at the seed level** (per-seed success rates: "
            + ", ".join(f"{variant_label(b)} p = {fmt_p(p_seeds[b])}" for b in weak)
            + "): the lead rests on a few seeds."
        )
    return " and at the seed level."


def _paper_claim_text(present, success, rates, seed_success, result: dict[str, Any]) -> str:
    """Whether the paper's claim (PG-H-RL significantly above Linear Summed and Task Only) is
    reproduced by its own test; sets ``paper_claim_reproduced`` (and the seed-level flag)."""
    baselines = [v for v in PAPER_BASELINES if v in present]
    if REFERENCE_VARIANT not in present or not baselines:
        return ""
    a = success[REFERENCE_VARIANT]
    failed = []
    for b_name in baselines:
        b = success[b_name]
        _, p = stats.n1_chi_square(a["successes"], a["episodes"], b["successes"], b["episodes"])
        if not (rates[REFERENCE_VARIANT] > rates[b_name] and p < SIGNIFICANCE_LEVEL):
            failed.append(b_name)
    result["paper_claim_reproduced"] = not failed
    names = " and ".join(variant_label(v) for v in baselines)
    if failed:
        return (
            f" The paper's claim (PG-H-RL significantly above {names}) is **not reproduced** against "
            + " and ".join(variant_label(v) for v in failed)
            + "."
        )
    text = f" The paper's claim (PG-H-RL significantly above {names}) is **reproduced** by the paper's test"
    return text + _seed_level_text(baselines, seed_success, result)


def headline(
    task: str, success_at_train: Mapping[str, Mapping[str, Any]], seed_success: Mapping[str, list]
) -> dict[str, Any]:
    """Winner by pooled training-size success, and whether it beats every other variant (N-1 chi-square)."""
    present = [v for v, e in success_at_train.items() if e["episodes"] > 0]
    label = TASK_LABELS.get(task, task)
    result: dict[str, Any] = {"task": task, "variants": present}
    if not present:
        result["statement"] = f"**{label}**: no training-size ({TRAINING_SIZE}) success data."
        return result
    rates = {v: success_at_train[v]["pooled_pct"] for v in present}
    best_rate = max(rates.values())
    ranked = sorted(present, key=lambda v: -rates[v])
    leaders = [v for v in ranked if rates[v] == best_rate]
    winner = leaders[0]
    n_txt = lambda v: (  # noqa: E731
        f"{success_at_train[v]['n_seeds']} seeds, {success_at_train[v]['episodes']} episodes"
    )
    comparisons = _comparisons(winner, ranked, success_at_train, rates, seed_success)
    result.update(
        winner=winner,
        winner_success_pct=best_rate,
        tied_with=leaders[1:],
        ranking=ranked,
        comparisons=comparisons,
    )
    result["significant_vs_all"] = bool(comparisons) and all(c["significant"] for c in comparisons)
    statement = _no_winner_statement(label, present, leaders, best_rate, n_txt)
    if statement is not None:
        result["statement"] = statement
        return result
    text = _winner_text(label, winner, best_rate, n_txt, comparisons)
    text += _paper_claim_text(present, success_at_train, rates, seed_success, result)
    result["statement"] = text
    return result
