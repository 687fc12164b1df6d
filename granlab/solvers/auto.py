"""Solver ``auto``, the default: the reduced form (``newton``) wherever it applies, else the 3-D ``alg2``.

The reduced form is the same model solved through its dual (``docs/physics.md``, section
"The reduced form (solver newton)"), one height per column segment instead of a flux per
cell: faster by orders of magnitude and free of the container grid's orientation effects.
Its one limit found so far is a wall
thinner than three cells at the scene's grid (the columns cannot tell its two sides
apart); a scene with one runs ``alg2`` instead, with a warning that says why.  ``auto``
takes ``newton``'s options.
"""

from __future__ import annotations

import warnings

from .reduced.solver import NewtonOptions, NewtonSolver, ReducedFormLimit


class AutoSolver:
    """The default: the reduced form (newton) wherever it applies, else alg2 (walls thinner than three cells)."""

    name = "auto"
    Options = NewtonOptions

    def __new__(cls, grid, open_frac, gamma, *, container=None, **options):
        try:
            return NewtonSolver(grid, open_frac, gamma, container=container, **options)
        except ReducedFormLimit as e:
            from .alg2.solver import Alg2Solver

            warnings.warn(f"solver auto: {e}; running alg2 instead (with its default options)", RuntimeWarning,
                          stacklevel=2)
            return Alg2Solver(grid, open_frac, gamma, container=container)
