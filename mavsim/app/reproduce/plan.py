"""What one reproduction runs (``--quick`` or full) and how: tasks on an engine (a local
process pool or Ray, ``mavsim.app.engines``).

Every task is a plain dict (scene overrides, seeds, sizes) and every result a JSON-able dict,
so workers (``spawn`` processes or Ray actors) never receive or return pickled objects beyond
those.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

FOG_MOR_M = 80.0
TABLE1_OVERRIDES: dict[str, Any] = {
    # the paper's Table 1 setting: fog, one ego and three helpers, perfect communication
    "weather.fog_mor_m": FOG_MOR_M,
    "cp.volunteers": 3,
    "cp.select": 3,
    "episode.policy": "all",
    "radio.ideal": True,
    "episode.share": "detections",
}
TABLE2_POLICIES = ("proposed", "random", "proximity", "coverage", "oracle", "anti-oracle")
"""Table 2's policies (the ego alone comes from the same episodes' ``ego_only`` block)."""
TABLE2_SCENES = ("foggy_highway", "table2")
"""Table 2 runs on the default scene (group ``table2``) and on the ``table2`` scene, where the
nearest volunteers have short visual ranges (group ``table2_scene``)."""
TABLE2_OVERRIDES: dict[str, Any] = {
    # Table 2, end to end: fog, N = 10 volunteers, M = 3 helpers, C-V2X errors, detections
    # shared (late fusion), as the scenes define them
    "weather.fog_mor_m": FOG_MOR_M,
    "cp.volunteers": 10,
    "cp.select": 3,
    "radio.ideal": False,
    "episode.share": "detections",
}
OBJECTIVE_POLICIES = ("proposed", "proposed-paper", "exact", "coverage", "proximity")
"""The effective-range objective (proposed, exact) against the paper's exact f2."""
OBJECTIVE_OVERRIDES: dict[str, Any] = {
    # the coverage-aware objective vs the paper's, end to end (late fusion, imperfect radio)
    "weather.fog_mor_m": FOG_MOR_M,
    "cp.volunteers": 10,
    "cp.select": 3,
    "radio.ideal": False,
    "episode.share": "detections",
}


@dataclass(frozen=True)
class Plan:
    """Seeds and sizes of one reproduction.

    Attributes:
        name: ``quick`` or ``full``.
        table1_seeds, table2_seeds, objective_seeds: scene seeds (0..n-1) of the Table 1,
            Table 2 and objective-comparison episode groups.
        table1_steps, table2_steps, objective_steps: their lengths in steps of dt.
        selection_seeds: random PPP selection instances (one per seed).
        selection_n: N volunteers of those instances; ``selection_ms`` the M swept.
        snapshot_seeds, snapshot_intervals_s: the snapshot-vs-interval study.
        solver_seeds, solver_sizes, solver_selects, solver_reps, solver_paper_reps: the
            selection-solver benchmark per seed.
        allocation_seeds: helper draws of the allocation sweeps; ``allocation_w_t``,
            ``allocation_p_t_mw``, ``allocation_m`` their points.
        sps_seeds, sps_periods, sps_n_vehicles, sps_max_distance_m, sps_tx_power_dbm: the
            Monte-Carlo SPS runs.
    """

    name: str
    table1_seeds: int
    table1_steps: int
    table2_seeds: int
    table2_steps: int
    objective_seeds: int
    objective_steps: int
    selection_seeds: int
    snapshot_seeds: int
    solver_seeds: int
    solver_sizes: tuple[int, ...]
    solver_selects: tuple[int, ...]
    solver_reps: int
    solver_paper_reps: int
    allocation_seeds: int
    sps_seeds: int
    sps_periods: int
    selection_n: int = 10
    selection_ms: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7)
    snapshot_intervals_s: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0, 20.0)
    allocation_w_t: tuple[int, ...] = (10, 20, 30, 40, 50)
    allocation_p_t_mw: tuple[float, ...] = (10.0, 50.0, 100.0, 250.0, 500.0, 1000.0)
    allocation_m: tuple[int, ...] = (1, 2, 4, 6, 8, 10)
    # a 5 km ring at the default 0.1 veh/m: a 1 km ring (100 vehicles) is not converged (PDR
    # 0.959 against 0.915 at 300 m; docs/TRANSPORT.md, `channel --montecarlo`'s minimum ring)
    sps_n_vehicles: int = 500
    sps_max_distance_m: float = 500.0
    sps_tx_power_dbm: float = 23.0

    def to_json(self) -> dict[str, Any]:
        """The plan as a JSON-ready dict."""
        return asdict(self)


QUICK = Plan(
    name="quick",
    table1_seeds=10,
    table1_steps=50,
    table2_seeds=6,
    table2_steps=30,
    objective_seeds=6,
    objective_steps=40,
    selection_seeds=50,
    snapshot_seeds=50,
    solver_seeds=4,
    solver_sizes=(10, 20, 50),
    solver_selects=(1, 3, 5),
    solver_reps=4,
    solver_paper_reps=1,
    allocation_seeds=30,
    sps_seeds=6,
    sps_periods=60,
)
FULL = Plan(
    name="full",
    table1_seeds=30,
    table1_steps=100,
    table2_seeds=30,
    table2_steps=100,
    objective_seeds=20,
    objective_steps=100,
    selection_seeds=200,
    snapshot_seeds=200,
    solver_seeds=10,
    solver_sizes=(10, 20, 50, 100),
    solver_selects=(1, 2, 3, 4, 5),
    solver_reps=10,
    solver_paper_reps=2,
    allocation_seeds=100,
    sps_seeds=20,
    sps_periods=300,
)


def build_plan(quick: bool, seeds: int | None = None) -> Plan:
    """The quick or full plan; ``seeds`` replaces every episode group's seed count."""
    base = QUICK if quick else FULL
    if seeds is None:
        return base
    n = int(seeds)
    return replace(base, table1_seeds=n, table2_seeds=n, objective_seeds=n)


def tasks_for(plan: Plan) -> list[dict[str, Any]]:
    """Every task of the plan, the slowest (frame-sharing episodes) first."""
    tasks: list[dict[str, Any]] = []
    # one task per (scene, seed) plays every policy on it, so the policies share the seed's
    # detector outputs (a camera frame and its detections do not depend on the policy)
    for s in range(plan.table2_seeds):
        for scene, group in zip(TABLE2_SCENES, ("table2", "table2_scene"), strict=True):
            ov = {**TABLE2_OVERRIDES, "episode.steps": plan.table2_steps}
            tasks.append(
                {
                    "kind": "episode_group",
                    "group": group,
                    "scene": scene,
                    "labels": list(TABLE2_POLICIES),
                    "seed": s,
                    "overrides": ov,
                }
            )
    for s in range(plan.objective_seeds):
        ov = {**OBJECTIVE_OVERRIDES, "episode.steps": plan.objective_steps}
        tasks.append(
            {
                "kind": "episode_group",
                "group": "objective",
                "scene": "foggy_highway",
                "labels": list(OBJECTIVE_POLICIES),
                "seed": s,
                "overrides": ov,
            }
        )
    for s in range(plan.table1_seeds):
        ov = {**TABLE1_OVERRIDES, "episode.steps": plan.table1_steps}
        tasks.append(
            {"kind": "episode", "group": "table1", "label": "all", "seed": s, "overrides": ov}
        )
    for s in range(plan.solver_seeds):
        tasks.append(
            {
                "kind": "solvers",
                "seed": s,
                "sizes": list(plan.solver_sizes),
                "selects": list(plan.solver_selects),
                "reps": plan.solver_reps,
                "paper_reps": plan.solver_paper_reps,
            }
        )
    for s in range(plan.selection_seeds):
        tasks.append(
            {
                "kind": "selection",
                "seed": s,
                "n": plan.selection_n,
                "ms": list(plan.selection_ms),
                "fog_mor_m": FOG_MOR_M,
            }
        )
    for s in range(plan.snapshot_seeds):
        tasks.append(
            {
                "kind": "snapshot",
                "seed": s,
                "n": plan.selection_n,
                "m": 3,
                "intervals_s": list(plan.snapshot_intervals_s),
            }
        )
    for s in range(plan.allocation_seeds):
        for comb in ("paper", "independent"):
            tasks.append(
                {
                    "kind": "allocation",
                    "seed": s,
                    "combination": comb,
                    "w_T": list(plan.allocation_w_t),
                    "P_T_mw": list(plan.allocation_p_t_mw),
                    "M": list(plan.allocation_m),
                }
            )
    for s in range(plan.sps_seeds):
        tasks.append(
            {
                "kind": "sps",
                "seed": s,
                "periods": plan.sps_periods,
                "n_vehicles": plan.sps_n_vehicles,
                "max_distance_m": plan.sps_max_distance_m,
                "tx_power_dbm": plan.sps_tx_power_dbm,
            }
        )
    return tasks


TASK_FN = "mavsim.app.reproduce.tasks:run_task"


def run_tasks(
    tasks: list[dict[str, Any]],
    workers: int | None = None,
    on_done: Callable[[dict[str, Any]], None] | None = None,
    engine: str = "local",
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Run tasks on an engine (``mavsim.app.engines``): a ``spawn`` process pool (in this
    process when ``workers`` is 1) or Ray.

    Args:
        tasks: plain-dict tasks (see ``mavsim.app.reproduce.tasks.run_task``).
        workers: processes (default ``os.cpu_count()``, or the Ray cluster's CPUs).
        on_done: called with each finished result, in completion order.
        engine: ``local`` or ``ray``; ``address`` the Ray cluster (default a private one).

    Returns:
        The results in the order of ``tasks``.
    """
    from mavsim.app.engines import run_tasks as run_on_engine

    return flatten(
        run_on_engine(
            tasks, TASK_FN, engine=engine, workers=workers, on_done=on_done, address=address
        )
    )


def flatten(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Episode-group results as one ``episode`` result per policy (the tables' input)."""
    flat: list[dict[str, Any]] = []
    for r in results:
        t = r["task"]
        if t["kind"] != "episode_group":
            flat.append(r)
            continue
        for label, res in r["result"]["episodes"].items():
            task = {k: v for k, v in t.items() if k != "labels"}
            task.update(kind="episode", label=label)
            flat.append({"task": task, "result": res, "wall_s": res["episode_wall_s"]})
    return flat


def run_plan(
    plan: Plan,
    workers: int | None = None,
    on_done: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """``run_tasks(tasks_for(plan), ...)``."""
    return run_tasks(tasks_for(plan), workers, on_done)
