"""numba kernel of the SPS Monte Carlo: one reservation period, subframe by subframe.

``transport/cv2x/sps_montecarlo.py`` owns the state, draws every random number from the
caller's ``np.random.Generator`` and calls ``run_period`` once per 100 ms period. The kernel
never touches a global random state: ties between equal RSSI values are broken with a
splitmix64 hash of a per-period seed drawn by the caller.

Per subframe t (offset f = t mod RRI):
1. the transmitters are the vehicles whose next transmission is at t;
2. the vehicles whose packet is generated at t count their reselection counter down; at 0 they
   keep their resource with ``keep_probability`` or reselect among the resources of
   [t + 1, t + RRI] from what they sensed over the last ``window`` periods (1000 ms);
3. every transmission reaches every other vehicle with i.i.d. log-normal shadowing: it is
   recorded in the receivers' sensing history (S-RSSI per subframe and subchannel, the
   decoded SCI's RSRP) and its fate per tallied receiver is drawn: half duplex, sensing,
   propagation (BLER at the SNR), collision (BLER at the SINR with every co-channel
   transmission as interference).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_MASK64 = np.uint64(0xFFFFFFFFFFFFFFFF)


@njit(cache=True)
def _splitmix(x):
    x = (x + np.uint64(0x9E3779B97F4A7C15)) & _MASK64
    z = x
    z = ((z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & _MASK64
    z = ((z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & _MASK64
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def _interp(x, xs, ys):
    if x <= xs[0]:
        return ys[0]
    n = xs.size
    if x >= xs[n - 1]:
        return ys[n - 1]
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    t = (x - xs[lo]) / (xs[hi] - xs[lo])
    return ys[lo] + t * (ys[hi] - ys[lo])


@njit(cache=True)
def _reselect(
    m,
    t,
    rri,
    n_sub,
    window,
    hist,
    monitored,
    sci_rsrp,
    sci_time,
    usable,
    sensing,
    rsrp_threshold_dbm,
    threshold_step_db,
    n_cand,
    u_pick,
    tie_seed,
    sci_age,
    random_candidates,
):
    """Index (offset * n_sub + subchannel) of the resource vehicle ``m`` selects at ``t``."""
    n_res = rri * n_sub
    n_usable = 0
    for r in range(n_res):
        if usable[r]:
            n_usable += 1
    if not sensing:  # uniform among the usable resources
        k = int(u_pick * n_usable)
        for r in range(n_res):
            if usable[r]:
                if k == 0:
                    return r
                k -= 1
        return n_res - 1
    # resources in subframes the vehicle did not monitor (it transmitted) are excluded
    excluded = np.zeros(n_res, dtype=np.bool_)
    for f in range(rri):
        skip = False
        for w in range(window):
            if not monitored[m, f, w]:
                skip = True
        for c in range(n_sub):
            if skip or not usable[f * n_sub + c]:
                excluded[f * n_sub + c] = True
    # SCIs decoded in the last period announce reservations in the selection window
    thr = rsrp_threshold_dbm
    need = min(n_cand, n_usable)
    while True:
        avail = 0
        for r in range(n_res):
            if excluded[r]:
                continue
            f = r // n_sub
            c = r - f * n_sub
            if sci_time[m, f, c] >= t - sci_age and sci_rsrp[m, f, c] > thr:
                continue
            avail += 1
        if avail >= need or thr > 100.0:
            break
        thr += threshold_step_db
    # S-RSSI averaged over the monitored occurrences in the sensing window
    score = np.full(n_res, np.inf)
    for r in range(n_res):
        if excluded[r]:
            continue
        f = r // n_sub
        c = r - f * n_sub
        if sci_time[m, f, c] >= t - sci_age and sci_rsrp[m, f, c] > thr:
            continue
        tot = 0.0
        cnt = 0
        for w in range(window):
            if monitored[m, f, w]:
                tot += hist[m, f, c, w]
                cnt += 1
        rssi = tot / max(cnt, 1)
        h = _splitmix(tie_seed ^ np.uint64(r))
        if random_candidates:  # diagnostic: a uniform subset of the non-excluded resources
            score[r] = float(h >> np.uint64(11)) / 9007199254740992.0
            continue
        score[r] = rssi * (1.0 + 1e-9 * (float(h >> np.uint64(11)) / 9007199254740992.0))
        if rssi == 0.0:
            score[r] = 1e-300 * (float(h >> np.uint64(11)) / 9007199254740992.0)
    order = np.argsort(score)
    k_avail = 0
    for r in range(n_res):
        if np.isfinite(score[r]):
            k_avail += 1
    k = min(n_cand, k_avail)
    if k == 0:
        return int(u_pick * n_res)
    return order[int(u_pick * k)]


@njit(cache=True)
def run_period(
    period,
    rri,
    n_sub,
    window,
    gen_offset,
    res,
    next_tx,
    counter,
    tx_in_period,
    mean_rx_dbm,
    tally_bin,
    shadow_db,
    u_fate,
    u_keep,
    u_pick,
    new_counter,
    tie_seed,
    hist,
    monitored,
    sci_rsrp,
    sci_time,
    usable,
    sensing,
    keep_probability,
    rsrp_threshold_dbm,
    threshold_step_db,
    n_cand,
    sensing_threshold_dbm,
    noise_dbm,
    bler_x,
    bler_y,
    collision_by_resource,
    tally,
    sent,
    lost,
    first_stats,
    sci_age,
    random_candidates,
    interferes,
):
    """Simulate subframes ``period * rri .. period * rri + rri - 1``, updating state in place.

    ``first_stats``: [transmissions of vehicle 0, of those sharing its resource, sum over
    vehicle 0's transmissions of the busy share of the subframe's subchannels it sensed].
    """
    n = res.size
    noise_mw = 10.0 ** (noise_dbm / 10.0)
    tx_list = np.empty(n, dtype=np.int64)
    tx_mw = np.zeros((n_sub, n))  # per subchannel, power each vehicle receives this subframe
    slot = period % window
    tx_in_period[:] = 0
    for f in range(rri):
        t = period * rri + f
        n_tx = 0
        for j in range(n):
            if next_tx[j] == t:
                tx_list[n_tx] = j
                n_tx += 1
        # packet generation: count down, keep or reselect, schedule in [t + 1, t + rri]
        for j in range(n):
            if gen_offset[j] != f:
                continue
            if counter[j] <= 0:
                counter[j] = new_counter[j]
                if u_keep[j] >= keep_probability:
                    res[j] = _reselect(
                        j,
                        t,
                        rri,
                        n_sub,
                        window,
                        hist,
                        monitored,
                        sci_rsrp,
                        sci_time,
                        usable,
                        sensing,
                        rsrp_threshold_dbm,
                        threshold_step_db,
                        n_cand,
                        u_pick[j],
                        _splitmix(tie_seed ^ np.uint64(j * 7919 + 1)),
                        sci_age,
                        random_candidates,
                    )
            counter[j] -= 1
            off = res[j] // n_sub
            delay = (off - f) % rri
            next_tx[j] = t + (delay if delay > 0 else rri)
        # this subframe's sensing slot starts empty and monitored
        for i in range(n):
            for c in range(n_sub):
                hist[i, f, c, slot] = 0.0
                tx_mw[c, i] = 0.0
            monitored[i, f, slot] = True
        for a in range(n_tx):
            monitored[tx_list[a], f, slot] = False
        # received powers
        for a in range(n_tx):
            j = tx_list[a]
            c = res[j] % n_sub
            sign = 1.0 if tx_in_period[j] == 0 else -1.0
            for i in range(n):
                if i == j:
                    continue
                rx = mean_rx_dbm[j, i] - sign * shadow_db[j, i]
                p_mw = 10.0 ** (rx / 10.0)
                if interferes[j, i]:
                    tx_mw[c, i] += p_mw
                if monitored[i, f, slot]:
                    hist[i, f, c, slot] += p_mw
                    if rx >= sensing_threshold_dbm:
                        if sci_time[i, f, c] != t or rx > sci_rsrp[i, f, c]:
                            sci_rsrp[i, f, c] = rx
                        sci_time[i, f, c] = t
        # fates of the tallied pairs
        for a in range(n_tx):
            j = tx_list[a]
            c = res[j] % n_sub
            sign = 1.0 if tx_in_period[j] == 0 else -1.0
            if j == 0:
                first_stats[0] += 1.0
                shared = False
                busy = 0
                for b in range(n_tx):
                    if b != a and res[tx_list[b]] % n_sub == c:
                        shared = True
                for cc in range(n_sub):
                    if 10.0 * math.log10(max(tx_mw[cc, 0], 1e-300)) > -94.0:
                        busy += 1
                if shared:
                    first_stats[1] += 1.0
                first_stats[2] += busy / n_sub
            if not tally:
                continue
            for i in range(n):
                b = tally_bin[j, i]
                if b < 0:
                    continue
                sent[b] += 1
                if not monitored[i, f, slot]:
                    lost[b, 0] += 1
                    continue
                rx = mean_rx_dbm[j, i] - sign * shadow_db[j, i]
                if rx < sensing_threshold_dbm:
                    lost[b, 1] += 1
                    continue
                u = u_fate[j, i]
                if u < _interp(rx - noise_dbm, bler_x, bler_y):
                    lost[b, 2] += 1
                    continue
                p_mw = 10.0 ** (rx / 10.0)
                interf = tx_mw[c, i] - p_mw
                if interf < 0.0:
                    interf = 0.0
                if collision_by_resource:
                    if interf > 1e-30:
                        lost[b, 3] += 1
                else:
                    sinr = rx - 10.0 * math.log10(interf + noise_mw)
                    if u < _interp(sinr, bler_x, bler_y):
                        lost[b, 3] += 1
        for a in range(n_tx):
            tx_in_period[tx_list[a]] += 1
