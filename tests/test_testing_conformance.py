"""The conformance checks pass the shipped parts and catch deliberately broken ones, each with a
message that says what to fix."""

from __future__ import annotations

import time
from dataclasses import replace
from functools import partial

import numpy as np
import pytest

from agents.allocation.solve import solve as allocate
from agents.behaviour.ego import EgoAgent
from agents.behaviour.helper import HelperAgent
from agents.perception.centernet import TinyCenterNetDetector
from agents.perception.detector import Detections, Detector
from agents.selection.solve import solve as select
from mavsim.testing import (
    ConformanceError,
    check_agent_behaviour,
    check_allocation_solver,
    check_detector,
    check_selection_solver,
)


# ---- the shipped parts pass ------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["exact", "paper", "greedy", "random", "proximity"])
def test_shipped_selection_solvers_conform(solver) -> None:
    check_selection_solver(partial(select, solver=solver))


@pytest.mark.parametrize("solver", ["paper", "uniform", "random", "global"])
def test_shipped_allocation_solvers_conform(solver) -> None:
    check_allocation_solver(partial(allocate, solver=solver))


def test_the_shipped_detector_conforms() -> None:
    check_detector(TinyCenterNetDetector)


@pytest.mark.parametrize("cls", [HelperAgent, EgoAgent])
def test_shipped_behaviours_conform(cls) -> None:
    check_agent_behaviour(cls)


# ---- broken behaviours -----------------------------------------------------------------------
class GlobalRngHelper(HelperAgent):
    def act(self, obs, info, detections):
        action = super().act(obs, info, detections)
        action["volunteer"] = int(np.random.random() < 0.9)  # noqa: NPY002 - the bug
        return action


class UnseededHelper(HelperAgent):
    def act(self, obs, info, detections):
        action = super().act(obs, info, detections)
        action["volunteer"] = int(np.random.default_rng().random() < 0.5)
        return action


class OutOfSpaceHelper(HelperAgent):
    def act(self, obs, info, detections):
        return {**super().act(obs, info, detections), "share": 7}


class MissingKeyHelper(HelperAgent):
    def act(self, obs, info, detections):
        action = super().act(obs, info, detections)
        del action["objects"]
        return action


class FloatImageHelper(HelperAgent):
    def images_to_detect(self, obs, info):
        return [obs["image"].astype(np.float32) / 255.0]


class SlowHelper(HelperAgent):
    def act(self, obs, info, detections):
        time.sleep(0.05)
        return super().act(obs, info, detections)


class NotABehaviour:
    def act(self, obs, info, detections):
        return {}


@pytest.mark.parametrize(
    ("cls", "kw", "expected"),
    [
        (NotABehaviour, {}, "is not an AgentBehaviour subclass. Fix: class NotABehaviour("),
        (GlobalRngHelper, {}, "drew from numpy's global np.random.*"),
        (UnseededHelper, {}, "is not deterministic: agent vehicle_"),
        (OutOfSpaceHelper, {}, "action['share'] = 7 is outside its space"),
        (MissingKeyHelper, {}, "action keys wrong (missing ['objects']"),
        (FloatImageHelper, {}, "images must be (H, W, 3) uint8 RGB"),
        (SlowHelper, {"max_call_s": 0.01}, "(allowed 0.01 s per call)"),
        (HelperAgent, {"role": "ego"}, "Fix: subclass agents.behaviour.ego.EgoAgent"),
    ],
)
def test_check_agent_behaviour_catches(cls, kw, expected) -> None:
    with pytest.raises(ConformanceError) as err:
        check_agent_behaviour(cls, **kw)
    assert expected in str(err.value)
    assert "Fix" in str(err.value) or "must" in str(err.value)


# ---- broken detectors ------------------------------------------------------------------------
class _Boxes(Detector):
    """Two boxes per image at fixed fractions of its size (the broken ones below start here)."""

    def _detect(self, batch):
        h, w = batch.shape[1:3]
        boxes = np.array([[0.1, 0.2, 0.2, 0.5], [0.5, 0.4, 0.6, 0.8]]) * [w, h, w, h]
        d = Detections(boxes.astype(np.float32), np.array([0.9, 0.5], np.float32), np.zeros(2, int))
        return [d] * len(batch)


class ScoresAboveOne(_Boxes):
    def _detect(self, batch):
        return [replace(d, scores=d.scores * 2) for d in super()._detect(batch)]


class InvertedBoxes(_Boxes):
    def _detect(self, batch):
        return [
            replace(d, boxes_xyxy_px=d.boxes_xyxy_px[:, [2, 3, 0, 1]])
            for d in super()._detect(batch)
        ]


class OneResultShort(_Boxes):
    def _detect(self, batch):
        return super()._detect(batch)[:-1]


class GlobalRngDetector(_Boxes):
    def _detect(self, batch):
        jitter = np.random.uniform(0, 1, (2, 4)).astype(np.float32)  # noqa: NPY002 - the bug
        return [replace(d, boxes_xyxy_px=d.boxes_xyxy_px + jitter) for d in super()._detect(batch)]


class BatchNormalised(_Boxes):
    """Scores relative to the batch's brightest image: an image's result depends on the others."""

    def _detect(self, batch):
        mean = batch.reshape(len(batch), -1).mean(axis=1)
        rel = mean / max(mean.max(), 1.0)
        return [
            replace(d, scores=np.clip(d.scores * (0.5 + 0.5 * r), 0.35, 1.0).astype(np.float32))
            for d, r in zip(super()._detect(batch), rel, strict=True)
        ]


class InPlace(_Boxes):
    def detect(self, images, blur_px=None):
        if isinstance(images, np.ndarray) and images.ndim == 4:
            images[:, 0, 0] = 0
        return super().detect(images, blur_px)


class NoValidation(_Boxes):
    def detect(self, images, blur_px=None):
        batch = np.asarray(images)
        return self._detect(batch[None] if batch.ndim == 3 else batch) if len(batch) else []


class BelowThreshold(_Boxes):
    def _detect(self, batch):
        return [replace(d, scores=np.array([0.9, 0.1], np.float32)) for d in super()._detect(batch)]


@pytest.mark.parametrize(
    ("cls", "expected"),
    [
        (int, "is not a Detector subclass"),
        (ScoresAboveOne, "scores outside [0, 1]"),
        (InvertedBoxes, "a box with x2 < x1 or y2 < y1"),
        (OneResultShort, "returned 5 results for 6 images"),
        (GlobalRngDetector, "drew from numpy's global np.random.*"),
        (BatchNormalised, "must not depend on the others in its batch"),
        (InPlace, "changed its input images in place"),
        (NoValidation, "it must raise DetectorInputError"),
        (BelowThreshold, "below the detector's score_threshold 0.35"),
    ],
)
def test_check_detector_catches(cls, expected) -> None:
    with pytest.raises(ConformanceError) as err:
        check_detector(cls)
    assert expected in str(err.value)


def test_a_plain_detector_passes() -> None:
    check_detector(_Boxes)


# ---- broken selection solvers ----------------------------------------------------------------
def too_many(problem, rng):
    return np.ones(problem.n, bool)


def misreported(problem, rng):
    res = select(problem, "greedy")
    return replace(res, objective=res.objective * 0.5 - 1.0)


def global_random(problem, rng):
    order = np.random.permutation(problem.n)  # noqa: NPY002 - the bug
    return np.sort(order[: min(problem.M, problem.n)])


def unseeded(problem, rng):
    return select(problem, "random", rng=np.random.default_rng())


def slow(problem, rng):
    time.sleep(0.03)
    return select(problem, "proximity")


def duplicates(problem, rng):
    return np.zeros(min(problem.M, problem.n), int)


def refuses(problem, rng):
    from agents.selection.problem import SelectionError

    raise SelectionError("not today")


@pytest.mark.parametrize(
    ("fn", "kw", "expected"),
    [
        (too_many, {}, "allowed sizes"),
        (misreported, {}, "Fix: report agents.selection.solve.evaluate(problem, mask)"),
        (global_random, {}, "drew from numpy's global np.random.*"),
        (unseeded, {}, "is not deterministic"),
        (slow, {"max_call_s": 0.01}, "(allowed 0.01 s)"),
        (duplicates, {}, "distinct helper indices"),
        (refuses, {}, "refused every instance with SelectionError"),
    ],
)
def test_check_selection_solver_catches(fn, kw, expected) -> None:
    with pytest.raises(ConformanceError) as err:
        check_selection_solver(fn, **kw)
    assert expected in str(err.value)


# ---- broken allocation solvers ---------------------------------------------------------------
def over_budget(problem, rng):
    res = allocate(problem, "uniform")
    return replace(res, power_mw=res.power_mw * 1.5 + 1.0)


def wrong_dbm(problem, rng):
    res = allocate(problem, "uniform")
    return replace(res, power_dbm=res.power_mw)


def alloc_unseeded(problem, rng):
    return allocate(problem, "random", rng=np.random.default_rng())


def alloc_global(problem, rng):
    np.random.random()  # noqa: NPY002 - the bug
    return allocate(problem, "uniform")


def not_a_result(problem, rng):
    return np.full(problem.m, problem.w_T // problem.m)


@pytest.mark.parametrize(
    ("fn", "expected"),
    [
        (over_budget, "breaks a constraint"),
        (wrong_dbm, "power_dbm is not power_mw in dBm"),
        (alloc_unseeded, "is not deterministic"),
        (alloc_global, "drew from numpy's global np.random.*"),
        (not_a_result, "return an agents.allocation.solve.AllocationResult"),
    ],
)
def test_check_allocation_solver_catches(fn, expected) -> None:
    with pytest.raises(ConformanceError) as err:
        check_allocation_solver(fn)
    assert expected in str(err.value)
