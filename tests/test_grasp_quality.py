"""grasp_quality against an independent float64 numpy implementation, plus invariants.

The reference builds G with explicit Python loops and numpy's skew matrices, and takes ranks with
``numpy.linalg.matrix_rank``; the Ferrari-Canny reference is scipy's ConvexHull (Qhull, float64) for
force-closure grasps and a non-negative least-squares minimum-norm point otherwise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import nnls
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from pghrl_jax.grasp_quality import (
    DEFAULT_RANK_RTOL,
    ferrari_canny_epsilon,
    grasp_matrix,
    grasp_quality,
    squeeze_ratio,
)

M_SLOTS = 6
N_RANDOM = 3000

# ----------------------------------------------------------------------------- references


def ref_skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def ref_grasp_matrix(pos, frame, active, center, length_scale):
    blocks = []
    for i in range(len(active)):
        if not active[i]:
            blocks.append(np.zeros((6, 3)))
            continue
        rot = np.asarray(frame[i], np.float64).T  # columns: normal, tangent, tangent
        arm = (np.asarray(pos[i], np.float64) - np.asarray(center, np.float64)) / length_scale
        blocks.append(np.vstack([rot, ref_skew(arm) @ rot]))
    return np.hstack(blocks)


def ref_quality(pos, frame, active, center, length_scale, rtol=DEFAULT_RANK_RTOL):
    g = ref_grasp_matrix(pos, frame, active, center, length_scale)
    sigma = np.zeros(6)
    s = np.linalg.svd(g, compute_uv=False)
    sigma[: len(s)] = s
    n = int(np.sum(active))
    rank = 0 if n == 0 else int(np.linalg.matrix_rank(g, tol=rtol * sigma[0]))
    q = np.sqrt(max(np.linalg.det(g @ g.T), 0.0)) if rank == 6 else 0.0
    return dict(sigma=sigma, rank=rank, n=n, graspable=3 * n - rank > 0, q=q)


def ref_pyramid_wrenches(pos, frame, active, center, length_scale, mu, edges):
    out = []
    for i in range(len(active)):
        if not active[i]:
            continue
        n, t1, t2 = (np.asarray(frame[i][k], np.float64) for k in range(3))
        arm = (np.asarray(pos[i], np.float64) - center) / length_scale
        for j in range(edges):
            a = 2 * np.pi * j / edges
            f = n + mu * (np.cos(a) * t1 + np.sin(a) * t2)
            out.append(np.concatenate([f, np.cross(arm, f)]))
    return np.array(out)


def ref_epsilon(wrenches):
    """Exact signed epsilon: nearest facet if the origin is inside the hull, else -dist(0, hull)."""
    a = np.vstack([wrenches.T, 1e3 * np.ones(len(wrenches))])
    b = np.zeros(7)
    b[-1] = 1e3
    lam, _ = nnls(a, b)
    dist_out = np.linalg.norm(wrenches.T @ lam)
    if dist_out > 1e-9:
        return -dist_out, False
    try:
        hull = ConvexHull(wrenches)
    except Exception:  # lower-dimensional hull: no ball fits
        return 0.0, False
    value = float(np.min(-hull.equations[:, -1]))
    return value, value > 1e-6  # origin on the boundary (value ~ 0) is not force closure


# ----------------------------------------------------------------------------- random inputs


def random_rotations(rng, n):
    return Rotation.random(n, random_state=rng).as_matrix()


def frame_from_normal(normal, rng):
    t1 = np.cross(normal, rng.normal(size=3))
    t1 /= np.linalg.norm(t1)
    return np.stack([normal, t1, np.cross(normal, t1)])


def random_contact_sets(rng, n, m=M_SLOTS):
    """Mixed random sets, float32: generic, collinear, coincident, 2-contact; stale garbage in
    inactive slots (including NaN) that must never leak out."""
    scale = rng.uniform(0.02, 0.2, size=n)
    center = rng.normal(size=(n, 3)) * 0.3
    pos = center[:, None, :] + rng.normal(size=(n, m, 3)) * scale[:, None, None]
    kind = rng.integers(0, 4, size=n)
    for b in np.nonzero(kind == 1)[0]:  # collinear
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        pos[b] = pos[b, 0] + rng.normal(size=(m, 1)) * scale[b] * d
    for b in np.nonzero(kind == 2)[0]:  # coincident
        pos[b] = pos[b, 0]
    frame = random_rotations(rng, n * m).reshape(n, m, 3, 3)
    n_active = rng.integers(0, m + 1, size=n)
    n_active[kind == 3] = 2
    active = np.zeros((n, m), bool)
    for b in range(n):
        active[b, rng.permutation(m)[: n_active[b]]] = True
    stale = ~active
    pos[stale] = np.where(rng.random((stale.sum(), 1)) < 0.5, np.nan, 1e30)
    frame[stale] = np.nan
    length = scale * rng.uniform(0.5, 2.0, size=n)
    return dict(
        pos=pos.astype(np.float32),
        frame=frame.astype(np.float32),
        active=active,
        center=center.astype(np.float32),
        length_scale=length.astype(np.float32),
    ), kind


def cube_grasp(rng, n_contacts, half_side=0.0325):
    """Contacts on random faces of a cube at the origin, inward normals, random tangents."""
    pos, frame = [], []
    for _ in range(n_contacts):
        face = rng.integers(6)
        axis, sign = face // 2, (1.0 if face % 2 else -1.0)
        p = rng.uniform(-half_side, half_side, 3)
        p[axis] = sign * half_side
        normal = np.zeros(3)
        normal[axis] = -sign
        pos.append(p)
        frame.append(frame_from_normal(normal, rng))
    return np.array(pos), np.array(frame)


# ----------------------------------------------------------------------------- compiled fns


@pytest.fixture(scope="module")
def quality_batch():
    return jax.jit(jax.vmap(grasp_quality))


@pytest.fixture(scope="module")
def matrix_batch():
    return jax.jit(jax.vmap(grasp_matrix))


@pytest.fixture(scope="module")
def random_sets():
    return random_contact_sets(np.random.default_rng(0), N_RANDOM)


def _as64(x):
    return np.asarray(x, np.float64)


# ----------------------------------------------------------------------------- G and measures


def test_grasp_matrix_matches_reference(random_sets, matrix_batch):
    sets, _ = random_sets
    g = np.asarray(matrix_batch(**sets))
    assert g.shape == (N_RANDOM, 6, 3 * M_SLOTS)
    assert np.all(np.isfinite(g)), "stale NaN in an inactive slot leaked into G"
    for b in range(0, N_RANDOM, 7):
        args = {k: v[b] for k, v in sets.items()}
        ref = ref_grasp_matrix(**{k: _as64(v) if k != "active" else v for k, v in args.items()})
        scale = max(1.0, np.abs(ref).max())
        np.testing.assert_allclose(g[b], ref, atol=2e-6 * scale, rtol=0)


def test_quality_matches_reference_on_random_sets(random_sets, quality_batch):
    sets, kind = random_sets
    q = jax.device_get(quality_batch(**sets))
    for field in ("q_vew", "sigma", "sigma_min", "sigma_max", "isotropy"):
        assert np.all(np.isfinite(getattr(q, field))), field
    ambiguous = 0
    rank_count = np.zeros(7, int)
    for b in range(N_RANDOM):
        args = {k: v[b] for k, v in sets.items()}
        ref = ref_quality(**{k: _as64(v) if k != "active" else v for k, v in args.items()})
        smax = ref["sigma"][0]
        np.testing.assert_allclose(q.sigma[b], ref["sigma"], atol=3e-6 * max(smax, 1e-30) + 1e-30)
        assert int(q.n_contacts[b]) == ref["n"]
        ratios = ref["sigma"] / smax if smax > 0 else np.zeros(6)
        if np.any((ratios > 1e-5) & (ratios < 1e-3)):
            ambiguous += 1  # too close to the rank tolerance for a float32-vs-float64 verdict
            continue
        assert int(q.rank[b]) == ref["rank"], (b, kind[b], ref["sigma"])
        assert bool(q.graspable[b]) == ref["graspable"]
        rank_count[ref["rank"]] += 1
        if ref["rank"] == 6:
            # q = prod(sigma): its relative error is the sum of the singular values' relative errors
            rel = 1e-5 * np.sum(smax / ref["sigma"])
            np.testing.assert_allclose(q.q_vew[b], ref["q"], rtol=rel)
            np.testing.assert_allclose(q.isotropy[b], ref["sigma"][5] / smax, rtol=1e-3)
        else:
            assert q.q_vew[b] == 0.0
    assert ambiguous < 0.01 * N_RANDOM
    # the mix really exercised every regime
    assert rank_count[0] > 0 and rank_count[3] > 0 and rank_count[5] > 0 and rank_count[6] > 100


def test_volume_identity_frames_and_centre_free(random_sets, quality_batch):
    """det(G G^T) = n^3 det(sum S(d_i) S(d_i)^T), d_i about the contacts' centroid, over L: an
    independent derivation (block elimination) that shows Q ignores frames and the centre."""
    sets, _ = random_sets
    q = jax.device_get(quality_batch(**sets))
    checked = 0
    for b in np.nonzero(np.asarray(q.rank) == 6)[0][:500]:
        act = sets["active"][b]
        pts = _as64(sets["pos"][b][act]) / float(sets["length_scale"][b])
        d = pts - pts.mean(0)
        m = sum(ref_skew(x) @ ref_skew(x).T for x in d)
        expect = np.sqrt(len(d) ** 3 * np.linalg.det(m))
        rel = 1e-5 * np.sum(q.sigma_max[b] / q.sigma[b])
        np.testing.assert_allclose(q.q_vew[b], expect, rtol=rel)
        checked += 1
    assert checked > 100


def test_degenerate_regimes_exact(quality_batch):
    """Truth table of the paper's eq. 1 / 6 / 7 inputs, built exactly."""
    rng = np.random.default_rng(1)
    cases, expect = [], []
    base_pos = rng.normal(size=(M_SLOTS, 3)) * 0.03
    frames = random_rotations(rng, M_SLOTS)
    direction = np.array([0.6, 0.0, 0.8])
    collinear = np.outer(np.linspace(-0.03, 0.03, M_SLOTS), direction)
    for n_active, pos, rank, graspable, q_zero in [
        (0, base_pos, 0, False, True),
        (1, base_pos, 3, False, True),
        (2, base_pos, 5, True, True),
        (3, base_pos, 6, True, False),
        (3, collinear, 5, True, True),
        (6, collinear, 5, True, True),
        (4, np.repeat(base_pos[:1], M_SLOTS, 0), 3, True, True),  # coincident points
    ]:
        active = np.arange(M_SLOTS) < n_active
        cases.append((pos, frames, active))
        expect.append((n_active, rank, graspable, q_zero))
    pos, frame, active = (np.stack(x) for x in zip(*cases))
    n = len(cases)
    q = quality_batch(
        pos.astype(np.float32),
        frame.astype(np.float32),
        active,
        np.zeros((n, 3), np.float32),
        np.full(n, 0.0325, np.float32),
    )
    for i, (n_active, rank, graspable, q_zero) in enumerate(expect):
        assert int(q.n_contacts[i]) == n_active
        assert int(q.rank[i]) == rank, (i, q.sigma[i])
        assert int(q.nullspace_dim[i]) == 3 * n_active - rank
        assert bool(q.graspable[i]) == graspable
        assert (float(q.q_vew[i]) == 0.0) == q_zero
    assert float(q.isotropy[0]) == 0.0 and float(q.sigma_max[0]) == 0.0


def test_single_slot_pads_singular_values():
    """6x3 SVD returns three values; the volume must still be 0, not their product."""
    q = jax.jit(grasp_quality)(
        jnp.array([[0.01, 0.0, 0.0]]), jnp.eye(3)[None], jnp.array([True]), jnp.zeros(3), 0.0325
    )
    assert q.sigma.shape == (6,)
    assert float(q.q_vew) == 0.0 and int(q.rank) == 3 and not bool(q.graspable)


# ----------------------------------------------------------------------------- invariants


def test_permutation_rigid_motion_and_scale_invariance(quality_batch):
    rng = np.random.default_rng(2)
    n = 256
    sets, _ = random_contact_sets(rng, n)
    sets["pos"] = np.where(sets["active"][..., None], sets["pos"], 0).astype(np.float32)
    sets["frame"] = np.where(sets["active"][..., None, None], sets["frame"], 0).astype(np.float32)
    base = quality_batch(**sets)

    perm = np.stack([rng.permutation(M_SLOTS) for _ in range(n)])
    take = lambda x: np.take_along_axis(x, perm.reshape(perm.shape + (1,) * (x.ndim - 2)), 1)
    permuted = {k: take(sets[k]) if k in ("pos", "frame", "active") else sets[k] for k in sets}

    rot = random_rotations(rng, n)
    shift = rng.normal(size=(n, 3))
    moved = dict(
        sets,
        pos=(np.einsum("bij,bmj->bmi", rot, sets["pos"]) + shift[:, None]).astype(np.float32),
        frame=np.einsum("bmkj,bij->bmki", sets["frame"], rot).astype(np.float32),
        center=(np.einsum("bij,bj->bi", rot, sets["center"]) + shift).astype(np.float32),
    )
    alpha = rng.uniform(0.1, 10.0, size=n).astype(np.float32)
    scaled = dict(
        sets,
        pos=sets["pos"] * alpha[:, None, None],
        center=sets["center"] * alpha[:, None],
        length_scale=sets["length_scale"] * alpha,
    )
    clean = (np.asarray(base.isotropy) > 1e-3) | (np.asarray(base.rank) < 6)
    for other in (permuted, moved, scaled):
        q = quality_batch(**other)
        smax = np.asarray(base.sigma_max)[:, None]
        np.testing.assert_allclose(q.sigma, base.sigma, atol=2e-5 * smax.max())
        np.testing.assert_array_equal(q.rank[clean], base.rank[clean])
        np.testing.assert_allclose(q.q_vew[clean], base.q_vew[clean], rtol=2e-3, atol=1e-6)


def test_length_scale_divides_torque_rows(matrix_batch):
    sets, _ = random_contact_sets(np.random.default_rng(3), 64)
    g1 = np.asarray(matrix_batch(**dict(sets, length_scale=np.ones(64, np.float32))))
    gl = np.asarray(matrix_batch(**sets))
    np.testing.assert_allclose(gl[:, :3], g1[:, :3])
    np.testing.assert_allclose(
        gl[:, 3:], g1[:, 3:] / sets["length_scale"][:, None, None], rtol=1e-5, atol=1e-6
    )


def test_cube_two_against_one_reference_value():
    quality = jax.jit(grasp_quality)
    """grasp_quality.md: a 2-against-1 grasp of the 0.065 m cube with L = 0.0325 gives Q ~ 9.7."""
    h = 0.0325
    pos = jnp.array([[-h, 0.015, 0.0], [-h, -0.015, 0.0], [h, 0.0, 0.0]])
    x = np.array([1.0, 0.0, 0.0])
    frames = jnp.array(
        [
            [x, [0, 1.0, 0], [0, 0, 1.0]],
            [x, [0, 1.0, 0], [0, 0, 1.0]],
            [-x, [0, 0, 1.0], [0, 1.0, 0]],
        ]
    )
    q = quality(pos, frames, jnp.ones(3, bool), jnp.zeros(3), h)
    assert 5.0 < float(q.q_vew) < 20.0, float(q.q_vew)
    # the same grasp of a cube twice as big, with its own half side as length scale: same Q
    q2 = quality(2 * pos, frames, jnp.ones(3, bool), jnp.zeros(3), 2 * h)
    np.testing.assert_allclose(float(q2.q_vew), float(q.q_vew), rtol=1e-5)
    # without the length scale the torque rows carry metres and Q collapses (~size^3)
    q_raw = quality(pos, frames, jnp.ones(3, bool), jnp.zeros(3), 1.0)
    assert float(q_raw.q_vew) < 1e-3


# ----------------------------------------------------------------------------- gradients


def _q_of_pos(pos, frame, active, center, length_scale):
    return grasp_quality(pos, frame, active, center, length_scale).q_vew


def test_gradients_finite_and_correct(quality_batch):
    rng = np.random.default_rng(4)
    grad_batch = jax.jit(jax.vmap(jax.grad(_q_of_pos)))
    sets, _ = random_contact_sets(rng, 512)
    # symmetric grasp with repeated singular values (octahedron, aligned frames)
    octa = np.concatenate([np.eye(3), -np.eye(3)]) * 0.03
    sym = dict(
        pos=octa[None].astype(np.float32),
        frame=np.repeat(np.eye(3)[None, None], M_SLOTS, 1).astype(np.float32),
        active=np.ones((1, M_SLOTS), bool),
        center=np.zeros((1, 3), np.float32),
        length_scale=np.full(1, 0.03, np.float32),
    )
    sym_q = quality_batch(**sym)
    sigma = np.asarray(sym_q.sigma[0])
    assert np.sum(np.isclose(sigma[1:], sigma[:-1], rtol=1e-5)) >= 2  # really repeated
    batch = {k: np.concatenate([sets[k], sym[k]]) for k in sets}
    order = ("pos", "frame", "active", "center", "length_scale")
    grads = np.asarray(grad_batch(*(batch[k] for k in order)))
    assert np.all(np.isfinite(grads)), "NaN/inf gradient of q_vew"
    # inactive slots get no gradient; rank-deficient sets have q = 0 and zero gradient
    assert np.all(grads[~batch["active"]] == 0)
    q = quality_batch(**batch)
    assert np.all(grads[np.asarray(q.rank) < 6] == 0)

    # against float64 central differences of the numpy reference on well-conditioned sets
    checked = 0
    for b in np.nonzero((np.asarray(q.isotropy) > 0.05) & (np.asarray(q.rank) == 6))[0][:20]:
        args = {k: _as64(v[b]) if k != "active" else v[b] for k, v in batch.items()}
        fd = np.zeros((M_SLOTS, 3))
        step = 1e-6 * args["length_scale"]
        for i in np.nonzero(args["active"])[0]:
            for d in range(3):
                hi, lo = args["pos"].copy(), args["pos"].copy()
                hi[i, d] += step
                lo[i, d] -= step
                fd[i, d] = (
                    ref_quality(**dict(args, pos=hi))["q"] - ref_quality(**dict(args, pos=lo))["q"]
                ) / (2 * step)
        np.testing.assert_allclose(grads[b], fd, rtol=2e-3, atol=2e-3 * np.abs(fd).max())
        checked += 1
    assert checked >= 10


# ----------------------------------------------------------------------------- Ferrari-Canny

FC_EDGES = 8
FC_SLOTS = 5
#: Bounds on approx - exact (ferrari_canny_epsilon's docstring gives the measured values), in
#: wrench units of a unit normal force.
FC_P95, FC_MAX = 0.02, 0.04


@pytest.fixture(scope="module")
def fc_cases():
    rng = np.random.default_rng(5)
    half = 0.0325
    rows = []
    n_fc = n_open = 0
    while n_fc < 200 or n_open < 100:
        n = int(rng.integers(2, FC_SLOTS + 1))
        pos, frame = cube_grasp(rng, n, half)
        mu = float(rng.uniform(0.3, 1.0))
        w = ref_pyramid_wrenches(pos, frame, np.ones(n, bool), np.zeros(3), half, mu, FC_EDGES)
        exact, closure = ref_epsilon(w)
        if (closure and n_fc >= 200) or (not closure and n_open >= 100):
            continue
        n_fc += closure
        n_open += not closure
        pad = FC_SLOTS - n
        rows.append(
            dict(
                pos=np.concatenate([pos, np.full((pad, 3), np.nan)]),
                frame=np.concatenate([frame, np.full((pad, 3, 3), np.nan)]),
                active=np.arange(FC_SLOTS) < n,
                center=np.zeros(3),
                length_scale=half,
                friction=mu,
                exact=exact,
                closure=closure,
            )
        )
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def test_ferrari_canny_matches_convex_hull(fc_cases):
    fn = jax.jit(jax.vmap(ferrari_canny_epsilon))
    args = [
        fc_cases[k].astype(np.float32) if k != "active" else fc_cases[k]
        for k in ("pos", "frame", "active", "center", "length_scale", "friction")
    ]
    eps = np.asarray(fn(*args))
    assert np.all(np.isfinite(eps))
    err = eps - fc_cases["exact"]
    closure = fc_cases["closure"]
    # every candidate is scored with the exact support function: an upper bound (float32 slack)
    assert err.min() > -1e-5, err.min()
    e_fc = err[closure]
    print(
        f"\nFerrari-Canny error (approx - exact), {closure.sum()} force-closure grasps: "
        f"median {np.median(e_fc):.2e}, p95 {np.percentile(e_fc, 95):.2e}, max {e_fc.max():.2e}, "
        f"exact (<1e-5) in {np.mean(e_fc < 1e-5):.0%}; median epsilon "
        f"{np.median(fc_cases['exact'][closure]):.3f}"
    )
    e_open = err[~closure]
    print(
        f"not force closure ({(~closure).sum()}): median {np.median(e_open):.2e}, "
        f"p95 {np.percentile(e_open, 95):.2e}, max {e_open.max():.2e}"
    )
    assert np.percentile(e_fc, 95) < FC_P95 and e_fc.max() < FC_MAX
    assert np.all(eps[fc_cases["exact"] > 1e-3] > 0)
    assert np.percentile(e_open, 95) < FC_P95 and e_open.max() < FC_MAX
    clearly_open = fc_cases["exact"] < -FC_MAX
    assert np.all(eps[clearly_open] < 0)
    # two contacts can never be force closure in 3-D (no torque about their axis): exactly <= 0
    two = fc_cases["active"].sum(1) == 2
    assert two.any() and np.all(eps[two] <= 0)


@pytest.fixture(scope="module")
def fc_fn():
    return jax.jit(ferrari_canny_epsilon, static_argnames=("num_steps", "polish_rounds"))


def test_ferrari_canny_edge_cases(fc_fn):
    ferrari_canny_epsilon = fc_fn  # compiled once per static configuration
    rng = np.random.default_rng(6)
    # every call below has six slots, so each static configuration compiles once
    octa_pos = np.concatenate([np.eye(3), -np.eye(3)]) * 0.0325
    octa_frame = np.stack([frame_from_normal(-p / np.linalg.norm(p), rng) for p in octa_pos])
    center = np.zeros(3)

    def eps(active, **kw):
        return float(ferrari_canny_epsilon(octa_pos, octa_frame, active, center, 0.0325, 0.5, **kw))

    assert eps(np.zeros(6, bool)) == 0.0  # no contact
    assert eps(np.arange(6) == 0) < 0  # one contact pushes, cannot resist
    assert eps(np.arange(6) < 2) <= 0  # two opposite faces: rank 5, never force closure
    # one contact per face, centred: force closure; pure sampling is only an upper bound
    full = eps(np.ones(6, bool))
    sampled = eps(np.ones(6, bool), num_steps=0, polish_rounds=0)
    w = ref_pyramid_wrenches(octa_pos, octa_frame, np.ones(6, bool), center, 0.0325, 0.5, 8)
    exact, closure = ref_epsilon(w)
    assert closure and full > 0
    assert sampled >= full - 1e-6
    np.testing.assert_allclose(full, exact, atol=FC_P95)


# --------------------------------------------------------------------------- squeeze ratio
def squeeze_reference(frame, force, active):
    """numpy float64: 1 - |net world force| / total normal force over the active contacts."""
    frame, force = np.asarray(frame, np.float64)[active], np.asarray(force, np.float64)[active]
    total = np.maximum(force[:, 0], 0.0).sum() if len(force) else 0.0
    if total <= 1e-3:
        return 0.0
    net = sum(f.T @ v for f, v in zip(frame, force))
    return float(np.clip(1.0 - np.linalg.norm(net) / total, 0.0, 1.0))


def test_squeeze_ratio_matches_reference_on_random_contacts():
    rng = np.random.default_rng(7)
    fn = jax.jit(jax.vmap(squeeze_ratio))
    batch, slots = 64, 8
    frames = Rotation.random(batch * slots, random_state=3).as_matrix().reshape(batch, slots, 3, 3)
    forces = np.concatenate(
        [rng.uniform(0, 20, (batch, slots, 1)), rng.normal(0, 3, (batch, slots, 2))], -1
    )
    active = rng.random((batch, slots)) < 0.6
    frames_stale = np.where(active[..., None, None], frames, np.nan)  # stale slots must not leak
    forces_stale = np.where(active[..., None], forces, np.nan)
    got = np.asarray(
        fn(
            jnp.asarray(frames_stale, jnp.float32),
            jnp.asarray(forces_stale, jnp.float32),
            jnp.asarray(active),
        )
    )
    want = np.array([squeeze_reference(frames[b], forces[b], active[b]) for b in range(batch)])
    np.testing.assert_allclose(got, want, atol=2e-5)
    assert 0.05 < want.mean() < 0.95  # the random sets cover a range, not one saturated end


def test_squeeze_ratio_physical_cases():
    x, y, z = np.eye(3)
    frames = jnp.asarray(
        np.stack([np.stack([x, y, z]), np.stack([-x, z, y]), np.stack([-z, x, y])]), jnp.float32
    )
    act = lambda *k: jnp.asarray([i in k for i in range(3)])
    f = lambda *rows: jnp.asarray(rows, jnp.float32)
    # two fingers pressing opposite faces equally: all force cancels
    assert float(
        squeeze_ratio(frames, f((5, 0, 0), (5, 0, 0), (0, 0, 0)), act(0, 1))
    ) == pytest.approx(1.0)
    # one contact pushing (a hand pressing the cube down onto the table): nothing cancels
    assert float(
        squeeze_ratio(frames, f((0, 0, 0), (0, 0, 0), (8, 0, 0)), act(2))
    ) == pytest.approx(0.0)
    # unbalanced pair: 1 - |5 - 3| / 8
    assert float(
        squeeze_ratio(frames, f((5, 0, 0), (3, 0, 0), (0, 0, 0)), act(0, 1))
    ) == pytest.approx(0.75)
    # touching without force, or no contact at all: 0
    assert float(squeeze_ratio(frames, f((0, 0, 0), (0, 0, 0), (0, 0, 0)), act(0, 1))) == 0.0
    assert float(squeeze_ratio(frames, f((5, 0, 0), (5, 0, 0), (0, 0, 0)), act())) == 0.0


def test_no_contact_quality_is_grasp_quality_of_no_active_contact():
    from pghrl_jax.grasp_quality import no_contact_quality

    rng = np.random.default_rng(3)
    pos, frame = rng.normal(size=(7, 3)), np.stack([np.eye(3)] * 7)
    ref = grasp_quality(pos, frame, np.zeros(7, bool), np.zeros(3), 0.03)
    fast = no_contact_quality()
    for field in (
        "n_contacts",
        "rank",
        "nullspace_dim",
        "graspable",
        "q_vew",
        "sigma",
        "sigma_min",
        "sigma_max",
        "isotropy",
    ):
        a, b = np.asarray(getattr(ref, field)), np.asarray(getattr(fast, field))
        assert a.dtype == b.dtype and np.array_equal(a, b), field
