"""The allocation instance: M selected helpers share w_T resource blocks and P_T milliwatts.

Every channel quantity comes from ``transport.cv2x`` (path loss, sensing error, the paper's
collision formula and combination, throughput and energy) and every dBm/mW conversion from
``transport.units``; this module only validates inputs and evaluates the objective.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from transport.cv2x.paper import (
    available_rbs,
    paper_collision_error,
    paper_energy_j,
    paper_throughput,
    paper_total_error,
)
from transport.cv2x.pathloss import generic_pathloss_db, winner_b1_pathloss_db
from transport.cv2x.sensing import sensing_error
from transport.units import dbm_to_mw, mw_to_dbm

OBJECTIVES: tuple[str, ...] = ("sum", "ee")
"""``sum``: the paper's sum_i zeta_i / E_i; ``ee``: global energy efficiency sum zeta / sum E."""
PATH_LOSSES: tuple[str, ...] = ("winner_b1", "log_distance")
COMBINATIONS: tuple[str, ...] = ("paper", "independent")
ERF_METHODS: tuple[str, ...] = ("exact", "taylor")
MIN_Q = 1e-12
"""Floor on 1 - delta_Er inside the solvers (a helper beyond radio range); reports use the model."""
MAX_RBS = 100_000
MAX_HELPERS = 1000


class AllocationError(ValueError):
    """An instance or request that cannot be solved; the message says what and why (one line)."""


@dataclass(frozen=True)
class ChannelSpec:
    """The C-V2X channel as the allocation sees it (JSON block ``channel``).

    Attributes:
        path_loss: "winner_b1" (fc 5.91 GHz, antennas 1.5 m) or "log_distance"
            (``10 gamma log10 d + L0_db``).
        gamma, L0_db: the log-distance model's exponent and 1 m loss.
        sigma_db: shadowing standard deviation in the sensing error.
        P_SEN_dbm: sensing threshold.
        CBR, W_subCh, theta: the collision term's selection window ``theta W_subCh (1 - CBR)``.
        combination: "paper" (delta_COL * delta_SEN) or "independent"
            (1 - (1 - delta_COL)(1 - delta_SEN)).
        erf: "exact" or "taylor" (the paper's truncated series, ``taylor_terms`` terms).
    """

    path_loss: str = "winner_b1"
    gamma: float = 3.0
    L0_db: float = 47.87
    sigma_db: float = 3.0
    P_SEN_dbm: float = -90.5
    CBR: float = 0.0
    W_subCh: int = 4
    theta: int = 100
    combination: str = "paper"
    erf: str = "exact"
    taylor_terms: int = 1

    KEYS = (
        "path_loss",
        "gamma",
        "L0_db",
        "sigma_db",
        "P_SEN_dbm",
        "CBR",
        "W_subCh",
        "theta",
        "combination",
        "erf",
        "taylor_terms",
    )

    def __post_init__(self) -> None:
        _choice("channel.path_loss", self.path_loss, PATH_LOSSES)
        _choice("channel.combination", self.combination, COMBINATIONS)
        _choice("channel.erf", self.erf, ERF_METHODS)
        _finite("channel.gamma", self.gamma, lo=0.0, lo_open=True, hi=10.0)
        _finite("channel.L0_db", self.L0_db, lo=-100.0, hi=300.0)
        _finite("channel.sigma_db", self.sigma_db, lo=0.0, lo_open=True, hi=100.0)
        _finite("channel.P_SEN_dbm", self.P_SEN_dbm, lo=-300.0, hi=100.0)
        _finite("channel.CBR", self.CBR, lo=0.0, hi=1.0, hi_open=True)
        _integer("channel.W_subCh", self.W_subCh, lo=1)
        _integer("channel.theta", self.theta, lo=1)
        _integer("channel.taylor_terms", self.taylor_terms, lo=1, hi=30)

    @classmethod
    def from_dict(cls, d: Any) -> ChannelSpec:
        if not isinstance(d, Mapping):
            raise AllocationError("channel: expected a JSON object")
        unknown = set(d) - set(cls.KEYS)
        if unknown:
            raise AllocationError(
                f"channel: unknown keys {sorted(unknown)}; allowed {', '.join(cls.KEYS)}"
            )
        return cls(**dict(d))

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.KEYS}

    def pathloss_db(self, distance_m: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.path_loss == "winner_b1":
            return winner_b1_pathloss_db(distance_m)
        return generic_pathloss_db(distance_m, self.gamma, self.L0_db)

    @property
    def selection_window_rbs(self) -> float:
        return float(available_rbs(self.theta, self.W_subCh, self.CBR))


@dataclass(frozen=True)
class AllocationProblem:
    """A validated instance. Build it with ``create`` or ``from_dict`` (same validation).

    Attributes:
        distances_m, shadowing_db: per helper (M,).
        P_T_mw: total power budget (sum P_i <= P_T).
        w_T: resource blocks to split (sum w_i = w_T, integers).
        p_min_dbm, p_max_dbm: per-helper power bounds (M,).
        w_min: minimum blocks per helper (0: the pure paper form).
        R_ch: throughput per RB (bit/s).
        channel: the C-V2X model.
        objective: "sum" (the paper) or "ee" (sum zeta / sum E).
        T_s: transmission interval in the energy E = P T / (1 - delta_Er).
        w_floor: per-helper minimum blocks (M,), at least ``w_min`` (payload floors).
    """

    distances_m: NDArray[np.float64]
    shadowing_db: NDArray[np.float64]
    P_T_mw: float
    w_T: int
    p_min_dbm: NDArray[np.float64]
    p_max_dbm: NDArray[np.float64]
    w_min: int
    R_ch: float
    channel: ChannelSpec
    objective: str
    T_s: float
    w_floor: NDArray[np.int64]
    pathloss_db: NDArray[np.float64] = field(repr=False)
    delta_col: float = field(repr=False)

    KEYS = (
        "distances_m",
        "shadowing_db",
        "P_T_mw",
        "w_T",
        "p_min_dbm",
        "p_max_dbm",
        "w_min",
        "R_ch",
        "channel",
        "objective",
        "T_s",
        "w_floor",
    )

    @classmethod
    def create(
        cls,
        distances_m: Any,
        P_T_mw: Any,
        w_T: Any,
        p_min_dbm: Any = 0.0,
        p_max_dbm: Any = 23.0,
        w_min: Any = 1,
        R_ch: Any = 180e3,
        channel: ChannelSpec | Mapping[str, Any] | None = None,
        objective: str = "sum",
        shadowing_db: Any = None,
        T_s: Any = 0.1,
        w_floor: Any = None,
    ) -> AllocationProblem:
        d = _vector("distances_m", distances_m, None)
        m = d.size
        if m < 1 or m > MAX_HELPERS:
            raise AllocationError(f"distances_m: need 1 to {MAX_HELPERS} helpers, got {m}")
        if np.any(d < 0) or np.any(d > 1e7):
            raise AllocationError("distances_m: must be in [0, 1e7] m")
        sh = np.zeros(m) if shadowing_db is None else _vector("shadowing_db", shadowing_db, m)
        if np.any(np.abs(sh) > 200):
            raise AllocationError("shadowing_db: beyond +-200 dB (wrong units?)")
        pmin = _vector("p_min_dbm", p_min_dbm, m)
        pmax = _vector("p_max_dbm", p_max_dbm, m)
        if np.any(np.abs(pmin) > 100) or np.any(np.abs(pmax) > 100):
            raise AllocationError("p_min_dbm, p_max_dbm: must be within +-100 dBm")
        if np.any(pmin > pmax):
            raise AllocationError("p_min_dbm: above p_max_dbm")
        pt = _finite("P_T_mw", P_T_mw, lo=0.0, hi=1e9)
        wt = _integer("w_T", w_T, lo=0, hi=MAX_RBS)
        wmin = _integer("w_min", w_min, lo=0, hi=MAX_RBS)
        rch = _finite("R_ch", R_ch, lo=0.0, lo_open=True, hi=1e15)
        ts = _finite("T_s", T_s, lo=0.0, lo_open=True, hi=1e6)
        _choice("objective", objective, OBJECTIVES)
        if isinstance(channel, ChannelSpec):
            ch = channel
        elif channel is None:
            ch = ChannelSpec()
        else:
            ch = ChannelSpec.from_dict(channel)
        floor = np.full(m, wmin, dtype=np.int64)
        if w_floor is not None:
            fv = _vector("w_floor", w_floor, m)
            if np.any(fv != np.round(fv)) or np.any(fv < 0) or np.any(fv > MAX_RBS):
                raise AllocationError(f"w_floor: integers in [0, {MAX_RBS}] per helper")
            floor = np.maximum(floor, fv.astype(np.int64))
        if wt < int(floor.sum()):
            raise AllocationError(
                f"infeasible: w_T = {wt} < sum of per-helper minimum blocks {int(floor.sum())} "
                f"(M = {m}, w_min = {wmin})"
            )
        if wt < 1:
            raise AllocationError("infeasible: w_T = 0, no resource blocks to allocate")
        need = float(np.sum(dbm_to_mw(pmin)))
        if pt < need * (1 - 1e-12):
            raise AllocationError(
                f"infeasible: P_T = {pt:g} mW < sum of minimum powers {need:.6g} mW "
                f"(M = {m} at p_min_dbm)"
            )
        pl = ch.pathloss_db(d)
        dcol = float(paper_collision_error(ch.selection_window_rbs, m))
        return cls(d, sh, pt, wt, pmin, pmax, wmin, rch, ch, objective, ts, floor, pl, dcol)

    @classmethod
    def from_dict(cls, d: Any) -> AllocationProblem:
        """Build from the JSON instance (keys of ``KEYS``; distances_m, P_T_mw, w_T required)."""
        if not isinstance(d, Mapping):
            raise AllocationError("instance: expected a JSON object")
        missing = [k for k in ("distances_m", "P_T_mw", "w_T") if k not in d]
        if missing:
            raise AllocationError(f"instance: missing keys {missing}")
        unknown = set(d) - set(cls.KEYS)
        if unknown:
            raise AllocationError(f"instance: unknown keys {sorted(unknown)}")
        return cls.create(**dict(d))

    def to_dict(self) -> dict[str, Any]:
        return {
            "distances_m": self.distances_m.tolist(),
            "shadowing_db": self.shadowing_db.tolist(),
            "P_T_mw": self.P_T_mw,
            "w_T": self.w_T,
            "p_min_dbm": self.p_min_dbm.tolist(),
            "p_max_dbm": self.p_max_dbm.tolist(),
            "w_min": self.w_min,
            "R_ch": self.R_ch,
            "channel": self.channel.to_dict(),
            "objective": self.objective,
            "T_s": self.T_s,
            "w_floor": self.w_floor.tolist(),
        }

    def with_(self, **changes: Any) -> AllocationProblem:
        """A copy with some inputs changed (validated again)."""
        d = self.to_dict()
        d.update(changes)
        return AllocationProblem.create(**d)

    @property
    def m(self) -> int:
        return int(self.distances_m.size)

    @property
    def p_min_mw(self) -> NDArray[np.float64]:
        return dbm_to_mw(self.p_min_dbm)

    @property
    def p_max_mw(self) -> NDArray[np.float64]:
        return dbm_to_mw(self.p_max_dbm)

    @property
    def free_rbs(self) -> int:
        """Blocks left after every helper's minimum."""
        return self.w_T - int(self.w_floor.sum())

    # --- direct evaluation (transport functions only) ---

    def delta_sen(self, power_mw: Any, helper: int | None = None) -> NDArray[np.float64]:
        """delta_SEN per helper (or of one ``helper`` at several powers)."""
        c = self.channel
        sl = slice(None) if helper is None else helper
        return sensing_error(
            mw_to_dbm(power_mw),
            self.pathloss_db[sl],
            c.P_SEN_dbm,
            c.sigma_db,
            self.shadowing_db[sl],
            c.erf,
            c.taylor_terms,
        )

    def delta_er(self, power_mw: Any, helper: int | None = None) -> NDArray[np.float64]:
        """Total error per helper (or of one ``helper``) under the channel's combination."""
        sen = self.delta_sen(power_mw, helper)
        if self.channel.combination == "paper":
            return paper_total_error(self.delta_col, sen)
        return 1.0 - (1.0 - self.delta_col) * (1.0 - sen)

    def evaluate(self, rbs: Any, power_mw: Any) -> Evaluation:
        """Objective, throughput and energy at an allocation (no feasibility check)."""
        w = np.asarray(rbs, dtype=np.float64)
        p = np.asarray(power_mw, dtype=np.float64)
        de = self.delta_er(p)
        zeta = paper_throughput(self.R_ch, w, de)
        energy = paper_energy_j(mw_to_dbm(p), self.T_s, de)
        q = 1.0 - de
        per = self.R_ch * w * q * q / p  # sum form: zeta_i / E_i with T dropped, P in mW
        if self.objective == "sum":
            obj = float(np.sum(per))
        else:
            denom = float(np.sum(p / np.maximum(q, MIN_Q)))
            obj = float(np.sum(zeta)) / denom
        return Evaluation(obj, float(np.sum(zeta)), float(np.sum(energy)), de, zeta, energy)

    def violation(self, rbs: Any, power_mw: Any) -> str | None:
        """None when (rbs, power_mw) meets every constraint exactly, else what is broken."""
        w = np.asarray(rbs)
        p = np.asarray(power_mw, dtype=np.float64)
        if w.shape != (self.m,) or p.shape != (self.m,):
            return "shape"
        if not np.all(w == np.round(w)):
            return "rbs not integer"
        if int(np.sum(w)) != self.w_T:
            return f"sum rbs {int(np.sum(w))} != w_T {self.w_T}"
        if np.any(w < self.w_floor):
            return "rbs below the per-helper minimum (w_min, w_floor)"
        if not np.all(np.isfinite(p)):
            return "power not finite"
        if np.any(p < self.p_min_mw) or np.any(p > self.p_max_mw):
            return "power outside bounds"
        if float(np.sum(p)) > self.P_T_mw:
            return f"sum power {float(np.sum(p))!r} > P_T {self.P_T_mw!r}"
        return None


@dataclass(frozen=True)
class Evaluation:
    objective: float
    throughput: float
    energy_j: float
    delta_er: NDArray[np.float64]
    throughput_i: NDArray[np.float64]
    energy_i: NDArray[np.float64]


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise AllocationError(f"{name}: {value!r}; allowed {', '.join(allowed)}")
    return value


def _finite(
    name: str,
    value: Any,
    lo: float,
    hi: float,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    if isinstance(value, bool):
        raise AllocationError(f"{name}: not a number: {value!r}")
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise AllocationError(f"{name}: not a number: {value!r}") from None
    bad_lo = f <= lo if lo_open else f < lo
    bad_hi = f >= hi if hi_open else f > hi
    if not math.isfinite(f) or bad_lo or bad_hi:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise AllocationError(
            f"{name}: must be finite and in {lb}{lo:g}, {hi:g}{rb}, got {value!r}"
        )
    return f


def _integer(name: str, value: Any, lo: int, hi: int = MAX_RBS) -> int:
    if isinstance(value, bool):
        raise AllocationError(f"{name}: not an integer: {value!r}")
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise AllocationError(f"{name}: not an integer: {value!r}") from None
    if not math.isfinite(f) or f != round(f) or not lo <= f <= hi:
        raise AllocationError(f"{name}: must be an integer in [{lo}, {hi}], got {value!r}")
    return round(f)


def _vector(name: str, value: Any, m: int | None) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise AllocationError(f"{name}: not a number or a list of numbers") from None
    if arr.ndim == 0 and m is not None:
        arr = np.full(m, float(arr))
    if arr.ndim != 1 or (m is not None and arr.size != m):
        want = "a list" if m is None else f"a number or a list of {m}"
        raise AllocationError(f"{name}: expected {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise AllocationError(f"{name}: contains NaN or infinite values")
    return arr.copy()
