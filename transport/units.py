"""The one place where decibels and linear power units are converted."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

THERMAL_NOISE_DBM_PER_HZ = -174.0
"""Thermal noise density kT at 290 K."""


def dbm_to_mw(power_dbm: ArrayLike) -> NDArray[np.float64]:
    """Power in dBm to milliwatts."""
    return np.power(10.0, np.asarray(power_dbm, dtype=np.float64) / 10.0)


def mw_to_dbm(power_mw: ArrayLike) -> NDArray[np.float64]:
    """Power in milliwatts to dBm (0 mW gives -inf)."""
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.asarray(power_mw, dtype=np.float64))


def dbm_to_w(power_dbm: ArrayLike) -> NDArray[np.float64]:
    """Power in dBm to watts."""
    return dbm_to_mw(power_dbm) / 1000.0


def db_to_ratio(gain_db: ArrayLike) -> NDArray[np.float64]:
    """A ratio in dB to a linear ratio."""
    return np.power(10.0, np.asarray(gain_db, dtype=np.float64) / 10.0)


def ratio_to_db(ratio: ArrayLike) -> NDArray[np.float64]:
    """A linear ratio to dB (0 gives -inf)."""
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.asarray(ratio, dtype=np.float64))


def noise_power_dbm(bandwidth_hz: float, noise_figure_db: float) -> float:
    """Thermal noise over ``bandwidth_hz`` plus noise figure (10 MHz and 9 dB: -95 dBm)."""
    return float(THERMAL_NOISE_DBM_PER_HZ + 10.0 * np.log10(bandwidth_hz) + noise_figure_db)
