"""Read an episode recording back: what is in an ``.rrd``, per agent, step and metric.

Uses Rerun's own reader: ``rerun.chunk.RrdReader`` loads the file into a ``ChunkStore``, whose
``reader(index=...)`` is a DataFusion dataframe with one row per ``step`` value (the same table
``rr.server.Server(datasets=...)`` serves; this needs the ``rerun-sdk[catalog]`` extra).
Per-entity row counts come from the chunks themselves, because the dataframe keeps one row per
index value (several messages logged at one step are one dataframe row but several rows).
"""

from __future__ import annotations

import math
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavsim.errors import UserError

STEP_INDEX = "step"
IMAGE_SUFFIX = "/camera/image"
DETECTIONS_SUFFIX = "/camera/image/detections"
METRICS_PREFIX = "/metrics/"
SCALARS_SUFFIX = ":Scalars:scalars"


@dataclass(frozen=True)
class MetricSummary:
    """One metric's time series, reduced.

    Attributes:
        last: Value at the last step that has one.
        mean: Mean over the steps that have one.
        count: Number of steps with a value.
    """

    last: float
    mean: float
    count: int


@dataclass(frozen=True)
class RecordingSummary:
    """What one ``.rrd`` holds.

    Attributes:
        path: The file read.
        recording_id: Rerun recording id.
        application_id: Rerun application id.
        agents: Agents with a camera image entity (``vehicles/<agent>/camera/image``), sorted.
        steps: Number of distinct ``step`` values over all entities.
        first_step: Smallest step, None when nothing is on the ``step`` timeline.
        last_step: Largest step, None when nothing is on the ``step`` timeline.
        entity_rows: Entity path (as Rerun writes it, ``/world/vehicles``) -> rows logged,
            static rows included.
        image_steps: Agent -> the steps that have an image.
        detection_steps: Agent -> the steps that have a detections row (possibly no boxes).
        metrics: Metric name (``ego_only/recall``) -> its summary.
        blueprints: Number of blueprint stores in the file.
    """

    path: Path
    recording_id: str
    application_id: str
    agents: tuple[str, ...]
    steps: int
    first_step: int | None
    last_step: int | None
    entity_rows: dict[str, int] = field(default_factory=dict)
    image_steps: dict[str, tuple[int, ...]] = field(default_factory=dict)
    detection_steps: dict[str, tuple[int, ...]] = field(default_factory=dict)
    metrics: dict[str, MetricSummary] = field(default_factory=dict)
    blueprints: int = 0

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (steps as lists, metrics as ``{"last", "mean", "count"}``)."""
        return {
            "path": str(self.path),
            "recording_id": self.recording_id,
            "application_id": self.application_id,
            "agents": list(self.agents),
            "steps": self.steps,
            "first_step": self.first_step,
            "last_step": self.last_step,
            "entity_rows": dict(self.entity_rows),
            "image_steps": {a: list(s) for a, s in self.image_steps.items()},
            "detection_steps": {a: list(s) for a, s in self.detection_steps.items()},
            "metrics": {
                name: {"last": m.last, "mean": m.mean, "count": m.count}
                for name, m in self.metrics.items()
            },
            "blueprints": self.blueprints,
        }


def read_recording(path: Path | str, *, allow_truncated: bool = False) -> RecordingSummary:
    """Summarise the first recording store of an ``.rrd``.

    Args:
        path: The ``.rrd`` file.
        allow_truncated: Read a file without footer (a writer that crashed or is still
            writing) up to its last complete message instead of failing.

    Returns:
        The summary.

    Raises:
        UserError: The file is missing, not an RRD, truncated (unless allowed) or holds no
            recording; the message is one line naming the path.
    """
    import rerun_bindings
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such file")
    if not path.is_file():
        raise UserError(f"{path}: not a file")
    try:
        has_footer = rerun_bindings.check_for_rrd_footer(str(path))
    except (OSError, RuntimeError) as exc:
        raise UserError(f"{path}: cannot read: {_one_line(exc)}") from None
    if not has_footer and not allow_truncated:
        _raise_unreadable(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader = RrdReader(path)
            recordings = reader.recordings()
            blueprints = len(reader.blueprints())
            if not recordings:
                raise UserError(f"{path}: holds no recording (only {blueprints} blueprint(s))")
            entry = recordings[0]
            store = reader.stream(store=entry).collect()
    except UserError:
        raise
    except (OSError, RuntimeError, ValueError) as exc:
        raise UserError(f"{path}: not a readable .rrd file: {_one_line(exc)}") from None

    entity_rows, steps = _chunk_counts(store)
    entities = sorted(entity_rows)
    agents = tuple(
        sorted(
            e[len("/vehicles/") : -len(IMAGE_SUFFIX)]
            for e in entities
            if e.startswith("/vehicles/") and e.endswith(IMAGE_SUFFIX)
        )
    )
    index_names = {c.name for c in store.schema().index_columns()}
    image_steps: dict[str, tuple[int, ...]] = {}
    detection_steps: dict[str, tuple[int, ...]] = {}
    metrics: dict[str, MetricSummary] = {}
    if STEP_INDEX in index_names:
        try:
            from datafusion import col
        except ImportError:
            raise UserError(
                f"{path}: reading recordings needs the catalog extra of rerun-sdk "
                "(pip install 'rerun-sdk[catalog]')"
            ) from None
        df = store.reader(
            index=STEP_INDEX,
            contents=["/vehicles/**", "/metrics/**"],
            include_semantically_empty_columns=True,
        )
        available = set(df.schema().names)
        image_col = {a: f"/vehicles/{a}{IMAGE_SUFFIX}:EncodedImage:blob" for a in agents}
        det_col = {a: f"/vehicles/{a}{DETECTIONS_SUFFIX}:Boxes2D:centers" for a in agents}
        metric_cols = [
            c for c in available if c.startswith(METRICS_PREFIX) and c.endswith(SCALARS_SUFFIX)
        ]
        wanted = [*image_col.values(), *det_col.values(), *sorted(metric_cols)]
        table = df.select(
            col(STEP_INDEX), *(col(c) for c in dict.fromkeys(wanted) if c in available)
        ).to_arrow_table()
        step_values = table.column(STEP_INDEX).to_pylist()
        columns = set(table.column_names)
        for agent in agents:
            image_steps[agent] = _steps_with(table, columns, image_col[agent], step_values)
            detection_steps[agent] = _steps_with(table, columns, det_col[agent], step_values)
        metrics = _metric_summaries(table, step_values)
    return RecordingSummary(
        path=path,
        recording_id=str(entry.recording_id),
        application_id=str(entry.application_id),
        agents=agents,
        steps=len(steps),
        first_step=min(steps) if steps else None,
        last_step=max(steps) if steps else None,
        entity_rows={e: entity_rows[e] for e in entities},
        image_steps=image_steps,
        detection_steps=detection_steps,
        metrics=metrics,
        blueprints=blueprints,
    )


def _raise_unreadable(path: Path) -> None:
    """A file without footer: say whether it is no RRD at all or a truncated one."""
    with path.open("rb") as f:
        head = f.read(4)
    if head[:3] != b"RRF":
        raise UserError(f"{path}: not an .rrd file (no RRD header)")
    raise UserError(
        f"{path}: truncated .rrd (no footer: its writer crashed or is still writing); "
        "`rerun rrd verify` says more"
    )


def _chunk_counts(store: Any) -> tuple[Counter[str], set[int]]:
    """Rows per entity (properties left out) and every ``step`` value, from the chunks."""
    rows: Counter[str] = Counter()
    steps: set[int] = set()
    for chunk in store.stream():
        entity = chunk.entity_path
        if entity.startswith("/__"):
            continue
        rows[entity] += chunk.num_rows
        if not chunk.is_static and STEP_INDEX in chunk.timeline_names:
            steps.update(chunk.to_record_batch().column(STEP_INDEX).to_pylist())
    return rows, steps


def _steps_with(
    table: Any, columns: set[str], column: str, step_values: list[int]
) -> tuple[int, ...]:
    """The steps at which ``column`` has a value (an empty list counts: a row was logged)."""
    if column not in columns:
        return ()
    values = table.column(column).to_pylist()
    return tuple(sorted(s for s, v in zip(step_values, values, strict=True) if v is not None))


def _metric_summaries(table: Any, step_values: list[int]) -> dict[str, MetricSummary]:
    """``/metrics/<name>:Scalars:scalars`` columns -> last and mean per metric."""
    out: dict[str, MetricSummary] = {}
    suffix = SCALARS_SUFFIX
    order = sorted(range(len(step_values)), key=lambda i: step_values[i])
    for column in sorted(table.column_names):
        if not (column.startswith(METRICS_PREFIX) and column.endswith(suffix)):
            continue
        values = table.column(column).to_pylist()
        series = [float(values[i][0]) for i in order if values[i]]
        if series:
            name = column[len(METRICS_PREFIX) : -len(suffix)]
            out[name] = MetricSummary(
                last=series[-1], mean=math.fsum(series) / len(series), count=len(series)
            )
    return out


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())
