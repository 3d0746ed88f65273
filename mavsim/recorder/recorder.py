"""Stream an episode to a Rerun ``.rrd`` file: the world in 3D, every agent camera, the radio.

One ``Recorder`` owns one explicit ``rr.RecordingStream`` (never Rerun's global recording), so
several recorders can live in one process, and processes that log the same episode under the
same ``recording_id`` write files that ``rerun rrd merge`` joins into one recording. Entity
paths and timelines are documented in docs/RECORDING.md.
"""

from __future__ import annotations

import math
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mavsim.recorder.records import CameraRecord, MessageRecord, StepRecord

STEP_TIMELINE = "step"
TIME_TIMELINE = "sim_time"
EGO = "ego"

ROLE_COLORS: dict[str, tuple[int, int, int]] = {
    "ego": (230, 57, 70),
    "helper": (46, 204, 113),
    "volunteer": (241, 196, 15),
    "other": (149, 165, 166),
}
PEDESTRIAN_COLOR = (255, 140, 0)
FUSED_COLOR = (0, 200, 255)
DETECTION_COLOR = (255, 64, 64)
TRUTH_COLOR = (64, 255, 64)
ROAD_COLOR = (200, 200, 200)
LINK_LOST_COLOR = np.array([220.0, 40.0, 40.0])
LINK_OK_COLOR = np.array([40.0, 200.0, 60.0])
PEDESTRIAN_WIDTH_M = 0.5
FUSED_BOX_SIZE_M = (0.8, 0.8, 1.8)
IMAGE_PLANE_DISTANCE_M = 2.0
LINK_RADIUS_M = 0.15
JPEG_MEDIA_TYPE = "image/jpeg"
BUFFER_STEPS = 32


def camera_entity(agent: str) -> str:
    """Entity path of an agent's camera (Transform3D + Pinhole)."""
    return f"vehicles/{agent}/camera"


def image_entity(agent: str) -> str:
    """Entity path of an agent's JPEG frame."""
    return f"vehicles/{agent}/camera/image"


def detections_entity(agent: str) -> str:
    """Entity path of an agent's detector boxes (Boxes2D in its image)."""
    return f"vehicles/{agent}/camera/image/detections"


def truth_entity(agent: str) -> str:
    """Entity path of an agent's ground-truth pedestrian boxes (Boxes2D in its image)."""
    return f"vehicles/{agent}/camera/image/truth"


def rotation_camera_to_world(yaw_rad: float, pitch_rad: float) -> np.ndarray:
    """3x3 matrix whose columns are the camera's right, down and forward axes in world x, y, z.

    The transpose of ``mavsim.sensors.camera.rotation_world_to_camera`` (not imported: it
    pulls in the renderer); with the Pinhole's RDF
    camera convention this places the frustum exactly where the renderer looks.
    """
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [sy, -sp * cy, cp * cy],
            [-cy, -sp * sy, cp * sy],
            [0.0, -cp, -sp],
        ]
    )


def link_color(ratio: float) -> tuple[int, int, int]:
    """Red (0, nothing delivered) to green (1, all delivered)."""
    w = min(max(float(ratio), 0.0), 1.0)
    rgb = LINK_LOST_COLOR + (LINK_OK_COLOR - LINK_LOST_COLOR) * w
    return int(rgb[0]), int(rgb[1]), int(rgb[2])


def message_line(msg: MessageRecord) -> str:
    """One text-log line: ``vehicle_2 -> ego Detections seq 14: delivered``; a message of
    several packets says how many (``FrameChunk seq 3, 12 packets: delivered``), and a lost one
    how many of them were lost, per cause (``dropped (collision; 3 of 12 packets lost:
    collision 2, propagation 1)``)."""
    head = f"{msg.sender} -> {msg.receiver} {msg.kind} seq {msg.seq}"
    if msg.packets > 1:
        head += f", {msg.packets} packets"
    if msg.delivered:
        return f"{head}: delivered"
    why = msg.cause or "unknown"
    if msg.lost_packets:
        n = sum(k for _, k in msg.lost_packets)
        per = ", ".join(f"{cause} {k}" for cause, k in msg.lost_packets)
        why += f"; {n} of {msg.packets} packet{'s' if msg.packets > 1 else ''} lost: {per}"
    return f"{head}: dropped ({why})"


def default_blueprint(agents: list[str], *, ego: str = EGO) -> rrb.Blueprint:
    """The layout a viewer opens with: 3D world, a grid of cameras, metrics, logs.

    Args:
        agents: Agent names whose cameras get a 2D view each.
        ego: The ego agent; its view also shows the fused boxes of ``ego/fused/image``.

    Returns:
        The blueprint (sent with the recording by ``Recorder.log_static``).
    """
    cameras = []
    for agent in agents:
        contents = ["$origin/**"]
        if agent == ego:
            contents.append("/ego/fused/**")
        cameras.append(
            rrb.Spatial2DView(origin=camera_entity(agent), contents=contents, name=agent)
        )
    world = rrb.Spatial3DView(origin="/", contents=["/world/**", "/vehicles/**"], name="world")
    columns = max(1, math.ceil(math.sqrt(len(cameras)))) if cameras else 1
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                world,
                rrb.Tabs(
                    rrb.TimeSeriesView(origin="metrics", name="metrics"),
                    rrb.TimeSeriesView(origin="selection/scores", name="selection scores"),
                    rrb.TimeSeriesView(origin="grants", name="grants"),
                ),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.Grid(*cameras, grid_columns=columns, name="cameras"),
                rrb.Tabs(
                    rrb.TextLogView(origin="messages", name="messages"),
                    rrb.TextLogView(origin="selection", contents=["$origin"], name="selection"),
                    rrb.TextDocumentView(origin="scene", name="scene"),
                ),
                row_shares=[3, 2],
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline=STEP_TIMELINE),
        collapse_panels=False,
    )


class Recorder:
    """Write one episode (or one process's share of it) to an ``.rrd`` file.

    Args:
        path: The ``.rrd`` to write (parent folders are created); None records to a spawned
            viewer only (with ``spawn=True``), or nothing.
        recording_id: Rerun recording id; processes logging one episode share it.
        application_id: Rerun application id (the viewer keys blueprints by it).
        enabled: False makes every method a cheap no-op and writes no file.
        jpeg_quality: JPEG quality (0..100) of the camera frames.
        spawn: Also start a local viewer and stream to it (rows are then sent every step).
        buffer_steps: Steps buffered before the rows are sent and the file is flushed to disk
            (default ``BUFFER_STEPS``; 1 with ``spawn``); a SIGKILL loses at most this many.

    Attributes:
        buffer_steps: Steps buffered before the rows are sent; a crash loses at most this many.
    """

    def __init__(
        self,
        path: Path | None,
        *,
        recording_id: str,
        application_id: str = "mavsim",
        enabled: bool = True,
        jpeg_quality: int = 80,
        spawn: bool = False,
        buffer_steps: int | None = None,
    ) -> None:
        self.path = None if path is None else Path(path)
        self.recording_id = recording_id
        self.application_id = application_id
        self.enabled = enabled and (self.path is not None or spawn)
        self._jpeg_params = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)]
        self._links: set[str] = set()
        self._rows: dict[str, _Rows] = {}
        self._steps_buffered = 0
        self.buffer_steps = 1 if spawn else max(1, int(buffer_steps or BUFFER_STEPS))
        self._stream: rr.RecordingStream | None = None
        self._jpeg_pool: ThreadPoolExecutor | None = None
        if not self.enabled:
            return
        stream = rr.RecordingStream(
            application_id,
            recording_id=recording_id,
            make_default=False,
            make_thread_default=False,
        )
        sinks: list[Any] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.path)))
        if spawn:
            stream.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        stream.set_sinks(*sinks)
        self._stream = stream

    # -----------------------------------------------------------------------------------------
    # static data
    # -----------------------------------------------------------------------------------------

    def log_static(
        self,
        *,
        road_polylines_m: list[np.ndarray],
        camera_width_px: int,
        camera_height_px: int,
        focal_px: float,
        agents: list[str],
        scene_name: str,
        seed: int,
        meta: dict[str, Any],
    ) -> None:
        """Log what does not change over the episode and send the default blueprint.

        Args:
            road_polylines_m: Road edges and lane lines, each (m, 2) world x, y or (m, 3).
            camera_width_px: Camera image width.
            camera_height_px: Camera image height.
            focal_px: Camera focal length in px (square pixels, principal point at the centre).
            agents: Agent names with a camera; the ego is ``"ego"``. In a distributed run every
                process passes the same arguments (all agents): identical static rows merge
                harmlessly.
            scene_name: Scene name, shown in the scene document.
            seed: Master seed, shown in the scene document.
            meta: Further key-value facts for the scene document.
        """
        stream = self._stream
        if stream is None:
            return
        stream.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        strips = [_as_xyz(p) for p in road_polylines_m]
        stream.log(
            "world/road",
            rr.LineStrips3D(strips, colors=[ROAD_COLOR], radii=[0.08]),
            static=True,
        )
        pinhole = rr.Pinhole(
            focal_length=float(focal_px),
            width=int(camera_width_px),
            height=int(camera_height_px),
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=IMAGE_PLANE_DISTANCE_M,
        )
        for agent in agents:
            stream.log(camera_entity(agent), pinhole, static=True)
        if EGO in agents:
            # the fused boxes live in the ego's image frame although their path is elsewhere
            stream.log(
                "ego/fused/image",
                rr.CoordinateFrame(f"tf#/{image_entity(EGO)}"),
                static=True,
            )
        stream.log(
            "scene",
            rr.TextDocument(
                _scene_markdown(scene_name, seed, agents, meta), media_type="text/markdown"
            ),
            static=True,
        )
        stream.send_blueprint(default_blueprint(agents))

    # -----------------------------------------------------------------------------------------
    # per step
    # -----------------------------------------------------------------------------------------

    def log_step(self, rec: StepRecord) -> None:
        """Log one step on the ``step`` and ``sim_time`` timelines.

        Rows are buffered per entity and sent as columns every ``buffer_steps`` steps (and on
        ``close``): one ``send_columns`` per entity amortises Rerun's per-call cost. A record
        with no vehicles is a camera-only share (a helper's process in a distributed run): its
        cameras, messages, selection, grants and metrics are logged, the world is not.

        Args:
            rec: The step's world state, cameras, fusion, radio and metrics.
        """
        if self._stream is None:
            return
        _validate(rec)
        step, t_s = int(rec.step), float(rec.t_s)
        # a record without vehicles is one process's share of a distributed run (its cameras
        # only): it must not log an empty world over the world the ego's process logs
        owns_world = len(rec.vehicle_roles) > 0
        if owns_world:
            self._log_world(step, t_s, rec)
        for cam in rec.cameras:
            self._log_camera(step, t_s, cam)
        if owns_world:
            fused = _boxes(rec.fused_ego_image_xyxy_px)
            # a fused detection outside the ego's image has no box there: drop it with its score
            in_image = np.isfinite(fused).all(axis=1)
            fused = fused[in_image]
            self._row(
                "ego/fused/image",
                rr.Boxes2D,
                step,
                t_s,
                len(fused),
                centers=_centers(fused),
                half_sizes=_half_sizes(fused),
                labels=_score_labels(np.asarray(rec.fused_scores).reshape(-1)[in_image]),
            )
            self._log_links(step, t_s, rec)
        for msg in rec.messages:
            self._row(
                "messages",
                rr.TextLog,
                step,
                t_s,
                None,
                text=message_line(msg),
                level="INFO" if msg.delivered else "WARN",
            )
        if rec.selection is not None:
            self._log_selection(step, t_s, rec.selection)
        if rec.grants is not None:
            for helper, (power_dbm, rbs) in rec.grants.items():
                self._scalar(f"grants/{helper}/power_dbm", step, t_s, power_dbm)
                self._scalar(f"grants/{helper}/resource_blocks", step, t_s, rbs)
        for name, value in rec.metrics.items():
            self._scalar(f"metrics/{name}", step, t_s, value)
        self._steps_buffered += 1
        if self._steps_buffered >= self.buffer_steps:
            self.flush()

    def log_worker_step(
        self, step: int, t_s: float, worker: str, scalars: dict[str, float]
    ) -> None:
        """A distributed worker's own time series: ``workers/<worker>/<name>`` scalars."""
        if self._stream is None:
            return
        for name, value in scalars.items():
            self._scalar(f"workers/{worker}/{name}", int(step), float(t_s), value)
        self._steps_buffered += 1
        if self._steps_buffered >= self.buffer_steps:
            self.flush()

    def _log_world(self, step: int, t_s: float, rec: StepRecord) -> None:
        """Vehicles, pedestrians and the ego's fused detections in 3D."""
        n = len(rec.vehicle_roles)
        half_yaw = 0.5 * np.asarray(rec.vehicle_yaw_rad, dtype=np.float64).reshape(n)
        quats = np.zeros((n, 4), dtype=np.float32)
        quats[:, 2] = np.sin(half_yaw)
        quats[:, 3] = np.cos(half_yaw)
        colors = np.array(
            [ROLE_COLORS.get(r, ROLE_COLORS["other"]) for r in rec.vehicle_roles], dtype=np.uint8
        ).reshape(n, 3)
        self._row(
            "world/vehicles",
            rr.Boxes3D,
            step,
            t_s,
            n,
            centers=np.asarray(rec.vehicle_centers_m, dtype=np.float32).reshape(n, 3),
            half_sizes=0.5 * np.asarray(rec.vehicle_sizes_m, dtype=np.float32).reshape(n, 3),
            quaternions=quats,
            colors=colors,
            labels=[rec.vehicle_agents.get(i, "") for i in range(n)],
        )
        feet = np.asarray(rec.pedestrian_feet_m, dtype=np.float32).reshape(-1, 3)
        heights = np.asarray(rec.pedestrian_heights_m, dtype=np.float32).reshape(-1)
        centers = feet.copy()
        centers[:, 2] += 0.5 * heights
        half_sizes = np.empty_like(feet)
        half_sizes[:, 0:2] = 0.5 * PEDESTRIAN_WIDTH_M
        half_sizes[:, 2] = 0.5 * heights
        self._row(
            "world/pedestrians",
            rr.Boxes3D,
            step,
            t_s,
            len(feet),
            centers=centers,
            half_sizes=half_sizes,
        )
        xy = np.asarray(rec.fused_bev_xy_m, dtype=np.float32).reshape(-1, 2)
        fused = np.zeros((xy.shape[0], 3), dtype=np.float32)
        fused[:, :2] = xy
        fused[:, 2] = 0.5 * FUSED_BOX_SIZE_M[2]
        self._row(
            "world/fused",
            rr.Boxes3D,
            step,
            t_s,
            len(fused),
            centers=fused,
            half_sizes=np.broadcast_to(0.5 * np.asarray(FUSED_BOX_SIZE_M, np.float32), fused.shape),
            labels=_score_labels(rec.fused_scores),
        )

    def _log_camera(self, step: int, t_s: float, cam: CameraRecord) -> None:
        """Pose, JPEG frame, detector boxes and ground truth of one camera."""
        pose = cam.pose
        self._row(
            camera_entity(cam.agent),
            rr.Transform3D,
            step,
            t_s,
            None,
            translation=np.array([pose.x_m, pose.y_m, pose.z_m], dtype=np.float32),
            mat3x3=rotation_camera_to_world(pose.yaw_rad, pose.pitch_rad).astype(np.float32),
        )
        self._row(
            image_entity(cam.agent),
            rr.EncodedImage,
            step,
            t_s,
            None,
            blob=self._encode_jpeg(cam.agent, cam.image),
            media_type=JPEG_MEDIA_TYPE,
        )
        det = _boxes(cam.detections_xyxy_px)
        truth = _boxes(cam.truth_xyxy_px)
        self._row(
            detections_entity(cam.agent),
            rr.Boxes2D,
            step,
            t_s,
            len(det),
            centers=_centers(det),
            half_sizes=_half_sizes(det),
            labels=_score_labels(cam.detection_scores),
        )
        self._row(
            truth_entity(cam.agent),
            rr.Boxes2D,
            step,
            t_s,
            len(truth),
            centers=_centers(truth),
            half_sizes=_half_sizes(truth),
            labels=[f"#{int(i)}" for i in np.asarray(cam.truth_ids).reshape(-1).tolist()],
        )

    def _encode_jpeg(self, agent: str, image: np.ndarray) -> Future[bytes]:
        """The frame's JPEG bytes, encoded on a worker thread (OpenCV releases the GIL, so it
        overlaps the episode's own work); ``flush`` waits for them in order."""
        if self._jpeg_pool is None:
            self._jpeg_pool = ThreadPoolExecutor(1, thread_name_prefix="mavsim-jpeg")
        return self._jpeg_pool.submit(_jpeg_bytes, agent, image, self._jpeg_params)

    def _log_links(self, step: int, t_s: float, rec: StepRecord) -> None:
        """A line ego -> helper per selected helper, red..green by delivery ratio."""
        centers = np.asarray(rec.vehicle_centers_m, dtype=np.float32).reshape(-1, 3)
        index = {name: i for i, name in rec.vehicle_agents.items()}
        ego_index = next((i for i, r in enumerate(rec.vehicle_roles) if r == "ego"), None)
        if ego_index is None:
            ego_index = index.get(EGO)
        drawn: set[str] = set()
        for helper, ratio in rec.links.items():
            h = index.get(helper)
            if ego_index is None or h is None:
                continue
            drawn.add(helper)
            self._row(
                f"world/links/{helper}",
                rr.LineStrips3D,
                step,
                t_s,
                1,
                strips=[np.stack([centers[ego_index], centers[h]])],
                colors=[link_color(ratio)],
                labels=[f"{ratio:.0%}"],
            )
        # a helper no longer linked loses its line: an empty row clears it
        for helper in sorted(self._links - drawn):
            self._row(
                f"world/links/{helper}",
                rr.LineStrips3D,
                step,
                t_s,
                0,
                strips=[],
                colors=[],
                labels=[],
            )
        self._links = drawn

    def _log_selection(self, step: int, t_s: float, sel: dict[str, Any]) -> None:
        """The decision as one text-log line plus one score series per agent."""
        selected = ", ".join(sel.get("selected", [])) or "none"
        volunteers = ", ".join(sel.get("volunteers", [])) or "none"
        objective = sel.get("objective")
        obj = "n/a" if objective is None else f"{float(objective):.4g}"
        self._row(
            "selection",
            rr.TextLog,
            step,
            t_s,
            None,
            text=f"{sel.get('solver', '?')}: selected [{selected}] of [{volunteers}], "
            f"objective {obj}",
            level="INFO",
        )
        for agent, score in sel.get("scores", {}).items():
            self._scalar(f"selection/scores/{agent}", step, t_s, score)

    # -----------------------------------------------------------------------------------------
    # column buffer
    # -----------------------------------------------------------------------------------------

    def _scalar(self, entity: str, step: int, t_s: float, value: float) -> None:
        self._row(entity, rr.Scalars, step, t_s, None, scalars=float(value))

    def _row(
        self,
        entity: str,
        archetype: type,
        step: int,
        t_s: float,
        instances: int | None,
        **fields: Any,
    ) -> None:
        """Buffer one row of ``entity``; ``instances`` is None for one-value archetypes."""
        rows = self._rows.get(entity)
        if rows is None:
            rows = self._rows[entity] = _Rows(archetype, instances is not None)
            style = _static_style(entity)
            if style is not None and self._stream is not None:
                self._stream.log(entity, style, static=True)
        rows.add(step, t_s, instances, fields)

    def flush(self) -> None:
        """Send every buffered row to the sinks (one ``send_columns`` per entity)."""
        stream = self._stream
        if stream is None:
            return
        indexes: dict[tuple[tuple[int, ...], tuple[float, ...]], list[rr.TimeColumn]] = {}
        for entity, rows in self._rows.items():
            if rows.steps:
                # most entities have a row every step: their time columns are built once
                key = (tuple(rows.steps), tuple(rows.times_s))
                index = indexes.get(key)
                if index is None:
                    index = indexes[key] = rows.indexes()
                stream.send_columns(entity, indexes=index, columns=rows.columns())
                rows.clear()
        self._steps_buffered = 0
        stream.flush()  # on disk now: a killed process keeps every step sent so far

    # -----------------------------------------------------------------------------------------
    # lifecycle
    # -----------------------------------------------------------------------------------------

    def close(self) -> None:
        """Flush everything and close the file (its footer is written); safe to call twice."""
        stream = self._stream
        if stream is None:
            return
        try:
            self.flush()  # may raise: a frame's JPEG encode failed, or Ctrl-C while waiting
        finally:
            # the footer and the pool whatever happened above: the steps flushed stay readable
            self._stream = None
            stream.flush()
            stream.disconnect()
            if self._jpeg_pool is not None:
                self._jpeg_pool.shutdown(cancel_futures=True)
                self._jpeg_pool = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _as_xyz(polyline_m: np.ndarray) -> np.ndarray:
    """(m, 2) or (m, 3) -> (m, 3) float32, z = 0 where missing."""
    p = np.asarray(polyline_m, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"road polyline must be (m, 2) or (m, 3), got {p.shape}")
    if p.shape[1] == 3:
        return p
    out = np.zeros((p.shape[0], 3), dtype=np.float32)
    out[:, :2] = p
    return out


def _jpeg_bytes(agent: str, image: np.ndarray, params: list[int]) -> bytes:
    """An RGB frame as JPEG bytes."""
    bgr = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
    ok, jpeg = cv2.imencode(".jpg", bgr, params)
    if not ok:
        raise RuntimeError(f"JPEG encoding failed for {agent}'s frame")
    return jpeg.tobytes()


def _boxes(xyxy_px: np.ndarray) -> np.ndarray:
    """(k, 4) float32 boxes; an empty array clears the previous step's boxes."""
    return np.asarray(xyxy_px, dtype=np.float32).reshape(-1, 4)


def _score_labels(scores: np.ndarray) -> list[str]:
    return [f"{s:.2f}" for s in np.asarray(scores, dtype=np.float64).reshape(-1).tolist()]


def _scene_markdown(scene_name: str, seed: int, agents: list[str], meta: dict[str, Any]) -> str:
    lines = [f"# {scene_name}", "", f"- seed: {seed}", f"- agents: {', '.join(agents)}"]
    lines += [f"- {key}: {value}" for key, value in meta.items()]
    return "\n".join(lines) + "\n"


def _validate(rec: StepRecord) -> None:
    """Fail at ``log_step``, before anything is buffered, when per-box arrays disagree in length.

    Raises:
        ValueError: Naming the step, the camera and the arrays.
    """
    for cam in rec.cameras:
        where = f"step {rec.step}, {cam.agent}'s camera"
        _check_count(cam.detection_scores, cam.detections_xyxy_px, "detection_scores", where)
        _check_count(cam.truth_ids, cam.truth_xyxy_px, "truth_ids", where)
    where = f"step {rec.step}"
    _check_count(rec.fused_scores, rec.fused_ego_image_xyxy_px, "fused_scores", where)
    _check_count(rec.fused_scores, rec.fused_bev_xy_m, "fused_scores", where)


def _check_count(values: np.ndarray, rows: np.ndarray, what: str, where: str) -> None:
    n = int(np.asarray(values).reshape(-1).shape[0])
    expected = int(np.asarray(rows).shape[0]) if np.asarray(rows).size else 0
    if n != expected:
        raise ValueError(f"{where}: {what} has {n} values for {expected} boxes")


def _centers(xyxy_px: np.ndarray) -> np.ndarray:
    return 0.5 * (xyxy_px[:, 0:2] + xyxy_px[:, 2:4])


def _half_sizes(xyxy_px: np.ndarray) -> np.ndarray:
    return 0.5 * (xyxy_px[:, 2:4] - xyxy_px[:, 0:2])


def _static_style(entity: str) -> Any | None:
    """Colours and radii that never change, logged once (static) when an entity first appears."""
    if entity.endswith("/image/detections"):
        return rr.Boxes2D.from_fields(colors=[DETECTION_COLOR])
    if entity.endswith("/image/truth"):
        return rr.Boxes2D.from_fields(colors=[TRUTH_COLOR])
    if entity == "ego/fused/image":
        return rr.Boxes2D.from_fields(colors=[FUSED_COLOR])
    if entity == "world/pedestrians":
        return rr.Boxes3D.from_fields(colors=[PEDESTRIAN_COLOR])
    if entity == "world/fused":
        return rr.Boxes3D.from_fields(colors=[FUSED_COLOR])
    if entity.startswith("world/links/"):
        return rr.LineStrips3D.from_fields(radii=[LINK_RADIUS_M])
    return None


class _Rows:
    """One entity's buffered rows, sent as one ``send_columns`` call.

    Ragged archetypes (boxes, strips) keep per-row instance arrays and partition them by row
    lengths; one-value archetypes (scalars, transforms, images, text) keep one value per row.
    """

    def __init__(self, archetype: type, ragged: bool) -> None:
        self.archetype = archetype
        self.ragged = ragged
        self.steps: list[int] = []
        self.times_s: list[float] = []
        self.lengths: list[int] = []
        self.fields: dict[str, list[Any]] = {}

    def add(self, step: int, t_s: float, instances: int | None, fields: dict[str, Any]) -> None:
        if not self.steps:
            self.fields = {name: [] for name in fields}
        elif fields.keys() != self.fields.keys():
            # a row with other fields than the buffered ones: start a new batch
            raise ValueError(f"fields {sorted(fields)} differ from {sorted(self.fields)}")
        self.steps.append(step)
        self.times_s.append(t_s)
        self.lengths.append(0 if instances is None else instances)
        for name, value in fields.items():
            self.fields[name].append(value)

    def indexes(self) -> list[rr.TimeColumn]:
        return [
            rr.TimeColumn(STEP_TIMELINE, sequence=np.asarray(self.steps, dtype=np.int64)),
            rr.TimeColumn(TIME_TIMELINE, duration=np.asarray(self.times_s, dtype=np.float64)),
        ]

    def columns(self) -> Any:
        if not self.ragged:
            cols = {name: _stack(values) for name, values in self.fields.items()}
            return self.archetype.columns(**cols)
        cols = {name: _concat(values) for name, values in self.fields.items()}
        return self.archetype.columns(**cols).partition(self.lengths)

    def clear(self) -> None:
        self.steps, self.times_s, self.lengths = [], [], []
        self.fields = {name: [] for name in self.fields}


def _stack(values: list[Any]) -> Any:
    """One value per row -> one column (numpy stacked; strings and bytes as lists; a pending
    JPEG is waited for)."""
    if isinstance(values[0], Future):
        return [v.result() for v in values]
    if isinstance(values[0], np.ndarray):
        return np.stack(values)
    if isinstance(values[0], float | int):
        return np.asarray(values, dtype=np.float64)
    return values


def _concat(values: list[Any]) -> Any:
    """Per-row instance batches -> one flat batch (numpy concatenated; lists joined)."""
    if isinstance(values[0], np.ndarray):
        return np.concatenate(values)
    return [v for row in values for v in row]
