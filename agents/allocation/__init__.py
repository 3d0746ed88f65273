"""Resource allocation (issue 6): resource blocks and transmit power for the selected helpers.

The paper's objective sum_i zeta_i / E_i (or sum zeta / sum E) under sum P <= P_T and
sum w = w_T; channel quantities come from ``transport.cv2x``. Imports no ``mavsim``.
"""

from agents.allocation.problem import (
    COMBINATIONS,
    OBJECTIVES,
    AllocationError,
    AllocationProblem,
    ChannelSpec,
    Evaluation,
)
from agents.allocation.solve import SOLVER_NAMES, AllocationResult, solve
from agents.allocation.solvers import feasible_power, largest_remainder

__all__ = [
    "COMBINATIONS",
    "OBJECTIVES",
    "SOLVER_NAMES",
    "AllocationError",
    "AllocationProblem",
    "AllocationResult",
    "ChannelSpec",
    "Evaluation",
    "feasible_power",
    "largest_remainder",
    "solve",
]
