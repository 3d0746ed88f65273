"""Draw vehicles, pedestrians and roadside distractors from a scene, one RNG per concern."""

from __future__ import annotations

import numpy as np

from mavsim.errors import UserError
from mavsim.scene.schema import INCIDENT_SPACING_M, Scene
from mavsim.world.entities import PLACEMENTS, VEHICLE_KINDS, Pedestrians, Roadside, Vehicles
from mavsim.world.road import Road
from mavsim.world.traffic import sample_ppp_positions, sample_speeds_mps

CAR_COLORS = np.array(
    [
        [235, 235, 235],
        [190, 192, 196],
        [40, 40, 44],
        [150, 25, 30],
        [30, 60, 140],
        [110, 112, 118],
        [30, 80, 50],
        [200, 170, 60],
        [90, 60, 40],
    ],
    dtype=np.uint8,
)
TRUCK_COLORS = np.array(
    [[225, 225, 220], [200, 40, 30], [40, 90, 160], [230, 200, 60], [70, 70, 75]], dtype=np.uint8
)
SKIN_COLORS = np.array(
    [[255, 220, 190], [230, 185, 150], [200, 150, 110], [150, 100, 70], [100, 65, 45]],
    dtype=np.uint8,
)
SHIRT_COLORS = np.array(
    [
        [200, 30, 30],
        [30, 60, 160],
        [240, 240, 240],
        [30, 30, 30],
        [250, 200, 40],
        [60, 140, 60],
        [120, 60, 140],
        [230, 110, 30],
        [150, 150, 150],
        [90, 50, 30],
        [60, 200, 200],
    ],
    dtype=np.uint8,
)
TROUSER_COLORS = np.array(
    [[30, 40, 80], [25, 25, 25], [90, 90, 95], [120, 100, 70], [60, 60, 120], [160, 150, 130]],
    dtype=np.uint8,
)
MAX_EXTEND_STEPS = 200
INCIDENT_CLEARANCE_M = 40.0  # no moving traffic this close to a stopped incident vehicle at t = 0
EGO_CLEARANCE_M = 8.0  # free road between the ego's half length and the next vehicle's centre


def populate_vehicles(
    scene: Scene, road: Road, rng: np.random.Generator
) -> tuple[Vehicles, np.ndarray]:
    """Ego (index 0) plus PPP traffic per lane, plus stopped incident vehicles.

    Returns:
        The vehicles and the indices of the N volunteers (nearest moving vehicles ahead of the
        ego at t = 0, nearest first).
    """
    tr, ego, cp = scene.traffic, scene.ego, scene.cp
    if tr.explicit is not None:
        return _explicit_vehicles(scene, road, rng)
    kinds = [k for k in VEHICLE_KINDS if k in tr.types]
    shares = np.array([tr.types[k].share for k in kinds], dtype=float)
    shares = shares / shares.sum()
    rho = tr.density_per_km_per_lane / 1000.0
    a, b = tr.interval_m
    lanes = scene.road.lanes
    per_lane = [
        ego.start_m + sample_ppp_positions(rng, rho, a, b, tr.min_gap_m) for _ in range(lanes)
    ]
    # the ego and the stopped incident vehicles are vehicles of their lane too: keep moving
    # traffic at least the hard-core gap (and a clearance) away from every one of them
    ego_clear = max(tr.min_gap_m, 0.5 * tr.types[ego.type].length_m + EGO_CLEARANCE_M)
    inc_clear = max(tr.min_gap_m, INCIDENT_CLEARANCE_M)
    blocked = []  # (lane, first, last stopped vehicle's arc length)
    for inc in scene.incidents:
        first = ego.start_m + inc.at_m
        blocked.append((inc.lane, first, first + INCIDENT_SPACING_M * (inc.vehicles - 1)))

    def keep(lane: int, s: np.ndarray) -> np.ndarray:
        ok = np.ones(s.shape, bool)
        if lane == ego.lane:
            ok &= np.abs(s - ego.start_m) > ego_clear
        for inc_lane, first, last in blocked:
            if lane == inc_lane:
                ok &= (s < first - inc_clear) | (s > last + inc_clear)
        return ok

    per_lane = [s[keep(k, s)] for k, s in enumerate(per_lane)]
    # extend the interval forward until N volunteers exist ahead of the ego
    steps = 0
    while sum(int(np.sum(s > ego.start_m)) for s in per_lane) < cp.volunteers:
        steps += 1
        if steps > MAX_EXTEND_STEPS:
            raise UserError(
                "could not place cp.volunteers vehicles ahead of the ego; raise "
                "traffic.density_per_km_per_lane or lower cp.volunteers"
            )
        for k in range(lanes):
            last = per_lane[k].max() if per_lane[k].size else ego.start_m + b
            start = max(last, ego.start_m + b)
            more = start + sample_ppp_positions(rng, rho, 0.0, 500.0, tr.min_gap_m)
            per_lane[k] = np.concatenate([per_lane[k], more[keep(k, more)]])
    s0 = np.concatenate([[ego.start_m], *per_lane])
    lane = np.concatenate([[ego.lane], *[np.full(s.size, k) for k, s in enumerate(per_lane)]])
    n_traffic = s0.size - 1
    kind_idx = rng.choice(len(kinds), size=n_traffic, p=shares)
    kind_names = [kinds[i] for i in kind_idx]
    speed = sample_speeds_mps(rng, tr.speed, n_traffic)
    is_truck = (kind_idx == kinds.index("truck")) if "truck" in kinds else np.zeros(n_traffic, bool)
    colors = np.where(
        is_truck[:, None],
        TRUCK_COLORS[rng.integers(0, len(TRUCK_COLORS), n_traffic)],
        CAR_COLORS[rng.integers(0, len(CAR_COLORS), n_traffic)],
    )
    names = [ego.type, *kind_names]
    speeds = [ego.speed_mps, *speed]
    color_list = [np.array([200, 200, 210], np.uint8), *colors]
    stopped = [False] * len(names)
    # incident vehicles: stopped in their lane, a few metres apart, drawn from the same stream
    for inc in scene.incidents:
        for j in range(inc.vehicles):
            s0 = np.append(s0, ego.start_m + inc.at_m + INCIDENT_SPACING_M * j)
            lane = np.append(lane, inc.lane)
            names.append("car" if "car" in kinds else kinds[0])
            speeds.append(0.0)
            color_list.append(CAR_COLORS[rng.integers(0, len(CAR_COLORS))])
            stopped.append(True)
    kind_arr = np.array([VEHICLE_KINDS.index(n) for n in names])
    dims = np.array(
        [[tr.types[n].length_m, tr.types[n].width_m, tr.types[n].height_m] for n in names]
    )
    l_m = road.lane_center_m(lane)
    # slight lateral jitter inside the lane (not for the ego), for realism
    jitter = rng.uniform(-0.25, 0.25, s0.size)
    jitter[0] = 0.0
    vehicles = Vehicles(
        s0_m=s0.astype(float),
        lane=lane.astype(int),
        l_m=l_m + jitter,
        speed_mps=np.array(speeds, float),
        kind=kind_arr,
        length_m=dims[:, 0],
        width_m=dims[:, 1],
        height_m=dims[:, 2],
        color_rgb=np.array(color_list, np.uint8),
        stopped=np.array(stopped, bool),
    )
    ahead = np.flatnonzero((vehicles.s0_m > ego.start_m) & ~vehicles.stopped)
    ahead = ahead[np.argsort(vehicles.s0_m[ahead] - ego.start_m, kind="stable")]
    return vehicles, ahead[: cp.volunteers]


def _explicit_vehicles(
    scene: Scene, road: Road, rng: np.random.Generator
) -> tuple[Vehicles, np.ndarray]:
    """The ego plus the hand-placed vehicles of ``traffic.explicit`` (no jitter), then the
    incidents' stopped vehicles; the volunteers are the volunteer vehicles ahead, nearest
    first."""
    tr, ego, cp = scene.traffic, scene.ego, scene.cp
    placed = tr.explicit or []
    names = [ego.type, *(v.type for v in placed)]
    s0 = [ego.start_m, *(ego.start_m + v.ahead_m for v in placed)]
    lanes = [ego.lane, *(v.lane for v in placed)]
    speeds = [ego.speed_mps, *(v.speed_mps for v in placed)]
    colors = [np.array([200, 200, 210], np.uint8)]
    for v in placed:
        palette = TRUCK_COLORS if v.type == "truck" else CAR_COLORS
        colors.append(palette[rng.integers(0, len(palette))])
    stopped = [False] * len(names)
    volunteer = [False, *(v.volunteer for v in placed)]
    for inc in scene.incidents:
        for j in range(inc.vehicles):
            names.append("car" if "car" in tr.types else next(iter(tr.types)))
            s0.append(ego.start_m + inc.at_m + INCIDENT_SPACING_M * j)
            lanes.append(inc.lane)
            speeds.append(0.0)
            colors.append(CAR_COLORS[rng.integers(0, len(CAR_COLORS))])
            stopped.append(True)
            volunteer.append(False)
    dims = np.array(
        [[tr.types[n].length_m, tr.types[n].width_m, tr.types[n].height_m] for n in names]
    )
    lane = np.array(lanes, int)
    vehicles = Vehicles(
        s0_m=np.array(s0, float),
        lane=lane,
        l_m=np.asarray(road.lane_center_m(lane), float),
        speed_mps=np.array(speeds, float),
        kind=np.array([VEHICLE_KINDS.index(n) for n in names]),
        length_m=dims[:, 0],
        width_m=dims[:, 1],
        height_m=dims[:, 2],
        color_rgb=np.array(colors, np.uint8),
        stopped=np.array(stopped, bool),
    )
    ahead = np.flatnonzero((vehicles.s0_m > ego.start_m) & np.array(volunteer))
    ahead = ahead[np.argsort(vehicles.s0_m[ahead] - ego.start_m, kind="stable")]
    return vehicles, ahead[: cp.volunteers]


def populate_pedestrians(scene: Scene, road: Road, rng: np.random.Generator) -> Pedestrians:
    """Pedestrians by count or Poisson density, placed roadside, on the shoulder or crossing
    (or the hand-placed ones of ``pedestrians.explicit``)."""
    ps = scene.pedestrians
    if ps.explicit is not None:
        peds = _explicit_pedestrians(scene, road, rng)
        extra = [_incident_people(scene, road, inc, rng) for inc in scene.incidents]
        return _concat_peds([peds, *extra]) if extra else peds
    lo, hi = ps.interval_m
    if ps.count is not None:
        n = ps.count
    else:
        n = int(rng.poisson(ps.density_per_km * (hi - lo) / 1000.0))
    shares = np.array([ps.placement.roadside, ps.placement.shoulder, ps.placement.crossing], float)
    placement = rng.choice(3, size=n, p=shares / shares.sum())
    s0 = scene.ego.start_m + rng.uniform(lo, hi, n)
    side = np.where(rng.random(n) < 0.75, -1.0, 1.0)  # most stand on the right
    edge = road.half_width_m
    sh = scene.road.shoulder_width_m
    l_road = rng.uniform(-edge + 0.5, edge - 0.5, n)
    # on the paved shoulder, 0.3 m clear of its edges (less on a shoulder narrower than 0.6 m)
    margin = min(0.3, 0.5 * sh)
    l_shoulder = side * (edge + rng.uniform(margin, sh - margin, n))
    l_roadside = side * (edge + sh + rng.uniform(0.5, 4.0, n))
    l0 = np.choose(placement, [l_roadside, l_shoulder, l_road])
    walking = (rng.random(n) < ps.walking_share) | (placement == 2)
    speed = rng.uniform(ps.walking_speed_mps[0], ps.walking_speed_mps[1], n) * walking
    direction = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    vs = np.where(placement == 2, 0.0, speed * direction)
    vl = np.where(placement == 2, speed * direction, 0.0)
    height = rng.uniform(ps.height_m[0], ps.height_m[1], n)
    phase = rng.uniform(0, 2 * np.pi, n)
    skin = SKIN_COLORS[rng.integers(0, len(SKIN_COLORS), n)]
    shirt = SHIRT_COLORS[rng.integers(0, len(SHIRT_COLORS), n)]
    trousers = TROUSER_COLORS[rng.integers(0, len(TROUSER_COLORS), n)]
    peds = Pedestrians(s0, l0, vs, vl, height, walking, phase, placement, skin, shirt, trousers)
    extra = [_incident_people(scene, road, inc, rng) for inc in scene.incidents]
    return _concat_peds([peds, *extra]) if extra else peds


def _explicit_pedestrians(scene: Scene, road: Road, rng: np.random.Generator) -> Pedestrians:
    """The hand-placed pedestrians: placement shoulder / roadside / crossing from the offset."""
    placed = scene.pedestrians.explicit or []
    n = len(placed)
    edge, sh = road.half_width_m, scene.road.shoulder_width_m
    sign = np.array([-1.0 if p.side == "right" else 1.0 for p in placed])  # right: l < 0
    offset = np.array([p.offset_m for p in placed], float)
    placement = np.where(offset < 0, 2, np.where(offset <= sh, 1, 0))
    crossing = np.array([p.crossing_mps for p in placed], float)
    return Pedestrians(
        scene.ego.start_m + np.array([p.ahead_m for p in placed], float),
        sign * (edge + offset),
        np.zeros(n),
        crossing,
        np.array([p.height_m for p in placed], float),
        crossing != 0,
        rng.uniform(0, 2 * np.pi, n),
        placement,
        SKIN_COLORS[rng.integers(0, len(SKIN_COLORS), n)],
        SHIRT_COLORS[rng.integers(0, len(SHIRT_COLORS), n)],
        TROUSER_COLORS[rng.integers(0, len(TROUSER_COLORS), n)],
    )


def _incident_people(scene: Scene, road: Road, inc, rng: np.random.Generator) -> Pedestrians:
    n = inc.pedestrians
    at = scene.ego.start_m + inc.at_m
    s0 = at + rng.uniform(-6.0, 12.0, n)
    l0 = road.lane_center_m(inc.lane) + rng.choice([-1.0, 1.0], n) * rng.uniform(1.6, 3.0, n)
    height = rng.uniform(scene.pedestrians.height_m[0], scene.pedestrians.height_m[1], n)
    return Pedestrians(
        s0,
        l0,
        np.zeros(n),
        np.zeros(n),
        height,
        np.zeros(n, bool),
        rng.uniform(0, 2 * np.pi, n),
        np.full(n, PLACEMENTS.index("incident")),
        SKIN_COLORS[rng.integers(0, len(SKIN_COLORS), n)],
        SHIRT_COLORS[rng.integers(0, len(SHIRT_COLORS), n)],
        TROUSER_COLORS[rng.integers(0, len(TROUSER_COLORS), n)],
    )


def _concat_peds(parts: list[Pedestrians]) -> Pedestrians:
    fields = Pedestrians.__dataclass_fields__
    return Pedestrians(**{f: np.concatenate([getattr(p, f) for p in parts]) for f in fields})


def populate_roadside(scene: Scene, road: Road, rng: np.random.Generator) -> Roadside:
    """Poles, signs and trees along both sides, as a Poisson process per km."""
    ds = scene.distractors
    lo, hi = scene.ego.start_m - 50.0, min(scene.road.length_m, scene.ego.start_m + 1500.0)
    n = int(rng.poisson(ds.density_per_km * max(0.0, hi - lo) / 1000.0))
    s = rng.uniform(lo, hi, n)
    u = rng.random(n)
    kind = np.where(u < ds.tree_share, 2, np.where(u < ds.tree_share + ds.sign_share, 1, 0))
    side = np.where(rng.random(n) < 0.6, -1.0, 1.0)
    base = road.half_width_m + scene.road.shoulder_width_m
    l_m = side * (base + np.where(kind == 2, rng.uniform(3.0, 12.0, n), rng.uniform(0.8, 2.5, n)))
    height = np.choose(
        kind, [rng.uniform(6.0, 9.0, n), rng.uniform(2.2, 3.2, n), rng.uniform(4.0, 9.0, n)]
    )
    width = np.choose(
        kind, [rng.uniform(0.15, 0.3, n), rng.uniform(0.8, 1.6, n), rng.uniform(2.0, 4.5, n)]
    )
    sign_colors = np.array([[20, 90, 170], [20, 120, 60], [200, 30, 30], [235, 235, 235]], np.uint8)
    tree_colors = np.array([[40, 90, 40], [60, 110, 50], [30, 70, 35]], np.uint8)
    pole_colors = np.array([[140, 140, 140], [100, 100, 100]], np.uint8)
    color = np.where(
        (kind == 2)[:, None],
        tree_colors[rng.integers(0, 3, n)],
        np.where(
            (kind == 1)[:, None],
            sign_colors[rng.integers(0, 4, n)],
            pole_colors[rng.integers(0, 2, n)],
        ),
    )
    return Roadside(s, l_m, kind, height, width, color.astype(np.uint8))
