"""Tests of the forward-camera renderer on hand-built worlds.

Every world here is built by ``build_world``: a road from the scene, the ego (index 0, the
camera vehicle) plus only the vehicles and pedestrians a test places, no distractors, no sensor
noise and no motion blur unless the test is about them. Pixels are then checked against what
the geometry, the Koschmieder fog model and the paper's blur formula say they must be.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pytest

from mavsim.scene import parse_scene
from mavsim.sensors.camera import blur_length_px, rotation_world_to_camera
from mavsim.sensors.raster import SKY_DEPTH_M
from mavsim.sensors.renderer import (
    FIRST_OBJECT_ID,
    ID_PAINT,
    ID_ROAD,
    ID_SKY,
    Frame,
    Renderer,
)
from mavsim.world.entities import Pedestrians, Roadside, Vehicles
from mavsim.world.world import World

EGO_S0_M = 100.0  # ego centre at t = 0
EGO = {
    "s": EGO_S0_M,
    "l": 0.0,
    "v": 0.0,
    "kind": 0,
    "L": 4.5,
    "W": 1.8,
    "H": 1.5,
    "rgb": (200, 200, 210),
}
CAM_S_M = EGO_S0_M + 0.5 * EGO["L"]  # the camera sits on the ego's front bumper
TRUCK = {"kind": 2, "L": 12.0, "W": 2.5, "H": 3.6, "rgb": (200, 40, 30)}
SKIN, SHIRT, TROUSERS = (230, 190, 160), (0, 200, 0), (20, 20, 160)
LANE_W = 3.5  # default lane width; 3 lanes, ego in the middle one (l = 0)


def build_world(
    vehicles: Sequence[dict] = (),
    peds: Sequence[dict] = (),
    fog_mor_m: float | None = None,
    camera: dict | None = None,
    road: dict | None = None,
    weather: dict | None = None,
    ego: dict | None = None,
) -> World:
    """A world with the ego at s = EGO_S0_M (centre lane) and exactly the objects given.

    ``vehicles``: dicts with s (centre arc length at t = 0, m), l (lateral offset, m) and
    optionally v, kind, L, W, H, rgb (defaults: a stationary car). ``peds``: dicts with s, l
    (feet) and optionally h (height), skin, shirt, trousers. Standing, no gait.
    """
    scene = parse_scene(
        {
            "weather": {"fog_mor_m": fog_mor_m, **(weather or {})},
            "camera": {"noise_std_dn": 0.0, "exposure_s": 0.0, **(camera or {})},
            "road": road or {},
            "pedestrians": {"count": 0},
            "distractors": {"density_per_km": 0.0},
            "cp": {"volunteers": 1, "select": 1},
        }
    )
    world = World.from_scene(scene)
    rows = [{**EGO, **(ego or {})}] + [{**EGO, "rgb": (90, 90, 90), **v} for v in vehicles]
    n = len(rows)
    col = lambda key, dtype=float: np.array([r[key] for r in rows], dtype)  # noqa: E731
    veh = Vehicles(
        s0_m=col("s"),
        lane=np.ones(n, int),
        l_m=col("l"),
        speed_mps=col("v"),
        kind=col("kind", int),
        length_m=col("L"),
        width_m=col("W"),
        height_m=col("H"),
        color_rgb=col("rgb", np.uint8).reshape(n, 3),
        stopped=np.zeros(n, bool),
    )
    m = len(peds)
    pcol = lambda key, default: np.array(  # noqa: E731
        [p.get(key, default) for p in peds], np.uint8 if key != "h" else float
    )
    pedestrians = Pedestrians(
        s0_m=np.array([p["s"] for p in peds], float),
        l0_m=np.array([p["l"] for p in peds], float),
        vs_mps=np.zeros(m),
        vl_mps=np.zeros(m),
        height_m=pcol("h", 1.8),
        walking=np.zeros(m, bool),
        phase_rad=np.zeros(m),
        placement=np.zeros(m, int),
        skin_rgb=pcol("skin", SKIN).reshape(m, 3),
        shirt_rgb=pcol("shirt", SHIRT).reshape(m, 3),
        trousers_rgb=pcol("trousers", TROUSERS).reshape(m, 3),
    )
    roadside = Roadside(
        np.zeros(0),
        np.zeros(0),
        np.zeros(0, int),
        np.zeros(0),
        np.zeros(0),
        np.zeros((0, 3), np.uint8),
    )
    return dataclasses.replace(
        world, vehicles=veh, pedestrians=pedestrians, roadside=roadside, volunteers=np.zeros(0, int)
    )


def render(world: World, seed: int = 0, t_s: float = 0.0) -> Frame:
    """The ego's camera frame."""
    return Renderer(world, np.random.default_rng(seed)).render_vehicle(0, t_s)


def object_mask(frame: Frame) -> np.ndarray:
    """Pixels showing any object (vehicle, pedestrian), as opposed to ground and sky."""
    return frame.surface_ids >= FIRST_OBJECT_ID


def truck_at(rear_m: float, l_m: float, **kw) -> dict:
    """A truck whose rear face is ``rear_m`` ahead of the camera (centre arc length s)."""
    return {**TRUCK, "s": CAM_S_M + rear_m + 0.5 * TRUCK["L"], "l": l_m, **kw}


def ped_row(frame: Frame, ped_index: int) -> int:
    rows = np.flatnonzero(frame.pedestrians.index == ped_index)
    assert rows.size == 1, f"pedestrian {ped_index} not in the frame's ground truth"
    return int(rows[0])


# ---------------------------------------------------------------------------------- occlusion
def check_pedestrian_unoccluded(vehicles: Sequence[dict], ped: dict) -> Frame:
    """Render the pedestrian with and without the vehicles; it must look identical in both."""
    alone = render(build_world(peds=[ped]))
    both = render(build_world(vehicles=vehicles, peds=[ped]))
    mask = object_mask(alone)  # the pedestrian's own pixels
    assert mask.sum() > 50
    truth = both.pedestrians
    k = ped_row(both, 0)
    assert truth.visible_fraction[k] > 0.95, truth.visible_fraction[k]
    assert alone.pedestrians.visible_fraction[0] > 0.95
    # the vehicles must not paint over the pedestrian: same ids (same draw), same pixels
    np.testing.assert_array_equal(both.image[mask], alone.image[mask])
    # every surface id seen at its pixels is one of its own surfaces: pedestrian colours only,
    # and such a surface covers nothing outside the pedestrian's box
    x1, y1, x2, y2 = truth.box_xyxy_px[k]
    palette = np.array(
        [ped.get("skin", SKIN), ped.get("shirt", SHIRT), ped.get("trousers", TROUSERS)], float
    )
    for sid in np.unique(both.surface_ids[mask]):
        assert sid >= FIRST_OBJECT_ID
        ys, xs = np.nonzero(both.surface_ids == sid)
        assert xs.min() >= math.floor(x1) and xs.max() <= math.ceil(x2)
        assert ys.min() >= math.floor(y1) and ys.max() <= math.ceil(y2)
        mean_rgb = both.image[ys, xs].astype(float).mean(axis=0)
        err = np.abs(palette - mean_rgb).max(axis=1)
        assert err.min() < 10.0, (sid, mean_rgb)
    # depth at its pixels is its distance (billboard: within a few per cent of the centre's)
    d = both.depth_m[mask]
    assert np.all(np.abs(d / truth.distance_m[k] - 1.0) < 0.03), (d.min(), d.max())
    return both


def test_pedestrian_in_front_of_truck_same_lane():
    ped = {"s": CAM_S_M + 8.0, "l": 0.3}
    both = check_pedestrian_unoccluded([truck_at(14.0, 0.0)], ped)
    # and the truck really is behind it: truck pixels all round the figure
    assert object_mask(both).sum() > 3 * object_mask(render(build_world(peds=[ped]))).sum()


@pytest.mark.parametrize("side", [1.0, -1.0], ids=["truck_left", "truck_right"])
@pytest.mark.parametrize("ped_ahead_m", [6.0, 9.0, 12.0, 15.0])
@pytest.mark.parametrize("ped_l_m", [1.2, 1.9])
def test_pedestrian_beside_long_truck_in_adjacent_lane(side, ped_ahead_m, ped_l_m):
    """The tricky case: the pedestrian stands between the camera and the truck's side face,
    while the truck's nearest point is closer to the camera than the pedestrian."""
    truck = truck_at(4.0, side * LANE_W)
    ped = {"s": CAM_S_M + ped_ahead_m, "l": side * ped_l_m}
    # setup guard: the truck spans the pedestrian's s, is farther out, and has a nearer point
    near_s = truck["s"] - 0.5 * TRUCK["L"] - CAM_S_M
    side_l = LANE_W - 0.5 * TRUCK["W"]
    assert near_s < ped_ahead_m < near_s + TRUCK["L"] and ped_l_m + 0.25 < side_l
    assert math.hypot(near_s, side_l) < math.hypot(ped_ahead_m, ped_l_m)
    both = check_pedestrian_unoccluded([truck], ped)
    assert object_mask(both).sum() > 1500  # the truck is drawn


def test_pedestrian_behind_truck_is_hidden():
    ped = {"s": CAM_S_M + 30.0, "l": 0.0}
    alone = render(build_world(peds=[ped]))
    frame = render(build_world(vehicles=[truck_at(6.0, 0.0)], peds=[ped]))
    mask = object_mask(alone)
    k = ped_row(frame, 0)
    assert frame.pedestrians.visible_fraction[k] < 0.05
    # its pixels show the truck's rear face, about 6 m away, in the truck's colour
    assert np.all(frame.depth_m[mask] < 8.0)
    rear = np.array(TRUCK["rgb"]) * 0.80  # rear-face shade
    assert np.abs(frame.image[mask].astype(float).mean(axis=0) - rear).max() < 8.0


def test_pedestrian_in_the_open_is_fully_visible():
    frame = render(build_world(peds=[{"s": CAM_S_M + 15.0, "l": -LANE_W}]))
    assert len(frame.pedestrians) == 1
    assert frame.pedestrians.visible_fraction[0] > 0.95
    d = frame.depth_m[object_mask(frame)]
    assert np.all(np.abs(d / frame.pedestrians.distance_m[0] - 1.0) < 0.03)


# ---------------------------------------------------------------------------------- fog
TRUCK_FOG_RGB = (25, 75, 125)  # rear face J = 0.8 * this = (20, 60, 100), exact in uint8


def truck_rear_pixels(d_m: float, fog_mor_m: float | None):
    world = build_world(vehicles=[truck_at(d_m, 0.0, rgb=TRUCK_FOG_RGB)], fog_mor_m=fog_mor_m)
    renderer = Renderer(world, np.random.default_rng(3))
    frame = renderer.render_vehicle(0, 0.0)
    mask = object_mask(frame)
    # only the rear face is visible from straight behind (sides and top face away)
    assert np.unique(frame.surface_ids[mask]).size == 1
    assert mask.sum() > 150
    return renderer, frame, mask


@pytest.mark.parametrize("d_m", [10.0, 20.0, 40.0, 60.0])
def test_fog_contrast_follows_koschmieder(d_m):
    mor = 80.0
    beta = -math.log(0.05) / mor
    renderer, frame, mask = truck_rear_pixels(d_m, mor)
    a = 255.0 * 0.8  # default airlight
    assert renderer.airlight == pytest.approx(a)
    j = 0.8 * np.array(TRUCK_FOG_RGB, float)
    depth = frame.depth_m[mask].astype(float)
    # the rear face is the plane d m ahead: its Euclidean depth is d at the centre, a bit more
    # towards the edges
    assert np.all(depth >= d_m * 0.999) and np.median(depth) < d_m * 1.03
    t = np.exp(-beta * depth)
    pix = frame.image[mask].astype(float)
    ratio = (pix.mean(axis=0) - a) / (j - a)
    # tolerance: 1 % plus the rounding to integers, which barely averages out over a face of
    # near-constant value (up to 0.5 DN of bias in the mean)
    tol = 0.01 * t.mean() + 0.5 / np.abs(j - a)
    assert np.all(np.abs(ratio - t.mean()) <= tol), (ratio, t.mean())
    assert np.all(np.abs(ratio - math.exp(-beta * d_m)) <= tol + 0.01 * math.exp(-beta * d_m))
    # per pixel, with the renderer's own surface grain: exact up to rounding
    grain = renderer.grain[mask].astype(float)
    pred = a + (j[None, :] * grain[:, None] - a) * t[:, None]
    assert np.abs(pix - pred).max() <= 1.0
    # the sky is pure airlight in fog
    assert np.all(frame.image[frame.surface_ids == ID_SKY] == round(a))


def test_surface_grain_on_objects_not_on_sky():
    """Objects carry the fixed surface grain wherever they are in the image (also above the
    horizon, where the bare frame shows sky); the sky itself is flat."""
    frame = render(build_world(vehicles=[truck_at(6.0, 0.0, rgb=TRUCK_FOG_RGB)]))
    mask = object_mask(frame)
    assert np.unique(frame.surface_ids[mask]).size == 1  # the rear face only
    rel = frame.image[..., 2].astype(float) / (0.8 * TRUCK_FOG_RGB[2])
    horizon = math.ceil(
        0.5 * (frame.image.shape[0] - 1)
        - parse_scene({}).camera.focal_px * math.tan(math.radians(2.0))
    )
    above, below = mask.copy(), mask.copy()
    above[horizon:] = False
    below[:horizon] = False
    assert above.sum() > 1000 and below.sum() > 1000
    # grain is N(1, 0.035): the same spread on both sides of the horizon row
    assert rel[above].std() == pytest.approx(0.035, rel=0.15)
    assert rel[below].std() == pytest.approx(0.035, rel=0.15)
    sky = frame.image[frame.surface_ids == ID_SKY]
    assert sky.size > 0 and np.all(sky == sky[0])


@pytest.mark.parametrize("d_m", [10.0, 60.0])
def test_clear_weather_has_no_attenuation(d_m):
    renderer, frame, mask = truck_rear_pixels(d_m, None)
    j = 0.8 * np.array(TRUCK_FOG_RGB, float)
    pix = frame.image[mask].astype(float)
    assert np.allclose(pix.mean(axis=0) / j, 1.0, atol=0.01)
    pred = j[None, :] * renderer.grain[mask].astype(float)[:, None]
    assert np.abs(pix - pred).max() <= 1.0


def test_pedestrian_transmission_truth():
    mor = 50.0
    world = build_world(peds=[{"s": CAM_S_M + 25.0, "l": -LANE_W}], fog_mor_m=mor)
    truth = render(world).pedestrians
    assert truth.transmission[0] == pytest.approx(
        math.exp(math.log(0.05) / mor * truth.distance_m[0]), rel=1e-9
    )
    assert truth.distance_m[0] == pytest.approx(math.hypot(25.0, LANE_W, 0.9 - 1.4), rel=1e-6)


# ---------------------------------------------------------------------------------- blur
def test_blur_length_formula():
    cam = parse_scene({}).camera  # e = 5 ms, r = 3.6 mm, u = 13 um, z = 10 m, phi = 0
    v = 25.0
    paper = v * 0.005 * 3.6e-3 / (10.0 * 13e-6)  # v e r / (z u) = 3.4615 px
    assert float(blur_length_px(cam, v)) == pytest.approx(paper, rel=1e-12)
    assert paper == pytest.approx(3.4615384615, rel=1e-9)
    assert np.allclose(
        blur_length_px(cam, np.array([0.0, 10.0, 20.0])), [0.0, 0.4 * paper, 0.8 * paper]
    )
    # phi = 30 deg, Q = 50 px, by hand: num = 0.125 (3.6e-3 cos 30 - 13e-6 * 50 * 0.5)
    # = 3.490864e-4, den = 0.125 * 13e-6 * 0.5 + 10 * 13e-6 = 1.308125e-4 -> L = 2.668601 px
    cam2 = parse_scene({"camera": {"blur_angle_deg": 30.0, "blur_start_px": 50.0}}).camera
    assert float(blur_length_px(cam2, v)) == pytest.approx(2.6686015, rel=1e-6)
    # phi alone (Q = 0): v e r cos(phi) / (v e u sin(phi) + z u)
    cam3 = parse_scene({"camera": {"blur_angle_deg": 30.0}}).camera
    by_hand = 0.125 * 3.6e-3 * math.cos(math.radians(30)) / (0.125 * 13e-6 * 0.5 + 10 * 13e-6)
    assert float(blur_length_px(cam3, v)) == pytest.approx(by_hand, rel=1e-12)
    assert float(blur_length_px(cam2, v)) < float(blur_length_px(cam3, v)) < paper


def edge_ramp_width(row: np.ndarray, lo: float, hi: float, margin: float = 3.0) -> int:
    """Pixels strictly between the two plateau levels (with a margin for rounding), + 1."""
    between = (row > min(lo, hi) + margin) & (row < max(lo, hi) - margin)
    return int(between.sum()) + 1


@pytest.mark.parametrize("target_px", [5.0, 8.0, 6.4])
def test_motion_blur_edge_width(target_px):
    speed = 25.0
    cam = parse_scene({}).camera
    exposure = target_px / float(blur_length_px(cam, speed)) * cam.exposure_s
    # black truck in light fog against the sky: the sky is exactly the airlight and the truck
    # exactly A (1 - t), so both plateaus are flat (no surface grain on black or on sky)
    kw = {"vehicles": [truck_at(8.0, 0.0, rgb=(0, 0, 0))], "fog_mor_m": 200.0, "ego": {"v": speed}}
    sharp = render(build_world(camera={"pitch_deg": 0.0}, **kw))
    frame = render(build_world(camera={"pitch_deg": 0.0, "exposure_s": exposure}, **kw))
    length = float(blur_length_px(frame_cam(exposure), speed))
    assert length == pytest.approx(target_px, rel=1e-9)
    assert frame.blur_px == pytest.approx(length)
    y = 60  # above the horizon (row 95.5), below the truck's top: truck against sky
    obj = object_mask(sharp)[y]
    edges = np.flatnonzero(np.diff(obj.astype(int)))
    assert edges.size == 2  # left and right side of the rear face
    widths = []
    for e in edges:
        seg = frame.image[y, e - 15 : e + 16, 1].astype(float)
        ref = sharp.image[y, e - 15 : e + 16, 1].astype(float)
        lo, hi = ref.min(), ref.max()
        assert hi - lo > 100  # a high-contrast edge
        assert np.ptp(ref[:10]) <= 1 and np.ptp(ref[-10:]) <= 1  # flat plateaus
        assert edge_ramp_width(ref, lo, hi) == 1
        widths.append(edge_ramp_width(seg, lo, hi))
    assert all(abs(w - length) <= 1.0 for w in widths), (widths, length)
    # exactly: the renderer's box filter is round(L) px wide
    assert widths == [round(length)] * 2, (widths, length)
    # the blur is horizontal: the truck's top edge stays sharp in a column
    col = frame.image[:, int(sharp.image.shape[1] // 2), 1].astype(float)
    top = col[20:60]
    assert edge_ramp_width(top, top.min(), top.max()) == 1


def frame_cam(exposure: float):
    return parse_scene({"camera": {"exposure_s": exposure}}).camera


# ---------------------------------------------------------------------------------- determinism
def full_scene_world(seed: int = 5) -> World:
    """A default scene (traffic, pedestrians, distractors, fog, noise, blur)."""
    return World.from_scene(parse_scene({"seed": seed, "pedestrians": {"count": 40}}))


def assert_same_frame(a: Frame, b: Frame) -> None:
    assert a.image.tobytes() == b.image.tobytes()
    assert a.depth_m.tobytes() == b.depth_m.tobytes()
    assert a.surface_ids.tobytes() == b.surface_ids.tobytes()
    for f in dataclasses.fields(a.pedestrians):
        np.testing.assert_array_equal(
            getattr(a.pedestrians, f.name), getattr(b.pedestrians, f.name)
        )
    np.testing.assert_array_equal(a.vehicles_in_view, b.vehicles_in_view)


def test_same_seed_same_bytes_and_order_independent():
    w1, w2 = full_scene_world(), full_scene_world()
    helper = int(w1.volunteers[0])
    r1 = Renderer(w1, np.random.default_rng(11))
    r2 = Renderer(w2, np.random.default_rng(11))
    a1 = r1.render_vehicle(0, 0.0)
    b1 = r1.render_vehicle(helper, 0.7)
    b2 = r2.render_vehicle(helper, 0.7)
    a2 = r2.render_vehicle(0, 0.0)
    assert_same_frame(a1, a2)
    assert_same_frame(b1, b2)
    assert_same_frame(a1, r1.render_vehicle(0, 0.0))  # again, after other times
    assert len(a1.pedestrians) > 0 and object_mask(a1).any()  # a non-trivial frame
    assert a1.blur_px > 1.0
    # another render seed: other grain and noise, same geometry
    c = Renderer(full_scene_world(), np.random.default_rng(12)).render_vehicle(0, 0.0)
    assert c.image.tobytes() != a1.image.tobytes()
    assert np.mean(c.image != a1.image) > 0.3
    assert c.depth_m.tobytes() == a1.depth_m.tobytes()
    assert c.surface_ids.tobytes() == a1.surface_ids.tobytes()
    # another frame key: other noise
    k = r1.render_vehicle(0, 0.0, frame_key=12345)
    assert k.image.tobytes() != a1.image.tobytes()
    assert k.surface_ids.tobytes() == a1.surface_ids.tobytes()


def test_sensor_noise_std():
    sigma = 3.0
    kw = {"peds": [{"s": CAM_S_M + 20.0, "l": -LANE_W}], "fog_mor_m": 80.0}
    clean = render(build_world(**kw))
    noisy = render(build_world(camera={"noise_std_dn": sigma}, **kw))
    diff = noisy.image.astype(float) - clean.image.astype(float)
    inner = (clean.image > 20) & (clean.image < 235)  # away from clipping
    assert abs(diff[inner].mean()) < 0.1
    assert diff[inner].std() == pytest.approx(math.sqrt(sigma**2 + 1 / 12), rel=0.05)


# ---------------------------------------------------------------------------------- geometry
def ground_ray_length(yn: np.ndarray, xn: np.ndarray, pitch_rad: float, h_m: float) -> np.ndarray:
    """Length of the ray through normalised image point (xn, yn) to the ground plane."""
    drop = yn * math.cos(pitch_rad) + math.sin(pitch_rad)  # downward world z per unit of z_cam
    return h_m * np.sqrt(1.0 + xn**2 + yn**2) / drop


@pytest.mark.parametrize(("pitch_deg", "h_m"), [(2.0, 1.4), (6.0, 2.5), (-4.0, 1.0), (0.0, 1.4)])
def test_flat_ground_depth_and_horizon(pitch_deg, h_m):
    frame = render(build_world(camera={"pitch_deg": pitch_deg, "mount_height_m": h_m}))
    cam = parse_scene({}).camera
    hgt, wid = frame.depth_m.shape
    f = cam.focal_px
    assert f == pytest.approx(3.6e-3 / 13e-6)
    cx, cy = 0.5 * (wid - 1), 0.5 * (hgt - 1)
    p = math.radians(pitch_deg)
    xn = (np.arange(wid) - cx) / f
    yn = (np.arange(hgt) - cy) / f
    bottom = ground_ray_length(yn[-1], xn, p, h_m)
    assert np.allclose(frame.depth_m[-1], bottom, rtol=0.01)
    # horizon: the row where the ray turns horizontal, y_h = cy - f tan(pitch)
    y_h = cy - f * math.tan(p)
    assert abs(y_h - round(y_h)) > 0.05  # setup guard: not on a pixel centre
    first_ground = math.ceil(y_h)
    assert np.all(frame.surface_ids[:first_ground] == ID_SKY)
    assert np.all(frame.surface_ids[first_ground:] != ID_SKY)
    assert np.all(frame.depth_m[:first_ground] == np.float32(SKY_DEPTH_M))
    # every ground pixel of the centre column up to 1 km: the analytic ray length
    c = wid // 2
    d = ground_ray_length(yn[first_ground:], xn[c], p, h_m)
    near = d < 1000.0
    assert near.sum() > 10
    assert np.allclose(frame.depth_m[first_ground:, c][near], d[near], rtol=0.01)
    if pitch_deg == 0.0:
        assert np.all(frame.depth_m[0] == np.float32(SKY_DEPTH_M))
        assert first_ground == math.ceil(cy)


# ---------------------------------------------------------------------------------- robustness
@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left", "right"])
def test_vehicle_right_beside_the_camera(side):
    # a truck in the adjacent lane from 4 m behind to 8 m ahead of the camera: it crosses z = 0
    truck = {**TRUCK, "s": CAM_S_M + 2.0, "l": side * LANE_W}
    frame = render(build_world(vehicles=[truck]))
    obj = object_mask(frame)
    assert 1 in frame.vehicles_in_view
    edge_col = 0 if side > 0 else frame.image.shape[1] - 1
    assert obj[:, edge_col].sum() > 0.5 * obj.shape[0]  # fills the image's side
    far_half = slice(obj.shape[1] // 2 + 10, None) if side > 0 else slice(0, obj.shape[1] // 2 - 10)
    assert not obj[:, far_half].any()
    assert np.all(np.isfinite(frame.depth_m)) and frame.depth_m[obj].min() > 0.5


def test_pedestrian_one_metre_ahead():
    frame = render(build_world(peds=[{"s": CAM_S_M + 1.0, "l": 0.0}]))
    truth = frame.pedestrians
    assert len(truth) == 1
    assert truth.height_px[0] > frame.image.shape[0]  # taller than the image
    assert 0.05 < truth.visible_fraction[0] < 1.0
    assert object_mask(frame).sum() > 0.1 * frame.surface_ids.size


def test_pedestrian_behind_the_camera_is_not_truth():
    frame = render(
        build_world(peds=[{"s": CAM_S_M - 3.0, "l": 0.0}, {"s": CAM_S_M + 0.2, "l": 0.0}])
    )
    assert len(frame.pedestrians) == 0
    assert not object_mask(frame).any()


@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize("kind", ["curved", "winding"])
def test_curved_and_winding_roads(kind, direction):
    road = {
        "kind": kind,
        "curve_radius_m": 150.0,
        "curve_start_m": 150.0,
        "bend_length_m": 200.0,
        "curve_direction": direction,
    }
    frame = render(build_world(road=road, ego={"s": 200.0}))  # camera 52 m into the bend
    ids = frame.surface_ids
    bottom = ids[-20:]
    assert np.mean(bottom == ID_ROAD) > 0.9
    assert np.all((bottom == ID_ROAD) | (bottom == ID_PAINT))
    # far away (about 60 m) the carriageway has swung towards the bend's inside
    y = 92
    xs = np.flatnonzero((ids[y] == ID_ROAD) | (ids[y] == ID_PAINT))
    shift = xs.mean() - 0.5 * (ids.shape[1] - 1)
    assert (shift < -20) if direction == "left" else (shift > 20), shift
    straight = render(build_world(ego={"s": 200.0})).surface_ids[y]
    xs0 = np.flatnonzero((straight == ID_ROAD) | (straight == ID_PAINT))
    assert abs(xs0.mean() - 0.5 * (ids.shape[1] - 1)) < 3


def test_empty_world_renders():
    world = build_world()
    assert len(world.pedestrians) == 0 and len(world.roadside) == 0
    frame = render(world, t_s=1.0)
    assert len(frame.pedestrians) == 0
    assert frame.pedestrians.box_xyxy_px.shape == (0, 4)
    assert frame.image.shape == (192, 320, 3) and frame.image.dtype == np.uint8
    assert not object_mask(frame).any()
    assert frame.vehicles_in_view.size == 0


# ---------------------------------------------------------------------------------- truth boxes
@pytest.mark.parametrize(
    ("ahead_m", "l_m", "h_m"), [(8.0, -2.0, 1.6), (15.0, 2.0, 1.8), (30.0, -5.5, 1.95)]
)
def test_pedestrian_box_contains_its_pixels(ahead_m, l_m, h_m):
    cam = parse_scene({}).camera
    frame = render(build_world(peds=[{"s": CAM_S_M + ahead_m, "l": l_m, "h": h_m}]))
    truth = frame.pedestrians
    assert len(truth) == 1 and truth.visible_fraction[0] > 0.95
    ys, xs = np.nonzero(object_mask(frame))
    x1, y1, x2, y2 = truth.box_xyxy_px[0]
    assert x1 <= xs.min() and xs.max() <= x2 and y1 <= ys.min() and ys.max() <= y2
    # and tight: a vertex may poke up to a pixel (plus a sliver between pixel rows) past the
    # last covered pixel centre
    assert xs.min() - x1 < 2.0 and x2 - xs.max() < 2.0
    assert ys.min() - y1 < 2.0 and y2 - ys.max() < 2.0
    expect = cam.focal_px * h_m / truth.distance_m[0]
    assert truth.height_px[0] == pytest.approx(expect, rel=0.10)
    assert y2 - y1 == pytest.approx(expect, rel=0.10)
    assert truth.position_m[0, 2] == 0.0
    # exactly: the pinhole projection of the feet and the top of the head (at height h)
    pose = frame.pose
    rot = rotation_world_to_camera(pose.yaw_rad, pose.pitch_rad)
    origin = np.array([pose.x_m, pose.y_m, pose.z_m])
    feet = truth.position_m[0]
    ends = (np.stack([feet, feet + np.array([0.0, 0.0, h_m])]) - origin) @ rot.T
    v = cam.focal_px * ends[:, 1] / ends[:, 2]
    assert truth.height_px[0] == pytest.approx(v[0] - v[1], rel=0.01)


def test_truth_sorted_by_distance_and_clipped():
    peds = [
        {"s": CAM_S_M + 30.0, "l": -5.5},
        {"s": CAM_S_M + 8.0, "l": -LANE_W},
        {"s": CAM_S_M + 15.0, "l": 2.0},
        {"s": CAM_S_M + 3.0, "l": 1.5},
    ]
    frame = render(build_world(peds=peds))
    truth = frame.pedestrians
    np.testing.assert_array_equal(truth.index, [3, 1, 2, 0])
    assert np.all(np.diff(truth.distance_m) > 0)
    b = truth.box_xyxy_px
    assert np.all(b[:, [0, 2]] >= 0) and np.all(b[:, [0, 2]] <= 319)
    assert np.all(b[:, [1, 3]] >= 0) and np.all(b[:, [1, 3]] <= 191)
    # the 3 m one is cut by the image's left edge and bottom: clipped box, partly visible
    assert b[0, 0] == 0.0 and truth.visible_fraction[0] < 1.0
    assert truth.height_px[0] > b[0, 3] - b[0, 1]


def test_dense_traffic_draws_every_near_vehicle() -> None:
    """With hundreds of surfaces in view the nearest vehicles are still drawn (no id budget)."""
    scene = parse_scene(
        {
            "seed": 5,
            "road": {"lanes": 4},
            "traffic": {"density_per_km_per_lane": 90.0, "min_gap_m": 9.0},
            "weather": {"fog_mor_m": None},
            "camera": {"noise_std_dn": 0.0, "exposure_s": 0.0},
        }
    )
    world = World.from_scene(scene)
    frame = Renderer(world, np.random.default_rng(0)).render_vehicle(0, 0.0)
    assert len(frame.vehicles_in_view) > 60
    veh = world.vehicles
    same_lane = np.flatnonzero((veh.lane == veh.lane[0]) & (veh.s0_m > veh.s0_m[0]))
    ahead = same_lane[np.argmin(veh.s0_m[same_lane])]
    gap_m = veh.s0_m[ahead] - veh.length_m[ahead] / 2 - (veh.s0_m[0] + veh.length_m[0] / 2)
    # the rear face of the vehicle ahead covers the image centre column just below the horizon
    col = frame.surface_ids[:, scene.camera.width_px // 2]
    rows = np.flatnonzero(col >= 8)
    assert rows.size > 0
    nearest = frame.depth_m[rows, scene.camera.width_px // 2].min()
    assert abs(nearest - gap_m) < 0.1 * gap_m + 0.5


def test_render_benchmark_reports_rounds_and_the_floor():
    from mavsim.app.bench.render import RENDER_FLOOR_FRAMES_PER_S, run_render_benchmark

    r = run_render_benchmark(steps=2, rounds=3)
    assert r["rounds"] == 3 and len(r["frames_per_s_rounds"]) == 3
    assert r["frames"] == 2 * 11  # ego + 10 volunteers, each round
    assert min(r["frames_per_s_rounds"]) <= r["frames_per_s"] <= r["frames_per_s_best"]
    assert r["frames_per_s_best"] == max(r["frames_per_s_rounds"])
    assert r["floor_frames_per_s"] == RENDER_FLOOR_FRAMES_PER_S
    assert r["meets_floor"] == (r["frames_per_s"] >= RENDER_FLOOR_FRAMES_PER_S)
    with pytest.raises(ValueError, match="rounds must be >= 1"):
        run_render_benchmark(steps=2, rounds=0)
