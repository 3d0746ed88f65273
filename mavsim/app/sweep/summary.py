"""The sweep's summary: per policy (within each combination of the ``--set`` axes) the mean
and 95 % t CI over seeds of the headline metrics, and the paired difference to the first
policy on the seeds both finished (the statistics of ``mavsim reproduce``)."""

from __future__ import annotations

from typing import Any

GAIN = "f1_gain_vs_ego"
METRICS: tuple[str, ...] = (
    "cooperative.f1",
    "cooperative.recall",
    "cooperative.precision",
    "cooperative.ap",
    "ego_only.f1",
    GAIN,
    "packet_delivery_ratio",
    "visual_range_m.extension",
    "throughput_bps",
    "energy_j",
)
SUMMARY_COLUMNS = (
    "policy",
    "metric",
    "mean",
    "ci95",
    "n",
    "vs",
    "diff_mean",
    "diff_ci95",
    "diff_n",
)


def _value(row: dict[str, Any], metric: str) -> float | None:
    if metric == GAIN:
        a, b = row.get("cooperative.f1"), row.get("ego_only.f1")
        return None if a is None or b is None else float(a) - float(b)
    v = row.get(metric)
    return None if v is None or isinstance(v, str) else float(v)


def summarize(rows: list[dict[str, Any]], axes: list[str]) -> tuple[list[str], list[dict]]:
    """Summary rows from the results table's ``ok`` rows; returns (columns, rows)."""
    from mavsim.app.reproduce.stats import mean_ci, paired_diff_ci  # scipy: only when needed

    ok = [r for r in rows if r.get("status") == "ok"]
    groups: dict[tuple, dict[str, dict[int, dict[str, Any]]]] = {}
    for r in ok:
        g = tuple(repr(r.get(a)) for a in axes)
        groups.setdefault(g, {}).setdefault(r["policy"], {})[r["seed"]] = r
    out: list[dict[str, Any]] = []
    for _g, by_policy in groups.items():
        policies = list(by_policy)
        base = policies[0]
        for pol in policies:
            seeds = sorted(by_policy[pol])
            first = by_policy[pol][seeds[0]]
            for m in METRICS:
                vals = [_value(by_policy[pol][s], m) for s in seeds]
                if all(v is None for v in vals):
                    continue
                b = mean_ci(vals)
                row = {a: first.get(a) for a in axes}
                row.update(policy=pol, metric=m, mean=b["mean"], ci95=b["ci95"], n=b["n"], vs=None)
                if pol != base:
                    common = sorted(set(seeds) & set(by_policy[base]))
                    d = paired_diff_ci(
                        [_value(by_policy[pol][s], m) for s in common],
                        [_value(by_policy[base][s], m) for s in common],
                    )
                    row.update(vs=base, diff_mean=d["mean"], diff_ci95=d["ci95"], diff_n=d["n"])
                out.append(row)
    return [*axes, *SUMMARY_COLUMNS], out


def summary_markdown(columns: list[str], rows: list[dict[str, Any]]) -> str:
    """The summary as a markdown table: ``mean ± ci95 (n)`` and the paired difference."""
    from mavsim.app.reproduce.stats import fmt_ci

    axes = [c for c in columns if c not in SUMMARY_COLUMNS]
    head = [*axes, "policy", "metric", "mean ± 95 % CI (n)", "paired diff vs first policy (n)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        main = f"{fmt_ci(r, '.4g')} ({r['n']})"
        diff = "-"
        if r.get("vs") and r.get("diff_mean") is not None:
            ci = r.get("diff_ci95")
            half = "" if ci is None else f" ± {ci:.4g}"
            diff = f"{r['diff_mean']:+.4g}{half} vs {r['vs']} ({r.get('diff_n')})"
        cells = [str(r.get(a)) for a in axes] + [r["policy"], r["metric"], main, diff]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
