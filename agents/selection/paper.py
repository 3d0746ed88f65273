"""The paper's solver: Dinkelbach outside, the Shor (Lagrangian) SDP relaxation inside.

For eta_k, the subproblem min G(s) - eta_k D(s) = s^T P0 s + q0^T s + h0 over binary s with
sum s <= M (or = M) is a nonconvex QCQP. Its Lagrangian dual, with multipliers nu_i for
s_i^2 - s_i = 0 (free: equality) and lambda >= 0 for 1^T s - M <= 0 (free for "exactly"), is by
the Schur complement the SDP

    maximise gamma  s.t.  [[P0 + diag(nu), (q0 - nu + lambda 1) / 2],
                           [(q0 - nu + lambda 1)^T / 2, h0 - lambda M - gamma]] >= 0 (PSD),

whose value lower-bounds the subproblem. The LMI's dual matrix is the Shor primal
[[X, s], [s^T, 1]]; its last column s is rounded to a binary by taking the k largest entries for
every allowed k and keeping the best ratio. eta_{k+1} = G/D of that selection; stop when
|G - eta D| < eps or the ratio stops improving.

Solvers are pinned: SCS (eps 1e-6) first, Clarabel (N <= 60 only: it takes about a minute at
N = 100) when SCS raises or returns anything but ``optimal`` (``optimal_inaccurate`` counts as
failure). When both fail the iteration
falls back to ranking helpers by w_i / rho_i (the cheapest range per unit cost), with a
``SelectionFallbackWarning``; the result's status is then ``fallback`` and it has no bound.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import cvxpy as cp
import numpy as np

from agents.selection.objectives import SeparableForm

SOLVERS: tuple[str, ...] = ("SCS", "CLARABEL")
SOLVER_OPTIONS: dict[str, dict] = {"SCS": {"eps": 1e-6, "max_iters": 20_000}}
CLARABEL_MAX_N = 60  # Clarabel's dense PSD steps take about a minute at N = 100
MAX_ITERS = 20
EPS = 1e-7


class SelectionFallbackWarning(RuntimeWarning):
    """The SDP could not be solved to ``optimal``; a documented fallback was used."""


@dataclass
class PaperOutcome:
    """Selection, value, lower bound (None after a fallback), iterations and diagnostics."""

    mask: np.ndarray
    value: float
    bound: float | None
    iterations: int
    status: str
    info: dict = field(default_factory=dict)


class _ShorSDP:
    """The paper's dual SDP for one instance; rebuilt per eta (a cvxpy Parameter here makes the
    DPP canonicalisation cost gigabytes at N = 200)."""

    def __init__(self, form: SeparableForm, m: int, exactly: bool, scale: float) -> None:
        self.form, self.m, self.exactly, self.scale = form, m, exactly, scale
        P0 = np.outer(form.w, form.rho)
        self.P0s = 0.5 * (P0 + P0.T) * scale

    def _problem(self, eta: float) -> tuple[cp.Problem, cp.Constraint]:
        import cvxpy as cp  # imported on use: cvxpy costs ~0.6 s at CLI start-up

        n = self.form.w.shape[0]
        nu = cp.Variable(n)
        lam = cp.Variable() if self.exactly else cp.Variable(nonneg=True)
        gamma = cp.Variable()
        q = -eta * self.scale * self.form.rho - nu + lam * np.ones(n)
        corner = self.form.c * self.scale - lam * self.m - gamma
        lmi = cp.bmat(
            [
                [self.P0s + cp.diag(nu), cp.reshape(q / 2, (n, 1), order="F")],
                [cp.reshape(q / 2, (1, n), order="F"), cp.reshape(corner, (1, 1), order="F")],
            ]
        )
        con = lmi >> 0
        return cp.Problem(cp.Maximize(gamma), [con]), con

    def solve(self, eta: float) -> tuple[float, np.ndarray, str]:
        import cvxpy as cp

        """Lower bound on min G - eta D (unscaled), the relaxed s, and the solver used."""
        problem, lmi = self._problem(eta)
        n = self.form.w.shape[0]
        errors = []
        for name in SOLVERS:
            if name == "CLARABEL" and n > CLARABEL_MAX_N:
                errors.append(f"{name}: skipped for N > {CLARABEL_MAX_N}")
                continue
            try:
                problem.solve(solver=name, **SOLVER_OPTIONS.get(name, {}))
            except cp.error.SolverError as exc:
                errors.append(f"{name}: {exc}")
                continue
            if problem.status == cp.OPTIMAL and lmi.dual_value is not None:
                z = np.asarray(lmi.dual_value)
                s = z[:-1, -1] / z[-1, -1] if abs(z[-1, -1]) > 1e-12 else np.diag(z)[:-1]
                return float(problem.value) / self.scale, np.asarray(s).ravel(), name
            errors.append(f"{name}: status {problem.status}")
        raise _SDPFailed("; ".join(errors))


class _SDPFailed(RuntimeError):
    pass


def _round(form: SeparableForm, score: np.ndarray, sizes: list[int]) -> np.ndarray:
    """Best of the top-k roundings of ``score`` over the allowed k (ratio G/D)."""
    order = np.argsort(-score, kind="stable")
    n = form.w.shape[0]
    best, best_val = None, math.inf
    for k in sizes:
        mask = np.zeros(n, bool)
        mask[order[:k]] = True
        val = form.value(mask)
        if best is None or val < best_val:
            best, best_val = mask, val
    assert best is not None
    return best


def _fallback_score(form: SeparableForm) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(form.rho > 0, -form.w / np.where(form.rho > 0, form.rho, 1.0), -np.inf)


def solve_paper(form: SeparableForm, m: int, sizes: range, start: np.ndarray) -> PaperOutcome:
    """Dinkelbach over the Shor SDP; ``start`` is the paper's arbitrary chi_1."""
    n = form.w.shape[0]
    ks = [k for k in sizes if 0 < k <= n] or [k for k in sizes if k <= n]
    exactly = len(sizes) == 1 and sizes[0] == m
    best = start.copy()
    eta = form.value(best)
    if n == 0 or not np.any(form.rho > 0):
        return PaperOutcome(best, eta, None, 0, "feasible", {"note": "D(s) = 0 everywhere"})
    mag = max(float(np.max(np.abs(np.outer(form.w, form.rho)))), float(np.max(form.rho)), form.c)
    sdp = _ShorSDP(form, m, exactly, 1.0 / mag if mag > 0 else 1.0)
    bound_F, fallback, used, iters = None, None, set(), 0
    while iters < MAX_ITERS:
        iters += 1
        eta_k = eta if math.isfinite(eta) else 0.0
        try:
            bound_F, score, name = sdp.solve(eta_k)
            used.add(name)
        except _SDPFailed as exc:
            fallback = str(exc)
            warnings.warn(
                f"selection 'paper': SDP failed ({exc}); fell back to ranking by w/rho",
                SelectionFallbackWarning,
                stacklevel=3,
            )
            score, bound_F = _fallback_score(form), None
        cand = _round(form, score, ks)
        val = form.value(cand)
        d = float(form.rho @ cand)
        F = (form.w @ cand) * d + form.c - eta_k * d  # G - eta D of the rounded selection
        improved = val < eta * (1 - EPS) or (not math.isfinite(eta) and math.isfinite(val))
        if improved:
            best, eta = cand, val
        if fallback is not None or abs(F) < EPS * max(1.0, abs(form.c)) or not improved:
            break
    info = {"sdp_solvers": sorted(used), "sdp_subproblem_bound": bound_F}
    if fallback is not None:
        info["fallback"] = fallback
        return PaperOutcome(best, eta, None, iters, "fallback", info)
    return PaperOutcome(best, eta, _ratio_bound(form, eta, bound_F, ks), iters, "feasible", info)


def _ratio_bound(
    form: SeparableForm, eta: float, bound_F: float | None, ks: list[int]
) -> float | None:
    """Lower bound on min G/D from a lower bound F_lb on min (G - eta D) over feasible s.

    G - eta D >= F_lb gives G / D >= eta + F_lb / D; with F_lb < 0 the worst case is the
    smallest positive D (one helper, the smallest positive range).
    """
    if bound_F is None or not math.isfinite(eta):
        return None
    if bound_F >= 0:
        return eta
    pos = form.rho[form.rho > 0]
    if pos.size == 0:
        return None
    return eta + bound_F / float(np.min(pos))
