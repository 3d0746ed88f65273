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

import numpy as np
from numba import njit

from agents.allocation.kernel import sensing_and_slope

MIN_Q = 1e-12


@njit(cache=True)
def _grids(offset, sigma, method, terms, dcol, comb, pmin, pmax, g):
    m = offset.size
    pw = np.empty((m, g))
    q = np.empty((m, g))
    for i in range(m):
        lo = np.log(pmin[i])
        hi = np.log(pmax[i])
        for k in range(g):
            x = lo + (hi - lo) * k / (g - 1) if g > 1 else lo
            p = np.exp(x)
            if k == g - 1:
                p = pmax[i]
            if k == 0:
                p = pmin[i]
            s, _ = sensing_and_slope(p, offset[i], sigma, method, terms)
            d = dcol * s if comb == 0 else dcol + s - dcol * s
            qi = 1.0 - d
            pw[i, k] = p
            q[i, k] = qi if qi > MIN_Q else MIN_Q
    return pw, q


@njit(cache=True)
def _relaxed(pw, v, p_total, lo, hi):
    """One branch-and-bound node: helper i's grid index restricted to [lo[i], hi[i]].

    Returns (value of a feasible point, envelope upper bound, its indices, the helper whose
    envelope segment was cut by the budget (-1: none) and the index to split it at)."""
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
    for _ in range(m):  # the feasible point: spend what is left, best single move first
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
def _knapsack(pw, v, p_total, tol, max_nodes):
    """max sum_i v[i, k_i] s.t. sum_i pw[i, k_i] <= p_total by branch and bound on the
    envelope relaxation: (value, certified upper bound, indices, nodes)."""
    m, g = v.shape
    cap = 2 * max_nodes + 2
    st_lo = np.empty((cap, m), dtype=np.int64)
    st_hi = np.empty((cap, m), dtype=np.int64)
    st_ub = np.empty(cap)
    st_lo[0, :] = 0
    st_hi[0, :] = g - 1
    st_ub[0] = np.inf
    top = 1
    best_val = -np.inf
    best_k = np.zeros(m, dtype=np.int64)
    nodes = 0
    while top > 0 and nodes < max_nodes:
        top -= 1
        if st_ub[top] <= best_val + tol * abs(best_val):
            continue
        lo = st_lo[top].copy()
        hi = st_hi[top].copy()
        nodes += 1
        val, ub, ks, cut, split = _relaxed(pw, v, p_total, lo, hi)
        if val > best_val:
            best_val = val
            best_k = ks.copy()
        if cut < 0 or ub <= best_val + tol * abs(best_val):
            continue
        st_lo[top] = lo
        st_hi[top] = hi
        st_hi[top, cut] = split
        st_ub[top] = ub
        st_lo[top + 1] = lo
        st_hi[top + 1] = hi
        st_lo[top + 1, cut] = split + 1
        st_ub[top + 1] = ub
        top += 2
    bound = best_val
    for t in range(top):  # nodes left open at the node limit keep their bounds
        if st_ub[t] > bound:
            bound = st_ub[t]
    return best_val, bound, best_k, nodes


@njit(cache=True)
def _total(c, r_ch, p, offset, sigma, method, terms, dcol, comb, form):
    num = 0.0
    den = 0.0
    for i in range(p.size):
        s, _ = sensing_and_slope(p[i], offset[i], sigma, method, terms)
        d = dcol * s if comb == 0 else dcol + s - dcol * s
        q = max(1.0 - d, MIN_Q)
        if form == 0:
            num += r_ch * c[i] * q * q / p[i]
        else:
            num += r_ch * c[i] * q
            den += p[i] / q
    return num if form == 0 else num / den


@njit(cache=True)
def _polish(c, r_ch, p, pmin, pmax, p_total, ratio, offset, sigma, method, terms, dcol, comb, form):
    """Off the grid: moves of one helper within a grid step (plus what the budget leaves) and
    transfers of a grid step between two helpers; only improvements are kept."""
    m = p.size
    best = _total(c, r_ch, p, offset, sigma, method, terms, dcol, comb, form)
    trial = p.copy()
    spent = 0.0
    for i in range(m):
        spent += p[i] * ratio
    first_j = 0 if spent > p_total else m  # transfers only where the budget can bind
    for _ in range(4):
        improved = False
        left = p_total
        for i in range(m):
            left -= p[i]
        left = max(left, 0.0)
        for i in range(m):
            for jj in range(first_j - 1, m):
                j = -1 if jj < first_j else jj
                if j == i or (j == -1 and jj != first_j - 1):
                    continue
                give = 0.0
                trial[:] = p
                if j >= 0:
                    trial[j] = max(pmin[j], p[j] / ratio)
                    give = p[j] - trial[j]
                    if give <= 0.0:
                        continue
                lo = max(pmin[i], p[i] / ratio)
                hi = min(pmax[i], p[i] + left + give)
                if hi <= lo:
                    continue
                a = lo
                b = hi
                gr = 0.6180339887498949
                x1 = b - gr * (b - a)
                x2 = a + gr * (b - a)
                trial[i] = x1
                f1 = _total(c, r_ch, trial, offset, sigma, method, terms, dcol, comb, form)
                trial[i] = x2
                f2 = _total(c, r_ch, trial, offset, sigma, method, terms, dcol, comb, form)
                for _it in range(40):
                    if f1 >= f2:
                        b = x2
                        x2 = x1
                        f2 = f1
                        x1 = b - gr * (b - a)
                        trial[i] = x1
                        f1 = _total(c, r_ch, trial, offset, sigma, method, terms, dcol, comb, form)
                    else:
                        a = x1
                        x1 = x2
                        f1 = f2
                        x2 = a + gr * (b - a)
                        trial[i] = x2
                        f2 = _total(c, r_ch, trial, offset, sigma, method, terms, dcol, comb, form)
                for x in (lo, hi, x1 if f1 >= f2 else x2):
                    trial[i] = x
                    tot = 0.0
                    for k in range(m):
                        tot += trial[k]
                    if tot > p_total:
                        continue
                    f = _total(c, r_ch, trial, offset, sigma, method, terms, dcol, comb, form)
                    if f > best * (1.0 + 1e-13):
                        best = f
                        p[:] = trial
                        improved = True
                        left = max(p_total - tot, 0.0)
        if not improved:
            break
    return p, best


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
    """Returns (w, P, grid optimum, its certified bound, value after the off-grid polish,
    vertices solved, branch-and-bound nodes)."""
    m = offset.size
    pw, q = _grids(offset, sigma, method, terms, dcol, comb, pmin, pmax, g)
    free = w_total
    for i in range(m):
        free -= w_floor[i]
    n_vert = m if free > 0 else 1
    # budget-free bound per vertex, to visit the promising ones first and prune the rest
    gmax = np.empty(m)
    for i in range(m):
        b = 0.0
        for k in range(g):
            x = q[i, k] * q[i, k] / pw[i, k] if form == 0 else q[i, k]
            if x > b:
                b = x
        gmax[i] = b
    dmin = 0.0
    for i in range(m):
        b = np.inf
        for k in range(g):
            x = pw[i, k] / q[i, k]
            if x < b:
                b = x
        dmin += b
    base = 0.0
    for i in range(m):
        base += r_ch * w_floor[i] * gmax[i]
    vb = np.empty(n_vert)
    for j in range(n_vert):
        vb[j] = base + (r_ch * free * gmax[j] if free > 0 else 0.0)
        if form == 1:
            vb[j] /= dmin
    order = np.argsort(-vb)
    best_val = -np.inf
    best_bound = -np.inf
    best_w = np.zeros(m)
    best_k = np.zeros(m, dtype=np.int64)
    visited = 0
    solves = 0
    c = np.empty(m)
    v = np.empty((m, g))
    for t in range(n_vert):
        j = order[t]
        if vb[j] <= best_val:
            break  # every later vertex is bounded by its budget-free value, hence pruned
        visited += 1
        for i in range(m):
            c[i] = w_floor[i] + (free if (free > 0 and i == j) else 0)
        if form == 0:
            for i in range(m):
                for k in range(g):
                    v[i, k] = r_ch * c[i] * q[i, k] * q[i, k] / pw[i, k]
            val, ub, ks, nn = _knapsack(pw, v, p_total, tol, max_nodes)
            solves += nn
        else:
            eta = 0.0
            ks = np.zeros(m, dtype=np.int64)
            val = 0.0
            for _ in range(60):
                for i in range(m):
                    for k in range(g):
                        v[i, k] = r_ch * c[i] * q[i, k] - eta * pw[i, k] / q[i, k]
                _, _, kk, nn = _knapsack(pw, v, p_total, tol, max_nodes)
                solves += nn
                num = 0.0
                den = 0.0
                for i in range(m):
                    num += r_ch * c[i] * q[i, kk[i]]
                    den += pw[i, kk[i]] / q[i, kk[i]]
                ratio = num / den
                if ratio <= eta * (1.0 + 1e-13):
                    break
                eta = ratio
                val = ratio
                ks = kk.copy()
            for i in range(m):
                for k in range(g):
                    v[i, k] = r_ch * c[i] * q[i, k] - val * pw[i, k] / q[i, k]
            _, ub_in, _, nn = _knapsack(pw, v, p_total, tol, max_nodes)
            solves += nn
            ub = val + max(ub_in, 0.0) / dmin
        if ub > best_bound:
            best_bound = ub
        if val > best_val:
            best_val = val
            best_k = ks.copy()
            for i in range(m):
                best_w[i] = c[i]
    # pruned vertices are bounded by their budget-free values (all <= best_val)
    out_p = np.empty(m)
    for i in range(m):
        out_p[i] = pw[i, best_k[i]]
    if best_bound < best_val:
        best_bound = best_val
    grid_val = best_val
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
    return best_w, out_p, grid_val, best_bound, best_val, visited, solves
