"""Helper-selection policies by name: which objective and which solver the ego uses."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PolicySpec:
    """A policy: ``objective`` and ``solver`` of ``agents.selection.solve`` (None: never ask)."""

    name: str
    objective: str | None
    solver: str | None
    description: str


POLICY_SPECS: dict[str, PolicySpec] = {
    p.name: p
    for p in (
        PolicySpec(
            "proposed",
            "effective",
            "paper",
            "the paper's solver (Dinkelbach + SDP relaxation) on distance, effective visual "
            "range min(R, MOR) and blur",
        ),
        PolicySpec(
            "proposed-paper",
            "paper",
            "paper",
            "the paper's solver on the paper's exact f1 + f2 + f3 (f2 on the gap ahead)",
        ),
        PolicySpec("coverage", "coverage", "exact", "maximise the covered stretch of road ahead"),
        PolicySpec("exact", "effective", "exact", "the proposed objective, solved exactly"),
        PolicySpec("random", "normalized", "random", "M volunteers at random"),
        PolicySpec("proximity", "normalized", "proximity", "the M nearest volunteers"),
        PolicySpec("min-velocity", "normalized", "min-velocity", "the M slowest volunteers"),
        PolicySpec("all", "normalized", "all", "every volunteer that answered"),
        PolicySpec("ego-only", None, None, "never ask for help"),
        PolicySpec(
            "oracle",
            "effective",
            "oracle",
            "hindsight: the M volunteers whose detections maximise the interval's cooperative F1",
        ),
        PolicySpec(
            "anti-oracle",
            "effective",
            "anti-oracle",
            "hindsight: the M volunteers whose detections minimise the interval's cooperative F1",
        ),
    )
}
