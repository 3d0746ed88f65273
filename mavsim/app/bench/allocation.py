"""``mavsim bench allocation``: the paper's sweeps and every solver's gap to ``exact``.

A composition-root module (imports ``agents.allocation``); register it on the bench app.
"""

from __future__ import annotations

import json
import os
import platform
import time
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from mavsim.errors import UserError

if TYPE_CHECKING:
    import numpy as np

    from agents.allocation import AllocationProblem

SWEEP_SOLVERS = ("paper", "uniform", "random")
GAP_SOLVERS = ("paper", "global", "reference", "uniform", "random")
FLOOR_GAP = 0.005  # paper within 0.5 % of the optimum on average
FLOOR_P50_MS = 1.0  # paper p50 for M <= 10
SWEEP_M = 5
SWEEP_WT = 50
SWEEP_PT_MW = 500.0


def random_problem(
    rng: np.random.Generator,
    m: int,
    combination: str,
    objective: str,
    w_min: int = 1,
    floors: bool = False,
) -> AllocationProblem:
    """Helpers 10-400 m from the ego, w_T in [M w_min + 1, 60], P_T in [M, 200 M] mW.

    With ``floors`` (payload-style): per helper a block floor in 1..6 and a power floor in
    0..16 dBm, w_T in [sum floors + 1, sum floors + 60], P_T between the power floors' sum
    and M x 200 mW (drawn after the plain instance's numbers, so the geometry is the same)."""
    import numpy as np

    from agents.allocation import AllocationProblem
    from transport.units import dbm_to_mw

    d = rng.uniform(10.0, 400.0, m)
    p_t = float(rng.uniform(m * 1.0, m * 200.0))
    w_t = int(rng.integers(m * w_min + 1, max(m * w_min + 2, 61)))
    if not floors:
        return AllocationProblem.create(
            distances_m=d,
            P_T_mw=p_t,
            w_T=w_t,
            w_min=w_min,
            channel={"combination": combination},
            objective=objective,
        )
    w_floor = rng.integers(1, 7, m)
    p_floor = np.round(rng.uniform(0.0, 16.0, m), 1)
    need = float(np.sum(dbm_to_mw(p_floor)))
    return AllocationProblem.create(
        distances_m=d,
        P_T_mw=float(rng.uniform(need, max(need, m * 200.0))),
        w_T=int(w_floor.sum() + rng.integers(1, 61)),
        w_min=w_min,
        w_floor=w_floor,
        p_min_dbm=p_floor,
        channel={"combination": combination},
        objective=objective,
    )


def sweep_problem(
    geo: np.random.Generator, m: int, w_t: int, p_t_mw: float, combination: str, objective: str
) -> AllocationProblem:
    """A sweep point: ``m`` helpers 10-400 m from the ego, ``w_t`` blocks, ``p_t_mw`` mW."""
    from agents.allocation import AllocationProblem

    return AllocationProblem.create(
        distances_m=geo.uniform(10.0, 400.0, m),
        P_T_mw=p_t_mw,
        w_T=w_t,
        w_min=1,
        channel={"combination": combination},
        objective=objective,
    )


def allocation_sweep(
    name: str, values: list[Any], build, reps: int, seed: int, metrics: tuple[str, ...]
) -> list[dict[str, Any]]:
    """One sweep over ``values``, solved once per point; one result block per metric."""
    import numpy as np

    from agents.allocation import solve

    outs = [{"x": name, "values": values, "metric": m} for m in metrics]
    for solver in SWEEP_SOLVERS:
        means = {m: [] for m in metrics}
        for v in values:
            geo = np.random.default_rng(seed)  # the same helpers for every x and solver
            pol = np.random.default_rng(seed + 1)
            acc = {m: [] for m in metrics}
            for _ in range(reps):
                r = solve(build(geo, v), solver, rng=pol)
                for m in metrics:
                    acc[m].append(getattr(r, m))
            for m in metrics:
                means[m].append(float(np.mean(acc[m])))
        for out in outs:
            out[solver] = means[out["metric"]]
    return outs


def run_allocation_benchmark(
    instances: int = 1000,
    reference_instances: int = 100,
    sweep_reps: int = 20,
    combination: str = "paper",
    objective: str = "sum",
    seed: int = 0,
    paper_options: dict[str, Any] | None = None,
    floors: bool = False,
) -> dict[str, Any]:
    """Sweeps (mean over ``sweep_reps`` helper draws) and gaps to ``exact`` (certified);
    ``floors``: the gap instances carry payload-style per-helper block and power floors."""
    import numpy as np

    from agents.allocation import solve

    warm = random_problem(np.random.default_rng(0), 3, combination, objective)
    solve(warm, "paper")  # load the numba kernel before timing

    def base(geo: np.random.Generator, m: int, wt: int, pt: float) -> AllocationProblem:
        return sweep_problem(geo, m, wt, pt, combination, objective)

    sweeps = [
        *allocation_sweep(
            "w_T",
            [10, 20, 30, 40, 50],
            lambda g, v: base(g, SWEEP_M, v, SWEEP_PT_MW),
            sweep_reps,
            seed,
            ("throughput",),
        ),
        *allocation_sweep(
            "P_T_mw",
            [10.0, 50.0, 100.0, 250.0, 500.0, 1000.0],
            lambda g, v: base(g, SWEEP_M, SWEEP_WT, v),
            sweep_reps,
            seed,
            ("throughput",),
        ),
        *allocation_sweep(  # throughput and energy vs the number of helpers, from the same solves
            "M",
            [1, 2, 4, 6, 8, 10],
            lambda g, v: base(g, v, SWEEP_WT, 100.0 * v),
            sweep_reps,
            seed,
            ("throughput", "energy"),
        ),
    ]
    rng = np.random.default_rng(seed + 2)
    pol = np.random.default_rng(seed + 3)
    gaps: dict[str, list[float]] = {s: [] for s in ("exact", *GAP_SOLVERS)}
    times: dict[str, list[float]] = {s: [] for s in ("exact", *GAP_SOLVERS)}
    worst = {"paper": 0.0}
    optimal = 0
    cert_gaps: list[float] = []
    cont_gaps: list[float] = []
    for k in range(instances):
        prob = random_problem(rng, int(rng.integers(1, 11)), combination, objective, 1, floors)
        g = solve(prob, "exact")
        optimal += g.status == "optimal"
        cert_gaps.append(float(g.info["relative_gap"]))
        cont_gaps.append(float(g.info["continuous_gap"]))
        times["exact"].append(g.time_s)
        gaps["exact"].append(0.0)
        for s in GAP_SOLVERS:
            if s == "reference" and k >= reference_instances:
                continue
            opts = {"starts": 4} if s == "reference" else {}
            if s == "paper":
                opts = dict(paper_options or {})
            r = solve(prob, s, rng=pol, **opts)
            gap = (g.objective - r.objective) / max(abs(g.objective), 1e-300)
            gaps[s].append(gap)
            times[s].append(r.time_s)
        worst["paper"] = max(worst["paper"], gaps["paper"][-1])
    rows = []
    for s in ("exact", *GAP_SOLVERS):
        if not gaps[s]:
            continue
        t = np.array(times[s]) * 1e3
        gp = np.array(gaps[s])
        rows.append(
            {
                "solver": s,
                "instances": len(gp),
                "mean_gap": float(gp.mean()),
                "max_gap": float(gp.max()),
                "share_within_0.1pct": float(np.mean(gp <= 1e-3)),
                "p50_ms": float(np.percentile(t, 50)),
                "p99_ms": float(np.percentile(t, 99)),
            }
        )
    paper = next(r for r in rows if r["solver"] == "paper")
    exact = next(r for r in rows if r["solver"] == "exact")
    return {
        "combination": combination,
        "objective": objective,
        "floors_drawn": floors,
        "paper_options": dict(paper_options or {}),
        "sweeps": sweeps,
        "gaps": rows,
        "floors": {
            "paper_mean_gap": paper["mean_gap"],
            "paper_mean_gap_ok": paper["mean_gap"] <= FLOOR_GAP,
            "paper_p50_ms": paper["p50_ms"],
            "paper_p50_ok": paper["p50_ms"] <= FLOOR_P50_MS,
            "exact_p50_ms": exact["p50_ms"],
            "exact_p50_ok": exact["p50_ms"] <= FLOOR_P50_MS,
            "exact_optimal_share": optimal / max(instances, 1),
            "exact_max_certified_gap": max(cert_gaps) if cert_gaps else 0.0,
            "exact_p99_ms": exact["p99_ms"],
            "exact_continuous_gap_p50": float(np.median(cont_gaps)) if cont_gaps else 0.0,
            "exact_continuous_gap_max": max(cont_gaps) if cont_gaps else 0.0,
        },
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
    }


def bench_allocation_command(
    instances: Annotated[int, typer.Option(min=1, max=100000, help="Random instances.")] = 1000,
    reference_instances: Annotated[
        int, typer.Option(min=0, max=100000, help="Of those, solved by 'reference' (slow).")
    ] = 100,
    sweep_reps: Annotated[int, typer.Option(min=1, max=1000, help="Draws per sweep point.")] = 20,
    combination: Annotated[str, typer.Option(help="paper or independent.")] = "paper",
    objective: Annotated[str, typer.Option(help="sum (the paper) or ee.")] = "sum",
    seed: Annotated[int, typer.Option(help="Instance seed.")] = 0,
    paper_starts: Annotated[
        str, typer.Option(help="paper's starting points: uniform (Algorithm 1), bounds, grid.")
    ] = "uniform",
    paper_j0: Annotated[
        int, typer.Option(min=0, max=1000, help="paper's FW step 2/(j + j0 + 2); 0 = Algorithm 1.")
    ] = 0,
    floors: Annotated[
        bool,
        typer.Option(
            "--floors", help="Gap instances with payload-style block and power floors per helper."
        ),
    ] = False,
    json_: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Allocation: the paper's sweeps (paper, uniform, random) and gaps to the global optimum."""
    if combination not in ("paper", "independent"):
        raise UserError(f"--combination {combination!r}: allowed paper, independent")
    if objective not in ("sum", "ee"):
        raise UserError(f"--objective {objective!r}: allowed sum, ee")
    if paper_starts not in ("uniform", "bounds", "grid"):
        raise UserError(f"--paper-starts {paper_starts!r}: allowed uniform, bounds, grid")
    t0 = time.perf_counter()
    opts: dict[str, Any] = {"starts": paper_starts, "j0": paper_j0}
    res = run_allocation_benchmark(
        instances, reference_instances, sweep_reps, combination, objective, seed, opts, floors
    )
    res["elapsed_s"] = round(time.perf_counter() - t0, 1)
    if json_:
        typer.echo(json.dumps(res))
        return
    con = Console(width=120)
    for sw in res["sweeps"]:
        t = Table(title=f"{sw['metric']} vs {sw['x']} ({combination}, {objective})")
        t.add_column(sw["x"])
        for s in SWEEP_SOLVERS:
            t.add_column(s, justify="right")
        for i, v in enumerate(sw["values"]):
            t.add_row(str(v), *(f"{sw[s][i]:.4g}" for s in SWEEP_SOLVERS))
        con.print(t)
    t = Table(title=f"gap to exact (certified), {instances} instances, M in 1..10")
    for col in ("solver", "n", "mean gap", "max gap", "<= 0.1 %", "p50 ms", "p99 ms"):
        t.add_column(col, justify="right")
    for r in res["gaps"]:
        t.add_row(
            r["solver"],
            str(r["instances"]),
            f"{r['mean_gap']:.2e}",
            f"{r['max_gap']:.2e}",
            f"{r['share_within_0.1pct']:.3f}",
            f"{r['p50_ms']:.3f}",
            f"{r['p99_ms']:.3f}",
        )
    con.print(t)
    f = res["floors"]
    gap_ok = "ok" if f["paper_mean_gap_ok"] else "FAIL"
    p50_ok = "ok" if f["paper_p50_ok"] else "FAIL"
    ex_ok = "ok" if f["exact_p50_ok"] else "FAIL"
    con.print(
        f"floors: paper mean gap {f['paper_mean_gap']:.2e} ({gap_ok} <= 0.5 %), "
        f"p50 {f['paper_p50_ms']:.3f} ms ({p50_ok} <= 1 ms); exact p50 "
        f"{f['exact_p50_ms']:.3f} ms ({ex_ok} <= 1 ms), p99 {f['exact_p99_ms']:.3f} ms, "
        f"optimal {f['exact_optimal_share']:.3f} (max certified gap "
        f"{f['exact_max_certified_gap']:.1e}), gap to the continuous bound p50 "
        f"{f['exact_continuous_gap_p50']:.1e} max {f['exact_continuous_gap_max']:.1e}; "
        f"{res['elapsed_s']} s on {res['machine']}"
    )
