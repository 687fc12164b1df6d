"""Exact result 3 on a curved surface: a subcritical parabolic trough under gravity held fixed stays still.

The plane cases cannot tell whether a solver keeps curvature: a plane is an equilibrium of
every consistent discretisation.  Here the surface is curved (``verification.curved_still_case``:
a parabolic trough, nowhere steeper than 0.9 gamma, in a cube turned 25 degrees about
(1, 2, 0), so gravity is oblique to every grid axis), and the measure is the material
that crosses between vertical lines of the lab frame, which friction would have to pay for.

Measured (material carried sideways, share of the material volume): newton 0 at n = 16,
24 and 32.  With the flat friction disc alg2 carried 3.5 % (n = 16) and 3.8 % (n = 24) at a
reported friction work of 1e-12: in its eight octant groupings a share of flux along gravity
is free of friction, and a share down in one grouping with its twin up in another carries
material to neighbours that lie sideways in the lab at no cost.  alg2's default friction
set, the half-cylinder K+, forbids upward flux in every cell and grouping, which leaves no
friction-free move that does not release energy (docs/alg2.md); it carries 5e-5 at
n = 16 and tilt 25 degrees (reports/alg2_curved/).  The bar, 1e-4 of the material, is far
below the 3-5 % the disc carries; settling inside a column registers a little too, since the lab columns are sampled
by trilinear interpolation.
"""

import numpy as np
import pytest

from granlab import verification as V


@pytest.mark.parametrize("n", [16, 24])
def test_newton_keeps_a_subcritical_curved_surface_still(n):
    r = V.curved_still_case(n, "newton")
    assert r.sideways_fraction < 1e-3, r  # sampling noise of lab_column_material is ~1e-4
    assert r.largest_column_change < 0.05, r
    assert r.mass_drift < 1e-12, r


def test_alg2_keeps_a_curved_surface_still_when_gravity_is_along_the_grid():
    r = V.curved_still_case(16, "alg2", tilt_deg=0.0)
    assert r.sideways_fraction < 1e-3, r
    assert r.mass_drift < 1e-12, r


@pytest.mark.parametrize("n,tilt", [(12, 5.0), (16, 25.0), (12, 45.0)])
def test_alg2_keeps_a_curved_surface_still_under_oblique_gravity(n, tilt):
    r = V.curved_still_case(n, "alg2", tilt_deg=tilt)
    assert r.sideways_fraction < 1e-4, r
    assert r.largest_column_change < 0.05, r
    assert r.mass_drift < 1e-12, r


def test_lab_column_material_is_the_material():
    from granlab.containers import Box
    from granlab.geometry import Grid, open_fraction
    from granlab.schedules import rotation_matrix

    box = Box(0.5, 0.5, 0.5)
    grid = Grid.around(box, 12)
    v = open_fraction(box, grid)
    fill = np.zeros_like(v)
    fill[3:9, 4:8, 2:10] = 0.5 * v[3:9, 4:8, 2:10]  # clear of the walls, where the samples see zero beyond
    R = rotation_matrix((1.0, 2.0, 0.0), 0.4)
    columns = V.lab_column_material(fill, grid, R)
    assert np.isclose(columns.sum(), fill.sum(), rtol=1e-2)  # the trilinear interpolant's integral, sampled


@pytest.mark.slow
@pytest.mark.parametrize("n", [24, 32])
@pytest.mark.parametrize("tilt", [5.0, 25.0, 45.0])
def test_alg2_keeps_a_curved_surface_still_on_finer_grids(n, tilt):
    r = V.curved_still_case(n, "alg2", tilt_deg=tilt)
    assert r.sideways_fraction < 1e-4, r
    assert r.mass_drift < 1e-12, r
