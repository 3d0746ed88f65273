"""Scene names resolve in ``./scenes`` first, then in the shipped scenes (the checkout's
``scenes/`` or, in a wheel, the package data ``mavsim/shipped/scenes``); README example paths
(``examples/...``) fall back to the shipped examples. ``.ci/run`` builds and installs the real
wheel; these tests check the lookup rules without building one."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

import mavsim.resources
from mavsim.app.json_input import input_path
from mavsim.scene.files import known_scene_names, resolve_scene_path, shipped_scenes

REPO = Path(__file__).resolve().parents[1]


def test_checkout_scenes_are_the_shipped_ones(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # no ./scenes here
    assert [p.name for p in shipped_scenes()] == sorted(
        p.name for p in (REPO / "scenes").glob("*.yaml")
    )
    assert resolve_scene_path("foggy_highway") == REPO / "scenes" / "foggy_highway.yaml"


def test_local_scenes_come_first(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "scenes").mkdir()
    mine = tmp_path / "scenes" / "foggy_highway.yaml"
    shutil.copy(REPO / "scenes" / "foggy_highway.yaml", mine)
    (tmp_path / "scenes" / "my_own.yaml").write_text("seed: 1\n")
    monkeypatch.chdir(tmp_path)
    assert resolve_scene_path("foggy_highway") == Path.cwd() / "scenes" / "foggy_highway.yaml"
    assert "my_own" in known_scene_names() and "winding_road" in known_scene_names()


def test_package_data_is_used_when_installed(tmp_path: Path, monkeypatch) -> None:
    data = tmp_path / "site" / "mavsim" / "shipped"
    (data / "scenes").mkdir(parents=True)
    (data / "examples").mkdir()
    shutil.copy(REPO / "scenes" / "winding_road.yaml", data / "scenes")
    shutil.copy(REPO / "examples" / "alloc.json", data / "examples")
    monkeypatch.setattr(mavsim.resources, "PACKAGE_DATA_DIR", data)
    monkeypatch.setattr(mavsim.resources, "SOURCE_DIR", tmp_path / "no-checkout")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert [p.name for p in shipped_scenes()] == ["winding_road.yaml"]
    assert resolve_scene_path("winding_road") == data / "scenes" / "winding_road.yaml"
    assert input_path(Path("examples/alloc.json")) == data / "examples" / "alloc.json"
    assert input_path(Path("examples/none.json")) == Path("examples/none.json")


def test_unknown_scene_lists_the_known_ones(tmp_path: Path, monkeypatch) -> None:
    from mavsim.scene import SceneError

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SceneError, match="winding_road"):
        resolve_scene_path("nope")
