"""The 3-D ALG2 solver: one step against a conic reference, and the exact results at CI sizes.

The tolerances here are for coarse grids (n = 16-24), where a cell is 4-6 % of the
container: the inclination is within 1.5 degrees already at n = 24 (the bound at n = 32 is
1.5 degrees and tests/test_alg2_slow.py checks it), and mass is conserved to round-off.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp

from granlab import verification as V
from granlab.containers import Cylinder
from granlab.geometry import Grid, open_fraction, settled_fill
from granlab.schedules import FixedAxis
from granlab.solvers.alg2.solver import Alg2Solver, grouping_neighbours, grouping_signs, repair_box
from granlab.solvers.alg2.narrow_band import narrow_band

GAMMA = 0.7


def reference_objective(fill, v, grid, up, gamma, groupings, cell_energy, friction_set):
    """The same discrete step as alg2's, on all open cells, solved by Clarabel (tiny grids only).

    min  sum_g sum_cells sigma(F_g) + extent/2 sum (c_new^2 - c^2) / v   over F_g,
    with c_new = c + sum_g D_g^T F_g in [0, v]; the quadratic is the stacked cell energy
    (zero for centred cells); with the half-cylinder friction set also up . F_g <= 0 at every
    cell (no upward flux).  Returns the optimal value.
    """
    import cvxpy as cp  # the test extra; imported here because it is slow to import
    band = narrow_band(fill, v, 100, np.asarray(grid.origin) / grid.h)
    signs = grouping_signs(groupings)
    nbr = grouping_neighbours(band, signs)
    n = band.size
    c = fill.ravel()[band.cells]
    vv = v.ravel()[band.cells]
    P = np.eye(3) - np.outer(up, up)
    objective = 0
    c_new = c
    constraints = []
    for gi in range(len(signs)):
        faces = [(b, a, nbr[gi, b, a]) for b in range(n) for a in range(3) if nbr[gi, b, a] >= 0]
        F = cp.Variable(len(faces))
        ri, ci, data = [], [], []
        for j, (b, a, m) in enumerate(faces):  # +a flux through the face from b's side s to m
            s = signs[gi, a]
            ri += [m, b]
            ci += [j, j]
            data += [s, -s]
        c_new = c_new + sp.csr_matrix((data, (ri, ci)), shape=(n, len(faces))) @ F
        comps = []
        for a in range(3):
            idx = [j for j, f in enumerate(faces) if f[1] == a]
            gather = sp.csr_matrix(([1.0] * len(idx), ([faces[j][0] for j in idx], idx)), shape=(n, len(faces)))
            comps.append(gather @ F)
        Fc = cp.vstack(comps).T  # (n, 3): the grouping's flux vector at each cell
        if friction_set == "half_cylinder":
            constraints.append(Fc @ up <= 0)
        objective = objective + cp.sum(Fc @ up) + gamma * cp.sum(cp.norm(Fc @ P, axis=1))
    extent = 1.0 / np.abs(up).max() if cell_energy == "stacked" else 0.0
    objective = objective + extent / 2 * cp.sum(cp.multiply(1.0 / vv, cp.square(c_new))) - extent / 2 * np.sum(c**2 / vv)
    problem = cp.Problem(cp.Minimize(objective), constraints + [c_new >= 0, c_new <= vv])
    problem.solve(solver="CLARABEL")
    assert problem.status in ("optimal", "optimal_inaccurate"), problem.status  # degenerate LP: tolerances loose
    return problem.value


@pytest.mark.parametrize("groupings,cell_energy,friction_set", [
    ("forward", "centred", "disc"), ("octants", "stacked", "disc"), ("octants", "stacked", "half_cylinder")])
def test_one_step_matches_a_conic_reference(groupings, cell_energy, friction_set):
    """The objective of one supercritical step (energy change plus friction work) equals Clarabel's optimum."""
    container = Cylinder(1.0, 1.0)
    grid = Grid.around(container, 10)
    v = open_fraction(container, grid)
    fill, _ = settled_fill(v, grid, 0.5)
    up = FixedAxis((0, 1, 0)).up(math.radians(50))
    solver = Alg2Solver(grid, v, GAMMA, band_width=100, tol_dual=1e-4, tol_complementarity=1e-4,
                        tol_gap=1e-4, tol_primal=1e-5, max_iterations=100_000, groupings=groupings,
                        cell_energy=cell_energy, friction_set=friction_set,
                        rho_ratio=0.3 if cell_energy == "centred" else 3.0)  # docs/alg2.md, "The two penalties"
    result = solver.step(fill, up)
    assert result.converged
    x, y, z = grid.centres()
    height = (x * up[0] + y * up[1] + z * up[2]) / grid.h  # cell units
    extent = 1.0 / np.abs(up).max() if cell_energy == "stacked" else 0.0
    is_open = v > 0
    stacked = extent / 2 * float(((result.fill**2 - fill**2)[is_open] / v[is_open]).sum())
    objective = float(((result.fill - fill) * height).sum()) + result.dissipation + stacked
    reference = reference_objective(fill, v, grid, up, GAMMA, groupings, cell_energy, friction_set)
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


@pytest.mark.parametrize("fill", [0.5, 0.3])
def test_plane_surface_in_a_drum(fill):
    """Exact result 1 at n = 24: the n = 32 bounds of the slow tests (1.5 degrees, 0.5 cell) hold already."""
    r = V.plane_case("cylinder", 24, fill)
    assert r.max_error_deg < 1.5, r
    assert r.max_rms_cells < 0.5, r
    assert r.mass_drift < 1e-12, r
    assert r.unconverged == 0, r


def test_plane_surface_in_a_sphere():
    """Exact result 1 in a sphere at n = 16 (a cell is 1/16 of the diameter: 2 degrees allowed)."""
    r = V.plane_case("sphere", 16, 0.5)
    assert r.max_error_deg < 2.0, r
    assert r.max_rms_cells < 0.5, r
    assert r.mass_drift < 1e-12, r


def test_transient_from_rest_turns_rigidly_then_flows():
    r = V.transient_case(16)
    assert r.rigid_error_deg < 0.5
    assert r.early_dissipation_ratio < 0.01
    assert r.steps_late <= 2
    assert r.mass_drift < 1e-12


def test_subcritical_state_does_not_creep():
    r = V.creep_case(16, steps=500)
    assert r.first_moved_fraction <= 1e-3
    assert r.later_max_change <= 1e-12
    assert r.later_iterations == 0  # certified without iterating
    assert r.mass_drift < 1e-12


def test_cliff_relaxes_to_the_angle_of_repose():
    r = V.cliff_case(24)
    assert 0.95 <= r.mean_slope_ratio <= 1.05, r
    assert r.max_step_ratio <= 1.05, r  # on column heights, not only on average
    assert r.mass_drift < 1e-12
    assert r.moved_fraction > 0.05


def test_pyramid_about_its_diagonal_stays_mirror_symmetric():
    r = V.symmetry_case(12, steps_per_revolution=60, revolutions=0.5, every=1)
    assert r.max_asymmetry <= 0.01
    assert r.mass_drift < 1e-12


@pytest.mark.parametrize("fraction", [0.0, 1.0])
def test_empty_and_full_containers_cost_nothing(fraction):
    container = Cylinder(1.0, 1.0)
    grid = Grid.around(container, 10)
    v = open_fraction(container, grid)
    fill, _ = settled_fill(v, grid, fraction)
    solver = Alg2Solver(grid, v, GAMMA)
    r = solver.step(fill, FixedAxis((0, 1, 0)).up(1.0))
    assert r.iterations == 0 and r.converged
    assert np.array_equal(r.fill, fill)


def test_forward_grouping_and_centred_cells_still_work():
    """The one-sided, centred discretisation stays available for comparison (it locks to the grid: 2.6 deg at n = 24).

    With the flat disc, as it was built: with K+ the one-sided grouping stalls (docs/alg2.md).
    """
    r = V.plane_case("cylinder", 16, 0.5, options=dict(groupings="forward", cell_energy="centred",
                                                       friction_set="disc", rho_ratio=0.3), revolutions=0.5)
    assert r.mass_drift < 1e-12
    assert r.max_error_deg < 6.0


@pytest.mark.parametrize("bad", [dict(groupings="diagonal"), dict(cell_energy="lumped"), dict(tol_dual=-1.0),
                                 dict(relax=2.5), dict(on_failure="ignore"), dict(band_width=-1),
                                 dict(friction_set="cone"), dict(adapt_rule="never"), dict(adapt_every=0)])
def test_bad_options_are_refused(bad):
    container = Cylinder(1.0, 1.0)
    grid = Grid.around(container, 8)
    with pytest.raises(ValueError, match=next(iter(bad))):
        Alg2Solver(grid, open_fraction(container, grid), GAMMA, **bad)


def test_screened_laplacian_factor_solves_the_u_update():
    """The cached LU solves the u-update's matrix (rho_w I + G rho_p L) after scaling by 1 / rho_p."""
    from granlab.solvers.alg2 import kernels as K
    from granlab.solvers.alg2.solver import screened_laplacian_factor

    container = Cylinder(1.0, 1.0)
    grid = Grid.around(container, 10)
    v = open_fraction(container, grid)
    fill, _ = settled_fill(v, grid, 0.5)
    band = narrow_band(fill, v, 2, np.asarray(grid.origin) / grid.h)
    rho_p, ratio, G = 0.37, 0.3, 8
    lu = screened_laplacian_factor(band.forward, ratio, G)
    rhs = np.random.default_rng(0).normal(size=band.size)
    u = lu.solve(rhs / rho_p)
    out = np.empty_like(u)
    K._apply(u, band.forward, band.backward, ratio * rho_p, G * rho_p, out)
    assert np.allclose(out, rhs, atol=1e-10)


def test_penalty_moves_towards_the_lagging_measure():
    from granlab.solvers.alg2.solver import Alg2Options, rho_factor

    o = Alg2Options()
    box_lags = dict(box=100 * o.tol_primal, dual=0.1 * o.tol_dual, comp=0.0)
    split_lags = dict(box=0.1 * o.tol_primal, dual=100 * o.tol_dual, comp=0.0)
    balanced = dict(box=3 * o.tol_primal, dual=2 * o.tol_dual, comp=50.0)  # complementarity does not count
    assert rho_factor(box_lags, o) == 0.5
    assert rho_factor(split_lags, o) == 2.0
    assert rho_factor(balanced, o) == 1.0


def test_the_band_a_step_starts_from():
    """Not convex: band_width.  Convex: band_width on the first step (its turn unknown), then
    band_width_convex widened to ceil(turn * half the grid's extent), the cells a surface point
    turning with gravity can move."""
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Overhung(Cylinder):
        convex = False

    up = np.array([0.0, 0.0, 1.0])

    def turned(angle):
        return np.array([math.sin(angle), 0.0, math.cos(angle)])

    for container, first, small, large in ((Cylinder(1.0, 1.0), 3, 1, None), (Overhung(1.0, 1.0), 3, 3, 3)):
        grid = Grid.around(container, 16)
        s = Alg2Solver(grid, open_fraction(container, grid), GAMMA, container=container)
        assert s._initial_width(up) == first
        s._up = up
        assert s._initial_width(turned(0.01)) == small  # 0.01 rad moves the surface by a tenth of a cell here
        expected = math.ceil(0.3 * 0.5 * max(grid.shape)) if large is None else large
        assert expected >= 2
        assert s._initial_width(turned(0.3)) == expected
    grid = Grid.around(Cylinder(1.0, 1.0), 16)
    s = Alg2Solver(grid, open_fraction(Cylinder(1.0, 1.0), grid), GAMMA)  # no container given: as if not convex
    s._up = up
    assert s._initial_width(turned(0.01)) == 3
