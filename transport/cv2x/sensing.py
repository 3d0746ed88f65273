"""Sensing error delta_SEN (exact erf or the paper's truncated series) and half duplex."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import erf


def erf_taylor(x: ArrayLike, terms: int = 1) -> NDArray[np.float64]:
    """Maclaurin series of erf truncated to ``terms`` terms, clipped to [-1, 1].

    ``erf x = 2/sqrt(pi) sum_n (-1)^n x^(2n+1) / (n! (2n+1))``; the paper keeps the first term,
    ``2 x / sqrt(pi)``, which is accurate only for |x| << 1 (it reaches 1 at x = 0.886).
    """
    xv = np.asarray(x, dtype=np.float64)
    total = np.zeros_like(xv)
    for n in range(terms):
        total = total + (-1.0) ** n * xv ** (2 * n + 1) / (math.factorial(n) * (2 * n + 1))
    return np.clip(2.0 / math.sqrt(math.pi) * total, -1.0, 1.0)


def sensing_error(
    tx_power_dbm: ArrayLike,
    pathloss_db: ArrayLike,
    sensing_threshold_dbm: float = -90.5,
    sigma_db: float = 3.0,
    shadowing_db: ArrayLike = 0.0,
    method: str = "exact",
    taylor_terms: int = 1,
) -> NDArray[np.float64]:
    """``delta_SEN = 1/2 (1 - erf((P_tx - PL - SH - P_SEN) / (sigma sqrt 2)))``.

    Args:
        tx_power_dbm: transmit power.
        pathloss_db: mean path loss.
        sensing_threshold_dbm: P_SEN.
        sigma_db: shadowing standard deviation.
        shadowing_db: a realised shadowing SH, as the paper writes it (0: average over it).
        method: "exact" (scipy erf) or "taylor" (``erf_taylor`` with ``taylor_terms``).
        taylor_terms: series terms for "taylor".
    """
    margin_db = (
        np.asarray(tx_power_dbm, dtype=np.float64)
        - np.asarray(pathloss_db, dtype=np.float64)
        - np.asarray(shadowing_db, dtype=np.float64)
        - sensing_threshold_dbm
    )
    arg = margin_db / (sigma_db * math.sqrt(2.0))
    e = erf(arg) if method == "exact" else erf_taylor(arg, taylor_terms)
    return 0.5 * (1.0 - e)


def half_duplex_error(packet_rate_hz: ArrayLike) -> NDArray[np.float64]:
    """``delta_HD = lambda / 1000``: the receiver transmits in the same 1 ms subframe."""
    return np.asarray(packet_rate_hz, dtype=np.float64) / 1000.0
