"""The detector's motion-blur estimate, on real mavsim renders."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from agents.perception.blur import blur_centre_shift_px, estimate_blur_px
from agents.perception.data import _base_scene, scene_overrides
from mavsim.scene import parse_scene
from mavsim.sensors import Renderer
from mavsim.world import World


def _frame(exposure_s: float, noise_dn: float = 0.0, seed: int = 3):
    """The ego's frame of a detector evaluation scene (clear), with this exposure and noise."""
    overrides = scene_overrides(np.random.default_rng([seed, 7]), None)
    overrides.update(
        {"seed": seed, "camera.exposure_s": exposure_s, "camera.noise_std_dn": noise_dn}
    )
    world = World.from_scene(parse_scene(_base_scene(), "foggy_highway", overrides))
    return Renderer(world, np.random.default_rng(seed)).render_vehicle(0, 0.0)


@pytest.fixture(scope="module")
def sharp() -> np.ndarray:
    return _frame(0.0).image


@pytest.mark.parametrize("k", [1, 2, 3, 5, 8, 11, 14])
def test_box_blur_length_is_recovered(sharp: np.ndarray, k: int) -> None:
    """A sharp render blurred by OpenCV's box filter of k px, then 3 DN of noise (the
    renderer's order): the estimate is k."""
    image = cv2.blur(sharp, (k, 1), borderType=cv2.BORDER_REPLICATE) if k > 1 else sharp
    rng = np.random.default_rng(k)
    noisy = np.clip(image + rng.normal(0.0, 3.0, image.shape), 0, 255).astype(np.uint8)
    assert estimate_blur_px(noisy[None])[0] == k


def test_the_renderers_own_blur_is_recovered() -> None:
    """The default camera at 12 ms (noise on): the estimate is the rendered blur, rounded."""
    frame = _frame(0.012, noise_dn=2.0)
    assert round(frame.blur_px) > 5
    assert estimate_blur_px(frame.image[None])[0] == round(frame.blur_px)


def test_estimate_is_per_frame(sharp: np.ndarray) -> None:
    """A frame's estimate does not depend on the others in its batch."""
    blurred = cv2.blur(sharp, (9, 1), borderType=cv2.BORDER_REPLICATE)
    batch = np.stack([sharp, blurred, sharp])
    assert estimate_blur_px(batch).tolist() == [1, 9, 1]
    assert estimate_blur_px(batch[1:2])[0] == 9


def test_flat_tiny_and_bad_input() -> None:
    assert estimate_blur_px(np.zeros((2, 40, 60, 3), np.uint8)).tolist() == [1, 1]
    assert estimate_blur_px(np.zeros((1, 8, 8, 3), np.uint8)).tolist() == [1]
    with pytest.raises(ValueError, match=r"\(B, H, W, 3\)"):
        estimate_blur_px(np.zeros((40, 60, 3), np.uint8))


def test_even_blurs_shift_the_smear_right(sharp: np.ndarray) -> None:
    """OpenCV's even box filters centre a point's smear half a pixel to its right."""
    for k in (2, 3, 4, 7, 10):
        row = np.zeros((1, 41), np.float32)
        row[0, 20] = 1.0
        out = cv2.blur(row, (k, 1), borderType=cv2.BORDER_REPLICATE)[0]
        centre = float((out * np.arange(41)).sum() / out.sum())
        assert centre - 20.0 == pytest.approx(float(blur_centre_shift_px(np.array(k))), abs=1e-5)
    assert blur_centre_shift_px(np.array([0, 1])).tolist() == [0.0, 0.0]
