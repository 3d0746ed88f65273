"""Turn per-seed task results into tables of mean ± 95 % CI (JSON-ready dicts)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mavsim.app.reproduce.plan import OBJECTIVE_POLICIES, TABLE2_POLICIES
from mavsim.app.reproduce.stats import (
    holm,
    mean_ci,
    median_bootstrap,
    paired_diff_ci,
    paired_test,
)
from mavsim.app.reproduce.tasks import ALLOCATION_SOLVERS, SELECTION_METHODS

METRICS = ("iou", "recall", "f1", "precision", "ap", "iou_over_truth", "best_iou")
PAPER_TABLE1 = {
    "EGO": (0.43, 0.23, 0.37),
    "H1": (0.68, 0.34, 0.50),
    "H2": (0.75, 0.38, 0.54),
    "H3": (0.43, 0.21, 0.35),
    "EGO+H1": (0.77, 0.39, 0.55),
    "EGO+H2": (0.88, 0.45, 0.61),
    "EGO+H3": (0.66, 0.31, 0.47),
}
"""The paper's Table 1: (IoU, recall, F1)."""
PAPER_TABLE2 = {
    "proposed": (0.84, 0.42, 0.58),
    "random": (0.54, 0.26, 0.40),
    "proximity": (0.32, 0.19, 0.27),
}
"""The paper's Table 2: (IoU, recall, F1)."""


def block_metrics(block: dict[str, Any] | None) -> dict[str, float | None]:
    """One detection tally's metrics: precision, recall, F1 and AP are the primary (bird's-eye
    view, cooperative truth) ones; ``iou`` is the mean IoU of the ego's image-plane true
    positives (IoU >= 0.5, its own image; None for other sources) and ``iou_over_truth`` that
    IoU times the image recall; ``best_iou`` the paper's IoU_s (EGO+Hk blocks only)."""
    if block is None:
        return dict.fromkeys(METRICS)
    image = block.get("image") or {}
    iou, rec = image.get("mean_iou"), block.get("recall")
    img_rec = image.get("recall")
    return {
        "iou": iou,
        "recall": rec,
        "f1": block.get("f1"),
        "precision": block.get("precision"),
        "ap": block.get("ap"),
        "iou_over_truth": (iou or 0.0) * img_rec if img_rec is not None else None,
        "best_iou": block.get("iou_s"),
    }


def _episodes(results: list[dict[str, Any]], group: str) -> list[dict[str, Any]]:
    return [r for r in results if r["task"]["kind"] == "episode" and r["task"]["group"] == group]


def _by_seed(eps: list[dict[str, Any]], label: str) -> dict[int, dict[str, Any]]:
    return {r["task"]["seed"]: r["result"] for r in eps if r["task"]["label"] == label}


def _ci_metrics(per_seed: list[dict[str, float | None]]) -> dict[str, Any]:
    return {m: mean_ci([row[m] for row in per_seed]) for m in METRICS}


def table1(results: list[dict[str, Any]]) -> dict[str, Any]:
    """EGO, H1..H3, EGO+H1..H3 (and all three fused) over seeds."""
    eps = _episodes(results, "table1")
    seeds = sorted(r["task"]["seed"] for r in eps)
    by = _by_seed(eps, "all")
    cols: dict[str, list[dict[str, float | None]]] = {}
    same_steps: dict[str, list[float | None]] = {}
    for s in seeds:
        res = by[s]
        cols.setdefault("EGO", []).append(block_metrics(res["ego_only"]))
        for k in (1, 2, 3):
            h = f"vehicle_{k}"
            cols.setdefault(f"H{k}", []).append(block_metrics(res["helpers"].get(h)))
            pair = res["ego_plus"].get(h)
            cols.setdefault(f"EGO+H{k}", []).append(block_metrics(pair))
            # the pair against the ego alone on the same steps (the steps Hk's data arrived)
            same_steps.setdefault(f"EGO+H{k}", []).append(None if pair is None else pair["f1_gain"])
        cols.setdefault("EGO+H1+H2+H3", []).append(block_metrics(res["cooperative"]))
    f1 = {c: [row["f1"] for row in v] for c, v in cols.items()}
    return {
        "seeds": seeds,
        "columns": {c: _ci_metrics(v) for c, v in cols.items()},
        "paper": {
            c: dict(zip(("iou", "recall", "f1"), v, strict=True)) for c, v in PAPER_TABLE1.items()
        },
        "f1_gain_vs_ego": {
            c: mean_ci(same_steps[c]) if c in same_steps else paired_diff_ci(f1[c], f1["EGO"])
            for c in f1
            if c.startswith("EGO+")
        },
        "per_seed_f1": f1,
    }


def policy_table(
    results: list[dict[str, Any]], group: str, policies: tuple[str, ...]
) -> dict[str, Any]:
    """Cooperative metrics per selection policy (paired by seed), with the ego alone."""
    eps = _episodes(results, group)
    by = {p: _by_seed(eps, p) for p in policies}
    seeds = sorted(set.intersection(*(set(b) for b in by.values()))) if eps else []
    rows: dict[str, list[dict[str, float | None]]] = {}
    pdr: dict[str, list[float | None]] = {}
    helpers: dict[str, list[float]] = {}
    granted: dict[str, list[float | None]] = {}
    for p in policies:
        rows[p] = [block_metrics(by[p][s]["cooperative"]) for s in seeds]
        pdr[p] = [by[p][s]["packet_delivery_ratio"] for s in seeds]
        # helpers whose detections or frames reached the ego at least once
        helpers[p] = [float(len(by[p][s]["ego_plus"])) for s in seeds]
        # granted helper-steps whose data reached the ego whole (None: nothing granted)
        granted[p] = [(by[p][s].get("granted_delivery") or {}).get("ratio") for s in seeds]
    ego = [block_metrics(by[policies[0]][s]["ego_only"]) for s in seeds] if seeds else []
    f1 = {p: [r["f1"] for r in rows[p]] for p in policies}
    ego_f1 = [r["f1"] for r in ego]
    return {
        "seeds": seeds,
        "ego_only": _ci_metrics(ego),
        "policies": {p: _ci_metrics(rows[p]) for p in policies},
        "pdr": {p: mean_ci(pdr[p]) for p in policies},
        "helpers_delivering": {p: mean_ci(helpers[p]) for p in policies},
        "granted_delivery": {
            p: mean_ci([g for g in granted[p] if g is not None]) for p in policies
        },
        "f1_gain_vs_ego": {p: paired_diff_ci(f1[p], ego_f1) for p in policies},
        "f1_diff_vs_first": {p: paired_diff_ci(f1[policies[0]], f1[p]) for p in policies[1:]},
        "per_seed_f1": {**f1, "ego": ego_f1},
        "comparisons": comparisons({**f1, "ego": ego_f1}),
    }


COMPARISONS: tuple[tuple[str, str], ...] = (
    ("oracle", "anti-oracle"),
    ("proposed", "random"),
    ("proposed", "proximity"),
    ("random", "proximity"),
    ("proposed", "coverage"),
    ("oracle", "proposed"),
    ("proposed", "anti-oracle"),
    ("proposed", "ego"),
    ("proposed", "proposed-paper"),
    ("exact", "proposed"),
)
"""The family of paired F1 comparisons (a - b); those whose policies a table has are tested
and Holm-corrected together."""


def comparisons(f1: dict[str, list[float | None]]) -> dict[str, Any]:
    """Paired F1 differences (mean, 95 % CI, p) per comparison, with Holm-adjusted p-values
    over the family present (``p_holm``) and whether each holds at 5 % after it."""
    out = {f"{a} - {b}": paired_test(f1[a], f1[b]) for a, b in COMPARISONS if a in f1 and b in f1}
    adj = holm({k: v["p"] for k, v in out.items()})
    for k, v in out.items():
        v["p_holm"] = adj[k]
        v["significant_holm_5pct"] = adj[k] is not None and adj[k] < 0.05
    return out


def selection_tables(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per method and M: objectives, location and visual ranges over instances (seeds)."""
    rs = [r["result"] for r in results if r["task"]["kind"] == "selection"]
    if not rs:
        return {}
    ms = rs[0]["ms"]
    out: dict[str, Any] = {"M": ms, "instances": len(rs), "methods": {}}
    keys = list(rs[0]["methods"]["proposed"])
    for label, _o, _s in SELECTION_METHODS:
        out["methods"][label] = {
            k: [mean_ci([r["methods"][label][k][j] for r in rs]) for j in range(len(ms))]
            for k in keys
        }
    # claim (b): the proposed solver vs each baseline on the proposed (normalized) objective
    prop = [r["methods"]["proposed"]["objective_normalized"] for r in rs]
    out["proposed_vs"] = {}
    for label in ("random", "proximity", "min-velocity", "exact"):
        other = [r["methods"][label]["objective_normalized"] for r in rs]
        out["proposed_vs"][label] = [
            {
                "M": m,
                "diff": paired_diff_ci([o[j] for o in other], [p[j] for p in prop]),
                "share_proposed_not_worse": float(
                    np.mean([p[j] <= o[j] + 1e-9 for p, o in zip(prop, other, strict=True)])
                ),
            }
            for j, m in enumerate(ms)
        ]
    return out


def snapshot_table(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Snapshot (t0) vs interval selection, per interval length."""
    rs = [r["result"] for r in results if r["task"]["kind"] == "snapshot"]
    if not rs:
        return {}
    ts = rs[0]["intervals_s"]
    return {
        "intervals_s": ts,
        "instances": len(rs),
        **{
            k: [mean_ci([r[k][j] for r in rs]) for j in range(len(ts))]
            for k in ("regret", "differs", "regret_paper")
        },
    }


def solver_table(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Each selection solver's gap to the certified optimum and time, per N, over seeds."""
    rs = [r["result"] for r in results if r["task"]["kind"] == "solvers"]
    acc: dict[tuple[str, int], dict[str, list[float | None]]] = {}
    for r in rs:
        for row in r["rows"]:
            a = acc.setdefault((row["solver"], row["N"]), {})
            for k in ("gap_mean", "share_optimal", "time_ms_p50"):
                a.setdefault(k, []).append(row[k])
    rows = [
        {"solver": s, "N": n, **{k: mean_ci(v) for k, v in a.items()}}
        for (s, n), a in sorted(acc.items(), key=lambda kv: (kv[0][0], kv[0][1]))
    ]
    return {"seeds": len(rs), "rows": rows, "certified": [r["certified"] for r in rs]}


BOOTSTRAP_SEED = 28
"""Root of the bootstrap streams: ``SeedSequence([BOOTSTRAP_SEED, combination, sweep, solver,
metric, point])`` (indices), so each table cell resamples the same way whatever else runs."""
HEAVY_TAILED = ("energy_j", "bits_per_joule")
"""Allocation metrics summarised by their median and bootstrap interval as well (an unreachable
helper at minimum power makes E = P T / (1 - delta_Er) enormous on some draws)."""
COMBINATIONS = ("paper", "independent")
SWEEPS = ("w_T", "P_T_mw", "M")


def _boot_rng(*keys: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([BOOTSTRAP_SEED, *keys]))


def allocation_tables(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Throughput, energy and throughput per energy per sweep, solver and x, over seeds:
    mean ± t-interval, and for the heavy-tailed ones (``HEAVY_TAILED``) also ``<key>_median``
    (median, 95 % percentile bootstrap)."""
    out: dict[str, Any] = {}
    for ci, comb in enumerate(COMBINATIONS):
        rs = [
            r["result"]
            for r in results
            if r["task"]["kind"] == "allocation" and r["task"]["combination"] == comb
        ]
        if not rs:
            continue
        c: dict[str, Any] = {"seeds": len(rs)}
        for wi, sweep in enumerate(SWEEPS):
            xs = rs[0][sweep]["values"]
            sw: dict[str, Any] = {"values": xs}
            for si, s in enumerate(ALLOCATION_SOLVERS):
                thr = [[r[sweep][s]["throughput"][j] for r in rs] for j in range(len(xs))]
                en = [[r[sweep][s]["energy"][j] for r in rs] for j in range(len(xs))]
                bpj = [
                    [
                        t / e if e > 0 and math.isfinite(e) else None
                        for t, e in zip(tv, ev, strict=True)
                    ]
                    for tv, ev in zip(thr, en, strict=True)
                ]
                data = {"throughput_bps": thr, "energy_j": en, "bits_per_joule": bpj}
                cell: dict[str, Any] = {k: [mean_ci(v) for v in d] for k, d in data.items()}
                for mi, key in enumerate(HEAVY_TAILED):
                    cell[f"{key}_median"] = [
                        median_bootstrap(v, _boot_rng(ci, wi, si, mi, j))
                        for j, v in enumerate(data[key])
                    ]
                sw[s] = cell
            c[sweep] = sw
        out[comb] = c
    return out


def sps_table(results: list[dict[str, Any]], tx_power_dbm: float) -> dict[str, Any]:
    """Monte-Carlo SPS PDR and per-cause loss rates per distance, next to the link model."""
    from transport.cv2x import Cv2xParams, LinkModel

    rs = [r["result"] for r in results if r["task"]["kind"] == "sps"]
    if not rs:
        return {}
    d = np.asarray(rs[0]["distance_m"])
    keys = ("pdr", "half_duplex", "sensing", "propagation", "collision")
    mc = {k: [mean_ci([r[k][j] for r in rs]) for j in range(d.size)] for k in keys}
    grid = np.linspace(1.0, float(d.max()), 200)
    e = LinkModel(Cv2xParams(tx_power_dbm=tx_power_dbm)).evaluate(grid)
    shares = e.loss_shares()
    return {
        "seeds": len(rs),
        "tx_power_dbm": tx_power_dbm,
        "distance_m": d.tolist(),
        "monte_carlo": mc,
        "analytic": {
            "distance_m": grid.tolist(),
            "pdr": e.pdr.tolist(),
            **{k: v.tolist() for k, v in shares.items()},
        },
    }


def gain_summary(tables: dict[str, Any]) -> dict[str, Any]:
    """The abstract's "about 10 % gain in detection accuracy": F1 with helpers minus alone."""
    out: dict[str, Any] = {}
    t1 = tables.get("table1", {}).get("f1_gain_vs_ego", {})
    if t1:
        out["table1_all_three"] = t1.get("EGO+H1+H2+H3")
        out["table1_best_pair"] = max(
            (v for k, v in t1.items() if k != "EGO+H1+H2+H3" and v["mean"] is not None),
            key=lambda v: v["mean"],
            default=None,
        )
    for name in ("table2", "objective"):
        g = tables.get(name, {}).get("f1_gain_vs_ego", {})
        if "proposed" in g:
            out[f"{name}_proposed"] = g["proposed"]
    return out


def build_tables(results: list[dict[str, Any]], tx_power_dbm: float = 23.0) -> dict[str, Any]:
    """Every table of the reproduction."""
    tables: dict[str, Any] = {
        "table1": table1(results),
        "table2": policy_table(results, "table2", TABLE2_POLICIES),
        "table2_scene": policy_table(results, "table2_scene", TABLE2_POLICIES),
        "objective": policy_table(results, "objective", OBJECTIVE_POLICIES),
        "selection": selection_tables(results),
        "snapshot": snapshot_table(results),
        "solvers": solver_table(results),
        "allocation": allocation_tables(results),
        "pdr": sps_table(results, tx_power_dbm),
    }
    tables["table2"]["paper"] = {
        p: dict(zip(("iou", "recall", "f1"), v, strict=True)) for p, v in PAPER_TABLE2.items()
    }
    tables["gain"] = gain_summary(tables)
    return tables
