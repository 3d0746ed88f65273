"""Late fusion in BEV (agents.fusion): containers, clustering, methods, messages, real renders."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.fusion import (
    FusionError,
    WorldDetections,
    camera_state,
    cluster,
    from_message,
    fuse,
    to_message_objects,
)
from mavsim import seeding
from mavsim.metrics import match_bev
from mavsim.scene import load_scene, parse_scene
from mavsim.sensors import Renderer
from mavsim.sensors.geometry import project_pedestrians
from mavsim.world import World
from mavsim.world.world import CameraPose
from transport.codec import decode, encode
from transport.messages import CameraState, Detections, ImageBox, WorldObject

CAM = parse_scene({}).camera
EGO_XY = np.array([0.0, 0.0])


def wd(xy, score, source, height=None, width=None) -> WorldDetections:
    xy = np.asarray(xy, float).reshape(-1, 2)
    n = len(xy)
    return WorldDetections(
        xy,
        np.full(n, 1.7) if height is None else np.asarray(height, float),
        np.full(n, 0.5) if width is None else np.asarray(width, float),
        np.asarray(score, float).reshape(n),
        np.full(n, source, np.int64),
    )


# ---------------------------------------------------------------------------- container
def test_world_detections_validates_and_is_immutable():
    a = np.array([[1.0, 2.0]])
    d = WorldDetections(a, [1.7], [0.5], [0.9], [3])
    assert len(d) == 1 and d.source.dtype == np.int64 and np.isnan(d.box_xyxy_px).all()
    with pytest.raises(ValueError, match="read-only"):
        d.foot_xy_m[0, 0] = 5.0
    a[0, 0] = 9.0  # the caller's array is copied, not frozen or aliased
    assert d.foot_xy_m[0, 0] == 1.0
    with pytest.raises(FusionError, match=r"height_m: expected shape \(1,\)"):
        WorldDetections(a, [1.7, 1.8], [0.5], [0.9], [0])
    with pytest.raises(FusionError, match="source: expected integer"):
        WorldDetections(a, [1.7], [0.5], [0.9], [0.5])
    with pytest.raises(FusionError, match="score: values must be finite"):
        WorldDetections(a, [1.7], [0.5], [np.nan], [0])
    assert len(WorldDetections.empty()) == 0
    both = WorldDetections.concat([wd([[0, 0]], 0.5, 0), WorldDetections.empty(), d])
    assert both.source.tolist() == [0, 3] and len(WorldDetections.concat([])) == 0


def test_from_boxes_back_projects_and_drops_invalid():
    pose = CameraPose(10.0, 5.0, 1.4, 0.2, math.radians(2.0), 0.0, 0.0)
    c, s = math.cos(0.2), math.sin(0.2)
    feet = np.array([[10 + 20 * c, 5 + 20 * s], [10 + 40 * c + 2 * s, 5 + 40 * s - 2 * c]])
    boxes, valid = project_pedestrians(feet, np.array([1.8, 1.6]), np.array([0.5, 0.6]), pose, CAM)
    assert valid.all()
    sky = np.array([[100.0, 10.0, 110.0, 20.0]])  # above the horizon
    got = WorldDetections.from_boxes(
        np.concatenate([boxes, sky]), np.array([0.9, 0.8, 0.7]), pose, CAM, source=2
    )
    assert len(got) == 2 and got.source.tolist() == [2, 2]
    np.testing.assert_allclose(got.foot_xy_m, feet, atol=1e-6)
    np.testing.assert_allclose(got.height_m, [1.8, 1.6], atol=1e-6)
    np.testing.assert_allclose(got.box_xyxy_px, boxes)
    assert got.score.tolist() == [0.9, 0.8]


def test_pose_noise_needs_rng_and_is_reproducible():
    pose = CameraPose(0.0, 0.0, 1.4, 0.0, math.radians(2.0), 0.0, 0.0)
    boxes, _ = project_pedestrians(np.array([[50.0, 0.0]]), [1.7], [0.5], pose, CAM)
    with pytest.raises(FusionError, match="rng: a numpy Generator is required"):
        WorldDetections.from_boxes(boxes, [0.9], pose, CAM, 1, pose_noise_m=0.5)
    with pytest.raises(FusionError, match="must be >= 0"):
        WorldDetections.from_boxes(boxes, [0.9], pose, CAM, 1, pose_noise_rad=-0.1)
    exact = WorldDetections.from_boxes(boxes, [0.9], pose, CAM, 1)
    np.testing.assert_allclose(exact.foot_xy_m, [[50.0, 0.0]], atol=1e-6)

    def noisy(seed: int, **kw) -> np.ndarray:
        rng = np.random.default_rng(seed)
        return WorldDetections.from_boxes(boxes, [0.9], pose, CAM, 1, rng=rng, **kw).foot_xy_m

    np.testing.assert_array_equal(noisy(7, pose_noise_m=0.5), noisy(7, pose_noise_m=0.5))
    assert not np.allclose(noisy(7, pose_noise_m=0.5), noisy(8, pose_noise_m=0.5))
    # a yaw error swings the foot sideways by about range * angle, and keeps the range
    offs = np.array([noisy(k, pose_noise_rad=0.01)[0] for k in range(200)])
    assert np.std(offs[:, 1]) == pytest.approx(50 * 0.01, rel=0.2)
    np.testing.assert_allclose(np.hypot(*offs.T), 50.0, rtol=1e-6)


# ---------------------------------------------------------------------------- fusion
def test_two_senders_same_pedestrian():
    ego = wd([[20.0, 1.0]], 0.5, 0)
    helper = wd([[20.6, 1.2]], 0.9, 3, height=[1.9])
    nms = fuse([ego, helper], "nms", ego_xy_m=EGO_XY)
    assert len(nms) == 1
    # the ego's own position stands, with the cluster's best score
    assert nms.source.tolist() == [0] and nms.score.tolist() == [0.9]
    np.testing.assert_allclose(nms.foot_xy_m, [[20.0, 1.0]])
    classic = fuse([ego, helper], "nms", ego_xy_m=EGO_XY, prefer_ego=False)
    assert classic.source.tolist() == [3] and classic.score.tolist() == [0.9]
    np.testing.assert_allclose(classic.foot_xy_m, [[20.6, 1.2]])
    vote = fuse([ego, helper], "vote", ego_xy_m=EGO_XY)
    assert len(vote) == 1 and vote.score.tolist() == [0.9]
    np.testing.assert_allclose(vote.foot_xy_m, [[(0.5 * 20 + 0.9 * 20.6) / 1.4, 1.2 - 0.1 / 1.4]])
    np.testing.assert_allclose(vote.height_m, [(0.5 * 1.7 + 0.9 * 1.9) / 1.4])
    assert len(fuse([ego, helper], "union", ego_xy_m=EGO_XY)) == 2


def test_vote_drops_single_source_and_keeps_confident_ego():
    shared = [wd([[30.0, 0.0]], 0.7, 0), wd([[30.5, 0.0]], 0.6, 1)]
    helper_only = wd([[60.0, -5.0]], 0.99, 2)
    ego_sure, ego_unsure = wd([[15.0, 3.0]], 0.8, 0), wd([[15.0, -3.0]], 0.3, 0)
    dets = [*shared, helper_only, ego_sure, ego_unsure]
    vote = fuse(dets, "vote", ego_xy_m=EGO_XY)
    assert sorted(map(tuple, np.round(vote.foot_xy_m, 1).tolist())) == [(15.0, 3.0), (30.2, 0.0)]
    assert len(fuse(dets, "nms", ego_xy_m=EGO_XY)) == 4
    # helpers alone never vote a pedestrian in with min_votes 2, but do with min_votes 1
    assert len(fuse([helper_only], "vote", ego_xy_m=EGO_XY)) == 0
    assert len(fuse([helper_only], "vote", ego_xy_m=EGO_XY, min_votes=1)) == 1
    # two helpers agreeing are a majority without the ego
    pair = [wd([[60.0, -5.0]], 0.4, 2), wd([[60.5, -5.5]], 0.5, 4)]
    assert len(fuse(pair, "vote", ego_xy_m=EGO_XY)) == 1
    assert len(fuse(dets, "vote", ego_xy_m=EGO_XY, ego_keep_score=0.9)) == 1


def test_gate_grows_with_range():
    near = [wd([[20.0, 0.0]], 0.9, 0), wd([[23.0, 0.0]], 0.8, 1)]  # 3 m apart, gate 1.6 m
    far = [wd([[60.0, 0.0]], 0.9, 0), wd([[63.0, 0.0]], 0.8, 1)]  # 3 m apart, gate 5.0 m
    assert len(fuse(near, "nms", ego_xy_m=EGO_XY)) == 2
    assert len(fuse(far, "nms", ego_xy_m=EGO_XY)) == 1
    # the range is measured from the ego: the same pair is near for an ego at x = 50
    assert len(fuse(far, "nms", ego_xy_m=np.array([50.0, 0.0]))) == 2
    assert len(fuse(far, "nms", ego_xy_m=EGO_XY, gate_rel=0.0, depth_gate_per_m2=0.0)) == 2
    assert len(fuse(near, "nms", ego_xy_m=EGO_XY, gate_m=3.5)) == 1


def test_gate_is_long_along_the_line_of_sight():
    # at 60 m one pixel of box-bottom error is ~9 m of depth: 3 m along the sight line is the
    # same pedestrian, 3 m across it (bearing is accurate) is not, when gate_rel is 0
    along = [wd([[60.0, 0.0]], 0.9, 0), wd([[63.0, 0.0]], 0.8, 1)]
    across = [wd([[60.0, 0.0]], 0.9, 0), wd([[60.0, 3.0]], 0.8, 1)]
    assert len(fuse(along, "nms", ego_xy_m=EGO_XY, gate_rel=0.0)) == 1
    assert len(fuse(across, "nms", ego_xy_m=EGO_XY, gate_rel=0.0)) == 2
    assert len(fuse(along, "nms", ego_xy_m=EGO_XY, gate_rel=0.0, depth_gate_per_m2=0.0)) == 2


def test_one_detection_per_source_in_a_cluster():
    # a sender's own two boxes 0.6 m apart are two people; the other sender sees both
    a = wd([[40.0, 0.0], [40.0, 0.6]], [0.9, 0.8], 0)
    b = wd([[40.2, 0.55], [40.1, 0.05]], [0.7, 0.6], 1)
    labels = cluster(WorldDetections.concat([a, b]), ego_xy_m=EGO_XY)
    # nearest per source: a0 (seed) takes b1 (0.11 m), a1 takes b0
    assert labels.tolist() == [0, 1, 1, 0]
    assert len(fuse([a, b], "vote", ego_xy_m=EGO_XY)) == 2


def test_fuse_rejects_bad_options():
    with pytest.raises(FusionError, match="is not one of nms, vote, union"):
        fuse([], "mean", ego_xy_m=EGO_XY)
    with pytest.raises(FusionError, match="min_votes: must be an integer >= 1"):
        fuse([], "vote", ego_xy_m=EGO_XY, min_votes=0)
    with pytest.raises(FusionError, match="ego_xy_m: expected 2 finite numbers"):
        fuse([wd([[1.0, 1.0]], 0.5, 0)], ego_xy_m=np.array([1.0, 2.0, 3.0]))
    assert len(fuse([], ego_xy_m=EGO_XY)) == 0


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 14),
    seed=st.integers(0, 2**32 - 1),
    method=st.sampled_from(["nms", "vote", "union"]),
)
def test_fusion_is_deterministic_and_order_free(n, seed, method):
    rng = np.random.default_rng(seed)
    xy = rng.uniform([5.0, -8.0], [80.0, 8.0], (n, 2))
    scores = rng.permutation(n) / n + 0.01  # distinct
    src = rng.integers(0, 4, n)
    d = WorldDetections(xy, np.full(n, 1.7), np.full(n, 0.5), scores, src)
    out = fuse(d, method, ego_xy_m=EGO_XY)
    perm = rng.permutation(n)
    again = fuse(d.take(perm), method, ego_xy_m=EGO_XY)
    np.testing.assert_allclose(out.foot_xy_m, again.foot_xy_m, rtol=1e-12)
    np.testing.assert_array_equal(out.source, again.source)
    np.testing.assert_array_equal(out.score, again.score)
    assert (np.diff(out.score) <= 0).all()  # ranked
    labels = cluster(d, ego_xy_m=EGO_XY)
    for c in np.unique(labels):
        members = src[labels == c]
        assert len(set(members.tolist())) == members.size  # one per source
    n_clusters = labels.max() + 1
    assert len(out) == {"union": n, "nms": n_clusters}.get(method, len(out))
    assert len(out) <= n


# ---------------------------------------------------------------------------- messages
def test_message_round_trip_through_codec():
    d = WorldDetections(
        np.array([[210.0, 4.1], [250.5, -3.0]]),
        np.array([1.72, 1.6]),
        np.array([0.5, 0.45]),
        np.array([0.87, 0.4]),
        np.array([2, 2]),
        np.array([[10.0, 20.0, 30.0, 80.0], [100.0, 80.0, 104.0, 92.0]]),
    )
    objects, boxes = to_message_objects(d)
    assert len(objects) == len(boxes) == 2 and objects[0].label == "pedestrian"
    pose = CameraPose(180.0, 3.5, 1.4, 0.01, 0.035, 0.0, 0.0)
    msg = Detections("v2", 1, 5, 0.5, 5, camera_state(pose), objects, boxes)
    back = from_message(decode(encode(msg)), source=2)
    for name in ("foot_xy_m", "height_m", "width_m", "score", "source", "box_xyxy_px"):
        np.testing.assert_array_equal(getattr(back, name), getattr(d, name))
    # no image boxes (a fused set): objects only
    assert to_message_objects(WorldDetections(d.foot_xy_m, [1, 1], [1, 1], [1, 1], [0, 0]))[1] == ()


def test_from_message_defaults_and_labels():
    cam_state = CameraState(0.0, 0.0, 1.4, 0.0, 0.035)
    objs = (
        WorldObject("pedestrian", 20.0, 1.0, 0.0, float("nan"), 0.8),
        WorldObject("sign", 25.0, 4.0, 2.0, 0.8, 0.9),
    )
    msg = Detections("v1", 0, 1, 0.1, 1, cam_state, objs, ())
    got = from_message(msg, source=1)
    assert len(got) == 1 and got.source.tolist() == [1]
    assert got.height_m.tolist() == [1.7] and got.width_m.tolist() == [0.5]
    # a box-only message is back-projected from its camera pose when the camera is known
    pose = CameraPose(0.0, 0.0, 1.4, 0.0, 0.035, 0.0, 0.0)
    b, _ = project_pedestrians(np.array([[30.0, -2.0]]), [1.8], [0.5], pose, CAM)
    box_msg = Detections("v1", 1, 1, 0.1, 1, cam_state, (), (ImageBox("pedestrian", *b[0], 0.6),))
    assert len(from_message(box_msg, source=1)) == 0
    got = from_message(box_msg, source=1, cam=CAM)
    np.testing.assert_allclose(got.foot_xy_m, [[30.0, -2.0]], atol=1e-6)
    np.testing.assert_allclose(got.height_m, [1.8], atol=1e-6)


# ---------------------------------------------------------------------------- real renders
@pytest.fixture(scope="module")
def clear_world():
    # the default scene as it was when the views below were picked (issue 27 changed its
    # pedestrians, traffic and incidents; the vehicle indices are this world's)
    scene = load_scene(
        "foggy_highway",
        {
            "weather": {"fog_mor_m": None},
            "pedestrians.count": 12,
            "pedestrians.interval_m": [15.0, 250.0],
            "traffic.speed": {"mean_mps": 27.0, "std_mps": 3.0, "min_mps": 20.0, "max_mps": 33.0},
            "traffic.types.car.share": 0.65,
            "traffic.types.truck.share": 0.15,
            "incidents": [],
        },
    )
    world = World.from_scene(scene)
    return world, Renderer(world, seeding.rng_for(scene.seed, "render"))


@pytest.mark.parametrize("t_s,vehicles", [(1.0, (0, 3)), (2.0, (4, 54, 32, 5))])
def test_rendered_views_fuse_one_cluster_per_pedestrian(clear_world, t_s, vehicles):
    world, renderer = clear_world
    cam = world.scene.camera
    w, h = cam.width_px, cam.height_px
    parts, truth, feet = [], [], {}
    for source, v in enumerate(vehicles):
        frame = renderer.render_vehicle(v, t_s)
        p = frame.pedestrians
        b = p.box_xyxy_px
        ok = (
            (p.visible_fraction > 0.99)
            & (b[:, 0] > 1)
            & (b[:, 1] > 1)
            & (b[:, 2] < w - 2)
            & (b[:, 3] < h - 2)
        )
        scores = np.linspace(0.9, 0.5, int(ok.sum()))
        parts.append(WorldDetections.from_boxes(b[ok], scores, frame.pose, cam, source))
        truth.append(p.index[ok])
        feet.update(zip(p.index[ok].tolist(), p.position_m[ok, :2], strict=True))
    ego = renderer.render_vehicle(vehicles[0], t_s).pose
    all_det, ped = WorldDetections.concat(parts), np.concatenate(truth)
    assert len(all_det) == ped.size
    labels = cluster(all_det, ego_xy_m=np.array([ego.x_m, ego.y_m]))
    seen_by = {int(i): {s for s, t in enumerate(truth) if i in t} for i in np.unique(ped)}
    shared = [i for i, s in seen_by.items() if len(s) >= 2]
    assert shared, "the views must share at least one pedestrian"
    # the partition by cluster equals the partition by pedestrian identity
    for lab in np.unique(labels):
        assert np.unique(ped[labels == lab]).size == 1
    for i in np.unique(ped):
        assert np.unique(labels[ped == i]).size == 1
    vote = fuse(parts, "vote", ego_xy_m=np.array([ego.x_m, ego.y_m]))
    nms = fuse(parts, "nms", ego_xy_m=np.array([ego.x_m, ego.y_m]))
    assert len(nms) == np.unique(ped).size
    ego_only_sure = [
        i for i, s in seen_by.items() if s == {0} and parts[0].score[truth[0] == i][0] >= 0.6
    ]
    assert len(vote) == len(shared) + len(ego_only_sure)
    # and every fused pedestrian lands on a true one (a tight gate: 0.5 m or 1 % of range)
    ids = sorted(feet)
    m = match_bev(
        vote.foot_xy_m, vote.score, np.array([feet[i] for i in ids]), [ego.x_m, ego.y_m], 0.5, 0.01
    )
    assert m.tp.all()
