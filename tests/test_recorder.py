"""The episode recorder against real Rerun: write, verify, read back, merge (no mocks)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import typer
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from mavsim.app.commands.inspect import inspect_command
from mavsim.errors import UserError
from mavsim.recorder import (
    MessageRecord,
    Recorder,
    StepRecord,
    merge_recordings,
    read_recording,
    verify_rrd,
)
from mavsim.recorder.bench import synthetic_step
from mavsim.recorder.recorder import link_color, message_line, rotation_camera_to_world
from mavsim.sensors.camera import rotation_world_to_camera

AGENTS = ["ego", "vehicle_1", "vehicle_2"]
W_PX, H_PX = 24, 16
STEPS = 5


def _static(rec: Recorder, agents: list[str]) -> None:
    rec.log_static(
        road_polylines_m=[
            np.array([[0.0, -3.5], [200.0, -3.5]]),
            np.array([[0.0, 3.5], [200.0, 3.5]]),
        ],
        camera_width_px=W_PX,
        camera_height_px=H_PX,
        focal_px=20.0,
        agents=agents,
        scene_name="test_scene",
        seed=7,
        meta={"fog_mor_m": 50.0},
    )


def _records(cameras: list[str] | None = None) -> list[StepRecord]:
    rng = np.random.default_rng(1)
    return [
        synthetic_step(s, AGENTS, rng, width_px=W_PX, height_px=H_PX, cameras=cameras, n_vehicles=6)
        for s in range(STEPS)
    ]


def _record(path: Path, records: list[StepRecord], agents: list[str], rid: str = "rid") -> None:
    with Recorder(path, recording_id=rid) as rec:
        _static(rec, agents)
        for r in records:
            rec.log_step(r)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[StepRecord]]:
    path = tmp_path_factory.mktemp("rec") / "sub" / "episode.rrd"
    records = _records()
    _record(path, records, AGENTS, rid="episode-1")
    return path, records


def test_round_trip(recorded: tuple[Path, list[StepRecord]]) -> None:
    path, records = recorded
    s = read_recording(path)
    assert s.recording_id == "episode-1"
    assert s.application_id == "mavsim"
    assert s.agents == tuple(sorted(AGENTS))
    assert s.steps == STEPS and (s.first_step, s.last_step) == (0, STEPS - 1)
    every = tuple(range(STEPS))
    for agent in AGENTS:
        assert s.image_steps[agent] == every
        assert s.detection_steps[agent] == every
    for entity in (
        "/world/road",
        "/world/vehicles",
        "/world/pedestrians",
        "/world/fused",
        "/world/links/vehicle_1",
        "/vehicles/ego/camera",
        "/vehicles/vehicle_2/camera/image",
        "/vehicles/vehicle_2/camera/image/detections",
        "/vehicles/vehicle_2/camera/image/truth",
        "/ego/fused/image",
        "/messages",
        "/selection",
        "/selection/scores/vehicle_1",
        "/grants/vehicle_1/power_dbm",
        "/grants/vehicle_1/resource_blocks",
        "/metrics/ego_only/recall",
        "/scene",
    ):
        assert entity in s.entity_rows, entity
    # one text-log row per message, not one per step
    assert s.entity_rows["/messages"] == sum(len(r.messages) for r in records)
    assert s.entity_rows["/vehicles/ego/camera/image"] == STEPS
    assert s.blueprints == 1
    for name in records[0].metrics:
        series = [r.metrics[name] for r in records]
        assert s.metrics[name].count == STEPS
        assert s.metrics[name].last == pytest.approx(series[-1])
        assert s.metrics[name].mean == pytest.approx(math.fsum(series) / STEPS)


def test_images_are_jpeg_and_boxes_match(recorded: tuple[Path, list[StepRecord]]) -> None:
    path, records = recorded
    store = RrdReader(path).stream().collect()
    table = store.reader(
        index="step", contents=["/vehicles/vehicle_1/camera/image/**"]
    ).to_arrow_table()
    media = table.column("/vehicles/vehicle_1/camera/image:EncodedImage:media_type").to_pylist()
    assert all(m == ["image/jpeg"] for m in media)
    blob = table.column("/vehicles/vehicle_1/camera/image:EncodedImage:blob").to_pylist()[2][0]
    decoded = cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (H_PX, W_PX, 3)
    cam = next(c for c in records[2].cameras if c.agent == "vehicle_1")
    # JPEG is lossy: compare means per channel (RGB logged, OpenCV decodes to BGR)
    assert np.allclose(decoded[..., ::-1].mean(axis=(0, 1)), cam.image.mean(axis=(0, 1)), atol=4)
    centers = table.column(
        "/vehicles/vehicle_1/camera/image/detections:Boxes2D:centers"
    ).to_pylist()[2]
    xyxy = cam.detections_xyxy_px
    assert np.allclose(np.array(centers).reshape(-1, 2), 0.5 * (xyxy[:, :2] + xyxy[:, 2:]))


def test_rrd_verify_accepts_the_file(recorded: tuple[Path, list[StepRecord]]) -> None:
    ok, output = verify_rrd(recorded[0])
    assert ok, output


def test_disabled_writes_nothing(tmp_path: Path) -> None:
    path = tmp_path / "off" / "episode.rrd"
    with Recorder(path, recording_id="x", enabled=False) as rec:
        _static(rec, AGENTS)
        for r in _records():
            rec.log_step(r)
    assert not path.exists() and not path.parent.exists()


@pytest.mark.parametrize("kind", ["missing", "garbage", "empty", "truncated"])
def test_bad_file_is_a_user_error(
    kind: str, tmp_path: Path, recorded: tuple[Path, list[StepRecord]]
) -> None:
    path = tmp_path / f"{kind}.rrd"
    if kind == "garbage":
        path.write_bytes(b"this is not a rerun file at all\n")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        data = recorded[0].read_bytes()
        path.write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError) as info:
        read_recording(path)
    message = str(info.value)
    assert str(path) in message and "\n" not in message


def test_merge_two_processes(tmp_path: Path) -> None:
    """Two recorders, one recording id, split cameras: the merged file holds both."""
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    _record(a, _records(cameras=["ego"]), AGENTS, rid="dist-1")
    helpers_only = [_without_world(r) for r in _records(cameras=["vehicle_1", "vehicle_2"])]
    _record(b, helpers_only, AGENTS, rid="dist-1")
    assert read_recording(a).agents == ("ego",)
    merged = merge_recordings([a, b], tmp_path / "out" / "merged.rrd")
    assert verify_rrd(merged)[0]
    s = read_recording(merged)
    assert s.recording_id == "dist-1"
    assert len(RrdReader(merged).recordings()) == 1
    assert s.agents == tuple(sorted(AGENTS))
    for agent in AGENTS:
        assert s.image_steps[agent] == tuple(range(STEPS))
    # the helpers' process logged no (empty) world over the ego's
    assert s.entity_rows["/world/vehicles"] == STEPS


def _without_world(r: StepRecord) -> StepRecord:
    """A helper process's share: its cameras and nothing else."""
    empty2, empty3 = np.zeros((0, 2)), np.zeros((0, 3))
    return StepRecord(
        step=r.step,
        t_s=r.t_s,
        vehicle_centers_m=empty3,
        vehicle_sizes_m=empty3,
        vehicle_yaw_rad=np.zeros(0),
        vehicle_roles=(),
        vehicle_agents={},
        pedestrian_feet_m=empty3,
        pedestrian_heights_m=np.zeros(0),
        cameras=r.cameras,
        fused_bev_xy_m=empty2,
        fused_scores=np.zeros(0),
        fused_ego_image_xyxy_px=np.zeros((0, 4)),
        links={},
        messages=(),
        selection=None,
        grants=None,
        metrics={},
    )


def test_inspect_command(recorded: tuple[Path, list[StepRecord]], tmp_path: Path) -> None:
    app = typer.Typer()
    app.command()(inspect_command)
    runner = CliRunner()
    result = runner.invoke(app, [str(recorded[0]), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["agents"] == sorted(AGENTS) and data["steps"] == STEPS
    table = runner.invoke(app, [str(recorded[0])])
    assert (
        table.exit_code == 0 and "vehicle_2" in table.output and "ego_only/recall" in table.output
    )
    bad = runner.invoke(app, [str(tmp_path / "nope.rrd")])
    assert isinstance(bad.exception, UserError)


def test_camera_rotation_matches_renderer() -> None:
    for yaw, pitch in [(0.0, 0.0), (0.7, 0.05), (-2.1, -0.2)]:
        assert np.allclose(
            rotation_camera_to_world(yaw, pitch), rotation_world_to_camera(yaw, pitch).T
        )


def test_message_lines_and_link_colours() -> None:
    ok = MessageRecord("vehicle_2", "ego", "Detections", 14, 3, True, None)
    lost = MessageRecord("vehicle_2", "ego", "Detections", 15, 3, False, "collision")
    assert message_line(ok) == "vehicle_2 -> ego Detections seq 14, 3 packets: delivered"
    assert (
        message_line(lost) == "vehicle_2 -> ego Detections seq 15, 3 packets: dropped (collision)"
    )
    chunk = MessageRecord(
        "vehicle_2", "ego", "FrameChunk", 4, 12, False, "collision",
        (("collision", 2), ("propagation", 1)),
    )  # fmt: skip
    assert message_line(chunk) == (
        "vehicle_2 -> ego FrameChunk seq 4, 12 packets: dropped (collision; 3 of 12 packets "
        "lost: collision 2, propagation 1)"
    )
    one = MessageRecord("ego", "vehicle_2", "Volunteer", 1, 1, True, None)
    assert message_line(one) == "ego -> vehicle_2 Volunteer seq 1: delivered"
    assert link_color(0.0)[0] > link_color(0.0)[1] and link_color(1.0)[1] > link_color(1.0)[0]


def test_mismatched_scores_fail_at_log_step(tmp_path: Path) -> None:
    record = _records()[0]
    cam = record.cameras[0]
    bad_cam = dataclasses.replace(cam, detection_scores=np.zeros(len(cam.detection_scores) + 1))
    bad = dataclasses.replace(record, cameras=(bad_cam, *record.cameras[1:]))
    with Recorder(tmp_path / "bad.rrd", recording_id="bad") as rec:
        with pytest.raises(ValueError, match="detection_scores"):
            rec.log_step(bad)
        rec.log_step(record)  # nothing of the bad step was buffered
    assert read_recording(tmp_path / "bad.rrd").steps == 1


def test_fused_detection_outside_the_image_is_logged_without_its_box(tmp_path: Path) -> None:
    """Issue 29 finding 4: a fused detection with no box in the ego's image (NaN row) used to
    fail the recording with 'fused_scores has 3 values for 2 boxes'."""
    record = _records()[0]
    n = len(record.fused_scores)
    assert n >= 2
    boxes = np.array(record.fused_ego_image_xyxy_px, dtype=np.float64)
    boxes[0] = np.nan
    partial = dataclasses.replace(record, fused_ego_image_xyxy_px=boxes)
    with Recorder(tmp_path / "nan.rrd", recording_id="nan") as rec:
        _static(rec, AGENTS)
        rec.log_step(partial)
    assert read_recording(tmp_path / "nan.rrd").steps == 1


def test_a_failed_frame_encode_still_closes_the_file(tmp_path: Path, monkeypatch) -> None:
    """A JPEG encode that fails on the worker surfaces at close, and the file is still closed
    (footer written, pool shut down) with the steps flushed before it readable."""
    from mavsim.recorder import read_recording
    from mavsim.recorder import recorder as recorder_module

    records = _records()
    path = tmp_path / "broken.rrd"
    rec = Recorder(path, recording_id="broken", buffer_steps=2)
    _static(rec, AGENTS)
    for r in records[:2]:
        rec.log_step(r)  # flushed: buffer_steps = 2

    def fail(agent: str, image: np.ndarray, params: list[int]) -> bytes:
        raise RuntimeError(f"JPEG encoding failed for {agent}'s frame")

    monkeypatch.setattr(recorder_module, "_jpeg_bytes", fail)
    rec.log_step(records[2])
    with pytest.raises(RuntimeError, match="JPEG encoding failed"):
        rec.close()
    assert rec._stream is None and rec._jpeg_pool is None
    rec.close()  # a second close is a no-op
    assert read_recording(path).steps >= 2
