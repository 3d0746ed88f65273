"""Tests of the C-V2X link model against independent evaluations and the Monte-Carlo SPS.

Statistical checks are two-sided at level 1e-3 (99.9 % intervals) with fixed seeds.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from transport.cv2x import CAUSES, PAPER_CAUSE, Cv2xParams, LinkModel
from transport.cv2x.bler import bler, propagation_error
from transport.cv2x.collision import gonzalez_martin_collision, reselection_weight
from transport.cv2x.paper import (
    available_rbs,
    paper_collision_error,
    paper_energy_j,
    paper_throughput,
    paper_total_error,
)
from transport.cv2x.pathloss import (
    breakpoint_distance_m,
    generic_pathloss_db,
    winner_b1_pathloss_db,
)
from transport.cv2x.sensing import erf_taylor, sensing_error
from transport.cv2x.transport_block import bits_per_rb, split_payload, transport_block_bytes
from transport.units import db_to_ratio, dbm_to_mw, dbm_to_w, mw_to_dbm, noise_power_dbm

Z999 = stats.norm.ppf(1 - 0.0005)


def _winner_scalar(d: float) -> float:
    """WINNER+ B1 written out again from the reference description, one distance at a time."""
    d = max(d, 3.0)
    fc = 5.91e9
    if d < 4 * 1.5 * 1.5 * fc / 3e8:
        pl = 22.7 * math.log10(d) + 27 + 20 * math.log10(5.91)
    else:
        pl = 40 * math.log10(d) + 7.56 - 2 * 17.3 * math.log10(1.5) + 2.7 * math.log10(5.91)
    return max(pl, 20 * math.log10(d) + 46.4 + 20 * math.log10(5.91 / 5))


def test_units_round_trip_and_noise_floor():
    p = np.array([-95.0, 0.0, 23.0])
    assert np.allclose(mw_to_dbm(dbm_to_mw(p)), p)
    assert dbm_to_mw(23.0) == pytest.approx(199.526, rel=1e-5)
    assert dbm_to_w(30.0) == pytest.approx(1.0)
    assert db_to_ratio(3.0) == pytest.approx(1.995, rel=1e-3)
    assert noise_power_dbm(10e6, 9.0) == pytest.approx(-95.0, abs=0.01)
    assert noise_power_dbm(2e6, 9.0) == pytest.approx(-95 - 10 * math.log10(50 / 10), abs=0.01)


def test_winner_b1_matches_independent_evaluation():
    assert breakpoint_distance_m(5.91e9, 1.5, 1.5) == pytest.approx(177.3, abs=0.05)
    d = np.array([0.0, 1.0, 3.0, 10.0, 50.0, 177.0, 177.4, 250.0, 500.0, 1000.0, -120.0])
    expected = np.array([_winner_scalar(abs(x)) for x in d])
    assert np.allclose(winner_b1_pathloss_db(d), expected, atol=1e-9)
    assert winner_b1_pathloss_db(0.5) == winner_b1_pathloss_db(3.0)  # clamp at 3 m
    pl = winner_b1_pathloss_db(np.linspace(3, 1500, 500))
    assert np.all(np.diff(pl) > 0)


def test_generic_pathloss_is_the_papers_formula():
    assert generic_pathloss_db(100.0, 3.5, 40.0) == pytest.approx(10 * math.log10(100**3.5) + 40)
    m = LinkModel(Cv2xParams(pathloss_model="generic", pathloss_exponent=2.0))
    assert m.pathloss_db(10.0) == pytest.approx(20.0 + 47.87)


def test_sensing_error_vs_distance_at_23_dbm_matches_independent_q_function():
    d = np.arange(0.0, 1001.0, 25.0)
    pl = np.array([_winner_scalar(x) for x in d])
    # independent: P(P_rx < P_SEN) with P_rx ~ N(23 - PL, 3 dB)
    expected = stats.norm.cdf(-90.5, loc=23.0 - pl, scale=3.0)
    got = LinkModel(Cv2xParams(tx_power_dbm=23.0)).evaluate(d).delta_sen
    assert np.allclose(got, expected, atol=1e-12, rtol=1e-9)
    assert got[d == 500][0] == pytest.approx(0.2535, abs=5e-4)  # 23 - 111.47 vs -90.5
    assert np.all(np.diff(got) >= 0) and got[0] < 1e-12 and got[-1] > 0.99


def test_erf_taylor_series_and_the_papers_first_term():
    x = np.linspace(-1.5, 1.5, 31)
    assert np.allclose(erf_taylor(x, 1), np.clip(2 * x / math.sqrt(math.pi), -1, 1))
    assert np.allclose(erf_taylor(x, 30), stats.norm.cdf(x * math.sqrt(2)) * 2 - 1, atol=1e-9)
    assert np.all(np.abs(erf_taylor(np.linspace(-5, 5, 11), 1)) <= 1.0)
    margin_db = np.array([-1.0, 0.0, 1.0])  # P_tx - PL - P_SEN near 0: first order is good
    pl = 23.0 + 90.5 - margin_db
    series = sensing_error(23.0, pl, method="taylor", taylor_terms=1)
    exact = sensing_error(23.0, pl)
    assert np.allclose(series, exact, atol=0.005) and series[1] == 0.5
    # 6 dB of margin: the one-term series saturates (delta_SEN = 0), erf gives 2.3 %
    assert sensing_error(23.0, 23.0 + 90.5 - 6.0, method="taylor") == 0.0
    assert sensing_error(23.0, 23.0 + 90.5 - 6.0) == pytest.approx(0.02275, abs=1e-4)
    m = LinkModel(Cv2xParams(erf_method="taylor", taylor_terms=40))
    d = np.array([300.0, 500.0, 700.0])
    assert np.allclose(m.evaluate(d).delta_sen, LinkModel().evaluate(d).delta_sen, atol=1e-6)


def test_paper_collision_formula_against_enumeration():
    assert available_rbs(100, 4, 0.2) == pytest.approx(320.0)
    assert paper_collision_error(320.0, 3) == pytest.approx(1 - (319 / 320) ** 2)
    assert paper_collision_error(100.0, 1) == 0.0
    for w_t, m in [(4, 3), (5, 4), (3, 2)]:
        picks = itertools.product(range(w_t), repeat=m)
        hits = [any(p[0] == q for q in p[1:]) for p in picks]
        assert paper_collision_error(w_t, m) == pytest.approx(np.mean(hits), abs=1e-12)


def test_paper_total_error_throughput_energy():
    assert paper_total_error(0.1, 0.5) == pytest.approx(0.05)
    assert paper_throughput(180e3, 10, 0.05) == pytest.approx(180e3 * 10 * 0.95)
    assert paper_energy_j(23.0, 0.1, 0.05) == pytest.approx(0.19953 * 0.1 / 0.95, rel=1e-4)
    assert paper_energy_j(23.0, 0.1, 1.0) == np.inf
    m = LinkModel(Cv2xParams(combination="paper", collision_model="paper"))
    e = m.evaluate(np.array([100.0, 500.0]), n_transmitters=3)
    assert np.allclose(e.pdr, 1 - e.delta_col * e.delta_sen)
    assert list(e.loss_shares()) == [PAPER_CAUSE]


def test_independent_combination_is_product_and_shares_sum():
    m = LinkModel(Cv2xParams())
    d = np.linspace(0, 800, 81)
    e = m.evaluate(d, tx_power_dbm=np.linspace(10, 23, 81))
    prod = (1 - e.delta_hd) * (1 - e.delta_sen) * (1 - e.delta_pro) * (1 - e.delta_col)
    assert np.allclose(e.pdr, prod)
    shares = e.loss_shares()
    assert list(shares) == list(CAUSES)
    assert np.allclose(sum(shares.values()), 1 - e.pdr)
    assert np.allclose(e.delta_hd, 0.01)
    assert np.all(np.diff(e.pdr) <= 1e-12)  # farther and weaker: never better


def test_bler_curve_and_propagation_error():
    assert bler(-10.0) == 1.0 and bler(30.0) == 1e-4 and bler(7.0) == pytest.approx(0.265)
    # far above P_SEN and noise: BLER floor; at P_SEN the SNR is ~11.5 dB
    assert propagation_error(-40.0, -102.0) == pytest.approx(1e-4)
    mid = propagation_error(-90.5, -102.0)
    assert 0.005 < mid < 0.02


def test_gonzalez_martin_collision_properties():
    d = np.array([0.0, 100.0, 300.0, 500.0])
    low = gonzalez_martin_collision(d, Cv2xParams(density_per_m=0.1, tx_power_dbm=20))
    high = gonzalez_martin_collision(d, Cv2xParams(density_per_m=0.3, tx_power_dbm=20))
    assert 0.15 < low.cbr < 0.3 and 0.5 < high.cbr < 0.75  # denser: busier
    assert np.all(np.diff(low.collision) > 0) and np.all(high.collision > low.collision)
    assert reselection_weight(0.1) == 0 and reselection_weight(0.45) == pytest.approx(0.5)
    assert reselection_weight(0.9) == 1.0


def test_transport_block_table():
    assert bits_per_rb("qpsk_r0.7") == 151 and bits_per_rb("qpsk_r0.5") == 108
    assert transport_block_bytes(10) == 185  # ~ the 190-byte packets of Gonzalez-Martin
    assert transport_block_bytes(50, "16qam_r0.7") == (50 * 302 - 24) // 8
    with pytest.raises(ValueError):
        transport_block_bytes(0)
    parts = split_payload(bytes(range(250)) * 3, 186)
    assert [len(p) for p in parts] == [186, 186, 186, 186, 6] and b"".join(parts) == bytes(
        range(250)
    ) * 3


def test_link_model_vectorised_matches_one_at_a_time():
    """One call over a million distances gives each distance's own evaluation (the speed
    floor, 1e6 evaluations/s, is `mavsim bench transport`'s ``link`` block, not a timed test)."""
    m = LinkModel()
    d = np.random.default_rng(0).uniform(0, 1000, 1_000_000)
    whole = m.evaluate(d)
    picks = np.random.default_rng(1).choice(d.size, 50, replace=False)
    for i in picks:
        one = m.evaluate(d[i : i + 1])
        assert one.pdr[0] == pytest.approx(whole.pdr[i], rel=1e-12, abs=1e-15)


def test_params_reject_bad_values():
    for bad in (
        {"pathloss_model": "x"},
        {"combination": "sum"},
        {"collision_model": "?"},
        {"channel_busy_ratio": 1.0},
        {"packet_rbs": 0},
        {"bler_coding": 3},
    ):
        with pytest.raises(ValueError):
            Cv2xParams(**bad)


def test_one_link_at_its_power_equals_the_same_link_among_many():
    """A packet's single-link evaluation (cached curve, no grouping) gives exactly what the
    link gets inside a batch of links at mixed powers."""
    model = LinkModel(Cv2xParams(density_per_m=0.06, collision_at_link_power=True))
    rng = np.random.default_rng(4)
    dist = rng.uniform(5.0, 900.0, 40)
    power = rng.choice([-3.0, 10.0, 17.4, 23.0], 40)
    batch = model.evaluate(dist, power, n_transmitters=4)
    shares = batch.loss_shares()
    for i in range(dist.size):
        one = model.evaluate(np.array([dist[i]]), power[i], n_transmitters=4)
        assert one.pdr[0] == batch.pdr[i] and one.delta_col[0] == batch.delta_col[i]
        for cause, v in one.loss_shares().items():
            assert v[0] == shares[cause][i]
