"""One seed, split per concern with ``SeedSequence.spawn`` so that concerns never move each other.

The order of ``CONCERNS`` is part of the reproducibility contract: append, never reorder.
"""

from __future__ import annotations

import numpy as np

CONCERNS: tuple[str, ...] = (
    "vehicles",
    "pedestrians",
    "distractors",
    "render",
    "channel",
    "policy",
    "detector",
    "reserved",
)


def seed_streams(seed: int) -> dict[str, np.random.SeedSequence]:
    """Child seed sequences, one per concern, from the master seed."""
    children = np.random.SeedSequence(seed).spawn(len(CONCERNS))
    return dict(zip(CONCERNS, children, strict=True))


def rng_for(seed: int, concern: str) -> np.random.Generator:
    """A fresh generator for one concern of one master seed."""
    streams = seed_streams(seed)
    if concern not in streams:
        raise KeyError(f"unknown concern {concern!r}; known: {', '.join(CONCERNS)}")
    return np.random.default_rng(streams[concern])
