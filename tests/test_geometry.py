"""Pinhole geometry (mavsim.sensors.geometry) against itself and against real renders."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from mavsim import seeding
from mavsim.metrics import box_iou_matrix
from mavsim.scene import load_scene, parse_scene
from mavsim.sensors import Renderer
from mavsim.sensors.camera import rotation_world_to_camera
from mavsim.sensors.geometry import (
    GeometryError,
    backproject_boxes,
    project_pedestrians,
    project_points,
)
from mavsim.world import World
from mavsim.world.world import CameraPose

CAM = parse_scene({}).camera
W, H = CAM.width_px, CAM.height_px


PITCH_RAD = math.radians(2.0)


def pose(x=0.0, y=0.0, z=1.4, yaw=0.0, pitch=PITCH_RAD) -> CameraPose:
    return CameraPose(x, y, z, yaw, pitch, 0.0, 0.0)


def ahead(p: CameraPose, forward_m, lateral_m) -> np.ndarray:
    """Ground points forward_m ahead and lateral_m to the left of the camera, (n, 2)."""
    f, lat = np.asarray(forward_m, float), np.asarray(lateral_m, float)
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    return np.stack([p.x_m + f * c - lat * s, p.y_m + f * s + lat * c], axis=1)


# ---------------------------------------------------------------------------- synthetic
def test_principal_point_and_focal_length():
    p = pose(pitch=0.0)
    uv, depth, front = project_points(np.array([[10.0, 0.0, 1.4], [10.0, -1.0, 0.4]]), p, CAM)
    assert front.all()
    np.testing.assert_allclose(depth, [10.0, 10.0])
    np.testing.assert_allclose(uv[0], [(W - 1) / 2, (H - 1) / 2])
    # 1 m right (y = -1 is south = right when facing east) and 1 m down at 10 m: f / 10 px each
    np.testing.assert_allclose(uv[1] - uv[0], [CAM.focal_px / 10, CAM.focal_px / 10])


def test_behind_camera_is_not_in_front():
    p = pose(yaw=0.5)
    pts = np.array([[-5.0, -3.0, 1.0], [0.1, 0.05, 1.4], [30.0, 20.0, 0.0]])
    uv, depth, front = project_points(pts, p, CAM)
    assert front.tolist() == [False, False, True]
    assert np.isnan(uv[:2]).all() and np.isfinite(uv[2]).all()
    assert depth[0] < 0


def test_project_points_matches_rotation_rows():
    p = pose(x=3.0, y=-2.0, z=1.7, yaw=1.1, pitch=0.05)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-50, 50, (20, 3))
    uv, depth, front = project_points(pts, p, CAM)
    rot = rotation_world_to_camera(p.yaw_rad, p.pitch_rad)
    pc = (pts - [p.x_m, p.y_m, p.z_m]) @ rot.T
    np.testing.assert_allclose(depth, pc[:, 2])
    f = CAM.focal_px
    np.testing.assert_allclose(uv[front, 0], f * pc[front, 0] / pc[front, 2] + (W - 1) / 2)
    np.testing.assert_allclose(uv[front, 1], f * pc[front, 1] / pc[front, 2] + (H - 1) / 2)


@settings(max_examples=60, deadline=None)
@given(
    yaw=st.floats(-math.pi, math.pi),
    pitch=st.floats(-0.15, 0.3),
    z=st.floats(0.6, 4.0),
    forward=st.floats(3.0, 200.0),
    lateral_frac=st.floats(-0.4, 0.4),
    height=st.floats(0.8, 2.2),
    width=st.floats(0.0, 1.0),
)
def test_round_trip_project_backproject_is_exact(
    yaw, pitch, z, forward, lateral_frac, height, width
):
    p = pose(x=120.0, y=-40.0, z=z, yaw=yaw, pitch=pitch)
    foot = ahead(p, [forward], [lateral_frac * forward])
    boxes, valid = project_pedestrians(foot, [height], [width], p, CAM, clip=False)
    # the feet must be below the horizon for the ray to come back down to the road
    assume(valid[0] and pitch + math.atan(z / forward) > 1e-3)
    est = backproject_boxes(boxes, p, CAM)
    assert est.valid[0]
    np.testing.assert_allclose(est.foot_xy_m, foot, atol=1e-6)
    np.testing.assert_allclose(est.height_m, [height], atol=1e-6)
    np.testing.assert_allclose(est.width_m, [width], atol=1e-6)
    rng = math.hypot(foot[0, 0] - p.x_m, foot[0, 1] - p.y_m)
    np.testing.assert_allclose(est.range_m, [rng], rtol=1e-9)


def test_pedestrian_box_matches_projected_points():
    p = pose(yaw=0.3, pitch=0.04)
    foot = ahead(p, [20.0, 35.0], [2.0, -4.0])
    h = np.array([1.8, 1.6])
    boxes, valid = project_pedestrians(foot, h, np.array([0.5, 0.5]), p, CAM)
    assert valid.all()
    feet3 = np.concatenate([foot, np.zeros((2, 1))], axis=1)
    heads3 = feet3 + np.array([0.0, 0.0, 1.0]) * h[:, None]
    uv_f, _, _ = project_points(feet3, p, CAM)
    uv_h, _, _ = project_points(heads3, p, CAM)
    np.testing.assert_allclose(0.5 * (boxes[:, 0] + boxes[:, 2]), uv_f[:, 0], atol=1e-9)
    np.testing.assert_allclose(boxes[:, 3], uv_f[:, 1], atol=1e-9)
    np.testing.assert_allclose(boxes[:, 1], uv_h[:, 1], atol=1e-9)


def test_project_pedestrians_clips_and_flags():
    p = pose()
    foot = ahead(p, [1.0, 10.0, 10.0, -10.0], [0.0, 0.0, 30.0, 0.0])
    h = np.array([2.5, 1.7, 1.7, 1.7])
    boxes, valid = project_pedestrians(foot, h, np.full(4, 0.5), p, CAM)
    # 1 m ahead: a huge box, clipped to the image; 30 m left at 10 m: outside; behind: invalid
    assert valid.tolist() == [True, True, False, False]
    assert boxes[0, 1] == 0.0 and boxes[0, 3] == H - 1
    assert (boxes[:2] >= 0).all() and (boxes[:2, [0, 2]] <= W - 1).all()
    assert np.isnan(boxes[2:]).all()


def test_backproject_invalid_rays():
    p = pose(pitch=0.0)
    cy = (H - 1) / 2
    boxes = np.array(
        [
            [150.0, cy - 20, 160.0, cy - 5],  # feet above the horizon: the ray never comes down
            [150.0, cy - 20, 160.0, cy + 0.5],  # hits the road 1.4 f / 0.5 = 775 m away
            [150.0, cy, 160.0, cy + 10.0],  # 38.8 m away
        ]
    )
    est = backproject_boxes(boxes, p, CAM)
    assert est.valid.tolist() == [False, False, True]
    assert np.isnan(est.foot_xy_m[:2]).all() and np.isnan(est.height_m[:2]).all()
    np.testing.assert_allclose(est.depth_m[2], 1.4 * CAM.focal_px / 10.0)
    assert backproject_boxes(boxes, p, CAM, max_range_m=1000.0).valid.tolist() == [
        False,
        True,
        True,
    ]
    assert not backproject_boxes(boxes, p, CAM, max_range_m=30.0).valid[2]


def test_geometry_rejects_bad_input():
    p = pose()
    with pytest.raises(GeometryError, match=r"boxes_xyxy_px: expected shape \(n, 4\)"):
        backproject_boxes(np.zeros((3, 3)), p, CAM)
    with pytest.raises(GeometryError, match="x2 >= x1"):
        backproject_boxes(np.array([[10.0, 10.0, 5.0, 20.0]]), p, CAM)
    with pytest.raises(GeometryError, match="finite"):
        project_points(np.array([[np.nan, 0.0, 0.0]]), p, CAM)
    with pytest.raises(GeometryError, match="one row each"):
        project_pedestrians(np.zeros((2, 2)), np.ones(3), np.ones(2), p, CAM)
    with pytest.raises(ValueError, match="height_m must be > 0"):
        project_pedestrians(np.zeros((1, 2)), np.zeros(1), np.ones(1), p, CAM)
    assert len(backproject_boxes(np.zeros((0, 4)), p, CAM)) == 0


# ---------------------------------------------------------------------------- real renders
@pytest.fixture(scope="module")
def clear_world():
    scene = load_scene("foggy_highway", {"weather": {"fog_mor_m": None}})
    world = World.from_scene(scene)
    return world, Renderer(world, seeding.rng_for(scene.seed, "render"))


def fully_seen(frame, margin_px: float = 1.0) -> np.ndarray:
    """Pedestrians fully visible and not touching the image border."""
    p = frame.pedestrians
    b = p.box_xyxy_px
    return (
        (p.visible_fraction > 0.99)
        & (b[:, 0] > margin_px)
        & (b[:, 1] > margin_px)
        & (b[:, 2] < W - 1 - margin_px)
        & (b[:, 3] < H - 1 - margin_px)
    )


def test_render_ground_truth_round_trip(clear_world):
    world, renderer = clear_world
    cam = world.scene.camera
    peds = world.pedestrians
    rows = []
    for t in (0.0, 1.0, 2.0, 3.0):
        for v in (0, 3, 4, 54):
            frame = renderer.render_vehicle(v, t)
            ok = fully_seen(frame)
            if not ok.any():
                continue
            p = frame.pedestrians
            idx = p.index[ok]
            true_h = peds.height_m[idx]
            est = backproject_boxes(p.box_xyxy_px[ok], frame.pose, cam)
            assert est.valid.all()
            err = np.hypot(*(est.foot_xy_m - p.position_m[ok, :2]).T)
            boxes, valid = project_pedestrians(
                p.position_m[ok, :2], true_h, 0.3 * true_h, frame.pose, cam
            )
            assert valid.all()
            iou = np.diag(box_iou_matrix(boxes, p.box_xyxy_px[ok]))
            crossing = np.abs(peds.vl_mps[idx]) > 0
            rows.append(
                np.stack([est.range_m, err / est.range_m, est.height_m / true_h, iou, crossing], 1)
            )
    a = np.concatenate(rows)
    assert len(a) >= 20 and (~a[:, 4].astype(bool)).sum() >= 10
    # every fully visible figure: feet within 5 % of range, height within 10 %
    assert a[:, 1].max() < 0.05
    assert np.abs(a[:, 2] - 1).max() < 0.10
    # walkers seen from behind or standing (no scissoring gait in the image plane): tight
    along = a[a[:, 4] == 0]
    assert along[:, 1].max() < 0.02
    assert along[:, 3].min() > 0.8


def test_height_prior_agrees_when_exact_and_helps_far_away():
    p = pose(yaw=0.1)
    forward = np.array([15.0, 30.0, 60.0, 90.0])
    foot = ahead(p, forward, np.full(4, 3.0))
    h = np.full(4, 1.7)
    boxes, valid = project_pedestrians(foot, h, np.full(4, 0.5), p, CAM, clip=False)
    assert valid.all()
    # exact boxes and the true height: both cues agree, the estimate is exact
    est = backproject_boxes(boxes, p, CAM, height_prior_m=1.7)
    np.testing.assert_allclose(est.foot_xy_m, foot, atol=1e-6)
    np.testing.assert_allclose(est.height_m, h, atol=1e-6)
    # the whole box one pixel too high: the ground cue alone is far off at range, the height
    # cue is not, and the prior pulls the estimate back (a shrunk box would fool both cues)
    off = boxes.copy()
    off[:, [1, 3]] -= 1.0
    ground = backproject_boxes(off, p, CAM)
    both = backproject_boxes(off, p, CAM, height_prior_m=1.7)
    err_ground = np.hypot(*(ground.foot_xy_m - foot).T)
    err_both = np.hypot(*(both.foot_xy_m - foot).T)
    assert (err_both < err_ground).all(), (err_ground, err_both)
    assert err_ground[2] > 5.0 and err_both[2] < 0.6 * err_ground[2]
    with pytest.raises(GeometryError):
        backproject_boxes(boxes, p, CAM, height_prior_m=-1.0)
