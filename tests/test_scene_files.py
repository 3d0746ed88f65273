"""Scene files through the real CLI: shipped scenes validate and round-trip, bad ones fail cleanly.

Every bad file must give exit code 2 and exactly one stderr line naming the file, the field path
and the bad value or what is allowed, never a traceback.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml

import mavsim.scene
from mavsim.app import cli
from mavsim.errors import UserError
from mavsim.scene import DEFAULT_SCENE, Scene, SceneError, load_scene, parse_scene
from mavsim.scene.fields import schema_rows
from mavsim.scene.schema import Incident

REPO = Path(__file__).resolve().parents[1]
SCENES_DIR = REPO / "scenes"
BAD_DIR = Path(__file__).resolve().parent / "bad_scenes"
SHIPPED = sorted(SCENES_DIR.glob("*.yaml"))
EXPECTED_SCENES = {"foggy_highway", "winding_road", "clear_highway", "dense_fog"}
PWNED_MARKER = "MAVSIM_PWNED_MARKER"  # what tests/bad_scenes/python_tag.yaml would create
TIMEOUT_S = 30

# file in tests/bad_scenes -> substrings its one error line must contain (besides the path)
BAD_CASES: dict[str, tuple[str, ...]] = {
    "wrong_type_lanes.yaml": ("road.lanes", "valid integer", "'three'"),
    "wrong_type_section.yaml": ("road:", "valid dictionary", "got 5"),
    "wrong_type_fog.yaml": ("weather.fog_mor_m", "valid number", "'thick'"),
    "wrong_type_name.yaml": ("name:", "valid string", "got 123"),
    "negative_density.yaml": ("traffic.density_per_km_per_lane", "greater than 0", "got -5"),
    "speed_min_above_max.yaml": ("traffic.speed", "min_mps (30.0)", "<= max_mps (20.0)"),
    "select_above_volunteers.yaml": ("cp.select", "M = 5", "<= volunteers (N = 3)"),
    "unknown_top_level_key.yaml": ("top-level key 'wether'", "did you mean 'weather'", "allowed:"),
    "unknown_nested_key.yaml": ("road:", "'lanse'", "did you mean 'lanes'", "allowed:"),
    "broken_syntax.yaml": ("not valid YAML", "line 3, column 7"),
    "python_tag.yaml": ("not valid YAML", "line 2", "python/object/apply:os.system"),
    "empty.yaml": ("empty", "mapping"),
    "only_comments.yaml": ("empty", "mapping"),
    "top_level_list.yaml": ("top level", "mapping", "got list"),
    "top_level_scalar.yaml": ("top level", "mapping", "got str"),
    "non_utf8.yaml": ("not UTF-8", "0xe9", "offset 5"),
    "nan_value.yaml": ("weather.fog_mor_m", "finite number", "got nan"),
    "inf_value.yaml": ("traffic.interval_m", "finite number", "got inf"),
    "ego_lane_out_of_range.yaml": ("ego.lane (2)", "< road.lanes (2)"),
    "fog_zero.yaml": ("weather.fog_mor_m", "greater than 0", "got 0"),
    "fog_negative.yaml": ("weather.fog_mor_m", "greater than 0", "got -10.0"),
    "pedestrians_count_and_density.yaml": ("pedestrians", "count", "density_per_km", "not both"),
    "camera_width_zero.yaml": ("camera.width_px", "greater than or equal to 16", "got 0"),
    "dt_above_interval.yaml": ("cp.dt_s (5.0)", "<= interval_s (2.0)"),
    "traffic_interval_reversed.yaml": ("traffic.interval_m", "a < b", "[500.0, 100.0]"),
    "duplicate_key.yaml": ("duplicate key 'lanes'", "line 3"),
    "unknown_road_kind.yaml": ("road.kind", "'twisty'", "'straight', 'curved' or 'winding'"),
    "unknown_vehicle_type.yaml": ("traffic.types", "'bus'", "'car', 'van' or 'truck'"),
    "incident_lane_out_of_range.yaml": ("incidents.0.lane (5)", "< road.lanes (2)"),
    "interval_three_values.yaml": ("traffic.interval_m", "at most 2 items", "got [-150.0"),
    "tab_indentation.yaml": ("not valid YAML", "line 2", "'\\t'"),
}


def _huge(path: Path) -> None:
    """Over 1 MiB of otherwise valid YAML."""
    path.write_text("name: huge\n" + ("# " + "x" * 98 + "\n") * 11_000)


def _deep(path: Path) -> None:
    """Nested deeper than Python's recursion limit allows PyYAML to compose."""
    path.write_text("description: " + "[" * 3000 + "]" * 3000 + "\n")


def _alias_bomb(path: Path) -> None:
    """'Billion laughs': 9**9 strings by aliases in a few hundred bytes, all in one field."""
    levels = ["&l0 [" + ",".join(['"lol"'] * 9) + "]"]
    levels += [f"&l{k} [" + ",".join([f"*l{k - 1}"] * 9) + "]" for k in range(1, 9)]
    path.write_text("description: [" + ", ".join(levels) + "]\n")


def _directory(path: Path) -> None:
    path.mkdir()


# generated in tmp_path, not committed: file name -> (builder, expected substrings)
GENERATED_CASES: dict[str, tuple[Callable[[Path], None] | None, tuple[str, ...]]] = {
    "huge.yaml": (_huge, ("bytes", "limited to 1048576 bytes")),
    "deep.yaml": (_deep, ("not valid YAML", "nested too deeply")),
    "alias_bomb.yaml": (_alias_bomb, ("description", "valid string")),
    "no_such_scene.yaml": (None, ("no such scene file",)),
    "a_directory.yaml": (_directory, ("no such scene file",)),
}


def run_cli(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m mavsim.app.cli ARGS`` as a user would, without colours."""
    env = {k: v for k, v in os.environ.items() if k not in ("FORCE_COLOR", "MAVSIM_DEBUG")}
    env["NO_COLOR"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return subprocess.run(
        [sys.executable, "-m", "mavsim.app.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd or REPO,
        env=env,
        timeout=TIMEOUT_S,
        check=False,
    )


def assert_one_line_error(
    result: subprocess.CompletedProcess[str], path: Path, expected: tuple[str, ...]
) -> None:
    """Exit 2, nothing on stdout, one stderr line with the path and every expected part."""
    assert "Traceback" not in result.stderr, result.stderr
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert str(path) in lines[0]
    for part in expected:
        assert part in lines[0], (part, lines[0])
    assert result.stdout == ""


# ---- bad scenes -----------------------------------------------------------------------------


def test_every_bad_scene_file_has_a_case() -> None:
    assert {p.name for p in BAD_DIR.iterdir()} == set(BAD_CASES)
    assert len(BAD_CASES) >= 18


@pytest.mark.parametrize("name", sorted(BAD_CASES))
def test_bad_scene_is_one_line_error(name: str, tmp_path: Path) -> None:
    path = BAD_DIR / name
    assert_one_line_error(run_cli("scene", "validate", path, cwd=tmp_path), path, BAD_CASES[name])


@pytest.mark.parametrize("name", sorted(GENERATED_CASES))
def test_generated_bad_scene_is_one_line_error(name: str, tmp_path: Path) -> None:
    build, expected = GENERATED_CASES[name]
    path = tmp_path / name
    if build is not None:
        build(path)
    assert_one_line_error(run_cli("scene", "validate", path, cwd=tmp_path), path, expected)


def test_huge_scene_is_over_the_limit(tmp_path: Path) -> None:
    _huge(tmp_path / "huge.yaml")
    assert (tmp_path / "huge.yaml").stat().st_size > 1 << 20


def test_python_tag_is_never_executed(tmp_path: Path) -> None:
    path = BAD_DIR / "python_tag.yaml"
    assert PWNED_MARKER in path.read_text()
    result = run_cli("scene", "validate", path, cwd=tmp_path)
    assert result.returncode == 2
    assert not (tmp_path / PWNED_MARKER).exists()
    with pytest.raises(SceneError):
        load_scene(path)
    assert not (Path.cwd() / PWNED_MARKER).exists()


def test_validate_reports_each_file(tmp_path: Path) -> None:
    good = SCENES_DIR / f"{DEFAULT_SCENE}.yaml"
    bad = [BAD_DIR / "fog_zero.yaml", BAD_DIR / "unknown_nested_key.yaml"]
    result = run_cli("scene", "validate", good, *bad, cwd=tmp_path)
    assert result.returncode == 2
    assert result.stdout == f"ok  {good}\n"
    lines = result.stderr.splitlines()
    assert len(lines) == 2
    assert all(str(p) in line for p, line in zip(bad, lines, strict=True))


def test_show_bad_scene_is_one_line_error(tmp_path: Path) -> None:
    path = BAD_DIR / "select_above_volunteers.yaml"
    result = run_cli("scene", "show", path, cwd=tmp_path)
    assert_one_line_error(result, path, BAD_CASES[path.name])


# ---- shipped scenes -------------------------------------------------------------------------


def test_expected_scenes_are_shipped() -> None:
    assert {p.stem for p in SHIPPED} >= EXPECTED_SCENES
    assert (SCENES_DIR / f"{DEFAULT_SCENE}.yaml").is_file()


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scene_validates(path: Path, tmp_path: Path) -> None:
    result = run_cli("scene", "validate", path, cwd=tmp_path)
    assert (result.returncode, result.stderr) == (0, "")
    assert result.stdout == f"ok  {path}\n"


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scene_is_explicit_and_commented(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    raw = yaml.safe_load(text)
    assert {"name", "description", "seed"} <= set(raw)
    assert raw["name"] == path.stem
    assert raw["description"].strip()
    assert text.count("#") >= 10
    assert " m" in text and "m/s" in text  # comments state units


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_show_round_trips(path: Path, tmp_path: Path) -> None:
    result = run_cli("scene", "show", path, cwd=tmp_path)
    assert (result.returncode, result.stderr) == (0, "")
    data = yaml.safe_load(result.stdout)
    assert isinstance(data, dict)
    assert parse_scene(data, "<show>") == load_scene(path)
    # fully resolved: every section and field is written out
    assert set(data) == set(Scene.model_fields)
    assert set(data["camera"]) == set(Scene.model_fields["camera"].annotation.model_fields)


def test_scene_contents_match_their_purpose() -> None:
    foggy = load_scene(SCENES_DIR / "foggy_highway.yaml")
    assert (foggy.cp.volunteers, foggy.cp.select) == (10, 3)
    assert foggy.weather.fog_mor_m == 80.0
    assert foggy.road.lanes == 3
    assert foggy.pedestrians.placement.shoulder > 0 and foggy.pedestrians.placement.crossing > 0
    assert foggy.distractors.density_per_km > 0

    winding = load_scene(SCENES_DIR / "winding_road.yaml")
    assert winding.road.kind == "winding"
    assert len(winding.incidents) == 1 and 150.0 <= winding.incidents[0].at_m <= 250.0
    assert winding.distractors.tree_share >= 0.7
    assert winding.weather.fog_mor_m is not None and 100.0 <= winding.weather.fog_mor_m <= 200
    bend_start = winding.road.curve_start_m - winding.ego.start_m
    assert 0.0 < bend_start < winding.incidents[0].at_m  # the bend lies between ego and accident

    assert load_scene(SCENES_DIR / "clear_highway.yaml").weather.fog_mor_m is None
    dense_mor = load_scene(SCENES_DIR / "dense_fog.yaml").weather.fog_mor_m
    assert dense_mor is not None and 30.0 <= dense_mor <= 50.0


@pytest.mark.parametrize("name", ["clear_highway", "dense_fog"])
def test_controls_differ_from_default_only_in_fog(name: str) -> None:
    foggy = load_scene(SCENES_DIR / "foggy_highway.yaml")
    other = load_scene(SCENES_DIR / f"{name}.yaml")
    same = other.model_copy(
        update={
            "name": foggy.name,
            "description": foggy.description,
            "weather": other.weather.model_copy(update={"fog_mor_m": foggy.weather.fog_mor_m}),
        }
    )
    assert same == foggy
    assert other.weather.fog_mor_m != foggy.weather.fog_mor_m


def test_scene_names_resolve() -> None:
    assert load_scene(DEFAULT_SCENE) == load_scene(SCENES_DIR / f"{DEFAULT_SCENE}.yaml")


# ---- list and schema ------------------------------------------------------------------------


def test_scene_list(tmp_path: Path) -> None:
    result = run_cli("scene", "list", cwd=tmp_path)
    assert (result.returncode, result.stderr) == (0, "")
    for path in SHIPPED:
        assert path.stem in result.stdout
    assert f"{DEFAULT_SCENE} (default)" in result.stdout


def test_scene_schema(tmp_path: Path) -> None:
    result = run_cli("scene", "schema", cwd=tmp_path)
    assert (result.returncode, result.stderr) == (0, "")
    out = result.stdout
    assert "weather.fog_mor_m: float | null (> 0) = 80.0" in out
    assert "traffic.density_per_km_per_lane: float (> 0, <= 200.0) = 20.0" in out
    assert "Meteorological optical range in m" in out
    assert "incidents[].at_m: float (>= 0) = required" in out


def _leaf_paths(data: object, prefix: str = "") -> set[str]:
    if isinstance(data, dict):
        return set().union(*(_leaf_paths(v, f"{prefix}{k}.") for k, v in data.items()))
    if isinstance(data, list) and data and isinstance(data[0], dict):
        return _leaf_paths(data[0], f"{prefix[:-1]}[].")
    return {prefix[:-1]}


def test_schema_rows_cover_every_field() -> None:
    scene = Scene(incidents=[Incident(at_m=100.0)])
    leaves = {
        p.replace("traffic.types.car.", "traffic.types.<key>.")
        for p in _leaf_paths(scene.model_dump(mode="json"))
        if not p.startswith(("traffic.types.van.", "traffic.types.truck."))
    }
    rows = {row.path for row in schema_rows()}
    assert leaves <= rows, leaves - rows
    assert all(row.type for row in schema_rows())


# ---- the entry point ------------------------------------------------------------------------


def test_usage_errors_keep_exit_code_2(tmp_path: Path) -> None:
    assert run_cli("scene", "validate", cwd=tmp_path).returncode == 2
    assert run_cli("scene", "no-such-command", cwd=tmp_path).returncode == 2
    assert run_cli("--no-such-option", cwd=tmp_path).returncode == 2


def test_python_dash_m_mavsim(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    result = subprocess.run(
        [sys.executable, "-m", "mavsim", "--version"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=TIMEOUT_S,
        check=False,
    )
    assert (result.returncode, result.stdout.strip()) == (0, "mavsim 0.1.0")


def _boom(*_: object, **__: object) -> None:
    raise RuntimeError("boom\nsecond line")


def test_internal_error_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("MAVSIM_DEBUG", raising=False)
    monkeypatch.setattr(mavsim.scene, "load_scene", _boom)
    with pytest.raises(SystemExit) as exc:
        cli.main(["scene", "validate", DEFAULT_SCENE])
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1
    assert err.startswith("mavsim: internal error: RuntimeError: boom")
    assert "MAVSIM_DEBUG=1" in err


def test_debug_shows_the_traceback(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MAVSIM_DEBUG", "1")
    monkeypatch.setattr(mavsim.scene, "load_scene", _boom)
    with pytest.raises(RuntimeError, match="boom"):
        cli.main(["scene", "validate", DEFAULT_SCENE])


def test_user_error_is_one_line_exit_2(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def bad_input(*_: object, **__: object) -> None:
        raise UserError("seed must be an integer, got 'x'")

    monkeypatch.delenv("MAVSIM_DEBUG", raising=False)
    monkeypatch.setattr(mavsim.scene, "load_scene", bad_input)
    with pytest.raises(SystemExit) as exc:
        cli.main(["scene", "show", DEFAULT_SCENE])
    assert exc.value.code == 2
    assert capsys.readouterr().err == "mavsim: error: seed must be an integer, got 'x'\n"
