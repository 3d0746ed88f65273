"""Testing a new selection policy and a new detector with mavsim.testing (docs/TESTING.md)."""

from __future__ import annotations

import cv2
import numpy as np

from agents.behaviour.ego import EgoAgent
from agents.perception.detector import Detections, Detector
from agents.selection.solve import as_result
from mavsim.testing import (
    Scenario,
    check_agent_behaviour,
    check_detector,
    check_selection_solver,
    dead_radio,
    run_episode,
)


# ---- the new parts ---------------------------------------------------------------------------
def widest_view(problem, rng):
    """Select the volunteers that see farthest ahead (mean visual range; ties: nearest)."""
    view_m = problem.R.mean(axis=1)
    order = np.lexsort((problem.x[:, 0], -view_m))  # sort by -view, then by distance
    return np.sort(order[: max(problem.sizes())])


class WidestViewEgo(EgoAgent):
    """The ego with the widest-view policy."""

    def select_helpers(self, problem):
        return as_result(problem, widest_view(problem, self.rng), solver="widest-view")


class DarkBlobDetector(Detector):
    """A toy detector: upright dark blobs against the fog are pedestrians."""

    def _detect(self, batch):
        out = []
        for image in batch:
            gray = image.mean(axis=2)
            dark = (gray < 0.6 * np.median(gray)).astype(np.uint8)
            n, _, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
            x, y, w, h, area = stats[1:].T if n > 1 else np.zeros((5, 0), int)
            keep = (h > 1.5 * w) & (area >= 12)
            boxes = np.stack([x, y, x + w, y + h], axis=1)[keep].astype(np.float32)
            scores = np.clip(0.35 + area[keep] / 400.0, 0.35, 1.0).astype(np.float32)
            out.append(Detections(boxes, scores, np.zeros(len(boxes), np.int64)))
        return out


# ---- a targeted situation: helper 1 sits behind a truck, helper 2 sees the open road ---------
BEHIND_A_TRUCK = (
    Scenario(fog_mor_m=60, select=1)
    .helper(ahead_m=30, lane=2)
    .truck(ahead_m=42, lane=2)
    .helper(ahead_m=60, lane=0)
    .pedestrian(ahead_m=80)
)


def test_widest_view_is_a_valid_selection_solver() -> None:
    check_selection_solver(widest_view)


def test_the_helper_behind_the_truck_is_passed_over() -> None:
    run = run_episode(BEHIND_A_TRUCK, steps=5, ego=WidestViewEgo, detector=DarkBlobDetector)
    assert run.selections[0]["volunteers"] == ["vehicle_1", "vehicle_2"]
    assert run.selections[0]["selected"] == ["vehicle_2"]


def test_with_a_dead_radio_it_falls_back_to_the_helper_it_hears() -> None:
    scene = BEHIND_A_TRUCK.fault(dead_radio("vehicle_2"))
    run = run_episode(scene, steps=5, ego=WidestViewEgo, detector=DarkBlobDetector)
    assert run.selections[0]["selected"] == ["vehicle_1"]
    assert run.lost_by_cause(receiver="vehicle_2")["dead_radio"] >= 1


def test_widest_view_ego_conforms() -> None:
    check_agent_behaviour(WidestViewEgo, detector=DarkBlobDetector())


def test_dark_blob_detector_conforms() -> None:
    check_detector(DarkBlobDetector)


def test_dark_blob_detector_sees_a_pedestrian_close_ahead() -> None:
    scene = Scenario(fog_mor_m=200).helper(ahead_m=60, lane=0).pedestrian(ahead_m=15, offset_m=0.5)
    run = run_episode(scene, steps=1, detector=DarkBlobDetector)
    assert len(run.steps[0].detections["ego"][0]) >= 1
