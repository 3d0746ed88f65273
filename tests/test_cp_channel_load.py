"""The CP agents' own transmissions count in the channel busy ratio and the collision term."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mavsim.env.radio import cp_channel_share
from transport.cv2x.collision import collision_table
from transport.cv2x.link import LinkModel
from transport.cv2x.params import Cv2xParams

D_M = np.array([50.0, 150.0, 300.0])


def _grant_log(blocks: int, packets: int, helpers: int = 1) -> dict:
    return {f"vehicle_{i}": [("Detections", 20.0, blocks, packets)] for i in range(helpers)}


def test_share_is_blocks_times_packets_over_the_channel():
    assert cp_channel_share({}, 50, 100) == 0.0  # no helper sent anything
    assert cp_channel_share(_grant_log(10, 3), 50, 100) == pytest.approx(30 / 5000)
    assert cp_channel_share(_grant_log(49, 15), 50, 100) == pytest.approx(735 / 5000)
    more = [cp_channel_share(_grant_log(w, 4, 2), 50, 100) for w in (1, 5, 20)]
    assert more == sorted(more) and more[0] < more[-1]
    with pytest.raises(ValueError):
        cp_channel_share({}, 0, 100)


@pytest.mark.parametrize("model", ["gonzalez_martin", "paper"])
def test_more_blocks_granted_more_collisions_and_zero_is_background(model):
    params = Cv2xParams(density_per_m=0.06, collision_model=model, collision_at_link_power=True)
    background = LinkModel(params).evaluate(D_M, 10.0, n_transmitters=4)
    link = LinkModel(params)
    cols, cbrs = [], []
    for w in (0, 5, 20, 45):
        link.set_reserved_share(cp_channel_share(_grant_log(w, 10), 50, 100))
        e = link.evaluate(D_M, 10.0, n_transmitters=4)
        cols.append(e.delta_col)
        if model == "gonzalez_martin":
            p_u = Cv2xParams(
                density_per_m=0.06, link_power_dbm=10.0, reserved_share=link.reserved_share
            )
            cbrs.append(collision_table(p_u).cbr)
    np.testing.assert_array_equal(cols[0], background.delta_col)  # no CP load: background only
    for a, b in itertools.pairwise(cols):
        assert np.all(b > a)  # every link, every distance
    if cbrs:
        assert cbrs == sorted(cbrs) and cbrs[-1] > cbrs[0] + 0.08  # share 0.09 at 45 blocks x 10


def test_share_is_rounded_clipped_and_deterministic():
    link = LinkModel(Cv2xParams(density_per_m=0.06))
    assert link.set_reserved_share(0.0123) == pytest.approx(0.01)
    assert link.set_reserved_share(3.0) == 0.9
    with pytest.raises(ValueError):
        link.set_reserved_share(float("nan"))
    a = LinkModel(Cv2xParams(density_per_m=0.06))
    b = LinkModel(Cv2xParams(density_per_m=0.06))
    a.set_reserved_share(0.2)
    b.set_reserved_share(0.2)
    np.testing.assert_array_equal(a.evaluate(D_M).pdr, b.evaluate(D_M).pdr)
