"""A reduced reproduction (``mavsim reproduce``): the paper's qualitative claims on a few seeds.

Each claim test names its seeds and fails with the numbers. The plumbing test runs a tiny plan
end to end (two spawn workers) and checks every output file.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from mavsim.app.reproduce import reproduce_command
from mavsim.app.reproduce.aggregate import allocation_tables, selection_tables, table1
from mavsim.app.reproduce.command import run_reproduction
from mavsim.app.reproduce.plan import QUICK, TABLE1_OVERRIDES, TABLE2_POLICIES, build_plan
from mavsim.app.reproduce.stats import mean_ci, median_bootstrap, paired_diff_ci
from mavsim.app.reproduce.tasks import run_task
from mavsim.errors import UserError

CLAIM_A_SEEDS = (0, 1, 2)
CLAIM_A_STEPS = 25
CLAIM_B_SEEDS = tuple(range(12))
CLAIM_B_MS = [1, 2, 3, 5]
CLAIM_C_SEEDS = tuple(range(6))


def _fmt(b: dict) -> str:
    ci = "n/a" if b["ci95"] is None else f"{b['ci95']:.4g}"
    return f"{b['mean']:.4g} ± {ci} (n = {b['n']})"


def test_mean_ci_is_student_t():
    b = mean_ci([1.0, 2.0, 3.0, 4.0, None, math.nan])
    # t_{0.975, 3} = 3.182446; sd = 1.290994; sqrt(4) = 2
    assert b["n"] == 4 and b["mean"] == pytest.approx(2.5)
    assert b["ci95"] == pytest.approx(3.182446 * 1.290994 / 2, rel=1e-5)
    assert mean_ci([5.0])["ci95"] is None and mean_ci([])["mean"] is None
    d = paired_diff_ci([3.0, 5.0, None], [1.0, 2.0, 0.0])
    assert d["n"] == 2 and d["mean"] == pytest.approx(2.5)


def test_median_bootstrap_is_seeded_robust_and_covers_the_median():
    heavy = [1.0, 1.1, 0.9, 1.2, 1.05, 0.95, 1e6, 2e7, None, math.inf]  # two huge draws
    a = median_bootstrap(heavy, np.random.default_rng(5))
    b = median_bootstrap(heavy, np.random.default_rng(5))
    assert a == b  # the caller's generator decides every resample
    assert a["n"] == 8 and a["n_nonfinite"] == 1
    assert a["median"] == pytest.approx(1.075)
    assert a["lo"] <= a["median"] <= a["hi"] and a["lo"] >= 0.9
    assert mean_ci(heavy)["mean"] > 1e6  # what the mean makes of the same draws
    other = median_bootstrap(heavy, np.random.default_rng(6))
    assert other["median"] == a["median"]
    assert median_bootstrap([2.0], np.random.default_rng(0))["lo"] is None
    assert median_bootstrap([], np.random.default_rng(0))["median"] is None


def test_allocation_tables_give_energy_medians_under_both_models():
    plan = build_plan(quick=True)
    results = [
        run_task(
            {
                "kind": "allocation",
                "seed": s,
                "combination": comb,
                "w_T": [10, 50],
                "P_T_mw": [100.0],
                "M": [2, 6],
            }
        )
        for s in range(4)
        for comb in ("paper", "independent")
    ]
    t = allocation_tables(results)
    again = allocation_tables(results)
    assert plan.allocation_m and set(t) == {"paper", "independent"}
    for comb in t:
        for s in ("paper", "uniform", "random"):
            cell = t[comb]["M"][s]
            assert cell["energy_j_median"] == again[comb]["M"][s]["energy_j_median"]
            for m, e in zip(cell["energy_j_median"], cell["energy_j"], strict=True):
                assert m["n"] + m["n_nonfinite"] == 4 and m["lo"] <= m["median"] <= m["hi"]
                assert e["n"] == m["n"]
            assert len(cell["bits_per_joule_median"]) == 2


def test_claim_a_helpers_beat_ego_alone_on_f1_in_fog():
    """Table 1 setting (fog 80 m, ego + 3 helpers, perfect radio), scene seeds 0, 1, 2,
    25 steps: the ego fused with all three helpers beats the ego alone on F1, on average over
    the seeds and on the pooled detections."""
    results = [
        run_task(
            {
                "kind": "episode",
                "group": "table1",
                "label": "all",
                "seed": s,
                "overrides": {**TABLE1_OVERRIDES, "episode.steps": CLAIM_A_STEPS},
            }
        )
        for s in CLAIM_A_SEEDS
    ]
    t = table1(results)
    gain = t["f1_gain_vs_ego"]["EGO+H1+H2+H3"]
    ego = [r["result"]["ego_only"] for r in results]
    coop = [r["result"]["cooperative"] for r in results]

    def pooled_f1(blocks: list[dict]) -> float:
        tp = sum(b["tp"] for b in blocks)
        return 2 * tp / (2 * tp + sum(b["fp"] for b in blocks) + sum(b["fn"] for b in blocks))

    msg = (
        f"seeds {CLAIM_A_SEEDS}, {CLAIM_A_STEPS} steps: F1 ego {t['per_seed_f1']['EGO']}, "
        f"ego + 3 helpers {t['per_seed_f1']['EGO+H1+H2+H3']}, gain {_fmt(gain)}; pooled F1 "
        f"ego {pooled_f1(ego):.3f}, cooperative {pooled_f1(coop):.3f}"
    )
    assert gain["mean"] > 0, msg
    assert pooled_f1(coop) > pooled_f1(ego), msg


def test_claim_b_proposed_selection_beats_random_and_proximity_on_its_objective():
    """Random PPP instances (N = 10, T + 1 = 11), instance seeds 0..11, M in {1, 2, 3, 5}:
    the paper's solver (Dinkelbach + SDP) on the proposed (normalized) objective gets a lower
    objective than random and proximity selection, on average at every M, and is never worse
    than either on more than a quarter of the instances."""
    results = [
        run_task({"kind": "selection", "seed": s, "n": 10, "ms": CLAIM_B_MS, "fog_mor_m": 80.0})
        for s in CLAIM_B_SEEDS
    ]
    t = selection_tables(results)
    for base in ("random", "proximity"):
        for row in t["proposed_vs"][base]:
            d = row["diff"]  # baseline - proposed (positive: proposed is better)
            msg = (
                f"instance seeds {CLAIM_B_SEEDS}, M = {row['M']}: {base} - proposed objective "
                f"{_fmt(d)}; proposed not worse on {row['share_proposed_not_worse']:.0%}"
            )
            assert d["mean"] > 0, msg
            assert row["share_proposed_not_worse"] >= 0.75, msg


INDEPENDENT_XFAIL = pytest.mark.xfail(
    strict=True,
    reason="under the independent error combination (the episodes' default) q(P)^2 / P is "
    "nonconvex and Algorithm 1 is a local method: at w_T = 10 it loses to uniform on helper "
    "draws 3 and 5 (reported; docs/ALLOCATION.md measures a 7.3 % mean gap to the optimum)",
)


@pytest.mark.parametrize(
    "combination", ["paper", pytest.param("independent", marks=INDEPENDENT_XFAIL)]
)
def test_claim_c_proposed_allocation_beats_uniform_and_random_on_throughput_per_energy(
    combination,
):
    """``mavsim bench allocation``'s sweeps (w_T, P_T, M), helper draws 0..5: the paper's
    allocation (Algorithm 1) has a higher throughput per energy (bit/J) than uniform and
    random allocation at every sweep point, on average and on every draw. Holds under the
    paper's error model (delta_COL delta_SEN); fails per draw under ``independent``."""
    plan = build_plan(quick=True)
    results = [
        run_task(
            {
                "kind": "allocation",
                "seed": s,
                "combination": combination,
                "w_T": list(plan.allocation_w_t),
                "P_T_mw": list(plan.allocation_p_t_mw),
                "M": list(plan.allocation_m),
            }
        )
        for s in CLAIM_C_SEEDS
    ]
    t = allocation_tables(results)[combination]
    for sweep in ("w_T", "P_T_mw", "M"):
        xs = t[sweep]["values"]
        for base in ("uniform", "random"):
            for j, x in enumerate(xs):
                ours = t[sweep]["paper"]["bits_per_joule"][j]
                theirs = t[sweep][base]["bits_per_joule"][j]
                per_draw = [
                    r["result"][sweep]["paper"]["throughput"][j]
                    / r["result"][sweep]["paper"]["energy"][j]
                    > r["result"][sweep][base]["throughput"][j]
                    / r["result"][sweep][base]["energy"][j]
                    for r in results
                ]
                msg = (
                    f"{combination}, draws {CLAIM_C_SEEDS}, {sweep} = {x}: bit/J paper "
                    f"{_fmt(ours)} vs {base} {_fmt(theirs)}; paper better on {per_draw}"
                )
                assert ours["mean"] > theirs["mean"], msg
                assert all(per_draw), msg


def test_tiny_reproduction_writes_every_output(tmp_path):
    """Two seeds of everything, 6-step episodes, two spawn workers: figures, CSV, JSON, .rrd."""
    tiny = dataclasses.replace(
        build_plan(quick=True, seeds=2),
        table1_steps=6,
        table2_steps=6,
        objective_steps=6,
        selection_seeds=3,
        snapshot_seeds=3,
        solver_seeds=2,
        solver_sizes=(10,),
        solver_selects=(1, 3),
        solver_reps=1,
        allocation_seeds=2,
        sps_seeds=2,
        sps_periods=5,
    )
    meta = run_reproduction(tiny, tmp_path, workers=2)
    names = {p.split("/")[-1] for p in meta["files"]}
    for f in (
        "table1.png",
        "table2.png",
        "objective_f1.png",
        "location.png",
        "visual_range.png",
        "objective_vs_m.png",
        "snapshot.png",
        "allocation_paper.png",
        "allocation_independent.png",
        "solvers.png",
        "pdr_by_cause.png",
        "tables.json",
        "table1.csv",
        "table2.csv",
        "reproduce.rrd",
        "report.md",
    ):
        assert f in names, (f, sorted(names))
        assert (tmp_path / f).stat().st_size > 0, f
    tables = json.loads((tmp_path / "tables.json").read_text())
    assert tables["table1"]["seeds"] == [0, 1]
    t2 = tables["table2"]
    assert set(t2["policies"]) == set(TABLE2_POLICIES) >= {"oracle", "anti-oracle"}
    assert tables["table2_scene"]["seeds"] == [0, 1]
    assert set(t2["per_seed_f1"]) == {*TABLE2_POLICIES, "ego"}
    assert {"mean", "ci95", "lo", "hi", "n"} <= set(t2["policies"]["oracle"]["f1"])
    assert "oracle - anti-oracle" in t2["comparisons"]
    assert "p_holm" in t2["comparisons"]["oracle - anti-oracle"]
    assert tables["meta"]["ci_method"].startswith("Student t")
    assert tables["meta"]["bootstrap_method"].startswith("median, 95 % percentile bootstrap")
    for comb in ("paper", "independent"):
        med = tables["allocation"][comb]["M"]["paper"]["energy_j_median"]
        assert all(b["n"] + b["n_nonfinite"] == 2 for b in med)
    t2_csv = (tmp_path / "table2.csv").read_text()
    assert "helpers_delivering" in t2_csv and "granted_delivery" in t2_csv
    assert "median [95 % bootstrap]" in (tmp_path / "report.md").read_text()
    pdr = tables["pdr"]["monte_carlo"]["pdr"]
    assert all(0.0 <= b["mean"] <= 1.0 for b in pdr)
    assert np.all(np.diff(tables["pdr"]["analytic"]["pdr"]) <= 1e-12)  # PDR falls with distance


def test_bad_options_are_one_line_user_errors(tmp_path):
    app = typer.Typer()
    app.command("reproduce")(reproduce_command)
    app.command("noop")(lambda: None)
    runner = CliRunner()
    res = runner.invoke(app, ["reproduce", "--quick", "--seeds", "1", "--out", str(tmp_path)])
    assert isinstance(res.exception, UserError) and "--seeds" in str(res.exception)
    f = tmp_path / "file"
    f.write_text("x")
    res = runner.invoke(app, ["reproduce", "--quick", "--out", str(f)])
    assert isinstance(res.exception, UserError) and "not a directory" in str(res.exception)
    assert QUICK.name == "quick"
