"""granlab plugin: the solver ``pour``, the frictionless limit of Eq. 14 (the material poured level every step)."""

from dataclasses import dataclass

import numpy as np

import granlab
from granlab.parameters import parameter
from granlab.plugins import SolverKind
from granlab.solvers.base import StepResult


@dataclass
class PourOptions:
    """The scene keys under ``[solver]`` (besides ``kind``)."""

    relax: float = parameter(1.0, "fraction of the way to the level state taken each step (1: all of it)",
                             low=0.0, low_open=True, high=1.0)


class PourSolver:
    """Frictionless limit: each step moves the fill ``relax`` of the way to the material lying level (ignores gamma)."""

    Options = PourOptions

    def __init__(self, grid, open_frac, gamma, **options):
        self.options = PourOptions(**options)
        self.open_frac = np.asarray(open_frac, dtype=float)
        x, y, z = grid.centres()  # container-frame cell centres, broadcast (z, y, x)
        self.centres = np.stack(np.broadcast_arrays(x, y, z), axis=-1).reshape(-1, 3)

    def level(self, volume: float, up: np.ndarray) -> np.ndarray:
        """The fill holding ``volume`` cell volumes in the lowest cells along ``up``, cell by cell."""
        order = np.argsort(self.centres @ up, kind="stable")
        room = self.open_frac.ravel()[order]
        below = np.cumsum(room) - room  # what the cells lower down hold when full
        out = np.empty_like(room)
        out[:] = np.clip(volume - below, 0.0, room)
        fill = np.empty_like(out)
        fill[order] = out
        return fill.reshape(self.open_frac.shape)

    def step(self, fill, up) -> StepResult:
        up = np.asarray(up, dtype=float) / np.linalg.norm(up)
        level = self.level(float(fill.sum()), up)
        new = fill + self.options.relax * (level - fill)  # between two fills of one volume: the same volume
        moved = 0.5 * float(np.abs(new - fill).sum())
        return StepResult(fill=new, iterations=1, residual=0.0, dissipation=0.0, moved=moved)


@granlab.hookimpl
def granlab_solvers():
    return [SolverKind(name="pour", loader=lambda: PourSolver)]
