"""The sweep's files: an append-only log of finished cells (what makes it resumable) and the
tidy results table (one row per episode) as Parquet and CSV.

``cells.jsonl`` gets one JSON line per finished cell, written and flushed as it finishes, so an
interrupted sweep loses at most the cells in flight. A re-run reads it and skips every cell
whose key finished ``ok``; a cell that failed is run again.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

LOG_NAME = "cells.jsonl"
MAX_LINE_CHARS = 50_000_000
META_COLUMNS = ("cell", "status", "error", "wall_s")
STATUS_OK = "ok"
STATUS_ERROR = "error"


def read_log(out: Path) -> dict[str, dict[str, Any]]:
    """The last record per cell key in ``out/cells.jsonl`` (a torn last line is skipped)."""
    path = out / LOG_NAME
    records: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return records
    with path.open(encoding="utf-8") as fh:
        for line in fh:
            if len(line) > MAX_LINE_CHARS:
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut short by an interrupted run
            if isinstance(rec, dict) and isinstance(rec.get("cell"), str):
                records[rec["cell"]] = rec
    return records


class CellLog:
    """Appends one record per finished cell to ``out/cells.jsonl``."""

    def __init__(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self._fh = (out / LOG_NAME).open("a", encoding="utf-8")

    def append(self, record: dict[str, Any]) -> None:
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts -> ``a.b.c`` columns; lists become JSON text (one cell, one value)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, f"{name}."))
        elif isinstance(v, (list, tuple)):
            out[name] = json.dumps(v, separators=(",", ":"))
        elif isinstance(v, float) and not math.isfinite(v):
            out[name] = None
        else:
            out[name] = v
    return out


def table_rows(
    records: list[dict[str, Any]], coord_names: list[str]
) -> tuple[list[str], list[dict[str, Any]]]:
    """Columns and rows of the results table: the grid's coordinates, the cell's key, status,
    error and wall time, then every summary metric flattened (``cooperative.f1``...)."""
    rows: list[dict[str, Any]] = []
    metric_cols: dict[str, None] = {}
    for rec in records:
        row = {c: rec["coords"].get(c) for c in coord_names}
        row.update({m: rec.get(m) for m in META_COLUMNS})
        flat = flatten(rec.get("summary") or {})
        for k in ("seed", "policy"):  # already coordinates
            flat.pop(k, None)
        for k in flat:
            if k in row:  # a --set key equal to a summary key: keep the coordinate
                continue
            metric_cols.setdefault(k, None)
            row[k] = flat[k]
        rows.append(row)
    columns = [*coord_names, *META_COLUMNS, *metric_cols]
    return columns, rows


def _arrow_column(values: list[Any]) -> Any:
    """One pyarrow array; a column mixing kinds (a --set axis of numbers and text) as text."""
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([None if v is None else json.dumps(v) for v in values], pa.string())


def write_table(out: Path, stem: str, columns: list[str], rows: list[dict[str, Any]]) -> list[Path]:
    """``out/STEM.parquet`` and ``out/STEM.csv`` (same columns, same row order)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out.mkdir(parents=True, exist_ok=True)
    table = pa.table({c: _arrow_column([r.get(c) for r in rows]) for c in columns})
    pq_path = out / f"{stem}.parquet"
    pq.write_table(table, pq_path)
    csv_path = out / f"{stem}.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return [pq_path, csv_path]
