"""Algorithm 1 (Dinkelbach outside, Frank-Wolfe inside) as one numba kernel.

The kernel evaluates delta_SEN and its derivative in closed form from per-helper constants
(``offset_db = -PL - SH - P_SEN``); ``tests/test_allocation_solvers.py`` checks that its
delta_Er equals ``AllocationProblem.delta_er`` (built on ``transport.cv2x``) to 1e-12.

Variables x = (w, P), P in mW. Constraint polytope
``{w_i >= w_min_i, sum w = w_T, p_min <= P <= p_max, sum P <= P_T}``. Its linear maximisation
oracle: w puts every free block on the largest gradient entry; P starts at p_min and fills
the budget in order of decreasing positive gradient (a continuous knapsack).

Outer loop, objective "ee" (one ratio N/D, N = sum R w q, D = sum P / q, q = 1 - delta_Er):
Dinkelbach exactly, F(eta) = max N - eta D. Objective "sum" (a sum of ratios N_i / D_i,
N_i = R w_i q_i^2, D_i = P_i): the parametric form of Jong (2012) with one parameter per ratio,
F = max sum_i beta_i (N_i - eta_i D_i), eta_i = N_i / D_i and beta_i = 1 / D_i at the current
point; its fixed points are the KKT points of the sum of ratios, and with M = 1 it is the
paper's Dinkelbach. Inner loop: Frank-Wolfe with step 2 / (j + 2), stopped when the duality
gap g^T (s - x) is below ``tol`` times the current objective.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_OVER_SQRT_PI = 2.0 / math.sqrt(math.pi)
_LN10 = math.log(10.0)
MIN_Q = 1e-12


@njit(cache=True)
def sensing_and_slope(p_mw, offset_db, sigma_db, method, terms):
    """delta_SEN(P) and d delta_SEN / dP (per mW); method 0 exact erf, 1 Taylor series."""
    inv = 1.0 / (sigma_db * math.sqrt(2.0))
    x = (10.0 * math.log10(p_mw) + offset_db) * inv
    dxdp = 10.0 / (_LN10 * p_mw) * inv
    if method == 0:
        e = math.erf(x)
        de = _TWO_OVER_SQRT_PI * math.exp(-x * x)
    else:
        tot = 0.0
        dtot = 0.0
        x2 = x * x
        x2n = 1.0
        fact = 1.0
        sign = 1.0
        for n in range(terms):
            if n > 0:
                fact *= n
            tot += sign * x2n * x / (fact * (2 * n + 1))
            dtot += sign * x2n / fact
            sign = -sign
            x2n *= x2
        e = _TWO_OVER_SQRT_PI * tot
        de = _TWO_OVER_SQRT_PI * dtot
        if e >= 1.0:
            e = 1.0
            de = 0.0
        elif e <= -1.0:
            e = -1.0
            de = 0.0
    return 0.5 * (1.0 - e), -0.5 * de * dxdp


@njit(cache=True)
def _errors(p, offset, sigma, method, terms, dcol, comb, q, dq):
    """q = 1 - delta_Er (floored) and dq/dP, in place."""
    for i in range(p.size):
        s, ds = sensing_and_slope(p[i], offset[i], sigma, method, terms)
        if comb == 0:  # paper: delta_COL * delta_SEN
            d = dcol * s
            dd = dcol * ds
        else:  # independent
            d = dcol + s - dcol * s
            dd = (1.0 - dcol) * ds
        qi = 1.0 - d
        if qi < MIN_Q:
            qi = MIN_Q
            dd = 0.0
        q[i] = qi
        dq[i] = -dd


@njit(cache=True)
def true_objective(w, p, q, r_ch, form):
    if form == 0:
        tot = 0.0
        for i in range(w.size):
            tot += r_ch * w[i] * q[i] * q[i] / p[i]
        return tot
    num = 0.0
    den = 0.0
    for i in range(w.size):
        num += r_ch * w[i] * q[i]
        den += p[i] / q[i]
    return num / den


@njit(cache=True)
def _lmo(gw, gp, wmin, free, pmin, pmax, budget, fix_w, w, sw, sp):
    m = gw.size
    if fix_w:
        for i in range(m):
            sw[i] = w[i]
    else:
        best = 0
        for i in range(1, m):
            if gw[i] > gw[best]:
                best = i
        for i in range(m):
            sw[i] = wmin[i]
        sw[best] += free
    for i in range(m):
        sp[i] = pmin[i]
    order = np.argsort(-gp)
    left = budget
    for k in range(m):
        i = order[k]
        if gp[i] <= 0.0 or left <= 0.0:
            break
        add = pmax[i] - pmin[i]
        if add > left:
            add = left
        sp[i] += add
        left -= add


@njit(cache=True)
def dinkelbach_frank_wolfe(
    offset,
    sigma,
    method,
    terms,
    dcol,
    comb,
    r_ch,
    wmin,
    w_total,
    pmin,
    pmax,
    p_total,
    form,
    fix_w,
    w0,
    p0,
    tol,
    eps,
    max_inner,
    max_outer,
    j0,
):
    """Returns (w, P, outer iterations, inner iterations, last FW gap / objective, last F / obj)."""
    m = w0.size
    free = w_total
    for i in range(m):
        free -= wmin[i]
    budget = p_total
    for i in range(m):
        budget -= pmin[i]
    if budget < 0.0:
        budget = 0.0
    w = w0.copy()
    p = p0.copy()
    q = np.empty(m)
    dq = np.empty(m)
    eta = np.empty(m)
    beta = np.empty(m)
    gw = np.empty(m)
    gp = np.empty(m)
    sw = np.empty(m)
    sp = np.empty(m)
    yw = np.empty(m)
    yp = np.empty(m)
    _errors(p, offset, sigma, method, terms, dcol, comb, q, dq)
    best_obj = true_objective(w, p, q, r_ch, form)
    best_w = w.copy()
    best_p = p.copy()
    inner_total = 0
    last_gap = 0.0
    last_f = 0.0
    outer = 0
    for k in range(max_outer):
        outer = k + 1
        _errors(p, offset, sigma, method, terms, dcol, comb, q, dq)
        obj_k = true_objective(w, p, q, r_ch, form)
        scale = obj_k if obj_k > 1e-300 else 1e-300
        eta_s = 0.0
        if form == 0:
            for i in range(m):
                beta[i] = 1.0 / p[i]
                eta[i] = r_ch * w[i] * q[i] * q[i] / p[i]
        else:
            eta_s = obj_k
        for i in range(m):
            yw[i] = w[i]
            yp[i] = p[i]
        for j in range(max_inner):
            inner_total += 1
            _errors(yp, offset, sigma, method, terms, dcol, comb, q, dq)
            if form == 0:
                for i in range(m):
                    gw[i] = beta[i] * r_ch * q[i] * q[i]
                    gp[i] = beta[i] * (2.0 * r_ch * yw[i] * q[i] * dq[i] - eta[i])
            else:
                for i in range(m):
                    gw[i] = r_ch * q[i]
                    gp[i] = r_ch * yw[i] * dq[i] - eta_s * (
                        1.0 / q[i] - yp[i] * dq[i] / (q[i] * q[i])
                    )
            _lmo(gw, gp, wmin, free, pmin, pmax, budget, fix_w, yw, sw, sp)
            gap = 0.0
            for i in range(m):
                gap += gw[i] * (sw[i] - yw[i]) + gp[i] * (sp[i] - yp[i])
            last_gap = gap / scale
            if gap <= tol * scale:
                break
            step = 2.0 / (j + j0 + 2.0)
            for i in range(m):
                yw[i] += step * (sw[i] - yw[i])
                yp[i] += step * (sp[i] - yp[i])
                if yp[i] < pmin[i]:
                    yp[i] = pmin[i]
                if yp[i] > pmax[i]:
                    yp[i] = pmax[i]
        # F(eta_k) at the inner solution (it is 0 at the current point)
        _errors(yp, offset, sigma, method, terms, dcol, comb, q, dq)
        f_val = 0.0
        if form == 0:
            for i in range(m):
                f_val += beta[i] * (r_ch * yw[i] * q[i] * q[i] - eta[i] * yp[i])
        else:
            num = 0.0
            den = 0.0
            for i in range(m):
                num += r_ch * yw[i] * q[i]
                den += yp[i] / q[i]
            f_val = num - eta_s * den
        last_f = f_val / scale
        obj_y = true_objective(yw, yp, q, r_ch, form)
        if obj_y > best_obj:
            best_obj = obj_y
            for i in range(m):
                best_w[i] = yw[i]
                best_p[i] = yp[i]
        if f_val < eps * scale:
            break
        for i in range(m):
            w[i] = yw[i]
            p[i] = yp[i]
    return best_w, best_p, outer, inner_total, last_gap, last_f


@njit(cache=True)
def frank_wolfe_concave(c, a, wmin, w_total, pmin, pmax, p_total, x0w, x0p, tol, max_iter):
    """FW with step 2/(j+2) on the concave test function sum c_i w_i + a_i log(P_i) over the
    allocation polytope; returns (w, P, iterations, final gap)."""
    m = c.size
    free = w_total - m * wmin
    wmins = np.full(m, wmin)
    budget = p_total
    for i in range(m):
        budget -= pmin[i]
    w = x0w.copy()
    p = x0p.copy()
    gp = np.empty(m)
    sw = np.empty(m)
    sp = np.empty(m)
    gap = np.inf
    it = 0
    for j in range(max_iter):
        it = j + 1
        for i in range(m):
            gp[i] = a[i] / p[i]
        _lmo(c, gp, wmins, free, pmin, pmax, budget, False, w, sw, sp)
        gap = 0.0
        for i in range(m):
            gap += c[i] * (sw[i] - w[i]) + gp[i] * (sp[i] - p[i])
        if gap <= tol:
            break
        step = 2.0 / (j + 2.0)
        for i in range(m):
            w[i] += step * (sw[i] - w[i])
            p[i] += step * (sp[i] - p[i])
    return w, p, it, gap
