"""The paper's objective: f1 + f2 + f3 equals G/D; the normalised and coverage objectives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.selection import (
    SelectionError,
    SelectionProblem,
    evaluate,
    f1,
    f2,
    f3,
    fractional_form,
    paper_value,
)
from agents.selection.coverage import Coverage
from agents.selection.instances import random_instance


def _subsets(rng: np.random.Generator, n: int, count: int) -> list[np.ndarray]:
    out = []
    for _ in range(count):
        s = rng.random(n) < 0.4
        s[rng.integers(n)] = True
        out.append(s)
    return out


@pytest.mark.parametrize("phi", [0.0, 0.3])
def test_paper_objective_equals_fractional_form(phi: float) -> None:
    rng = np.random.default_rng(1)
    for _ in range(30):
        p = random_instance(rng, int(rng.integers(1, 15)), 3, objective="paper")
        cam = p.camera
        p = p.with_(camera={"e": cam.e, "r": cam.r, "u": cam.u, "z": cam.z, "Q": 5.0, "phi": phi})
        ff = fractional_form(p)
        for s in _subsets(rng, p.n, 5):
            direct = paper_value(p, s)
            assert direct == pytest.approx(ff.G(s) / ff.D(s), rel=1e-10)
            assert evaluate(p, s) == pytest.approx(direct, rel=1e-10)


def test_terms_follow_the_definitions() -> None:
    p = SelectionProblem.create(
        x=[[10.0, 12.0], [30.0, 33.0]],
        x0=[0.0, 1.0],
        R=[[5.0, 6.0], [0.0, 1.0]],
        v=[20.0, 30.0],
        camera={"e": 0.005, "r": 3.6e-3, "u": 13e-6, "z": 10.0},
        M=2,
    )
    s = np.array([1, 1])
    assert f1(p, s) == pytest.approx((10 + 11) + (30 + 32))
    assert f2(p, s) == pytest.approx(1 / 12.0)
    blur = np.array([20.0, 30.0]) * 0.005 * 3.6e-3 / (10.0 * 13e-6)  # v e r / (z u) at phi = 0
    assert f3(p, s) == pytest.approx(2 * blur.sum())
    # the fractional form at phi = 0 is the paper's: P0 = zu x R^T + e r v R^T
    ff = fractional_form(p)
    zu = 10.0 * 13e-6
    xs, rs, vs = np.array([21.0, 62.0]), np.array([11.0, 1.0]), np.array([40.0, 60.0])
    paper_p0 = zu * np.outer(xs, rs) + 0.005 * 3.6e-3 * np.outer(vs, rs)
    np.testing.assert_allclose(ff.P0, paper_p0, rtol=1e-12)
    assert ff.h0 == pytest.approx(zu)
    np.testing.assert_allclose(ff.q0(2.0), -2.0 * zu * rs)


def test_empty_selection_is_infinite_not_nan() -> None:
    p = random_instance(np.random.default_rng(0), 5, 2, objective="paper")
    assert math.isinf(paper_value(p, np.zeros(5)))
    assert math.isinf(evaluate(p.with_(objective="normalized"), np.zeros(5, bool)))


def test_normalized_terms_are_dimensionless() -> None:
    rng = np.random.default_rng(2)
    p = random_instance(rng, 12, 3, objective="normalized")
    q = p.with_(x=p.x * 1000, x0=p.x0 * 1000, R=p.R * 1000)  # metres -> millimetres
    s = np.zeros(12, bool)
    s[[1, 4, 7]] = True
    assert evaluate(p, s) == pytest.approx(evaluate(q, s), rel=1e-9)


def test_coverage_is_monotone_submodular_and_bounded() -> None:
    rng = np.random.default_rng(3)
    p = random_instance(rng, 10, 3, objective="coverage", delivery=True)
    cov = Coverage.from_problem(p)
    for _ in range(50):
        a = rng.random(10) < 0.3
        b = a | (rng.random(10) < 0.3)
        j = int(rng.integers(10))
        if b[j]:
            continue
        fa, fb = cov.value(a), cov.value(b)
        assert fa <= fb + 1e-9 <= p.roi_m + 1e-6
        aj, bj = a.copy(), b.copy()
        aj[j] = bj[j] = True
        assert cov.value(aj) - fa >= cov.value(bj) - fb - 1e-9


def test_coverage_single_helper_by_hand() -> None:
    p = SelectionProblem.create(
        x=[[50.0]],
        x0=[0.0],
        R=[[400.0]],
        R_eff=[[80.0]],
        v=[0.0],
        camera={"e": 0.005, "r": 3.6e-3, "u": 13e-6, "z": 10.0},
        M=1,
        objective="coverage",
        delivery=[0.5],
        roi_m=100.0,
    )
    assert evaluate(p, np.array([True])) == pytest.approx(0.5 * 50.0)  # [50, 100] seen half


def test_validation_messages() -> None:
    good = random_instance(np.random.default_rng(0), 4, 2).to_dict()
    cases = {
        "x": [[1.0, 2.0], [3.0]],
        "R": np.full((4, 11), -1.0).tolist(),
        "v": [float("nan")] * 4,
        "M": 0,
        "cardinality": "maybe",
        "objective": "best",
        "delivery": [1.5, 0, 0, 0],
    }
    for key, bad in cases.items():
        with pytest.raises(SelectionError, match=key if key != "x" else "x"):
            SelectionProblem.from_dict({**good, key: bad})
    with pytest.raises(SelectionError, match="phi"):
        SelectionProblem.from_dict({**good, "camera": {**good["camera"], "phi": 30.0}})
    with pytest.raises(SelectionError, match="N >= M"):
        SelectionProblem.from_dict({**good, "M": 9, "cardinality": "exactly"})
    with pytest.raises(SelectionError, match="unknown keys"):
        SelectionProblem.from_dict({**good, "extra": 1})
