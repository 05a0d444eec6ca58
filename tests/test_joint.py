"""Several reward variants in one compiled program give what each variant gives alone."""

import jax
import numpy as np
import pytest

from pghrl_jax.envs.registry import make_env
from pghrl_jax.rewards import VARIANTS, compute_reward, stack_params, variant_params
from pghrl_jax.td3 import MemberGroup, td3_preset, train

ENV = make_env("lift", episode_length=8)
# Updates start at env step 16 (learning_starts), so the compared epoch includes gradient steps.
CFG = td3_preset(
    "smoke",
    learning_starts=16,
    batch_size=16,
    buffer_size=512,
    log_every_env_steps=32,
    policy_delay=2,
)
VARIANTS_TOGETHER = ("pghrl", "task_only", "pghrl_pbrs")
# float32 rounding: batched matmuls may sum in another order than a batch of one. Metrics agree
# to 1e-6 relative; a parameter can move by up to one Adam step (the learning rate, 1e-3 per actor
# update here) where a ~1e-9 gradient rounds the other way, since Adam divides it by its own scale.
RTOL, ATOL = 1e-5, 1e-6
PARAM_ATOL = 2 * CFG.actor_learning_rate


def _run(variants, seeds=(0, 1)):
    groups = [MemberGroup(seeds, variant_params(v)) for v in variants]
    return train(ENV, CFG, num_envs=4, total_env_steps=32, groups=groups)


@pytest.fixture(scope="module")
def joint():
    return _run(VARIANTS_TOGETHER)


def test_joint_program_matches_each_variant_alone(joint):
    for v, (a, b) in zip(VARIANTS_TOGETHER, joint.group_slices):
        alone = _run((v,))
        pick = lambda tree: jax.tree_util.tree_map(lambda x: np.asarray(x)[a:b], tree)
        diffs = []
        for x, y in zip(
            jax.tree_util.tree_leaves(pick(joint.policy_params)),
            jax.tree_util.tree_leaves(alone.policy_params),
        ):
            np.testing.assert_allclose(x, np.asarray(y), rtol=0, atol=PARAM_ATOL, err_msg=v)
            diffs.append(np.abs(x - np.asarray(y)).ravel())
        assert np.median(np.concatenate(diffs)) < 1e-6, v  # nearly all weights agree to rounding
        # The physics of the joint program is the same, bit for bit.
        np.testing.assert_array_equal(
            pick(joint.state.collect.env_state.obs),
            np.asarray(alone.state.collect.env_state.obs),
            err_msg=v,
        )
        rows = [r for r in joint.history if r["group"] == joint.group_slices.index((a, b))]
        assert len(rows) == len(alone.history)
        for r, s in zip(rows, alone.history):
            assert (r["seed"], r["seed_index"], r["env_steps"]) == (
                s["seed"],
                s["seed_index"],
                s["env_steps"],
            )
            for key in ("train/episode_return", "critic_loss", "q_mean", "train/success"):
                if s.get(key) is not None:
                    np.testing.assert_allclose(
                        r[key], s[key], rtol=RTOL, atol=ATOL, err_msg=f"{v} {key}"
                    )
        assert alone.history[-1]["critic_updates"] > 0  # the epoch did learn


def test_variants_differ_in_the_joint_program(joint):
    # Same seeds, different rewards: the task-only members must not be copies of pghrl's.
    (a0, b0), (a1, b1) = joint.group_slices[:2]
    x = jax.tree_util.tree_leaves(joint.critic_params)[0]
    assert not np.allclose(np.asarray(x)[a0:b0], np.asarray(x)[a1:b1])


def test_every_variant_is_data():
    # The stacked params evaluate each variant as its own params do (vmapped over variants).
    import jax.numpy as jnp
    from test_rewards import make_inputs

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
