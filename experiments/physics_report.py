"""The summary's physics sections: success in MuJoCo's C engine beside MJX on the same episodes,
and the robustness curve (held-out hand-cube friction and cube mass, MJX and the C engine), per
task and variant."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments.config import NOMINAL, heldout_scales
from experiments.report.markdown import METHOD_NOTES_HEADING
from experiments.stats import n1_chi_square
from pghrl_jax.files import jsonable, write_atomically


def _rate(per_seed: dict, key: str = "success") -> tuple[float, int]:
    values = [x for entry in per_seed.values() for x in entry.get(key, []) if x is not None]
    return (float(np.mean(values)) if values else float("nan")), len(values)


def engine_rows(out: Path, tasks, variants) -> list[dict]:
    rows = []
    for task in tasks:
        for variant in variants:
            path = out / task / variant / "eval_mujoco.json"
            if path.exists():
                check = json.loads(path.read_text())
                mjx, n = _rate(check["physics"]["mjx"])
                mujoco, _ = _rate(check["physics"]["mujoco"])
                dropped, _ = _rate(check["physics"]["mujoco"], "dropped")
                rows.append(
                    {
                        "task": task,
                        "variant": variant,
                        "episodes": n,
                        "mjx": mjx,
                        "mujoco": mujoco,
                        "difference": mujoco - mjx,
                        "mujoco_dropped": dropped,
                        "p_value": check["p_value"],
                    }
                )
    return rows


def robustness_rows(out: Path, tasks, variants) -> list[dict]:
    """One row per cell and physics condition of its eval_heldout.json (the robustness curve):
    MJX's success, strict success, drops and invalid episodes, and the C engine's on its episodes
    where eval_mujoco.json has the condition; p compares success with the nominal condition (the
    same program's; for folders without one, eval.json's training size is the nominal row)."""
    rows = []
    for task in tasks:
        for variant in variants:
            cell = out / task / variant
            if not (cell / "eval_heldout.json").exists():
                continue
            curve = json.loads((cell / "eval_heldout.json").read_text())
            engine = _engine_conditions(cell)
            if NOMINAL not in curve:  # a folder from before the curve: eval.json's training size
                evals = json.loads((cell / "eval.json").read_text())
                curve = {NOMINAL: {s: e["0%"] for s, e in evals.items()}, **curve}
            nominal = curve[NOMINAL]
            rate0, n0 = _rate(nominal)
            for label, per_seed in curve.items():
                kind, scale = _condition(label)
                rate, n = _rate(per_seed)
                row = {
                    "task": task,
                    "variant": variant,
                    "physics": label,
                    "kind": kind,
                    "scale": scale,
                    "episodes": n,
                    "success": rate,
                    "success_strict": _rate(per_seed, "success_strict")[0],
                    "dropped": _rate(per_seed, "dropped")[0],
                    "invalid": _rate(per_seed, "invalid")[0],
                    "seed_success": _seed_rates(per_seed),
                    "nominal_success": rate0,
                    "p_value": None
                    if label == NOMINAL
                    else n1_chi_square(round(rate * n), n, round(rate0 * n0), n0)[1],
                }
                if label in engine:
                    mujoco = engine[label]["physics"]["mujoco"]
                    row.update(
                        mujoco_success=_rate(mujoco)[0],
                        mujoco_invalid=_rate(mujoco, "invalid")[0],
                        mujoco_seed_success=_seed_rates(mujoco),
                        mujoco_episodes=_rate(mujoco)[1],
                    )
                rows.append(row)
    return rows


def _engine_conditions(cell: Path) -> dict:
    """eval_mujoco.json's records by condition label (its top level: the nominal one)."""
    path = cell / "eval_mujoco.json"
    if not path.exists():
        return {}
    check = json.loads(path.read_text())
    return {NOMINAL: check, **check.get("heldout", {})}


def _condition(label: str) -> tuple[str, float]:
    """("nominal", 1.0), or a held-out spec's kind and scale: "friction=0.5" -> ("friction", 0.5)."""
    if label == NOMINAL:
        return NOMINAL, 1.0
    friction, mass = heldout_scales(label)
    return ("friction", friction) if label.startswith("friction") else ("mass", mass)


def _seed_rates(per_seed: dict) -> list[float]:
    """Each seed's success rate (its valid episodes)."""
    rates = []
    for entry in per_seed.values():
        values = [x for x in entry["success"] if x is not None]
        if values:
            rates.append(float(np.mean(values)))
    return rates


def _pct(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:.1f}"


def markdown(engine: list[dict], robustness: list[dict], figures: list[str] = ()) -> str:
    lines = []
    if engine:
        lines += [
            "",
            "## Success in MuJoCo's C engine beside MJX (same episodes, training size)",
            "",
            "| task | variant | episodes | MJX % | MuJoCo % | difference (points) | dropped in MuJoCo % "
            "| p (exact McNemar, paired) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['task']} | {r['variant']} | {r['episodes']} | {100 * r['mjx']:.1f} | {100 * r['mujoco']:.1f} "
            f"| {100 * r['difference']:+.1f} | {100 * r['mujoco_dropped']:.1f} | {r['p_value']:.3g} |"
            for r in engine
        ]
    if robustness:
        lines += [
            "",
            "## Robustness: success under held-out physics (training size)",
            "",
            "Each condition scales one quantity of the scene's physics (hand-cube friction or cube "
            "mass); nominal is the scene's own, run in the same program. Episodes: all seeds'; the C "
            "engine ran the first of them again. Invalid: episodes whose physics went non-finite or "
            "too fast (left out of the other rates). p: MJX success against nominal (N-1 "
            "chi-square).",
            "",
            "| task | variant | physics | episodes | success % | strict % | dropped % | invalid % "
            "| C engine episodes | C engine success % | C engine invalid % | p |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['task']} | {r['variant']} | {r['physics']} | {r['episodes']} "
            f"| {_pct(r['success'])} | {_pct(r['success_strict'])} | {_pct(r['dropped'])} "
            f"| {_pct(r['invalid'])} | {r.get('mujoco_episodes', '-')} "
            f"| {_pct(r.get('mujoco_success'))} "
            f"| {_pct(r.get('mujoco_invalid'))} "
            f"| {'-' if r['p_value'] is None else format(r['p_value'], '.3g')} |"
            for r in robustness
        ]
        lines += ["", *[f"![robustness curve, {f}]({f})" for f in figures]]
    return "\n".join(lines) + ("\n" if lines else "")


def _insert_sections(path: Path, text: str) -> None:
    """``text`` into the summary with the other tables, before the method notes (at the end of a
    summary that has none)."""
    md = path.read_text(encoding="utf-8")
    at = md.find(f"\n{METHOD_NOTES_HEADING}\n")
    if at < 0:
        md += text
    else:
        md = md[: at + 1] + text.lstrip("\n") + "\n" + md[at + 1 :]
    path.write_text(md, encoding="utf-8")


def append_to_summary(out: Path, tasks, variants) -> dict:
    """Add the sections to summary.md, after the tables and figures and before the method notes,
    draw each task's robustness curve (robustness_<task>.png) and write physics_summary.json;
    returns what was written."""
    engine, robustness = engine_rows(out, tasks, variants), robustness_rows(out, tasks, variants)
    figures = []
    try:
        from experiments.plots.robustness import plot_robustness
    except ImportError:  # no matplotlib: the table alone (results.write_results says so)
        plot_robustness = None
    for task in tasks if plot_robustness else ():
        mine = [r for r in robustness if r["task"] == task]
        if mine and plot_robustness(mine, out / f"robustness_{task}.png", task):
            figures.append(f"robustness_{task}.png")
    if engine or robustness:
        _insert_sections(out / "summary.md", markdown(engine, robustness, figures))
        write_atomically(
            out / "physics_summary.json",
            json.dumps(
                jsonable({"engine": engine, "robustness": robustness}, strict=True), indent=2
            ),
        )
    return {"engine": engine, "robustness": robustness, "figures": figures}
