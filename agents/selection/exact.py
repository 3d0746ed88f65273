"""Exact minimisation of f(s) = w^T s + c / (rho^T s) over |s| = k (k in an allowed set).

Lower bound (Lagrangian, 1-D): c / y >= 2 sqrt(c mu) - mu y for every y > 0 and mu >= 0
(AM-GM, equality at mu = c / y^2), so for every mu

    f(s) >= phi(mu) = 2 sqrt(c mu) + sum_{i in s} (w_i - mu rho_i),

and min over |s| = k of the right side is a sort: the k smallest g_i = w_i - mu rho_i. phi is
concave in mu; its maximum (found by bisection on the supergradient sqrt(c/mu) - rho^T s(mu)) is
the bound of the convex hull of the points (w^T s, rho^T s). Reduced costs then fix variables:
with LB = phi(mu) and the incumbent UB, a helper j outside the k smallest can be in a better
solution only if LB + g_j - g_(k) <= UB, one inside only if LB + g_(k+1) - g_j <= UB. The rest is
branch and bound on the few free helpers left. The result carries its certificate: the smallest
bound over all closed nodes, equal to the objective within the tolerance.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from agents.selection.objectives import SeparableForm

REL_TOL = 1e-9
MAX_ENUM = 200_000  # combinations; brute force beyond this is refused
BISECT_STEPS = 60


@dataclass
class ExactOutcome:
    """Best selection, its value, the certified lower bound and the nodes explored."""

    mask: np.ndarray
    value: float
    bound: float
    nodes: int


def enumerate_exact(form: SeparableForm, sizes: range) -> ExactOutcome:
    """Brute force over every subset with a size in ``sizes`` (raises when too many)."""
    n = form.w.shape[0]
    total = sum(math.comb(n, k) for k in sizes)
    if total > MAX_ENUM:
        raise ValueError(f"enumeration of {total} subsets refused (max {MAX_ENUM})")
    best_mask, best = np.zeros(n, bool), math.inf
    best_lin = math.inf
    for k in sizes:
        if k > n:
            continue
        combos = np.array(list(itertools.combinations(range(n), k)), dtype=int)
        combos = combos.reshape(max(1, math.comb(n, k)), k)
        masks = np.zeros((combos.shape[0], n), dtype=bool)
        np.put_along_axis(masks, combos, True, axis=1)
        vals = form.values(masks)
        lins = masks.astype(float) @ form.w
        # lexicographic (value, linear part): meaningful when every value is +inf
        order = np.lexsort((lins, vals))
        j = int(order[0])
        if (vals[j], lins[j]) < (best, best_lin):
            best, best_lin, best_mask = float(vals[j]), float(lins[j]), masks[j].copy()
    return ExactOutcome(best_mask, best, best, total)


class _BranchAndBound:
    """Depth-first branch and bound for one cardinality k (see the module docstring)."""

    def __init__(self, form: SeparableForm, ub: float, ub_mask: np.ndarray | None) -> None:
        self.w, self.rho, self.c = form.w, form.rho, float(form.c)
        self.form = form
        self.ub, self.ub_mask = ub, ub_mask
        self.closed_bound = math.inf  # min bound over nodes closed by pruning
        self.nodes = 0

    def tol(self) -> float:
        return REL_TOL * max(1.0, abs(self.ub)) if math.isfinite(self.ub) else 0.0

    def _offer(self, mask: np.ndarray) -> None:
        val = self.form.value(mask)
        if val < self.ub:
            self.ub, self.ub_mask = val, mask.copy()

    def _select(self, g: np.ndarray, r: int) -> np.ndarray:
        return np.argpartition(g, r - 1)[:r] if r < g.shape[0] else np.arange(g.shape[0])

    def _phi(self, mu: float, free: np.ndarray, r: int, bw: float, br: float):
        g = self.w[free] - mu * self.rho[free]
        sel = self._select(g, r)
        y = br + float(self.rho[free][sel].sum())
        return 2.0 * math.sqrt(self.c * mu) + bw - mu * br + float(g[sel].sum()), sel, y

    def bound(self, inn: np.ndarray, free: np.ndarray, r: int) -> tuple[float, float]:
        """max_mu phi(mu) (a valid bound at any mu) and the mu reached; offers incumbents."""
        bw, br = float(self.w[inn].sum()), float(self.rho[inn].sum())
        y_max = br + float(np.sort(self.rho[free])[::-1][:r].sum())
        if y_max <= 0:  # every completion sees nothing: f = +inf
            return math.inf, 0.0
        lo = self.c / y_max**2
        best, sel, y = self._phi(lo, free, r, bw, br)
        best_mu = lo
        self._offer_sel(inn, free, sel)
        if y >= y_max * (1 - 1e-15):
            return best, best_mu  # the range-maximal selection is also the mu = lo optimum
        hi = lo * 4.0
        while True:
            v_hi, sel_hi, y_hi = self._phi(hi, free, r, bw, br)
            if y_hi > 0 and math.sqrt(self.c / hi) <= y_hi:
                break
            hi *= 4.0
        self._offer_sel(inn, free, sel_hi)
        if v_hi > best:
            best, best_mu = v_hi, hi
        for _ in range(BISECT_STEPS):
            mid = math.sqrt(lo * hi)
            v, sel_m, y_m = self._phi(mid, free, r, bw, br)
            if v > best:
                best, best_mu = v, mid
            if y_m > 0 and math.sqrt(self.c / mid) <= y_m:
                hi, y_hi, sel_hi = mid, y_m, sel_m
            else:
                lo, y = mid, y_m
            if y_hi == y or hi / lo < 1 + 1e-12:
                break
        self._offer_sel(inn, free, sel_hi)
        # between lo and hi: one selection with y in (y, y_hi) or a breakpoint; try c / y^2
        for yy in (y, y_hi):
            if yy > 0:
                mu = self.c / yy**2
                v = self._phi(mu, free, r, bw, br)[0]
                if v > best:
                    best, best_mu = v, mu
        return best, best_mu

    def _offer_sel(self, inn: np.ndarray, free: np.ndarray, sel: np.ndarray) -> None:
        mask = np.zeros(self.w.shape[0], bool)
        mask[inn] = True
        mask[free[sel]] = True
        self._offer(mask)

    def _close(self, lb: float) -> None:
        self.closed_bound = min(self.closed_bound, lb)

    def run(self, inn: np.ndarray, free: np.ndarray, r: int) -> None:
        """Explore the node (helpers ``inn`` chosen, ``r`` more from ``free``)."""
        self.nodes += 1
        while True:
            if r == 0 or r == free.shape[0]:
                mask = np.zeros(self.w.shape[0], bool)
                mask[inn] = True
                if r:
                    mask[free] = True
                self._offer(mask)
                self._close(self.form.value(mask))
                return
            lb, mu = self.bound(inn, free, r)
            if lb >= self.ub - self.tol():
                self._close(lb)
                return
            g = self.w[free] - mu * self.rho[free]
            order = np.argsort(g, kind="stable")
            g_k, g_k1 = g[order[r - 1]], g[order[r]]
            slack = self.ub + self.tol() - lb
            top = np.zeros(free.shape[0], bool)
            top[order[:r]] = True
            fix_out = ~top & (g - g_k > slack)
            fix_in = top & (g_k1 - g > slack)
            if not (fix_out.any() or fix_in.any()):
                break
            inn = np.concatenate([inn, free[fix_in]])
            r -= int(fix_in.sum())
            free = free[~(fix_in | fix_out)]
            if r > free.shape[0]:
                self._close(math.inf)
                return
        # branch on the free helper nearest the threshold: in first, then out
        mid = 0.5 * (g_k + g_k1)
        j = int(np.argmin(np.abs(g - mid)))
        rest = np.delete(free, j)
        self.run(np.append(inn, free[j]), rest, r - 1)
        self.run(inn, rest, r)


def solve_exact(form: SeparableForm, sizes: range) -> ExactOutcome:
    """Certified minimum over subsets with sizes in ``sizes`` (branch and bound)."""
    n = form.w.shape[0]
    sizes = [k for k in sizes if k <= n]
    if form.c == 0:  # linear: the k smallest w for the best k
        order = np.argsort(form.w, kind="stable")
        best_k = min(sizes, key=lambda k: float(form.w[order[:k]].sum()))
        mask = np.zeros(n, bool)
        mask[order[:best_k]] = True
        val = form.value(mask)
        return ExactOutcome(mask, val, val, 1)
    if not np.any(form.rho > 0) or sizes == [0]:
        # D(s) = 0 for every selection: all values are +inf; the smallest linear part wins
        return _inf_case(form, sizes)
    sigma = float(np.max(form.rho))  # scale rho to max 1: same f, well-conditioned mu
    bb = _BranchAndBound(SeparableForm(form.w, form.rho / sigma, form.c / sigma), math.inf, None)
    roots = []
    for k in sizes:
        if k == 0:
            continue
        lb, _ = bb.bound(np.zeros(0, int), np.arange(n), k)
        roots.append((lb, k))
    for lb, k in sorted(roots):
        if lb >= bb.ub - bb.tol():
            bb._close(lb)
            continue
        bb.run(np.zeros(0, int), np.arange(n), k)
    assert bb.ub_mask is not None
    bound = min(bb.closed_bound, bb.ub)
    return ExactOutcome(bb.ub_mask, form.value(bb.ub_mask), bound, bb.nodes)


def _inf_case(form: SeparableForm, sizes: list[int]) -> ExactOutcome:
    order = np.argsort(form.w, kind="stable")
    k = min(sizes, key=lambda kk: float(form.w[order[:kk]].sum()))
    mask = np.zeros(form.w.shape[0], bool)
    mask[order[:k]] = True
    return ExactOutcome(mask, math.inf, math.inf, 1)
