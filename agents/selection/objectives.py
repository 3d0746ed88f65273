"""Objectives: the paper's f1 + f2 + f3 and its fractional form G/D, the normalised variant.

Both are *separable fractional*: f(s) = w^T s + c / (rho^T s) with w, rho per helper and c >= 0
(``SeparableForm``), which is what the exact solver exploits. The coverage objective lives in
``coverage.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from agents.selection.problem import SelectionProblem


@dataclass(frozen=True)
class SeparableForm:
    """f(s) = w^T s + c / (rho^T s), minimised; c / 0 is +inf when c > 0 and 0 when c = 0."""

    w: np.ndarray
    rho: np.ndarray
    c: float

    def value(self, mask: np.ndarray) -> float:
        """f at a boolean (or 0/1) selection."""
        s = np.asarray(mask, dtype=float)
        y = float(self.rho @ s)
        lin = float(self.w @ s)
        if self.c == 0:
            return lin
        return lin + self.c / y if y > 0 else float("inf")

    def values(self, masks: np.ndarray) -> np.ndarray:
        """f for a (K, N) stack of selections."""
        s = np.asarray(masks, dtype=float)
        y = s @ self.rho
        lin = s @ self.w
        if self.c == 0:
            return lin
        with np.errstate(divide="ignore", over="ignore"):
            return np.where(y > 0, lin + self.c / np.where(y > 0, y, 1.0), np.inf)


@dataclass(frozen=True)
class FractionalForm:
    """The paper's G(s) / D(s) with G = s^T P0 s + h0 and D = d^T s (d = zu R summed over t).

    The Dinkelbach subproblem is min s^T P0 s + q0(eta)^T s + h0 with q0 = -eta d: the paper
    writes q0 = eta zu R^T and subtracts it in the objective; the sign is folded in here.
    """

    P0: np.ndarray
    d: np.ndarray
    h0: float

    def G(self, s: np.ndarray) -> float:
        """Numerator."""
        s = np.asarray(s, dtype=float)
        return float(s @ self.P0 @ s + self.h0)

    def D(self, s: np.ndarray) -> float:
        """Denominator."""
        return float(self.d @ np.asarray(s, dtype=float))

    def q0(self, eta: float) -> np.ndarray:
        """Linear term of the Dinkelbach subproblem G - eta D."""
        return -eta * self.d


# ---- the paper, term by term -------------------------------------------------------------
def f1(p: SelectionProblem, s: np.ndarray) -> float:
    """Location: sum_i sum_t s_i (x_it - x0_t) (m)."""
    return float(np.sum(np.asarray(s, float)[:, None] * (p.x - p.x0[None, :])))


def f2(p: SelectionProblem, s: np.ndarray) -> float:
    """Visual range: 1 / (sum_i sum_t s_i p_i R_it) (1/m); +inf when nothing is seen.

    p_i is the delivery probability (1 without one), so the paper's f2 is the default.
    """
    y = float(np.sum((np.asarray(s, float) * p.p)[:, None] * p.R))
    return 1.0 / y if y > 0 else float("inf")


def f3(p: SelectionProblem, s: np.ndarray) -> float:
    """Motion blur: sum_i sum_t s_i L_i, with L_i the paper's blur length (px)."""
    return float(np.sum(np.asarray(s, float) * p.blur_px) * p.t1)


def paper_value(p: SelectionProblem, s: np.ndarray) -> float:
    """f1 + f2 + f3, straight from the definitions."""
    return f1(p, s) + f2(p, s) + f3(p, s)


def paper_separable(p: SelectionProblem) -> SeparableForm:
    """The paper's objective as w^T s + 1 / (rho^T s)."""
    w = np.sum(p.x - p.x0[None, :], axis=1) + p.t1 * p.blur_px
    rho = p.p * np.sum(p.R, axis=1)
    return SeparableForm(w, rho, 1.0)


def fractional_form(p: SelectionProblem) -> FractionalForm:
    """The paper's G/D: P0 = zu x R^T + (zu L) R^T (outer products, x and R summed over t), which
    is the paper's x * R^T zu + v * R^T e r at phi = 0 since zu L_i = v_i e r there;
    D = zu R^T s; h0 = zu. Exact at any phi (the blur term uses the full formula)."""
    cam = p.camera
    zu = cam.z * cam.u
    sep = paper_separable(p)
    xs = np.sum(p.x - p.x0[None, :], axis=1)
    ls = p.t1 * p.blur_px
    P0 = zu * np.outer(xs, sep.rho) + zu * np.outer(ls, sep.rho)
    return FractionalForm(P0, zu * sep.rho, zu)


# ---- normalised ----------------------------------------------------------------------------
def _ref(values: np.ndarray) -> float:
    m = float(np.max(values)) if values.size else 0.0
    return m if m > 0 else 1.0


def normalized_separable(p: SelectionProblem) -> SeparableForm:
    """w1 sum s_i d_i / d_ref + w2 R_ref / (sum s_i p_i R_i) + w3 sum s_i L_i / L_ref.

    d_i = mean_t |x_it - x0_t|, R_i = mean_t R_it, L_i the blur length; the references are the
    largest over the candidates (1 when that is 0), so each per-helper term lies in [0, 1] and
    the range term is >= 1 / k for k helpers. Weights (w1, w2, w3) default to (1, 1, 1).
    """
    w1, w2, w3 = p.weights
    d = np.mean(np.abs(p.x - p.x0[None, :]), axis=1)
    r = np.mean(p.R, axis=1)
    blur = p.blur_px
    w = w1 * d / _ref(d) + w3 * blur / _ref(blur)
    return SeparableForm(w, p.p * r / _ref(r), float(w2))


def effective_separable(p: SelectionProblem) -> SeparableForm:
    """``normalized_separable`` with f2 on the effective visual range: R_i is the mean over the
    CP interval of min(R_it, MOR) (``R_eff``; R where the problem has none). In 80 m fog a
    300 m gap and an 80 m gap both see under 80 m: the paper's f2 (on the gap R_it, capped at
    400 m) ranks the first far above the second, this one does not."""
    r_eff = p.R if p.R_eff is None else p.R_eff
    return normalized_separable(replace(p, R=r_eff))


def separable(p: SelectionProblem) -> SeparableForm:
    """The separable form of a problem's objective (paper, normalized or effective)."""
    if p.objective == "paper":
        return paper_separable(p)
    if p.objective == "normalized":
        return normalized_separable(p)
    if p.objective == "effective":
        return effective_separable(p)
    raise ValueError(f"objective {p.objective!r} is not separable fractional")
