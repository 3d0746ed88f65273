"""``mavsim reproduce``: run the plan over a process pool and write figures, tables, .rrd."""

from __future__ import annotations

import csv
import json
import os
import platform
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from mavsim.errors import UserError

if TYPE_CHECKING:
    from mavsim.app.reproduce.plan import Plan

DEFAULT_OUT = Path("recordings/reproduce")
REPORT_NAMES = {"energy_j": "energy per delivered packet"}
"""Table keys as report.md names them (``energy_j`` holds J; the report shows it in mJ)."""


def _csv_rows(tables: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """Flat CSV rows per table: one row per (row, column, metric) with mean, ci95, n."""

    def rec(table: str, row: str, col: str, metric: str, b: dict[str, Any]) -> dict[str, Any]:
        return {
            "table": table,
            "row": row,
            "column": col,
            "metric": metric,
            "mean": b.get("mean"),
            "ci95": b.get("ci95"),
            "n": b["n"],
            "median": b.get("median"),
            "lo": b.get("lo"),
            "hi": b.get("hi"),
        }

    out: dict[str, list[dict[str, Any]]] = {}
    t1 = tables["table1"]
    out["table1"] = [
        rec("table1", c, "", m, b) for c, ms in t1.get("columns", {}).items() for m, b in ms.items()
    ]
    for name in ("table2", "table2_scene", "objective"):
        t = tables[name]
        rows = [rec(name, "ego alone", "", m, b) for m, b in t.get("ego_only", {}).items()]
        for p, ms in t.get("policies", {}).items():
            rows += [rec(name, p, "", m, b) for m, b in ms.items()]
            rows.append(rec(name, p, "", "pdr", t["pdr"][p]))
            rows.append(rec(name, p, "", "f1_gain_vs_ego", t["f1_gain_vs_ego"][p]))
            rows.append(rec(name, p, "", "helpers_delivering", t["helpers_delivering"][p]))
            rows.append(rec(name, p, "", "granted_delivery", t["granted_delivery"][p]))
        out[name] = rows
    sel = tables["selection"]
    out["selection"] = [
        rec("selection", label, f"M={m}", key, blocks[j])
        for label, d in sel.get("methods", {}).items()
        for key, blocks in d.items()
        for j, m in enumerate(sel["M"])
    ]
    snap = tables["snapshot"]
    out["snapshot"] = [
        rec("snapshot", key, f"T={t}s", key, snap[key][j])
        for key in ("regret", "differs", "regret_paper")
        for j, t in enumerate(snap.get("intervals_s", []))
    ]
    out["solvers"] = [
        rec("solvers", r["solver"], f"N={r['N']}", k, r[k])
        for r in tables["solvers"]["rows"]
        for k in ("gap_mean", "share_optimal", "time_ms_p50")
    ]
    out["allocation"] = [
        rec(f"allocation_{comb}", s, f"{sweep}={x}", key, c[sweep][s][key][j])
        for comb, c in tables["allocation"].items()
        for sweep in ("w_T", "P_T_mw", "M")
        for s in ("paper", "uniform", "random")
        for key in (
            "throughput_bps",
            "energy_j",
            "bits_per_joule",
            "energy_j_median",
            "bits_per_joule_median",
        )
        if key in c[sweep][s]
        for j, x in enumerate(c[sweep]["values"])
    ]
    pdr = tables["pdr"]
    out["pdr"] = [
        rec("pdr", key, f"d={d:g}m", key, pdr["monte_carlo"][key][j])
        for key in (pdr.get("monte_carlo") or {})
        for j, d in enumerate(pdr["distance_m"])
    ]
    return out


def write_tables(tables: dict[str, Any], out: Path) -> list[Path]:
    """``tables.json`` and one CSV per table into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "tables.json"]
    paths[0].write_text(json.dumps(tables, indent=1))
    for name, rows in _csv_rows(tables).items():
        p = out / f"{name}.csv"
        with p.open("w", newline="") as fh:
            cols = ["table", "row", "column", "metric", "mean", "ci95", "n", "median", "lo", "hi"]
            w = csv.DictWriter(fh, cols)
            w.writeheader()
            w.writerows(rows)
        paths.append(p)
    return paths


def _paper(p: dict[str, Any] | None) -> str:
    return "-" if p is None else f"{p['iou']} / {p['recall']} / {p['f1']}"


def report_markdown(tables: dict[str, Any], meta: dict[str, Any], full: bool = True) -> str:
    """Every table as markdown, mean ± 95 % CI (also logged to the .rrd).

    Args:
        tables: ``build_tables`` output.
        meta: the run's metadata (plan, wall_s, workers).
        full: False stops after the episode tables (Table 1, Table 2, objectives).
    """
    from mavsim.app.reproduce.stats import BOOTSTRAP_METHOD, CI_METHOD, fmt_ci, fmt_median

    lines = [
        f"# mavsim reproduce ({meta['plan']})",
        "",
        f"{CI_METHOD}; allocation energies also as {BOOTSTRAP_METHOD}; "
        f"wall {meta['wall_s']:.0f} s on {meta['workers']} workers.",
        "",
        "| Table 1 | IoU (TP) | IoU over truths | best IoU (IoU_s) | recall | F1 | "
        "paper IoU / recall / F1 |",
        "|---|---|---|---|---|---|---|",
    ]
    t1 = tables["table1"]
    for c, ms in t1.get("columns", {}).items():
        lines.append(
            f"| {c} | {fmt_ci(ms['iou'])} | {fmt_ci(ms['iou_over_truth'])} | "
            f"{fmt_ci(ms['best_iou'])} | {fmt_ci(ms['recall'])} | {fmt_ci(ms['f1'])} | "
            f"{_paper(t1['paper'].get(c))} |"
        )
    titles = {
        "table2": "table2 (default scene)",
        "table2_scene": "table2 (table2 scene)",
        "objective": "objective",
    }
    for name in ("table2", "table2_scene", "objective"):
        t = tables[name]
        if not t.get("seeds"):
            continue
        lines += [
            "",
            f"| {titles[name]} | ego IoU (TP) | IoU over truths | IoU_s | recall | F1 | "
            "F1 gain vs ego | PDR | helpers delivering | granted delivery | paper |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        e = t["ego_only"]
        lines.append(
            f"| ego alone | {fmt_ci(e['iou'])} | {fmt_ci(e['iou_over_truth'])} | "
            f"{fmt_ci(e['best_iou'])} | {fmt_ci(e['recall'])} | {fmt_ci(e['f1'])} | - | - | - | - "
            "| - |"
        )
        for p, ms in t["policies"].items():
            lines.append(
                f"| {p} | {fmt_ci(ms['iou'])} | {fmt_ci(ms['iou_over_truth'])} | "
                f"{fmt_ci(ms['best_iou'])} | {fmt_ci(ms['recall'])} | {fmt_ci(ms['f1'])} | "
                f"{fmt_ci(t['f1_gain_vs_ego'][p])} | {fmt_ci(t['pdr'][p])} | "
                f"{fmt_ci(t['helpers_delivering'][p], '.1f')} | "
                f"{fmt_ci(t['granted_delivery'][p])} | "
                f"{_paper(t.get('paper', {}).get(p))} |"
            )
        comp = t.get("comparisons", {})
        if comp:
            lines += [
                "",
                f"| {titles[name]}: paired F1 difference | mean ± 95 % CI | p | p (Holm) |",
                "|---|---|---|---|",
            ]
            for k, v in comp.items():
                p_raw = "-" if v["p"] is None else f"{v['p']:.3g}"
                p_adj = "-" if v["p_holm"] is None else f"{v['p_holm']:.3g}"
                lines.append(f"| {k} | {fmt_ci(v)} | {p_raw} | {p_adj} |")
    if not full:
        return "\n".join(lines) + "\n"
    sel = tables["selection"]
    if sel:
        for key, spec in (
            ("objective_normalized", ".2f"),
            ("avg_distance_m", ".0f"),
            ("total_distance_m", ".0f"),
            ("contiguous_range_m", ".0f"),
            ("avg_range_m", ".0f"),
            ("coverage_m", ".0f"),
        ):
            lines += [
                "",
                f"| {key} vs M | " + " | ".join(f"M = {m}" for m in sel["M"]) + " |",
                "|---|" + "---|" * len(sel["M"]),
            ]
            for label, d in sel["methods"].items():
                lines.append(f"| {label} | " + " | ".join(fmt_ci(b, spec) for b in d[key]) + " |")
    snap = tables["snapshot"]
    if snap:
        lines += [
            "",
            "| snapshot vs interval | "
            + " | ".join(f"T = {t:g} s" for t in snap["intervals_s"])
            + " |",
            "|---|" + "---|" * len(snap["intervals_s"]),
        ]
        for key in ("regret", "regret_paper", "differs"):
            lines.append(f"| {key} | " + " | ".join(fmt_ci(b) for b in snap[key]) + " |")
    sol = tables["solvers"]
    if sol["rows"]:
        lines += ["", "| solver | N | mean gap | share optimal | p50 ms |", "|---|---|---|---|---|"]
        for r in sol["rows"]:
            lines.append(
                f"| {r['solver']} | {r['N']} | {fmt_ci(r['gap_mean'], '.4f')} | "
                f"{fmt_ci(r['share_optimal'], '.2f')} | {fmt_ci(r['time_ms_p50'], '.3f')} |"
            )
    for comb, c in tables["allocation"].items():
        for sweep, key, scale, unit in (
            ("w_T", "throughput_bps", 1e-6, "Mbit/s"),
            ("P_T_mw", "throughput_bps", 1e-6, "Mbit/s"),
            ("M", "throughput_bps", 1e-6, "Mbit/s"),
            ("M", "energy_j", 1e3, "mJ"),
            ("M", "bits_per_joule", 1e-6, "Mbit/J"),
        ):
            xs = c[sweep]["values"]
            lines += [
                "",
                f"| {comb}: {REPORT_NAMES.get(key, key)} ({unit}) vs {sweep} | "
                + " | ".join(str(x) for x in xs)
                + " |",
                "|---|" + "---|" * len(xs),
            ]
            for s in ("paper", "uniform", "random"):
                cells = []
                for b in c[sweep][s][key]:
                    sb = {
                        "mean": None if b["mean"] is None else b["mean"] * scale,
                        "ci95": None if b["ci95"] is None else b["ci95"] * scale,
                    }
                    cells.append(fmt_ci(sb, ".4g"))
                lines.append(f"| {s} (mean ± t) | " + " | ".join(cells) + " |")
                if f"{key}_median" in c[sweep][s]:
                    cells = [
                        fmt_median(
                            {
                                k: None if m[k] is None else m[k] * scale
                                for k in ("median", "lo", "hi")
                            },
                            ".4g",
                        )
                        for m in c[sweep][s][f"{key}_median"]
                    ]
                    lines.append(f"| {s} (median [95 % bootstrap]) | " + " | ".join(cells) + " |")
    pdr = tables["pdr"]
    if pdr:
        d = pdr["distance_m"]
        pick = [j for j, x in enumerate(d) if x in (50.0, 100.0, 200.0, 300.0, 400.0, 500.0)]
        an = pdr["analytic"]
        lines += [
            "",
            "| SPS Monte Carlo (model) | " + " | ".join(f"{d[j]:g} m" for j in pick) + " |",
            "|---|" + "---|" * len(pick),
        ]
        for key in ("pdr", "half_duplex", "sensing", "propagation", "collision"):
            cells = []
            for j in pick:
                k = int(
                    min(range(len(an["distance_m"])), key=lambda i: abs(an["distance_m"][i] - d[j]))
                )
                cells.append(f"{fmt_ci(pdr['monte_carlo'][key][j])} ({an[key][k]:.3f})")
            lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def run_reproduction(
    plan: Plan,
    out: Path,
    workers: int | None = None,
    console: Console | None = None,
    engine: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Run ``plan`` on ``engine`` (``local`` or ``ray``, ``mavsim.app.engines``), write every
    output into ``out``; returns the run's metadata."""
    from mavsim.app.reproduce.aggregate import build_tables
    from mavsim.app.reproduce.plan import run_tasks as _run_tasks
    from mavsim.app.reproduce.plan import tasks_for
    from mavsim.app.reproduce.stats import BOOTSTRAP_METHOD, CI_METHOD

    console = console or Console(stderr=True)
    tasks = tasks_for(plan)
    t0 = time.perf_counter()
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(tasks)))
    if engine == "ray" and workers is None:
        n_workers = 0  # every CPU of the Ray cluster
    wall_by_kind: dict[str, float] = {}
    with Progress(
        TextColumn("[bold]reproduce[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    ) as progress:
        bar = progress.add_task(plan.name, total=len(tasks))

        def done(r: dict[str, Any]) -> None:
            t = r["task"]
            key = t["kind"] if t["kind"] != "episode" else f"episode/{t['group']}"
            wall_by_kind[key] = wall_by_kind.get(key, 0.0) + r["wall_s"]
            progress.update(bar, advance=1, description=f"{plan.name}: {key}")

        results = _run_tasks(tasks, n_workers or None, done, engine=engine, address=address)
    wall = time.perf_counter() - t0
    tables = build_tables(results, plan.sps_tx_power_dbm)
    meta = {
        "plan": plan.name,
        "plan_settings": plan.to_json(),
        "tasks": len(tasks),
        "workers": n_workers or "ray cluster",
        "engine": engine,
        "wall_s": wall,
        "task_cpu_s_by_kind": {k: round(v, 1) for k, v in sorted(wall_by_kind.items())},
        "ci_method": CI_METHOD,
        "bootstrap_method": BOOTSTRAP_METHOD,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
    }
    tables["meta"] = meta
    out.mkdir(parents=True, exist_ok=True)
    from mavsim.app.reproduce.figures import write_figures  # matplotlib: only when reproducing
    from mavsim.app.reproduce.rrd import write_rrd

    figures = write_figures(tables, out)
    files = write_tables(tables, out)
    (out / "results.json").write_text(json.dumps(results))
    md = report_markdown(tables, meta)
    (out / "report.md").write_text(md)
    rrd = write_rrd(out / "reproduce.rrd", tables, figures, md)
    meta["files"] = [str(p) for p in (*figures, *files, out / "report.md", rrd)]
    return meta


def reproduce_command(
    quick: Annotated[
        bool, typer.Option("--quick", help="Few seeds and short episodes (<= 10 min on 2 cores).")
    ] = False,
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = DEFAULT_OUT,
    seeds: Annotated[
        int | None,
        typer.Option("--seeds", help="Seeds per episode group (default: the plan's)."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option("--workers", help="Worker processes (default: all cores / Ray CPUs)."),
    ] = None,
    engine: Annotated[
        str, typer.Option("--engine", help="Where tasks run: local (process pool) or ray.")
    ] = "local",
    address: Annotated[
        str | None,
        typer.Option(
            "--address", help="Ray cluster: auto or HOST:PORT (default: a private loopback one)."
        ),
    ] = None,
) -> None:
    """Reproduce the paper's tables and figures: Monte Carlo over seeds, 95 % t CIs."""
    from mavsim.app.reproduce.plan import build_plan

    if seeds is not None and not 2 <= seeds <= 10_000:
        raise UserError(f"--seeds {seeds}: must be between 2 and 10000 (a CI needs two)")
    if workers is not None and not 1 <= workers <= 512:
        raise UserError(f"--workers {workers}: must be between 1 and 512")
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    from mavsim.app.engines import check_engine

    check_engine(engine, address)
    console = Console(stderr=True)
    meta = run_reproduction(build_plan(quick, seeds), out, workers, console, engine, address)
    console.print(
        f"reproduce ({meta['plan']}): {meta['tasks']} tasks on {meta['workers']} workers "
        f"({engine}) in "
        f"{meta['wall_s']:.0f} s -> {out}"
    )
    tables = json.loads((out / "tables.json").read_text())
    typer.echo(report_markdown(tables, meta, full=False))
    typer.echo(f"every table: {out / 'report.md'}")
