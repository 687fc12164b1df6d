"""The reduced-form solver ``newton`` (and ``auto``, which picks it): the exact results at CI sizes, mass, limits.

Tolerances are those of tests/test_alg2.py for the same coarse grids (n = 16-24): the
drum's and the sphere's plane within 1.5 and 2.0 degrees of the angle of repose (measured
here: 0.81 / 1.36 degrees in the drum at fills 0.5 / 0.3, n = 24), mass to round-off, the
transient rigid and the creep test exact.
"""

import math

import numpy as np
import pytest

from granlab import verification as V
from granlab.containers import Box, Cylinder
from granlab.geometry import Grid, open_fraction, settled_fill
from granlab.solvers import solver_class
from granlab.solvers.heights import excess, settle
from granlab.solvers.newton import NewtonOptions, NewtonSolver, ReducedFormLimit


@pytest.mark.parametrize("fill", [0.5, 0.3])
def test_plane_surface_in_a_drum(fill):
    r = V.plane_case("cylinder", 24, fill, "newton")
    assert r.max_error_deg < 1.5, r
    assert r.max_rms_cells < 0.5, r
    assert r.mass_drift < 1e-12, r
    assert r.unconverged == 0, r


def test_plane_surface_in_a_sphere():
    r = V.plane_case("sphere", 24, 0.5, "newton", revolutions=0.5)
    assert r.max_error_deg < 2.0, r
    assert r.max_rms_cells < 0.5, r
    assert r.mass_drift < 1e-12, r


def test_transient_from_rest_turns_rigidly_then_flows():
    r = V.transient_case(24, "newton")
    assert r.rigid_error_deg < 0.5
    assert r.early_dissipation_ratio < 0.01
    assert r.steps_late <= 2
    assert r.mass_drift < 1e-12


def test_subcritical_state_does_not_creep():
    r = V.creep_case(16, "newton", steps=50)
    assert r.first_moved_fraction <= 1e-3
    assert r.later_max_change == 0.0  # cells of segments no flux reaches are not touched
    assert r.mass_drift < 1e-12


def test_cliff_relaxes_to_the_angle_of_repose():
    r = V.cliff_case(24, "newton")
    assert 0.99 <= r.mean_slope_ratio <= 1.01, r  # column heights: no staircase of cells here
    assert r.max_step_ratio <= 1.01, r
    assert r.mass_drift < 1e-12
    assert r.moved_fraction > 0.05


def test_pyramid_about_its_diagonal_stays_nearly_mirror_symmetric():
    # the lattice is not symmetric under the mirror (its axes follow x, the mirror swaps x and y):
    # measured 0.013 of the material at n = 24 after half a revolution
    r = V.symmetry_case(16, "newton", revolutions=0.25)
    assert r.max_asymmetry <= 0.03, r
    assert r.mass_drift < 1e-12


@pytest.mark.parametrize("fraction", [0.0, 1.0])
def test_empty_and_full_containers_do_not_change(fraction):
    c = Cylinder(1.0, 1.0)
    grid = Grid.around(c, 12)
    v = open_fraction(c, grid)
    fill = v * fraction
    s = NewtonSolver(grid, v, 0.7, container=c)
    r = s.step(fill, np.array([math.sin(0.3), 0.0, math.cos(0.3)]))
    assert r.converged and r.moved == 0.0
    assert np.array_equal(r.fill, fill)


def test_settle_finds_the_height_of_a_segments_own_material():
    # three unit cells stacked from 0 to 3, holding 1.75 cell volumes: the surface at 1.75
    ptr = np.array([0, 3])
    lo = np.array([0.0, 1.0, 2.0])
    width = np.ones(3)
    vol = np.ones(3)
    fill = np.array([1.0, 0.75, 0.0])
    h = settle(ptr, lo, width, vol, fill, 0, 2.5)
    assert h == pytest.approx(1.75, abs=1e-12)
    value, grad, curv = np.empty(1), np.empty(1), np.empty(1)
    excess(np.array([h]), ptr, lo, width, vol, fill, value, grad, curv)
    assert abs(grad[0]) < 1e-12 and curv[0] == 1.0


def test_auto_is_newton_for_a_convex_container():
    c = Cylinder(1.0, 1.0)
    grid = Grid.around(c, 12)
    v = open_fraction(c, grid)
    assert isinstance(solver_class("auto")(grid, v, 0.7, container=c), NewtonSolver)


def test_thin_walls_are_refused_and_auto_runs_alg2():
    from granlab.solvers.alg2 import Alg2Solver

    class Shelf(Box):
        """A box with a one-cell-thick internal shelf: not convex, and too thin for the columns."""

        convex = False

        def open_fraction(self, grid):
            v = open_fraction(Box(1.0, 1.0, 1.0), grid).copy()
            v[v.shape[0] // 2, :, : v.shape[2] // 2] = 0.0
            return v

    c = Box(1.0, 1.0, 1.0)
    grid = Grid.around(c, 12)
    v = Shelf(1.0, 1.0, 1.0).open_fraction(grid)
    with pytest.raises(ReducedFormLimit, match="walls thinner than 3 cells"):
        NewtonSolver(grid, v, 0.7, container=Shelf(1.0, 1.0, 1.0))
    with pytest.warns(RuntimeWarning, match="running alg2 instead"):
        s = solver_class("auto")(grid, v, 0.7, container=Shelf(1.0, 1.0, 1.0))
    assert isinstance(s, Alg2Solver)


def test_newton_and_alg2_agree_on_a_drum():
    """The two methods of the same model: at n = 24, 60 steps a revolution, half a revolution, at every 5th step."""
    from granlab.testing import agreement

    c = Cylinder(1.0, 1.0)
    fills = {}
    for solver in ("newton", "alg2"):
        run = V.march(c, 24, 0.7, 0.5, V.rotating((0, 1, 0), 60, 0.5), solver)
        fills[solver] = np.array(run.fills[::5])
    result = agreement(fills["newton"], fills["alg2"], run.open_frac, run.grid, min_wall_distance=1.0)
    assert result.max_fill_difference <= 0.02, result
    assert result.max_surface_distance <= 1.0, result


@pytest.mark.parametrize("bad", [dict(tol_mass=0.0), dict(tol_slope=-1.0), dict(max_iterations=0),
                                 dict(max_iterations=2.5), dict(window=float("nan")), dict(on_failure="ignore")])
def test_bad_options_are_refused(bad):
    with pytest.raises(ValueError):
        NewtonOptions(**bad)
