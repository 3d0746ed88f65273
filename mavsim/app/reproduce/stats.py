"""Mean and 95 % confidence interval over seeds (Student t), and paired differences."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
CI_METHOD = "Student t, 95 %, over seeds (n - 1 degrees of freedom)"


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
