"""The 3-D ALG2 solver: one step against a conic reference, and the exact results at CI sizes.

The tolerances here are for coarse grids (n = 16-24), where a cell is 4-6 % of the
container: the inclination is within 1.5 degrees already at n = 24 (the issue's bound for
n = 32 is 1.5 degrees and the slow tests check it), and mass is conserved to round-off.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp

from granlab import verification as V
from granlab.containers import Cylinder
from granlab.geometry import Grid, open_fraction, settled_fill
from granlab.schedules import FixedAxis
from granlab.solvers.alg2 import Alg2Solver, repair_box
from granlab.solvers.band import narrow_band

GAMMA = 0.7


def reference_objective(fill, v, grid, up, gamma):
    """min sum sigma(F) subject to 0 <= c - div F <= v on all open cells, by Clarabel (tiny grids only)."""
    cp = pytest.importorskip("cvxpy")
    band = narrow_band(fill, v, 100, np.asarray(grid.origin) / grid.h)
    n = band.size
    cols = []
    rows_div = []
    for a in range(3):
        for b in range(n):
            f = band.forward[b, a]
            if f >= 0:
                cols.append((b, a))
                rows_div.append((b, f))
    m = len(cols)
    F = cp.Variable(m)
    # D^T F: the face of (b, a) carries F out of b into its forward neighbour
    data, ri, ci = [], [], []
    for j, (b, f) in enumerate(rows_div):
        ri += [b, f]
        ci += [j, j]
        data += [-1.0, 1.0]
    dt = sp.csr_matrix((data, (ri, ci)), shape=(n, m))
    comp = []
    for a in range(3):
        idx = [j for j, (b, aa) in enumerate(cols) if aa == a]
        g = sp.csr_matrix(([1.0] * len(idx), ([cols[j][0] for j in idx], idx)), shape=(n, m))
        comp.append(g @ F)
    Fc = cp.vstack(comp).T  # (n, 3) cell flux
    P = np.eye(3) - np.outer(up, up)
    c = fill.ravel()[band.cells]
    vv = v.ravel()[band.cells]
    objective = cp.sum(Fc @ up) + gamma * cp.sum(cp.norm(Fc @ P, axis=1))
    problem = cp.Problem(cp.Minimize(objective), [c + dt @ F >= 0, c + dt @ F <= vv])
    problem.solve(solver="CLARABEL")
    assert problem.status == "optimal"
    return problem.value


def test_one_step_matches_a_conic_reference():
    """Objective of one supercritical step (energy change plus friction work) equals Clarabel's optimum."""
    container = Cylinder(1.0, 1.0)
    grid = Grid.around(container, 10)
    v = open_fraction(container, grid)
    fill, _ = settled_fill(v, grid, 0.5)
    up = FixedAxis((0, 1, 0)).up(math.radians(50))
    solver = Alg2Solver(grid, v, GAMMA, band_width=100, tol_dual=1e-4, tol_complementarity=1e-3,
                        tol_gap=1e-4, tol_primal=1e-5, max_iterations=100_000)
    result = solver.step(fill, up)
    assert result.converged
    x, y, z = grid.centres()
    height = (x * up[0] + y * up[1] + z * up[2]) / grid.h  # cell units
    objective = float(((result.fill - fill) * height).sum()) + result.dissipation
    reference = reference_objective(fill, v, grid, up, GAMMA)
    assert reference < -1.0  # the step releases energy: material must flow
    assert objective == pytest.approx(reference, rel=2e-3)


def test_repair_box_keeps_the_sum_and_snaps_dust():
    rng = np.random.default_rng(0)
    v = rng.uniform(0.5, 1.0, 200)
    c = np.clip(rng.uniform(-0.1, 1.1, 200), -0.001, None) * v
    c[:20] = 1e-7
    out = repair_box(c, v, snap=1e-5)
    assert abs(out.sum() - c.sum()) < 1e-12 * c.sum()
    assert np.all(out >= 0) and np.all(out <= v + 1e-15)
    assert np.all(out[:20] == 0)


def test_plane_surface_in_a_drum():
    """Exact result 1 at n = 24 (fill 0.5 and 0.3)."""
    for fill in (0.5, 0.3):
        r = V.plane_case("cylinder", 24, fill)
        assert r.max_error_deg < 1.5, r
        assert r.max_rms_cells < 0.5, r
        assert r.mass_drift < 1e-12, r
        assert r.unconverged == 0, r


def test_transient_from_rest_turns_rigidly_then_flows():
    r = V.transient_case(16)
    assert r.rigid_error_deg < 0.5
    assert r.early_dissipation_ratio < 0.01
    assert r.steps_late <= 2
    assert r.mass_drift < 1e-12


def test_subcritical_state_does_not_creep():
    r = V.creep_case(16, steps=200)
    assert r.first_moved_fraction <= 1e-3
    assert r.later_max_change <= 1e-12
    assert r.later_iterations == 0  # certified without iterating
    assert r.mass_drift < 1e-12


def test_cliff_relaxes_to_the_angle_of_repose():
    r = V.cliff_case(24)
    assert 0.95 <= r.mean_slope_ratio <= 1.05, r
    assert r.mass_drift < 1e-12
    assert r.moved_fraction > 0.05
