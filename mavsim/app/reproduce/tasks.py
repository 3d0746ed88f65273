"""Worker tasks: each takes a plain dict and returns a JSON-able dict (no pickled objects).

``run_task`` dispatches on ``task["kind"]``: ``episode`` (one rendered episode), ``selection``
(one random PPP selection instance, every method at every M), ``snapshot`` (interval vs
snapshot selection), ``solvers`` (``mavsim bench selection`` on one seed), ``allocation``
(``mavsim bench allocation``'s sweeps on one seed) and ``sps`` (the Monte-Carlo SPS channel).
Workers are started with the ``spawn`` context; ``init_worker`` pins torch to one thread.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np

ROOT_SEED = 20_250_901
"""Root of every non-episode random stream: ``SeedSequence([ROOT_SEED, kind, seed])``."""
STREAM_IDS = {"selection": 1, "snapshot": 2, "solvers": 3, "allocation": 4, "sps": 5}
SELECTION_METHODS: tuple[tuple[str, str, str], ...] = (
    # (label, objective the solver optimises, solver)
    ("proposed", "normalized", "paper"),
    ("exact", "normalized", "exact"),
    ("coverage", "coverage", "exact"),
    ("random", "normalized", "random"),
    ("proximity", "normalized", "proximity"),
    ("min-velocity", "normalized", "min-velocity"),
)
ALLOCATION_SOLVERS = ("paper", "uniform", "random")

_DETECTORS: dict[str, Any] = {}


def init_worker() -> None:
    """Process initialiser: one torch thread per worker (the pool owns the cores)."""
    import torch

    torch.set_num_threads(1)
    warnings.simplefilter("ignore")


def stream(kind: str, seed: int) -> np.random.SeedSequence:
    """The seed sequence of one (task kind, seed)."""
    return np.random.SeedSequence([ROOT_SEED, STREAM_IDS[kind], int(seed)])


def int_seed(kind: str, seed: int) -> int:
    """A 32-bit integer seed for APIs that take an int (``mavsim bench`` functions)."""
    return int(stream(kind, seed).generate_state(1)[0])


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one task; returns ``{"task": task, "result": ..., "wall_s": ...}``."""
    t0 = time.perf_counter()
    kind = task["kind"]
    fn = {
        "episode": _episode,
        "episode_group": _episode_group,
        "selection": _selection,
        "snapshot": _snapshot,
        "solvers": _solvers,
        "allocation": _allocation,
        "sps": _sps,
    }[kind]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = fn(task)
    return {"task": task, "result": result, "wall_s": time.perf_counter() - t0}


# ---- episodes ------------------------------------------------------------------------------


def _detector(path: str) -> Any:
    """One detector per worker process and class (loading weights once)."""
    if path not in _DETECTORS:
        from mavsim.app.hosts import load_class

        _DETECTORS[path] = load_class(path, "detector")()
    return _DETECTORS[path]


class CachedDetector:
    """A detector that answers an image it has seen (same bytes, same blur) from memory.

    A frame is a pure function of the world, the camera and the time, not of the policy, so
    the policies of one (scene, seed) group see the same frames: their detections are
    computed once. Misses are detected in one batch; the cache is cleared per group."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.uses_blur = bool(getattr(inner, "uses_blur", False))
        self._memo: dict[bytes, Any] = {}
        self.hits = self.misses = 0

    def clear(self) -> None:
        self._memo.clear()

    @staticmethod
    def _key(image: np.ndarray, blur: float | None) -> bytes:
        import hashlib

        h = hashlib.blake2b(np.ascontiguousarray(image).tobytes(), digest_size=16)
        h.update(repr((image.shape, str(image.dtype), blur)).encode())
        return h.digest()

    def detect(self, images: list[np.ndarray], blur_px: list[float] | None = None) -> list[Any]:
        blurs = list(blur_px) if blur_px is not None else [None] * len(images)
        keys = [self._key(im, b) for im, b in zip(images, blurs, strict=True)]
        miss = [i for i, k in enumerate(keys) if k not in self._memo]
        if miss:
            batch = [images[i] for i in miss]
            if self.uses_blur and blur_px is not None:
                got = self.inner.detect(batch, blur_px=[blurs[i] for i in miss])
            else:
                got = self.inner.detect(batch)
            for i, d in zip(miss, got, strict=True):
                self._memo[keys[i]] = d
        self.misses += len(miss)
        self.hits += len(images) - len(miss)
        return [self._memo[k] for k in keys]


def _episode_group(task: dict[str, Any]) -> dict[str, Any]:
    """Every policy of ``labels`` on one (scene, seed), in order, sharing detections."""
    from mavsim.scene import load_scene

    base = load_scene(task.get("scene", "foggy_highway"), {"seed": int(task["seed"])})
    cached = CachedDetector(_detector(base.episode.agents.detector))
    out: dict[str, Any] = {}
    for label in task["labels"]:
        sub = {**task, "overrides": {**task["overrides"], "episode.policy": label}}
        out[label] = _episode(sub, cached)
    cached.clear()
    return {"episodes": out}


def _episode(task: dict[str, Any], detector: Any = None) -> dict[str, Any]:
    from mavsim.app.episode import Episode
    from mavsim.scene import load_scene

    overrides = dict(task["overrides"])
    overrides["seed"] = int(task["seed"])
    scene = load_scene(task.get("scene", "foggy_highway"), overrides)
    det = detector if detector is not None else _detector(scene.episode.agents.detector)
    res = Episode(scene, detector=det).run()
    s = res.summary
    keep = (
        "seed",
        "policy",
        "share",
        "fog_mor_m",
        "steps",
        "ego_only",
        "cooperative",
        "helpers",
        "ego_plus",
        "packet_delivery_ratio",
        "message_delivery_ratio",
        "throughput_bps",
        "energy_j",
        "granted_delivery",
        "lost_messages_by_cause",
        "helpers_used",
        "truth",
    )
    out = {k: s.get(k) for k in keep}
    out["selected"] = [sel["selected"] for sel in s["selections"]]
    out["objective"] = [sel["objective"] for sel in s["selections"]]
    out["episode_wall_s"] = res.wall_s
    return out


# ---- selection instances -------------------------------------------------------------------


def contiguous_range_m(problem: Any, mask: np.ndarray, ego_range_m: float) -> float:
    """The collective contiguous visual range: how far ahead of the ego the road is seen
    without a gap, chaining the ego's [x0, x0 + ego_range] with the selected helpers'
    [x_it, x_it + R_eff_it], averaged over t (m)."""
    r_eff = problem.R if problem.R_eff is None else problem.R_eff
    idx = np.flatnonzero(mask)
    out = []
    for t in range(problem.t1):
        x0 = float(problem.x0[t])
        reach = x0 + ego_range_m
        spans = sorted((float(problem.x[i, t]), float(problem.x[i, t] + r_eff[i, t])) for i in idx)
        for lo, hi in spans:
            if lo <= reach:
                reach = max(reach, hi)
        out.append(reach - x0)
    return float(np.mean(out))


def selection_metrics(problem: Any, mask: np.ndarray, ego_range_m: float) -> dict[str, float]:
    """What the paper plots for one selection: objectives, location, visual ranges."""
    from agents.selection import evaluate

    r_eff = problem.R if problem.R_eff is None else problem.R_eff
    idx = np.flatnonzero(mask)
    dist = np.abs(problem.x[idx] - problem.x0[None, :]).mean(axis=1)
    return {
        "objective_normalized": float(evaluate(problem.with_(objective="normalized"), mask)),
        "objective_paper": float(evaluate(problem.with_(objective="paper"), mask)),
        "coverage_m": float(evaluate(problem.with_(objective="coverage"), mask)),
        "avg_distance_m": float(dist.mean()) if idx.size else math.nan,
        "total_distance_m": float(dist.sum()),
        "contiguous_range_m": contiguous_range_m(problem, mask, ego_range_m),
        "avg_range_m": float(r_eff[idx].mean()) if idx.size else math.nan,
    }


def _selection(task: dict[str, Any]) -> dict[str, Any]:
    from agents.selection import solve
    from agents.selection.instances import random_instance

    rng = np.random.default_rng(stream("selection", task["seed"]))
    pol = np.random.default_rng(stream("selection", task["seed"]).spawn(1)[0])
    fog_m = float(task.get("fog_mor_m", 80.0))
    base = random_instance(
        rng, int(task["n"]), 1, objective="normalized", cardinality="exactly", fog_mor_m=fog_m
    )
    rows: dict[str, dict[str, list[float]]] = {}
    for m in task["ms"]:
        for label, objective, solver in SELECTION_METHODS:
            p = base.with_(M=int(m), objective=objective)
            r = solve(p, solver, rng=pol)
            met = selection_metrics(p, r.mask, fog_m)
            met["time_ms"] = r.time_s * 1e3
            row = rows.setdefault(label, {})
            for k, v in met.items():
                row.setdefault(k, []).append(v)
    return {"ms": list(task["ms"]), "methods": rows}


def _snapshot(task: dict[str, Any]) -> dict[str, Any]:
    """Exact selection on the time-averaged objective vs on t0 alone, per interval length."""
    from agents.selection import solve
    from agents.selection.instances import random_instance

    ss = stream("snapshot", task["seed"])
    out: dict[str, list[float]] = {"regret": [], "differs": [], "regret_paper": []}
    for j, interval_s in enumerate(task["intervals_s"]):
        # ss.spawn advances ss: interval j uses child 6 j (kept: the documented numbers)
        rng = np.random.default_rng(ss.spawn(len(task["intervals_s"]))[j])
        p = random_instance(
            rng,
            int(task["n"]),
            int(task["m"]),
            objective="normalized",
            cardinality="exactly",
            dt_s=float(interval_s) / 10.0,
        )
        best = solve(p, "exact")
        snap = solve(p, "exact", horizon="snapshot")
        out["regret"].append((snap.objective - best.objective) / abs(best.objective))
        out["differs"].append(float(best.selected != snap.selected))
        pp = p.with_(objective="paper")
        bp, sp = solve(pp, "exact"), solve(pp, "exact", horizon="snapshot")
        out["regret_paper"].append((sp.objective - bp.objective) / abs(bp.objective))
    return {"intervals_s": list(task["intervals_s"]), **out}


def _solvers(task: dict[str, Any]) -> dict[str, Any]:
    from mavsim.app.bench.selection import run_selection_benchmark

    res = run_selection_benchmark(
        reps=int(task["reps"]),
        paper_reps=int(task["paper_reps"]),
        sizes=tuple(task["sizes"]),
        selects=tuple(task["selects"]),
        objective="normalized",
        cardinality="exactly",
        seed=int_seed("solvers", task["seed"]),
    )
    return {"rows": res["rows"], "certified": res["exact_certified"]}


# ---- allocation ----------------------------------------------------------------------------


def _allocation(task: dict[str, Any]) -> dict[str, Any]:
    """``mavsim bench allocation``'s three sweeps for one helper draw (one seed)."""
    from agents.allocation import AllocationProblem
    from mavsim.app.bench.allocation import (
        SWEEP_M,
        SWEEP_PT_MW,
        SWEEP_WT,
        allocation_sweep,
        sweep_problem,
    )

    comb = task["combination"]
    seed = int_seed("allocation", task["seed"])

    def base(geo: np.random.Generator, m: int, wt: int, pt_mw: float) -> AllocationProblem:
        return sweep_problem(geo, m, wt, pt_mw, comb, "sum")

    metrics = ("throughput", "energy")
    sweeps = {
        "w_T": allocation_sweep(
            "w_T",
            list(task["w_T"]),
            lambda g, v: base(g, SWEEP_M, v, SWEEP_PT_MW),
            1,
            seed,
            metrics,
        ),
        "P_T_mw": allocation_sweep(
            "P_T_mw",
            list(task["P_T_mw"]),
            lambda g, v: base(g, SWEEP_M, SWEEP_WT, v),
            1,
            seed,
            metrics,
        ),
        "M": allocation_sweep(
            "M", list(task["M"]), lambda g, v: base(g, v, SWEEP_WT, 100.0 * v), 1, seed, metrics
        ),
    }
    out: dict[str, Any] = {}
    for name, blocks in sweeps.items():
        by_metric = {b["metric"]: b for b in blocks}
        out[name] = {
            "values": by_metric["throughput"]["values"],
            **{
                s: {m: [float(v) for v in by_metric[m][s]] for m in metrics}
                for s in ALLOCATION_SOLVERS
            },
        }
    return out


# ---- channel -------------------------------------------------------------------------------


def _sps(task: dict[str, Any]) -> dict[str, Any]:
    from transport.cv2x import Cv2xParams
    from transport.cv2x.sps_montecarlo import CAUSE_COLUMNS, SpsConfig, simulate_sps

    params = Cv2xParams(tx_power_dbm=float(task["tx_power_dbm"]))
    cfg = SpsConfig(
        n_vehicles=int(task["n_vehicles"]),
        periods=int(task["periods"]),
        warmup_periods=10,
        max_distance_m=float(task["max_distance_m"]),
    )
    res = simulate_sps(params, cfg, np.random.default_rng(stream("sps", task["seed"])))
    return {
        "distance_m": res.distance_m.tolist(),
        "pdr": res.pdr.tolist(),
        **{c: res.rate(c).tolist() for c in CAUSE_COLUMNS},
    }
