"""The paper's traffic model: Poisson point process positions and truncated-Gaussian speeds."""

from __future__ import annotations

import numpy as np

from mavsim.scene.schema import SpeedDistribution


def sample_ppp_positions(
    rng: np.random.Generator, density_per_m: float, a_m: float, b_m: float, min_gap_m: float = 0.0
) -> np.ndarray:
    """Points of a 1-D PPP of rate ``density_per_m`` on [a, b] via exponential gaps.

    With ``min_gap_m > 0`` every gap is ``min_gap + Exp`` with the exponential mean reduced so
    that the mean gap stays ``1 / density`` (a hard-core variant that avoids overlaps).
    """
    if density_per_m <= 0 or b_m <= a_m:
        return np.empty(0)
    mean_gap = 1.0 / density_per_m
    if min_gap_m >= mean_gap:
        raise ValueError(f"min_gap_m {min_gap_m} must be below the mean gap {mean_gap:.2f} m")
    exp_mean = mean_gap - min_gap_m
    # draw in blocks: expected count plus a generous margin, extended while short
    n_guess = int((b_m - a_m) / mean_gap * 1.5) + 16
    out: list[np.ndarray] = []
    pos = a_m
    while pos <= b_m:
        gaps = min_gap_m + rng.exponential(exp_mean, n_guess)
        pts = pos + np.cumsum(gaps)
        out.append(pts)
        pos = float(pts[-1])
    pts = np.concatenate(out)
    return pts[pts <= b_m]


def sample_speeds_mps(rng: np.random.Generator, spec: SpeedDistribution, n: int) -> np.ndarray:
    """``n`` speeds from N(mean, std^2) truncated to [min, max], in m/s."""
    if n == 0:
        return np.empty(0)
    lo, hi = spec.min_mps, spec.max_mps
    if spec.std_mps == 0 or lo == hi:
        return np.full(n, float(np.clip(spec.mean_mps, lo, hi)))
    from scipy.stats import truncnorm  # imported here: scipy.stats costs ~1 s at CLI start-up

    a = (lo - spec.mean_mps) / spec.std_mps
    b = (hi - spec.mean_mps) / spec.std_mps
    v = truncnorm.rvs(a, b, loc=spec.mean_mps, scale=spec.std_mps, size=n, random_state=rng)
    return np.clip(np.asarray(v, dtype=float), lo, hi)


def truncnorm_mean_mps(spec: SpeedDistribution) -> float:
    """Analytical mean of the truncated speed distribution in m/s."""
    if spec.std_mps == 0 or spec.min_mps == spec.max_mps:
        return float(np.clip(spec.mean_mps, spec.min_mps, spec.max_mps))
    from scipy.stats import truncnorm

    a = (spec.min_mps - spec.mean_mps) / spec.std_mps
    b = (spec.max_mps - spec.mean_mps) / spec.std_mps
    return float(truncnorm.mean(a, b, loc=spec.mean_mps, scale=spec.std_mps))
