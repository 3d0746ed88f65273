"""Summaries produced before the composition-root move (tests/data/golden_*.json, written by
``mavsim run`` at the commit before it) are reproduced byte for byte: restructuring the episode
loop changed no result. A change that is meant to change results regenerates these files in
the same commit and says so."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mavsim.app.runner import run_scene
from mavsim.scene import load_scene

DATA = Path(__file__).parent / "data"

CASES = {
    "golden_foggy_highway_25.json": ("foggy_highway", {"episode.steps": 25}),
    "golden_winding_frames_20.json": (
        "winding_road",
        {"episode.steps": 20, "episode.policy": "random", "seed": 3, "episode.share": "frames"},
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_summary_byte_for_byte(name: str) -> None:
    scene_name, overrides = CASES[name]
    scene = load_scene(scene_name, overrides=overrides)
    result = run_scene(scene, record_path=None)
    expected = (DATA / name).read_text(encoding="utf-8")
    got = json.dumps(result.summary, indent=2) + "\n"  # as `mavsim run` writes it
    if got != expected:
        a, b = json.loads(expected), json.loads(got)
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        pytest.fail(f"{name}: summary differs in {diff}")
