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
            "normalized",
            "paper",
            "the paper: Dinkelbach + SDP relaxation on distance, visual range and blur",
        ),
        PolicySpec("coverage", "coverage", "exact", "maximise the covered stretch of road ahead"),
        PolicySpec("exact", "normalized", "exact", "the proposed objective, solved exactly"),
        PolicySpec("random", "normalized", "random", "M volunteers at random"),
        PolicySpec("proximity", "normalized", "proximity", "the M nearest volunteers"),
        PolicySpec("min-velocity", "normalized", "min-velocity", "the M slowest volunteers"),
        PolicySpec("all", "normalized", "all", "every volunteer that answered"),
        PolicySpec("ego-only", None, None, "never ask for help"),
    )
}
