"""The paper's simplified channel: w_T, collision, total error, throughput and energy."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from transport.units import dbm_to_w


def available_rbs(
    selection_window_subframes: ArrayLike, subchannels: ArrayLike, cbr: ArrayLike
) -> NDArray[np.float64]:
    """``w_T = theta W_subCh (1 - CBR)``: resources left in the selection window."""
    return (
        np.asarray(selection_window_subframes, dtype=np.float64)
        * np.asarray(subchannels, dtype=np.float64)
        * (1.0 - np.asarray(cbr, dtype=np.float64))
    )


def paper_collision_error(w_t: ArrayLike, n_transmitters: ArrayLike) -> NDArray[np.float64]:
    """``delta_COL = 1 - (1 - P_rb)^(M - 1)`` with ``P_rb = 1 / w_T`` (clipped to [0, 1])."""
    p_rb = np.clip(1.0 / np.maximum(np.asarray(w_t, dtype=np.float64), 1e-12), 0.0, 1.0)
    m = np.maximum(np.asarray(n_transmitters, dtype=np.float64), 1.0)
    return 1.0 - (1.0 - p_rb) ** (m - 1.0)


def paper_total_error(delta_col: ArrayLike, delta_sen: ArrayLike) -> NDArray[np.float64]:
    """``delta_Er = delta_COL * delta_SEN`` as the paper writes it."""
    return np.asarray(delta_col, dtype=np.float64) * np.asarray(delta_sen, dtype=np.float64)


def paper_throughput(
    channel_gain: ArrayLike, resource_blocks: ArrayLike, delta_er: ArrayLike
) -> NDArray[np.float64]:
    """``zeta = R_ch w (1 - delta_Er)`` (units of R_ch per RB, e.g. bit/s)."""
    return (
        np.asarray(channel_gain, dtype=np.float64)
        * np.asarray(resource_blocks, dtype=np.float64)
        * (1.0 - np.asarray(delta_er, dtype=np.float64))
    )


def paper_energy_j(
    tx_power_dbm: ArrayLike, interval_s: ArrayLike, delta_er: ArrayLike
) -> NDArray[np.float64]:
    """``E = P_tx T / (1 - delta_Er)`` in joules (inf when delta_Er = 1)."""
    with np.errstate(divide="ignore"):
        return (
            dbm_to_w(tx_power_dbm)
            * np.asarray(interval_s, dtype=np.float64)
            / (1.0 - np.asarray(delta_er, dtype=np.float64))
        )
