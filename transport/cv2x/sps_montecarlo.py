"""Monte-Carlo, subframe-level semi-persistent scheduling (SPS) on a ring road.

Used to validate the analytic collision and PDR curves. Vehicles sit equally spaced on a ring
(no edge effects), each reserves one of ``N = subchannels * rri_subframes`` resources per
period and transmits on it every period. Per period and directed pair: half-duplex if the
receiver transmits in the same subframe; sensing error if the shadowed received power is below
P_SEN; propagation error if a uniform draw falls under BLER(SNR); collision if it falls under
BLER(SINR) but not BLER(SNR) (``collision_rule="sinr"``), or if anyone else used the same
resource (``"resource"``, the paper's assumption). On reselection (counter 5..15 expired and
not kept), a vehicle excludes resources whose reservation it sensed above the threshold
(raised 3 dB at a time until 20 % are left), ranks the rest by RSSI, keeps the 20 % lowest and
picks one uniformly. It cannot sense in the subframe where it transmits itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from transport.cv2x.bler import bler
from transport.cv2x.params import Cv2xParams
from transport.cv2x.pathloss import winner_b1_pathloss_db
from transport.units import dbm_to_mw, mw_to_dbm, noise_power_dbm

CAUSE_COLUMNS: tuple[str, ...] = ("half_duplex", "sensing", "propagation", "collision")


@dataclass(frozen=True, slots=True)
class SpsConfig:
    """Monte-Carlo settings (the radio parameters come from ``Cv2xParams``).

    Attributes:
        n_vehicles: vehicles on the ring (ring length ``n_vehicles / params.density_per_m``).
        periods: simulated reservation periods (RRI = 1000 / packet_rate_hz subframes).
        warmup_periods: periods run before counting.
        max_distance_m: largest Tx-Rx distance tallied.
        keep_probability: probability of keeping the resource when the counter expires.
        counter_min, counter_max: reselection counter range (5..15).
        sensing: False selects uniformly among all available resources (no exclusion).
        unavailable_fraction: resources occupied by traffic outside the simulation (CBR).
        collision_rule: "sinr" (BLER with interference) or "resource" (any co-resource use).
        candidate_fraction: share of resources kept as candidates (0.2).
        threshold_step_db: threshold increase when too few resources are left (3 dB).
    """

    n_vehicles: int = 100
    periods: int = 200
    warmup_periods: int = 20
    max_distance_m: float = 500.0
    keep_probability: float = 0.0
    counter_min: int = 5
    counter_max: int = 15
    sensing: bool = True
    unavailable_fraction: float = 0.0
    collision_rule: Literal["sinr", "resource"] = "sinr"
    candidate_fraction: float = 0.2
    threshold_step_db: float = 3.0


@dataclass(frozen=True, slots=True)
class SpsResult:
    """Tallies per Tx-Rx distance: packets sent and packets lost to each cause."""

    distance_m: NDArray[np.float64]
    sent: NDArray[np.int64]
    lost: NDArray[np.int64]  # shape (distances, 4), columns CAUSE_COLUMNS
    shared_first: int  # periods in which vehicle 0's resource was also used by another vehicle
    periods: int

    def rate(self, cause: str) -> NDArray[np.float64]:
        """Unconditional loss rate of one cause per distance."""
        return self.lost[:, CAUSE_COLUMNS.index(cause)] / self.sent

    def conditional_rate(self, cause: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Loss rate of ``cause`` among packets not lost to earlier causes, and that count."""
        col = CAUSE_COLUMNS.index(cause)
        at_risk = self.sent - self.lost[:, :col].sum(axis=1)
        return self.lost[:, col] / np.maximum(at_risk, 1), at_risk

    @property
    def shared_resource_rate(self) -> float:
        """How often vehicle 0 shared its resource: the event of the paper's delta_COL."""
        return self.shared_first / self.periods

    @property
    def pdr(self) -> NDArray[np.float64]:
        """Delivered / sent per distance."""
        return 1.0 - self.lost.sum(axis=1) / self.sent


def simulate_sps(params: Cv2xParams, config: SpsConfig, rng: np.random.Generator) -> SpsResult:
    """Run the Monte-Carlo SPS simulation and tally losses per distance."""
    p, c = params, config
    n = c.n_vehicles
    spacing_m = 1.0 / p.density_per_m
    rri = round(1000.0 / p.packet_rate_hz)
    n_res = p.subchannels * rri
    n_cand = max(1, round(c.candidate_fraction * n_res))
    noise_dbm = noise_power_dbm(p.bandwidth_hz * p.packet_rbs / p.total_rbs, p.noise_figure_db)
    noise_mw = float(dbm_to_mw(noise_dbm))

    idx = np.arange(n)
    hops = np.abs(idx[:, None] - idx[None, :])
    hops = np.minimum(hops, n - hops)
    dist = hops * spacing_m
    mean_rx = p.tx_power_dbm - winner_b1_pathloss_db(
        dist, p.carrier_hz, p.tx_height_m, p.rx_height_m
    )
    max_hops = int(np.floor(c.max_distance_m / spacing_m + 1e-9))
    tally = (hops >= 1) & (hops <= max_hops)
    tx_i, rx_i = np.nonzero(tally)
    pair_hop = hops[tx_i, rx_i] - 1
    sent = np.zeros(max_hops, dtype=np.int64)
    lost = np.zeros((max_hops, 4), dtype=np.int64)

    usable = np.ones(n_res, dtype=bool)
    if c.unavailable_fraction > 0:
        usable[rng.choice(n_res, round(c.unavailable_fraction * n_res), replace=False)] = False
    usable_idx = np.flatnonzero(usable)
    res = rng.choice(usable_idx, n)
    counter = rng.integers(c.counter_min, c.counter_max + 1, n)
    shared_first = 0

    for period in range(c.warmup_periods + c.periods):
        rx_dbm = mean_rx - rng.normal(0.0, p.shadowing_sigma_db, (n, n))
        rx_mw = dbm_to_mw(rx_dbm)
        np.fill_diagonal(rx_mw, 0.0)
        if period >= c.warmup_periods:
            shared_first += int(np.count_nonzero(res == res[0]) > 1)
            _tally_period(
                p, c, res, rx_dbm, rx_mw, noise_dbm, noise_mw, tx_i, rx_i, pair_hop, sent, lost, rng
            )
        res, counter = _reselect(p, c, res, counter, rx_dbm, rx_mw, usable, usable_idx, n_cand, rng)
    return SpsResult(np.arange(1, max_hops + 1) * spacing_m, sent, lost, shared_first, c.periods)


def _tally_period(
    p: Cv2xParams,
    c: SpsConfig,
    res: NDArray[np.int64],
    rx_dbm: NDArray[np.float64],
    rx_mw: NDArray[np.float64],
    noise_dbm: float,
    noise_mw: float,
    tx_i: NDArray[np.int64],
    rx_i: NDArray[np.int64],
    pair_hop: NDArray[np.int64],
    sent: NDArray[np.int64],
    lost: NDArray[np.int64],
    rng: np.random.Generator,
) -> None:
    """Add one period's fates of every tallied (tx, rx) pair to ``sent`` and ``lost``."""
    n_res = p.subchannels * round(1000.0 / p.packet_rate_hz)
    subframe = res // p.subchannels
    onehot = np.zeros((res.size, n_res))
    onehot[np.arange(res.size), res] = 1.0
    per_res_mw = onehot.T @ rx_mw  # (resources, receivers): power received per resource
    interf_mw = per_res_mw[res[tx_i], rx_i] - rx_mw[tx_i, rx_i]
    hd = subframe[tx_i] == subframe[rx_i]
    sen = ~hd & (rx_dbm[tx_i, rx_i] < p.sensing_threshold_dbm)
    alive = ~hd & ~sen
    u = rng.random(tx_i.size)
    snr = rx_dbm[tx_i, rx_i] - noise_dbm
    pro = alive & (u < bler(snr, p.bler_coding))
    if c.collision_rule == "resource":
        col = alive & ~pro & (interf_mw > 0.0)
    else:
        sinr = rx_dbm[tx_i, rx_i] - mw_to_dbm(interf_mw + noise_mw)
        col = alive & ~pro & (u < bler(sinr, p.bler_coding))
    sent += np.bincount(pair_hop, minlength=sent.size)
    for k, mask in enumerate((hd, sen, pro, col)):
        lost[:, k] += np.bincount(pair_hop[mask], minlength=sent.size)


def _reselect(
    p: Cv2xParams,
    c: SpsConfig,
    res: NDArray[np.int64],
    counter: NDArray[np.int64],
    rx_dbm: NDArray[np.float64],
    rx_mw: NDArray[np.float64],
    usable: NDArray[np.bool_],
    usable_idx: NDArray[np.int64],
    n_cand: int,
    rng: np.random.Generator,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Count down, and move the vehicles whose counter expired (and did not keep)."""
    counter = counter - 1
    expired = np.flatnonzero(counter <= 0)
    counter[expired] = rng.integers(c.counter_min, c.counter_max + 1, expired.size)
    movers = expired[rng.random(expired.size) >= c.keep_probability]
    if movers.size == 0:
        return res, counter
    res = res.copy()
    if not c.sensing:
        res[movers] = rng.choice(usable_idx, movers.size)
        return res, counter
    n_res = usable.size
    subframe = res // p.subchannels
    # what each mover heard last period: nothing in its own subframe (half duplex)
    heard = subframe[:, None] != subframe[None, movers]  # (transmitters, movers)
    sensed_dbm = np.where(heard, rx_dbm[:, movers], -np.inf)
    sensed_dbm[movers, np.arange(movers.size)] = -np.inf
    order = np.argsort(res, kind="stable")
    used, starts = np.unique(res[order], return_index=True)
    max_dbm = np.full((movers.size, n_res), -np.inf)
    max_dbm[:, used] = np.maximum.reduceat(sensed_dbm[order], starts, axis=0).T
    rssi = (np.where(heard, rx_mw[:, movers], 0.0).T) @ _onehot(res, n_res)
    max_dbm[:, ~usable] = np.inf
    rssi[:, ~usable] = np.inf
    # lowest threshold P_SEN + k * step that leaves n_cand resources
    q = np.sort(max_dbm, axis=1)[:, n_cand - 1]
    steps = np.maximum(0.0, np.ceil((q - p.sensing_threshold_dbm) / c.threshold_step_db))
    thr = p.sensing_threshold_dbm + steps * c.threshold_step_db
    available = max_dbm <= thr[:, None]
    score = np.where(available, rssi + rng.random(rssi.shape) * 1e-30, np.inf)
    cand = np.argsort(score, axis=1)[:, :n_cand]
    n_ok = np.minimum(available.sum(axis=1), n_cand)
    pick = (rng.random(movers.size) * np.maximum(n_ok, 1)).astype(int)
    res[movers] = cand[np.arange(movers.size), pick]
    return res, counter


def _onehot(res: NDArray[np.int64], n_res: int) -> NDArray[np.float64]:
    out = np.zeros((res.size, n_res))
    out[np.arange(res.size), res] = 1.0
    return out
