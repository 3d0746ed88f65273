"""Tests of the traffic world: the paper's PPP / truncated-Gaussian traffic model, the world's
derived quantities (positions, visual range, volunteers), seeding, pedestrians and roads.

Statistical tests use fixed seeds, so each run is deterministic. Every statistical check is
a two-sided test at level ALPHA = 1e-3 (z = 3.29 for CLT intervals, p > 1e-3 for KS /
chi-square tests): a test with k such checks would fail for a fresh seed with probability
at most k * 0.1 %, well below 1 %, while the sample sizes keep the intervals tight enough
(a few per cent of the quantity tested) to catch real mistakes.
"""

from __future__ import annotations

import re
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, stats

from mavsim.scene import parse_scene
from mavsim.scene.schema import Road as RoadSpec
from mavsim.scene.schema import SpeedDistribution
from mavsim.seeding import CONCERNS, rng_for, seed_streams
from mavsim.world import EGO_INDEX, Road, World
from mavsim.world.entities import PLACEMENTS, VEHICLE_KINDS
from mavsim.world.populate import (
    populate_pedestrians,
    populate_roadside,
    populate_vehicles,
)
from mavsim.world.road import TABLE_STEP_M
from mavsim.world.traffic import sample_ppp_positions, sample_speeds_mps, truncnorm_mean_mps

ALPHA = 1e-3
Z = float(stats.norm.ppf(1.0 - ALPHA / 2.0))  # 3.29
REPO = Path(__file__).resolve().parents[1]


def make_world(**sections) -> World:
    return World.from_scene(parse_scene(dict(sections)))


def ppp_gaps(rng: np.random.Generator, rho: float, a: float, b: float, g: float) -> np.ndarray:
    pts = sample_ppp_positions(rng, rho, a, b, g)
    assert np.all((pts >= a) & (pts <= b))
    return np.diff(np.concatenate([[a], pts]))


def cv_sd(mu: float, sigma: float, mu3: float, mu4: float, n: int) -> float:
    """Asymptotic sd of the sample coefficient of variation (delta method; central moments)."""
    c = sigma / mu
    var = c**2 / n * ((mu4 - sigma**4) / (4 * sigma**4) - mu3 / (mu * sigma**2) + c**2)
    return float(np.sqrt(var))


def sample_cv(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1) / np.mean(x))


# ---------------------------------------------------------------------------------------------
# Poisson point process
# ---------------------------------------------------------------------------------------------


def check_ppp_pure_gaps(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rho, a, b = 0.02, -1000.0, 1_000_000.0  # 20 veh/km, ~20 000 gaps
    gaps = ppp_gaps(rng, rho, a, b, 0.0)
    n = gaps.size
    assert np.all(gaps > 0)
    # mean gap: CLT interval around 1/rho with sd = 1/rho (exponential)
    assert abs(gaps.mean() - 1 / rho) < Z * (1 / rho) / np.sqrt(n)
    # coefficient of variation of an exponential is 1; its sample sd is 1/sqrt(n)
    assert cv_sd(1.0, 1.0, 2.0, 9.0, n) == pytest.approx(1 / np.sqrt(n))
    assert abs(sample_cv(gaps) - 1.0) < Z / np.sqrt(n)
    # whole distribution: exponential of mean 1/rho
    assert stats.kstest(gaps, stats.expon(scale=1 / rho).cdf).pvalue > ALPHA


def test_ppp_pure_gaps_are_exponential():
    check_ppp_pure_gaps(seed=11)


def check_ppp_counts_poisson(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rho, a, b, reps = 0.04, -150.0, 350.0, 2000  # lambda = rho (b - a) = 20
    lam = rho * (b - a)
    counts = np.array([sample_ppp_positions(rng, rho, a, b).size for _ in range(reps)])
    # mean count: CLT interval, Poisson sd sqrt(lambda)
    assert abs(counts.mean() - lam) < Z * np.sqrt(lam / reps)
    # dispersion index sum (c - mean)^2 / mean ~ chi2(reps - 1) for Poisson counts (var = mean)
    d = float(np.sum((counts - counts.mean()) ** 2) / counts.mean())
    cdf = stats.chi2(reps - 1).cdf(d)
    assert ALPHA / 2 < cdf < 1 - ALPHA / 2
    # goodness of fit against Poisson(lambda), tails pooled so every bin expects >= 5
    lo, hi = int(stats.poisson.ppf(0.005, lam)), int(stats.poisson.ppf(0.995, lam))
    ks = np.arange(lo, hi + 1)
    expected = stats.poisson.pmf(ks, lam)
    expected[0] += stats.poisson.cdf(lo - 1, lam)
    expected[-1] += stats.poisson.sf(hi, lam)
    observed = np.array([np.sum(counts == k) for k in ks], float)
    observed[0] += np.sum(counts < lo)
    observed[-1] += np.sum(counts > hi)
    assert np.all(expected * reps >= 5)
    assert stats.chisquare(observed, expected * reps).pvalue > ALPHA


def test_ppp_counts_are_poisson():
    check_ppp_counts_poisson(seed=12)


def check_ppp_hard_core(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rho, g, a, b = 0.02, 30.0, 0.0, 1_000_000.0  # gap = 30 + Exp(mean 20), mean 50
    gaps = ppp_gaps(rng, rho, a, b, g)
    n = gaps.size
    assert gaps.min() >= g - 1e-6
    theta = 1 / rho - g  # exponential part: sd theta, third / fourth central moments 2, 9 theta^k
    assert abs(gaps.mean() - 1 / rho) < Z * theta / np.sqrt(n)
    assert abs(sample_cv(gaps) - theta * rho) < Z * cv_sd(
        1 / rho, theta, 2 * theta**3, 9 * theta**4, n
    )
    assert stats.kstest(gaps - g, stats.expon(scale=theta).cdf).pvalue > ALPHA


def test_ppp_hard_core_gaps():
    check_ppp_hard_core(seed=13)


def test_ppp_degenerate_inputs():
    rng = np.random.default_rng(0)
    assert sample_ppp_positions(rng, 0.0, 0.0, 100.0).size == 0
    assert sample_ppp_positions(rng, 0.1, 5.0, 5.0).size == 0
    assert sample_ppp_positions(rng, 0.1, 5.0, -5.0).size == 0
    with pytest.raises(ValueError):
        sample_ppp_positions(rng, 0.1, 0.0, 100.0, min_gap_m=10.0)
    pts = sample_ppp_positions(rng, 0.1, 0.0, 1000.0, min_gap_m=3.0)
    assert np.all(np.diff(pts) > 0)


# ---------------------------------------------------------------------------------------------
# Truncated-Gaussian speeds
# ---------------------------------------------------------------------------------------------

SPEED_CASES = [
    # (seed, spec): the default; heavy two-sided truncation (a clipped normal would put 28 % of
    # the mass on the bounds); a mean below the interval (only the upper tail survives)
    (21, SpeedDistribution()),
    (22, SpeedDistribution(mean_mps=27.0, std_mps=8.0, min_mps=20.0, max_mps=33.0)),
    (23, SpeedDistribution(mean_mps=15.0, std_mps=5.0, min_mps=20.0, max_mps=33.0)),
]


def check_speeds(seed: int, spec: SpeedDistribution) -> None:
    n = 20_000
    v = sample_speeds_mps(np.random.default_rng(seed), spec, n)
    assert v.shape == (n,)
    assert np.all((v >= spec.min_mps) & (v <= spec.max_mps))
    assert np.mean((v == spec.min_mps) | (v == spec.max_mps)) < 1e-3  # no atoms at the bounds
    a = (spec.min_mps - spec.mean_mps) / spec.std_mps
    b = (spec.max_mps - spec.mean_mps) / spec.std_mps
    dist = stats.truncnorm(a, b, loc=spec.mean_mps, scale=spec.std_mps)
    mean = truncnorm_mean_mps(spec)
    assert abs(v.mean() - mean) < Z * dist.std() / np.sqrt(n)
    assert stats.kstest(v, dist.cdf).pvalue > ALPHA


@pytest.mark.parametrize(("seed", "spec"), SPEED_CASES)
def test_speeds_truncated_gaussian(seed, spec):
    check_speeds(seed, spec)


@pytest.mark.parametrize(("seed", "spec"), SPEED_CASES)
def test_truncnorm_mean_matches_numerical_integral(seed, spec):
    del seed
    pdf = stats.norm(spec.mean_mps, spec.std_mps).pdf
    mass = integrate.quad(pdf, spec.min_mps, spec.max_mps)[0]
    first = integrate.quad(lambda x: x * pdf(x), spec.min_mps, spec.max_mps)[0]
    assert truncnorm_mean_mps(spec) == pytest.approx(first / mass, rel=1e-9)


def test_speeds_edge_cases():
    rng = np.random.default_rng(24)
    fixed = SpeedDistribution(mean_mps=25.0, std_mps=0.0, min_mps=20.0, max_mps=33.0)
    assert np.all(sample_speeds_mps(rng, fixed, 50) == 25.0)
    assert truncnorm_mean_mps(fixed) == 25.0
    fixed_out = SpeedDistribution(mean_mps=40.0, std_mps=0.0, min_mps=20.0, max_mps=33.0)
    assert np.all(sample_speeds_mps(rng, fixed_out, 50) == 33.0)
    assert truncnorm_mean_mps(fixed_out) == 33.0
    point = SpeedDistribution(mean_mps=27.0, std_mps=3.0, min_mps=30.0, max_mps=30.0)
    assert np.all(sample_speeds_mps(rng, point, 50) == 30.0)
    assert truncnorm_mean_mps(point) == 30.0
    assert sample_speeds_mps(rng, SpeedDistribution(), 0).shape == (0,)


# ---------------------------------------------------------------------------------------------
# The world
# ---------------------------------------------------------------------------------------------

INCIDENT = {"at_m": 120.0, "lane": 0, "vehicles": 3, "pedestrians": 4}


def brute_visual_range(x: np.ndarray, lane: np.ndarray, cap: float) -> np.ndarray:
    out = np.full(x.shape, cap)
    for i in range(x.size):
        for j in range(x.size):
            if j != i and lane[j] == lane[i]:
                assert x[j] != x[i]  # no ties, so "next ahead" is unambiguous
                if x[j] > x[i]:
                    out[i] = min(out[i], x[j] - x[i])
    return out


def test_world_ego_and_volunteers():
    w = make_world(seed=31, incidents=[INCIDENT])
    sc, v = w.scene, w.vehicles
    assert EGO_INDEX == 0
    assert v.s0_m[0] == sc.ego.start_m
    assert v.lane[0] == sc.ego.lane
    assert v.speed_mps[0] == sc.ego.speed_mps
    assert v.l_m[0] == pytest.approx(float(w.road.lane_center_m(sc.ego.lane)))
    assert VEHICLE_KINDS[v.kind[0]] == sc.ego.type and not v.stopped[0]

    vol = w.volunteers
    assert vol.size == sc.cp.volunteers == len(set(vol.tolist()))
    assert 0 not in vol
    dist = v.s0_m[vol] - v.s0_m[0]
    assert np.all(dist > 0)
    assert np.all(np.diff(dist) >= 0)
    assert not v.stopped[vol].any() and np.all(v.speed_mps[vol] > 0)
    # they are the N nearest moving vehicles ahead
    others = np.setdiff1d(np.flatnonzero((v.s0_m > v.s0_m[0]) & ~v.stopped), vol)
    assert np.all(v.s0_m[others] >= v.s0_m[vol].max())


@pytest.mark.parametrize(
    "sections",
    [
        {"seed": 32, "incidents": [INCIDENT]},
        # a hard core wider than the ego's clearance, and a long incident column
        {
            "seed": 33,
            "traffic": {"density_per_km_per_lane": 25.0, "min_gap_m": 30.0},
            "incidents": [{"at_m": 60.0, "lane": 1, "vehicles": 6, "pedestrians": 0}],
        },
    ],
)
def test_world_traffic_arrays(sections):
    w = make_world(**sections)
    inc_spec = w.scene.incidents[0]
    sc, v = w.scene, w.vehicles
    n = len(v)
    for f in fields(v):
        assert getattr(v, f.name).shape[0] == n, f.name
    moving = ~v.stopped
    moving[0] = False
    sp = sc.traffic.speed
    assert np.all((v.speed_mps[moving] >= sp.min_mps) & (v.speed_mps[moving] <= sp.max_mps))
    assert np.all(np.abs(v.l_m - w.road.lane_center_m(v.lane)) <= 0.25 + 1e-12)
    assert np.all((v.lane >= 0) & (v.lane < sc.road.lanes))
    # the incident: its vehicles stopped in its lane, and nothing else stopped
    stopped = np.flatnonzero(v.stopped)
    assert stopped.size == inc_spec.vehicles
    assert np.all(v.lane[stopped] == inc_spec.lane) and np.all(v.speed_mps[stopped] == 0)
    assert np.all(v.s0_m[stopped] >= sc.ego.start_m + inc_spec.at_m)
    # hard core: in every lane, consecutive vehicles are >= min_gap apart at t = 0 (the ego and
    # the stopped incident vehicles included; only the incident's own column is denser)
    for lane in range(sc.road.lanes):
        idx = np.flatnonzero(v.lane == lane)
        idx = idx[np.argsort(v.s0_m[idx])]
        gap = np.diff(v.s0_m[idx])
        both_stopped = v.stopped[idx][:-1] & v.stopped[idx][1:]
        assert np.all(gap[~both_stopped] >= sc.traffic.min_gap_m)


def test_world_vehicle_type_shares():
    # seed 33..40; custom types without vans, shares not normalised (0.3 : 0.1 -> 0.75 : 0.25)
    types = {
        "car": {"share": 0.3, "length_m": 4.5, "width_m": 1.8, "height_m": 1.5},
        "truck": {"share": 0.1, "length_m": 12.0, "width_m": 2.5, "height_m": 3.6},
    }
    kinds = []
    for seed in range(33, 41):
        v = make_world(seed=seed, traffic={"types": types, "density_per_km_per_lane": 60}).vehicles
        k = v.kind[1:][~v.stopped[1:]]
        assert np.all(v.length_m[1:][v.kind[1:] == VEHICLE_KINDS.index("truck")] == 12.0)
        kinds.append(k)
    k = np.concatenate(kinds)
    assert k.size > 1200  # ~ 8 * 3 lanes * 1.05 km * 60 / km = 1512
    obs = [np.sum(k == VEHICLE_KINDS.index("car")), np.sum(k == VEHICLE_KINDS.index("truck"))]
    assert sum(obs) == k.size  # no vans
    assert stats.chisquare(obs, [0.75 * k.size, 0.25 * k.size]).pvalue > ALPHA


def test_world_positions_constant_velocity():
    w = make_world(seed=34, incidents=[INCIDENT])
    v = w.vehicles
    t = w.cp_times_s()
    cp = w.scene.cp
    assert t.size == round(cp.interval_s / cp.dt_s) + 1
    assert t[0] == 0.0 and t[-1] == pytest.approx(cp.interval_s)
    assert np.allclose(np.diff(t), cp.dt_s)
    x = w.positions_m(t)
    assert x.shape == (t.size, len(v))
    for k, tk in enumerate(t):
        assert np.allclose(x[k], v.s0_m + v.speed_mps * tk, rtol=0, atol=1e-9)
    assert np.array_equal(w.positions_m(np.array([0.0]))[0], v.s0_m)


@pytest.mark.parametrize("max_range", [400.0, 35.0])
def test_world_visual_range_is_same_lane_gap(max_range):
    w = make_world(seed=35, incidents=[INCIDENT], camera={"max_range_m": max_range})
    v = w.vehicles
    times = np.array([0.0, 0.5, 2.0, 10.0, 30.0])  # long times: vehicles pass in a lane
    r = w.visual_range_m(times)
    assert r.shape == (times.size, len(v))
    x = w.positions_m(times)
    for k in range(times.size):
        assert np.allclose(r[k], brute_visual_range(x[k], v.lane, max_range), rtol=0, atol=1e-9)
    assert np.all(r <= max_range) and np.all(r > 0)
    # the cap binds somewhere (the last vehicle of each lane), and is not everything
    assert np.any(r == max_range) and np.any(r < max_range)


def test_world_effective_visual_range():
    times = np.array([0.0, 1.0, 2.0])
    foggy = make_world(seed=36, weather={"fog_mor_m": 60.0})
    r = foggy.visual_range_m(times)
    eff = foggy.effective_visual_range_m(times)
    assert np.array_equal(eff, np.minimum(r, 60.0))
    assert np.any(r > 60.0) and np.any(r < 60.0)  # both branches of the min are exercised
    clear = make_world(seed=36, weather={"fog_mor_m": None})
    assert np.array_equal(clear.effective_visual_range_m(times), clear.visual_range_m(times))
    assert np.array_equal(clear.visual_range_m(times), r)  # weather does not move traffic


@pytest.mark.parametrize("seed", [37, 38, 39])
def test_world_low_density_extends_interval(seed):
    w = make_world(seed=seed, traffic={"density_per_km_per_lane": 2.0}, cp={"volunteers": 20})
    sc, v = w.scene, w.vehicles
    assert w.volunteers.size == 20
    assert np.all(v.s0_m[w.volunteers] > v.s0_m[0]) and not v.stopped[w.volunteers].any()
    # expected 3 lanes * 1.05 km * 2 / km = 6.3 vehicles in [a, b]: the interval was extended
    assert v.s0_m.max() > sc.ego.start_m + sc.traffic.interval_m[1]


# ---------------------------------------------------------------------------------------------
# Determinism and the per-concern seed split
# ---------------------------------------------------------------------------------------------


def same_arrays(x, y) -> bool:
    return all(np.array_equal(getattr(x, f.name), getattr(y, f.name)) for f in fields(x))


def test_same_seed_same_world():
    a = make_world(seed=41, incidents=[INCIDENT])
    b = make_world(seed=41, incidents=[INCIDENT])
    assert same_arrays(a.vehicles, b.vehicles)
    assert same_arrays(a.pedestrians, b.pedestrians)
    assert same_arrays(a.roadside, b.roadside)
    assert np.array_equal(a.volunteers, b.volunteers)


def test_pedestrian_count_does_not_move_vehicles():
    a = make_world(seed=42, pedestrians={"count": 12})
    b = make_world(seed=42, pedestrians={"count": 40})
    assert same_arrays(a.vehicles, b.vehicles) and np.array_equal(a.volunteers, b.volunteers)
    assert same_arrays(a.roadside, b.roadside)
    assert len(a.pedestrians) == 12 and len(b.pedestrians) == 40


def test_traffic_density_does_not_move_pedestrians():
    a = make_world(seed=43, traffic={"density_per_km_per_lane": 20.0})
    b = make_world(seed=43, traffic={"density_per_km_per_lane": 35.0})
    assert same_arrays(a.pedestrians, b.pedestrians)
    assert same_arrays(a.roadside, b.roadside)
    assert len(a.vehicles) != len(b.vehicles) or not same_arrays(a.vehicles, b.vehicles)


def test_different_seeds_differ():
    a, b = make_world(seed=44), make_world(seed=45)
    assert not np.array_equal(a.vehicles.s0_m, b.vehicles.s0_m)
    assert not np.array_equal(a.pedestrians.s0_m, b.pedestrians.s0_m)
    assert not np.array_equal(a.roadside.s_m, b.roadside.s_m)


def test_seed_streams_contract():
    streams = seed_streams(46)
    assert tuple(streams) == CONCERNS
    # append-only: concern k is always child k of the master SeedSequence
    for k, name in enumerate(CONCERNS):
        assert streams[name].spawn_key == (k,)
        assert streams[name].entropy == 46
    first = [rng_for(46, c).integers(0, 2**62) for c in CONCERNS]
    assert len(set(first)) == len(CONCERNS)
    assert rng_for(46, "vehicles").integers(0, 2**62) == first[0]
    with pytest.raises(KeyError):
        rng_for(46, "no-such-concern")


def test_world_uses_one_stream_per_concern():
    w = make_world(seed=47, incidents=[INCIDENT])
    v, vol = populate_vehicles(w.scene, w.road, rng_for(47, "vehicles"))
    assert same_arrays(v, w.vehicles) and np.array_equal(vol, w.volunteers)
    peds = populate_pedestrians(w.scene, w.road, rng_for(47, "pedestrians"))
    assert same_arrays(peds, w.pedestrians)
    roadside = populate_roadside(w.scene, w.road, rng_for(47, "distractors"))
    assert same_arrays(roadside, w.roadside)


# ---------------------------------------------------------------------------------------------
# Pedestrians
# ---------------------------------------------------------------------------------------------


def test_pedestrian_placements_and_kinematics():
    # seeds 51..54, 500 pedestrians each; shares 1 : 0.4 : 0.6 -> 0.5 : 0.2 : 0.3
    placement = {"roadside": 1.0, "shoulder": 0.4, "crossing": 0.6}
    incidents = [INCIDENT, {"at_m": 200.0, "lane": 2, "vehicles": 1, "pedestrians": 2}]
    counts = np.zeros(3)
    walk_n = walk_k = 0
    for seed in range(51, 55):
        w = make_world(
            seed=seed, pedestrians={"count": 500, "placement": placement}, incidents=incidents
        )
        sc, p = w.scene, w.pedestrians
        ps = sc.pedestrians
        edge, sh = w.road.half_width_m, sc.road.shoulder_width_m
        assert len(p) == 500 + sum(i["pedestrians"] for i in incidents)
        assert np.all((p.height_m >= ps.height_m[0]) & (p.height_m <= ps.height_m[1]))
        absl = np.abs(p.l0_m)
        pl = p.placement
        road, shoulder, side, inc = (
            pl == PLACEMENTS.index(k) for k in ("crossing", "shoulder", "roadside", "incident")
        )
        assert np.all((absl[shoulder] >= edge) & (absl[shoulder] <= edge + sh))
        assert np.all(absl[side] > edge + sh)
        assert np.all(absl[road] < edge)
        # crossing: walk laterally, always walking, at a walking speed
        assert np.all(p.vs_mps[road] == 0) and np.all(p.walking[road])
        vlo, vhi = ps.walking_speed_mps
        assert np.all((np.abs(p.vl_mps[road]) >= vlo) & (np.abs(p.vl_mps[road]) <= vhi))
        # others walk along the road or stand
        along = ~road & ~inc
        assert np.all(p.vl_mps[along] == 0)
        walkers = along & p.walking
        assert np.all((np.abs(p.vs_mps[walkers]) >= vlo) & (np.abs(p.vs_mps[walkers]) <= vhi))
        assert np.all(p.vs_mps[along & ~p.walking] == 0)
        walk_n += int(along.sum())
        walk_k += int(walkers.sum())
        lo, hi = ps.interval_m
        s_rel = p.s0_m[~inc] - sc.ego.start_m
        assert np.all((s_rel >= lo) & (s_rel <= hi))
        # incident people: standing near their incident
        assert inc.sum() == sum(i["pedestrians"] for i in incidents)
        assert not p.walking[inc].any() and np.all(p.vs_mps[inc] == 0)
        near = np.zeros(len(p), bool)
        for i in incidents:
            at = sc.ego.start_m + i["at_m"]
            near |= (p.s0_m >= at - 6.0) & (p.s0_m <= at + 12.0)
        assert np.all(near[inc])
        counts += [np.sum(side), np.sum(shoulder), np.sum(road)]
    assert stats.chisquare(counts, counts.sum() * np.array([0.5, 0.2, 0.3])).pvalue > ALPHA
    share = sc.pedestrians.walking_share
    assert abs(walk_k / walk_n - share) < Z * np.sqrt(share * (1 - share) / walk_n)


@pytest.mark.parametrize("shoulder", [0.0, 0.3, 0.5, 2.5])
def test_shoulder_pedestrians_stay_on_narrow_shoulders(shoulder):
    w = make_world(
        seed=55,
        road={"shoulder_width_m": shoulder},
        pedestrians={"count": 200, "placement": {"roadside": 0, "shoulder": 1, "crossing": 0}},
    )
    absl = np.abs(w.pedestrians.l0_m)
    edge = w.road.half_width_m
    assert np.all(w.pedestrians.placement == PLACEMENTS.index("shoulder"))
    assert np.all((absl >= edge) & (absl <= edge + shoulder))


def test_pedestrian_density_count_is_poisson_mean():
    # seed 56: count null, 40 / km over [15, 265] -> Poisson(10); 1000 draws
    scene = parse_scene(
        {"pedestrians": {"count": None, "density_per_km": 40.0, "interval_m": [15.0, 265.0]}}
    )
    road = Road.from_spec(scene.road)
    rng = np.random.default_rng(56)
    n = np.array([len(populate_pedestrians(scene, road, rng)) for _ in range(1000)])
    assert abs(n.mean() - 10.0) < Z * np.sqrt(10.0 / n.size)
    assert 0.8 < n.var(ddof=1) / n.mean() < 1.2  # ~ 4.7 sd of the ratio (sqrt(2/999))


# ---------------------------------------------------------------------------------------------
# Roads
# ---------------------------------------------------------------------------------------------


def test_straight_road_to_world():
    road = Road.from_spec(RoadSpec(kind="straight", length_m=1000.0))
    s = np.array([-50.0, 0.0, 0.3, 123.4, 999.9, 1000.0, 1200.0])
    for lat in (-7.0, 0.0, 1.75, 5.0):
        x, y, h = road.to_world(s, np.full(s.shape, lat))
        assert np.allclose(x, s, atol=1e-9) and np.allclose(y, lat, atol=1e-9)
        assert np.all(h == 0)


def test_lane_centres():
    spec = RoadSpec(lanes=3, lane_width_m=3.5)
    road = Road.from_spec(spec)
    c = road.lane_center_m(np.arange(3))
    assert np.allclose(c, [-3.5, 0.0, 3.5])  # lane 0 rightmost (negative l)
    assert road.half_width_m == 5.25
    c4 = Road.from_spec(RoadSpec(lanes=4, lane_width_m=3.0)).lane_center_m(np.arange(4))
    assert np.allclose(c4, [-4.5, -1.5, 1.5, 4.5])


def segment_headings(road: Road) -> np.ndarray:
    return np.unwrap(np.arctan2(np.diff(road.y_table_m), np.diff(road.x_table_m)))


@pytest.mark.parametrize(
    ("start", "bend", "radius", "direction"),
    [
        (300.0, 250.0, 250.0, "left"),  # the default, on the table grid
        (137.3, 100.3, 60.0, "left"),  # bend ends off the grid
        (0.0, 100.0, 60.0, "right"),  # bend from the very start
        (300.0, 250.0, 30.0, "left"),
    ],  # heading past pi (8.3 rad): unwrap
)
def test_curved_road(start, bend, radius, direction):
    spec = RoadSpec(
        kind="curved",
        length_m=1000.0,
        curve_start_m=start,
        bend_length_m=bend,
        curve_radius_m=radius,
        curve_direction=direction,
    )
    road = Road.from_spec(spec)
    sign = 1.0 if direction == "left" else -1.0
    turn = sign * bend / radius
    h = road.heading_rad(np.array([max(start - 1.0, 0.0), start + bend, start + bend + 50.0]))
    assert h[0] == pytest.approx(0.0, abs=1e-3)
    assert h[1] == pytest.approx(turn, abs=1e-3) and h[2] == pytest.approx(turn, abs=1e-3)
    # the tabulated centreline is unit speed and really turns by bend / radius
    seg = np.hypot(np.diff(road.x_table_m), np.diff(road.y_table_m))
    assert np.allclose(seg, TABLE_STEP_M, rtol=0, atol=1e-9)
    hd = segment_headings(road)
    assert hd[-1] == pytest.approx(turn, abs=1e-3)
    if start > 1.0:
        assert hd[int(start / TABLE_STEP_M) - 2] == pytest.approx(0.0, abs=1e-3)
    # inside the bend the centreline lies on a circle of radius R
    x0, y0, h0 = road.to_world(np.array([start]), np.array([0.0]))
    cx, cy = x0[0] - sign * radius * np.sin(h0[0]), y0[0] + sign * radius * np.cos(h0[0])
    s_in = np.linspace(start, start + bend, 97)
    x, y, _ = road.to_world(s_in, np.zeros_like(s_in))
    assert np.allclose(np.hypot(x - cx, y - cy), radius, rtol=0, atol=1e-2)
    # a lateral offset is perpendicular to the heading, to the left for l > 0
    s_q = np.array([start + 0.37 * bend])
    xc, yc, hc = road.to_world(s_q, np.array([0.0]))
    xl, yl, _ = road.to_world(s_q, np.array([2.0]))
    assert np.allclose([xl[0] - xc[0], yl[0] - yc[0]], [-2 * np.sin(hc[0]), 2 * np.cos(hc[0])])


def test_winding_road_returns_to_heading_zero():
    start, bend, radius = 300.3, 150.2, 200.0
    spec = RoadSpec(
        kind="winding",
        length_m=2000.0,
        curve_start_m=start,
        bend_length_m=bend,
        curve_radius_m=radius,
        curve_direction="left",
    )
    road = Road.from_spec(spec)
    k = bend / radius
    marks = start + bend * np.arange(5)
    h = road.heading_rad(marks)
    assert np.allclose(h, [0.0, k, 0.0, k, 0.0], atol=1e-3)
    s = np.linspace(0, 2000.0, 4001)
    hs = road.heading_rad(s)
    assert hs.min() >= -1e-9 and hs.max() <= k + 1e-9
    # the geometry agrees: segment directions at the marks
    hd = segment_headings(road)
    for m, want in zip(marks, [0.0, k, 0.0, k, 0.0], strict=True):
        assert hd[int(m / TABLE_STEP_M)] == pytest.approx(want, abs=2e-3)
    right = Road.from_spec(spec.model_copy(update={"curve_direction": "right"}))
    assert np.allclose(right.heading_rad(s), -hs)


# ---------------------------------------------------------------------------------------------
# No global RNG anywhere
# ---------------------------------------------------------------------------------------------

ALLOWED_NP_RANDOM = {
    "default_rng",
    "Generator",
    "SeedSequence",
    "BitGenerator",
    "PCG64",
    "PCG64DXSM",
    "Philox",
    "SFC64",
    "MT19937",
}
NP_RANDOM_CALL = re.compile(r"\b(?:np|numpy)\.random\.(\w+)\s*\(")
FROM_NP_RANDOM = re.compile(r"^\s*from\s+numpy\.random\s+import\s+(.+)$", re.M)
STDLIB_RANDOM = re.compile(r"^\s*(?:import\s+random\b|from\s+random\s+import\b)", re.M)


def global_rng_uses(text: str) -> list[str]:
    bad = [m.group(0) for m in NP_RANDOM_CALL.finditer(text) if m.group(1) not in ALLOWED_NP_RANDOM]
    for m in FROM_NP_RANDOM.finditer(text):
        names = {n.strip().split(" as ")[0] for n in m.group(1).strip("() ").split(",")}
        bad += [f"from numpy.random import {n}" for n in names - ALLOWED_NP_RANDOM if n]
    bad += [m.group(0).strip() for m in STDLIB_RANDOM.finditer(text)]
    return bad


def test_global_rng_pattern_self_check():
    assert global_rng_uses("np.random.seed(0)\nx = np.random.normal(0, 1)\n") == [
        "np.random.seed(",
        "np.random.normal(",
    ]
    assert global_rng_uses("numpy.random.rand (3)")
    assert global_rng_uses("import random\n")
    assert global_rng_uses("from random import choice\n")
    assert global_rng_uses("from numpy.random import default_rng, shuffle\n")
    ok = (
        "rng = np.random.default_rng(np.random.SeedSequence(1))\nrng.normal(0, 1)\n"
        "def f(rng: np.random.Generator): return rng.random(3)\nimport randomness\n"
    )
    assert global_rng_uses(ok) == []


# mavsim.testing's conformance checks read and seed the global generators to catch parts that
# use them: the one module allowed to name them
RNG_WATCHERS = {"mavsim/testing/conformance.py"}


def test_no_global_rng_in_sources():
    offenders = []
    for pkg in ("mavsim", "agents", "transport"):
        for path in sorted((REPO / pkg).rglob("*.py")):
            if path.relative_to(REPO).as_posix() in RNG_WATCHERS:
                continue
            offenders += [
                f"{path.relative_to(REPO)}: {u}"
                for u in global_rng_uses(path.read_text(encoding="utf-8"))
            ]
    assert not offenders, "global RNG use: " + "; ".join(offenders)
