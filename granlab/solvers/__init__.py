"""Eq. 14 solvers.

Every solver is a class built as ``Solver(grid, open_frac, gamma, container=..., **options)``
and stepped as ``solver.step(fill, up) -> StepResult`` (``base.py``): it takes the fill
before the step and the step's up vector in the container frame, and keeps whatever it
warm-starts from between calls.
"""

from __future__ import annotations

from .base import SolverError, StepResult


def _alg2():
    from .alg2.solver import Alg2Solver

    return Alg2Solver


def _newton():
    from .reduced.solver import NewtonSolver

    return NewtonSolver


def _auto():
    from .auto import AutoSolver

    return AutoSolver


#: solver name -> loader returning the solver class (loaded lazily: numba compiles on import)
BUILTIN_SOLVERS = {"auto": _auto, "alg2": _alg2, "newton": _newton}


def solver_class(kind: str):
    """The solver class registered under ``kind``: a built-in one above or a plugin's (``granlab.plugins``).

    The built-in loaders are registered through the same hook as a plugin's solvers; an
    unknown kind is a ValueError listing the known ones with the nearest match.
    """
    from ..plugins import registry

    return registry().solver(kind).solver_class()


__all__ = ["BUILTIN_SOLVERS", "SolverError", "StepResult", "solver_class"]
