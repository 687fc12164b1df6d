"""The reduced-form solver ``newton`` (and ``auto``, which picks it): the exact results at CI sizes, mass, limits.

Tolerances are those of tests/test_alg2.py for the same coarse grids (n = 16-24): the
drum's and the sphere's plane within 1.5 and 2.0 degrees of the angle of repose (measured:
0.81 / 1.36 degrees in the drum at fills 0.5 / 0.3, n = 24), mass to round-off, the
transient rigid and the creep test exact.
"""

import math
import warnings

import numpy as np
import pytest

from granlab import verification as V
from granlab.containers import Box, Cylinder
from granlab.geometry import Grid, open_fraction, settled_fill
from granlab.solvers import solver_class
from granlab.solvers.reduced.interior_point import excess, settle
from granlab.solvers.reduced.solver import NewtonOptions, NewtonSolver, ReducedFormLimit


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
    assert np.array_equal(r.fill, v * fraction) and np.array_equal(fill, v * fraction)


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
    from granlab.solvers.alg2.solver import Alg2Solver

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


def test_the_notch_of_a_v_blender_is_not_a_thin_wall():
    """The solid wedge between a V-blender's arms thins to its tip, where the two sides are one space.

    At n = 96 six cells at the tip have open cells within three cells on both sides along x;
    their sides meet over the tip, so they are no wall, and ``auto`` keeps the reduced form.
    """
    from granlab.containers import VBlender
    from granlab.solvers.reduced.solver import thin_walls

    c = VBlender()
    grid = Grid.around(c, 96)
    v = open_fraction(c, grid)
    inside = np.pad(v >= 0.5, ((0, 0), (0, 0), (2, 2)))
    x = v.shape[2]
    tip = (v <= 0.0) & inside[:, :, 1 : 1 + x] & inside[:, :, 4 : 4 + x]  # open 1 cell before, 2 after along x
    tip |= (v <= 0.0) & inside[:, :, 0:x] & inside[:, :, 3 : 3 + x]  # 2 before, 1 after
    assert tip.sum() > 0  # cells the axis-wise test alone counts as a wall
    assert thin_walls(v) == 0
    assert isinstance(solver_class("auto")(grid, v, 0.7, container=c), NewtonSolver)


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
                                 dict(max_iterations=2.5), dict(window=float("nan")), dict(on_failure="ignore"),
                                 dict(wall_section=1.5), dict(wall_section=-0.1)])
def test_bad_options_are_refused(bad):
    with pytest.raises(ValueError):
        NewtonOptions(**bad)


def test_cone_keeps_its_material_in_every_step():
    """The paper's cone (Fig. 4) at n = 24 with the default solver, from rest past the angle of repose.

    Step 62 refilled the only two segments of a pocket whose change was above the refill threshold; they came
    out with no partly filled cell, the pocket's other segments, which had fed them, were left as they were, and
    their 0.04 cell volumes were made out of nothing (2.1e-5 of the material; 8.3e-7 in step 99 at n = 60).
    That was the first-order solver, whose tolerance moved material before the surface reached the angle of
    repose; the interior-point solver moves none there (steps 0-116) and flows from step 117 on, so the run
    goes to step 160.
    """
    from granlab.simulation import run_scene

    ds = run_scene({"container": {"kind": "cone", "radius": 0.5, "height": 1.0},
                    "material": {"gamma": 0.7, "fill": 0.5},
                    "rotation": {"kind": "fixed_axis", "axis": [1.0, 0.0, 0.0], "origin": [0.0, 0.0, 0.25],
                                 "steps_per_revolution": 1200, "revolutions": 160 / 1200},
                    "grid": {"n": 24}})
    volume = ds.material_volume.values
    assert np.abs(volume / volume[0] - 1.0).max() < 1e-12
    assert ds.moved_volume.values.sum() > 0.0  # the steps do move material


def _window_pocket(fills, vols, heights, flux_of_first):
    """A model of segments of three window cells each (unit intervals from 0), the first joined to the others by flux."""
    from types import SimpleNamespace

    S = len(fills)
    model = SimpleNamespace(ptr=np.arange(0, 3 * S + 1, 3), cell=np.arange(3 * S), lo=np.tile([0.0, 1.0, 2.0], S),
                            width=np.ones(3 * S), vol=np.array(vols, float).ravel(), fill=np.array(fills, float).ravel(),
                            unsettled=np.zeros(S, bool), size=S)
    nbr = np.full((S, 4), -1, np.int64)
    nbr[0, 1], nbr[0, 2] = 1, 2  # east and south of the first
    flux = np.zeros((S, 4, 2))
    flux[0, 2] = flux_of_first  # its (east, south) quadrant carries the flux
    return model, nbr, np.array(heights, float), flux


def test_a_pocket_refilled_full_takes_its_material_from_the_rest_of_the_pocket():
    """A segment the step fills (its change above the refill threshold, 0.012) fed by two neighbours whose changes
    (0.005, 0.008) are below it: the whole pocket is refilled, and its material stays exact."""
    c = Box(1.0, 1.0, 1.0)
    grid = Grid.around(c, 4)
    v = open_fraction(c, grid)
    s = NewtonSolver(grid, v, 0.7, container=c)
    model, nbr, h, flux = _window_pocket(
        fills=[[1.0, 1.0, 0.128], [1.0, 1.0, 0.02], [1.0, 1.0, 0.19]],
        vols=[[1.0, 1.0, 0.14], [1.0, 1.0, 0.05], [1.0, 1.0, 0.2]],
        heights=[3.2, 2.3, 2.91], flux_of_first=(-0.005, -0.007))
    fill_open = np.zeros(s.cells.index.size)
    fill_open[:model.cell.size] = model.fill
    fill = np.zeros(v.shape)
    fill.ravel()[s.cells.index] = fill_open
    new_fill, moved = s._refill(fill, fill_open, model, nbr, h, flux)
    new = new_fill.ravel()[s.cells.index][:model.cell.size]
    assert abs(new.sum() - model.fill.sum()) < 1e-14
    assert new[2] == 0.14  # the first segment is full
    assert new[5] < 0.02 and new[8] < 0.19  # its neighbours gave the material
    assert np.all((new >= 0.0) & (new <= model.vol))
    assert moved > 0.01


def test_repair_keeps_each_pockets_defect_in_the_pocket():
    """A pocket whose refilled cells came out full or empty gives its defect back next to its own surface, not to
    another pocket; a defect larger than the partly filled cells' room empties them and goes on to the next cell."""
    from granlab.solvers.reduced.columns import repair_pockets

    ptr = np.array([0, 3, 6, 9])
    vol = np.array([1.0, 1.0, 0.14, 1.0, 1.0, 0.5, 1.0, 0.6, 0.3])
    old = np.array([1.0, 1.0, 0.128, 1.0, 0.5, 0.0, 1.0, 0.55, 0.0])
    new = np.array([1.0, 1.0, 0.14, 1.0, 0.5, 0.0, 1.0, 0.6, 0.02])  # pockets 0 and 2 gained 0.012 and 0.07
    label = np.array([0, 1, 2])
    left = repair_pockets(ptr, np.arange(9), vol, old, np.ones(3, bool), label, 3, new)
    for q in range(3):
        assert abs(new[3 * q:3 * q + 3].sum() - old[3 * q:3 * q + 3].sum()) < 1e-15
    assert left == 0.0  # nothing left unplaced
    assert new[2] == pytest.approx(0.128, abs=1e-15)  # from the cell at the surface of pocket 0
    assert new[8] == 0.0 and new[7] == pytest.approx(0.55, abs=1e-15)  # pocket 2: its partly filled cell, then the next
    assert np.array_equal(new[3:6], old[3:6])  # pocket 1 had nothing to give or take
    assert np.all((new >= 0.0) & (new <= vol))


def test_steps_where_nothing_slides_cost_no_iteration():
    """Before the angle of repose the pyramid turns rigidly: the step finds heights at rest and keeps the fill, handed
    back as it came (the same array, not a copy) and not written into."""
    from granlab.containers import Pyramid

    container = Pyramid(1.0, 1.0)
    grid = Grid.around(container, 20)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, 0.5)[0]
    s = NewtonSolver(grid, v, 0.7, container=container)
    at_rest = 0
    for t, R in V.rotating((1, 1, 0), 120, 5 / 120):  # 15 degrees, below the angle of repose (35)
        before = fill.copy()
        r = s.step(fill, R.T @ np.array([0.0, 0.0, 1.0]))
        assert r.converged and r.residual <= 1.0
        if r.iterations == 0:
            at_rest += 1
            assert r.fill is fill and np.array_equal(fill, before) and r.moved == 0.0 and r.dissipation == 0.0
        fill = r.fill
    assert at_rest >= 4


def _lattice_run(container, axis, lattice, n=16, steps=6):
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, 0.5)[0]
    s = NewtonSolver(grid, v, 0.7, container=container, lattice=lattice)
    fills = []
    for t, R in V.rotating(axis, 60, steps / 60):
        fill = s.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill
        fills.append(fill)
    return s, fills


def test_the_flow_lattice_lies_along_a_fixed_axis():
    """Under ``lattice = "flow"`` one lattice axis turns onto the axis gravity tilts about (a fixed horizontal axis,
    oblique to the grid here) and stays there to round-off; the carried lattice keeps its first azimuth, 45 degrees
    off it."""
    from granlab.containers import Sphere

    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    flow, _ = _lattice_run(Sphere(1.0), axis, "flow")
    carried, _ = _lattice_run(Sphere(1.0), axis, "carried")
    along = max(abs(float(flow._e1 @ axis)), abs(float(flow._e2 @ axis)))
    assert along == pytest.approx(1.0, abs=1e-12)
    assert max(abs(float(carried._e1 @ axis)), abs(float(carried._e2 @ axis))) < 0.75


def test_the_flow_lattice_changes_nothing_where_the_carried_one_lies_along_the_axis():
    """A drum about its own axis y, a grid axis: the carried lattice already lies along it, and the flow lattice's
    fills are the carried one's bit for bit."""
    a = _lattice_run(Cylinder(1.0, 1.0), (0, 1, 0), "flow", steps=40)[1]
    b = _lattice_run(Cylinder(1.0, 1.0), (0, 1, 0), "carried", steps=40)[1]
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_auto_lattice_follows_the_flow_once_species_ride_the_solver():
    from granlab.containers import Sphere

    container = Sphere(1.0)
    grid = Grid.around(container, 12)
    v = open_fraction(container, grid)
    s = NewtonSolver(grid, v, 0.7, container=container)
    assert s.options.lattice == "auto" and s._lattice == "carried"
    s.follow_flow()
    assert s._lattice == "flow"
    fixed = NewtonSolver(grid, v, 0.7, container=container, lattice="carried")
    fixed.follow_flow()
    assert fixed._lattice == "carried"


def test_level_new_brings_new_full_and_empty_segments_to_their_neighbours():
    """``level_new``: a new empty segment's warm height (its bottom, far above) comes down to its neighbours' level."""
    from granlab.solvers.reduced.interior_point import level_new

    # a row of three unit columns of 4 cells: partly filled (2.0), empty (new), partly filled (2.4)
    ptr = np.array([0, 4, 8, 12])
    vol = np.ones(12)
    fill = np.array([1, 1, 0, 0, 0, 0, 0, 0, 1, 1, 0.4, 0.0])
    nbr = np.array([[-1, 1, -1, -1], [0, 2, -1, -1], [1, -1, -1, -1]])
    h = np.array([2.0, 40.0, 2.4])  # settle() put the empty one at the bottom of its window, here 40
    level_new(ptr, vol, fill, nbr, h, np.array([False, True, False]), 10)
    assert h[1] == pytest.approx(2.2)  # the midpoint of its neighbours, below its bottom
    assert h[0] == 2.0 and h[2] == 2.4  # the others are not moved
    h = np.array([2.0, 1.0, 2.4])  # an empty segment may not rise above its bottom
    level_new(ptr, vol, fill, nbr, h, np.array([False, True, False]), 10)
    assert h[1] == 1.0


def test_a_warm_solve_that_stalled_converges_to_the_cold_solves_answer():
    # the final solve of one step the stress study caught stalling (the slender pyramid, base 0.2, gamma 1.5, rocked,
    # n = 40, step 978): started from the loose solve's cones it cycled across F's kinks for all its 100 iterations
    # (before the safeguards; a fresh numba build sometimes converged, a cached one did not); the restart with cones
    # of its own (solve_heights) caught it, and with the damping of stalled solves and the bridging of gaps between a
    # segment's cells the warm solve itself converges
    from pathlib import Path
    from types import SimpleNamespace

    from granlab.solvers.reduced.interior_point import interior_point, plan_size
    from granlab.solvers.reduced.solver import solve_heights

    d = dict(np.load(Path(__file__).parent / "data" / "stalled_warm_solve.npz"))
    model = SimpleNamespace(ptr=d["ptr"], lo=d["lo"], width=d["width"], vol=d["vol"], fill=d["fill"])
    tol_mass, tol_slope, budget = float(d["tol_mass"]), float(d["tol_slope"]), int(d["max_iterations"])
    order = np.full(plan_size(d["nbr"]), -1, np.int64)
    h, flux = d["h"].copy(), d["flux"].copy()
    result, _ = solve_heights(h, flux, model, d["nbr"], float(d["gamma"]), tol_mass, tol_slope, budget, d["cones"],
                              order.copy())
    assert result.converged, result
    assert result.stationarity <= tol_mass and result.slope_excess <= tol_slope
    cold_h, cold_flux, out = d["h"].copy(), d["flux"].copy(), np.zeros(5)
    interior_point(cold_h, cold_flux, d["ptr"], d["lo"], d["width"], d["vol"], d["fill"], d["nbr"], float(d["gamma"]),
                   tol_mass, tol_slope, budget, out, np.empty((0, 6)), order.copy(), np.empty(0))
    assert out[3]
    # the same optimum within the tolerances: each segment's material within tol_mass
    seg = np.repeat(np.arange(h.size), np.diff(d["ptr"]))

    def held(heights):
        return np.add.reduceat(d["vol"] * np.clip((heights[seg] - d["lo"]) / d["width"], 0.0, 1.0), d["ptr"][:-1])

    assert np.abs(held(h) - held(cold_h)).max() < 2 * tol_mass


def test_a_solve_that_stops_short_is_restarted_unless_told_not():
    # the captured stalled solve of the test above with a budget it cannot converge in: the final solves' restart
    # (cones of their own, RESTART_BUDGET times the budget) runs after it; a loose solve's (restart=False) does not,
    # and hands back the best iterate it met
    from pathlib import Path
    from types import SimpleNamespace

    from granlab.solvers.reduced.interior_point import plan_size
    from granlab.solvers.reduced.solver import solve_heights

    d = dict(np.load(Path(__file__).parent / "data" / "stalled_warm_solve.npz"))
    model = SimpleNamespace(ptr=d["ptr"], lo=d["lo"], width=d["width"], vol=d["vol"], fill=d["fill"])
    counts = {}
    for restart in (True, False):
        h, flux = d["h"].copy(), d["flux"].copy()
        order = np.full(plan_size(d["nbr"]), -1, np.int64)
        result, _ = solve_heights(h, flux, model, d["nbr"], float(d["gamma"]), float(d["tol_mass"]),
                                  float(d["tol_slope"]), 2, d["cones"], order, restart=restart)
        counts[restart] = result.iterations
        assert np.isfinite(h).all() and np.isfinite(flux).all()
    assert counts[False] == 2 < counts[True]


def test_a_pocket_whose_heights_all_leave_their_windows_does_not_jump_away():
    # a loose solve the stress study caught (the slender pyramid, base 0.2, gamma 0.3, fill 0.02, n = 40, before the
    # height moves were bounded): after 12 iterations every height had left the window of cells where F_s curves, so the
    # Newton matrix was the regularisation alone along the pocket's constant mode and one step threw all 100 heights
    # 2e5 cells down (later 2e7 up), where the friction gap stayed at 0.1-0.3 for the remaining 400 iterations
    from pathlib import Path

    import cvxpy as cp

    from granlab.solvers.reduced.interior_point import MAX_MOVE, QUADRANTS, interior_point, plan_size

    d = dict(np.load(Path(__file__).parent / "data" / "flat_pocket_solve.npz"))
    ptr, lo, width, vol, fill, nbr = d["ptr"], d["lo"], d["width"], d["vol"], d["fill"], d["nbr"]
    gamma, tol_mass, S = float(d["gamma"]), float(d["tol_mass"]), d["h"].size
    h, flux, out = d["h"].copy(), d["flux"].copy(), np.zeros(5)
    interior_point(h, flux, ptr, lo, width, vol, fill, nbr, gamma, tol_mass, float(d["tol_slope"]), 100, out,
                   np.empty((0, 6)), np.full(plan_size(nbr), -1, np.int64), np.empty(0))
    assert out[3] and out[0] <= 30, out
    window_lo = np.minimum.reduceat(lo, ptr[:-1])
    window_hi = np.maximum.reduceat(lo + width, ptr[:-1])
    assert (h > window_lo.min() - MAX_MOVE).all() and (h < window_hi.max() + MAX_MOVE).all()

    # the same problem by a conic solver: F_s(h) = sum_k vol_k width_k r((h - lo_k) / width_k) - m_s h, with
    # r(x) = huber(pos(x), 1) / 2 (0 below the cell, x^2 / 2 across it, x - 1/2 above)
    seg = np.repeat(np.arange(S), np.diff(ptr))
    hv = cp.Variable(S)
    objective = cp.sum(cp.multiply(vol * width, 0.5 * cp.huber(cp.pos((hv[seg] - lo) / width), 1.0)))
    objective -= cp.sum(cp.multiply(fill, hv[seg]))
    constraints = []
    for s in range(S):
        for a, b in QUADRANTS:
            parts = [hv[s] - hv[i] for i in (nbr[s, a], nbr[s, b]) if i >= 0]
            if parts:
                constraints.append(cp.norm(cp.hstack(parts)) <= gamma)
    cp.Problem(cp.Minimize(objective), constraints).solve(solver="CLARABEL")

    def held(heights):  # each segment's material below its height
        return np.add.reduceat(vol * np.clip((heights[seg] - lo) / width, 0.0, 1.0), ptr[:-1])

    # each segment within the solve's mass tolerance of the optimum's material
    assert np.abs(held(h) - held(hv.value)).max() < tol_mass


def test_a_segment_no_constraint_reaches_settles_on_its_own():
    # a lone segment (no neighbour, none lists it) beside a pair: its height starts below its cells, where F_s is
    # flat; the Newton step would be |F_s'| / regularisation (in a long box at n = 120, 0.89 cell volumes in such a
    # segment held the whole solve still for 500 iterations)
    from granlab.solvers.reduced.interior_point import interior_point, plan_size

    ptr = np.array([0, 2, 4, 6])
    lo = np.array([0.0, 1.0, 0.0, 1.0, 0.0, 1.0])
    width = np.ones(6)
    vol = np.ones(6)
    fill = np.array([0.9, 0.0, 1.0, 0.6, 1.0, 0.2])
    nbr = np.array([[-1, -1, -1, -1], [-1, 2, -1, -1], [1, -1, -1, -1]])
    h = np.array([-3.0, 1.5, 1.5])
    flux = np.zeros((3, 4, 2))
    out = np.zeros(5)
    interior_point(h, flux, ptr, lo, width, vol, fill, nbr, 0.1, 1e-6, 1e-6, 100, out, np.empty((0, 6)),
                   np.full(plan_size(nbr), -1, np.int64), np.empty(0))
    assert out[3], out
    assert h[0] == pytest.approx(0.9, abs=1e-12)  # its own material, settled
    assert abs(h[1] - h[2]) <= 0.1 + 1e-6 and h[1] + h[2] == pytest.approx(2.0 + 0.8, abs=1e-5)  # the pair levels


def test_cut_cells_below_the_wall_section_are_concentrated_about_their_height():
    from granlab.solvers.reduced.columns import MIN_WIDTH, _cell_intervals

    zeta = np.array([3.0, 4.0, 5.0, 6.0])
    vol = np.array([1.0, 0.2, 0.05, 1e-6])
    cell = np.arange(4)
    lo = np.empty(4)
    width = np.empty(4)
    _cell_intervals(zeta, 0, 4, lo, width, cell, vol, 0.2)
    # the open volume below wall_section is spread over v / wall_section about the cell's height
    np.testing.assert_allclose(width, [1.0, 1.0, 0.25, MIN_WIDTH])
    np.testing.assert_allclose(lo + 0.5 * width, zeta)
    _cell_intervals(zeta, 0, 4, lo, width, cell, vol, 0.0)
    np.testing.assert_allclose(width, 1.0)
    np.testing.assert_allclose(lo, zeta - 0.5)


def test_a_full_sphere_on_a_tilted_axis_converges_at_every_step():
    """A sphere at fill 0.98 turned about (1, 2, 1) (a stress scene): with every cut cell over its unit interval
    (wall_section = 0) step 101 stalled with the balance of a segment whose surface lies in a sliver of a wall cell
    off by 1.7 tolerances; with the default the columns' sections stay >= 0.2 and every step converges, its fill
    within 0.1 % of the material of the unit-interval run's (the two discretisations of the cut cells differ)."""
    from granlab.containers import Sphere

    grid = Grid.around(Sphere(0.5), 24)
    v = open_fraction(Sphere(0.5), grid)
    fills = {}
    for section in (0.0, 0.2):
        solver = NewtonSolver(grid, v, 0.7, container=Sphere(0.5), wall_section=section)
        fill = settled_fill(v, grid, 0.98)[0]
        converged = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the unit-interval run warns at the step that stalls
            for t, R in V.rotating((1, 2, 1), 120, 110 / 120):
                r = solver.step(fill, R.T @ np.array([0.0, 0.0, 1.0]))
                fill = r.fill
                converged.append(r.converged)
        fills[section] = (fill, converged)
    assert all(fills[0.2][1])
    a, b = fills[0.0][0], fills[0.2][0]
    assert abs(a.sum() - b.sum()) < 1e-10 * a.sum()
    assert np.abs(a - b).sum() < 1e-3 * a.sum()


def test_a_step_that_stalls_with_concentrated_slivers_is_solved_again_without(monkeypatch):
    """A step unconverged on columns with ``wall_section > 0`` is solved again with every cut cell over its own unit
    interval; the step takes that solve when it converges (and counts both solves' iterations)."""
    import dataclasses

    grid = Grid.around(Cylinder(0.5, 1.0), 16)
    v = open_fraction(Cylinder(0.5, 1.0), grid)
    original = NewtonSolver._solve
    sections = []

    def stalls_with_slivers(self, fill_open, up, e1, e2, window, built, wall_section):
        out = original(self, fill_open, up, e1, e2, window, built, wall_section)
        sections.append(wall_section)
        if wall_section > 0:  # as if this discretisation had stalled
            return out[:4] + (dataclasses.replace(out[4], converged=False), out[5])
        return out

    monkeypatch.setattr(NewtonSolver, "_solve", stalls_with_slivers)
    solver = NewtonSolver(grid, v, 0.7, container=Cylinder(0.5, 1.0))
    fill = settled_fill(v, grid, 0.5)[0]
    steps = []
    for t, R in V.rotating((0, 1, 0), 24, 8 / 24):
        r = solver.step(fill, R.T @ np.array([0.0, 0.0, 1.0]))
        fill = r.fill
        steps.append(r)
    assert sections and sections[0::2] == [0.2] * (len(sections) // 2) and sections[1::2] == [0.0] * (len(sections) // 2)
    assert all(r.converged for r in steps)
    assert abs(fill.sum() - settled_fill(v, grid, 0.5)[0].sum()) < 1e-10 * fill.sum()


def test_the_lattice_orders_counting_sort_is_the_stable_argsort():
    # _stable_order replaces a numba-compiled np.argsort (kind="mergesort") of the combined key: the same permutation,
    # ties in index order, so the Newton matrix's order (and its factor) is the same as before
    from granlab.solvers.reduced.interior_point import _stable_order

    rng = np.random.default_rng(7)
    for _ in range(40):
        n, ncomp, span = int(rng.integers(1, 400)), int(rng.integers(1, 6)), int(rng.integers(1, 30))
        comp, major, minor = rng.integers(0, ncomp, n), rng.integers(0, span, n), rng.integers(0, span, n)
        expected = np.argsort((comp * span + major) * span + minor, kind="mergesort")
        assert np.array_equal(_stable_order(comp, major, minor, ncomp, span), expected)


def _replay_captured_solve(name, warm_bound, cold_budget):
    """Replay a captured final solve (``tests/data/NAME``) from its warm cones and from cones of its own.

    Asserts that the warm solve converges in at most ``warm_bound`` iterations, fewer than main took on it (the
    capture's ``main_iterations``), that the cold solve converges within ``cold_budget`` times the iteration limit,
    and that both reach the same optimum within the tolerances: each segment's material within 2 tol_mass.
    """
    from pathlib import Path

    from granlab.solvers.reduced.interior_point import interior_point, plan_size

    d = dict(np.load(Path(__file__).parent / "data" / name))
    tol_mass, tol_slope = float(d["tol_mass"]), float(d["tol_slope"])
    order = np.full(plan_size(d["nbr"]), -1, np.int64)
    h, flux, out = d["h"].copy(), d["flux"].copy(), np.zeros(5)
    interior_point(h, flux, d["ptr"], d["lo"], d["width"], d["vol"], d["fill"], d["nbr"], float(d["gamma"]), tol_mass,
                   tol_slope, int(d["max_iterations"]), out, d["cones"], order.copy(), np.empty(0))
    assert out[3] and out[0] <= warm_bound < int(d["main_iterations"]), out
    cold_h, cold_flux, cold_out = d["h"].copy(), d["flux"].copy(), np.zeros(5)
    interior_point(cold_h, cold_flux, d["ptr"], d["lo"], d["width"], d["vol"], d["fill"], d["nbr"], float(d["gamma"]),
                   tol_mass, tol_slope, cold_budget * int(d["max_iterations"]), cold_out, np.empty((0, 6)),
                   order.copy(), np.empty(0))
    assert cold_out[3]
    seg = np.repeat(np.arange(h.size), np.diff(d["ptr"]))

    def held(heights):
        return np.add.reduceat(d["vol"] * np.clip((heights[seg] - d["lo"]) / d["width"], 0.0, 1.0), d["ptr"][:-1])

    assert np.abs(held(h) - held(cold_h)).max() < 2 * tol_mass


def test_a_final_solve_whose_warm_cones_sit_near_their_boundaries_is_recentred():
    # a final solve of the pyramid about its diagonal (n = 32, 1200 steps a revolution, step 442, in the hard phase
    # at 0.30-0.40 revolutions): its warm cones are the loose solve's, whose end is ~2e-5 from the cones' boundaries,
    # and its columns were rebuilt with the loose solve's slope, which moved material (mass balance hundreds of times
    # the tolerance at the start); main (a545e50) took 46 short steps from there. Recentred (RECENTRE_BELOW), it
    # converges in 12 here; the bound of 25 leaves room for a build whose round-off differs (fastmath), far below 46
    _replay_captured_solve("far_warm_solve.npz", warm_bound=25, cold_budget=1)


def _models_equal(a, b):
    """Every array of two column models equal (NaN nowhere in them), and their neighbour lists."""
    for name in ("seg_col", "seg_b", "seg_t", "valid_lo", "valid_hi", "unsettled", "ptr", "cell", "lo", "width", "vol",
                 "fill", "xptr", "xidx", "yptr", "yidx", "col_seg_start", "col_seg_count"):
        x, y = getattr(a, name), getattr(b, name)
        if not (x.shape == y.shape and np.array_equal(x, y)):
            return name
    return None


@pytest.mark.parametrize("kind", ["pyramid", "shelf"])
def test_a_rebuild_with_some_tilts_changed_is_bit_for_bit_a_build_from_nothing(kind):
    """``build_model`` picks again only the windows of the columns whose tilt changed, and the model is the same.

    The second build of a step (the same lattice and fill, a new tilt in some columns) against a build with a fresh
    scratch: every array equal bit for bit; so is a third build with a wider window (all windows picked again) and
    a fourth with another wall section.  On the pyramid (one segment a column) and on a box with an internal shelf
    (columns cut in two).
    """
    from granlab.containers import Pyramid
    from granlab.solvers.reduced import columns as C

    container = Pyramid(1.0, 1.0) if kind == "pyramid" else Box(1.0, 1.0, 1.0)
    grid = Grid.around(container, 20)
    v = open_fraction(container, grid).copy()
    multi = kind == "shelf"
    if multi:  # a shelf four cells thick across half the box, below the surface: its columns are cut in two
        v[6:10, :, :10] = 0.0
    fill_open = settled_fill(v, grid, 0.5)[0].ravel()[np.flatnonzero(v.ravel() > 0)].astype(float)
    cells = C.OpenCells.of(grid, v)
    up = np.array([0.3, -0.2, 0.93])
    up /= np.linalg.norm(up)
    e1, e2 = C.initial_basis(up)
    side = 2 * cells.half_width + 1
    rng = np.random.default_rng(1)
    t1, t2 = rng.uniform(-0.8, 0.8, side * side), rng.uniform(-0.8, 0.8, side * side)
    scratch = {}
    C.build_model(cells, fill_open, up, e1, e2, t1, t2, 2.0, multi, scratch, 0.2)
    changed = rng.random(side * side) < 0.6
    u1, u2 = np.where(changed, t1 + 0.01, t1), t2.copy()
    for args in ((u1, u2, 2.0, 0.2), (u1, u2, 4.0, 0.2), (u1, u2, 4.0, 0.0)):
        again = C.build_model(cells, fill_open, up, e1, e2, *args[:3], multi, scratch, args[3])
        fresh = C.build_model(cells, fill_open, up, e1, e2, *args[:3], multi, {}, args[3])
        assert _models_equal(again, fresh) is None, (args[2:], _models_equal(again, fresh))
    assert multi == bool((fresh.col_seg_count > 1).any())  # the shelf does cut columns


def test_bin_cells_against_numpy():
    """The cells' columns, heights and offsets, and their order by column, against the same sums in numpy."""
    from granlab.containers import Pyramid
    from granlab.solvers.reduced import columns as C

    container = Pyramid(1.0, 1.0)
    grid = Grid.around(container, 16)
    cells = C.OpenCells.of(grid, open_fraction(container, grid))
    up = np.array([0.3, -0.2, 0.93])
    up /= np.linalg.norm(up)
    e1, e2 = C.initial_basis(up)
    n = cells.volume.shape[0]
    side = 2 * cells.half_width + 1
    col, perm, ptr = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(side * side + 1, np.int64)
    z, d1, d2 = np.empty(n), np.empty(n), np.empty(n)
    C.bin_cells(cells.position, e1, e2, up, cells.half_width, col, z, d1, d2, ptr, perm)
    p = cells.position.T
    a, b = np.floor(p @ e1 + 0.5), np.floor(p @ e2 + 0.5)
    column = (a + cells.half_width) * side + (b + cells.half_width)
    np.testing.assert_array_equal(col, column)
    order = np.argsort(column, kind="stable")  # the counting sort keeps the cells' order within a column
    np.testing.assert_array_equal(perm, order)
    np.testing.assert_array_equal(ptr, np.searchsorted(column[order], np.arange(side * side + 1)))
    np.testing.assert_allclose(z, p @ up, rtol=0, atol=1e-12)  # the same sums, maybe in another rounding
    np.testing.assert_allclose(d1, p @ e1 - a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d2, p @ e2 - b, rtol=0, atol=1e-12)


def test_a_run_that_compiles_equals_one_from_the_compile_cache(tmp_path):
    """The first run of a scene compiles the solver's kernels; later runs load them from numba's cache.  Both must
    give the same answer bit for bit: floating-point licences that let the compiler reassociate sums (fastmath
    ``reassoc``) made the two round differently (iterations 2153 against 2163 over the README's first command).  Two
    processes with one empty cache directory: the pyramid of the README's command, one revolution."""
    import os
    import subprocess
    import sys

    import xarray as xr

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "NUMBA_NUM_THREADS": "1"}
    fills = []
    for k in range(2):
        out = tmp_path / f"run{k}.nc"
        subprocess.run([sys.executable, "-c", "from granlab.cli import main; raise SystemExit(main())", "run",
                        "pyramid_diag", "--set", "grid.n=12", "--set", "rotation.steps_per_revolution=24", "--set",
                        "rotation.revolutions=1", "-o", str(out)], env=env, check=True, capture_output=True)
        with xr.open_dataset(out) as ds:
            fills.append(ds.fill.values.copy())
    np.testing.assert_array_equal(fills[0], fills[1])


def test_a_final_solve_whose_height_rests_in_a_gap_of_its_cells_does_not_crawl():
    # a final solve of the pyramid about its diagonal (n = 32, 1200 steps a revolution, step 452, in the hard phase):
    # segment 413's height rests in a gap between its cells' intervals, 0.006 cell above one cell's top, where V_s is
    # flat and V_s - m_s = 0.09 is balanced by the flux from its full neighbours at slope gamma. With the gap
    # curvature taken from F_s' alone that height was held so stiffly that each step's correction went mostly into
    # it and the flux took a few per cent: 100 iterations unconverged, then 109 more in the restart (main, the
    # capture's count). From the whole residual (with the flux) it converges without a restart
    _replay_captured_solve("gap_crawl_solve.npz", warm_bound=40, cold_budget=4)


def _half_box_turned(k):
    """A half-filled unit box at n = 12 turned ``k`` steps of 24 a revolution about y: ``(solver, fill, steps, open
    fraction, grid)``, with ``steps`` the whole half revolution."""
    container = Box(1.0, 1.0, 1.0)
    grid = Grid.around(container, 12)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, 0.5)[0]
    solver = NewtonSolver(grid, v, 0.7, container=container)
    steps = list(V.rotating((0, 1, 0), 24, 0.5))
    for _, R in steps[:k]:
        fill = solver.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill
    return solver, fill, steps, v, grid


def test_a_step_that_stalls_from_the_carried_heights_is_solved_again_from_settled_ones(monkeypatch):
    # the heights and fluxes carried from the last step can be a start from which the interior-point method stalls
    # on a problem it solves from settled heights (the stress study's slender pyramid at fill 0.98); a step that
    # fails with both wall discretisations from the carried start is solved once more without it, and keeps that
    # answer when it converges. Here every solve from a carried start is made to fail.
    import dataclasses

    solver, fill, steps, v, grid = _half_box_turned(8)
    solve = solver._solve
    starts = []

    def failing_when_carried(*args):
        carried = solver._prev is not None
        starts.append(carried)
        out = solve(*args)
        return out[:4] + (dataclasses.replace(out[4], converged=False),) + out[5:] if carried else out

    monkeypatch.setattr(solver, "_solve", failing_when_carried)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _, R in steps[8:]:
            r = solver.step(fill, R.T @ np.array([0.0, 0.0, 1.0]))
            assert r.converged
            fill = r.fill
            if starts and starts[-1] is False:
                break
    assert starts[-3:] == [True, True, False]  # the carried start, the other walls' retry, then the cold start
    assert abs(fill.sum() - settled_fill(v, grid, 0.5)[0].sum()) < 1e-9 * fill.sum()


def test_a_retry_solves_the_step_from_the_surface_normals_the_step_began_with(monkeypatch):
    # a solve's slope sweeps write its surface's normals into the solver; a retry after a failed solve must build its
    # columns with the normals the step began with, not with those of the solve that failed (the stress study's
    # needle drum at gamma 3: its step 23,929 converged with the other walls' discretisation from the step's own
    # normals, and stalled at 1.04 tolerances from the failed solve's)
    import dataclasses

    solver, fill, steps, v, grid = _half_box_turned(8)
    solve = solver._solve
    seen = []

    def first_try_fails(*args):
        entry = solver._normal.copy()
        out = solve(*args)
        seen.append((entry, solver._normal.copy()))
        return out[:4] + (dataclasses.replace(out[4], converged=False),) + out[5:] if len(seen) == 1 else out

    monkeypatch.setattr(solver, "_solve", first_try_fails)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = solver.step(fill, steps[8][1].T @ np.array([0.0, 0.0, 1.0]))
    assert r.converged and len(seen) == 2
    (entry, after_first), (retry_entry, _) = seen
    assert not np.array_equal(entry, after_first, equal_nan=True)  # the failed solve did move the normals
    np.testing.assert_array_equal(retry_entry, entry)
