"""Payload floors: blocks and power from the payload at the delivery target; fewer helpers."""

from __future__ import annotations

import math

import numpy as np

from agents.allocation.payload import packets_per_message, payload_floors
from transport.bus.inprocess import InProcessBus
from transport.cv2x import Cv2xParams, LinkModel
from transport.cv2x.transport_block import transport_block_bytes
from transport.lossy import LossyLink
from transport.messages import CameraState, Detections, WorldObject

MODEL = LinkModel(Cv2xParams(density_per_m=0.06, collision_at_link_power=True))


def pdr_at(d: float, p: np.ndarray) -> np.ndarray:
    return MODEL.evaluate(np.full(p.shape, d), p).pdr


def test_floors_reach_the_target_and_are_minimal():
    sizes = [lambda _w: [900]] * 2
    f = payload_floors(np.array([60.0, 180.0]), sizes, pdr_at, 0.9, 50, 600.0, 0.0, 23.0, 100)
    assert f.kept.all()
    for i, d in enumerate((60.0, 180.0)):
        n = packets_per_message([900], int(f.w_floor[i]))[0]
        assert pdr_at(d, np.array([f.p_floor_dbm[i]]))[0] ** n >= 0.9
        grid = np.arange(0.0, 23.0 + 1e-9, 0.1)
        k = int(np.argmin(np.abs(grid - f.p_floor_dbm[i])))
        if k > 0:  # the grid power below misses the target
            assert pdr_at(d, grid[k - 1 : k])[0] ** n < 0.9


def test_fewer_helpers_when_the_floors_do_not_fit():
    far = payload_floors(np.array([2000.0]), [lambda _w: [900]], pdr_at, 0.9, 50, 600, 0, 23, 100)
    assert not far.kept[0] and "alone" in far.dropped_because[0]
    # a frame needing nearly every block: two such helpers cannot both be served
    big = [lambda w: [4096] * 20] * 2
    f = payload_floors(np.array([50.0, 80.0]), big, pdr_at, 0.5, 50, 600.0, 0.0, 23.0, 100)
    assert f.kept.sum() == 1 and f.w_floor[f.kept].sum() <= 50
    assert "exceed" in next(w for w in f.dropped_because if w)


def test_detections_are_cut_into_blocks_of_the_grant():
    bus = InProcessBus()
    link = LossyLink(bus, "r", "vehicle_1", MODEL, seed=1)
    objs = tuple(WorldObject("person", 1.0 * i, 2.0, 1.7, 0.5, 0.9) for i in range(40))
    msg = Detections("vehicle_1", 0, 0, 0.0, 0, CameraState(0, 0, 0, 0, 0), objs, ())
    n = link.send(
        "detections", msg, step=0, position_m=(0.0, 0.0), tx_power_dbm=23, resource_blocks=4
    )
    assert n == math.ceil(link.last_message_bytes / transport_block_bytes(4)) and n > 1
    bus.close()
