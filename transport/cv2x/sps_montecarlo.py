"""Monte-Carlo C-V2X mode 4 sensing-based semi-persistent scheduling (SPS), subframe by subframe.

Vehicles sit on a ring road (no edge effects), equally spaced or at uniform random positions.
Each generates ``packet_rate_hz`` packets/s at its own phase and sends each on its reserved
resource (one subframe offset of the 100 ms reservation interval and one of ``subchannels``
subchannels). The reselection counter (``counter_min..counter_max``) counts packets down; at 0
the vehicle keeps its resource with ``keep_probability`` or reselects among the resources of
the next 100 ms (3GPP TS 36.213 14.1.1.6):

- it excludes every subframe it did not monitor during the last 1000 ms (it was transmitting);
- it excludes the resources whose reservation it decoded (SCI received above P_SEN in the last
  100 ms, projected one period ahead) with an RSRP above the threshold (-110 dBm), raising the
  threshold 3 dB until at least 20 % of the resources remain;
- it ranks the rest by S-RSSI averaged over the last 1000 ms, keeps the lowest 20 % of all
  resources and picks one uniformly.

Every transmission reaches every other vehicle with i.i.d. log-normal shadowing. Fates per
receiver, in order: half duplex (the receiver transmits in that subframe), sensing (received
power below P_SEN), propagation (a uniform below BLER(SNR)), collision (the same uniform below
BLER(SINR), every co-channel transmission of the subframe counting as interference;
``collision_rule="resource"`` counts any co-channel transmission instead, the paper's
assumption). The subframe loop is the numba kernel ``transport/cv2x/sps_kernel.py``; every
random number comes from the caller's generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from transport.cv2x.bler import BLER_CURVES
from transport.cv2x.params import Cv2xParams
from transport.cv2x.pathloss import winner_b1_pathloss_db
from transport.cv2x.sps_kernel import run_period
from transport.units import noise_power_dbm

CAUSE_COLUMNS: tuple[str, ...] = ("half_duplex", "sensing", "propagation", "collision")
SENSING_WINDOW_MS = 1000.0


@dataclass(frozen=True, slots=True)
class SpsConfig:
    """Monte-Carlo settings (the radio parameters come from ``Cv2xParams``).

    Attributes:
        n_vehicles: vehicles on the ring (ring length ``n_vehicles / params.density_per_m``).
        periods: simulated 100 ms periods that are tallied.
        warmup_periods: periods run before tallying (at least the 10 of the sensing window).
        max_distance_m: largest Tx-Rx distance tallied.
        keep_probability: probability of keeping the resource when the counter expires.
        counter_min, counter_max: reselection counter range; None: the 3GPP TS 36.321 5.14.1.1
            range of the reservation interval (5..15 at >= 100 ms, 10..30 at 50 ms, 25..75 at
            20 ms), whose mean is the paper's tau = lambda transmissions per reservation.
        sensing: False selects uniformly among all usable resources (no exclusion, no RSSI).
        unavailable_fraction: resources occupied by traffic outside the simulation.
        collision_rule: "sinr" (BLER with interference) or "resource" (any co-channel use).
        candidate_fraction: share of all resources kept as candidates (0.2).
        threshold_step_db: RSRP threshold increase when too few resources are left (3 dB).
        rsrp_threshold_dbm: initial RSRP exclusion threshold (-110 dBm); an SCI is decoded only
            above P_SEN, so any threshold below P_SEN excludes every decoded reservation.
        placement: "equal" (spacing 1 / density) or "random" (uniform positions on the ring).
        bin_m: width of the distance bins of the tally, centred on multiples of it (default:
            the equal spacing 1 / density); pairs farther than ``max_distance_m`` are never
            tallied, so the last bin is cut there (as in the published simulation's figures).
        sci_periods: reservation periods whose SCIs announce a resource in the selection window.
        candidate_rule: "rssi" (TS 36.213 14.1.1.6 steps 8-9: the lowest-S-RSSI 20 %) or
            "random" (a uniform 20 % of the resources left after exclusion: the assumption of
            Gonzalez-Martin eq. 26, kept as a diagnostic).
        interference_range_m: None (every transmission interferes) or the distance beyond
            which a transmission adds no interference (still sensed): a diagnostic for the
            analytical model's cut at 1000 m (msepulcre/C-V2X CV2XMode4_Step2.m).
    """

    n_vehicles: int = 200
    periods: int = 200
    warmup_periods: int = 20
    max_distance_m: float = 500.0
    keep_probability: float = 0.0
    counter_min: int | None = None
    counter_max: int | None = None
    sensing: bool = True
    unavailable_fraction: float = 0.0
    collision_rule: Literal["sinr", "resource"] = "sinr"
    candidate_fraction: float = 0.2
    threshold_step_db: float = 3.0
    rsrp_threshold_dbm: float = -110.0
    placement: Literal["equal", "random"] = "random"
    bin_m: float | None = None
    sci_periods: int = 1
    candidate_rule: Literal["rssi", "random"] = "rssi"
    interference_range_m: float | None = None

    def __post_init__(self) -> None:
        if self.n_vehicles < 2 or self.periods < 1 or self.warmup_periods < 0:
            raise ValueError("n_vehicles >= 2, periods >= 1 and warmup_periods >= 0 are needed")
        if (self.counter_min is None) != (self.counter_max is None):
            raise ValueError("give both counter_min and counter_max, or neither")
        if self.counter_min is not None and not 1 <= self.counter_min <= self.counter_max:
            raise ValueError("counter range must satisfy 1 <= counter_min <= counter_max")
        if not 0.0 <= self.keep_probability <= 1.0 or not 0.0 <= self.unavailable_fraction < 1:
            raise ValueError("keep_probability in [0, 1], unavailable_fraction in [0, 1)")
        if self.collision_rule not in ("sinr", "resource"):
            raise ValueError(f"collision_rule must be sinr or resource: {self.collision_rule!r}")
        if self.placement not in ("equal", "random"):
            raise ValueError(f"placement must be equal or random, not {self.placement!r}")
        if not 0.0 < self.candidate_fraction <= 1.0:
            raise ValueError("candidate_fraction must be in (0, 1]")
        if self.candidate_rule not in ("rssi", "random"):
            raise ValueError(f"candidate_rule must be rssi or random: {self.candidate_rule!r}")


@dataclass(frozen=True, slots=True)
class SpsResult:
    """Tallies per Tx-Rx distance bin: packets sent and packets lost to each cause."""

    distance_m: NDArray[np.float64]
    sent: NDArray[np.int64]
    lost: NDArray[np.int64]  # shape (distances, 4), columns CAUSE_COLUMNS
    shared_first: int  # vehicle 0's transmissions whose resource another vehicle also used
    first_transmissions: int  # vehicle 0's transmissions tallied
    cbr: float  # vehicle 0's channel busy ratio (S-RSSI > -94 dBm), averaged
    periods: int
    seed_pdr: NDArray[np.float64] | None = None  # shape (runs, distances): each run's PDR

    @property
    def pdr_standard_error(self) -> NDArray[np.float64]:
        """Standard error of ``pdr`` from the spread of independent runs (NaN with one run).

        Packets of one run are correlated (fixed positions, persistent reservations), so the
        binomial error of the pooled count would understate it."""
        runs = self.seed_pdr
        if runs is None or runs.shape[0] < 2:
            return np.full(self.distance_m.shape, np.nan)
        return runs.std(axis=0, ddof=1) / math.sqrt(runs.shape[0])

    def rate(self, cause: str) -> NDArray[np.float64]:
        """Unconditional loss rate of one cause per distance."""
        return self.lost[:, CAUSE_COLUMNS.index(cause)] / np.maximum(self.sent, 1)

    def conditional_rate(self, cause: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Loss rate of ``cause`` among packets not lost to earlier causes, and that count."""
        col = CAUSE_COLUMNS.index(cause)
        at_risk = self.sent - self.lost[:, :col].sum(axis=1)
        return self.lost[:, col] / np.maximum(at_risk, 1), at_risk

    @property
    def shared_resource_rate(self) -> float:
        """How often vehicle 0 shared its resource: the event of the paper's delta_COL."""
        return self.shared_first / max(self.first_transmissions, 1)

    @property
    def pdr(self) -> NDArray[np.float64]:
        """Delivered / sent per distance."""
        return 1.0 - self.lost.sum(axis=1) / np.maximum(self.sent, 1)

    def at(self, distance_m: float) -> int:
        """Index of the bin nearest ``distance_m``."""
        return int(np.argmin(np.abs(self.distance_m - distance_m)))

    def merged(self, other: SpsResult) -> SpsResult:
        """The tallies of two runs with the same bins added (independent seeds)."""
        if not np.array_equal(self.distance_m, other.distance_m):
            raise ValueError("cannot merge runs with different distance bins")
        n0, n1 = self.first_transmissions, other.first_transmissions
        cbr = (self.cbr * n0 + other.cbr * n1) / max(n0 + n1, 1)
        runs = [r.seed_pdr if r.seed_pdr is not None else r.pdr[None, :] for r in (self, other)]
        return replace(
            self,
            sent=self.sent + other.sent,
            lost=self.lost + other.lost,
            shared_first=self.shared_first + other.shared_first,
            first_transmissions=n0 + n1,
            cbr=cbr,
            periods=self.periods + other.periods,
            seed_pdr=np.concatenate(runs, axis=0),
        )


def reselection_counter_range(rri_ms: int) -> tuple[int, int]:
    """3GPP TS 36.321 5.14.1.1: the SL reselection counter range for a reservation interval."""
    if rri_ms >= 100:
        return 5, 15
    if rri_ms >= 50:
        return 10, 30
    return 25, 75


def _geometry(
    params: Cv2xParams, config: SpsConfig, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Mean received power and tally bin (-1: none) per directed pair, bin centres, distances."""
    n = config.n_vehicles
    spacing_m = 1.0 / params.density_per_m
    ring_m = n * spacing_m
    if config.placement == "equal":
        x = np.arange(n) * spacing_m
    else:
        x = np.sort(rng.uniform(0.0, ring_m, n))
    gap = np.abs(x[:, None] - x[None, :])
    dist = np.minimum(gap, ring_m - gap)
    mean_rx = params.tx_power_dbm - winner_b1_pathloss_db(
        dist, params.carrier_hz, params.tx_height_m, params.rx_height_m
    )
    bin_m = config.bin_m or spacing_m
    n_bins = math.floor(config.max_distance_m / bin_m + 1e-9)
    b = np.rint(dist / bin_m).astype(np.int64) - 1  # bin k - 1: distances k bin_m +- bin_m / 2
    centres = np.arange(1, n_bins + 1) * bin_m
    b[(b < 0) | (b >= n_bins) | (dist > config.max_distance_m + 1e-9)] = -1
    np.fill_diagonal(b, -1)
    return mean_rx, b, centres, dist


def simulate_sps(params: Cv2xParams, config: SpsConfig, rng: np.random.Generator) -> SpsResult:
    """Run the Monte-Carlo SPS simulation and tally losses per distance."""
    p, c = params, config
    n = c.n_vehicles
    rri = round(1000.0 / p.packet_rate_hz)
    window = max(1, round(SENSING_WINDOW_MS / rri))
    n_sub = p.subchannels
    n_res = rri * n_sub
    n_cand = max(1, round(c.candidate_fraction * n_res))
    c_lo, c_hi = (
        reselection_counter_range(rri)
        if c.counter_min is None or c.counter_max is None
        else (c.counter_min, c.counter_max)
    )
    noise_dbm = noise_power_dbm(p.bandwidth_hz * p.packet_rbs / p.total_rbs, p.noise_figure_db)
    bx, by = (np.asarray(v, dtype=np.float64) for v in BLER_CURVES[p.bler_coding])

    mean_rx, tally_bin, centres, dist = _geometry(p, c, rng)
    if c.interference_range_m is None:
        interferes = np.ones(dist.shape, dtype=bool)
    else:
        interferes = dist <= c.interference_range_m
    usable = np.ones(n_res, dtype=bool)
    if c.unavailable_fraction > 0:
        usable[rng.choice(n_res, round(c.unavailable_fraction * n_res), replace=False)] = False
    res = rng.choice(np.flatnonzero(usable), n).astype(np.int64)
    gen_offset = rng.integers(0, rri, n).astype(np.int64)
    counter = rng.integers(c_lo, c_hi + 1, n).astype(np.int64)
    delay = (res // n_sub - gen_offset) % rri
    next_tx = gen_offset + np.where(delay > 0, delay, rri) - rri  # first packets at t < rri
    next_tx[next_tx < 0] += rri
    tx_in_period = np.zeros(n, dtype=np.int64)
    hist = np.zeros((n, rri, n_sub, window))
    monitored = np.ones((n, rri, window), dtype=bool)
    sci_rsrp = np.full((n, rri, n_sub), -np.inf)
    sci_time = np.full((n, rri, n_sub), -(10**9), dtype=np.int64)
    sent = np.zeros(centres.size, dtype=np.int64)
    lost = np.zeros((centres.size, 4), dtype=np.int64)
    warm_stats = np.zeros(3)
    stats = np.zeros(3)

    warmup = max(c.warmup_periods, window if c.sensing else 0)
    for period in range(warmup + c.periods):
        counting = period >= warmup
        shadow = rng.standard_normal((n, n)) * p.shadowing_sigma_db
        u_fate = rng.random((n, n)) if counting else shadow  # unread while not tallying
        run_period(
            period,
            rri,
            n_sub,
            window,
            gen_offset,
            res,
            next_tx,
            counter,
            tx_in_period,
            mean_rx,
            tally_bin,
            shadow,
            u_fate,
            rng.random(n),
            rng.random(n),
            rng.integers(c_lo, c_hi + 1, n).astype(np.int64),
            np.uint64(rng.integers(0, 2**63)),
            hist,
            monitored,
            sci_rsrp,
            sci_time,
            usable,
            c.sensing,
            c.keep_probability,
            c.rsrp_threshold_dbm,
            c.threshold_step_db,
            n_cand,
            p.sensing_threshold_dbm,
            noise_dbm,
            bx,
            by,
            c.collision_rule == "resource",
            counting,
            sent,
            lost,
            stats if counting else warm_stats,
            rri * c.sci_periods,
            c.candidate_rule == "random",
            interferes,
        )
    first = int(stats[0])
    pdr = 1.0 - lost.sum(axis=1) / np.maximum(sent, 1)
    return SpsResult(
        centres,
        sent,
        lost,
        int(stats[1]),
        first,
        float(stats[2] / max(first, 1)),
        c.periods,
        pdr[None, :],
    )


def simulate_sps_seeds(
    params: Cv2xParams, config: SpsConfig, rngs: list[np.random.Generator]
) -> SpsResult:
    """``simulate_sps`` once per generator, tallies added."""
    if not rngs:
        raise ValueError("at least one generator is needed")
    out = simulate_sps(params, config, rngs[0])
    for rng in rngs[1:]:
        out = out.merged(simulate_sps(params, config, rng))
    return out
