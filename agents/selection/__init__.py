"""Helper selection: the ego picks M of N volunteers (issue 5).

The core (problem, objectives, solvers) works on plain arrays; ``from_world`` builds an instance
from a ``mavsim.world.World`` and is the only module here that imports ``mavsim``.
"""

from agents.selection.objectives import (
    FractionalForm,
    SeparableForm,
    f1,
    f2,
    f3,
    fractional_form,
    normalized_separable,
    paper_separable,
    paper_value,
)
from agents.selection.paper import SelectionFallbackWarning
from agents.selection.problem import CameraConstants, SelectionError, SelectionProblem
from agents.selection.solve import SOLVER_NAMES, SelectionResult, evaluate, solve

__all__ = [
    "SOLVER_NAMES",
    "CameraConstants",
    "FractionalForm",
    "SelectionError",
    "SelectionFallbackWarning",
    "SelectionProblem",
    "SelectionResult",
    "SeparableForm",
    "evaluate",
    "f1",
    "f2",
    "f3",
    "fractional_form",
    "normalized_separable",
    "paper_separable",
    "paper_value",
    "solve",
]
