"""Statistics against scipy and by hand, report files from synthetic cells, plots as non-empty PNGs.

No jax: experiments.stats / report / plots work on plain numpy data.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from experiments import common, physics_report, plots, report, results, stats

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------------------------------
# Synthetic data in the sweep's shapes
# --------------------------------------------------------------------------------------------------

# success probability per variant at the training size (roughly the paper's Table II)
_P_SUCCESS = {"pghrl": 0.63, "linear": 0.22, "task_only": 0.30, "pghrl_soft": 0.55}


def synthetic_eval(rng, variant, task, n_episodes, size_shift=0.0):
    p = float(
        np.clip(_P_SUCCESS[variant] - 1.5 * abs(size_shift) + rng.normal(0, 0.05), 0.01, 0.99)
    )
    success = (rng.random(n_episodes) < p).astype(float)
    scale = 20.0 if task == "align" else 0.05
    task_error = np.abs(rng.normal(0, scale, n_episodes)) + (1 - success) * scale
    q_vew = rng.gamma(4.0, 6.0 if variant.startswith("pghrl") else 2.5, n_episodes)
    q_vew[rng.random(n_episodes) < 0.2] = np.nan  # never grasped
    return {
        "success": success,
        "success_strict": success * (rng.random(n_episodes) < 0.5),
        "task_error": task_error,
        "height_error": np.abs(rng.normal(0, 0.03, n_episodes)),
        "dist_obj_hand": np.abs(rng.normal(0.1, 0.04, n_episodes)),
        "q_vew": q_vew,
        "dropped": (rng.random(n_episodes) < 0.1).astype(float),
        "episode_return": rng.normal(100 * p, 10, n_episodes),
    }


def synthetic_history(rng, variant, n_rows=40, steps_per_row=25_000):
    p_final = _P_SUCCESS[variant] + 0.3
    speed = 1.0 / (12 if variant.startswith("pghrl") else 20)
    rows, wall = [], 0.0
    for i in range(1, n_rows + 1):
        wall += steps_per_row / rng.uniform(4000, 6000)
        progress = 1 - math.exp(-speed * i)
        row = {
            "env_steps": i * steps_per_row,
            "wall_s": wall,
            "train/episode_return": 150 * progress + rng.normal(0, 5),
        }
        if i % 2 == 0:  # evaluation only every other row
            row["eval/success"] = float(np.clip(p_final * progress + rng.normal(0, 0.04), 0, 1))
        rows.append(row)
    return rows


def synthetic_cells(
    tasks=("lift", "relocate", "align"),
    variants=("pghrl", "linear", "task_only", "pghrl_soft"),
    seeds=(0, 1, 2),
    n_episodes=60,
    seed=0,
):
    rng = np.random.default_rng(seed)
    cells = []
    for task in tasks:
        sizes = (
            {"-15%": -0.15, "-5%": -0.05, "0%": 0.0, "+5%": 0.05, "+15%": 0.15}
            if task == "lift"
            else {"0%": 0.0}
        )
        for variant in variants:
            if task == "align" and variant == "linear":
                continue  # as in the paper
            for s in seeds:
                cells.append(
                    {
                        "task": task,
                        "variant": variant,
                        "seed": s,
                        "eval": {
                            label: synthetic_eval(rng, variant, task, n_episodes, shift)
                            for label, shift in sizes.items()
                        },
                        "history": synthetic_history(rng, variant),
                    }
                )
    return cells


def synthetic_trace(rng, n_steps=80):
    steps = np.arange(n_steps)
    lam = (steps >= 21).astype(float)
    mu = (steps >= 25).astype(float)
    nu = (steps >= 29).astype(float)
    stage = np.where(steps < 21, 1, np.where(steps < 33, 2, 3))
    dist = np.maximum(0.3 * np.exp(-steps / 8), 0.02)
    q = np.where(nu > 0, 20 + 5 * np.sin(steps / 6) + rng.normal(0, 1, n_steps), np.nan)
    terms = {
        "p_target": -dist,
        "p_preshape": np.where(steps < 10, -0.05, 0.0),
        "r_dist": lam * 0.3,
        "r_graspable": mu * 0.1,
        "r_vew": nu * np.nan_to_num(q) / 40,
        "r_obj_height": (stage == 3) * np.minimum((steps - 33) / 20, 1.0),
    }
    trace = {f"reward_w/{k}": v for k, v in terms.items()}
    trace.update(
        {
            "reward": sum(terms.values()),
            "gate/lambda": lam,
            "gate/mu": mu,
            "gate/nu": nu,
            "stage": stage,
            "q_vew": q,
        }
    )
    return trace


# --------------------------------------------------------------------------------------------------
# stats
# --------------------------------------------------------------------------------------------------


def test_anova_matches_scipy_and_drops_nans():
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(0, 1, 40), rng.normal(0.5, 1, 35), rng.normal(1, 2, 30)
    expected = sps.f_oneway(a, b)
    assert stats.anova_p(a, b) == pytest.approx(expected.pvalue, rel=1e-12)
    f, p = stats.anova(a, b, c)
    exp3 = sps.f_oneway(a, b, c)
    assert (f, p) == (
        pytest.approx(exp3.statistic, rel=1e-12),
        pytest.approx(exp3.pvalue, rel=1e-12),
    )
    # NaNs are dropped, not propagated
    a_nan = np.concatenate([a, [np.nan, np.nan]])
    assert stats.anova_p(a_nan, b) == pytest.approx(expected.pvalue, rel=1e-12)
    # two groups: ANOVA is the pooled-variance t-test
    assert stats.anova_p(a, b) == pytest.approx(sps.ttest_ind(a, b).pvalue, rel=1e-9)


def test_anova_degenerate_cases_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(stats.anova_p([1.0, 2.0], [np.nan, np.nan]))  # one group empty
        assert math.isnan(stats.anova_p([1.0], [2.0]))  # no within-group dof
        assert stats.anova([3.0, 3.0], [3.0, 3.0, 3.0]) == (0.0, 1.0)  # identical constants
        assert stats.anova([1.0, 1.0], [2.0, 2.0]) == (math.inf, 0.0)  # constants that differ
        # equal means with spread (1 success in 500 each, as in a summary): scipy gives p = NaN
        one_in_500 = np.zeros(500)
        one_in_500[7] = 1.0
        assert stats.anova(one_in_500, np.roll(one_in_500, 100)) == (0.0, 1.0)


def test_n1_chi_square_by_hand():
    # 2x2 table: a = 63/100 successes, b = 20/100.
    #   rows r1 = r2 = 100, columns c1 = 83 successes, c2 = 117 failures, N = 200
    #   ad - bc = 63*80 - 37*20 = 5040 - 740 = 4300
    #   Pearson chi2 = N (ad-bc)^2 / (r1 r2 c1 c2) = 200 * 4300^2 / (100*100*83*117) = 3_698_000_000 / 97_110_000
    #   N-1 chi2     = 199 * 4300^2 / (100*100*83*117)                             = 3_679_510_000 / 97_110_000
    chi2_expected = 3_679_510_000 / 97_110_000  # = 37.8901...
    chi2, p = stats.n1_chi_square(63, 100, 20, 100)
    assert chi2 == pytest.approx(chi2_expected, rel=1e-12)
    assert chi2 == pytest.approx(37.89012460, rel=1e-8)
    # 1 dof: p = erfc(sqrt(chi2 / 2))
    assert p == pytest.approx(math.erfc(math.sqrt(chi2_expected / 2)), rel=1e-9)
    # (N-1)/N times scipy's Pearson chi-square without Yates correction
    pearson = sps.chi2_contingency([[63, 37], [20, 80]], correction=False)[0]
    assert chi2 == pytest.approx(199 / 200 * pearson, rel=1e-12)
    # symmetric in the groups, and unequal group sizes work
    assert stats.n1_chi_square(20, 100, 63, 100)[0] == pytest.approx(chi2)
    c2, _ = stats.n1_chi_square(5, 12, 9, 30)
    n, ad_bc = 42, 5 * 21 - 7 * 9
    assert c2 == pytest.approx((n - 1) * ad_bc**2 / (12 * 30 * 14 * 28), rel=1e-12)


def test_n1_chi_square_degenerate():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert stats.n1_chi_square(10, 10, 7, 7) == (0.0, 1.0)  # all success in both
        assert stats.n1_chi_square(0, 10, 0, 50) == (0.0, 1.0)  # all fail in both
        assert stats.n1_chi_square(3, 10, 3, 10)[1] == pytest.approx(1.0)  # equal proportions
        chi2, p = stats.n1_chi_square(0, 0, 5, 10)  # empty group
        assert math.isnan(chi2) and math.isnan(p)
    with pytest.raises(ValueError):
        stats.n1_chi_square(11, 10, 5, 10)


def test_episode_and_seed_stats():
    e = stats.episode_stats([1.0, 2.0, np.nan, 3.0])
    assert e == {"mean": 2.0, "std": pytest.approx(1.0), "n": 3, "n_nan": 1}
    assert math.isnan(stats.episode_stats([np.nan])["mean"])
    assert math.isnan(stats.episode_stats([5.0])["std"])
    s = stats.seed_stats([[0.0, 1.0], [1.0, 1.0, 1.0, 1.0], [np.nan, np.nan]])
    # seed means 0.5 and 1.0 (all-NaN seed left out): mean 0.75, std across seeds = |1-0.5|/sqrt(2)
    assert s["mean"] == pytest.approx(0.75)
    assert s["std_seeds"] == pytest.approx(0.5 / math.sqrt(2))
    assert s["pooled_mean"] == pytest.approx(5 / 6)
    assert s["std_episodes"] == pytest.approx(np.std([0, 1, 1, 1, 1, 1], ddof=1))
    assert (s["n_seeds"], s["n_seeds_total"], s["n_episodes"], s["n_nan"]) == (2, 3, 6, 2)
    assert math.isnan(stats.seed_stats([[1.0, 2.0]])["std_seeds"])
    assert stats.success_counts([[1, 0, 1], [1, np.nan]]) == (3, 4)


def test_first_crossing_and_not_reached():
    history = [
        {"env_steps": 100, "wall_s": 1.0, "eval/success": 0.2},
        {"env_steps": 200, "wall_s": 2.0},  # no evaluation on this row
        {"env_steps": 300, "wall_s": 3.5, "eval/success": 0.55},
        {"env_steps": 400, "wall_s": 5.0, "eval/success": 0.95},
    ]
    assert stats.first_crossing(history, 0.5) == {"env_steps": 300.0, "wall_s": 3.5}
    assert stats.first_crossing(history, 0.9) == {"env_steps": 400.0, "wall_s": 5.0}
    assert stats.first_crossing(history, 0.99) == {"env_steps": None, "wall_s": None}
    never = [{"env_steps": 100, "wall_s": 1.0, "eval/success": 0.1}]
    slower = [{"env_steps": 500, "wall_s": 9.0, "eval/success": 0.6}]
    m = stats.mean_first_crossing([history, never, slower], 0.5)
    assert m["env_steps"]["mean"] == pytest.approx(400.0)
    assert m["env_steps"]["n_reached"] == 2 and m["env_steps"]["n_seeds"] == 3
    assert m["wall_s"]["per_seed"] == [3.5, None, 9.0]
    none = stats.mean_first_crossing([never], 0.5)
    assert none["env_steps"]["mean"] is None and none["env_steps"]["n_reached"] == 0


def test_matched_budget_compares_at_the_shortest_run():
    def history(steps, success):
        return [
            {"env_steps": x, "wall_s": x / 100, "eval/success": y} for x, y in zip(steps, success)
        ]

    by_variant = {
        # a long run (its value at 300 is 0.5, not its final 0.9) and a short one ending at 300
        "a": [
            {"history": history([100, 200, 300, 400], [0.1, 0.2, 0.5, 0.9])},
            {"history": history([100, 200, 300], [0.0, 0.3, 0.7])},
        ],
        "b": [{"history": history([100, 250, 350], [0.0, 0.4, 1.0])}],
    }
    mb = report._matched_budget(by_variant)
    assert mb["env_steps"] == 300.0
    assert mb["variants"]["a"]["mean"] == pytest.approx(60.0)  # seeds at 50 % and 70 %
    assert mb["variants"]["b"]["mean"] == pytest.approx(40.0)  # last value logged by 300 steps
    assert report._matched_budget({"a": [{"history": []}]}) == {}


def test_curve_mean_std_interpolates_within_each_seed():
    h1 = [{"env_steps": 0, "r": 0.0}, {"env_steps": 10, "r": 10.0}]
    h2 = [{"env_steps": 0, "r": 2.0}, {"env_steps": 5, "r": 2.0}]
    x, mean, std, n = stats.curve_mean_std([h1, h2], "env_steps", "r", n_points=11)
    assert x[0] == 0 and x[-1] == 10
    assert mean[0] == pytest.approx(1.0) and std[0] == pytest.approx(math.sqrt(2))
    assert n[-1] == 1 and mean[-1] == pytest.approx(10.0) and math.isnan(std[-1])


# --------------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------------


def test_best_cell_breaks_ties_by_error_then_seed_then_variant():
    def cell(variant, seed, success, error):
        return {
            "variant": variant,
            "seed": seed,
            "eval": {
                "0%": {"success": np.array(success, float), "task_error": np.array(error, float)}
            },
        }

    a = cell("pghrl", 0, [1, 0], [0.2, 0.2])
    b = cell("linear", 3, [1, 0], [0.1, np.nan])  # same success, lower error (NaN dropped)
    c = cell("task_only", 1, [0, 0], [0.0, 0.0])
    assert report.best_cell([a, b, c]) is b
    assert (
        report.best_cell([a, cell("linear", 0, [1, 0], [0.2, 0.2])])["variant"] == "linear"
    )  # all else equal
    assert (
        report.best_cell([cell("pghrl", 2, [1, 0], [0.3]), cell("pghrl", 1, [1, 0], [0.3])])["seed"]
        == 1
    )
    assert report.best_cell([{"variant": "pghrl", "seed": 0, "eval": {"5%": {}}}]) is None


def test_report_full_sweep(tmp_path):
    cells = synthetic_cells()
    for c in cells:  # fine-tuned cells say where they started (a note under their Training runs)
        if c["task"] != "lift":
            c["training"] = {
                "env_steps": 1000,
                "budget_env_steps": 2000,
                "capped": True,
                "training_calls": 1,
                "started_from_lift": {"env_steps": 5000, "capped": False, "from": "checkpoint"},
            }
        if c["task"] == "relocate" and c["variant"] == "task_only":  # linked in from another run
            c["linked_from"] = "../other/relocate/task_only"
    config = {
        "train": {"num_envs": 1024, "total_env_steps": 1_000_000},
        "eval": {"episodes": 60},
        "seeds": [0, 1, 2],
    }
    md_path, json_path = report.write_summary(
        tmp_path, cells, report.PAPER_NUMBERS, config=config, figures=["learning_curves_lift.png"]
    )
    md = _read(md_path)
    data = json.loads(_read(json_path))
    assert "NaN" not in _read(json_path)  # strict JSON: NaN written as null
    assert data["tasks_present"] == ["lift", "relocate", "align"]
    lift = data["tasks"]["lift"]
    assert lift["sizes"] == ["-15%", "-5%", "0%", "+5%", "+15%"]
    # pooled counts and the chi-square in the JSON agree with a direct computation
    pg = [c for c in cells if c["task"] == "lift" and c["variant"] == "pghrl"]
    ln = [c for c in cells if c["task"] == "lift" and c["variant"] == "linear"]
    sa = int(sum(c["eval"]["0%"]["success"].sum() for c in pg))
    sb = int(sum(c["eval"]["0%"]["success"].sum() for c in ln))
    assert lift["success"]["0%"]["pghrl"]["successes"] == sa
    chi2, p = stats.n1_chi_square(sa, 180, sb, 180)
    assert lift["chi_square"]["0%"]["linear"]["p"] == pytest.approx(p)
    assert lift["chi_square"]["0%"]["linear"]["chi2"] == pytest.approx(chi2)
    # ANOVA on pooled episodes, NaN Q_vew dropped
    q_a = np.concatenate([c["eval"]["0%"]["q_vew"] for c in pg])
    q_b = np.concatenate([c["eval"]["0%"]["q_vew"] for c in ln])
    expected = sps.f_oneway(q_a[np.isfinite(q_a)], q_b[np.isfinite(q_b)]).pvalue
    assert lift["anova"]["q_vew"]["linear"]["p_episodes"] == pytest.approx(expected, rel=1e-9)
    # the best run is the seed with the highest training-size success
    rates = {c["seed"]: c["eval"]["0%"]["success"].mean() for c in pg}
    assert lift["best_run"]["pghrl"]["seed"] == max(rates, key=lambda s: (rates[s], -s))
    # alignment has no Linear Summed cells: no column, no crash
    assert "linear" not in data["tasks"]["align"]["variants"]
    # headline: computed winner, in the markdown
    winner = data["tasks"]["lift"]["headline"]["winner"]
    assert winner == max(
        lift["success"]["0%"], key=lambda v: lift["success"]["0%"][v]["pooled_pct"]
    )
    outcome = md.split("## Outcome")[1].split("\n## ")[0]
    assert report.VARIANT_LABELS[winner] in outcome
    # what a reader came for first (the outcome, the tables, the figures), then how to read
    # them, then the configuration
    assert _heading_order(md) == [
        "Outcome",
        "Basic grasping (lift)",
        "Relocation",
        "Alignment",
        "Figures",
        "How to read this",
        "Run configuration",
    ]
    for table in (
        "Table II",
        "Table III",
        "Table IV",
        "Table V",
        "Table VI",
        "Learning efficiency",
        "How to read this",
        "Run configuration",
    ):
        assert table in md
    assert "`train.num_envs`" in md
    # every task's learning-efficiency section names its curves (a note of the previous task's
    # training runs once blanked it)
    assert md.count("Curves: deterministic evaluation during training.") == 3, md.count("Curves: ")
    assert "started from its lift policy at 5k env steps." in md
    assert "Episode counts differ" not in md  # every cell saw the same 60 episodes per size
    # the cell of another run: named in its Training runs table, and the verdict says so
    assert (
        "Task Only from `../other/relocate/task_only`"
        in data["tasks"]["relocate"]["headline"]["runs_note"]
    )
    assert "runs_note" not in data["tasks"]["lift"]["headline"]
    assert md.count("| trained in |") == 1 and "| `../other/relocate/task_only` |" in md
    # markdown tables are well formed: every row of a table has the header's column count
    _check_markdown_tables(md)


def _read(path):
    return Path(path).read_text(encoding="utf-8")


def _heading_order(md):
    """The ``## `` headings of a summary, in order; every one has a blank line before it."""
    lines = md.splitlines()
    assert all(lines[i - 1] == "" for i, line in enumerate(lines) if line.startswith("## "))
    return [line[3:] for line in lines if line.startswith("## ")]


def test_physics_sections_go_before_the_method_notes(tmp_path):
    cells = synthetic_cells(tasks=("lift",), variants=("pghrl",), seeds=(0, 1), n_episodes=10)
    report.write_summary(tmp_path, cells, figures=["outcomes_lift.png"])
    check = {
        "physics": {
            "mjx": {"0": {"success": [1.0, 0.0]}},
            "mujoco": {"0": {"success": [1.0, 1.0], "dropped": [0.0, 0.0]}},
        },
        "p_value": 1.0,
    }
    cell = tmp_path / "lift" / "pghrl"
    cell.mkdir(parents=True)
    (cell / "eval_mujoco.json").write_text(json.dumps(check))
    physics_report.append_to_summary(tmp_path, ["lift"], ["pghrl"])
    md = _read(tmp_path / "summary.md")
    assert _heading_order(md) == [
        "Outcome",
        "Basic grasping (lift)",
        "Figures",
        "Success in MuJoCo's C engine beside MJX (same episodes, training size)",
        "How to read this",
        "Run configuration",
    ]
    assert "| lift | pghrl | 2 | 50.0 | 100.0 | +50.0 | 0.0 | 1 |" in md
    _check_markdown_tables(md)


def _check_markdown_tables(md):
    lines = md.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            n_cols = lines[i].count(" | ") + 1
            assert lines[i + 1].count("---") == n_cols, lines[i]
            j = i + 2
            while j < len(lines) and lines[j].startswith("|"):
                assert lines[j].replace("\\|", "").count(" | ") + 1 == n_cols, (lines[i], lines[j])
                j += 1
            i = j
        else:
            i += 1


def test_report_warns_where_variants_saw_different_episodes(tmp_path):
    cells = synthetic_cells(
        tasks=("lift",), variants=("pghrl", "linear"), seeds=(0, 1), n_episodes=40
    )
    for c in cells:  # Linear evaluated under the old scheme: another number of episodes at +15 %
        if c["variant"] == "linear":
            c["eval"]["+15%"] = {k: v[:30] for k, v in c["eval"]["+15%"].items()}
    md = _read(report.write_summary(tmp_path, cells, report.PAPER_NUMBERS)[0])
    note = [line for line in md.splitlines() if line.startswith("Episode counts differ")]
    assert (
        len(note) == 1 and "+15%: PG-H-RL 80 / Linear Summed 60" in note[0] and "-5%" not in note[0]
    )


def test_float32_lists_read_back_exactly_in_fewer_bytes():
    rng = np.random.default_rng(0)
    bits = rng.integers(0, 2**32, size=(3, 4000), dtype=np.uint64).astype(np.uint32)
    values = bits.view(
        np.float32
    )  # random bit patterns: subnormals, huge values, inf, nan among them
    values[0, :500] = rng.uniform(0, 0.1, 500).astype(np.float32)  # eval.json's typical range
    text = json.dumps(common.float32_tolist(values))
    back = np.asarray(json.loads(text), dtype=np.float32)
    assert back.shape == values.shape
    finite = np.isfinite(values)
    np.testing.assert_array_equal(back.view(np.uint32)[finite], values.view(np.uint32)[finite])
    np.testing.assert_array_equal(np.isnan(back), np.isnan(values))
    np.testing.assert_array_equal(back[np.isinf(values)], values[np.isinf(values)])
    typical = values[0, :500]
    assert len(json.dumps(common.float32_tolist(typical))) < 0.7 * len(
        json.dumps(typical.astype(float).tolist())
    )
    assert json.dumps(common.float32_tolist(np.float32(0.065))) == "0.065"


def test_derived_outcomes_keep_invalid_episodes_invalid_and_need_their_records():
    success, lifted, dropped = (
        np.array([1, 1, 0, np.nan]),
        np.array([1, 0, 0, np.nan]),
        np.array([0, 1, 1, np.nan]),
    )
    both = results.derived_outcomes({"success": success, "lifted": lifted, "dropped": dropped})
    np.testing.assert_array_equal(both["success_lifted"], [1, 0, 0, np.nan])
    np.testing.assert_array_equal(both["success_dropped"], [0, 1, 0, np.nan])
    # eval.json before 2026-12-16 has no `lifted`: only the drop-based outcome can be derived
    assert set(results.derived_outcomes({"success": success, "dropped": dropped})) == {
        "success_dropped"
    }


def test_report_counts_invalid_episodes_and_carried_relocations(tmp_path):
    cells = synthetic_cells(
        tasks=("relocate",), variants=("pghrl", "linear"), seeds=(0, 1), n_episodes=20
    )
    rng = np.random.default_rng(3)
    for c in cells:
        m = c["eval"]["0%"]
        m["lifted"] = (rng.random(20) < 0.6).astype(float)
        m["dropped"] = (rng.random(20) < 0.3).astype(float)
        m.update(results.derived_outcomes(m))  # as results.load_cells derives them
        m["invalid"] = np.zeros(20)
        if c["variant"] == "linear" and c["seed"] == 1:
            m["invalid"][[2, 7]] = 1
            for key in (
                "success",
                "lifted",
                "dropped",
                "success_lifted",
                "success_dropped",
                "task_error",
            ):
                m[key][[2, 7]] = np.nan
    md_path, js_path = report.write_summary(tmp_path, cells, report.PAPER_NUMBERS)
    t = json.loads(_read(js_path))["tasks"]["relocate"]
    assert t["invalid_episodes"] == {"pghrl": 0, "linear": 2}
    old = json.loads(
        _read(
            report.write_summary(
                tmp_path / "old",
                synthetic_cells(tasks=("lift",), variants=("pghrl",)),
                report.PAPER_NUMBERS,
            )[1]
        )
    )
    assert old["tasks"]["lift"]["invalid_episodes"] == {
        "pghrl": None
    }  # eval.json without the count
    carried = [
        np.nanmean(100 * c["eval"]["0%"]["success_lifted"])
        for c in cells
        if c["variant"] == "pghrl"
    ]
    assert t["metrics"]["success_lifted"]["pghrl"]["mean"] == pytest.approx(np.mean(carried))
    assert t["success"]["0%"]["linear"]["episodes"] == 38  # the invalid episodes left out
    md = _read(md_path)
    dropped_on_target = [
        np.nanmean(100 * c["eval"]["0%"]["success"] * c["eval"]["0%"]["dropped"])
        for c in cells
        if c["variant"] == "linear"
    ]
    assert t["metrics"]["success_dropped"]["linear"]["mean"] == pytest.approx(
        np.mean(dropped_on_target)
    )
    assert "on target and lifted at the end [%]" in md
    assert "on target, but dropped back on the table [%]" in md
    assert "non-finite physics, left out of every rate and mean: Linear Summed 2." in md
    assert "episodes ended by non-finite physics are left out), so" in md  # why the counts differ


def test_report_smoke_run_with_missing_variants(tmp_path):
    # a smoke run: lift only, one variant, one seed, only the training size, history without eval rows
    rng = np.random.default_rng(3)
    cells = [
        {
            "task": "lift",
            "variant": "pghrl",
            "seed": 0,
            "eval": {"0%": synthetic_eval(rng, "pghrl", "lift", 8)},
            "history": [{"env_steps": 1000, "wall_s": 3.0, "train/episode_return": 1.0}],
        }
    ]
    md_path, json_path = report.write_summary(tmp_path, cells, report.PAPER_NUMBERS)
    data = json.loads(_read(json_path))
    md = _read(md_path)
    assert data["tasks_present"] == ["lift"]
    assert "only PG-H-RL was run" in md
    assert "not reached (0/1)" in md
    _check_markdown_tables(md)

    # two variants without pghrl, mapping form, and a q_vew that is all NaN in one variant
    cells_map = {}
    for variant in ("linear", "task_only"):
        for s in (0, 1):
            ev = synthetic_eval(rng, variant, "relocate", 20)
            if variant == "task_only":
                ev["q_vew"][:] = np.nan
            cells_map[("relocate", variant, s)] = {"eval": ev}  # no size level: read as "0%"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        md_path, json_path = report.write_summary(tmp_path / "b", cells_map, paper_numbers={})
    data = json.loads(_read(json_path))
    reloc = data["tasks"]["relocate"]
    assert reloc["reference"] == "linear" and reloc["baselines"] == ["task_only"]
    assert reloc["metrics"]["q_vew"]["task_only"]["n_episodes"] == 0
    assert (
        reloc["anova"]["q_vew"]["task_only"]["p_episodes"] is None
    )  # NaN in, null in the JSON, "–" in the table
    _check_markdown_tables(_read(md_path))


def test_headline_significance_is_computed():
    n = 200
    strong = [
        {
            "task": "lift",
            "variant": v,
            "seed": s,
            "eval": {"0%": {"success": (np.arange(n) < k + 10 * s).astype(float)}},
        }
        for v, k in (("pghrl", 150), ("linear", 40))
        for s in (0, 1, 2)
    ]
    h = report.build_summary(strong)["headline"][0]
    assert h["winner"] == "pghrl" and h["significant_vs_all"]
    assert "significantly better" in h["statement"] and "than every other variant" in h["statement"]
    assert h["paper_claim_reproduced"] is True and h["paper_claim_seed_level"] is True
    assert "and at the seed level" in h["statement"]
    # One seed of three carries the lead: pooled episodes pass, per-seed rates do not.
    carried = [
        {
            "task": "lift",
            "variant": v,
            "seed": s,
            "eval": {"0%": {"success": (np.arange(n) < k).astype(float)}},
        }
        for v, ks in (("pghrl", (200, 30, 40)), ("linear", (50, 40, 45)))
        for s, k in enumerate(ks)
    ]
    h = report.build_summary(carried)["headline"][0]
    assert h["paper_claim_reproduced"] is True and h["paper_claim_seed_level"] is False
    assert "**not at the seed level**" in h["statement"]
    # One seed each: no per-seed test, and the headline says so instead of "not at the seed level".
    single = [
        {
            "task": "lift",
            "variant": v,
            "seed": 0,
            "eval": {"0%": {"success": (np.arange(n) < k).astype(float)}},
        }
        for v, k in (("pghrl", 150), ("linear", 40))
    ]
    h = report.build_summary(single)["headline"][0]
    assert h["paper_claim_reproduced"] is True and h["paper_claim_seed_level"] is None
    assert (
        "per-seed test is not possible" in h["statement"]
        and "not at the seed level" not in h["statement"]
    )
    weak = [
        {
            "task": "lift",
            "variant": v,
            "seed": 0,
            "eval": {"0%": {"success": (np.arange(20) < k).astype(float)}},
        }
        for v, k in (("pghrl", 10), ("task_only", 11))
    ]
    h = report.build_summary(weak)["headline"][0]
    assert h["winner"] == "task_only" and not h["significant_vs_all"]
    assert "**not reproduced**" in h["statement"] and "**not significant**" in h["statement"]
    assert h["paper_claim_reproduced"] is False


# --------------------------------------------------------------------------------------------------
# plots
# --------------------------------------------------------------------------------------------------


def _assert_png(path):
    with open(path, "rb") as f:
        head = f.read(8)
    assert head == PNG_MAGIC
    assert os.path.getsize(path) > 5_000


def test_plots_write_pngs(tmp_path):
    rng = np.random.default_rng(4)
    cells = synthetic_cells(tasks=("lift", "align"), seeds=(0, 1), n_episodes=30)
    traces = {
        "lift": synthetic_trace(rng),
        "align": {"pghrl": synthetic_trace(rng), "task_only": synthetic_trace(rng)},
    }
    paths = plots.make_all_plots(tmp_path, cells, traces)
    assert len(paths) == 4 * 2 + 2 + 1  # curves, per-seed curves, outcomes, sizes per task; traces
    assert any(p.endswith("learning_curves_per_seed_lift.png") for p in paths)
    for p in paths:
        _assert_png(p)
    # single functions on edge-case data
    _assert_png(
        plots.plot_learning_curves(
            {"pghrl": [[{"env_steps": 1, "wall_s": 1.0, "train/episode_return": 0.0}]]},
            tmp_path / "one.png",
        )
    )
    _assert_png(
        plots.plot_seed_curves(
            {"pghrl": [[{"env_steps": 1, "train/episode_return": 0.0}], []]}, tmp_path / "seed.png"
        )
    )
    _assert_png(
        plots.plot_outcome_comparison(
            {"pghrl": {"q_vew": np.full(5, np.nan)}}, tmp_path / "nan.png", metrics=("q_vew",)
        )
    )
    _assert_png(plots.plot_reward_evolution({"reward": np.zeros(5)}, tmp_path / "bare.png"))


def test_headline_budget_note_names_capped_variants():
    from experiments.report import _budget_note

    full = {"env_steps": 6_000_640, "budget_env_steps": 6_000_000, "capped": False}
    short = {"env_steps": 3_145_728, "budget_env_steps": 6_000_000, "capped": True}
    assert _budget_note({"pghrl": full, "task_only": full}) is None
    note = _budget_note({"pghrl": full, "pghrl_squeeze": short, "linear": None})
    assert note.startswith("Unequal training") and "squeeze-gated at 3.15M of 6M" in note
    same = {"env_steps": 2_883_584, "budget_env_steps": 4_000_000, "capped": True}
    assert _budget_note({"pghrl": same, "linear": same}).startswith(
        "Every variant stopped at 2.88M of 4M"
    )


def test_headline_runs_note_names_cells_trained_in_other_runs():
    from experiments.report import _runs_note

    here = [{"linked_from": None}]
    assert _runs_note({"pghrl": here, "linear": here}) is None
    one_elsewhere = {
        "pghrl": here,
        "task_only": [{"linked_from": "../2026-12-lift-paper-h200/lift/task_only"}],
    }
    note = _runs_note(one_elsewhere)
    assert (
        "different runs" in note
        and "Task Only from `../2026-12-lift-paper-h200/lift/task_only`" in note
    )
    assert "lift/task_only`; PG-H-RL here)" in note  # the cells of this folder are named too
    # All linked from one other folder's run: one run, no note.
    assert (
        _runs_note(
            {
                "pghrl": [{"linked_from": "../a/lift/pghrl"}],
                "linear": [{"linked_from": "../a/lift/linear"}],
            }
        )
        is None
    )


def test_mcnemar_exact_matches_the_binomial_tail():
    from math import comb

    from experiments.stats import mcnemar_exact

    # 27 drops against 0 recoveries: p = 2 * 0.5**27 (the two-sided exact test).
    assert mcnemar_exact(27, 0) == pytest.approx(2 * 0.5**27)
    for a, b in ((3, 7), (10, 10), (0, 0), (1, 12)):
        n, k = a + b, min(a, b)
        ref = min(1.0, 2 * sum(comb(n, i) for i in range(k + 1)) / 2**n) if n else 1.0
        assert mcnemar_exact(a, b) == pytest.approx(ref), (a, b)
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)
