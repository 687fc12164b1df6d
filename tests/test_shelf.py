"""A non-convex container with two segments per column: a box with an internal shelf.

The shelf (0.2 thick, from the left wall to x = 0.15, at mid-height) makes every column
under it two segments.  Turned about y (gravity in the xz grid plane), at n = 24.
Measured with 120 steps a revolution over one revolution: the fill of newton and alg2
differs by at most 1 % of the material at 108 of 121 snapshots; at the other 13, around
the phases where material pours off or out from under the shelf, by up to 9.3 %, because
alg2 holds material under the shelf for a step or two and releases it at once (it moved
33, 158, 26, 24 then 203 cell volumes in consecutive steps at 78-93 degrees) while newton
drains it steadily, about 75 cell volumes a step.
"""

import warnings
from dataclasses import dataclass

import numpy as np

from granlab import verification as V
from granlab.containers import Container


@dataclass(frozen=True)
class ShelfBox(Container):
    """A 1 x 0.5 x 1 box with a shelf 0.2 thick across it, from the wall at x = -0.5 to x = 0.15."""

    kind = "shelf_box"
    convex = False

    def inside(self, x, y, z):
        box = (np.abs(x) <= 0.5) & (np.abs(y) <= 0.25) & (np.abs(z) <= 0.5)
        shelf = (np.abs(z) <= 0.1) & (x <= 0.15)
        return box & ~shelf

    @property
    def volume(self):
        return 0.5 - 0.65 * 0.5 * 0.2

    @property
    def bounds(self):
        return np.array([-0.5, -0.25, -0.5]), np.array([0.5, 0.25, 0.5])


def test_newton_on_a_shelf_keeps_mass_and_mostly_agrees_with_alg2():
    runs = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for solver in ("newton", "alg2"):
            runs[solver] = V.march(ShelfBox(), 24, 0.7, 0.5, V.rotating((0, 1, 0), 48, 0.5), solver)
    newton, alg2 = np.array(runs["newton"].fills), np.array(runs["alg2"].fills)
    assert runs["newton"].mass_drift() < 1e-12
    per_frame = np.abs(newton - alg2).sum(axis=(1, 2, 3)) / alg2[0].sum()
    assert np.median(per_frame) <= 0.01, per_frame  # measured 0.0021 (48 steps a revolution, half a revolution)
    assert per_frame.max() <= 0.15, per_frame  # alg2's bursts above: 0.119 at 90 degrees, 0.132 at 180


def test_the_shelf_makes_two_segments_per_column():
    from granlab.geometry import Grid, open_fraction
    from granlab.solvers.reduced.solver import NewtonSolver

    c = ShelfBox()
    grid = Grid.around(c, 24)
    v = open_fraction(c, grid)
    s = NewtonSolver(grid, v, 0.7, container=c)  # not refused: the shelf is 4-5 cells thick
    fill = 0.5 * v
    s.step(fill, np.array([0.0, 0.0, 1.0]))
    assert s._model.col_seg_count.max() >= 2
