"""The ``mavsim.testing`` pytest plugin: Scenario, run_episode, radio faults, its fixtures."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from mavsim.scene import load_scene
from mavsim.testing import Scenario, ScenarioError, run_episode
from mavsim.world import World


@pytest.fixture(scope="module")
def three() -> Scenario:
    """The ego and two helpers in 60 m fog, three pedestrians (the benchmark's scenario)."""
    return (
        Scenario(fog_mor_m=60, interval_s=1.0)
        .helper(ahead_m=40, lane=2)
        .helper(ahead_m=70, lane=0)
        .pedestrian(ahead_m=30)
        .pedestrian(ahead_m=55, side="left")
        .pedestrian(ahead_m=90)
    )


@pytest.fixture(scope="module")
def base_run(three):
    return run_episode(three, steps=10)


def test_importing_it_starts_no_zenoh_rerun_or_torch() -> None:
    code = (
        "import sys, mavsim.testing, mavsim.testing.plugin; "
        "print(sorted(m for m in ('zenoh', 'rerun', 'torch') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_plugin_is_registered(pytestconfig) -> None:
    assert pytestconfig.pluginmanager.has_plugin("mavsim")


def test_mavsim_scene_is_the_default_shortened(mavsim_scene) -> None:
    default = load_scene("foggy_highway")
    assert mavsim_scene.episode.steps == 10 and mavsim_scene.cp.interval_s == 1.0
    assert mavsim_scene.model_dump(exclude={"episode", "cp"}) == default.model_dump(
        exclude={"episode", "cp"}
    )


def test_a_scenario_places_exactly_and_keeps_every_other_default(mavsim_scenario) -> None:
    scene = (
        mavsim_scenario.set("seed", 4)
        .ego(lane=1, speed_mps=25)
        .helper("vehicle_1", ahead_m=40, lane=2)
        .truck(ahead_m=20, lane=1)
        .pedestrian(ahead_m=70, side="right")
        .build()
    )
    default = load_scene("foggy_highway")
    assert scene.cp.volunteers == 1 and scene.cp.select == 1 and scene.seed == 4
    for section in ("road", "weather", "camera", "radio", "distractors", "episode"):
        assert getattr(scene, section) == getattr(default, section), section
    world = World.from_scene(scene)
    start = scene.ego.start_m
    # the placed vehicles first; after them only the default scene's incident (stopped) vehicles
    np.testing.assert_allclose(world.vehicles.s0_m[:3], [start, start + 40, start + 20])
    assert np.all(world.vehicles.speed_mps[3:] == 0.0)
    assert list(world.vehicles.lane[:3]) == [1, 2, 1] and list(world.volunteers) == [1]
    assert world.vehicles.length_m[2] == default.traffic.types["truck"].length_m
    n_incident = len(world.pedestrians) - 1  # the default scene's incident keeps its people
    assert n_incident == sum(i.pedestrians for i in default.incidents)
    assert world.pedestrians.l0_m[0] < -world.road.half_width_m
    assert Scenario().build() == default  # nothing placed: the default scene


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda s: s.helper(ahead_m=40, lane=3), "helper(ahead_m=40, lane=3).lane (3) is off"),
        (lambda s: s.helper(ahead_m=4000), "helper(ahead_m=4000, lane=0).ahead_m (4000.0) is off"),
        (lambda s: s.helper(ahead_m=30, lane=1).truck(ahead_m=36, lane=1), "truck(ahead_m=36"),
        (lambda s: s.helper(ahead_m=3, lane=1), "overlaps ego"),
        (lambda s: s.helper("vehicle_2", ahead_m=30), "so it is 'vehicle_1'"),
        (lambda s: s.helper(ahead_m=-20), "helpers must be ahead of the ego"),
        (lambda s: s.truck(ahead_m=30), "needs at least one helper"),
        (lambda s: s.helper(ahead_m=30).pedestrian(ahead_m=-500), "pedestrian(ahead_m=-500)"),
    ],
)
def test_bad_placements_are_clear_errors(build, message) -> None:
    with pytest.raises(ScenarioError, match=None) as err:
        build(Scenario()).build()
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_unknown_keywords_and_fields_are_clear_errors() -> None:
    with pytest.raises(ScenarioError, match="unknown keyword; allowed: fog_mor_m"):
        Scenario(fog=60)
    with pytest.raises(ScenarioError, match="no field 'fog'"):
        Scenario().set("weather.fog", 3)


def test_run_episode_summary_is_the_summary_json(three, base_run) -> None:
    from mavsim.app.runner import run_scene
    from mavsim.testing.run import with_run_settings

    plain = run_scene(with_run_settings(three, "proposed", 10, 0), record_path=None)
    assert json.dumps(base_run.summary, sort_keys=True) == json.dumps(plain.summary, sort_keys=True)
    assert base_run.summary["steps"] == 10 and len(base_run.steps) == 10


def test_steps_hold_selections_grants_messages_and_detections(base_run) -> None:
    steps = base_run.steps
    assert [s["step"] for s in base_run.selections] == [3]
    decision = steps[3]
    assert decision.selection["selected"] == ["vehicle_1", "vehicle_2"]
    assert set(decision.grants) == {"vehicle_1", "vehicle_2"}
    assert sum(w for _, w in decision.grants.values()) == 50  # radio.total_rbs
    kinds = {f.kind for s in steps for f in s.messages}
    assert {"RequestForHelp", "Volunteer", "Selection", "Grant", "Detections"} <= kinds
    assert all(f.delivered == (f.cause is None) for s in steps for f in s.messages)
    shared = [s.k for s in steps if s.detections.get("vehicle_1")]
    assert shared and min(shared) > 3  # a helper detects only once granted
    assert all(len(s.detections["ego"]) == 1 for s in steps)
    assert any("vehicle_1" in s.received for s in steps)


def test_a_recording_lands_in_tmp_path_and_reads_back(three, tmp_path) -> None:
    from mavsim.recorder import read_recording

    run = run_episode(three, steps=4, record=True)
    assert run.recording is not None and run.recording.parent == tmp_path
    summary = read_recording(run.recording)
    assert summary.steps == 4


def test_a_dead_radio_loses_everything_of_that_agent(three, base_run, dead_radio) -> None:
    faulty = run_episode(three.fault(dead_radio("vehicle_1")), steps=10)
    heard = faulty.fates(receiver="vehicle_1")  # the ego's requests: vehicle_1 never hears them
    assert heard and all(not f.delivered and f.cause == "dead_radio" for f in heard)
    assert not any(f.delivered for f in faulty.fates(sender="vehicle_1"))
    assert all("vehicle_1" not in s.received for s in faulty.steps)
    assert all("vehicle_1" not in sel["volunteers"] for sel in faulty.selections)
    assert base_run.fates(sender="vehicle_1")[0].delivered  # it did get through without the fault


def test_forced_drops_show_their_cause(three, forced_drops) -> None:
    fault = forced_drops("sensing", sender="vehicle_2", receiver="ego", probability=1.0)
    run = run_episode(fault(three.build()), steps=6)
    assert run.lost_by_cause(sender="vehicle_2") == {"sensing": len(run.fates(sender="vehicle_2"))}
    assert run.summary["lost_messages_by_cause"].get("sensing", 0) >= 1
    # per-packet fates: every packet of those messages was lost, and to that cause
    lost = run.fates(sender="vehicle_2", receiver="ego")
    assert lost and all(f.lost_packets == (("sensing", f.packets),) for f in lost)
    assert all(f.lost_packets == () for f in run.fates(sender="vehicle_1") if f.delivered)


def test_an_extra_delay_holds_messages_back(three, base_run, extra_delay) -> None:
    late = run_episode(extra_delay(2, sender="vehicle_1", receiver="ego")(three.build()), steps=10)
    fates = late.fates(sender="vehicle_1", receiver="ego")
    assert fates and all(f.delay_steps == 2 for f in fates if f.delivered)

    # vehicle_1's Volunteer answer, sent at step 1, reaches the ego at step 4 instead of 2:
    # after the decision at step 3, so only vehicle_2 is selected and vehicle_1 never shares
    assert late.selections[0]["volunteers"] == ["vehicle_2"]
    assert base_run.selections[0]["volunteers"] == ["vehicle_1", "vehicle_2"]
    assert not any("vehicle_1" in s.received for s in late.steps)


def test_faults_naming_unknown_agents_are_clear_errors(three, dead_radio) -> None:
    from mavsim.scene import SceneError

    with pytest.raises(SceneError, match=r"'vehicle_5' is not an agent; allowed: \*, ego"):
        dead_radio("vehicle_5")(three.build())


def test_the_docs_example_is_the_shipped_test_file() -> None:
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "TESTING.md").read_text(encoding="utf-8")
    marker = "<!-- example: tests/test_testing_example.py -->\n```python\n"
    block = doc.split(marker, 1)[1].split("```\n", 1)[0]
    assert block == (root / "tests" / "test_testing_example.py").read_text(encoding="utf-8")
