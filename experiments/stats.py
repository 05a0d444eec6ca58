"""Statistics for the reward-variant sweep: significance tests, seed-level summaries, learning speed.

Pure numpy/scipy on plain Python data; nothing here imports jax or the rest of ``pghrl_jax``, so the
tables can be rebuilt on any machine from saved results.

Data this module works with
---------------------------
* **Per-episode arrays**: 1-D float arrays, one value per evaluation episode (``success`` 0/1,
  ``task_error``, ``q_vew`` ...). ``q_vew`` is NaN for episodes that never grasped; every statistic
  here is NaN-aware (NaNs are dropped, and the count ``n`` says how many values were left), because
  "no grasp" is not a grasp quality of zero and must not drag the mean down silently.
* **Per-seed lists**: a list with one per-episode array per training seed. Two levels of spread
  matter and are kept apart:
  - across **episodes** (how consistent one policy is), and
  - across **seeds** (how reproducible training is). The headline mean is the mean of the per-seed
    means, so every seed weighs the same whatever its episode count, and its spread is the sample
    standard deviation (ddof=1) of the per-seed means; with one seed that spread is undefined (NaN).
* **Learning-curve histories**: a list of dict rows, each with ``"env_steps"`` and ``"wall_s"`` and
  metric keys such as ``"train/episode_return"`` or ``"eval/success"`` (a fraction in [0, 1]). Rows
  may lack a metric (evaluation runs less often than training logs); such rows are skipped for that
  metric.

Tests (the paper's section IV.B / Tables IV-V)
----------------------------------------------
* One-way ANOVA (``scipy.stats.f_oneway``, as MATLAB's ``anova1`` the paper used) on per-episode
  values pooled over seeds. Pooling episodes treats them as independent although episodes of one seed
  share a policy, so it overstates significance when seeds differ; :func:`anova_p` on the per-seed
  means is the conservative check and the report shows both.
* N-1 chi-square test on success counts (Campbell 2007, Richardson 2011: the paper's ref. [28]):
  ``chi2 = (N-1)/N * Pearson chi2`` of the 2x2 table (no Yates correction), p from chi2 with 1 dof.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import stats as _sps

__all__ = [
    "finite",
    "anova",
    "anova_p",
    "n1_chi_square",
    "episode_stats",
    "seed_stats",
    "success_counts",
    "curve_points",
    "first_crossing",
    "mean_first_crossing",
    "curve_mean_std",
]


def finite(values: Any) -> np.ndarray:
    """``values`` as a flat float array with NaN and +-inf removed (the "nan-aware" rule of this module)."""
    arr = np.asarray(values, dtype=float).ravel()
    return arr[np.isfinite(arr)]


# --------------------------------------------------------------------------------------------------
# Significance tests
# --------------------------------------------------------------------------------------------------


def anova(*groups: Any) -> tuple[float, float]:
    """One-way ANOVA ``(F, p)`` over two or more groups of values, NaNs dropped first.

    Degenerate inputs get a defined answer instead of scipy's warnings:

    * fewer than 2 groups with data, or no within-group degrees of freedom (total count <= number of
      groups): ``(nan, nan)`` -- nothing can be concluded;
    * identical group means give ``(0, 1)`` (no difference at all), with or without spread;
    * zero spread inside every group and different means give ``(inf, 0)`` (a difference with no noise).
    """
    cleaned = [finite(g) for g in groups]
    cleaned = [g for g in cleaned if g.size > 0]
    if len(cleaned) < 2:
        return math.nan, math.nan
    n_total = sum(g.size for g in cleaned)
    if n_total <= len(cleaned):
        return math.nan, math.nan
    within = sum(float(np.sum((g - g.mean()) ** 2)) for g in cleaned)
    means = np.array([g.mean() for g in cleaned])
    scale = max(1.0, float(np.max(np.abs(means))))
    if float(np.ptp(means)) <= 1e-12 * scale:
        # Identical group means: F = 0, p = 1 (scipy's rounding gives F ~ -1e-31 and p = NaN).
        return 0.0, 1.0
    if within <= 0.0:
        return math.inf, 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = _sps.f_oneway(*cleaned)
    return float(res.statistic), float(res.pvalue)


def anova_p(a: Any, b: Any, *more_groups: Any) -> float:
    """p-value of a one-way ANOVA between ``a`` and ``b`` (and any further groups); NaN-aware.

    For two groups this equals the two-sided pooled-variance t-test; the paper (Table IV) reports it
    for PG-H-RL vs each baseline on per-episode height error, distance to the object centre and Q_vew.
    """
    return anova(a, b, *more_groups)[1]


def n1_chi_square(success_a: int, n_a: int, success_b: int, n_b: int) -> tuple[float, float]:
    """N-1 chi-square test of two success proportions: returns ``(chi2, p)``.

    The 2x2 table is ``[[success_a, n_a - success_a], [success_b, n_b - success_b]]`` with total
    ``N = n_a + n_b``; ``chi2 = (N - 1) / N * Pearson chi2 = (N - 1) (ad - bc)^2 / (r1 r2 c1 c2)``
    (no Yates continuity correction) and ``p = P(chi2_1dof > chi2)``. The N-1 form is the one that
    stays accurate for small expected counts (Campbell 2007), which is why the paper chose it.

    A table with an empty column (both groups all-success or both all-fail) has no evidence of a
    difference: ``(0.0, 1.0)``, computed without dividing by zero. An empty group (``n_a == 0`` or
    ``n_b == 0``) cannot be compared: ``(nan, nan)``.
    """
    sa, na, sb, nb = (int(round(float(v))) for v in (success_a, n_a, success_b, n_b))
    for s, n, name in ((sa, na, "a"), (sb, nb, "b")):
        if n < 0 or s < 0 or s > n:
            raise ValueError(f"group {name}: need 0 <= successes <= n, got successes={s}, n={n}")
    if na == 0 or nb == 0:
        return math.nan, math.nan
    fa, fb = na - sa, nb - sb
    total = na + nb
    col_success, col_fail = sa + sb, fa + fb
    if col_success == 0 or col_fail == 0:
        return 0.0, 1.0
    # Python ints: exact numerator even for large counts.
    numerator = (total - 1) * (sa * fb - fa * sb) ** 2
    denominator = na * nb * col_success * col_fail
    chi2 = numerator / denominator
    p = float(_sps.chi2.sf(chi2, df=1))
    return float(chi2), p


# --------------------------------------------------------------------------------------------------
# Summaries over episodes and over seeds
# --------------------------------------------------------------------------------------------------


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value of paired binary outcomes from the discordant counts (a
    success only under A, only under B): a binomial test of only_a in only_a + only_b at 1/2."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"discordant counts must be >= 0, got {only_a}, {only_b}")
    n = only_a + only_b
    if n == 0:
        return 1.0
    return float(_sps.binomtest(only_a, n, 0.5).pvalue)


def episode_stats(values: Any) -> dict[str, float | int]:
    """Mean, sample std (ddof=1) and count over one set of episodes, NaNs dropped.

    ``n`` is the count of finite values, ``n_nan`` how many were dropped (for ``q_vew``: episodes
    without a grasp). Empty input gives NaN mean/std; a single value gives std NaN.
    """
    arr = np.asarray(values, dtype=float).ravel()
    vals = arr[np.isfinite(arr)]
    n = int(vals.size)
    return {
        "mean": float(vals.mean()) if n else math.nan,
        "std": float(vals.std(ddof=1)) if n > 1 else math.nan,
        "n": n,
        "n_nan": int(arr.size - n),
    }


def seed_stats(per_seed_values: Sequence[Any]) -> dict[str, float | int]:
    """Summary of one metric over training seeds, each seed given as its per-episode values.

    Returns
      ``mean``          mean of the per-seed means (each seed weighs the same),
      ``std_seeds``     sample std (ddof=1) of the per-seed means (NaN with < 2 seeds),
      ``std_episodes``  sample std over all pooled finite episode values,
      ``pooled_mean``   mean over all pooled finite episode values (equals ``mean`` when every seed
                        has the same number of finite values),
      ``n_seeds``       seeds with at least one finite value (seeds with none are left out),
      ``n_seeds_total`` seeds given,
      ``n_episodes``    finite values pooled over seeds, ``n_nan`` values dropped.
    """
    per_seed = [np.asarray(v, dtype=float).ravel() for v in per_seed_values]
    finite_per_seed = [v[np.isfinite(v)] for v in per_seed]
    seed_means = np.array([v.mean() for v in finite_per_seed if v.size > 0])
    pooled = np.concatenate(finite_per_seed) if finite_per_seed else np.zeros(0)
    n_seeds = int(seed_means.size)
    return {
        "mean": float(seed_means.mean()) if n_seeds else math.nan,
        "std_seeds": float(seed_means.std(ddof=1)) if n_seeds > 1 else math.nan,
        "std_episodes": float(pooled.std(ddof=1)) if pooled.size > 1 else math.nan,
        "pooled_mean": float(pooled.mean()) if pooled.size else math.nan,
        "n_seeds": n_seeds,
        "n_seeds_total": len(per_seed),
        "n_episodes": int(pooled.size),
        "n_nan": int(sum(v.size for v in per_seed) - pooled.size),
        "seed_means": [float(m) for m in seed_means],
    }


def success_counts(per_seed_success: Sequence[Any]) -> tuple[int, int]:
    """Pooled ``(successes, episodes)`` over seeds from 0/1 per-episode arrays (NaNs dropped)."""
    vals = [finite(v) for v in per_seed_success]
    pooled = np.concatenate(vals) if vals else np.zeros(0)
    return int(np.round(pooled.sum())), int(pooled.size)


# --------------------------------------------------------------------------------------------------
# Learning curves
# --------------------------------------------------------------------------------------------------


def curve_points(
    history: Sequence[Mapping[str, Any]], x_key: str, y_key: str
) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` arrays of one learning curve, rows lacking either key or with non-finite values
    skipped, sorted by x (stable, so logging order breaks ties)."""
    xs, ys = [], []
    for row in history:
        if x_key not in row or y_key not in row:
            continue
        try:
            x, y = float(row[x_key]), float(row[y_key])
        except (TypeError, ValueError):
            continue
        if math.isfinite(x) and math.isfinite(y):
            xs.append(x)
            ys.append(y)
    x_arr, y_arr = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    order = np.argsort(x_arr, kind="stable")
    return x_arr[order], y_arr[order]


def first_crossing(
    history: Sequence[Mapping[str, Any]],
    threshold: float,
    metric: str = "eval/success",
    x_keys: Sequence[str] = ("env_steps", "wall_s"),
) -> dict[str, float | None]:
    """Where one learning curve first reaches ``metric >= threshold``.

    Returns ``{x_key: value}`` for each of ``x_keys`` read from the first logged row (in env-step
    order) that reaches the threshold, or ``None`` for every key when the curve never does. No
    interpolation between evaluation points: the answer is the first evaluation that showed the
    level, i.e. an upper bound on when it was learnt, with a resolution of the evaluation interval.
    """
    rows = []
    for row in history:
        try:
            y = float(row[metric])
        except (KeyError, TypeError, ValueError):
            continue
        if math.isfinite(y):
            rows.append(row)
    order_key = x_keys[0] if x_keys else "env_steps"
    rows.sort(key=lambda r: float(r.get(order_key, math.inf)))
    for row in rows:
        if float(row[metric]) >= threshold:
            out: dict[str, float | None] = {}
            for key in x_keys:
                val = row.get(key)
                out[key] = float(val) if val is not None and math.isfinite(float(val)) else None
            return out
    return {key: None for key in x_keys}


def mean_first_crossing(
    histories: Sequence[Sequence[Mapping[str, Any]]],
    threshold: float,
    metric: str = "eval/success",
    x_keys: Sequence[str] = ("env_steps", "wall_s"),
) -> dict[str, dict[str, Any]]:
    """:func:`first_crossing` for each seed's history, summarised per x key.

    For each key returns ``{"mean", "std", "n_reached", "n_seeds", "per_seed"}``. ``mean``/``std``
    are over the seeds that reached the threshold only (``None`` when none did), so they must be read
    together with ``n_reached / n_seeds``: when some seeds never got there the mean is optimistic
    (those seeds would have needed more than their whole run).
    """
    crossings = [first_crossing(h, threshold, metric, x_keys) for h in histories]
    out: dict[str, dict[str, Any]] = {}
    for key in x_keys:
        per_seed = [c[key] for c in crossings]
        reached = np.array([v for v in per_seed if v is not None], dtype=float)
        out[key] = {
            "mean": float(reached.mean()) if reached.size else None,
            "std": float(reached.std(ddof=1)) if reached.size > 1 else None,
            "n_reached": int(reached.size),
            "n_seeds": len(histories),
            "per_seed": per_seed,
        }
    return out


def curve_mean_std(
    histories: Sequence[Sequence[Mapping[str, Any]]],
    x_key: str,
    y_key: str,
    n_points: int = 200,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std across seeds of one learning curve on a common x grid.

    Each seed's curve is linearly interpolated onto ``n_points`` evenly spaced x values spanning the
    union of the seeds' x ranges; a seed contributes only inside its own range (no extrapolation), so
    a seed that ran shorter (typical for wall-clock x) drops out instead of being held flat. Returns
    ``(x, mean, std, n)`` where ``n`` counts contributing seeds per grid point and ``std`` (ddof=1)
    is NaN where fewer than 2 seeds contribute. Seeds with fewer than 1 point are ignored; with no
    data at all every array is empty.
    """
    curves = [curve_points(h, x_key, y_key) for h in histories]
    curves = [(x, y) for x, y in curves if x.size > 0]
    if not curves:
        empty = np.zeros(0)
        return empty, empty, empty, empty.astype(int)
    lo = min(float(x[0]) for x, _ in curves)
    hi = max(float(x[-1]) for x, _ in curves)
    grid = np.linspace(lo, hi, n_points) if hi > lo else np.array([lo])
    stacked = np.full((len(curves), grid.size), np.nan)
    for i, (x, y) in enumerate(curves):
        inside = (grid >= x[0]) & (grid <= x[-1])
        stacked[i, inside] = np.interp(grid[inside], x, y)
    count = np.sum(np.isfinite(stacked), axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(stacked, axis=0)
        std = np.where(count > 1, np.nanstd(stacked, axis=0, ddof=1), np.nan)
    mean = np.where(count > 0, mean, np.nan)
    return grid, mean, std, count
