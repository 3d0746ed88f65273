"""The link model: per-cause error probabilities and the PDR of arrays of links."""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from transport.cv2x.bler import propagation_error
from transport.cv2x.collision import CollisionCurve, collision_table
from transport.cv2x.paper import available_rbs, paper_collision_error
from transport.cv2x.params import MAX_RESERVED_SHARE, Cv2xParams
from transport.cv2x.pathloss import generic_pathloss_db, winner_b1_pathloss_db
from transport.cv2x.sensing import half_duplex_error, sensing_error
from transport.units import noise_power_dbm

CAUSES: tuple[str, ...] = ("half_duplex", "sensing", "propagation", "collision")
"""Loss causes in the order they are attributed (Gonzalez-Martin eq. 6)."""
PAPER_CAUSE = "collision_and_sensing"
"""The single cause of the paper's combination ``delta_Er = delta_COL * delta_SEN``."""
FIXED_CAUSE = "fixed"
"""The cause reported by ``FixedPdrLinkModel``."""

_PRO_TABLE_MIN_DBM = -160.0
_PRO_TABLE_MAX_DBM = 40.0
_PRO_TABLE_STEP_DB = 0.05
COLLISION_POWER_STEP_DB = 1.0
"""The collision term is tabulated per transmit power rounded to this step."""
COLLISION_CURVES_KEPT = 1024
"""Collision curves a model keeps by (reserved share, link power) before starting over."""
RESERVED_SHARE_STEP = 0.005
"""The scheduled (CP) share of the channel is rounded to this step (one table per value)."""


@dataclass(frozen=True, slots=True)
class LinkErrors:
    """Conditional per-cause probabilities (each given the earlier causes did not happen).

    Attributes:
        distance_m, pathloss_db: the geometry evaluated.
        delta_hd, delta_sen, delta_pro, delta_col: per-cause probabilities.
        delta_er: the paper's ``delta_COL * delta_SEN``.
        pdr: packet delivery ratio under the model's combination.
        combination: "independent" or "paper".
    """

    distance_m: NDArray[np.float64]
    pathloss_db: NDArray[np.float64]
    delta_hd: NDArray[np.float64]
    delta_sen: NDArray[np.float64]
    delta_pro: NDArray[np.float64]
    delta_col: NDArray[np.float64]
    delta_er: NDArray[np.float64]
    pdr: NDArray[np.float64]
    combination: str

    def loss_shares(self) -> dict[str, NDArray[np.float64]]:
        """Unconditional probability that a packet is lost to each cause; they sum to 1 - PDR."""
        if self.combination == "paper":
            return {PAPER_CAUSE: self.delta_er}
        if self.combination == "fixed":
            return {FIXED_CAUSE: 1.0 - self.pdr}
        alive = np.ones_like(self.pdr)
        shares: dict[str, NDArray[np.float64]] = {}
        for cause, delta in zip(CAUSES, self._deltas(), strict=True):
            shares[cause] = alive * delta
            alive = alive * (1.0 - delta)
        return shares

    def _deltas(self) -> tuple[NDArray[np.float64], ...]:
        return (self.delta_hd, self.delta_sen, self.delta_pro, self.delta_col)


@lru_cache(maxsize=32)
def _propagation_table(p: Cv2xParams) -> NDArray[np.float64]:
    grid = np.arange(_PRO_TABLE_MIN_DBM, _PRO_TABLE_MAX_DBM + 1e-9, _PRO_TABLE_STEP_DB)
    noise = noise_power_dbm(p.bandwidth_hz * p.packet_rbs / p.total_rbs, p.noise_figure_db)
    return propagation_error(
        grid, noise, p.sensing_threshold_dbm, p.shadowing_sigma_db, p.bler_coding
    )


class LinkModel:
    """Evaluates the C-V2X sidelink error model for arrays of links (vectorised numpy)."""

    def __init__(self, params: Cv2xParams | None = None) -> None:
        self.params = params or Cv2xParams()
        self.reserved_share = self.params.reserved_share
        self._collision_at: dict[tuple[float, float], CollisionCurve] = {}

    def set_reserved_share(self, share: float) -> float:
        """Set the share of the channel (RBs x subframes) scheduled traffic takes from the
        beacons, e.g. the CP agents' bursts of the last CP step; it enters the collision term
        of every link evaluated from now on (``Cv2xParams.reserved_share``). Rounded to
        ``RESERVED_SHARE_STEP`` and clipped to [0, MAX_RESERVED_SHARE]; returns the value
        used. Set it between steps, never while packets are being evaluated."""
        if not np.isfinite(share) or share < 0.0:
            raise ValueError(f"reserved share must be finite and >= 0, not {share!r}")
        u = min(round(share / RESERVED_SHARE_STEP) * RESERVED_SHARE_STEP, MAX_RESERVED_SHARE)
        self.reserved_share = float(round(u, 6))
        return self.reserved_share

    def _collision_curve(self, p: Cv2xParams, link_power_dbm: float) -> CollisionCurve:
        """``collision_table`` of ``p`` (these parameters at some reserved share) at a link
        power, kept per model by (share, power): no parameter hashing per packet."""
        key = (p.reserved_share, link_power_dbm)
        curve = self._collision_at.get(key)
        if curve is None:
            curve = collision_table(replace(p, link_power_dbm=link_power_dbm))
            if len(self._collision_at) >= COLLISION_CURVES_KEPT:
                self._collision_at.clear()
            self._collision_at[key] = curve
        return curve

    @cached_property
    def _pro_grid(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        table = _propagation_table(self.params)
        grid = _PRO_TABLE_MIN_DBM + _PRO_TABLE_STEP_DB * np.arange(table.size)
        return grid, table

    def pathloss_db(self, distance_m: ArrayLike) -> NDArray[np.float64]:
        """Mean path loss of the configured model."""
        p = self.params
        if p.pathloss_model == "generic":
            return generic_pathloss_db(distance_m, p.pathloss_exponent, p.pathloss_l0_db)
        return winner_b1_pathloss_db(distance_m, p.carrier_hz, p.tx_height_m, p.rx_height_m)

    def collision(
        self,
        distance_m: NDArray[np.float64],
        n_transmitters: ArrayLike,
        cbr: ArrayLike,
        tx_power_dbm: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """delta_COL of the configured collision model.

        Gonzalez-Martin's term is evaluated at the parameters' vehicle density, at each
        link's transmit power (rounded to ``COLLISION_POWER_STEP_DB``; the interferers send at
        the network's ``tx_power_dbm``) and at the current ``reserved_share`` (the scheduled
        CP load), one cached table per (power, share). The paper's term takes CBR + share."""
        p = self.params
        u = self.reserved_share
        if p.collision_model == "paper":
            busy = np.minimum(np.asarray(cbr, dtype=np.float64) + u, 0.99)
            w_t = available_rbs(p.selection_window_subframes, p.subchannels, busy)
            return np.broadcast_to(paper_collision_error(w_t, n_transmitters), distance_m.shape)
        if u != p.reserved_share:
            p = replace(p, reserved_share=u)
        if tx_power_dbm is None or not p.collision_at_link_power:
            curve = collision_table(p)
            return np.interp(distance_m, curve.distance_m, curve.collision)
        pt = np.broadcast_to(np.asarray(tx_power_dbm, dtype=np.float64), distance_m.shape)
        key = np.round(pt / COLLISION_POWER_STEP_DB) * COLLISION_POWER_STEP_DB
        if key.size == 1:  # one link (a packet's): no grouping
            curve = self._collision_curve(p, float(key.reshape(-1)[0]))
            one = np.interp(distance_m, curve.distance_m, curve.collision)
            return np.asarray(one, dtype=np.float64).reshape(distance_m.shape)
        out = np.empty(distance_m.shape)
        for u in np.unique(key):
            mask = key == u
            curve = self._collision_curve(p, float(u))
            out[mask] = np.interp(distance_m[mask], curve.distance_m, curve.collision)
        return out

    def evaluate(
        self,
        distance_m: ArrayLike,
        tx_power_dbm: ArrayLike | None = None,
        n_transmitters: ArrayLike = 1,
        cbr: ArrayLike | None = None,
        shadowing_db: ArrayLike = 0.0,
    ) -> LinkErrors:
        """Per-cause probabilities and PDR for each link (all arguments broadcast).

        Args:
            distance_m: Tx-Rx distances.
            tx_power_dbm: transmit powers (default: the parameters').
            n_transmitters: M of the paper's collision formula.
            cbr: channel busy ratio of the paper's ``w_T`` (default: the parameters').
            shadowing_db: a realised shadowing SH inside delta_SEN as the paper writes it.
        """
        p = self.params
        pt = p.tx_power_dbm if tx_power_dbm is None else tx_power_dbm
        d, pt_arr, sh = np.broadcast_arrays(
            np.abs(np.asarray(distance_m, dtype=np.float64)),
            np.asarray(pt, dtype=np.float64),
            np.asarray(shadowing_db, dtype=np.float64),
        )
        pl = self.pathloss_db(d)
        d_sen = sensing_error(
            pt_arr,
            pl,
            p.sensing_threshold_dbm,
            p.shadowing_sigma_db,
            sh,
            p.erf_method,
            p.taylor_terms,
        )
        grid, table = self._pro_grid
        d_pro = np.interp(pt_arr - pl - sh, grid, table)
        d_hd = np.broadcast_to(half_duplex_error(p.packet_rate_hz), d.shape)
        d_col = self.collision(
            d,
            n_transmitters,
            p.channel_busy_ratio if cbr is None else cbr,
            pt_arr,
        )
        d_er = d_col * d_sen
        if p.combination == "paper":
            pdr = 1.0 - d_er
        else:
            pdr = (1.0 - d_hd) * (1.0 - d_sen) * (1.0 - d_pro) * (1.0 - d_col)
        return LinkErrors(d, pl, d_hd, d_sen, d_pro, d_col, d_er, pdr, p.combination)


class FixedPdrLinkModel:
    """A link with the same PDR everywhere (tests, ideal-channel runs: ``pdr=1`` loses nothing)."""

    def __init__(self, pdr: float) -> None:
        if not 0.0 <= pdr <= 1.0:
            raise ValueError(f"pdr must be in [0, 1], not {pdr}")
        self.pdr = pdr

    def evaluate(
        self,
        distance_m: ArrayLike,
        tx_power_dbm: ArrayLike | None = None,
        n_transmitters: ArrayLike = 1,
        cbr: ArrayLike | None = None,
        shadowing_db: ArrayLike = 0.0,
    ) -> LinkErrors:
        """Errors with every cause 0 and PDR ``pdr`` (arguments other than distance ignored)."""
        d = np.abs(np.asarray(distance_m, dtype=np.float64))
        zero = np.zeros_like(d)
        return LinkErrors(d, zero, zero, zero, zero, zero, zero, np.full_like(d, self.pdr), "fixed")
