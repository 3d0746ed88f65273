"""Parameters of the C-V2X link model, with units and their sources."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

PathLossModel = Literal["winner_b1", "generic"]
Combination = Literal["independent", "paper"]
CollisionModel = Literal["paper", "gonzalez_martin"]
ErfMethod = Literal["exact", "taylor"]
MAX_RESERVED_SHARE = 0.9
"""The most of the channel scheduled traffic may take from the beacons (the rest is their pool)."""


@dataclass(frozen=True, slots=True)
class Cv2xParams:
    """Everything the link model needs; defaults follow Gonzalez-Martin et al. (TVT 2019).

    Attributes:
        carrier_hz: carrier frequency (5.91 GHz, ITS band, msepulcre/C-V2X get_PL_SH.m).
        tx_height_m, rx_height_m: antenna heights (1.5 m both).
        shadowing_sigma_db: log-normal shadowing standard deviation (3 dB, WINNER+ B1 LOS).
        sensing_threshold_dbm: P_SEN, below which a packet is not detected (-90.5 dBm).
        tx_power_dbm: default transmit power (23 dBm).
        bandwidth_hz: channel bandwidth (10 MHz) holding ``total_rbs`` resource blocks (50).
        noise_figure_db: receiver noise figure (9 dB; -95 dBm over 10 MHz).
        packet_rbs: RBs of one packet's data field (10 with 4 subchannels, 190-byte packets).
        bler_coding: BLER curve id (1: QPSK r=0.7, 2: QPSK r=0.5; 3GPP R1-160284).
        packet_rate_hz: lambda, packets per second per vehicle (10 Hz).
        subchannels: subchannels per subframe (4).
        density_per_m: vehicles per metre of road for the Gonzalez-Martin collision model.
        pathloss_model: "winner_b1" (default) or "generic" (the paper's 10 gamma log10 d + L0).
        pathloss_exponent: gamma of the generic model.
        pathloss_l0_db: L0 of the generic model (free space at 1 m and 5.91 GHz: 47.9 dB).
        combination: "independent" (PDR = prod(1 - delta_k)) or "paper" (delta_COL * delta_SEN).
        collision_model: "paper" (1 - (1 - 1/w_T)^(M-1)) or "gonzalez_martin" (SPS steps 2/3).
        erf_method: "exact" or "taylor" (the paper's truncated series) for delta_SEN.
        taylor_terms: terms kept of the erf series (the paper keeps 1: erf x ~ 2 x / sqrt(pi)).
        channel_busy_ratio: CBR used by the paper's w_T when no value is given.
        selection_window_subframes: theta, subframes in the SPS selection window (100 = RRI).
        channel_gain: R_ch of the paper's throughput (bit/s per RB).
        link_power_dbm: the power of the link whose collision term is tabulated (None: the
            network's ``tx_power_dbm``); the interferers and the sensing send at
            ``tx_power_dbm``.
        collision_at_link_power: evaluate the collision term at each link's power (one cached
            table per 1 dB, about 1 s each to build) instead of at ``tx_power_dbm``.
        reserved_share: share of the channel's resources (RBs x subframes) taken by scheduled
            transmissions outside the background beacons, e.g. the CP agents' own bursts: the
            beacons' SPS runs on the rest (N (1 - share) resources) and the share counts in the
            CBR (``collision.gonzalez_martin_collision``); the paper's collision model takes
            ``CBR + share``. At most ``MAX_RESERVED_SHARE``.
    """

    carrier_hz: float = 5.91e9
    tx_height_m: float = 1.5
    rx_height_m: float = 1.5
    shadowing_sigma_db: float = 3.0
    sensing_threshold_dbm: float = -90.5
    tx_power_dbm: float = 23.0
    bandwidth_hz: float = 10e6
    total_rbs: int = 50
    noise_figure_db: float = 9.0
    packet_rbs: int = 10
    bler_coding: int = 1
    packet_rate_hz: float = 10.0
    subchannels: int = 4
    density_per_m: float = 0.1
    pathloss_model: PathLossModel = "winner_b1"
    pathloss_exponent: float = 3.0
    pathloss_l0_db: float = 47.87
    combination: Combination = "independent"
    collision_model: CollisionModel = "gonzalez_martin"
    erf_method: ErfMethod = "exact"
    taylor_terms: int = 1
    channel_busy_ratio: float = 0.0
    selection_window_subframes: int = 100
    channel_gain: float = 180e3
    link_power_dbm: float | None = None
    collision_at_link_power: bool = False
    reserved_share: float = 0.0

    def __post_init__(self) -> None:
        if self.pathloss_model not in ("winner_b1", "generic"):
            raise ValueError(
                f"pathloss_model must be winner_b1 or generic, not {self.pathloss_model!r}"
            )
        if self.combination not in ("independent", "paper"):
            raise ValueError(f"combination must be independent or paper, not {self.combination!r}")
        if self.collision_model not in ("paper", "gonzalez_martin"):
            raise ValueError(
                f"collision_model must be paper or gonzalez_martin, not {self.collision_model!r}"
            )
        if self.erf_method not in ("exact", "taylor"):
            raise ValueError(f"erf_method must be exact or taylor, not {self.erf_method!r}")
        if self.bler_coding not in (1, 2):
            raise ValueError(f"bler_coding must be 1 or 2, not {self.bler_coding}")
        if not 0.0 <= self.channel_busy_ratio < 1.0:
            raise ValueError("channel_busy_ratio must be in [0, 1)")
        if not 0.0 <= self.reserved_share <= MAX_RESERVED_SHARE:
            raise ValueError(f"reserved_share must be in [0, {MAX_RESERVED_SHARE}]")
        if self.shadowing_sigma_db <= 0 or self.packet_rate_hz <= 0 or self.subchannels < 1:
            raise ValueError("shadowing_sigma_db, packet_rate_hz and subchannels must be positive")
        if not 1 <= self.packet_rbs <= self.total_rbs or self.taylor_terms < 1:
            raise ValueError("packet_rbs must be in [1, total_rbs] and taylor_terms >= 1")
