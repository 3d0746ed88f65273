"""Gonzalez-Martin et al. (TVT 2019) SPS collision model: steps 2 and 3 mixed by the CBR.

Follows the equations of the paper (numbers in brackets) as the public MATLAB code
msepulcre/C-V2X computes them: vehicles equally spaced at 1 / density, every vehicle sends
``packet_rate_hz`` packets/s on one of ``N = S * 1000 / lambda`` resources per period.

Scheduled load (``Cv2xParams.reserved_share`` u, e.g. the CP agents' own bursts): those
resources are busy every period and sensed by every vehicle, so the beacons' SPS runs on the
rest, N (1 - u) resources (its 20 % candidate set included), and the CBR is
u + (1 - u) x the beacons' busy share of their pool. More scheduled load, fewer resources for
the same beacons: more collisions.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from transport.cache import host_features, load_table, save_table, table_key
from transport.cv2x.bler import interference_bler, propagation_error
from transport.cv2x.params import Cv2xParams
from transport.cv2x.pathloss import winner_b1_pathloss_db
from transport.units import noise_power_dbm

_INTERFERENCE_SPAN_M = 1500
_MAX_INTERFERER_M = 1000.0
_STEP3_THRESHOLD_STEP_DB = 0.1
INTERFERENCE_CACHE = "cv2x_interference"  # transport.cache folder of the interference tables
_MODEL_FILES = ("bler.py", "collision.py", "params.py", "pathloss.py")  # and ../units.py


@dataclass(frozen=True, slots=True)
class CollisionCurve:
    """delta_COL (conditional on HD, SEN and PRO not happening) against distance."""

    distance_m: NDArray[np.float64]
    step2: NDArray[np.float64]
    step3: NDArray[np.float64]
    alpha: float
    cbr: float

    @property
    def collision(self) -> NDArray[np.float64]:
        """Mixture ``alpha COL2 + (1 - alpha) COL3`` (eq. 21)."""
        return self.alpha * self.step2 + (1.0 - self.alpha) * self.step3


def reselection_weight(cbr: float) -> float:
    """alpha of eq. 22: 0 below CBR 0.2, ``2 CBR - 0.4`` up to 0.7, then 1."""
    if cbr < 0.2:
        return 0.0
    return 2.0 * cbr - 0.4 if cbr <= 0.7 else 1.0


def _pathloss(d: NDArray[np.float64], p: Cv2xParams) -> NDArray[np.float64]:
    return winner_b1_pathloss_db(d, p.carrier_hz, p.tx_height_m, p.rx_height_m)


def _psr(pl_db: NDArray[np.float64], p: Cv2xParams, threshold_dbm: float) -> NDArray[np.float64]:
    """Probability the power sensed is above ``threshold_dbm`` (eq. 11)."""
    margin = p.tx_power_dbm - pl_db - threshold_dbm
    return 0.5 * (1.0 + erf(margin / (p.shadowing_sigma_db * np.sqrt(2.0))))


def _excluded(spsr: float, n: float) -> float:
    """Excluded resources (eq. 29 / 33)."""
    k = np.arange(1, int(np.floor(spsr / 2.0)) + 1, dtype=np.float64)
    return spsr / 2.0 + float(np.sum(np.maximum(1.0 - k / (n - spsr / 2.0), 0.0)))


def _step_collision(
    distance_m: NDArray[np.float64],
    p: Cv2xParams,
    cc: NDArray[np.float64],
    nc: float,
    sense_dbm: float,
    offsets_m: NDArray[np.float64],
    p_int: NDArray[np.float64],
) -> NDArray[np.float64]:
    to_tx = offsets_m[None, :] + distance_m[:, None]
    psr_ie = _psr(_pathloss(to_tx, p), p, sense_dbm)
    p_s = 1.0 - (1.0 - 1.0 / p.packet_rate_hz) * psr_ie  # eq. 24
    idx = np.minimum(np.rint(np.abs(to_tx)).astype(int), cc.size - 1)
    p_sim = p_s * cc[idx] / (nc * nc)  # eq. 23 / 31
    return 1.0 - np.prod(1.0 - p_sim * p_int, axis=1)  # eq. 14, 15


def _interferer_offsets(p: Cv2xParams) -> NDArray[np.float64]:
    beta = p.density_per_m
    k_max = round(_MAX_INTERFERER_M * beta)
    offsets = np.arange(-k_max, k_max + 1, dtype=np.float64) / beta
    return offsets[np.abs(offsets) > 1e-6]


def interference_share(distance_m: NDArray[np.float64], p: Cv2xParams) -> NDArray[np.float64]:
    """p_int (eq. 18) of every (link distance, interferer): the probability that one
    co-channel interferer destroys a packet the link's noise alone would not. It does not
    depend on the resource pool (``reserved_share``)."""
    d = np.asarray(distance_m, dtype=np.float64)
    noise = noise_power_dbm(p.bandwidth_hz * p.packet_rbs / p.total_rbs, p.noise_figure_db)
    offsets = _interferer_offsets(p)
    link_dbm = p.tx_power_dbm if p.link_power_dbm is None else p.link_power_dbm
    mean_rx = link_dbm - _pathloss(d, p)  # the link's own signal; interferers at tx_power_dbm
    mean_int = p.tx_power_dbm - _pathloss(offsets, p)
    kw = {"sensing_threshold_dbm": p.sensing_threshold_dbm, "sigma_db": p.shadowing_sigma_db}
    d_pro = propagation_error(mean_rx, noise, coding=p.bler_coding, **kw)
    p_sinr = interference_bler(
        mean_rx[:, None], mean_int[None, :], noise, coding=p.bler_coding, **kw
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        p_int = np.where(
            d_pro[:, None] < 1.0, (p_sinr - d_pro[:, None]) / (1.0 - d_pro[:, None]), 0.0
        )
    return np.clip(p_int, 0.0, 1.0)  # eq. 18


def gonzalez_martin_collision(
    distance_m: NDArray[np.float64],
    p: Cv2xParams,
    p_int: NDArray[np.float64] | None = None,
) -> CollisionCurve:
    """delta_COL for each Tx-Rx distance, with the CBR the model predicts (eq. 34), on the
    beacons' pool N (1 - reserved_share). ``p_int``: ``interference_share(distance_m, p)``
    if already computed (the expensive part)."""
    d = np.asarray(distance_m, dtype=np.float64)
    beta = p.density_per_m
    n_all = p.subchannels * 1000.0 / p.packet_rate_hz  # eq. 28
    u = p.reserved_share
    n = n_all * (1.0 - u)  # the beacons' pool: scheduled bursts take the rest
    nc = 0.2 * n

    d_aux = np.arange(-_INTERFERENCE_SPAN_M, _INTERFERENCE_SPAN_M + 1, dtype=np.float64)
    pl_aux = _pathloss(d_aux, p)
    psr = _psr(pl_aux, p, p.sensing_threshold_dbm)
    spsr = beta * float(psr.sum())  # eq. 29.1
    r_psr = np.correlate(psr, psr, "full")[d_aux.size - 1 :]  # eq. 30.2, lags 0..3000 m
    r0 = r_psr[0]

    def common_candidates(ne: float, na: float) -> NDArray[np.float64]:
        ce = (r_psr / r0) * (beta * ne * r0 / spsr - ne * ne / n) + ne * ne / n  # eq. 30
        ca = n - 2.0 * ne + ce  # eq. 27
        return ca * (nc / na) ** 2  # eq. 26

    ne2 = _excluded(spsr, n)
    cbr = u + (1.0 - u) * ne2 / n  # eq. 34, with the scheduled share busy as well
    alpha = reselection_weight(cbr)

    offsets = _interferer_offsets(p)
    if p_int is None:
        p_int = interference_share(d, p)

    step2 = _step_collision(
        d, p, common_candidates(ne2, n - ne2), nc, p.sensing_threshold_dbm, offsets, p_int
    )
    step3 = np.zeros_like(step2)
    if alpha < 1.0:
        sense3 = p.sensing_threshold_dbm - _STEP3_THRESHOLD_STEP_DB
        na3 = 0.0
        while na3 < nc:  # raise the threshold until 20 % of the resources are available
            sense3 += _STEP3_THRESHOLD_STEP_DB
            ne3 = _excluded(2.0 * beta * float(_psr(pl_aux, p, sense3).sum()), n)  # eq. 32, 33
            na3 = n - ne3
        step3 = _step_collision(d, p, common_candidates(ne3, na3), nc, sense3, offsets, p_int)
    return CollisionCurve(d, step2, step3, alpha, cbr)


@lru_cache(maxsize=2048)
def collision_table(
    p: Cv2xParams, max_distance_m: float = 1500.0, step_m: float = 25.0
) -> CollisionCurve:
    """``gonzalez_martin_collision`` on a distance grid, cached per parameter set (the
    interference part once per parameter set without ``reserved_share``)."""
    grid = np.arange(0.0, max_distance_m + step_m / 2, step_m)
    p_int = _interference_table(replace(p, reserved_share=0.0), max_distance_m, step_m)
    return gonzalez_martin_collision(grid, p, p_int)


@lru_cache(maxsize=64)
def _interference_table(p: Cv2xParams, max_distance_m: float, step_m: float) -> NDArray:
    """``interference_share`` on the distance grid: 0.13-0.6 s per parameter set (one per link
    power), 3.5 s of a fresh process's first default episode, so kept on disk too
    (``transport.cache``, keyed by the parameters, the grid, this model's source, numpy's
    version and the host's SIMD features)."""
    grid = np.arange(0.0, max_distance_m + step_m / 2, step_m)
    source = _model_source_digest()
    if not source:  # the model's source files are not there to key the tables by
        return interference_share(grid, p)
    key = table_key(
        params=asdict(p),
        grid=[max_distance_m, step_m],
        code=source,
        numpy=np.__version__,
        host=host_features(),
    )
    shape = (grid.size, _interferer_offsets(p).size)
    table = load_table(INTERFERENCE_CACHE, key, shape)
    if table is None:
        table = interference_share(grid, p)
        save_table(INTERFERENCE_CACHE, key, table)
    return table


@lru_cache(maxsize=1)
def _model_source_digest() -> str:
    """SHA-256 of the source files the interference tables are computed by (editing any of
    them makes the cached tables stale, and they are computed again); "" where they cannot be
    read."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    try:
        for path in (*(here / n for n in _MODEL_FILES), here.parent / "units.py"):
            h.update(path.read_bytes())
    except OSError:
        return ""
    return h.hexdigest()
