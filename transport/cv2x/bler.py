"""Block error rate vs SINR and its average over the shadowed SNR / SINR (delta_PRO, p_SINR).

The curves are the ones msepulcre/C-V2X ``get_BLER.m`` takes from 3GPP R1-160284 (DMRS
enhancement of V2V, 190-byte packets, relative speed 280 km/h), linearly interpolated, 1 below
the first point and 1e-4 above 20 dB.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from transport.units import dbm_to_mw, mw_to_dbm

BLER_CURVES: dict[int, tuple[tuple[float, ...], tuple[float, ...]]] = {
    # coding 1: QPSK r = 0.7 (190 B over 10 RBs, 4 subchannels)
    1: (
        (0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 20 + 1e-6),
        (1, 0.9, 0.7, 0.4, 0.13, 0.045, 0.017, 0.007, 1e-3, 1e-3, 1e-3, 1e-4),
    ),
    # coding 2: QPSK r = 0.5 (190 B over 12 RBs, 2 subchannels)
    2: (
        (-2, 0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 20 + 1e-6),
        (1, 0.9, 0.7, 0.3, 0.09, 0.02, 0.002, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-4),
    ),
}

_QUAD_POINTS = 160
_QUAD_SPAN_SIGMA = 6.0


def bler(sinr_db: ArrayLike, coding: int = 1) -> NDArray[np.float64]:
    """Block error rate at ``sinr_db`` for BLER curve ``coding``."""
    x, y = BLER_CURVES[coding]
    return np.interp(np.asarray(sinr_db, dtype=np.float64), x, y)


def _truncated_normal_nodes(
    mean_dbm: NDArray[np.float64], sigma_db: float, floor_dbm: float, points: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Nodes (dBm) and weights of N(mean, sigma) conditioned on >= floor, along a last axis."""
    z_floor = (floor_dbm - mean_dbm) / sigma_db
    lo = np.maximum(z_floor, -_QUAD_SPAN_SIGMA)
    hi = np.maximum(_QUAD_SPAN_SIGMA, lo + 4.0)
    u = (np.arange(points) + 0.5) / points
    z = lo[..., None] + (hi - lo)[..., None] * u
    logw = -0.5 * (z**2 - lo[..., None] ** 2)  # relative to the lowest node: no underflow
    w = np.exp(logw - logw.max(axis=-1, keepdims=True))
    w /= w.sum(axis=-1, keepdims=True)
    return mean_dbm[..., None] + sigma_db * z, w


def propagation_error(
    mean_rx_dbm: ArrayLike,
    noise_dbm: float,
    sensing_threshold_dbm: float = -90.5,
    sigma_db: float = 3.0,
    coding: int = 1,
) -> NDArray[np.float64]:
    """delta_PRO: the BLER averaged over the SNR of packets received above P_SEN (GM eq. 13)."""
    mean = np.asarray(mean_rx_dbm, dtype=np.float64)
    rx, w = _truncated_normal_nodes(mean, sigma_db, sensing_threshold_dbm, _QUAD_POINTS)
    return np.sum(w * bler(rx - noise_dbm, coding), axis=-1)


def interference_bler(
    mean_rx_dbm: ArrayLike,
    mean_interference_dbm: ArrayLike,
    noise_dbm: float,
    sensing_threshold_dbm: float = -90.5,
    sigma_db: float = 3.0,
    coding: int = 1,
    points: int = 40,
) -> NDArray[np.float64]:
    """p_SINR: the BLER averaged over signal (>= P_SEN) and one shadowed interferer (GM eq. 17).

    Broadcasts ``mean_rx_dbm`` against ``mean_interference_dbm``.
    """
    mr, mi = np.broadcast_arrays(
        np.asarray(mean_rx_dbm, dtype=np.float64), np.asarray(mean_interference_dbm, float)
    )
    rx, wr = _truncated_normal_nodes(mr, sigma_db, sensing_threshold_dbm, points)
    z = np.linspace(-_QUAD_SPAN_SIGMA, _QUAD_SPAN_SIGMA, points)
    wi = np.exp(-0.5 * z**2)
    wi /= wi.sum()
    interf_mw = dbm_to_mw(mi[..., None] + sigma_db * z) + dbm_to_mw(noise_dbm)
    sinr = rx[..., :, None] - mw_to_dbm(interf_mw)[..., None, :]
    return np.einsum(
        "...i,...j,...ij->...", wr, np.broadcast_to(wi, interf_mw.shape), bler(sinr, coding)
    )
