"""``exact``: the certified global optimum of the allocation on a fine power grid (numba).

Blocks. For fixed powers both objectives are linear in w (``sum``: sum_i R w_i q_i^2 / P_i;
``ee``: the numerator sum_i R w_i q_i, the denominator does not depend on w), so an optimum lies
at a vertex of {w_i >= floor_i, sum w = w_T}: every free block on one helper j. The M vertices
are enumerated (pruned by a budget-free upper bound).

Powers. Per vertex the power problem is separable, max sum_i v_i(P_i) s.t. sum P_i <= P_T,
on a log-spaced grid of ``grid`` powers per helper between its bounds (256: 0.09 dB steps over
0..23 dBm). If every helper's own best power fits the budget, that is optimal. Otherwise the
Lagrangian dual of the budget is solved exactly by the greedy fill of the helpers' upper
concave envelopes (segments by decreasing slope): its value is an upper bound, and a feasible
point is the filled envelope vertices (real grid points) plus the best use of what is left.
Branch and bound splits the power range of the helper whose envelope segment the budget cuts
until every open node's bound is within ``tol`` of the best point (or ``max_nodes``). The
``ee`` ratio is handled by Dinkelbach on the vertex, each parametric problem solved this way;
its bound is eta + U(eta) / D_min.

Status ``optimal`` when the certified upper bound of the grid problem is within ``tol``
(relative) of its value, otherwise ``bounded`` (with the gap). The certificate is for the grid;
a continuous optimum can lie between grid points, so the grid optimum is then polished off the
grid (golden-section moves of one helper and transfers between two, improvements only). The
polish matters when the budget binds: the grid cannot spend the last fraction of P_T.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from agents.allocation.kernel import sensing_and_slope

MIN_Q = 1e-12


@njit(cache=True)
def _grids(offset, sigma, method, terms, dcol, comb, pmin, pmax, g):
    """Per helper, g powers evenly spaced in dBm between its bounds (ends exact) and
    q = 1 - delta_Er at each (floored at MIN_Q)."""
    m = offset.size
    pw = np.empty((m, g))
    q = np.empty((m, g))
    inv = 1.0 / (sigma * np.sqrt(2.0))
    for i in range(m):
        lo = 10.0 * np.log10(pmin[i])
        hi = 10.0 * np.log10(pmax[i])
        same = i > 0 and pmin[i] == pmin[i - 1] and pmax[i] == pmax[i - 1]
        for k in range(g):
            dbm = lo + (hi - lo) * k / (g - 1) if g > 1 else lo
            if same:
                p = pw[i - 1, k]
            elif k == 0:
                p = pmin[i]
            elif k == g - 1:
                p = pmax[i]
            else:
                p = 10.0 ** (dbm / 10.0)
            if method == 0:
                s = 0.5 * (1.0 - math.erf((dbm + offset[i]) * inv))
            else:
                s, _ = sensing_and_slope(p, offset[i], sigma, method, terms)
            d = dcol * s if comb == 0 else dcol + s - dcol * s
            qi = 1.0 - d
            pw[i, k] = p
            q[i, k] = qi if qi > MIN_Q else MIN_Q
    return pw, q


@njit(cache=True)
def _relaxed(pw, v, p_total, lo, hi, fill=True):
    """One branch-and-bound node: helper i's grid index restricted to [lo[i], hi[i]].

    Returns (value of a feasible point, envelope upper bound, its indices, the helper whose
    envelope segment was cut by the budget (-1: none) and the index to split it at). Without
    ``fill`` the leftover budget is not spent (the bound is the same, the point weaker)."""
    m = v.shape[0]
    room = p_total
    for i in range(m):
        room -= pw[i, lo[i]]
    best_k = lo.copy()
    if room < 0.0:
        return -np.inf, -np.inf, best_k, -1, -1
    need = 0.0
    for i in range(m):
        b = lo[i]
        for k in range(lo[i] + 1, hi[i] + 1):
            if pw[i, k] - pw[i, lo[i]] <= room and v[i, k] > v[i, b]:
                b = k
        best_k[i] = b
        need += pw[i, b] - pw[i, lo[i]]
    if need <= room:
        val = 0.0
        for i in range(m):
            val += v[i, best_k[i]]
        return val, val, best_k, -1, -1
    g = v.shape[1]
    seg_i = np.empty(m * g, dtype=np.int64)
    seg_from = np.empty(m * g, dtype=np.int64)
    seg_to = np.empty(m * g, dtype=np.int64)
    seg_dp = np.empty(m * g)
    seg_dv = np.empty(m * g)
    n_seg = 0
    hull = np.empty(g, dtype=np.int64)
    for i in range(m):  # upper concave envelope of points lo..best_k (increasing power)
        h = 0
        for k in range(lo[i], best_k[i] + 1):
            while h >= 2:
                a = hull[h - 2]
                b = hull[h - 1]
                cross = (pw[i, b] - pw[i, a]) * (v[i, k] - v[i, a]) - (v[i, b] - v[i, a]) * (
                    pw[i, k] - pw[i, a]
                )
                if cross >= 0.0:
                    h -= 1
                else:
                    break
            hull[h] = k
            h += 1
        for s in range(1, h):
            dv = v[i, hull[s]] - v[i, hull[s - 1]]
            if dv <= 0.0:
                break
            seg_i[n_seg] = i
            seg_from[n_seg] = hull[s - 1]
            seg_to[n_seg] = hull[s]
            seg_dp[n_seg] = pw[i, hull[s]] - pw[i, hull[s - 1]]
            seg_dv[n_seg] = dv
            n_seg += 1
    slope = np.empty(n_seg)
    for s in range(n_seg):
        slope[s] = seg_dv[s] / seg_dp[s]
    order = np.argsort(-slope)
    k_cur = lo.copy()
    val = 0.0
    for i in range(m):
        val += v[i, lo[i]]
    left = room
    bound = val
    cut_i = -1
    split = -1
    blocked = np.zeros(m, dtype=np.bool_)
    for t in range(n_seg):
        s = order[t]
        i = seg_i[s]
        if blocked[i]:
            continue
        if seg_dp[s] <= left:
            left -= seg_dp[s]
            val += seg_dv[s]
            k_cur[i] = seg_to[s]
            continue
        if cut_i < 0:  # the LP of the envelopes stops here: its value is the bound
            bound = val + seg_dv[s] * left / seg_dp[s]
            cut_i = i
            p_cut = pw[i, seg_from[s]] + left
            split = seg_from[s]
            while split + 1 < seg_to[s] and pw[i, split + 1] <= p_cut:
                split += 1
        blocked[i] = True
    if cut_i < 0:
        bound = val
    for _ in range(m if fill else 0):  # the feasible point: spend what is left, best move first
        gain = 0.0
        bi = -1
        bk = -1
        for i in range(m):
            for k in range(lo[i], hi[i] + 1):
                if pw[i, k] - pw[i, k_cur[i]] <= left and v[i, k] - v[i, k_cur[i]] > gain:
                    gain = v[i, k] - v[i, k_cur[i]]
                    bi = i
                    bk = k
        if bi < 0:
            break
        left -= pw[bi, bk] - pw[bi, k_cur[bi]]
        val += gain
        k_cur[bi] = bk
    if bound < val:
        bound = val
    return val, bound, k_cur, cut_i, split


@njit(cache=True)
def _knapsack(pw, v, p_total, tol, abs_tol, max_nodes, cutoff=-np.inf):
    """max sum_i v[i, k_i] s.t. sum_i pw[i, k_i] <= p_total by branch and bound on the
    envelope relaxation (depth first). A node is closed when its bound is within
    max(tol |best|, abs_tol) of the best point, or of ``cutoff`` (a value the caller already
    has elsewhere). Returns (value, certified upper bound, indices, nodes): the bound covers
    closed nodes (their bounds, not the best point's value) and any left open at
    ``max_nodes``; the value is -inf when no point beat the cutoff."""
    m, g = v.shape
    cap = 64
    st_lo = np.empty((cap, m), dtype=np.int64)
    st_hi = np.empty((cap, m), dtype=np.int64)
    st_ub = np.empty(cap)
    st_lo[0, :] = 0
    st_hi[0, :] = g - 1
    st_ub[0] = np.inf
    top = 1
    best_val = -np.inf
    best_k = np.zeros(m, dtype=np.int64)
    closed = -np.inf
    nodes = 0
    while top > 0 and nodes < max_nodes:
        top -= 1
        ref = max(best_val, cutoff)
        if st_ub[top] <= ref + max(tol * abs(ref), abs_tol):
            closed = max(closed, st_ub[top])
            continue
        lo = st_lo[top].copy()
        hi = st_hi[top].copy()
        nodes += 1
        val, ub, ks, cut, split = _relaxed(pw, v, p_total, lo, hi)
        if val > best_val:
            best_val = val
            best_k = ks.copy()
        ref = max(best_val, cutoff)
        if cut < 0 or ub <= ref + max(tol * abs(ref), abs_tol):
            closed = max(closed, ub)
            continue
        if top + 2 > cap:
            cap *= 2
            n_lo = np.empty((cap, m), dtype=np.int64)
            n_hi = np.empty((cap, m), dtype=np.int64)
            n_ub = np.empty(cap)
            n_lo[:top] = st_lo[:top]
            n_hi[:top] = st_hi[:top]
            n_ub[:top] = st_ub[:top]
            st_lo, st_hi, st_ub = n_lo, n_hi, n_ub
        st_lo[top] = lo
        st_hi[top] = hi
        st_hi[top, cut] = split
        st_ub[top] = ub
        st_lo[top + 1] = lo
        st_hi[top + 1] = hi
        st_lo[top + 1, cut] = split + 1
        st_ub[top + 1] = ub
        top += 2
    bound = max(best_val, closed)
    for t in range(top):  # nodes left open at the node limit keep their bounds
        if st_ub[t] > bound:
            bound = st_ub[t]
    return best_val, bound, best_k, nodes


@njit(cache=True)
def _term(c_i, r_ch, p, off_i, sigma, method, terms, dcol, comb, form):
    """Helper i's share of the objective at power p: (numerator, denominator)."""
    s, _ = sensing_and_slope(p, off_i, sigma, method, terms)
    d = dcol * s if comb == 0 else dcol + s - dcol * s
    q = max(1.0 - d, MIN_Q)
    if form == 0:
        return r_ch * c_i * q * q / p, 0.0
    return r_ch * c_i * q, p / q


@njit(cache=True)
def _polish(c, r_ch, p, pmin, pmax, p_total, ratio, offset, sigma, method, terms, dcol, comb, form):
    """Off the grid: moves of one helper within a grid step (plus what the budget leaves) and
    transfers of a grid step between two helpers; only improvements are kept. Each trial
    re-evaluates only the helpers it moves (both objectives are sums or a ratio of sums)."""
    m = p.size
    nn = np.empty(m)
    dd = np.empty(m)
    for i in range(m):
        nn[i], dd[i] = _term(c[i], r_ch, p[i], offset[i], sigma, method, terms, dcol, comb, form)
    n_tot = np.sum(nn)
    d_tot = np.sum(dd)
    best = n_tot if form == 0 else n_tot / d_tot
    spent = 0.0
    for i in range(m):
        spent += p[i] * ratio
    first_j = 0 if spent > p_total else m  # transfers only where the budget can bind
    gr = 0.6180339887498949
    for _ in range(4):
        improved = False
        left = max(p_total - np.sum(p), 0.0)
        for i in range(m):
            for jj in range(first_j - 1, m):
                j = -1 if jj < first_j else jj
                if j == i:
                    continue
                give = 0.0
                n_b = n_tot - nn[i]
                d_b = d_tot - dd[i]
                pj = 0.0
                nj = 0.0
                dj = 0.0
                if j >= 0:
                    pj = max(pmin[j], p[j] / ratio)
                    give = p[j] - pj
                    if give <= 0.0:
                        continue
                    nj, dj = _term(
                        c[j], r_ch, pj, offset[j], sigma, method, terms, dcol, comb, form
                    )
                    n_b += nj - nn[j]
                    d_b += dj - dd[j]
                lo = max(pmin[i], p[i] / ratio)
                hi = min(pmax[i], p[i] + left + give)
                if hi <= lo:
                    continue
                a = lo
                b = hi
                x1 = b - gr * (b - a)
                x2 = a + gr * (b - a)
                t1, e1 = _term(c[i], r_ch, x1, offset[i], sigma, method, terms, dcol, comb, form)
                t2, e2 = _term(c[i], r_ch, x2, offset[i], sigma, method, terms, dcol, comb, form)
                f1 = n_b + t1 if form == 0 else (n_b + t1) / (d_b + e1)
                f2 = n_b + t2 if form == 0 else (n_b + t2) / (d_b + e2)
                for _it in range(40):
                    if f1 >= f2:
                        b = x2
                        x2 = x1
                        f2 = f1
                        x1 = b - gr * (b - a)
                        t1, e1 = _term(
                            c[i], r_ch, x1, offset[i], sigma, method, terms, dcol, comb, form
                        )
                        f1 = n_b + t1 if form == 0 else (n_b + t1) / (d_b + e1)
                    else:
                        a = x1
                        x1 = x2
                        f1 = f2
                        x2 = a + gr * (b - a)
                        t2, e2 = _term(
                            c[i], r_ch, x2, offset[i], sigma, method, terms, dcol, comb, form
                        )
                        f2 = n_b + t2 if form == 0 else (n_b + t2) / (d_b + e2)
                for x in (lo, hi, x1 if f1 >= f2 else x2):
                    tot = 0.0
                    for k in range(m):
                        tot += x if k == i else (pj if k == j else p[k])
                    if tot > p_total:
                        continue
                    ti, ei = _term(c[i], r_ch, x, offset[i], sigma, method, terms, dcol, comb, form)
                    f = n_b + ti if form == 0 else (n_b + ti) / (d_b + ei)
                    if f > best * (1.0 + 1e-13):
                        best = f
                        p[i] = x
                        nn[i] = ti
                        dd[i] = ei
                        if j >= 0:
                            p[j] = pj
                            nn[j] = nj
                            dd[j] = dj
                        n_tot = np.sum(nn)
                        d_tot = np.sum(dd)
                        improved = True
                        left = max(p_total - tot, 0.0)
        if not improved:
            break
    best = n_tot if form == 0 else n_tot / d_tot
    return p, best


@njit(cache=True)
def _row_best(a, c, b, eta):
    """Per helper i: the best grid index of c[i] a[i, k] - eta b[i, k] and its value."""
    m, g = a.shape
    val = np.empty(m)
    idx = np.empty(m, dtype=np.int64)
    for i in range(m):
        bv = -np.inf
        bk = 0
        for k in range(g):
            x = c[i] * a[i, k] - eta * b[i, k]
            if x > bv:
                bv = x
                bk = k
        val[i] = bv
        idx[i] = bk
    return val, idx


@njit(cache=True)
def _vertex_bounds(a, b, eta, w_floor, free, wt, p_total):
    """Budget-free values of every vertex j (free blocks on j) of sum_i c_i a - eta b, whether
    that point fits the budget (weights ``wt``), and the per-helper indices it uses."""
    m = a.shape[0]
    bval, bk = _row_best(a, w_floor, b, eta)
    n_vert = m if free > 0 else 1
    fb = np.empty(n_vert)
    fits = np.zeros(n_vert, dtype=np.bool_)
    gk = bk.copy()
    sb = 0.0
    pb = 0.0
    for i in range(m):
        sb += bval[i]
        pb += wt[i, bk[i]]
    if free > 0:
        gval, gk = _row_best(a, w_floor + free, b, eta)
        for j in range(m):
            fb[j] = sb - bval[j] + gval[j]
            fits[j] = pb - wt[j, bk[j]] + wt[j, gk[j]] <= p_total
    else:
        fb[0] = sb
        fits[0] = pb <= p_total
    return fb, fits, bk, gk


@njit(cache=True)
def _vertex_point(bk, gk, j, free):
    ks = bk.copy()
    if free > 0:
        ks[j] = gk[j]
    return ks


@njit(cache=True)
def _blocks(w_floor, free, j):
    c = w_floor.copy()
    if free > 0:
        c[j] += free
    return c


@njit(cache=True)
def _ratio_terms(c, a, b, k):
    """The numerator sum_i c_i a[i, k_i] and denominator sum_i b[i, k_i] at grid point k."""
    num = 0.0
    den = 0.0
    for i in range(c.shape[0]):
        num += c[i] * a[i, k[i]]
        den += b[i, k[i]]
    return num, den


@njit(cache=True)
def _solve_grid(pw, q, r_ch, w_floor, free, p_total, form, tol, max_nodes):
    """The grid problem. ``sum``: per vertex the separable knapsack (exact when the
    budget-free point fits). ``ee``: one Dinkelbach over every vertex at once, from every
    helper at p_min; each parametric problem max_j max_P N - eta D is solved to an absolute
    tolerance tol eta D_min / 2, so that the certified bound eta + U(eta) / D_min is within
    tol of eta at the end. Returns (blocks, grid indices, value, bound, vertices, nodes)."""
    m, g = q.shape
    zero = np.zeros((m, g))
    v = np.empty((m, g))
    nodes = 0
    visited = 0
    if form == 0:
        a = r_ch * q * q / pw
        fb, fits, bk, gk = _vertex_bounds(a, zero, 0.0, w_floor, free, pw, p_total)
        order = np.argsort(-fb)
        best_val = -np.inf
        best_bound = -np.inf
        best_j = order[0]
        best_k = _vertex_point(bk, gk, best_j, free)
        for t in range(fb.size):
            j = order[t]
            if fb[j] <= best_val:
                break  # its budget-free value bounds it: pruned
            visited += 1
            if fits[j]:
                val = fb[j]
                ub = val
                ks = _vertex_point(bk, gk, j, free)
            else:
                c = _blocks(w_floor, free, j)
                for i in range(m):
                    for k in range(g):
                        v[i, k] = c[i] * a[i, k]
                val, ub, ks, nn = _knapsack(pw, v, p_total, tol, 0.0, max_nodes, best_val)
                nodes += nn
            if ub > best_bound:
                best_bound = ub
            if val > best_val:
                best_val = val
                best_j = j
                best_k = ks.copy()
        if best_bound < best_val:
            best_bound = best_val
        return _blocks(w_floor, free, best_j), best_k, best_val, best_bound, visited, nodes
    a = r_ch * q
    b = pw / q
    dmin = 0.0
    for i in range(m):
        dmin += np.min(b[i])
    n_vert = m if free > 0 else 1
    den0 = 0.0
    for i in range(m):
        den0 += b[i, 0]
    eta = -np.inf
    best_j = 0
    for j in range(n_vert):  # every helper at p_min: always feasible
        c = _blocks(w_floor, free, j)
        num = 0.0
        for i in range(m):
            num += c[i] * a[i, 0]
        if num / den0 > eta:
            eta = num / den0
            best_j = j
    best_k = np.zeros(m, dtype=np.int64)
    bound = np.inf
    limit = 1  # first only root relaxations (a feasible point each), then branch and bound
    for _ in range(200):
        abs_tol = 0.5 * tol * eta * dmin
        fb, fits, bk, gk = _vertex_bounds(a, b, eta, w_floor, free, pw, p_total)
        order = np.argsort(-fb)
        f_best = -np.inf
        f_j = -1
        f_k = bk.copy()
        u = -np.inf
        for t in range(n_vert):
            j = order[t]
            if fb[j] <= f_best + abs_tol:
                u = max(u, fb[j])  # this and every later vertex: bounded by fb
                break
            visited += 1
            if fits[j]:
                val = fb[j]
                ub = val
                ks = _vertex_point(bk, gk, j, free)
            else:
                c = _blocks(w_floor, free, j)
                for i in range(m):
                    for k in range(g):
                        v[i, k] = c[i] * a[i, k] - eta * b[i, k]
                val, ub, ks, nn = _knapsack(pw, v, p_total, 0.0, abs_tol, limit, f_best)
                nodes += nn
            u = max(u, ub)
            if val > f_best:
                f_best = val
                f_j = j
                f_k = ks.copy()
        # every feasible x: N(x) - eta D(x) <= u, so N / D <= eta + max(u, 0) / D_min
        bound = min(bound, eta + max(u, 0.0) / dmin)
        improved = False
        if f_j >= 0:
            num, den = _ratio_terms(_blocks(w_floor, free, f_j), a, b, f_k)
            if num / den > eta:
                improved = num / den > eta * (1.0 + 1e-15)
                eta = num / den
                best_j = f_j
                best_k = f_k.copy()
        if bound <= eta * (1.0 + tol):
            break
        if f_best <= abs_tol or not improved:
            if limit >= max_nodes:
                break
            limit = max_nodes
    if bound < eta:
        bound = eta
    return _blocks(w_floor, free, best_j), best_k, eta, bound, visited, nodes


@njit(cache=True)
def _cell_max(a, b, e, w_floor, free, wt, p_total, abs_tol):
    """Upper bound U of max_j max_k sum_i c_i a[i, k_i] - e b[i, k_i] s.t. sum wt[i, k_i] <=
    p_total (budget-free value where it fits, else branch and bound to 1e-4, at most 200
    nodes), and the ratio sum c a / sum b at the best point found."""
    m, n = a.shape
    fb, fits, bk, gk = _vertex_bounds(a, b, e, w_floor, free, wt, p_total)
    order = np.argsort(-fb)
    u = -np.inf
    best = -np.inf
    best_j = order[0]
    best_k = _vertex_point(bk, gk, best_j, free)
    v = np.empty((m, n))
    for t in range(fb.size):
        j = order[t]
        if fb[j] <= u:
            break
        if fits[j]:
            val = fb[j]
            ub = val
            ks = _vertex_point(bk, gk, j, free)
        else:
            c = _blocks(w_floor, free, j)
            for i in range(m):
                for k in range(n):
                    v[i, k] = c[i] * a[i, k] - e * b[i, k]
            val, ub, ks, _ = _knapsack(wt, v, p_total, 1e-4, abs_tol, 200, best)
        u = max(u, ub)
        if val > best:
            best = val
            best_j = j
            best_k = ks.copy()
    num, den = _ratio_terms(_blocks(w_floor, free, best_j), a, b, best_k)
    return u, (num / den if den > 0.0 else 0.0)


@njit(cache=True)
def _continuous_bound(pw, q, r_ch, w_floor, free, p_total, form, eta):
    """An upper bound over continuous powers. q rises with P, so on the cell [p_k, p_k+1] of
    the grid q(P) <= q(p_k+1), 1 / P <= 1 / p_k and P / q(P) >= p_k / q(p_k+1), and a point
    in the cells k_i uses at least sum p_k of the budget: the grid problem with those cell
    values at weights p_k bounds every continuous point (``_cell_max``). ``ee``: Dinkelbach
    on that relaxed ratio from the grid optimum eta; every step's eta + max(U(eta), 0) / D_min
    is a bound, the smallest is returned."""
    m, g = q.shape
    n = max(g - 1, 1)
    up = 1 if g > 1 else 0
    wt = np.empty((m, n))
    a = np.empty((m, n))
    b = np.zeros((m, n))
    for i in range(m):
        for k in range(n):
            qu = q[i, k + up]
            wt[i, k] = pw[i, k]
            if form == 0:
                a[i, k] = r_ch * qu * qu / pw[i, k]
            else:
                a[i, k] = r_ch * qu
                b[i, k] = pw[i, k] / qu
    if form == 0:
        u, _ = _cell_max(a, b, 0.0, w_floor, free, wt, p_total, 0.0)
        return u
    dmin = 0.0
    for i in range(m):
        dmin += np.min(b[i])
    e = eta
    bound = np.inf
    for _ in range(30):
        u, r = _cell_max(a, b, e, w_floor, free, wt, p_total, 1e-4 * e * dmin)
        bound = min(bound, e + max(u, 0.0) / dmin)
        if r <= e * (1.0 + 1e-9):
            break
        e = r
    return bound


@njit(cache=True)
def exact_allocation(
    offset,
    sigma,
    method,
    terms,
    dcol,
    comb,
    r_ch,
    w_floor,
    w_total,
    pmin,
    pmax,
    p_total,
    form,
    g,
    tol,
    max_nodes,
    polish,
):
    """Returns (w, P, grid optimum, its certified bound, a bound on the continuous problem,
    value after the off-grid polish, vertices solved, branch-and-bound nodes)."""
    m = offset.size
    pw, q = _grids(offset, sigma, method, terms, dcol, comb, pmin, pmax, g)
    free = w_total - np.sum(w_floor)
    best_w, best_k, grid_val, bound, visited, nodes = _solve_grid(
        pw, q, r_ch, w_floor, free, p_total, form, tol, max_nodes
    )
    cont = _continuous_bound(pw, q, r_ch, w_floor, free, p_total, form, grid_val)
    out_p = np.empty(m)
    for i in range(m):
        out_p[i] = pw[i, best_k[i]]
    best_val = grid_val
    ratio = np.exp((np.log(pmax[0]) - np.log(pmin[0])) / max(g - 1, 1)) if g > 1 else 1.0
    ratio = max(ratio, 1.0 + 1e-6)
    if polish:
        out_p, best_val = _polish(
            best_w,
            r_ch,
            out_p,
            pmin,
            pmax,
            p_total,
            ratio,
            offset,
            sigma,
            method,
            terms,
            dcol,
            comb,
            form,
        )
    return best_w, out_p, grid_val, bound, max(cont, best_val), best_val, visited, nodes
