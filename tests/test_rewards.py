"""Reward terms, gates and variants on hand-built RewardInputs."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pghrl_jax.grasp_quality import grasp_quality
from pghrl_jax.rewards import (
    GATE_NAMES,
    TERM_NAMES,
    VARIANTS,
    RewardConfig,
    RewardVariant,
    compute_reward,
    get_variant,
    make_reward_fn,
    stack_params,
    variant_params,
)
from pghrl_jax.types import ContactSummary, RewardInputs

SLOTS = 6
HALF = 0.0325
CENTER = np.array([0.4, 0.0, HALF + 0.001])
CONFIG = RewardConfig()
X, Y, Z = np.eye(3)

# contact layouts on the cube (offsets from the centre, frame rows normal/tangent/tangent)
LAYOUTS = {
    "none": [],
    "one": [((-HALF, 0.0, 0.0), (X, Y, Z))],
    "two": [((-HALF, 0.0, 0.0), (X, Y, Z)), ((HALF, 0.0, 0.0), (-X, Z, Y))],
    "three": [  # 2-against-1: Q ~ 10 (grasp_quality.md)
        ((-HALF, 0.015, 0.0), (X, Y, Z)),
        ((-HALF, -0.015, 0.0), (X, Y, Z)),
        ((HALF, 0.0, 0.0), (-X, Z, Y)),
    ],
    "collinear": [  # three distinct contacts on one line: rank 5, Q = 0
        ((-HALF, 0.01, 0.01), (X, Y, Z)),
        ((HALF, -0.01, -0.01), (-X, Z, Y)),
        ((0.5 * HALF, -0.005, -0.005), (-X, Y, Z)),
    ],
}


def make_inputs(
    dist=0.02,
    layout="three",
    finger_angles=(0.2, 0.2, 0.2),
    finger_finger=False,
    lifted=False,
    task_error=0.05,
    task_error_scale=0.05,
    finger_action=(0.0, 0.0, 0.0),
    prev_potential=0.0,
    normal_forces=None,
    hand_table=False,
) -> RewardInputs:
    """One env step's inputs; stale inactive slots hold NaN, as an env might leave them."""
    pos = np.full((SLOTS, 3), np.nan, np.float32)
    frame = np.full((SLOTS, 3, 3), np.nan, np.float32)
    active = np.zeros(SLOTS, bool)
    for i, (offset, rows) in enumerate(LAYOUTS[layout]):
        pos[i] = CENTER + np.asarray(offset)
        frame[i] = np.stack(rows)
        active[i] = True
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    quality = grasp_quality(
        jnp.asarray(pos), jnp.asarray(frame), jnp.asarray(active), f32(CENTER), f32(HALF)
    )
    return RewardInputs(
        dist_obj_hand=f32(dist),
        finger_angles=f32(finger_angles),
        finger_open=f32(0.2),
        finger_closed=f32(1.2),
        finger_action=f32(finger_action),
        contacts=ContactSummary(
            pos=jnp.asarray(pos),
            frame=jnp.asarray(frame),
            force=jnp.asarray(_forces(normal_forces)),
            active=jnp.asarray(active),
            finger_finger=jnp.asarray(finger_finger),
            object_table=jnp.asarray(not lifted),
            hand_table=jnp.asarray(hand_table),
        ),
        object_center=f32(CENTER),
        object_half_side=f32(HALF),
        task_error=f32(task_error),
        task_error_scale=f32(task_error_scale),
        lifted=jnp.asarray(lifted),
        quality=quality,
        prev_potential=f32(prev_potential),
    )


def _forces(normal_forces):
    """Contact-frame forces: the given normal force per listed contact, no friction."""
    force = np.zeros((SLOTS, 3), np.float32)
    for i, fn in enumerate(normal_forces or ()):
        force[i, 0] = fn
    return force


@pytest.fixture(scope="module")
def reward_fns():
    return {name: jax.jit(make_reward_fn(name, CONFIG)) for name in VARIANTS}


def evaluate(reward_fns, variant, **kwargs):
    reward, metrics = reward_fns[variant](make_inputs(**kwargs))
    return float(reward), {k: float(v) for k, v in metrics.items()}


_quality = jax.jit(grasp_quality)


def q_of(layout):
    inputs = make_inputs(layout=layout)
    c = inputs.contacts
    return float(_quality(c.pos, c.frame, c.active, inputs.object_center, HALF).q_vew)


# ----------------------------------------------------------------------------- terms


def test_term_values(reward_fns):
    _, m = evaluate(reward_fns, "linear", dist=0.25)
    assert m["reward/p_target"] == pytest.approx(-0.5)
    _, m = evaluate(reward_fns, "linear", dist=3.0)
    assert m["reward/p_target"] == pytest.approx(-1.0)
    for dist, expect in [
        (0.1, 0.0),
        (0.05, 0.0),
        (0.04, 1 - math.exp(2 - 2.5)),
        (0.02, 1 - math.exp(2 - 5)),
        (0.0, 1.0),
    ]:
        _, m = evaluate(reward_fns, "linear", dist=dist)
        assert m["reward/r_dist"] == pytest.approx(expect, abs=1e-6), dist
    # r_dist is monotone and continuous at the lambda boundary
    values = [
        evaluate(reward_fns, "linear", dist=d)[1]["reward/r_dist"]
        for d in np.linspace(0.0, 0.06, 13)
    ]
    assert np.all(np.diff(values) <= 1e-7) and values[-2] == pytest.approx(0.0, abs=1e-6)

    q3 = q_of("three")
    assert 5.0 < q3 < 20.0
    expect_vew = {"none": 0.0, "one": 0.0, "two": 0.0, "collinear": 0.0, "three": q3 / (q3 + 10.0)}
    expect_graspable = {"none": 0.0, "one": 0.0, "two": 0.1, "collinear": 0.1, "three": 0.1}
    for layout in LAYOUTS:
        _, m = evaluate(reward_fns, "linear", layout=layout)
        assert m["reward/r_vew"] == pytest.approx(expect_vew[layout], rel=1e-5), layout
        assert m["reward/r_graspable"] == pytest.approx(expect_graspable[layout]), layout
        assert make_inputs(layout=layout).quality.n_contacts == len(LAYOUTS[layout])


def test_task_term(reward_fns):
    _, m = evaluate(reward_fns, "linear", lifted=True, task_error=0.0125, task_error_scale=0.05)
    assert m["reward/r_task"] == pytest.approx(0.75)
    _, m = evaluate(reward_fns, "linear", lifted=False, task_error=0.0125)
    assert m["reward/r_task"] == 0.0  # paid only while lifted (RewardConfig.task_needs_lift)
    _, m = evaluate(reward_fns, "linear", lifted=True, task_error=0.2, task_error_scale=0.05)
    assert m["reward/r_task"] == 0.0
    _, m = evaluate(reward_fns, "linear", lifted=True, task_error=0.0, task_error_scale=0.0)
    assert m["reward/r_task"] == pytest.approx(1.0)  # zero scale: no division by zero
    free = jax.jit(make_reward_fn("linear", RewardConfig(task_needs_lift=False)))
    _, m = free(make_inputs(lifted=False, task_error=0.0125))
    assert float(m["reward/r_task"]) == pytest.approx(0.75)


def test_pre_shaping_penalties(reward_fns):
    closed, half, opened = (1.2, 1.2, 1.2), (0.7, 0.7, 0.7), (0.2, 0.0, 0.2)
    for angles, expect in [(closed, -1.0), (half, -0.5), (opened, 0.0)]:
        _, m = evaluate(reward_fns, "linear", dist=0.3, finger_angles=angles)
        assert m["reward/p_finger_close"] == pytest.approx(expect), angles
    # mean over fingers: one closed finger of three
    _, m = evaluate(reward_fns, "linear", dist=0.3, finger_angles=(1.2, 0.2, 0.2))
    assert m["reward/p_finger_close"] == pytest.approx(-1 / 3)
    # closing is allowed from the pre-grasp distance on, in every variant
    for variant in ("pghrl", "linear", "pghrl_soft"):
        _, m = evaluate(reward_fns, variant, dist=0.03, finger_angles=closed)
        assert m["reward/p_finger_close"] == 0.0 and m["reward_w/p_finger_close"] == 0.0
        _, m = evaluate(reward_fns, variant, dist=0.3, finger_angles=closed)
        assert m["reward_w/p_finger_close"] == pytest.approx(-0.5)  # scale 0.5
    _, m = evaluate(reward_fns, "pghrl", finger_finger=True)
    assert m["reward/p_finger_contact"] == -1.0 and m["reward_w/p_finger_contact"] == -0.5
    _, m = evaluate(reward_fns, "pghrl", finger_finger=False)
    assert m["reward/p_finger_contact"] == 0.0


# ----------------------------------------------------------------------------- gates, stage

GATE_CASES = [
    # dist, layout, lifted -> lambda, mu, nu, stage
    (0.20, "three", False, (0, 0, 0), 1),
    (0.20, "three", True, (0, 0, 0), 1),
    (0.03, "none", False, (1, 0, 0), 2),
    (0.03, "one", False, (1, 0, 0), 2),
    (0.03, "two", False, (1, 1, 0), 2),
    (0.03, "collinear", False, (1, 1, 0), 2),
    (0.03, "three", False, (1, 1, 1), 2),
    (0.03, "two", True, (1, 1, 0), 3),
    (0.03, "three", True, (1, 1, 1), 3),
    (0.05, "three", False, (0, 0, 0), 1),  # eq. 5 is strict: d < d_grasp
]


@pytest.mark.parametrize("dist,layout,lifted,gates,stage", GATE_CASES)
def test_gates_and_stage(reward_fns, dist, layout, lifted, gates, stage):
    _, m = evaluate(reward_fns, "pghrl", dist=dist, layout=layout, lifted=lifted)
    assert (m["gate/lambda"], m["gate/mu"], m["gate/nu"]) == gates
    assert m["gate/not_lambda"] == 1 - gates[0]
    assert m["stage"] == stage


def test_soft_gates(reward_fns):
    for dist, expect in [(0.0, 1.0), (0.049, 1.0), (0.06, 0.5), (0.07, 0.0), (0.3, 0.0)]:
        _, m = evaluate(reward_fns, "pghrl_soft", dist=dist, layout="two")
        assert m["gate/lambda_soft"] == pytest.approx(expect, abs=1e-5), dist
        assert m["gate/mu_soft"] == pytest.approx(expect, abs=1e-5)
    _, m = evaluate(reward_fns, "pghrl_soft", dist=0.03, layout="one")
    assert m["gate/mu_soft"] == 0.0


# ----------------------------------------------------------------------------- variants


def contributions(m):
    return {**{t: m[f"reward_w/{t}"] for t in TERM_NAMES}, "shaping": m["reward_w/shaping"]}


def test_hierarchy_zeroes_lower_terms(reward_fns):
    q3 = q_of("three")
    r_vew = q3 / (q3 + 10.0)
    # contacts exist but the hand is beyond d_grasp: lambda fails -> every grasp term is 0
    _, hier = evaluate(reward_fns, "pghrl", dist=0.06, layout="three")
    _, lin = evaluate(reward_fns, "linear", dist=0.06, layout="three")
    for term in ("r_dist", "r_graspable", "r_vew"):
        assert hier[f"reward_w/{term}"] == 0.0
    assert lin["reward_w/r_graspable"] == pytest.approx(0.1)
    assert lin["reward_w/r_vew"] == pytest.approx(r_vew, rel=1e-5)
    # lambda holds, one contact: mu fails -> r_graspable and r_vew are 0, r_dist is paid
    _, hier = evaluate(reward_fns, "pghrl", dist=0.02, layout="one")
    assert hier["reward_w/r_dist"] == pytest.approx(1 - math.exp(-3), rel=1e-5)
    assert hier["reward_w/r_graspable"] == 0.0 and hier["reward_w/r_vew"] == 0.0
    # lambda and mu hold, two contacts: nu fails -> r_vew is 0
    _, hier = evaluate(reward_fns, "pghrl", dist=0.02, layout="two")
    assert hier["reward_w/r_graspable"] == pytest.approx(0.1) and hier["reward_w/r_vew"] == 0.0
    # all hold: pghrl pays what linear pays
    total_h, hier = evaluate(reward_fns, "pghrl", dist=0.02, layout="three")
    total_l, lin = evaluate(reward_fns, "linear", dist=0.02, layout="three")
    assert hier["reward_w/r_vew"] == pytest.approx(r_vew, rel=1e-5)
    assert total_h == pytest.approx(total_l)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_reward_is_sum_of_contributions(reward_fns, variant):
    for kwargs in (
        {},
        {"dist": 0.3, "finger_angles": (1.2, 1.2, 1.2), "finger_finger": True},
        {"dist": 0.01, "lifted": True, "task_error": 0.01},
        {"layout": "none"},
    ):
        total, m = evaluate(reward_fns, variant, **kwargs)
        assert total == pytest.approx(sum(contributions(m).values()), abs=1e-6)
        assert m["reward/total"] == pytest.approx(total)
        unused = set(TERM_NAMES) - set(get_variant(variant).term_names)
        assert all(m[f"reward_w/{t}"] == 0.0 for t in unused)


def test_linear_sums_every_term(reward_fns):
    """Linear Summed is every term of pghrl, ungated (r_dist_rest belongs to pghrl_staged only)."""
    terms = get_variant("pghrl").term_names
    assert set(get_variant("linear").term_names) == set(terms)
    for kwargs in (
        {"dist": 0.06, "layout": "three", "finger_finger": True},
        {"dist": 0.02, "layout": "two", "lifted": True, "task_error": 0.02},
    ):
        total, m = evaluate(reward_fns, "linear", **kwargs)
        expect = sum(CONFIG.scale(t) * m[f"reward/{t}"] for t in terms)
        assert total == pytest.approx(expect, abs=1e-6)


def test_task_only_ignores_physics(reward_fns):
    base = dict(dist=0.02, lifted=True, task_error=0.02)
    totals = {
        evaluate(
            reward_fns, "task_only", layout=layout, finger_finger=ff, finger_angles=angles, **base
        )[0]
        for layout in LAYOUTS
        for ff in (False, True)
        for angles in ((0.2, 0.2, 0.2), (1.2, 1.2, 1.2))
    }
    assert len(totals) == 1
    assert totals.pop() == pytest.approx(-0.02 / 0.5 + 5.0 * (1 - 0.02 / 0.05), abs=1e-6)


def test_soft_hierarchy_partial_credit(reward_fns):
    q3 = q_of("three")
    r_vew = q3 / (q3 + 10.0)
    # far beyond d_grasp + soft_width: each unmet higher condition halves the credit
    _, m = evaluate(reward_fns, "pghrl_soft", dist=0.2, layout="three")
    assert m["reward_w/r_graspable"] == pytest.approx(0.1 * 0.5)
    assert m["reward_w/r_vew"] == pytest.approx(r_vew * 0.5, rel=1e-5)  # graspable holds
    # halfway through the soft band
    _, m = evaluate(reward_fns, "pghrl_soft", dist=0.06, layout="three")
    assert m["reward_w/r_graspable"] == pytest.approx(0.1 * 0.75)
    assert m["reward_w/r_vew"] == pytest.approx(r_vew * 0.75, rel=1e-5)
    # where the hard hierarchy is satisfied the soft one pays exactly the same
    for layout in LAYOUTS:
        soft, _ = evaluate(reward_fns, "pghrl_soft", dist=0.02, layout=layout)
        hard, _ = evaluate(reward_fns, "pghrl", dist=0.02, layout=layout)
        assert soft == pytest.approx(hard, abs=1e-6), layout


def test_potential_based_shaping(reward_fns):
    shaped_terms = ("r_dist", "r_graspable", "r_vew")
    gamma = CONFIG.shaping_gamma
    for kwargs in (
        {"dist": 0.02, "layout": "three"},
        {"dist": 0.3, "layout": "none", "finger_finger": True},
        {"dist": 0.01, "layout": "two", "lifted": True, "task_error": 0.01},
    ):
        total_h, hier = evaluate(reward_fns, "pghrl", **kwargs)
        phi = sum(hier[f"reward_w/{t}"] for t in shaped_terms)  # pghrl pays these directly
        for prev in (0.0, 0.7):
            total_s, m = evaluate(reward_fns, "pghrl_pbrs", prev_potential=prev, **kwargs)
            assert m["potential"] == pytest.approx(phi, abs=1e-6)
            assert m["reward_w/shaping"] == pytest.approx(gamma * phi - prev, abs=1e-6)
            assert all(m[f"reward_w/{t}"] == 0.0 for t in shaped_terms)
            assert total_s == pytest.approx(total_h - phi + gamma * phi - prev, abs=1e-5)
        # holding the same state pays (gamma - 1) * Phi <= 0: no plateau to sit on
        _, still = evaluate(reward_fns, "pghrl_pbrs", prev_potential=phi, **kwargs)
        assert still["reward_w/shaping"] == pytest.approx((gamma - 1.0) * phi, abs=1e-6)
        assert still["reward_w/shaping"] <= 1e-7
    # variants without potential terms ignore prev_potential and report a zero potential
    a, m = evaluate(reward_fns, "pghrl", dist=0.02, layout="three", prev_potential=5.0)
    b, _ = evaluate(reward_fns, "pghrl", dist=0.02, layout="three")
    assert a == b and m["potential"] == 0.0 and m["reward_w/shaping"] == 0.0
    with pytest.raises(ValueError, match="potential terms"):
        RewardVariant("bad", (("r_vew", 1.0, "nu"),), potential_terms=("r_dist",))


def test_task_term_identical_in_every_variant():
    for variant in VARIANTS.values():
        entry = [t for t in variant.terms if t[0] == "r_task"]
        assert entry == [("r_task", 1.0, None)], variant.name


def test_no_nan_at_zero_distance_and_empty_contacts(reward_fns):
    for variant in VARIANTS:
        for layout in ("none", "three", "collinear"):
            total, m = evaluate(
                reward_fns, variant, dist=0.0, layout=layout, lifted=True, task_error=0.0
            )
            finite = math.isfinite(total) and all(math.isfinite(v) for v in m.values())
            assert finite, (variant, layout)


def test_unknown_variant_lists_choices():
    with pytest.raises(ValueError) as err:
        get_variant("pghr")
    for name in VARIANTS:
        assert name in str(err.value)
    with pytest.raises(ValueError, match="choose one of"):
        make_reward_fn("nope")


def test_variant_validation():
    with pytest.raises(ValueError, match="unknown term"):
        RewardVariant("bad", (("r_height", 1.0, None),))
    with pytest.raises(ValueError, match="unknown gate"):
        RewardVariant("bad", (("r_vew", 1.0, "kappa"),))
    with pytest.raises(ValueError, match="twice"):
        RewardVariant("bad", (("r_vew", 1.0, None), ("r_vew", 1.0, "nu")))
    with pytest.raises(ValueError, match="gate combination"):
        RewardVariant("bad", (("r_vew", 1.0, (("nu", 1.0, 2.0),)),))
    # a new variant is a value; compute_reward evaluates it
    v = RewardVariant("vew_only", (("r_vew", 2.0, (("nu", 0.5), ("lambda", 0.5))),))
    evaluate_new = jax.jit(lambda x: compute_reward(v, x, CONFIG))
    reward, _ = evaluate_new(make_inputs(dist=0.02, layout="three"))
    q3 = q_of("three")
    assert float(reward) == pytest.approx(2.0 * q3 / (q3 + 10.0), rel=1e-5)


def test_vmap_batch_and_dtypes(reward_fns):
    cases = [
        dict(dist=d, layout=l, lifted=lifted, task_error=e)
        for d, l, lifted, e in [
            (0.3, "none", False, 0.05),
            (0.03, "two", False, 0.05),
            (0.02, "three", True, 0.01),
            (0.0, "collinear", True, 0.0),
        ]
    ]
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[make_inputs(**c) for c in cases])
    keys = None
    for name in VARIANTS:
        rewards, metrics = jax.jit(jax.vmap(make_reward_fn(name)))(batch)
        assert rewards.shape == (len(cases),) and rewards.dtype == jnp.float32
        keys = keys or set(metrics)
        assert set(metrics) == keys  # same keys for every variant
        for k, v in metrics.items():
            assert v.shape == (len(cases),) and v.dtype == jnp.float32, k
        for i, c in enumerate(cases):
            single, m = evaluate(reward_fns, name, **c)
            assert float(rewards[i]) == pytest.approx(single, abs=1e-6)
    expected = {f"reward/{t}" for t in TERM_NAMES} | {f"reward_w/{t}" for t in TERM_NAMES}
    expected |= {f"gate/{g}" for g in GATE_NAMES}
    expected |= {"reward/total", "stage"}
    assert expected <= keys


def test_squeeze_gate_pays_r_vew_only_for_a_squeeze(reward_fns):
    q3 = q_of("three")
    r_vew = q3 / (q3 + 10.0)
    # "three" is two contacts on the -x face against one on +x: balanced when the lone one
    # carries both others' force, a one-sided push when only the -x pair presses.
    for forces, squeezes in (
        ((5.0, 5.0, 10.0), True),
        ((5.0, 5.0, 0.2), False),
        ((6.0, 5.0, 9.0), True),
    ):
        total_s, sq = evaluate(
            reward_fns, "pghrl_squeeze", dist=0.02, layout="three", normal_forces=forces
        )
        total_h, hier = evaluate(
            reward_fns, "pghrl", dist=0.02, layout="three", normal_forces=forces
        )
        assert hier["gate/nu"] == 1.0 and hier["reward_w/r_vew"] == pytest.approx(r_vew, rel=1e-5)
        assert sq["gate/nu_squeeze"] == float(squeezes), forces
        assert sq["reward_w/r_vew"] == pytest.approx(r_vew if squeezes else 0.0, rel=1e-5)
        assert total_h - total_s == pytest.approx(0.0 if squeezes else r_vew, abs=1e-5)
    # no force at all (touching): no squeeze; and nu_squeeze never opens where nu is closed
    _, sq = evaluate(reward_fns, "pghrl_squeeze", dist=0.02, layout="three")
    assert sq["gate/nu_squeeze"] == 0.0
    _, sq = evaluate(
        reward_fns, "pghrl_squeeze", dist=0.06, layout="three", normal_forces=(5.0, 5.0, 10.0)
    )
    assert sq["gate/nu"] == 0.0 and sq["gate/nu_squeeze"] == 0.0


def test_off_table_pays_the_grasp_terms_only_with_the_hand_off_the_table(reward_fns):
    """pghrl_off_table is pghrl_squeeze while the hand is clear of the table; with the hand on
    it, r_graspable and r_vew pay nothing and the other terms are unchanged."""
    squeeze = dict(dist=0.02, layout="three", normal_forces=(5.0, 5.0, 10.0))
    for on_table in (False, True):
        total_sq, sq = evaluate(reward_fns, "pghrl_squeeze", hand_table=on_table, **squeeze)
        total, off = evaluate(reward_fns, "pghrl_off_table", hand_table=on_table, **squeeze)
        assert sq["reward_w/r_graspable"] > 0 and sq["reward_w/r_vew"] > 0  # both gates open
        grasp = sq["reward_w/r_graspable"] + sq["reward_w/r_vew"]
        if on_table:
            assert off["reward_w/r_graspable"] == 0.0 and off["reward_w/r_vew"] == 0.0
            assert total == pytest.approx(total_sq - grasp, abs=1e-5)
        else:
            assert total == pytest.approx(total_sq, abs=1e-6)
        assert off["reward_w/r_dist"] == sq["reward_w/r_dist"]


def test_squeeze_min_is_checked():
    with pytest.raises(ValueError, match="squeeze_min"):
        RewardConfig(squeeze_min=1.5)


def test_staged_pays_the_approach_in_full_once_graspable(reward_fns):
    """pghrl_staged is pghrl_off_table plus r_dist's missing credit (1 - r_dist) under mu: with the
    cube graspable within d_grasp (on or off the table) the approach term pays 1, elsewhere the
    two variants agree."""
    squeeze = dict(layout="three", normal_forces=(5.0, 5.0, 10.0))
    for dist, layout, on_table in (
        (0.03, "three", False),  # graspable, off the table: the approach's credit is full
        (0.03, "three", True),  # graspable with the hand on the table: full as well
        (0.03, "one", False),  # one contact: not graspable, r_dist as in pghrl_off_table
        (0.07, "three", False),  # beyond d_grasp: lambda and mu closed
    ):
        kw = {**squeeze, "layout": layout, "dist": dist, "hand_table": on_table}
        total_off, off = evaluate(reward_fns, "pghrl_off_table", **kw)
        total, staged = evaluate(reward_fns, "pghrl_staged", **kw)
        assert staged["reward/r_dist_rest"] == pytest.approx(1.0 - staged["reward/r_dist"])
        mu = staged["gate/mu"]
        assert mu == float(dist < 0.05 and layout == "three")
        approach = staged["reward_w/r_dist"] + staged["reward_w/r_dist_rest"]
        assert approach == pytest.approx(1.0 if mu else off["reward_w/r_dist"], abs=1e-6)
        assert total - total_off == pytest.approx(mu * (1.0 - off["reward/r_dist"]), abs=1e-5)
        if dist < 0.05:
            assert 0.0 < off["reward/r_dist"] < 1.0  # so the credit changes something


def test_r_dist_rest_takes_r_dist_scale():
    scales = dict(RewardConfig().term_scales)
    assert scales["r_dist_rest"] == scales["r_dist"]
    with pytest.raises(ValueError, match="r_dist_rest"):
        RewardConfig(term_scales=tuple({**scales, "r_dist_rest": 2.0}.items()))


def test_reward_path_study_recomputes_each_variant_as_the_env_does(reward_fns):
    """experiments.studies.reward_path rebuilds every variant's reward from one recording of the
    raw terms and gates; on a path of three steps it equals each variant's own reward function,
    shaping included (the step before the first has the first step's potential)."""
    from experiments.studies.reward_path import variant_rewards

    steps = [
        dict(dist=0.3, layout="none"),
        dict(dist=0.03, layout="three", normal_forces=(5.0, 5.0, 10.0), hand_table=True),
        dict(dist=0.02, layout="three", normal_forces=(5.0, 5.0, 10.0), lifted=True),
    ]
    recorded = [evaluate(reward_fns, "linear", **kw)[1] for kw in steps]
    path = {k: np.array([[m[k] for m in recorded]]) for k in recorded[0]}
    for name in VARIANTS:
        got = variant_rewards(path, name, CONFIG, hover_step=0)["reward"][0]
        previous = None
        for t, kw in enumerate(steps):
            _, m = evaluate(reward_fns, name, **kw)
            prev = m["potential"] if previous is None else previous
            want, _ = evaluate(reward_fns, name, prev_potential=prev, **kw)
            assert got[t] == pytest.approx(want, abs=1e-5), (name, t)
            previous = m["potential"]


def test_every_variant_is_data():
    # The stacked params evaluate each variant as its own params do (vmapped over variants).
    names = sorted(VARIANTS)
    stacked = stack_params([variant_params(n) for n in names])
    inputs = make_inputs(dist=0.02, layout="three")
    batched = jax.jit(jax.vmap(lambda p: compute_reward(p, inputs)))(stacked)
    for i, n in enumerate(names):
        single = compute_reward(n, inputs)
        np.testing.assert_allclose(
            np.asarray(batched[0][i]), np.asarray(single[0]), rtol=1e-6, err_msg=n
        )
    assert len({float(r) for r in np.asarray(batched[0])}) > 2  # the variants do differ here
    assert jnp.asarray(stacked.gate).shape[0] == len(names)
