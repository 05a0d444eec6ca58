"""Grasp quality from padded hand-object contacts: grasp matrix, null space, ellipsoid volume,
Ferrari-Canny epsilon. Pure JAX, fixed shapes, jit- and vmap-able, float32-safe.

Conventions (docs/modelling.md, "Rewards"):

- Contact ``i`` has world point ``pos[i]`` and MuJoCo contact frame ``frame[i]`` whose *rows* are
  normal, tangent, tangent. ``R_i = frame[i].T`` has them as columns (contact -> world).
- Hard-finger (point contact with friction) model: ``G_i = [R_i ; S(p_i - c) R_i / L]``, a 6x3
  block; ``G = [G_1 ... G_m]`` is 6x3m. Dividing the torque rows by a characteristic length ``L``
  (the cube's half side) makes every measure size independent and unit consistent.
- Inactive slots hold stale geometry; they are replaced by zeros *before* any arithmetic (not
  multiplied by zero afterwards), so a NaN or huge value in a stale slot cannot leak out.
- Torque rows are built with elementwise cross products and dot products use
  ``Precision.HIGHEST``: on GPUs JAX's default matmul precision (TF32) has a relative error of about
  1e-3, which would blur the rank decisions made here.

Gradients: singular values (``singular_values_six``) have the JVP ``ds_i = u_i^T dG v_i``, which has
no ``1 / (s_i^2 - s_j^2)`` term, so it stays finite at repeated singular values (symmetric grasps)
and at zero ones. Where ``rank(G) < 6`` the volume is defined as exactly 0 and its gradient
is 0 (it is a non-smooth point of ``prod(sigma)``; the selected branch is the constant 0).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

HIGHEST = jax.lax.Precision.HIGHEST

#: Relative tolerance on singular values for ``rank(G)``: a value counts when it exceeds
#: ``DEFAULT_RANK_RTOL * sigma_max``. float32 SVD puts exactly-zero singular values of G near
#: 1e-7 * sigma_max, while real grasps of a cube have sigma_min / sigma_max around 0.1, so 1e-4 has
#: about three decades of margin on both sides.
DEFAULT_RANK_RTOL = 1e-4


@struct.dataclass
class GraspQuality:
    """Grasp measures of one contact set (leading batch axes allowed under vmap)."""

    n_contacts: jax.Array  # () int32, active contacts
    rank: jax.Array  # () int32, rank of G with tolerance rank_rtol * sigma_max
    nullspace_dim: jax.Array  # () int32, 3 * n_contacts - rank = dim N(G)
    graspable: jax.Array  # () bool, N(G) != {0} (paper eq. 1, 6)
    q_vew: jax.Array  # () sqrt(det(G G^T)) = prod of six singular values; 0 when rank < 6 (eq. 2)
    sigma: jax.Array  # (6,) singular values of G, descending, zero padded to six
    sigma_min: jax.Array  # () sigma[5]: distance from the nearest singular configuration
    sigma_max: jax.Array  # () sigma[0]
    isotropy: jax.Array  # () sigma_min / sigma_max in [0, 1]; 0 when no contact


def _masked_geometry(pos, frame, active, center):
    """Contact offsets ``p_i - c`` and frames with inactive slots replaced by zeros."""
    active = jnp.asarray(active, bool)
    dtype = jnp.result_type(pos, frame, center, jnp.float32)
    offset = jnp.where(active[:, None], jnp.asarray(pos, dtype) - jnp.asarray(center, dtype), 0)
    frame = jnp.where(active[:, None, None], jnp.asarray(frame, dtype), 0)
    return offset, frame, active


def grasp_matrix(pos, frame, active, center, length_scale) -> jax.Array:
    """The 6 x 3m grasp matrix ``G = [G_1 ... G_m]``, ``G_i = [R_i ; S(p_i - c) R_i / L]``.

    ``R_i = frame[i].T`` (columns normal, tangent, tangent). Column block ``i`` is the wrench on the
    object per unit force along each frame axis at contact ``i``; inactive slots give zero columns
    so the padded layout never changes the rank or the singular values.
    """
    offset, frame, _ = _masked_geometry(pos, frame, active, center)
    r = offset / jnp.asarray(length_scale, offset.dtype)
    force_rows = jnp.swapaxes(frame, -1, -2)  # (m, 3, 3): world components (rows) per axis (cols)
    # S(r) R = [r x R[:, 0], r x R[:, 1], r x R[:, 2]]: frame rows are the columns of R.
    torque_cols = jnp.cross(r[:, None, :], frame)  # (m, 3 axes, 3 world)
    torque_rows = jnp.swapaxes(torque_cols, -1, -2)
    blocks = jnp.concatenate([force_rows, torque_rows], axis=-2)  # (m, 6, 3)
    m = blocks.shape[0]
    return jnp.transpose(blocks, (1, 0, 2)).reshape(6, 3 * m)


def _householder_qr(a: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Thin QR of a tall ``(n, 6)`` matrix (``n >= 6``) by six Householder reflections.

    Written with elementwise ops so it fuses and batches on any backend; never differentiated
    (``singular_values_six`` has its own JVP). Zero columns are skipped, not divided by.
    """
    n = a.shape[0]
    rows = jnp.arange(n)
    reflectors = []
    for k in range(6):
        x = jnp.where(rows >= k, a[:, k], 0)
        norm_x = jnp.sqrt(jnp.sum(x * x))
        alpha = -jnp.where(x[k] >= 0, 1.0, -1.0).astype(a.dtype) * norm_x
        v = x - alpha * (rows == k).astype(a.dtype)
        norm_v = jnp.sqrt(jnp.sum(v * v))
        v = jnp.where(norm_v > 0, v / jnp.where(norm_v > 0, norm_v, 1), 0)
        a = _reflect(v, a)
        reflectors.append(v)
    q = jnp.eye(n, 6, dtype=a.dtype)
    for v in reversed(reflectors):
        q = _reflect(v, q)
    return q, jnp.triu(a[:6])


def _reflect(v: jax.Array, a: jax.Array) -> jax.Array:
    """``(I - 2 v v^T) a`` with elementwise products and sums (no matmul, so no TF32 on GPUs)."""
    return a - 2.0 * v[:, None] * jnp.sum(v[:, None] * a, axis=0)[None, :]


def _svd_via_qr(g: jax.Array, compute_uv: bool):
    """SVD of a 6 x n grasp matrix through the 6 x 6 factor of ``G^T = Q R``.

    ``G = R^T Q^T`` has the singular values of the 6 x 6 ``R^T``. Besides accuracy (a Householder
    QR is backward stable, unlike forming G G^T, which squares the condition number), this keeps
    the SVD at 6 x 6: on GPUs JAX's batched Jacobi SVD handles only matrices up to 32 x 32 and
    solves larger ones one by one, three orders of magnitude slower (docs/gpu.md, Throughput).
    """
    a = g.T
    if a.shape[0] < 6:  # fewer than two contact slots: zero rows change no singular value
        a = jnp.concatenate([a, jnp.zeros((6 - a.shape[0], 6), a.dtype)])
    q, r = _householder_qr(a)
    if not compute_uv:
        return jnp.linalg.svd(r.T, compute_uv=False)
    u, s, vt_r = jnp.linalg.svd(r.T, full_matrices=False)
    v = jnp.matmul(q, vt_r.T, precision=HIGHEST)[: g.shape[1]]  # right singular vectors, (n, 6)
    return s, u, v


@jax.custom_jvp
def singular_values_six(g: jax.Array) -> jax.Array:
    """The six singular values of a 6 x n matrix, descending (zero padded when n < 6).

    An SVD of 6 x 3 (one contact slot) returns three values; without padding the product of those
    three would be a nonzero "volume" although det(G G^T) = 0. The JVP is ``ds_i = u_i^T dG v_i``,
    which has no ``1 / (s_i^2 - s_j^2)`` term and no division by ``s_i``: finite at repeated and
    at zero singular values.
    """
    return _svd_via_qr(g, compute_uv=False)


@singular_values_six.defjvp
def _singular_values_six_jvp(primals, tangents):
    (g,), (dg,) = primals, tangents
    s, u, v = _svd_via_qr(g, compute_uv=True)
    ds = jnp.einsum("ik,ij,jk->k", u, dg, v, precision=HIGHEST)
    return s, ds


def no_contact_quality(dtype=jnp.float32) -> GraspQuality:
    """``grasp_quality`` of a contact set with no active contact (every field 0 / False), without
    the SVD: an env's reset, where nothing touches, needs no decomposition."""
    zero_i, zero_f = jnp.zeros((), jnp.int32), jnp.zeros((), dtype)
    return GraspQuality(
        n_contacts=zero_i,
        rank=zero_i,
        nullspace_dim=zero_i,
        graspable=jnp.zeros((), bool),
        q_vew=zero_f,
        sigma=jnp.zeros((6,), dtype),
        sigma_min=zero_f,
        sigma_max=zero_f,
        isotropy=zero_f,
    )


def grasp_quality(
    pos, frame, active, center, length_scale, rank_rtol: float = DEFAULT_RANK_RTOL
) -> GraspQuality:
    """All G-based measures of one contact set, from one SVD of G.

    ``graspable`` is ``3 * n_contacts - rank > 0``: one contact gives rank 3 and N(G) = {0}; two
    contacts give rank 5 and a one-dimensional squeeze null space (graspable, but ``q_vew = 0``);
    three non-collinear contacts give rank 6. With no active contact every field is 0 / False.
    So ``graspable`` is exactly "at least two active contacts", whatever their geometry.

    What ``q_vew`` measures: with orthonormal frames, ``G_i G_i^T`` does not depend on ``R_i``, and
    moving the reference point multiplies G by a unimodular matrix, so
    ``det(G G^T) = n^3 det(sum_i S(d_i) S(d_i)^T)`` with ``d_i`` the contact points relative to
    their own centroid, over L (tested). The volume depends only on how the contact points spread
    (zero for collinear or coincident points), not on the normals nor on ``center``; the sigma
    values and ``isotropy`` do depend on ``center``. Ferrari-Canny epsilon is the measure that sees
    normals and friction.
    """
    g = grasp_matrix(pos, frame, active, center, length_scale)
    sigma = singular_values_six(g)
    sigma_max = sigma[0]
    sigma_min = sigma[5]
    rank = jnp.sum((sigma > rank_rtol * sigma_max) & (sigma_max > 0)).astype(jnp.int32)
    n_contacts = jnp.sum(jnp.asarray(active, bool)).astype(jnp.int32)
    nullspace_dim = 3 * n_contacts - rank
    full_rank = rank >= 6
    # Masked with where: the unselected branch gets an exact zero cotangent, and the singular
    # values' JVP is finite everywhere, so no NaN can appear.
    q_vew = jnp.where(full_rank, jnp.prod(sigma), jnp.zeros((), sigma.dtype))
    safe_max = jnp.where(sigma_max > 0, sigma_max, jnp.ones((), sigma.dtype))
    isotropy = jnp.where(sigma_max > 0, sigma_min / safe_max, jnp.zeros((), sigma.dtype))
    return GraspQuality(
        n_contacts=n_contacts,
        rank=rank,
        nullspace_dim=nullspace_dim,
        graspable=nullspace_dim > 0,
        q_vew=q_vew,
        sigma=sigma,
        sigma_min=sigma_min,
        sigma_max=sigma_max,
        isotropy=isotropy,
    )


# --------------------------------------------------------------------------------------------
# Ferrari-Canny epsilon


@functools.cache
def _default_directions_np(num_random: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(num_random, 6))
    axes = np.concatenate([np.eye(6), -np.eye(6)])
    u = np.concatenate([axes, u / np.linalg.norm(u, axis=1, keepdims=True)])
    u.setflags(write=False)
    return u


def default_wrench_directions(num_random: int = 128, seed: int = 0) -> np.ndarray:
    """Fixed unit directions in R^6 that seed the epsilon search: the 12 signed axes plus
    ``num_random`` normalised Gaussian samples (deterministic, so results are reproducible)."""
    return _default_directions_np(num_random, seed)


def friction_pyramid_wrenches(
    pos, frame, active, center, length_scale, friction, num_edges: int = 8
):
    """Primitive wrenches of the linearised friction cones, ``(m * num_edges, 6)``, and their mask.

    Edge ``j`` of contact ``i`` is the force ``n_i + mu_i (cos a_j t1_i + sin a_j t2_i)`` with
    ``a_j = 2 pi j / num_edges``: unit normal component (the L1 / "sum of normal forces <= 1"
    convention of Ferrari and Canny), wrench ``[f ; (p_i - c) x f / L]``. Inactive rows are zero.
    """
    offset, frame, active = _masked_geometry(pos, frame, active, center)
    dtype = offset.dtype
    r = offset / jnp.asarray(length_scale, dtype)
    mu = jnp.broadcast_to(jnp.asarray(friction, dtype), active.shape)
    angle = 2.0 * np.pi * np.arange(num_edges) / num_edges
    cos_a = jnp.asarray(np.cos(angle), dtype)
    sin_a = jnp.asarray(np.sin(angle), dtype)
    normal, t1, t2 = frame[:, 0], frame[:, 1], frame[:, 2]
    force = normal[:, None, :] + mu[:, None, None] * (
        cos_a[None, :, None] * t1[:, None, :] + sin_a[None, :, None] * t2[:, None, :]
    )  # (m, k, 3)
    torque = jnp.cross(r[:, None, :], force)
    wrench = jnp.concatenate([force, torque], axis=-1).reshape(-1, 6)
    mask = jnp.repeat(active, num_edges)
    return jnp.where(mask[:, None], wrench, 0), mask


def ferrari_canny_epsilon(
    pos,
    frame,
    active,
    center,
    length_scale,
    friction,
    num_edges: int = 8,
    directions=None,
    num_starts: int = 16,
    num_steps: int = 64,
    polish_rounds: int = 3,
    rank_rtol: float = DEFAULT_RANK_RTOL,
) -> jax.Array:
    """Approximate Ferrari-Canny epsilon: ``min_{|u|=1} h(u)``, ``h(u) = max_w <u, w>``.

    ``h`` is the support function of the convex hull of the primitive wrenches
    (``friction_pyramid_wrenches``). When the origin is inside the hull (force closure) the minimum
    is the radius of the largest origin-centred ball inside it (the distance to the nearest facet);
    otherwise it is ``-dist(0, hull) <= 0``. Every candidate direction below is scored with the
    exact ``h``, so the result is an upper bound of the true value, up to float32 rounding.

    Why not plain sampling: the minimum over a fixed set of directions converges like the covering
    radius of the 5-sphere. Measured against scipy ConvexHull (float64) on random cube grasps, 256
    fixed directions give a median error of 0.27 for a median epsilon of 0.12 (200 % too high).
    So the fixed set (``directions``, default ``default_wrench_directions()``: 12 axes + 128 random)
    plus 12 data-dependent directions (the signed eigenvectors of ``W^T W``, which contain the exact
    minimiser ``h = 0`` of rank-deficient wrench sets, e.g. two contacts) only seed the search:

    1. ``num_starts`` best seeds take ``num_steps`` Riemannian subgradient steps on the sphere
       (subgradient of ``h`` = the maximising wrench), normalised step 0.3 decaying geometrically
       to 1e-3;
    2. ``polish_rounds`` times, each start is replaced by the best normal of the hyperplanes fitted
       (ridge least squares) through its 6, 7 and 8 most extreme wrenches: at a facet normal the
       facet's vertices are the extreme wrenches, so this lands exactly on the facet.

    Finally, when ``rank(G) < 6`` (singular values of G, same ``rank_rtol`` as ``grasp_quality``)
    the wrenches span less than R^6, no ball fits and the result is ``min(eps, 0)``. With no active
    contact the result is 0.

    Measured error (``tests/test_grasp_quality.py::test_ferrari_canny_matches_convex_hull``, float32
    against Qhull in float64; 200 random force-closure grasps on the faces of the 0.065 m cube,
    2..5 contacts, friction 0.3..1, 8 edges, length scale = half side, wrench units of a unit normal
    force; median exact epsilon 0.12): ``approx - exact`` is never negative (upper bound), median
    8e-5, 95th percentile 1.2e-2, maximum 1.9e-2; about half the grasps land within 1e-4 (on the
    facet). On 100 grasps that are not force closure: 95th percentile 7e-3 and maximum 1.6e-2
    above ``-dist(0, hull)``; grasps whose origin lies exactly on the hull's boundary (exact 0) may
    come out slightly positive (by less than that maximum). More effort buys accuracy roughly
    linearly in cost: ``num_starts=16, num_steps=128``: p95 2e-3, max 2e-2;
    ``num_starts=32, num_steps=256``: p95 3e-4, max 1e-3 (about 7x the default cost).

    Cost: about ``num_starts * (num_steps + 3 * polish_rounds) * m * num_edges * 6`` multiply-adds
    per grasp; it is a metric for evaluation, not part of any reward. Not meant to be
    differentiated (piecewise linear, argmax-based).
    """
    wrench, mask = friction_pyramid_wrenches(
        pos, frame, active, center, length_scale, friction, num_edges
    )
    dtype = wrench.dtype
    neg_inf = jnp.asarray(-jnp.inf, dtype)

    def support(u):  # (..., 6) -> (...,)
        s = jnp.einsum("...d,wd->...w", u, wrench, precision=HIGHEST)
        return jnp.max(jnp.where(mask, s, neg_inf), axis=-1)

    def normalise(u):
        norm = jnp.linalg.norm(u, axis=-1, keepdims=True)
        return u / jnp.where(norm > 0, norm, 1)

    # Seeds: fixed directions + signed eigenvectors of W^T W.
    if directions is None:
        directions = default_wrench_directions()
    fixed = jnp.asarray(directions, dtype)
    _, eigvec = jnp.linalg.eigh(jnp.einsum("wi,wj->ij", wrench, wrench, precision=HIGHEST))
    seeds = jnp.concatenate([fixed, eigvec.T, -eigvec.T], axis=0)
    seed_h = support(seeds)
    best = jnp.min(seed_h)
    k = min(num_starts, seeds.shape[0])
    _, start_idx = jax.lax.top_k(-seed_h, k)
    u0 = seeds[start_idx]

    eta0, eta_end = 0.3, 1e-3
    decay = (eta_end / eta0) ** (1.0 / max(num_steps, 1))

    def subgradient_step(t, carry):
        u, best = carry
        s = jnp.einsum("kd,wd->kw", u, wrench, precision=HIGHEST)
        s = jnp.where(mask, s, neg_inf)
        best = jnp.minimum(best, jnp.min(jnp.max(s, axis=-1)))  # h(u) of the iterate, scored once
        g = wrench[jnp.argmax(s, axis=-1)]
        g = g - jnp.sum(g * u, axis=-1, keepdims=True) * u
        eta = eta0 * decay ** t.astype(dtype)
        return normalise(u - eta * normalise(g)), best

    u, best = jax.lax.fori_loop(0, num_steps, subgradient_step, (u0, best))
    best = jnp.minimum(best, jnp.min(support(u)))

    n_fit = 8
    fit_sizes = (6, 7, 8)
    fit_masks = jnp.asarray(np.arange(n_fit)[None, :] < np.asarray(fit_sizes)[:, None], dtype)
    eye = jnp.eye(6, dtype=dtype)

    def polish(_, carry):
        u, best = carry
        s = jnp.einsum("kd,wd->kw", u, wrench, precision=HIGHEST)
        _, top = jax.lax.top_k(jnp.where(mask, s, neg_inf), min(n_fit, wrench.shape[0]))
        a = wrench[top]  # (k, n_fit, 6)
        if a.shape[1] < n_fit:
            a = jnp.pad(a, ((0, 0), (0, n_fit - a.shape[1]), (0, 0)))
        aw = a[:, None] * fit_masks[None, :, :, None]  # (k, fits, n_fit, 6)
        gram = jnp.einsum("kfni,kfnj->kfij", aw, aw, precision=HIGHEST)
        ridge = 1e-6 * jnp.trace(gram, axis1=-2, axis2=-1)[..., None, None] + 1e-12
        rhs = jnp.sum(aw, axis=-2)  # A^T 1
        normal = jnp.linalg.solve(gram + ridge * eye, rhs[..., None])[..., 0]
        normal = normalise(normal)
        finite = jnp.all(jnp.isfinite(normal), axis=-1, keepdims=True)
        normal = jnp.where(finite, normal, u[:, None])
        h_fit = support(normal)  # (k, fits)
        pick = jnp.argmin(h_fit, axis=-1)
        u_new = jnp.take_along_axis(normal, pick[:, None, None], axis=1)[:, 0]
        improved = jnp.min(h_fit, axis=-1) < support(u)
        u = jnp.where(improved[:, None], u_new, u)
        return u, jnp.minimum(best, jnp.min(h_fit))

    u, best = jax.lax.fori_loop(0, polish_rounds, polish, (u, best))

    sigma = singular_values_six(grasp_matrix(pos, frame, active, center, length_scale))
    rank = jnp.sum((sigma > rank_rtol * sigma[0]) & (sigma[0] > 0))
    eps = jnp.where(rank < 6, jnp.minimum(best, 0), best)
    return jnp.where(jnp.any(mask), eps, jnp.zeros((), dtype))


def squeeze_ratio(
    frame: jax.Array, force: jax.Array, active: jax.Array, min_total: float = 1e-3
) -> jax.Array:
    """How much of the hand's contact force squeezes the object instead of pushing it.

    ``1 - |sum_i f_i| / sum_i f_n,i`` with ``f_i = frame[i].T @ force[i]`` the world force of
    contact ``i`` on the object and ``f_n,i`` its normal component: 1 when the contact forces
    cancel (fingers opposing each other around the object), 0 when they all push one way (a hand
    pressing the object onto the table). Q_vew cannot tell these apart: it sees only where the
    contacts are. Inactive slots count as zero force; below ``min_total`` newtons of normal force
    there is no grasp to speak of and the ratio is 0.
    """
    keep = active[:, None]
    f_contact = jnp.where(keep, force, 0.0)
    fr = jnp.where(keep[:, :, None], frame, 0.0)
    world = jnp.sum(fr * f_contact[:, :, None], axis=(0, 1))  # sum_i frame_i^T f_i
    total = jnp.sum(jnp.maximum(f_contact[:, 0], 0.0))
    ratio = 1.0 - jnp.linalg.norm(world) / jnp.maximum(total, min_total)
    return jnp.where(total > min_total, jnp.clip(ratio, 0.0, 1.0), 0.0)
