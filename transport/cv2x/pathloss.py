"""Path loss: WINNER+ B1 (as in msepulcre/C-V2X ``get_PL_SH.m``) and the paper's generic model."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

SPEED_OF_LIGHT_MPS = 3e8
"""As in the reference code (not 299 792 458), so the breakpoint matches it exactly."""
MIN_DISTANCE_M = 3.0


def breakpoint_distance_m(carrier_hz: float, tx_height_m: float, rx_height_m: float) -> float:
    """WINNER+ B1 breakpoint ``4 h_t h_r f_c / c`` (177.3 m at 5.91 GHz and 1.5 m antennas)."""
    return 4.0 * tx_height_m * rx_height_m * carrier_hz / SPEED_OF_LIGHT_MPS


def winner_b1_pathloss_db(
    distance_m: ArrayLike,
    carrier_hz: float = 5.91e9,
    tx_height_m: float = 1.5,
    rx_height_m: float = 1.5,
) -> NDArray[np.float64]:
    """WINNER+ B1 LOS path loss, never below free space; distances under 3 m clamp to 3 m.

    Below the breakpoint ``22.7 log10 d + 27 + 20 log10(f/GHz)``, above it
    ``40 log10 d + 7.56 - 17.3 log10 h_t - 17.3 log10 h_r + 2.7 log10(f/GHz)``, and at least
    ``20 log10 d + 46.4 + 20 log10(f / 5 GHz)``.
    """
    d = np.maximum(np.abs(np.asarray(distance_m, dtype=np.float64)), MIN_DISTANCE_M)
    f_ghz = carrier_hz / 1e9
    log_d = np.log10(d)
    near = 22.7 * log_d + 27.0 + 20.0 * np.log10(f_ghz)
    far = (
        40.0 * log_d
        + 7.56
        - 17.3 * np.log10(tx_height_m)
        - 17.3 * np.log10(rx_height_m)
        + 2.7 * np.log10(f_ghz)
    )
    pl = np.where(d < breakpoint_distance_m(carrier_hz, tx_height_m, rx_height_m), near, far)
    free_space = 20.0 * log_d + 46.4 + 20.0 * np.log10(f_ghz / 5.0)
    return np.maximum(pl, free_space)


def generic_pathloss_db(
    distance_m: ArrayLike, exponent: float = 3.0, l0_db: float = 47.87
) -> NDArray[np.float64]:
    """The paper's ``PL(d) = 10 log10(d^gamma) + L0`` (shadowing added separately), d >= 1 m."""
    d = np.maximum(np.abs(np.asarray(distance_m, dtype=np.float64)), 1.0)
    return 10.0 * exponent * np.log10(d) + l0_db


def sample_shadowing_db(
    rng: np.random.Generator, shape: int | tuple[int, ...], sigma_db: float = 3.0
) -> NDArray[np.float64]:
    """Log-normal shadowing: zero-mean Gaussian in dB with standard deviation ``sigma_db``."""
    return rng.normal(0.0, sigma_db, size=shape)
