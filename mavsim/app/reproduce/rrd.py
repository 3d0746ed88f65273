"""A Rerun recording of the reproduction: the PNG figures, the tables, and the curves as
scalar series (one timeline per x axis, indexed by the sweep position)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import rerun as rr

from mavsim.app.reproduce.tasks import ALLOCATION_SOLVERS


def _scalar(stream: rr.RecordingStream, timeline: str, entity: str, xs: list, blocks: list):
    for i, (_x, b) in enumerate(zip(xs, blocks, strict=True)):
        if b.get("mean") is None:
            continue
        stream.set_time(timeline, sequence=i)
        stream.log(entity, rr.Scalars(float(b["mean"])))
        if b.get("ci95") is not None:
            stream.log(f"{entity}/lo", rr.Scalars(float(b["mean"] - b["ci95"])))
            stream.log(f"{entity}/hi", rr.Scalars(float(b["mean"] + b["ci95"])))


def write_rrd(path: Path, tables: dict[str, Any], figures: list[Path], report_md: str) -> Path:
    """Write ``path`` (an .rrd file) and return it.

    Args:
        path: output file.
        tables: the reproduction's tables (``mavsim.app.reproduce.aggregate.build_tables``).
        figures: PNG files, logged as encoded images under ``figures/<name>``.
        report_md: a markdown summary, logged as a text document.
    """
    stream = rr.RecordingStream("mavsim_reproduce", make_default=False, make_thread_default=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    stream.set_sinks(rr.FileSink(str(path)))
    stream.log("report", rr.TextDocument(report_md, media_type="text/markdown"), static=True)
    for png in figures:
        stream.log(f"figures/{png.stem}", rr.EncodedImage(path=png), static=True)
    sel = tables.get("selection") or {}
    for label, m in (sel.get("methods") or {}).items():
        for key, blocks in m.items():
            _scalar(stream, "M_index", f"selection/{key}/{label}", sel["M"], blocks)
    snap = tables.get("snapshot") or {}
    if snap:
        _scalar(stream, "T_index", "snapshot/regret", snap["intervals_s"], snap["regret"])
    for comb, c in (tables.get("allocation") or {}).items():
        for sweep in ("w_T", "P_T_mw", "M"):
            for s in ALLOCATION_SOLVERS:
                for key in ("throughput_bps", "energy_j", "bits_per_joule"):
                    _scalar(
                        stream,
                        f"{sweep}_index",
                        f"allocation/{comb}/{sweep}/{key}/{s}",
                        c[sweep]["values"],
                        c[sweep][s][key],
                    )
    pdr = tables.get("pdr") or {}
    for key, blocks in (pdr.get("monte_carlo") or {}).items():
        _scalar(stream, "distance_index", f"pdr/monte_carlo/{key}", pdr["distance_m"], blocks)
    stream.flush()
    stream.disconnect()
    return path
