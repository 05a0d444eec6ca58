"""The sweep's Brax learners (experiments.brax_learner, ``--learner brax_ppo`` / ``brax_sac``): a
converted Brax policy is this project's actor (the same deterministic actions as Brax's own
inference function), and a Brax cell's files serve ``report``, ``play`` and ``compare`` as a TD3
cell's do. The command-line checks run without Brax (CI); the rest skip where Brax is not
installed (``pip install -e ".[brax]"``)."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import sweep

HAVE_BRAX = importlib.util.find_spec("brax") is not None
needs_brax = pytest.mark.skipif(not HAVE_BRAX, reason='needs Brax: pip install -e ".[brax]"')
ROOT = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------- the command line (no Brax)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_an_unknown_learner_is_refused_in_one_line(capsys, tmp_path):
    assert sweep.main(["--learner", "nonsense", "--out", str(tmp_path / "r")]) == 2
    line = _one_error_line(capsys)
    assert "--learner" in line and "nonsense" in line and "brax_ppo" in line, line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--brax", "batch_size=4"], "--brax sets Brax's learners"),
        (["--learner", "brax_ppo", "--brax", "no_such=1"], "unknown field of BraxSettings"),
        (["--learner", "brax_ppo", "--brax", "num_envs=4"], "set by --num-envs"),
        (["--learner", "brax_ppo", "--brax", "batch_size=0"], "--brax batch_size must be"),
        (["--learner", "brax_ppo", "--tasks", "lift,relocate"], "trains lift only"),
        (["--learner", "brax_ppo"], "less than one Brax PPO training step"),
    ],
)
def test_brax_options_are_checked_before_any_work(argv, needle, capsys, tmp_path):
    assert sweep.main([*argv, "--out", str(tmp_path / "r")]) == 2
    line = _one_error_line(capsys)  # with or without Brax: the options are checked first
    assert needle in line, line


@pytest.mark.skipif(HAVE_BRAX, reason="Brax is installed here")
def test_a_brax_learner_without_brax_says_how_to_install_it(capsys, tmp_path):
    argv = ["--learner", "brax_ppo", "--env-steps", "200000", "--out", str(tmp_path / "r")]
    assert sweep.main(argv) == 2
    assert 'pip install -e ".[brax]"' in _one_error_line(capsys)


def _config(**over):
    from experiments.config import SweepConfig

    brax = (("batch_size", 2), ("num_minibatches", 1), ("unroll_length", 3))
    values = dict(learner="brax_ppo", num_envs=2, env_steps=12, brax_overrides=brax)
    return SweepConfig(**{**values, **over})


def test_a_brax_epoch_end_writes_a_row_and_stops_at_the_cap():
    """Brax's progress_fn at an epoch end: one row in the keys the report reads (the evaluator's
    episodes as train/, or eval/ with --eval-every-env-steps), and _CapReached once this call's
    share of the cap is spent (never before the first epoch, nor after the last)."""
    from experiments import brax_learner

    config = _config(log_every_env_steps=6)
    plan = brax_learner.brax_plan(config, "lift")
    assert (plan["num_evals"], plan["epochs"], plan["env_steps"]) == (3, 2, 12)
    metrics = {
        "training/sps": 50.0,
        "training/policy_loss": 0.5,
        "eval/episode_reward": -1.0,
        "eval/avg_episode_length": 3.0,
        "eval/episode_end_success": 0.25,
        "eval/episode_end_success_std": 0.4,
        "eval/episode_success": 0.75,  # a sum over steps: not this project's metric
    }
    rows = []
    member = {"seed": 3, "seed_index": 0, "group": 0}
    run = brax_learner._Run(config, plan, member, rows.append, None, cap=0.0)
    run.progress_fn(0, metrics)  # the evaluation before the first epoch
    with pytest.raises(brax_learner._CapReached):
        run.progress_fn(6, metrics)
    run.progress_fn(12, metrics)  # the last epoch: nothing left to stop
    assert [r["env_steps"] for r in rows] == [0, 6, 12]
    row = rows[1]
    assert row["seed"] == 3 and row["gradient_steps"] == 8 and row["sps_all_seeds"] == 50.0
    assert row["train/success"] == 0.25 and row["train/episode_return"] == -1.0
    assert row["policy_loss"] == 0.5 and "train/success_std" not in row
    evaluating = brax_learner._Run(
        _config(eval_every_env_steps=6), plan, member, rows.append, None, cap=None
    )
    evaluating.progress_fn(6, metrics)
    assert rows[-1]["eval/success"] == 0.25 and "train/success" not in rows[-1]


def test_a_brax_call_says_where_it_is(capsys, monkeypatch):
    """Progress lines: before the first epoch (which compiles), then at most one per
    LOG_SECONDS, and at the last epoch."""
    from experiments import brax_learner

    config = _config(log_every_env_steps=6)
    plan = brax_learner.brax_plan(config, "lift")
    metrics = {"eval/avg_episode_length": 3.0, "eval/episode_end_success": 0.5}
    run = brax_learner._Run(config, plan, {"seed": 0}, lambda r: None, None, None, "[lift/x] ppo")
    run.progress_fn(0, metrics)
    run.progress_fn(6, metrics)  # within LOG_SECONDS of the line before: quiet
    monkeypatch.setattr(brax_learner, "LOG_SECONDS", 0.0)
    run.progress_fn(12, metrics)
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2, lines
    assert lines[0].startswith("[lift/x] ppo: 0 of 12 env steps") and "compiles now" in lines[0]
    assert lines[1].startswith("[lift/x] ppo: 12 of 12 env steps") and "success 0.50" in lines[1]


# ----------------------------------------------------------------- the conversion


def _random_policy(learner: str, td3, obs_size: int, action_size: int, seed: int):
    """Brax networks of ``network_factory`` with random params (the last layer's mean half made
    large enough to reach tanh's flat part) and running statistics of a random batch."""
    from brax.training.acme import running_statistics

    from experiments.brax_learner import network_factory
    from experiments.config import BraxSettings

    nets = network_factory(learner, td3, BraxSettings())(
        obs_size, action_size, preprocess_observations_fn=None
    )
    k_params, k_obs, k_scale = jax.random.split(jax.random.PRNGKey(seed), 3)
    params = nets.policy_network.init(k_params)
    params = jax.tree_util.tree_map(
        lambda x: x * (1.0 + jax.random.uniform(k_scale, x.shape)), params
    )
    # A constant feature (std 0: the 1e-8 floor) and features far from the batch (beyond clip).
    scale = jnp.concatenate([jnp.zeros(1), jnp.logspace(-3, 2, obs_size - 1)])
    batch = 5.0 + scale * jax.random.normal(k_obs, (257, obs_size))
    stats = running_statistics.init_state(jax.ShapeDtypeStruct((obs_size,), jnp.float32))
    stats = running_statistics.update(stats, batch)
    return nets, params, stats


@needs_brax
@pytest.mark.parametrize(
    ("learner", "layer_norm"),
    [("brax_ppo", False), ("brax_ppo", True), ("brax_sac", True)],
)
def test_the_converted_actor_acts_as_brax_policy(learner, layer_norm):
    """Brax's deterministic inference function and td3.evaluate's policy on the converted params
    give the same actions on random observations (inside and far beyond the clip), to float32
    rounding; the converted params load under this project's actor."""
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.sac import networks as sac_networks

    from experiments.brax_learner import convert_policy
    from pghrl_jax.td3.config import td3_preset
    from pghrl_jax.td3.evaluate import make_policy
    from pghrl_jax.td3.networks import make_networks

    td3 = td3_preset(
        "smoke",
        actor_hidden_sizes=(24, 16, 8),
        layer_norm=layer_norm,
        normalize_observations=True,
        normalizer_clip=5.0,
    )
    obs_size, action_size = 11, 9
    nets, params, stats = _random_policy(learner, td3, obs_size, action_size, seed=3)
    inference = (
        ppo_networks.make_inference_fn(nets)
        if learner == "brax_ppo"
        else sac_networks.make_inference_fn(nets)
    )
    brax_params = (stats, params, None) if learner == "brax_ppo" else (stats, params)
    brax_act = jax.jit(lambda o: inference(brax_params, deterministic=True)(o, None)[0])
    actor, normalizer = convert_policy(params, stats, action_size)
    ours = make_networks(td3, obs_size, action_size)
    expected = jax.eval_shape(lambda k: ours.init(k)[0], jax.random.PRNGKey(0))
    assert jax.tree_util.tree_structure(actor) == jax.tree_util.tree_structure(expected)
    assert [x.shape for x in jax.tree_util.tree_leaves(actor)] == [
        x.shape for x in jax.tree_util.tree_leaves(expected)
    ]
    our_act = jax.jit(lambda o: make_policy(ours, td3)(actor, normalizer, o))
    obs = 5.0 + 30.0 * jax.random.normal(jax.random.PRNGKey(4), (512, obs_size))
    a, b = np.asarray(brax_act(obs)), np.asarray(our_act(obs))
    assert a.shape == (512, action_size) and np.abs(a).max() <= 1.0
    assert 0.05 < np.abs(a).mean() < 0.99  # neither all-zero nor all-saturated
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)
    assert float(normalizer.count) == 257.0


@needs_brax
def test_without_layer_norm_the_policy_is_brax_mlp():
    """PolicyMLP without LayerNorm computes what Brax's own policy MLP computes on its params."""
    from brax.training import networks as brax_networks

    from experiments.brax_learner import PolicyMLP

    ours = PolicyMLP((16, 8), 6)
    theirs = brax_networks.MLP(layer_sizes=[16, 8, 6], activation=jax.nn.relu)
    x = jax.random.normal(jax.random.PRNGKey(0), (32, 5))
    params = ours.init(jax.random.PRNGKey(1), x)
    assert jax.tree_util.tree_structure(params) == jax.tree_util.tree_structure(
        theirs.init(jax.random.PRNGKey(1), x)
    )
    np.testing.assert_allclose(ours.apply(params, x), theirs.apply(params, x), rtol=1e-6)


@needs_brax
def test_the_epochs_cover_the_budget_by_less_than_one_epoch():
    from experiments.brax_learner import epochs

    for total in range(1, 60):
        for wanted in range(1, 30):
            count, per = epochs(total, wanted)
            assert count <= wanted and total <= count * per < total + per
            assert math_ceil(total / count) == per  # what Brax computes from num_evals


def math_ceil(x: float) -> int:
    return int(np.ceil(x))


# ----------------------------------------------------------------- a Brax cell end to end


TINY = [
    "--tasks",
    "lift",
    "--variants",
    "task_only",
    "--seeds",
    "2",
    "--num-envs",
    "2",
    "--episode-length",
    "3",
    "--env-steps",
    "12",
    "--log-every-env-steps",
    "6",
    "--eval-sizes",
    "0",
    "--final-eval-episodes",
    "2",
    "--learner",
    "brax_ppo",
    "--brax",
    "batch_size=2",
    "--brax",
    "num_minibatches=1",
    "--brax",
    "unroll_length=3",
    "--brax",
    "num_updates_per_batch=1",
    "--brax",
    "num_evals=1",  # one epoch: Brax's evaluator traces once (its first call's sharding differs)
    "--no-render",
    "--no-progress",
]


@pytest.fixture(scope="module")
def brax_cell(tmp_path_factory):
    pytest.importorskip("brax")
    out = tmp_path_factory.mktemp("brax") / "res"
    assert sweep.main([*TINY, "--out", str(out)]) == 0
    return out / "lift" / "task_only"


@needs_brax
def test_a_brax_cell_writes_a_td3_cells_files(brax_cell):
    for name in ("policy.msgpack", "eval.json", "trace.json", "metrics.jsonl", "done.json"):
        assert (brax_cell / name).is_file(), name
    assert (brax_cell.parent.parent / "summary.md").is_file()
    done = json.loads((brax_cell / "done.json").read_text())
    assert done["learner"] == "brax_ppo" and done["seeds"] == [0, 1]
    assert done["env_steps"] == 12 and not done["capped"]
    assert done["env_steps_per_seed"] == [12, 12]
    assert done["brax"]["batch_size"] == 2 and done["brax"]["discounting"] == 0.97
    assert done["brax_normalizer"]["clip"] == 10.0
    config = json.loads((brax_cell.parent.parent / "config.json").read_text())
    assert config["sweep"]["learner"] == "brax_ppo"
    assert config["brax"]["unroll_length"] == 3 and config["brax"]["entropy_cost"] == 0.02
    rows = [json.loads(line) for line in (brax_cell / "metrics.jsonl").read_text().splitlines()]
    assert [(r["seed"], r["seed_index"], r["env_steps"]) for r in rows] == [(0, 0, 12), (1, 1, 12)]
    for r in rows:
        assert {"wall_seconds", "sps_all_seeds", "gradient_steps", "policy_loss"} <= set(r)
        assert {"train/success", "train/episode_return", "train/lifted"} <= set(r)
        assert r["train/episode_length"] == 3.0 and r["gradient_steps"] == 2
    evals = json.loads((brax_cell / "eval.json").read_text())
    assert set(evals) == {"0", "1"} and len(evals["0"]["0%"]["success"]) == 2
    summary = (brax_cell.parent.parent / "summary.md").read_text()
    assert "task_only" in summary.lower() or "Task Only" in summary


@needs_brax
def test_play_and_compare_take_a_brax_cell(brax_cell, tmp_path, capsys):
    from experiments import compare, play

    assert play.main([str(brax_cell), "--episodes", "2", "--sizes", "0"]) == 0
    assert "65.00" in capsys.readouterr().out
    committed = sorted(ROOT.glob("results/*/lift/pghrl_squeeze/eval.json"))[0].parent
    report = tmp_path / "cmp.json"
    assert compare.main([str(brax_cell), str(committed), "--json", str(report)]) == 0
    (row,) = json.loads(report.read_text())["comparisons"][0]["rows"]
    assert row["size"] == "0%"


@needs_brax
def test_the_saved_config_summarises_again(brax_cell):
    out = brax_cell.parent.parent
    assert sweep.main(["--report-only", "--out", str(out), "--no-render"]) == 0
    saved = sweep.saved_config(out, render=False)
    assert saved.learner == "brax_ppo" and dict(saved.brax_overrides)["batch_size"] == 2
    assert dataclasses.replace(saved, report_only=False).brax().unroll_length == 3
