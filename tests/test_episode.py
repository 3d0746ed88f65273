"""Agent behaviour in whole episodes: the real env, detector, radio, optimisers and recorder."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

from agents.perception.centernet import TinyCenterNetDetector
from mavsim.app.episode import Episode
from mavsim.env import make_aec_env, make_env
from mavsim.recorder import Recorder, read_recording, verify_rrd
from mavsim.scene import load_scene
from mavsim.testing import apply_faults, dead_radio

# a 3-interval episode: T = 1 s = 10 steps, decisions at steps 3, 13, 23
SHORT = {"episode.steps": 30, "cp.interval_s": 1.0}
FOG_SEEDS = (1, 2, 3)


@pytest.fixture(scope="module")
def detector() -> TinyCenterNetDetector:
    return TinyCenterNetDetector()


@dataclass
class Trace:
    """What an observer saw, step by step."""

    shared: list[set[str]] = field(default_factory=list)
    valid_grants: list[set[str]] = field(default_factory=list)
    sends: list[dict[str, list[tuple[str, float, int, int]]]] = field(default_factory=list)
    grants: list[dict[str, tuple[float, int]]] = field(default_factory=list)
    received: list[set[str]] = field(default_factory=list)
    fused_sources: list[set[int]] = field(default_factory=list)
    decisions: list[int] = field(default_factory=list)
    cp_shares: list[float] = field(default_factory=list)

    def __call__(self, k: int, env: Any, actions: dict[str, Any], ego_step: Any) -> None:
        log = env.last_log
        self.shared.append(set(log.shared))
        # grants as they stood when the helpers acted (step k, before this step's deliveries)
        self.sends.append(log.sent)
        self.cp_shares.append(log.cp_share)
        self.received.append(set(ego_step.received))
        self.fused_sources.append({int(s) for s in ego_step.fused.source})
        if int(actions["ego"]["decide"]) == 1:
            self.decisions.append(k)


def _run(overrides: dict[str, Any], detector, bus_factory=None, recorder=None, faults=()):
    scene = apply_faults(load_scene("foggy_highway", {**SHORT, **overrides}), *faults)
    trace = Trace()
    grants: list[dict[str, tuple[float, int]]] = []
    episode = Episode(scene, recorder=recorder, bus_factory=bus_factory, detector=detector)
    env = episode.env

    def observer(k, env_, actions, ego_step):
        trace(k, env_, actions, ego_step)

    # record the grants each helper held when it acted: wrap env._act_helper's view
    original = env._act

    def act(k, actions, log):
        grants.append(
            {
                h: (env.grant_state(h).power_dbm, env.grant_state(h).rbs)
                for h in env.possible_agents[1:]
                if env.grant_state(h).valid(k)
            }
        )
        original(k, actions, log)

    env._act = act
    result = episode.run(observer=observer)
    trace.grants = grants
    return result, trace


@pytest.fixture(scope="module")
def proposed(detector):
    return _run({"seed": 1}, detector)


def test_parallel_api_and_seed_tests_pass():
    parallel_api_test(make_env("foggy_highway", episode__steps=8), num_cycles=8)
    parallel_seed_test(lambda: make_env("foggy_highway", episode__steps=5), num_cycles=5)


def test_aec_api_test_passes():
    api_test(make_aec_env("foggy_highway", episode__steps=4), num_cycles=4)


def test_spaces_are_cached_and_observations_fit(detector):
    env = make_env("foggy_highway", episode__steps=3)
    obs, infos = env.reset(seed=4)
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        assert env.observation_space(a).contains(obs[a]), a
        assert infos[a]["step"] == 0
    assert obs["ego"]["image"].dtype == np.uint8
    assert env.render().shape == (320, 480, 3)
    env.close()


def test_unselected_helpers_send_no_detections(proposed):
    result, trace = proposed
    assert any(trace.shared), "no helper ever shared: the test would prove nothing"
    for k, (shared, held) in enumerate(zip(trace.shared, trace.grants, strict=True)):
        assert shared <= set(held), f"step {k}: {shared - set(held)} shared without a grant"
    used = set(result.summary["helpers_used"])
    chosen = {h for s in result.summary["selections"] for h in s["selected"]}
    assert used <= chosen


def test_selected_helpers_transmit_with_their_grant(proposed):
    _result, trace = proposed
    checked = 0
    for k, (sends, held) in enumerate(zip(trace.sends, trace.grants, strict=True)):
        for agent, messages in sends.items():
            for kind, power_dbm, rbs, _packets in messages:
                if kind == "Detections":
                    assert (power_dbm, rbs) == held[agent], f"step {k} {agent}"
                    checked += 1
    assert checked > 10


def test_the_cp_bursts_of_a_step_load_the_channel_of_the_next(proposed):
    """Every step's packets see the CP agents' own share of the channel of the step before
    (blocks x packets over 50 RBs x 100 subframes), none at step 0."""
    from mavsim.env.radio import cp_channel_share
    from transport.cv2x.link import RESERVED_SHARE_STEP

    _result, trace = proposed
    assert trace.cp_shares[0] == 0.0
    for k in range(1, len(trace.cp_shares)):
        want = cp_channel_share(trace.sends[k - 1], 50, 100)
        assert trace.cp_shares[k] == pytest.approx(want, abs=RESERVED_SHARE_STEP / 2 + 1e-12)
    assert max(trace.cp_shares) > 0.01  # the granted helpers' detections and the control


def test_grants_respect_the_budget(proposed):
    result, _trace = proposed
    scene = load_scene("foggy_highway")
    for s in result.summary["selections"]:
        alloc = s["allocation"]
        if alloc is None:
            continue
        assert sum(alloc["rbs"]) <= scene.radio.total_rbs
        p_mw = sum(10 ** (p / 10) for p in alloc["power_dbm"])
        assert p_mw <= scene.radio.total_power_mw * (1 + 1e-6)
        assert all(
            scene.radio.p_min_dbm - 1e-9 <= p <= scene.radio.p_max_dbm + 1e-9
            for p in alloc["power_dbm"]
        )


def test_ego_reselects_every_interval(proposed):
    result, trace = proposed
    assert trace.decisions == [3, 13, 23]
    assert [s["step"] for s in result.summary["selections"]] == [3, 13, 23]
    for s in result.summary["selections"]:
        assert len(s["selected"]) == 3
        assert set(s["selected"]) <= set(s["volunteers"])


def test_a_helper_whose_messages_are_all_lost_contributes_nothing(detector):
    base, base_trace = _run({"seed": 1}, detector)
    victim = base.summary["helpers_used"][0]
    index = int(victim.rsplit("_", 1)[1])

    # the victim's radio is dead (mavsim.testing's fault, decided by the real radio)
    result, trace = _run({"seed": 1}, detector, faults=[dead_radio(victim)])
    assert result.summary["lost_messages_by_cause"].get("dead_radio", 0) > 0
    assert all(victim not in r for r in trace.received)
    assert all(index not in s for s in trace.fused_sources)
    assert all(victim not in s["volunteers"] for s in result.summary["selections"])
    assert victim not in result.summary["ego_plus"]
    # and it changed something: the victim was a real contributor in the base run
    assert any(victim in r for r in base_trace.received)


def test_proposed_helpers_raise_recall_in_fog(detector):
    gains = []
    for seed in FOG_SEEDS:
        coop, _ = _run({"seed": seed}, detector)
        alone, _ = _run({"seed": seed, "episode.policy": "ego-only"}, detector)
        s_alone = alone.summary
        ego_bev = {k: v for k, v in s_alone["ego_only"].items() if k != "image"}
        assert s_alone["cooperative"] == ego_bev, "ego-only must fuse nothing"
        assert s_alone["ego_only"]["recall"] == coop.summary["ego_only"]["recall"]
        gains.append(coop.summary["cooperative"]["recall"] - s_alone["ego_only"]["recall"])
    assert all(g > 0 for g in gains), (
        f"recall gain proposed - ego-only per seed {FOG_SEEDS}: {gains}"
    )


def test_same_seed_same_summary(detector, proposed):
    again, _ = _run({"seed": 1}, detector)
    a = json.dumps(proposed[0].summary, sort_keys=True)
    b = json.dumps(again.summary, sort_keys=True)
    assert a == b


def test_recording_holds_every_step_of_every_participating_agent(detector, tmp_path):
    path = tmp_path / "episode.rrd"
    recorder = Recorder(path, recording_id="test-episode")
    _result, trace = _run({"seed": 1, "episode.steps": 16}, detector, recorder=recorder)
    recorder.close()
    ok, out = verify_rrd(path)
    assert ok, out
    summary = read_recording(path)
    assert summary.steps == 16
    assert list(summary.image_steps["ego"]) == list(range(16))
    assert list(summary.detection_steps["ego"]) == list(range(16))
    for k, shared in enumerate(trace.shared):
        for h in shared:
            assert k in summary.image_steps[h], (h, k)
            assert k in summary.detection_steps[h], (h, k)
    assert "cooperative/f1" in summary.metrics


def test_contiguous_reach_stops_at_a_gap():
    from mavsim.app.episode import contiguous_reach_m

    # ego sees 20 m; helpers at 15 m (sees 30 -> 45), 50 m (gap from 45: not reached)
    assert contiguous_reach_m(np.array([50.0, 15.0]), np.array([30.0, 30.0]), 20.0) == 45.0
    assert contiguous_reach_m(np.array([]), np.array([]), 20.0) == 20.0
    assert contiguous_reach_m(np.array([15.0, 44.0]), np.array([30.0, 10.0]), 20.0) == 54.0


def test_summary_reports_the_visual_range_extension(proposed):
    vr = proposed[0].summary["visual_range_m"]
    assert vr["cooperative"] >= vr["ego"] > 0
    assert vr["extension"] == pytest.approx(vr["cooperative"] - vr["ego"], abs=0.02)
    assert vr["extension"] > 0


def test_each_camera_blur_goes_with_its_image() -> None:
    """The behaviours hand the detector each image's camera blur: the ego's and a helper's
    own from their speed, a shared frame's from its sender's volunteered speed."""
    from mavsim.sensors.camera import blur_length_px

    class Recording(TinyCenterNetDetector):
        def _detect(self, batch, blur_px=None):
            self.seen.append((len(batch), None if blur_px is None else blur_px.copy()))
            return super()._detect(batch, blur_px)

    det = Recording()
    det.seen = []
    scene = load_scene("foggy_highway", {**SHORT, "seed": 1, "episode.share": "frames"})
    episode = Episode(scene, detector=det)
    blurs: list[float] = []

    def observer(k, env, actions, ego_step):
        for a in env.agents:
            blurs.append(env.frame(a).blur_px)

    episode.run(observer=observer)
    assert det.seen and all(b is not None and len(b) == n for n, b in det.seen)
    told = np.concatenate([b for _, b in det.seen])
    assert not np.isnan(told).any(), "every image's blur is known"
    assert max(len(b) for _, b in det.seen) > 1, "shared frames were detected too"
    lo, hi = float(blur_length_px(scene.camera, 0.0)), max(blurs) + 1e-4
    assert (told >= lo).all() and (told <= hi).all()
    assert np.isin(np.round(told, 3), np.round(blurs, 3)).mean() > 0.9


def test_bench_episode_takes_a_scene_override(capsys) -> None:
    """``mavsim bench episode --set episode.agents.detector=...`` times the named detector
    (a short episode); a bad override is a one-line error."""
    from mavsim.app import cli

    fast = "tiny_centernet_fast"
    args = ["bench", "episode", "--steps", "3", "--repeats", "1", "--json"]
    with pytest.raises(SystemExit) as exc:
        cli.main([*args, "--set", f"episode.agents.detector={fast}"])
    assert exc.value.code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["detector"] == fast and out["steps"] == 3
    assert out["agent_steps_per_s_no_record"] > 0 and out["rrd_bytes_per_step"] > 0
    with pytest.raises(SystemExit) as exc:
        cli.main([*args, "--set", "episode.agents.detector"])
    assert exc.value.code != 0
    err = capsys.readouterr().err
    assert "episode.agents.detector" in err and "Traceback" not in err


def test_rendering_ahead_while_thinking_changes_nothing_under_load(detector, monkeypatch):
    """The in-process loop renders the next step's frames on a thread while the agents think
    (``Episode._think_while_rendering``): with two CPU hogs running, the summary equals the
    one of a host that does not (a LocalAgents subclass), every step's next frames rendered
    ahead, and the env used those frames (each camera rendered once a step)."""
    import subprocess
    import sys

    from mavsim.app.hosts import LocalAgents, make_behaviours
    from mavsim.sensors.renderer import Renderer

    class NotAhead(LocalAgents):  # another host kind: the loop does not render ahead for it
        pass

    steps = 5
    scene = load_scene("foggy_highway", {"episode.steps": steps})
    hogs: list[subprocess.Popen] = []
    try:
        hogs += [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
        ahead = Episode(scene, detector=detector)
        calls: list[int] = []
        renders: list[int] = []
        render_ahead = ahead.env.prefetch_frames
        ahead.env.prefetch_frames = lambda: (calls.append(ahead.env.step_count), render_ahead())
        render = Renderer.render_vehicle
        monkeypatch.setattr(
            Renderer, "render_vehicle", lambda *a, **k: (renders.append(1), render(*a, **k))[1]
        )
        a = ahead.run()
        monkeypatch.setattr(Renderer, "render_vehicle", render)
        agents = list(ahead.env.possible_agents)
        plain = Episode(scene, host=NotAhead(make_behaviours(scene, agents, agents), detector))
        b = plain.run()
    finally:
        for h in hogs:
            h.kill()
            h.wait(timeout=10)
    assert calls == [0, 1, 2, 3, 4]  # the last step's too: its frames are the final observation
    # reset's frames, then each step's rendered ahead and not again in the step (110 if not)
    assert len(renders) == (steps + 1) * len(agents)
    assert json.dumps(a.summary, indent=2) == json.dumps(b.summary, indent=2)
