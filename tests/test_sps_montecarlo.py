"""The SPS Monte Carlo against the paper's formula, the link model and the published simulation.

The published curves (Gonzalez-Martin et al., IEEE TVT 2019, figure data of msepulcre/C-V2X,
copied in /work/shared/REFERENCES.md): 190 B, 10 Hz, 23 dBm, 4 subchannels, 10 MHz,
WINNER+ B1 at 5.91 GHz, P_SEN -90.5 dBm. CI runs a short version; ``MAVSIM_SLOW=1`` the long one.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy import stats

from transport.cv2x import Cv2xParams, LinkModel
from transport.cv2x.paper import available_rbs, paper_collision_error
from transport.cv2x.sps_montecarlo import SpsConfig, simulate_sps, simulate_sps_seeds

Z999 = stats.norm.ppf(1 - 0.0005)
DISTANCES_M = (100, 200, 300, 400, 500)
PUBLISHED_SIMULATION_PDR = {
    0.1: (0.979, 0.970, 0.937, 0.856, 0.644),
    0.2: (0.945, 0.910, 0.802, 0.663, 0.473),
    0.3: (0.934, 0.875, 0.724, 0.550, 0.366),
}


def published_gap(beta: float, periods: int, seeds: int) -> np.ndarray:
    """MC PDR minus the published simulation's at 100..500 m (2 km ring, 10 m bins)."""
    params = Cv2xParams(tx_power_dbm=23.0, density_per_m=beta)
    cfg = SpsConfig(n_vehicles=round(2000 * beta), periods=periods, bin_m=10.0)
    rngs = [np.random.default_rng(np.random.SeedSequence([28, k])) for k in range(seeds)]
    res = simulate_sps_seeds(params, cfg, rngs)
    mc = np.array([res.pdr[res.at(d)] for d in DISTANCES_M])
    return mc - np.array(PUBLISHED_SIMULATION_PDR[beta])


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


@pytest.mark.parametrize("beta", [0.1, 0.2, 0.3])
def test_matches_published_simulation_short(beta):
    """A short run (1 seed, 15 periods): every point within 0.06, the mean within 0.035."""
    gap = published_gap(beta, periods=15, seeds=1)
    assert np.max(np.abs(gap)) <= 0.06, gap
    assert np.mean(np.abs(gap)) <= 0.035, gap


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("MAVSIM_SLOW"), reason="exhaustive: MAVSIM_SLOW=1 runs it")
@pytest.mark.parametrize("beta", [0.1, 0.2, 0.3])
def test_matches_published_simulation_exhaustive(beta):
    """4 seeds x 150 periods: the issue's 0.03 floor (see docs/TRANSPORT.md for the misses)."""
    gap = published_gap(beta, periods=150, seeds=4)
    assert np.max(np.abs(gap)) <= 0.03, gap
