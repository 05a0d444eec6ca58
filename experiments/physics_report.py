"""The summary's physics sections: success in MuJoCo's C engine beside MJX on the same episodes,
and lift under held-out physics (hand-cube friction, cube mass), per task and variant."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from experiments.report.markdown import METHOD_NOTES_HEADING
from experiments.stats import n1_chi_square


def _rate(per_seed: dict, key: str = "success") -> tuple[float, int]:
    values = [x for entry in per_seed.values() for x in entry[key] if x is not None]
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


def heldout_rows(out: Path, tasks, variants) -> list[dict]:
    rows = []
    for task in tasks:
        for variant in variants:
            cell = out / task / variant
            if not (cell / "eval_heldout.json").exists():
                continue
            nominal, n0 = _rate(
                {s: e["0%"] for s, e in json.loads((cell / "eval.json").read_text()).items()}
            )
            for spec, per_seed in json.loads((cell / "eval_heldout.json").read_text()).items():
                rate, n = _rate(per_seed)
                _, p = n1_chi_square(round(rate * n), n, round(nominal * n0), n0)
                rows.append(
                    {
                        "task": task,
                        "variant": variant,
                        "physics": spec,
                        "episodes": n,
                        "success": rate,
                        "nominal_success": nominal,
                        "p_value": p,
                    }
                )
    return rows


def markdown(engine: list[dict], heldout: list[dict]) -> str:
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
    if heldout:
        lines += [
            "",
            "## Lift under held-out physics (training size)",
            "",
            "| variant | physics | episodes | success % | nominal success % | p (N-1 chi-square) |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['variant']} | {r['physics']} | {r['episodes']} | {100 * r['success']:.1f} "
            f"| {100 * r['nominal_success']:.1f} | {r['p_value']:.3g} |"
            for r in heldout
        ]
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
    and write physics_summary.json; returns what was written."""
    engine, heldout = engine_rows(out, tasks, variants), heldout_rows(out, tasks, variants)
    if engine or heldout:
        _insert_sections(out / "summary.md", markdown(engine, heldout))
        (out / "physics_summary.json").write_text(
            json.dumps({"engine": engine, "heldout": heldout}, indent=2)
        )
    return {"engine": engine, "heldout": heldout}
