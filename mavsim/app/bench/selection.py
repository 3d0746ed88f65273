"""``mavsim bench selection``: every selection solver against the certified optimum.

A composition-root module (imports ``agents.selection``); register it on the bench app.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
import warnings
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from mavsim.errors import UserError

SIZES = (10, 20, 50, 100, 200)
SELECTS = (1, 2, 3, 4, 5)
SOLVERS = ("exact", "paper", "greedy", "proximity", "min-velocity", "random")
FLOOR_MS = 50.0  # exact must certify N = 200, M = 5 within this p50
OPT_TOL = 1e-6


def _gap(value: float, best: float, sense: str) -> float:
    if value == best:
        return 0.0
    if not math.isfinite(value):
        return math.inf
    diff = value - best if sense == "min" else best - value
    return max(0.0, diff) / max(abs(best), 1e-12)


def run_selection_benchmark(
    reps: int = 20,
    paper_reps: int = 3,
    sizes: tuple[int, ...] = SIZES,
    selects: tuple[int, ...] = SELECTS,
    objective: str = "normalized",
    cardinality: str = "exactly",
    seed: int = 0,
) -> dict[str, Any]:
    """Gaps to ``exact`` and solve times per solver and N (over M and instances)."""
    import numpy as np

    from agents.selection import solve
    from agents.selection.instances import random_instance

    rng = np.random.default_rng(seed)
    pol = np.random.default_rng(seed + 1)
    rows: dict[tuple[str, int], dict[str, list[float]]] = {}
    floor_ms: list[float] = []
    certified = 0
    total = 0
    for n in sizes:
        for m in selects:
            for rep in range(reps):
                p = random_instance(rng, n, m, objective=objective, cardinality=cardinality)
                ref = solve(p, "exact")
                total += 1
                certified += ref.status == "optimal"
                if n == max(sizes) and m == max(selects):
                    floor_ms.append(ref.time_s * 1e3)
                for s in SOLVERS:
                    if s == "paper" and (rep >= paper_reps or objective == "coverage"):
                        continue
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        r = ref if s == "exact" else solve(p, s, rng=pol)
                    row = rows.setdefault((s, n), {"gap": [], "ms": []})
                    row["gap"].append(_gap(r.objective, ref.objective, r.sense))
                    row["ms"].append(r.time_s * 1e3)
    out_rows = []
    for (s, n), d in rows.items():
        g, ms = np.array(d["gap"]), np.array(d["ms"])
        fin = g[np.isfinite(g)]
        out_rows.append(
            {
                "solver": s,
                "N": n,
                "instances": int(g.size),
                "gap_mean": float(fin.mean()) if fin.size else None,
                "gap_max": float(fin.max()) if fin.size else None,
                "share_optimal": float(np.mean(g <= OPT_TOL)),
                "time_ms_p50": float(np.percentile(ms, 50)),
                "time_ms_p99": float(np.percentile(ms, 99)),
            }
        )

    def pick(s: str, n: int) -> dict[str, Any] | None:
        return next((r for r in out_rows if r["solver"] == s and r["N"] == n), None)

    ratios = []
    for n in sizes:
        pa, ex = pick("paper", n), pick("exact", n)
        if pa and ex:
            ratios.append(
                {
                    "N": n,
                    "time_ratio_paper_over_exact": pa["time_ms_p50"] / max(ex["time_ms_p50"], 1e-9),
                    "paper_gap_mean": pa["gap_mean"],
                    "paper_share_optimal": pa["share_optimal"],
                }
            )
    p50 = float(np.percentile(floor_ms, 50)) if floor_ms else None
    return {
        "benchmark": "selection",
        "objective": objective,
        "cardinality": cardinality,
        "reps": reps,
        "paper_reps": paper_reps,
        "T_plus_1": 11,
        "rows": out_rows,
        "paper_vs_exact": ratios,
        "exact_certified": f"{certified}/{total}",
        "floor": {
            "N": max(sizes),
            "M": max(selects),
            "exact_time_ms_p50": p50,
            "limit_ms": FLOOR_MS,
            "ok": p50 is not None and p50 <= FLOOR_MS,
        },
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def bench_selection_command(
    reps: Annotated[int, typer.Option(min=1, max=1000, help="Instances per (N, M).")] = 20,
    paper_reps: Annotated[
        int, typer.Option(min=0, max=1000, help="Of those, solved by 'paper' (SDP is slow).")
    ] = 3,
    objective: Annotated[str, typer.Option(help="paper, normalized or coverage.")] = "normalized",
    cardinality: Annotated[str, typer.Option(help="exactly or at_most.")] = "exactly",
    quick: Annotated[bool, typer.Option(help="N in {10, 20}, M in {1, 3} only.")] = False,
    seed: Annotated[int, typer.Option(help="Instance seed.")] = 0,
    json_: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Selection solvers on random PPP instances: gap to the exact optimum and time."""
    if objective not in ("paper", "normalized", "coverage"):
        raise UserError(f"--objective {objective!r}: allowed paper, normalized, coverage")
    if cardinality not in ("exactly", "at_most"):
        raise UserError(f"--cardinality {cardinality!r}: allowed exactly, at_most")
    t0 = time.perf_counter()
    res = run_selection_benchmark(
        reps,
        paper_reps,
        (10, 20) if quick else SIZES,
        (1, 3) if quick else SELECTS,
        objective,
        cardinality,
        seed,
    )
    res["elapsed_s"] = round(time.perf_counter() - t0, 1)
    if json_:
        typer.echo(json.dumps(res))
        return
    table = Table(
        "solver",
        "N",
        "n",
        "gap mean",
        "gap max",
        "optimal",
        "p50 ms",
        "p99 ms",
        title=f"bench selection ({objective}, {cardinality}, T+1 = 11)",
    )
    for r in sorted(res["rows"], key=lambda r: (SOLVERS.index(r["solver"]), r["N"])):
        table.add_row(
            r["solver"],
            str(r["N"]),
            str(r["instances"]),
            _fmt(r["gap_mean"], ".2e"),
            _fmt(r["gap_max"], ".2e"),
            f"{r['share_optimal']:.0%}",
            f"{r['time_ms_p50']:.2f}",
            f"{r['time_ms_p99']:.2f}",
        )
    console = Console(highlight=False, soft_wrap=True)
    console.print(table)
    for r in res["paper_vs_exact"]:
        console.print(
            f"N = {r['N']}: paper / exact time p50 = {r['time_ratio_paper_over_exact']:.0f}x, "
            f"paper gap mean {_fmt(r['paper_gap_mean'], '.2e')}"
        )
    f = res["floor"]
    console.print(
        f"floor: exact certifies N = {f['N']}, M = {f['M']} in p50 "
        f"{_fmt(f['exact_time_ms_p50'], '.2f')} ms (limit {f['limit_ms']:.0f} ms): "
        f"{'ok' if f['ok'] else 'FAILED'}; certified {res['exact_certified']}"
    )
