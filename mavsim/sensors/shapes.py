"""Shapes in object coordinates: vehicle boxes, articulated pedestrians, roadside objects.

Billboard shapes live in a vertical plane facing the camera, in (a, h) metres: a to the right,
h up from the ground.
"""

from __future__ import annotations

import numpy as np

# box corners: bit 0 -> +x (front), bit 1 -> +y (left), bit 2 -> +z (top); origin bottom centre
BOX_CORNERS = np.array(
    [[(i & 1) - 0.5, ((i >> 1) & 1) - 0.5, (i >> 2) & 1] for i in range(8)], np.float64
)
# faces listed bottom, bottom, top, top (the window code relies on it), wound so that Newell's
# normal points outward (back-face culling relies on it); top face last
BOX_FACES = np.array(
    [
        [2, 0, 4, 6],  # rear  (x = -L/2)
        [1, 3, 7, 5],  # front (x = +L/2)
        [0, 1, 5, 4],  # right (y = -W/2)
        [3, 2, 6, 7],  # left  (y = +W/2)
        [4, 5, 7, 6],  # top   (z = H)
    ]
)
FACE_SHADE = np.array([0.80, 0.86, 0.66, 0.70, 1.0], np.float32)
CIRCLE_12 = np.stack(
    [
        np.cos(np.linspace(0, 2 * np.pi, 12, endpoint=False)),
        np.sin(np.linspace(0, 2 * np.pi, 12, endpoint=False)),
    ],
    axis=1,
)


def face_window(face: np.ndarray) -> np.ndarray:
    """Window quad on box faces (..., 4, 3) ordered bottom, bottom, top, top: upper middle."""
    b0, b1, t1, t0 = face[..., 0, :], face[..., 1, :], face[..., 2, :], face[..., 3, :]
    lo0, lo1 = b0 + (t0 - b0) * 0.55, b1 + (t1 - b1) * 0.55
    hi0, hi1 = b0 + (t0 - b0) * 0.88, b1 + (t1 - b1) * 0.88
    return np.stack(
        [
            lo0 + (lo1 - lo0) * 0.12,
            lo0 + (lo1 - lo0) * 0.88,
            hi0 + (hi1 - hi0) * 0.88,
            hi0 + (hi1 - hi0) * 0.12,
        ],
        axis=-2,
    )


def _limb(
    pivot_a: np.ndarray,
    pivot_h: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    angle: np.ndarray,
) -> np.ndarray:
    """Quad hanging from a pivot, rotated by ``angle`` (rad) in the billboard plane: (n, 4, 2)."""
    ca, sa = np.cos(angle)[:, None], np.sin(angle)[:, None]
    la = np.array([-0.5, 0.5, 0.5, -0.5])[None] * width
    lh = np.array([0.0, 0.0, -1.0, -1.0])[None] * length
    return np.stack([pivot_a + la * ca - lh * sa, pivot_h + la * sa + lh * ca], -1)


def pedestrian_parts(height_m: np.ndarray, swing_rad: np.ndarray) -> dict[str, np.ndarray]:
    """Articulated figures: legs (n, 2, 4, 2), torso (n, 1, 4, 2), arms (n, 2, 4, 2),
    head (n, 1, 12, 2), proportioned by height; ``swing_rad`` scissors legs and arms (gait)."""
    H = height_m[:, None]
    head_r = 0.066 * H
    head = np.stack(
        [0.85 * head_r * CIRCLE_12[None, :, 0], H - head_r + head_r * CIRCLE_12[None, :, 1]],
        axis=-1,
    )[:, None]
    hip_h, sh_h = 0.52 * H, 0.82 * H
    torso = np.stack(
        [
            np.concatenate([-0.09 * H, 0.09 * H, 0.115 * H, -0.115 * H], 1),
            np.concatenate([hip_h, hip_h, sh_h, sh_h], 1),
        ],
        axis=-1,
    )[:, None]
    legs = np.stack(
        [
            _limb(-0.045 * H, hip_h, 0.52 * H, 0.075 * H, swing_rad + 0.03),
            _limb(0.045 * H, hip_h, 0.52 * H, 0.075 * H, -swing_rad - 0.03),
        ],
        axis=1,
    )
    arms = np.stack(
        [
            _limb(-0.125 * H, sh_h, 0.36 * H, 0.05 * H, -0.8 * swing_rad + 0.08),
            _limb(0.125 * H, sh_h, 0.36 * H, 0.05 * H, 0.8 * swing_rad - 0.08),
        ],
        axis=1,
    )
    return {"legs": legs, "torso": torso, "arms": arms, "head": head}


def rect(a0: np.ndarray, a1: np.ndarray, h0: np.ndarray, h1: np.ndarray) -> np.ndarray:
    """Axis-aligned quads (n, 4, 2) in billboard coordinates."""
    return np.stack([np.stack([a0, a1, a1, a0], -1), np.stack([h0, h0, h1, h1], -1)], -1)


def roadside_parts(kind: int, height_m: np.ndarray, width_m: np.ndarray) -> list[np.ndarray]:
    """Billboard polygons for one kind of roadside object: a list of (n, q, 2) parts.

    pole: one tall thin quad; sign: post and panel; tree: trunk and a 12-gon crown.
    """
    z = np.zeros_like(height_m)
    if kind == 0:
        return [rect(-width_m / 2, width_m / 2, z, height_m)]
    if kind == 1:
        return [
            rect(z - 0.05, z + 0.05, z, height_m),
            rect(-width_m / 2, width_m / 2, height_m - 0.75 * width_m, height_m),
        ]
    crown = np.stack(
        [
            0.5 * width_m[:, None] * CIRCLE_12[None, :, 0],
            0.68 * height_m[:, None] + 0.32 * height_m[:, None] * CIRCLE_12[None, :, 1],
        ],
        -1,
    )
    return [rect(z - 0.15, z + 0.15, z, 0.5 * height_m), crown]
