"""The physics checks after training (`experiments.checks.physics_checks`): one MJX program over
the robustness curve's conditions, MuJoCo's C engine on the first of those episodes with every
member in one batch, the cells' files, the summary's robustness table and figure, and compare's
rows. Two untrained members (two variants), a 4-step lift."""

from __future__ import annotations

import json
import types
from unittest import mock

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import checks, compare, physics_report
from experiments.cells import CellPlan
from experiments.checks import physics_checks
from experiments.config import SweepConfig
from pghrl_jax import td3
from pghrl_jax.envs.registry import make_env
from pghrl_jax.rewards import variant_params
from pghrl_jax.rewards.variants import stack_params
from pghrl_jax.td3 import evaluate_engine
from pghrl_jax.td3.config import program_config
from pghrl_jax.td3.evaluate import _compiled_evaluate
from pghrl_jax.td3.networks import make_networks
from pghrl_jax.td3.normalizer import normalizer_init

VARIANTS = ("pghrl", "task_only")
HELDOUT = ("friction=0.5", "mass=2")
LABELS = ["nominal", *HELDOUT]


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    config = SweepConfig(
        tasks=("lift",),
        variants=VARIANTS,
        seeds=1,
        episode_length=4,
        final_eval_episodes=2,
        mujoco_eval_episodes=1,
        heldout_physics=HELDOUT,
        final_eval_physics=("mjx", "mujoco"),
        progress=False,
    )
    env = make_env("lift", episode_length=4)
    networks = make_networks(config.td3(), env.observation_size, env.action_size)
    actors = jax.vmap(lambda k: networks.init(k)[0])(jax.random.split(jax.random.PRNGKey(3), 2))
    norm = jax.tree_util.tree_map(
        lambda x: jnp.stack([x, x]), normalizer_init(env.observation_size)
    )
    result = types.SimpleNamespace(
        policy_params=actors,
        normalizer=norm,
        env_params=stack_params([variant_params(v) for v in VARIANTS]),
        seeds=(0, 0),
        group_slices=((0, 1), (1, 2)),
        history=[],
    )
    out = tmp_path_factory.mktemp("physics")
    plans = [CellPlan("lift", v) for v in VARIANTS]
    for v in VARIANTS:  # the sweep made the cells' folders
        (out / "lift" / v).mkdir(parents=True)
    # The physics program compiled ahead, as while training on a GPU; physics_checks runs it.
    # The final evaluation's program (return_trajectory) is asked for but not compiled: nothing
    # here runs it, and it compiled beside the physics program (setup 155 -> 90 s on 2 cores;
    # test_td3 covers compiling an evaluation ahead).
    asked = []
    prepare = td3.prepare_evaluate

    def physics_only(*args, **kwargs):
        asked.append(kwargs.get("return_trajectory", False))
        if not kwargs.get("return_trajectory", False):
            prepare(*args, **kwargs)

    with (
        mock.patch.object(checks, "_overlaps_training", lambda: True),
        mock.patch.object(td3, "prepare_evaluate", physics_only),
    ):
        checks.prepare_evaluations(config, "lift", result.env_params)
    assert asked == [True, False]  # the final evaluation's, then the physics conditions'
    env = make_env("lift", episode_length=4, **config.physics_env_fields("lift"))
    program = _compiled_evaluate(env, program_config(config.td3()), 2 * len(LABELS), False)
    assert len(program._ahead) == 1
    # The C engine's first step ran ahead too (its programs compiled); the check finds them and
    # compiles none again (jit caches are shared with other tests' programs: compare counts).
    engine = env.batched_stepper("mujoco")
    (warm_up,) = [f for (s, _, _), f in evaluate_engine._PREPARED.items() if s is engine]
    warm_up.result()
    fns = evaluate_engine._programs(env, program_config(config.td3()), len(LABELS))
    programs = (engine._control, engine._finish, fns.reset, fns.start, fns.act, fns.advance)
    compiled = [p._cache_size() for p in (*programs, fns.results)]
    assert engine._finish._cache_size() == engine._control._cache_size() == 1
    physics_checks(config, "lift", plans, out, result)
    assert not any(s is engine for s, _, _ in evaluate_engine._PREPARED)  # taken
    assert [p._cache_size() for p in (*programs, fns.results)] == compiled  # no recompile
    return config, out


def _read(out, variant, name):
    return json.loads((out / "lift" / variant / name).read_text())


def test_the_curve_runs_every_condition_for_every_cell(checked):
    _, out = checked
    for variant in VARIANTS:
        curve = _read(out, variant, "eval_heldout.json")
        assert list(curve) == LABELS
        for per_seed in curve.values():
            assert list(per_seed) == ["0"] and len(per_seed["0"]["success"]) == 2
    # The two members ran their own variants: their returns differ on the same episodes.
    returns = [
        _read(out, v, "eval_heldout.json")["nominal"]["0"]["episode_return"] for v in VARIANTS
    ]
    assert not np.allclose(returns[0], returns[1])


def test_conditions_episodes_take_their_physics_in_turn(checked):
    config, _ = checked
    env = make_env("lift", episode_length=4, **config.physics_env_fields("lift"))
    keys = jax.random.split(jax.random.PRNGKey(0), 6)
    # Only the episode's info leaves the program: XLA drops the reset's physics (a quick compile).
    info = jax.jit(jax.vmap(lambda k, e: env.reset_episode(k, e).info))(keys, jnp.arange(6))
    np.testing.assert_allclose(np.asarray(info["physics"]["friction"]), [1, 0.5, 1] * 2)
    np.testing.assert_allclose(np.asarray(info["physics"]["mass"]), [1, 1, 2] * 2)
    np.testing.assert_allclose(np.asarray(info["cube_half"]), 0.065 / 2, rtol=1e-6)


def test_the_c_engine_pairs_with_the_first_mjx_episodes(checked):
    """eval_mujoco.json: nominal at the top, each held-out condition under "heldout"; its MJX side
    is the curve's first episode of the condition, and the C engine ran those episodes (4 steps of
    an untrained policy: the returns of the two engines agree closely)."""
    _, out = checked
    for variant in VARIANTS:
        check = _read(out, variant, "eval_mujoco.json")
        curve = _read(out, variant, "eval_heldout.json")
        assert check["episodes"] == 1 and sorted(check["heldout"]) == sorted(HELDOUT)
        records = {"nominal": check, **check["heldout"]}
        for label, record in records.items():
            mjx = record["physics"]["mjx"]["0"]["episode_return"]
            assert mjx == curve[label]["0"]["episode_return"][:1]
            mujoco = record["physics"]["mujoco"]["0"]["episode_return"]
            np.testing.assert_allclose(mujoco, mjx, rtol=0.02, err_msg=label)


def test_the_summary_shows_the_robustness_table_and_figure(checked):
    _, out = checked
    (out / "summary.md").write_text("# Results\n")
    written = physics_report.append_to_summary(out, ["lift"], list(VARIANTS))
    md = (out / "summary.md").read_text()
    assert "## Robustness" in md and "![robustness curve" in md
    assert (out / "robustness_lift.png").stat().st_size > 1000
    rows = written["robustness"]
    assert [(r["variant"], r["physics"]) for r in rows] == [
        (v, l) for v in VARIANTS for l in LABELS
    ]
    assert all(r["mujoco_episodes"] == 1 and r["episodes"] == 2 for r in rows)
    assert {r["kind"] for r in rows} == {"nominal", "friction", "mass"}
    summary = json.loads((out / "physics_summary.json").read_text())
    assert len(summary["robustness"]) == len(rows)


def test_compare_reads_both_engines_curves(checked):
    _, out = checked
    cell = out / "lift" / "pghrl"
    curve = _read(out, "pghrl", "eval_heldout.json")
    (cell / "eval.json").write_text(json.dumps({"0": {"0%": curve["nominal"]["0"]}}))
    success = compare.load_cell(cell)["success"]
    for label in LABELS:
        assert f"MJX {label}" in success
    for label in HELDOUT:
        assert f"C engine {label}" in success
