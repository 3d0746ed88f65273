"""PNG figures of the reproduction (matplotlib, Agg backend), error bars = 95 % t CIs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mavsim.app.reproduce.tasks import ALLOCATION_SOLVERS

SELECTION_STYLE = {
    "proposed": ("C0", "o"),
    "exact": ("C1", "s"),
    "coverage": ("C2", "^"),
    "random": ("C3", "v"),
    "proximity": ("C4", "D"),
    "min-velocity": ("C5", "x"),
}
ALLOC_STYLE = {"paper": ("C0", "o"), "uniform": ("C1", "s"), "random": ("C3", "v")}
DPI = 110


def _mc(blocks: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    mean = np.array([np.nan if b["mean"] is None else b["mean"] for b in blocks], float)
    ci = np.array([0.0 if b["ci95"] is None else b["ci95"] for b in blocks], float)
    return mean, ci


def _save(fig: Any, out: Path, name: str) -> Path:
    path = out / f"{name}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _bars(ax: Any, labels: list[str], groups: dict[str, dict[str, Any]], paper: dict | None):
    metrics = ("iou", "recall", "f1")
    x = np.arange(len(labels))
    width = 0.26
    for j, m in enumerate(metrics):
        mean, ci = _mc([groups[c][m] for c in labels])
        ax.bar(x + (j - 1) * width, mean, width, yerr=ci, capsize=2, label=f"{m} (mavsim)")
        if paper:
            pv = [paper.get(c, {}).get(m, np.nan) for c in labels]
            tick = "paper" if j == 0 else None
            ax.scatter(x + (j - 1) * width, pv, marker="_", s=180, color="k", zorder=3, label=tick)
    ax.set_xticks(x, labels, rotation=20)
    # the legend in a band above 1 (no bar reaches it), so it covers no bar
    ax.set_ylim(0, 1.2)
    ax.set_yticks(np.linspace(0, 1, 6))
    ax.legend(fontsize=7, loc="upper center", ncol=4, frameon=False)


def fig_table1(t: dict[str, Any], out: Path) -> Path:
    """Table 1 as bars; black ticks are the paper's values."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    labels = [c for c in ("EGO", "H1", "H2", "H3", "EGO+H1", "EGO+H2", "EGO+H3", "EGO+H1+H2+H3")]
    _bars(ax, labels, t["columns"], t["paper"])
    ax.set_title(f"Table 1 analog: fog 80 m, perfect radio, {len(t['seeds'])} seeds (— paper)")
    return _save(fig, out, "table1")


def fig_table2(t: dict[str, Any], out: Path, name: str = "table2", scene: str = "default") -> Path:
    """Table 2 as bars (cooperative metrics per selection policy), with what reached the ego:
    helpers that delivered anything (of the M selected) and the share of granted helper-steps
    whose message arrived whole (the 0.9 target dashed)."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), gridspec_kw={"width_ratios": [2.4, 1, 1]})
    groups = {"ego alone": t["ego_only"], **t["policies"]}
    _bars(axes[0], list(groups), groups, t.get("paper"))
    axes[0].set_title(
        f"Table 2 analog ({scene} scene): BEV, C-V2X errors, {len(t['seeds'])} seeds", fontsize=9
    )
    policies = list(t["policies"])
    x = np.arange(len(policies))
    for ax, key, label in (
        (axes[1], "helpers_delivering", "helpers delivering (count)"),
        (axes[2], "granted_delivery", "granted helper-steps delivered whole"),
    ):
        block = t.get(key, {})
        mean, ci = _mc([block.get(p, {"mean": None, "ci95": None}) for p in policies])
        ax.bar(x, mean, 0.6, yerr=ci, capsize=2, color="C2")
        ax.set_xticks(x, policies, rotation=30, fontsize=7)
        ax.set_title(label + ", mean ± 95 % t", fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    axes[1].set_ylim(bottom=0)  # a count: a t whisker below 0 is cut there
    axes[2].set_ylim(0, 1.05)
    axes[2].axhline(0.9, color="k", ls="--", lw=1)
    return _save(fig, out, name)


def fig_objective_f1(t: dict[str, Any], out: Path) -> Path:
    """End-to-end F1 per selection policy (coverage-aware vs the paper's objective)."""
    fig, ax = plt.subplots(figsize=(6, 3.4))
    groups = {"ego alone": t["ego_only"], **t["policies"]}
    labels = list(groups)
    mean, ci = _mc([groups[c]["f1"] for c in labels])
    ax.bar(labels, mean, yerr=ci, capsize=3, color=["grey"] + ["C0"] * (len(labels) - 1))
    ax.set_ylabel("F1 (ego image)")
    ax.set_title(f"End-to-end F1 by selection objective, {len(t['seeds'])} seeds")
    return _save(fig, out, "objective_f1")


def _lines(ax: Any, ms: list[int], methods: dict[str, Any], key: str, which: tuple[str, ...]):
    for label in which:
        if label not in methods:
            continue
        color, marker = SELECTION_STYLE[label]
        mean, ci = _mc(methods[label][key])
        ax.errorbar(ms, mean, yerr=ci, color=color, marker=marker, capsize=2, label=label)
    ax.set_xlabel("number of selected helpers M")
    ax.grid(alpha=0.3)


def fig_selection(t: dict[str, Any], out: Path) -> list[Path]:
    """Location, visual range and objective vs M."""
    ms, meth = t["M"], t["methods"]
    base = ("proposed", "random", "proximity", "min-velocity")
    paths = []
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    _lines(axes[0], ms, meth, "avg_distance_m", base)
    axes[0].set_ylabel("average distance to ego (m)")
    _lines(axes[1], ms, meth, "total_distance_m", base)
    axes[1].set_ylabel("total distance to ego (m)")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Location of the selected helpers, N = 10, {t['instances']} instances")
    paths.append(_save(fig, out, "location"))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    _lines(axes[0], ms, meth, "contiguous_range_m", (*base, "coverage"))
    axes[0].set_ylabel("collective contiguous range (m)")
    _lines(axes[1], ms, meth, "avg_range_m", (*base, "coverage"))
    axes[1].set_ylabel("average effective range (m)")
    axes[1].legend(fontsize=7)
    fig.suptitle("Visual range of the selected helpers (fog 80 m)")
    paths.append(_save(fig, out, "visual_range"))
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    _lines(axes[0], ms, meth, "objective_normalized", (*base, "exact"))
    axes[0].set_ylabel("normalized objective (min)")
    axes[0].set_yscale("log")
    _lines(axes[1], ms, meth, "objective_paper", (*base, "exact"))
    axes[1].set_ylabel("paper f1 + f2 + f3 (min)")
    axes[1].set_yscale("log")
    _lines(axes[2], ms, meth, "coverage_m", (*base, "coverage"))
    axes[2].set_ylabel("expected covered road (m, max)")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.suptitle("Objective vs number selected (coverage saturates)")
    paths.append(_save(fig, out, "objective_vs_m"))
    return paths


def fig_snapshot(t: dict[str, Any], out: Path) -> Path:
    """Snapshot (t0) selection's excess over the interval optimum, vs interval length."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    ts = t["intervals_s"]
    for key, label in (("regret", "normalized"), ("regret_paper", "paper f1+f2+f3")):
        mean, ci = _mc(t[key])
        axes[0].errorbar(ts, 100 * mean, yerr=100 * ci, marker="o", capsize=2, label=label)
    axes[0].set_xlabel("CP interval T (s)")
    axes[0].set_ylabel("snapshot excess over interval optimum (%)")
    axes[0].legend(fontsize=7)
    mean, ci = _mc(t["differs"])
    axes[1].errorbar(ts, 100 * mean, yerr=100 * ci, marker="s", capsize=2, color="C3")
    axes[1].set_xlabel("CP interval T (s)")
    axes[1].set_ylabel("instances where the choice differs (%)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"Snapshot vs time-averaged selection, N = 10, M = 3, {t['instances']} inst.")
    return _save(fig, out, "snapshot")


def _median_bars(blocks: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """Medians and their asymmetric (lower, upper) bootstrap whiskers (0 where unknown)."""
    med = np.array([np.nan if b["median"] is None else b["median"] for b in blocks], float)
    lo = np.array([np.nan if b["lo"] is None else b["lo"] for b in blocks], float)
    hi = np.array([np.nan if b["hi"] is None else b["hi"] for b in blocks], float)
    err = np.stack([np.nan_to_num(med - lo), np.nan_to_num(hi - med)])
    return med, np.maximum(err, 0.0)


def fig_allocation(t: dict[str, Any], out: Path, comb: str) -> Path:
    """Throughput vs w_T, vs P_T, vs M (mean ± 95 % t); energy and bits per joule vs M as
    medians with 95 % percentile-bootstrap intervals (heavy-tailed: an unreachable helper at
    minimum power makes the energy enormous on some draws), the means dotted beside them. The
    energy is the paper's E = P T / (1 - delta_Er) summed over the helpers: the expected
    energy to deliver one packet from each (``energy_j`` in the tables, in J; in mJ here)."""
    c = t[comb]
    fig, axes = plt.subplots(1, 5, figsize=(18, 3.6))
    panels = (
        ("w_T", "throughput_bps", "total RBs w_T", "throughput (Mbit/s)", 1e-6),
        ("P_T_mw", "throughput_bps", "total power P_T (mW)", "throughput (Mbit/s)", 1e-6),
        ("M", "throughput_bps", "number of vehicles M", "throughput (Mbit/s)", 1e-6),
        ("M", "energy_j", "number of vehicles M", "energy per delivered packet (mJ)", 1e3),
        ("M", "bits_per_joule", "number of vehicles M", "throughput / energy (bit/J)", 1.0),
    )
    for ax, (sweep, key, xl, yl, scale) in zip(axes, panels, strict=True):
        xs = np.asarray(c[sweep]["values"], float)
        for s in ALLOCATION_SOLVERS:
            color, marker = ALLOC_STYLE[s]
            cell = c[sweep][s]
            if f"{key}_median" in cell:
                med, err = _median_bars(cell[f"{key}_median"])
                ax.errorbar(
                    xs,
                    scale * med,
                    yerr=scale * err,
                    color=color,
                    marker=marker,
                    capsize=2,
                    label=f"{s} (median)",
                )
                mean, _ = _mc(cell[key])
                ax.plot(xs, scale * mean, color=color, ls=":", lw=1, label=f"{s} (mean)")
            else:
                mean, ci = _mc(cell[key])
                ax.errorbar(xs, scale * mean, yerr=scale * ci, color=color, marker=marker, label=s)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
        if key != "throughput_bps":
            ax.set_yscale("log")
            ax.set_title("median, 95 % bootstrap; dotted: mean", fontsize=8)
        else:
            ax.set_title("mean ± 95 % t", fontsize=8)
        if sweep == "P_T_mw":
            ax.set_xscale("log")
    axes[0].legend(fontsize=7)
    axes[3].legend(fontsize=6, ncol=2)
    fig.suptitle(f"Allocation ({comb} error combination), {c['seeds']} helper draws")
    return _save(fig, out, f"allocation_{comb}")


def fig_solvers(t: dict[str, Any], out: Path) -> Path:
    """Each selection solver's mean gap to the certified optimum and p50 time, vs N."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    solvers = sorted({r["solver"] for r in t["rows"]})
    for s in solvers:
        rows = sorted((r for r in t["rows"] if r["solver"] == s), key=lambda r: r["N"])
        ns = [r["N"] for r in rows]
        g, gc = _mc([r["gap_mean"] for r in rows])
        tm, tc = _mc([r["time_ms_p50"] for r in rows])
        lower = np.minimum(gc, g)  # a gap is >= 0: clip the lower whisker there
        axes[0].errorbar(
            ns, 100 * g, yerr=100 * np.stack([lower, gc]), marker="o", capsize=2, label=s
        )
        axes[1].errorbar(ns, tm, yerr=tc, marker="o", capsize=2, label=s)
    axes[0].set_ylabel("mean gap to optimum (%)")
    axes[0].set_yscale("symlog", linthresh=0.1)
    axes[1].set_ylabel("p50 solve time (ms)")
    axes[1].set_yscale("log")
    all_n = sorted({r["N"] for r in t["rows"]})
    for ax in axes:
        ax.set_xlabel("N volunteers")
        ax.set_xscale("log")
        ax.set_xticks(all_n, [str(n) for n in all_n])
        ax.minorticks_off()
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Selection solvers (normalized, exactly M), {t['seeds']} seeds")
    return _save(fig, out, "solvers")


def fig_pdr(t: dict[str, Any], out: Path) -> Path:
    """PDR and per-cause loss vs distance: link model (lines), Monte-Carlo SPS (points)."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    an, mc, d = t["analytic"], t["monte_carlo"], t["distance_m"]
    axes[0].plot(an["distance_m"], an["pdr"], color="k", label="PDR, link model")
    mean, ci = _mc(mc["pdr"])
    axes[0].errorbar(d, mean, yerr=ci, fmt=".", color="C0", capsize=2, label="PDR, SPS Monte Carlo")
    axes[0].set_ylabel("packet delivery ratio")
    for j, cause in enumerate(("half_duplex", "sensing", "propagation", "collision")):
        axes[1].plot(an["distance_m"], an[cause], color=f"C{j}", label=f"{cause} (model)")
        mean, ci = _mc(mc[cause])
        axes[1].errorbar(d, mean, yerr=ci, fmt=".", color=f"C{j}", capsize=1)
    # one legend entry for the Monte-Carlo points of every cause (coloured like its line)
    axes[1].errorbar([], [], yerr=[], fmt=".", color="0.35", capsize=1, label="SPS Monte Carlo")
    axes[1].set_ylabel("packets lost to the cause (share)")
    for ax in axes:
        ax.set_xlabel("Tx-Rx distance (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"C-V2X PDR by cause at {t['tx_power_dbm']:g} dBm, {t['seeds']} SPS seeds")
    return _save(fig, out, "pdr_by_cause")


def write_figures(tables: dict[str, Any], out: Path) -> list[Path]:
    """Every figure whose table is present; returns the PNG paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    if tables["table1"].get("seeds"):
        paths.append(fig_table1(tables["table1"], out))
    if tables["table2"].get("seeds"):
        paths.append(fig_table2(tables["table2"], out))
    if tables.get("table2_scene", {}).get("seeds"):
        paths.append(fig_table2(tables["table2_scene"], out, "table2_scene", "table2"))
    if tables["objective"].get("seeds"):
        paths.append(fig_objective_f1(tables["objective"], out))
    if tables["selection"]:
        paths.extend(fig_selection(tables["selection"], out))
    if tables["snapshot"]:
        paths.append(fig_snapshot(tables["snapshot"], out))
    for comb in tables["allocation"]:
        paths.append(fig_allocation(tables["allocation"], out, comb))
    if tables["solvers"]["rows"]:
        paths.append(fig_solvers(tables["solvers"], out))
    if tables["pdr"]:
        paths.append(fig_pdr(tables["pdr"], out))
    return paths
