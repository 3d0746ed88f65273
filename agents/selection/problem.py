"""The selection instance: validated arrays over one CP interval, independent of the world.

An instance comes from a scene (``agents.selection.from_world``) or from JSON
(``SelectionProblem.from_dict``); both go through the same validation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

Cardinality = Literal["at_most", "exactly"]
ObjectiveName = Literal["paper", "normalized", "effective", "coverage"]
CARDINALITIES: tuple[str, ...] = ("at_most", "exactly")
OBJECTIVES: tuple[str, ...] = ("paper", "normalized", "effective", "coverage")

MAX_ABS = 1e9  # m, m/s: anything larger is a unit error, and sums over N x T must stay finite
MIN_ABS = 1e-12  # smaller magnitudes count as 0 (keeps 1/y and c/y^2 finite)
DEFAULT_ROI_M = 250.0
DEFAULT_BLUR_HALF_PX = 10.0
DEFAULT_WEIGHTS = (1.0, 1.0, 1.0)


class SelectionError(ValueError):
    """An instance or a request that cannot be solved; the message says what and why."""


@dataclass(frozen=True)
class CameraConstants:
    """The paper's blur constants: exposure e (s), focal length r (m), pixel size u (m),
    object distance z (m), start position Q (px), motion angle phi (rad, in [0, pi/2))."""

    e: float
    r: float
    u: float
    z: float
    Q: float = 0.0
    phi: float = 0.0

    def blur_px(self, v: np.ndarray) -> np.ndarray:
        """L = v e (r cos phi - u Q sin phi) / (v e u sin phi + z u), as a magnitude (px)."""
        v = np.asarray(v, dtype=float)
        s, c = math.sin(self.phi), math.cos(self.phi)
        with np.errstate(all="ignore"):
            num = v * self.e * (self.r * c - self.u * self.Q * s)
            den = v * self.e * self.u * s + self.z * self.u
            return np.abs(num / den)


def _array(name: str, value: Any, ndim: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SelectionError(
            f"{name}: not a numeric {ndim}-D array (ragged or non-numeric)"
        ) from exc
    if arr.ndim != ndim and arr.size == 0 and ndim == 2:
        arr = arr.reshape(0, 0)
    if arr.ndim != ndim:
        raise SelectionError(f"{name}: expected a {ndim}-D array, got {arr.ndim}-D {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SelectionError(f"{name}: contains NaN or infinite values")
    if arr.size and float(np.max(np.abs(arr))) > MAX_ABS:
        raise SelectionError(f"{name}: values beyond {MAX_ABS:g} (wrong units?)")
    return np.where(np.abs(arr) < MIN_ABS, 0.0, arr)


def _positive(name: str, value: Any, allow_zero: bool = False, hi: float = MAX_ABS) -> float:
    try:
        f = float(value)
    except (TypeError, ValueError) as exc:
        raise SelectionError(f"{name}: not a number: {value!r}") from exc
    ok = math.isfinite(f) and (f >= 0 if allow_zero else f > 0) and f <= hi
    if not ok:
        rel = ">= 0" if allow_zero else "> 0"
        raise SelectionError(f"{name}: must be finite, {rel} and <= {hi:g}, got {value!r}")
    return f


@dataclass(frozen=True)
class SelectionProblem:
    """One selection instance over t = 0..T (T + 1 samples); build it with ``create``.

    Attributes:
        x: helper positions along the road, (N, T+1) m.
        x0: ego positions, (T+1,) m.
        R: the paper's visual ranges R_it, (N, T+1) m, >= 0.
        v: helper speeds, (N,) m/s, >= 0.
        camera: the blur constants.
        M: helpers to select, >= 1.
        cardinality: ``at_most`` (sum s <= M, the paper) or ``exactly`` (sum s = M).
        objective: ``paper`` (f1 + f2 + f3), ``normalized``, ``effective`` (normalized with
            f2 on the effective range min(R_it, MOR) averaged over the interval) or
            ``coverage``.
        delivery: per-helper delivery probability in [0, 1], (N,); None means 1.
        R_eff: effective ranges for coverage (fog-limited), (N, T+1) m; None means R.
        roi_m: length of the ego's region of interest ahead, m (coverage).
        weights: (w1, w2, w3) of the normalised objective.
        blur_half_px: blur length at which the coverage quality factor is 1/2, px.
    """

    x: np.ndarray
    x0: np.ndarray
    R: np.ndarray
    v: np.ndarray
    camera: CameraConstants
    M: int
    cardinality: str = "at_most"
    objective: str = "paper"
    delivery: np.ndarray | None = None
    R_eff: np.ndarray | None = None
    roi_m: float = DEFAULT_ROI_M
    weights: tuple[float, float, float] = DEFAULT_WEIGHTS
    blur_half_px: float = DEFAULT_BLUR_HALF_PX
    _blur: np.ndarray = field(default=None, repr=False, compare=False)  # type: ignore[assignment]

    # ---- construction --------------------------------------------------------------------
    @classmethod
    def create(cls, **kw: Any) -> SelectionProblem:
        """Validate and build; raises ``SelectionError`` with a one-line reason."""
        x0 = _array("x0", kw["x0"], 1)
        t1 = x0.shape[0]
        if t1 < 1:
            raise SelectionError("x0: needs at least one time sample (T + 1 >= 1)")
        x = _array("x", kw["x"], 2)
        if x.size == 0:
            x = x.reshape(0, t1)
        n = x.shape[0]
        if x.shape != (n, t1):
            raise SelectionError(f"x: shape {x.shape}, expected (N, T+1) = (N, {t1}) like x0")
        r = _array("R", kw["R"], 2)
        if r.size == 0:
            r = r.reshape(0, t1)
        if r.shape != (n, t1):
            raise SelectionError(f"R: shape {r.shape}, expected {(n, t1)} like x")
        if np.any(r < 0):
            raise SelectionError("R: visual ranges must be >= 0 m")
        v = _array("v", kw["v"], 1)
        if v.shape != (n,):
            raise SelectionError(f"v: shape {v.shape}, expected ({n},): one speed per helper")
        if np.any(v < 0):
            raise SelectionError("v: speeds must be >= 0 m/s")
        cam = kw["camera"]
        if isinstance(cam, Mapping):
            cam = cls._camera(cam)
        elif not isinstance(cam, CameraConstants):
            raise SelectionError("camera: expected an object {e, r, u, z, Q, phi}")
        m = kw.get("M")
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 1:
            raise SelectionError(f"M: must be an integer >= 1, got {m!r}")
        card = kw.get("cardinality", "at_most")
        if card not in CARDINALITIES:
            raise SelectionError(f"cardinality: {card!r}; allowed: {', '.join(CARDINALITIES)}")
        if card == "exactly" and n < m:
            raise SelectionError(f"cardinality 'exactly' M = {m} needs N >= M, but N = {n}")
        obj = kw.get("objective", "paper")
        if obj not in OBJECTIVES:
            raise SelectionError(f"objective: {obj!r}; allowed: {', '.join(OBJECTIVES)}")
        delivery = kw.get("delivery")
        if delivery is not None:
            delivery = _array("delivery", delivery, 1)
            if delivery.shape != (n,):
                raise SelectionError(f"delivery: shape {delivery.shape}, expected ({n},)")
            if np.any((delivery < 0) | (delivery > 1)):
                raise SelectionError("delivery: probabilities must lie in [0, 1]")
        r_eff = kw.get("R_eff")
        if r_eff is not None:
            r_eff = _array("R_eff", r_eff, 2)
            if r_eff.size == 0:
                r_eff = r_eff.reshape(0, t1)
            if r_eff.shape != (n, t1) or np.any(r_eff < 0):
                raise SelectionError(f"R_eff: expected shape {(n, t1)} with values >= 0 m")
        roi = _positive("roi_m", kw.get("roi_m", DEFAULT_ROI_M))
        weights = tuple(float(w) for w in kw.get("weights", DEFAULT_WEIGHTS))
        if len(weights) != 3 or not all(math.isfinite(w) and 0 <= w <= 1e6 for w in weights):
            raise SelectionError("weights: expected three finite numbers in [0, 1e6]")
        half = _positive("blur_half_px", kw.get("blur_half_px", DEFAULT_BLUR_HALF_PX))
        blur = cam.blur_px(v)
        if not np.all(np.isfinite(blur)) or (blur.size and blur.max() * t1 * max(n, 1) > 1e15):
            raise SelectionError("camera: the blur lengths overflow (check the camera units)")
        return cls(x, x0, r, v, cam, int(m), card, obj, delivery, r_eff, roi, weights, half, blur)  # type: ignore[arg-type]

    @staticmethod
    def _camera(d: Mapping[str, Any]) -> CameraConstants:
        unknown = set(d) - {"e", "r", "u", "z", "Q", "phi"}
        if unknown:
            raise SelectionError(
                f"camera: unknown keys {sorted(unknown)}; allowed e, r, u, z, Q, phi"
            )
        for key in ("e", "r", "u", "z"):
            if key not in d:
                raise SelectionError(f"camera.{key}: missing (e s, r m, u m, z m, Q px, phi rad)")
        phi = d.get("phi", 0.0)
        try:
            phi_f = float(phi)
        except (TypeError, ValueError) as exc:
            raise SelectionError(f"camera.phi: not a number: {phi!r}") from exc
        if not (0.0 <= phi_f < math.pi / 2):
            raise SelectionError(f"camera.phi: must be in radians in [0, pi/2), got {phi!r}")
        return CameraConstants(
            e=_positive("camera.e", d["e"], allow_zero=True, hi=10.0),
            r=_positive("camera.r", d["r"], hi=10.0),
            u=_positive("camera.u", d["u"], hi=1.0),
            z=_positive("camera.z", d["z"]),
            Q=_positive("camera.Q", d.get("Q", 0.0), allow_zero=True),
            phi=phi_f,
        )

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SelectionProblem:
        """Build from the JSON instance format (keys x, x0, R, v, camera, M, ...)."""
        if not isinstance(d, Mapping):
            raise SelectionError("instance: expected a JSON object")
        required = ("x", "x0", "R", "v", "camera", "M")
        missing = [k for k in required if k not in d]
        if missing:
            raise SelectionError(f"instance: missing keys {missing}")
        allowed = {
            *required,
            "cardinality",
            "objective",
            "delivery",
            "R_eff",
            "roi_m",
            "weights",
            "blur_half_px",
        }
        unknown = set(d) - allowed
        if unknown:
            raise SelectionError(f"instance: unknown keys {sorted(unknown)}")
        return cls.create(**dict(d))

    def to_dict(self) -> dict[str, Any]:
        """The JSON instance format (inverse of ``from_dict``)."""
        c = self.camera
        out: dict[str, Any] = {
            "x": self.x.tolist(),
            "x0": self.x0.tolist(),
            "R": self.R.tolist(),
            "v": self.v.tolist(),
            "camera": {"e": c.e, "r": c.r, "u": c.u, "z": c.z, "Q": c.Q, "phi": c.phi},
            "M": self.M,
            "cardinality": self.cardinality,
            "objective": self.objective,
            "roi_m": self.roi_m,
            "weights": list(self.weights),
            "blur_half_px": self.blur_half_px,
        }
        if self.delivery is not None:
            out["delivery"] = self.delivery.tolist()
        if self.R_eff is not None:
            out["R_eff"] = self.R_eff.tolist()
        return out

    # ---- derived -------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """N, the number of candidate helpers."""
        return int(self.x.shape[0])

    @property
    def t1(self) -> int:
        """T + 1, the number of time samples."""
        return int(self.x0.shape[0])

    @property
    def blur_px(self) -> np.ndarray:
        """Motion-blur length L_i per helper (px)."""
        return self._blur

    @property
    def p(self) -> np.ndarray:
        """Delivery probabilities (ones when not given)."""
        return np.ones(self.n) if self.delivery is None else self.delivery

    def sizes(self) -> range:
        """The allowed selection sizes k (``at_most``: 0..min(M, N); ``exactly``: M)."""
        if self.cardinality == "exactly":
            return range(self.M, self.M + 1)
        return range(0, min(self.M, self.n) + 1)

    def is_feasible(self, mask: np.ndarray) -> bool:
        """Whether a boolean selection mask satisfies the cardinality constraint."""
        return mask.shape == (self.n,) and int(mask.sum()) in self.sizes()

    def with_(self, **changes: Any) -> SelectionProblem:
        """A validated copy with some fields changed (e.g. ``objective``)."""
        d = {
            f: getattr(self, f)
            for f in (
                "x",
                "x0",
                "R",
                "v",
                "camera",
                "M",
                "cardinality",
                "objective",
                "delivery",
                "R_eff",
                "roi_m",
                "weights",
                "blur_half_px",
            )
        }
        d.update(changes)
        return SelectionProblem.create(**d)

    def snapshot(self) -> SelectionProblem:
        """The same instance seen only at t0 (the paper's snapshot selection)."""
        r_eff = None if self.R_eff is None else self.R_eff[:, :1]
        return replace(self, x=self.x[:, :1], x0=self.x0[:1], R=self.R[:, :1], R_eff=r_eff)
