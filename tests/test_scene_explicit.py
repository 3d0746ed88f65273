"""Hand-placed vehicles and pedestrians (``traffic.explicit``, ``pedestrians.explicit``) and
injected radio faults (``radio.faults``): validated scene fields, the default scene unchanged."""

from __future__ import annotations

import re

import numpy as np
import pytest

from mavsim.scene import SceneError, load_scene, parse_scene
from mavsim.world import World
from transport.bus.inprocess import InProcessBus
from transport.cv2x.link import FixedPdrLinkModel
from transport.faults import DEAD_RADIO, ForcedDrop, LinkFaults
from transport.lossy import LossyLink


def _scene(**sections):
    data = load_scene("foggy_highway").model_dump(mode="json")
    for key, value in sections.items():
        section, _, field = key.partition("__")
        if field:
            data[section][field] = value
        else:
            data[section] = value
    return parse_scene(data, "test")


def test_default_scene_has_no_placements_or_faults() -> None:
    scene = load_scene("foggy_highway")
    assert scene.traffic.explicit is None and scene.pedestrians.explicit is None
    assert not scene.radio.faults.any


def test_explicit_vehicles_and_pedestrians_are_placed_exactly() -> None:
    scene = _scene(
        traffic__explicit=[
            {"ahead_m": 40.0, "lane": 2, "speed_mps": 22.0},
            {"ahead_m": 20.0, "lane": 1, "type": "truck", "volunteer": False},
            {"ahead_m": 60.0, "lane": 1},
        ],
        pedestrians__explicit=[{"ahead_m": 70.0, "side": "right", "offset_m": 1.0}],
        cp__volunteers=2,
        cp__select=2,
    )
    world = World.from_scene(scene)
    v = world.vehicles
    start = scene.ego.start_m
    # the placed vehicles first; after them only the default scene's incident (stopped) vehicles
    np.testing.assert_allclose(v.s0_m[:4], [start, start + 40, start + 20, start + 60])
    np.testing.assert_array_equal(v.lane[:4], [1, 2, 1, 1])
    assert np.all(v.speed_mps[4:] == 0.0)
    assert v.speed_mps[1] == 22.0 and v.length_m[2] == scene.traffic.types["truck"].length_m
    # the truck does not volunteer: vehicle_1 is the car at 40 m, vehicle_2 the one at 60 m
    assert list(world.volunteers) == [1, 3]
    half = world.road.half_width_m
    # the placed pedestrian first, then only the incident's people (beside its stopped vehicles)
    np.testing.assert_allclose(world.pedestrians.s0_m[:1], [start + 70.0])
    np.testing.assert_allclose(world.pedestrians.l0_m[:1], [-(half + 1.0)])
    assert np.all(world.pedestrians.s0_m[1:] >= v.s0_m[4:].min() - 20.0)


@pytest.mark.parametrize(
    ("placed", "message"),
    [
        ([{"ahead_m": 40.0, "lane": 3}], "traffic.explicit.0.lane (3) is off the road"),
        ([{"ahead_m": 5000.0}], "traffic.explicit.0.ahead_m (5000.0) is off the road"),
        ([{"ahead_m": 3.0, "lane": 1}], "overlaps ego"),
        ([{"ahead_m": 40.0}, {"ahead_m": 44.0}], "traffic.explicit.1 (lane 0, ahead_m 44.0)"),
        ([{"ahead_m": -30.0}], "fewer than cp.volunteers"),
    ],
)
def test_bad_placements_are_one_line_errors(placed, message) -> None:
    with pytest.raises(SceneError, match=re.escape(message)):
        _scene(traffic__explicit=placed, cp__volunteers=1, cp__select=1)


def test_a_placed_vehicle_must_not_overlap_an_incident() -> None:
    expected = "incidents.0 (stopped vehicle 1) (lane 2, ahead_m 107.0) overlaps traffic.explicit.1"
    with pytest.raises(SceneError, match=re.escape(expected)):
        _scene(
            traffic__explicit=[{"ahead_m": 40.0}, {"ahead_m": 108.0, "lane": 2}],
            incidents=[{"at_m": 100.0, "lane": 2, "vehicles": 2}],
            cp__volunteers=1,
            cp__select=1,
        )


def test_fault_agents_must_exist() -> None:
    with pytest.raises(SceneError, match=r"vehicle_11.*is not an agent"):
        _scene(radio__faults={"dead": ["vehicle_11"]})
    with pytest.raises(SceneError, match=r"radio\.faults\.dead\.0"):
        _scene(radio__faults={"dead": ["truck"]})


def _link(faults: LinkFaults | None) -> LossyLink:
    return LossyLink(InProcessBus(), "r", "ego", FixedPdrLinkModel(1.0), seed=9, faults=faults)


def test_dead_radio_and_forced_drops_decide_before_the_link_model() -> None:
    seq = np.arange(4000)
    assert {_link(None).decide(0, "vehicle_1", int(s), 0, 50.0, 23.0)[0] for s in seq} == {None}
    dead = _link(LinkFaults(frozenset({"vehicle_1"})))
    assert dead.decide(0, "vehicle_1", 0, 0, 50.0, 23.0)[0] == DEAD_RADIO
    assert dead.decide(0, "vehicle_2", 0, 0, 50.0, 23.0)[0] is None
    half = _link(LinkFaults(drops=(ForcedDrop("sensing", sender="vehicle_2", probability=0.5),)))
    one = [half.decide(0, "vehicle_2", int(s), 0, 50.0, 23.0)[0] for s in seq]
    share = np.mean([c == "sensing" for c in one])
    assert 0.45 < share < 0.55 and set(one) == {None, "sensing"}
    many, _ = half.decide_many(0, "vehicle_2", seq, 0, 50.0, 23.0)
    np.testing.assert_array_equal(many, ["delivered" if c is None else c for c in one])
    assert {half.decide(0, "vehicle_3", int(s), 0, 50.0, 23.0)[0] for s in seq[:50]} == {None}
