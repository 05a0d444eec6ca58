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


def _run(variants, seeds=(0, 1)):
    groups = [MemberGroup(seeds, variant_params(v)) for v in variants]
    return train(ENV, CFG, num_envs=4, total_env_steps=32, groups=groups)


@pytest.fixture(scope="module")
def joint():
    return _run(VARIANTS_TOGETHER)


def test_each_member_trains_as_its_own_variant_whatever_the_others_run(joint):
    """A member of the joint program learns exactly what it learns when every other member runs
    its variant too: nothing of one variant reaches another. The same compiled program (one
    compile), so bit for bit: parameters, physics and logged metrics. Programs of other member
    counts may vectorise the env batch differently (float32 rounding); test_td3 checks those."""
    for v, (a, b) in zip(VARIANTS_TOGETHER, joint.group_slices):
        same = _run((v,) * len(VARIANTS_TOGETHER))
        assert same.group_slices == joint.group_slices
        pick = lambda tree: jax.tree_util.tree_map(lambda x: np.asarray(x)[a:b], tree)
        for x, y in zip(
            jax.tree_util.tree_leaves(pick(joint.policy_params)),
            jax.tree_util.tree_leaves(pick(same.policy_params)),
        ):
            np.testing.assert_array_equal(x, y, err_msg=v)
        np.testing.assert_array_equal(
            pick(joint.state.collect.env_state.obs),
            pick(same.state.collect.env_state.obs),
            err_msg=v,
        )
        g = joint.group_slices.index((a, b))
        rows = [r for r in joint.history if r["group"] == g]
        same_rows = [r for r in same.history if r["group"] == g]
        assert rows and len(rows) == len(same_rows)
        for r, s in zip(rows, same_rows):
            for key in ("seed", "env_steps", "train/episode_return", "critic_loss", "q_mean"):
                assert r.get(key) == s.get(key) or (
                    np.isnan(r.get(key)) and np.isnan(s.get(key))
                ), (v, key)
    assert joint.history[-1]["critic_updates"] > 0  # the epoch did learn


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
