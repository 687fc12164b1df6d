"""What every Eq. 14 solver takes and returns.

A solver is built once per run for a (grid, open fraction, angle of repose) and then
called once per time step with the fill before the step and the up vector of the step.
It returns the fill after the step, which must hold exactly the same material volume
(mass is conserved by construction, not by correction), with the solver's effort.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class SolverError(RuntimeError):
    """A solver could not reach its tolerances and was told not to carry on."""


@dataclass
class StepResult:
    """One step's outcome.

    ``dissipation`` is the work of dry friction gamma * sum |P_perp q| dV (units of volume
    times length, with rho g = 1); ``residual`` is the largest of the measured optimality
    violations that the solver stops on; ``moved`` is the volume of material that changed
    cell (volume units).
    """

    fill: np.ndarray
    iterations: int
    residual: float
    dissipation: float
    moved: float
    converged: bool = True
