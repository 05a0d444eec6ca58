"""`python -m experiments.compare`: cells of one task from different folders, tested against scipy."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats as sps

from experiments import compare


def _write_cell(root, task, variant, rates, episodes, seed):
    """A finished cell with random 0/1 success per seed: ``rates`` maps each size to per-seed rates."""
    rng = np.random.default_rng(seed)
    cell = root / task / variant
    cell.mkdir(parents=True)
    evals = {
        str(s): {
            size: {"success": [float(x) for x in rng.random(episodes[s]) < rate[s]]}
            for size, rate in rates.items()
        }
        for s in range(len(episodes))
    }
    (cell / "eval.json").write_text(json.dumps(evals))
    (cell / "done.json").write_text(json.dumps({"env_steps": 1024, "scene_sha256": "abc"}))
    return cell, evals


def test_compare_matches_scipy_on_random_cells(tmp_path, capsys):
    a, ev_a = _write_cell(
        tmp_path / "run1",
        "lift",
        "pghrl",
        {"0%": [0.9, 0.8, 0.95], "+5%": [0.5, 0.6, 0.7]},
        [40, 35, 50],
        seed=1,
    )
    b, ev_b = _write_cell(
        tmp_path / "run2",
        "lift",
        "task_only",
        {"0%": [0.6, 0.7, 0.5, 0.9]},
        [30, 30, 45, 20],
        seed=2,
    )
    out = tmp_path / "cmp.json"
    assert compare.main([str(a), str(b), "--json", str(out)]) == 0
    assert "p pooled" in capsys.readouterr().out
    record = json.loads(out.read_text())
    (row,) = record["comparisons"][0]["rows"]  # only the size both cells have
    assert row["size"] == "0%"
    per_seed_a = [np.array(ev_a[s]["0%"]["success"]) for s in ev_a]
    per_seed_b = [np.array(ev_b[s]["0%"]["success"]) for s in ev_b]
    sa, na = int(sum(x.sum() for x in per_seed_a)), sum(x.size for x in per_seed_a)
    sb, nb = int(sum(x.sum() for x in per_seed_b)), sum(x.size for x in per_seed_b)
    table = np.array([[sa, na - sa], [sb, nb - sb]])
    pearson = sps.chi2_contingency(table, correction=False)[0]
    expected_chi2 = pearson * (na + nb - 1) / (na + nb)
    assert row["chi2"] == pytest.approx(expected_chi2, rel=1e-12)
    assert row["p_pooled_episodes"] == pytest.approx(sps.chi2.sf(expected_chi2, 1), rel=1e-9)
    assert row["first_pct"] == pytest.approx(100 * sa / na) and row["other_episodes"] == nb
    expected_seed_p = sps.f_oneway(
        [x.mean() for x in per_seed_a], [x.mean() for x in per_seed_b]
    ).pvalue
    assert row["p_seed_means"] == pytest.approx(expected_seed_p, rel=1e-9)
    assert row["first_seed_means_pct"] == pytest.approx([100 * x.mean() for x in per_seed_a])
    assert record["cells"][1]["variant"] == "task_only" and "success" not in record["cells"][1]


def test_compare_refuses_bad_input(tmp_path, capsys):
    a, _ = _write_cell(tmp_path / "r", "lift", "pghrl", {"0%": [0.5]}, [10], seed=0)
    b, _ = _write_cell(tmp_path / "r", "relocate", "pghrl", {"0%": [0.5]}, [10], seed=0)
    assert compare.main([str(a), str(b)]) == 2
    assert "different tasks" in capsys.readouterr().err
    assert compare.main([str(a), str(tmp_path / "r")]) == 2
    assert "not a finished cell" in capsys.readouterr().err
    assert compare.main([str(a)]) == 2
    assert "at least two" in capsys.readouterr().err


def test_cells_joined_by_plus_pool_their_seeds(tmp_path, capsys):
    a1, ev_a1 = _write_cell(
        tmp_path / "s0", "relocate", "pghrl", {"0%": [0.9], "+5%": [0.4]}, [60], seed=3
    )
    a2, ev_a2 = _write_cell(tmp_path / "s1", "relocate", "pghrl", {"0%": [0.7]}, [50], seed=4)
    b1, ev_b1 = _write_cell(tmp_path / "s0", "relocate", "task_only", {"0%": [0.6]}, [60], seed=5)
    b2, ev_b2 = _write_cell(tmp_path / "s1", "relocate", "task_only", {"0%": [0.5]}, [50], seed=6)
    out = tmp_path / "cmp.json"
    assert compare.main([f"{a1}+{a2}", f"{b1}+{b2}", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    (row,) = record["comparisons"][0]["rows"]  # +5% is in one of the joined cells only
    a = [np.array(ev["0"]["0%"]["success"]) for ev in (ev_a1, ev_a2)]
    b = [np.array(ev["0"]["0%"]["success"]) for ev in (ev_b1, ev_b2)]
    assert row["first_episodes"] == 110 and row["first_successes"] == int(sum(x.sum() for x in a))
    assert row["first_seed_means_pct"] == pytest.approx([100 * x.mean() for x in a])
    expected = sps.f_oneway([x.mean() for x in a], [x.mean() for x in b]).pvalue
    assert row["p_seed_means"] == pytest.approx(expected, rel=1e-9)
    assert (
        record["cells"][0]["seeds"] == [f"{a1}:0", f"{a2}:0"]
        and record["cells"][0]["variant"] == "pghrl"
    )
    other_task, _ = _write_cell(tmp_path / "s2", "align", "pghrl", {"0%": [0.5]}, [10], seed=7)
    assert compare.main([f"{a1}+{other_task}", str(b1)]) == 2
    assert "different tasks" in capsys.readouterr().err
    assert compare.main([f"{a1}+", str(b1)]) == 2
    assert "empty cell path" in capsys.readouterr().err


def test_physics_checks_are_compared_like_sizes(tmp_path):
    """eval_mujoco.json (C engine, and MJX on its episodes) and eval_heldout.json rows appear
    where both cells have them, counted from their own per-episode success."""
    rng = np.random.default_rng(8)
    cells = []
    for run, with_heldout in (("run1", True), ("run2", False)):
        cell, _ = _write_cell(tmp_path / run, "lift", "pghrl", {"0%": [0.9, 0.8]}, [20, 20], seed=9)
        draw = lambda: {
            str(s): {"success": [float(x) for x in rng.random(16) < 0.7]} for s in range(2)
        }  # noqa: E731
        check = {"episodes": 16, "physics": {"mjx": draw(), "mujoco": draw()}}
        (cell / "eval_mujoco.json").write_text(json.dumps(check))
        if with_heldout:
            (cell / "eval_heldout.json").write_text(json.dumps({"friction=0.5": draw()}))
        cells.append((cell, check))
    out = tmp_path / "cmp.json"
    assert compare.main([str(cells[0][0]), str(cells[1][0]), "--json", str(out)]) == 0
    rows = {r["size"]: r for r in json.loads(out.read_text())["comparisons"][0]["rows"]}
    assert set(rows) == {"0%", "C engine", "MJX (C-engine episodes)"}  # held-out: one cell only
    for (cell, check), side in zip(cells, ("first", "other")):
        wins = sum(sum(e["success"]) for e in check["physics"]["mujoco"].values())
        assert rows["C engine"][f"{side}_successes"] == wins
        assert rows["C engine"][f"{side}_episodes"] == 32
