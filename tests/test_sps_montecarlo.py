"""The SPS Monte Carlo against the paper's formula, the link model and the published simulation.

The published curves (Gonzalez-Martin et al., IEEE TVT 2019, figure data of msepulcre/C-V2X,
copied in /work/shared/REFERENCES.md): 190 B, 10 Hz, 23 dBm, 4 subchannels, 10 MHz,
WINNER+ B1 at 5.91 GHz, P_SEN -90.5 dBm. The Monte Carlo is tallied in the figures' bins (25 m
wide, centred on multiples of 25 m, receivers up to 500 m: the 500 m point covers 487.5-500 m)
on a 5 km ring (docs/TRANSPORT.md: shorter rings are not converged). CI runs a short version;
``MAVSIM_SLOW=1`` the long one.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy import stats

from transport.cv2x import Cv2xParams, LinkModel
from transport.cv2x.paper import available_rbs, paper_collision_error
from transport.cv2x.sps_montecarlo import (
    SpsConfig,
    _geometry,
    reselection_counter_range,
    simulate_sps,
    simulate_sps_seeds,
)

Z999 = stats.norm.ppf(1 - 0.0005)
DISTANCES_M = (100, 200, 300, 400, 500)
PUBLISHED_SIMULATION_PDR = {
    0.1: (0.979, 0.970, 0.937, 0.856, 0.644),
    0.2: (0.945, 0.910, 0.802, 0.663, 0.473),
    0.3: (0.934, 0.875, 0.724, 0.550, 0.366),
}


# msepulcre/C-V2X simulations/4subchannels/20dBm/FALLOS_LOS_D2D_*vehpkm_16Alg_0.1s_1520bit.fig:
# 1 - (half duplex + sensing + propagation + collision), as CV2XMode4.m computes it.
PUBLISHED_SIMULATION_PDR_20DBM = {
    0.1: (0.980, 0.968, 0.916, 0.715, 0.331),
    0.2: (0.945, 0.906, 0.784, 0.558, 0.247),
    0.3: (0.924, 0.844, 0.673, 0.451, 0.197),
}
RING_M = 5000.0
PUBLISHED_BIN_M = 25.0
# Points where the Monte Carlo does not reach the published simulation within 0.03, with the
# tolerance docs/TRANSPORT.md derives for each (and why the published side is the one off).
DOCUMENTED_TOLERANCE = {(0.3, 500): 0.045}


def published_gap(
    beta: float, periods: int, seeds: int, tx_power_dbm: float = 23.0
) -> tuple[np.ndarray, np.ndarray]:
    """MC PDR minus the published simulation's at 100..500 m, and the MC's standard error."""
    params = Cv2xParams(tx_power_dbm=tx_power_dbm, density_per_m=beta)
    cfg = SpsConfig(
        n_vehicles=round(RING_M * beta),
        periods=periods,
        warmup_periods=20,  # 10 is too short: the random initial resources still collide
        bin_m=PUBLISHED_BIN_M,
        max_distance_m=500.0,
    )
    rngs = [np.random.default_rng(np.random.SeedSequence([28, k])) for k in range(seeds)]
    res = simulate_sps_seeds(params, cfg, rngs)
    idx = [res.at(d) for d in DISTANCES_M]
    published = PUBLISHED_SIMULATION_PDR if tx_power_dbm == 23.0 else PUBLISHED_SIMULATION_PDR_20DBM
    gap = res.pdr[idx] - np.array(published[beta])
    return gap, res.pdr_standard_error[idx]


def test_random_selection_matches_paper_collision_formula():
    """Uniform selection among w_T = theta W (1 - CBR) resources: the paper's assumption."""
    params = Cv2xParams(subchannels=4, packet_rate_hz=10.0, density_per_m=0.1)
    m, cbr = 8, 0.2
    cfg = SpsConfig(
        n_vehicles=m,
        periods=6000,
        warmup_periods=0,
        sensing=False,
        counter_min=1,
        counter_max=1,
        unavailable_fraction=cbr,
        max_distance_m=10,
        placement="equal",
    )
    res = simulate_sps(params, cfg, np.random.default_rng(11))
    p = float(paper_collision_error(available_rbs(100, 4, cbr), m))
    lo, hi = stats.binom.interval(0.999, res.first_transmissions, p)
    assert abs(res.first_transmissions - 6000) <= 1
    assert lo <= res.shared_first <= hi, (res.shared_resource_rate, p)


@pytest.fixture(scope="module")
def sps_run():
    params = Cv2xParams(tx_power_dbm=23.0, density_per_m=0.1)
    cfg = SpsConfig(n_vehicles=200, periods=40, bin_m=10.0)
    return params, simulate_sps(params, cfg, np.random.default_rng(5))


def test_sensing_and_propagation_match_the_link_model(sps_run):
    params, res = sps_run
    e = LinkModel(params).evaluate(res.distance_m)
    for cause, analytic in [("sensing", e.delta_sen), ("propagation", e.delta_pro)]:
        rate, n = res.conditional_rate(cause)
        expected = float(np.sum(analytic * n))
        sd = math.sqrt(float(np.sum(analytic * (1 - analytic) * n)))
        observed = float(np.sum(rate * n))
        assert abs(observed - expected) <= Z999 * sd + 3, (cause, observed, expected)


def test_half_duplex_and_cbr_are_plausible(sps_run):
    """HD: the receiver sends in the same subframe; SPS spreads neighbours over subframes."""
    _, res = sps_run
    hd = float(res.rate("half_duplex").mean())
    assert 0.006 <= hd <= 0.011, hd
    assert 0.15 <= res.cbr <= 0.4, res.cbr  # Gonzalez-Martin's model: 0.23 at 0.1 veh/m
    col = res.rate("collision")
    assert col[res.at(100)] < col[res.at(400)]  # farther receivers meet more hidden terminals


def test_same_seed_same_tallies():
    params = Cv2xParams(density_per_m=0.1)
    cfg = SpsConfig(n_vehicles=60, periods=3, warmup_periods=10)
    a = simulate_sps(params, cfg, np.random.default_rng(3))
    b = simulate_sps(params, cfg, np.random.default_rng(3))
    assert np.array_equal(a.lost, b.lost) and np.array_equal(a.sent, b.sent)


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="counter"):
        SpsConfig(counter_min=0)
    with pytest.raises(ValueError, match="placement"):
        SpsConfig(placement="grid")  # type: ignore[arg-type]


def test_reselection_counter_follows_the_reservation_interval():
    """TS 36.321 5.14.1.1: the mean counter is the packets sent per second (GM eq. 24's tau)."""
    assert reselection_counter_range(100) == (5, 15)
    assert reselection_counter_range(50) == (10, 30)
    assert reselection_counter_range(20) == (25, 75)
    with pytest.raises(ValueError, match="both"):
        SpsConfig(counter_min=3)


def test_last_bin_is_cut_at_the_largest_distance():
    """25 m bins up to 500 m: the 500 m bin holds 487.5-500 m, half the pairs of the others."""
    params = Cv2xParams(density_per_m=0.1)
    cfg = SpsConfig(n_vehicles=400, bin_m=25.0, max_distance_m=500.0)
    _, tally_bin, centres, dist = _geometry(params, cfg, np.random.default_rng(2))
    assert centres[-1] == 500.0
    assert dist[tally_bin >= 0].max() <= 500.0
    counts = np.bincount(tally_bin[tally_bin >= 0], minlength=centres.size)
    assert 0.4 <= counts[-1] / counts[-5:-1].mean() <= 0.6, counts


def test_standard_error_comes_from_independent_runs():
    params = Cv2xParams(density_per_m=0.1)
    cfg = SpsConfig(n_vehicles=60, periods=3, warmup_periods=10, bin_m=25.0)
    rngs = [np.random.default_rng(k) for k in range(3)]
    res = simulate_sps_seeds(params, cfg, rngs)
    assert res.seed_pdr is not None and res.seed_pdr.shape == (3, res.distance_m.size)
    assert np.all(np.isfinite(res.pdr_standard_error))
    assert np.isnan(simulate_sps(params, cfg, rngs[0]).pdr_standard_error).all()


@pytest.mark.parametrize("beta", [0.1, 0.2, 0.3])
def test_matches_published_simulation_short(beta):
    """A short run (1 seed, 20 + 10 periods): every point within 0.06, the mean within 0.03."""
    gap, _ = published_gap(beta, periods=10, seeds=1)
    assert np.max(np.abs(gap)) <= 0.06, gap
    assert np.mean(np.abs(gap)) <= 0.03, gap


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("MAVSIM_SLOW"), reason="exhaustive: MAVSIM_SLOW=1 runs it")
@pytest.mark.parametrize("beta", [0.1, 0.2, 0.3])
def test_matches_published_simulation_exhaustive(beta):
    """8 seeds x 150 periods: 0.03 at every point but those of DOCUMENTED_TOLERANCE."""
    gap, se = published_gap(beta, periods=150, seeds=8)
    assert np.all(se <= 0.003), se  # the Monte Carlo's own error is << 0.01
    for d, g in zip(DISTANCES_M, gap, strict=True):
        assert abs(g) <= DOCUMENTED_TOLERANCE.get((beta, d), 0.03), (beta, d, g, gap)


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("MAVSIM_SLOW"), reason="exhaustive: MAVSIM_SLOW=1 runs it")
@pytest.mark.parametrize("beta", [0.1, 0.2, 0.3])
def test_matches_published_simulation_at_20_dbm(beta):
    """Another power, 4 seeds x 100 periods: 0.03 at every point (docs/TRANSPORT.md)."""
    gap, se = published_gap(beta, periods=100, seeds=4, tx_power_dbm=20.0)
    assert np.all(se <= 0.003), se
    assert np.max(np.abs(gap)) <= 0.03, gap
