"""Mean and 95 % confidence interval over seeds (Student t), paired differences, and the
median with a seeded percentile bootstrap interval for heavy-tailed data."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
CI_METHOD = "Student t, 95 %, over seeds (n - 1 degrees of freedom)"
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_METHOD = (
    f"median, 95 % percentile bootstrap ({BOOTSTRAP_RESAMPLES} resamples of the seeds, "
    "np.random.Generator seeded per table cell)"
)


def mean_ci(values: Iterable[float | None]) -> dict[str, Any]:
    """Mean, 95 % t half-width and count of the finite values (None and NaN are skipped).

    Args:
        values: one number per seed.

    Returns:
        ``{"mean", "ci95", "lo", "hi", "n"}``; ``ci95`` is None with fewer than two values and
        every entry is None with none.
    """
    x = np.array([float(v) for v in values if v is not None and math.isfinite(float(v))])
    n = int(x.size)
    if n == 0:
        return {"mean": None, "ci95": None, "lo": None, "hi": None, "n": 0}
    mean = float(x.mean())
    if n < 2:
        return {"mean": mean, "ci95": None, "lo": None, "hi": None, "n": n}
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return {"mean": mean, "ci95": half, "lo": mean - half, "hi": mean + half, "n": n}


def paired_diff_ci(a: list[float | None], b: list[float | None]) -> dict[str, Any]:
    """``mean_ci`` of a - b over the seeds where both are finite (paired by position)."""
    d = [
        float(x) - float(y)
        for x, y in zip(a, b, strict=True)
        if x is not None and y is not None and math.isfinite(x) and math.isfinite(y)
    ]
    return mean_ci(d)


def fmt_ci(block: dict[str, Any], spec: str = ".3f") -> str:
    """``0.412 ± 0.031`` (or ``0.412`` with one value, ``-`` with none)."""
    if block.get("mean") is None:
        return "-"
    if block.get("ci95") is None:
        return format(block["mean"], spec)
    return f"{format(block['mean'], spec)} ± {format(block['ci95'], spec)}"


def paired_test(a: list[float | None], b: list[float | None]) -> dict[str, Any]:
    """``paired_diff_ci(a, b)`` with the two-sided paired t-test's p-value (``p``; None with
    fewer than two pairs or no spread)."""
    out = paired_diff_ci(a, b)
    d = [
        float(x) - float(y)
        for x, y in zip(a, b, strict=True)
        if x is not None and y is not None and math.isfinite(x) and math.isfinite(y)
    ]
    p = None
    if len(d) >= 2 and float(np.std(d)) > 0:
        p = float(stats.ttest_1samp(d, 0.0).pvalue)
    elif len(d) >= 2:
        p = 0.0 if d[0] != 0 else 1.0
    return {**out, "p": p}


def holm(pvalues: dict[str, float | None]) -> dict[str, float | None]:
    """Holm-Bonferroni adjusted p-values over a family (None entries stay None): sort
    ascending, p_(i) * (m - i + 1), running maximum, capped at 1."""
    named = sorted(((p, k) for k, p in pvalues.items() if p is not None), key=lambda x: x[0])
    m = len(named)
    out: dict[str, float | None] = dict.fromkeys(pvalues)
    running = 0.0
    for i, (p, k) in enumerate(named):
        running = max(running, min(1.0, p * (m - i)))
        out[k] = running
    return out


def median_bootstrap(
    values: Iterable[float | None],
    rng: np.random.Generator,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> dict[str, Any]:
    """Median and its 95 % percentile-bootstrap interval over the finite values.

    Args:
        values: one number per seed (None, NaN and infinities are skipped and counted).
        rng: the caller's seeded generator (the resampling draws only from it).
        resamples: bootstrap resamples.

    Returns:
        ``{"median", "lo", "hi", "n", "n_nonfinite"}``; ``lo`` and ``hi`` are None with fewer
        than two values, every statistic None with none.
    """
    raw = [v for v in values if v is not None]
    x = np.array([float(v) for v in raw if math.isfinite(float(v))])
    n, bad = int(x.size), len(raw) - int(x.size)
    if n == 0:
        return {"median": None, "lo": None, "hi": None, "n": 0, "n_nonfinite": bad}
    med = float(np.median(x))
    if n < 2:
        return {"median": med, "lo": None, "hi": None, "n": n, "n_nonfinite": bad}
    meds = np.median(x[rng.integers(0, n, size=(resamples, n))], axis=1)
    lo, hi = np.percentile(meds, [50 * (1 - CONFIDENCE), 50 * (1 + CONFIDENCE)])
    return {"median": med, "lo": float(lo), "hi": float(hi), "n": n, "n_nonfinite": bad}


def fmt_median(block: dict[str, Any], spec: str = ".3g") -> str:
    """``0.412 [0.380, 0.470]`` (or ``0.412`` with one value, ``-`` with none)."""
    if block.get("median") is None:
        return "-"
    if block.get("lo") is None:
        return format(block["median"], spec)
    med, lo, hi = (format(block[k], spec) for k in ("median", "lo", "hi"))
    return f"{med} [{lo}, {hi}]"
