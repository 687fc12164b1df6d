"""What every Eq. 14 solver takes and returns.

A solver is built once per run for a (grid, open fraction, angle of repose) and then
called once per time step with the fill before the step and the up vector of the step.
It returns the fill after the step, which must hold exactly the same material volume (to
round-off, not to the solver's tolerance: alg2's new fill is ``c - div F``, newton refills
each pocket of material with what it held), with the solver's effort.  A step never
writes into the fill it is given, and where nothing moves it may hand that same array
back: a caller keeps the fills it is given and returns unchanged, and writes into none
of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class SolverError(RuntimeError):
    """A solver could not reach its tolerances and was told not to carry on."""


@dataclass
class StepResult:
    """One step's outcome.

    Quantities are in cell units (lengths in cells, volumes in cell volumes): the run loop
    scales them by the cell size.  ``dissipation`` is the work of dry friction
    gamma * sum |P_perp q| dV (cell volumes times cells, with rho g = 1); ``residual`` is
    the largest of the measured optimality violations over its tolerance (below 1 when
    converged); ``moved`` is the volume of material that changed cell (cell volumes).
    """

    fill: np.ndarray
    iterations: int
    residual: float
    dissipation: float
    moved: float
    converged: bool = True
