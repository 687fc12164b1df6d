"""The step where nothing slides and the single-segment column build: the hand-written kernels against references.

``columns.single_columns`` (two passes over the open cells) against the general build
through the cells ordered by column, bit for bit; ``rest.rest_ranges`` / ``rest.rest_level``
against direct evaluation of ``V_s`` and ``interior_point.measure`` on the same windows,
and the heights it certifies against the slope bound in numpy; the carried slope kernels
(``tilt_of``, ``carry_normals``) and the lattice's transport against the same formulas in
numpy (to rounding: numpy's matrix products sum in another order).
"""

import math

import numpy as np
import pytest

from granlab import verification as V
from granlab.containers import Cylinder, Pyramid, Sphere
from granlab.geometry import Grid, open_fraction, settled_fill
from granlab.solvers.reduced import columns as C
from granlab.solvers.reduced import rest as R
from granlab.solvers.reduced.solver import MAX_TILT, NewtonSolver

MODEL_ARRAYS = ("seg_col", "seg_b", "seg_t", "valid_lo", "valid_hi", "unsettled", "ptr", "cell", "lo", "width", "vol",
                "fill", "xptr", "xidx", "yptr", "yidx", "col_seg_start", "col_seg_count")


def _cells(container, n, fraction=0.5):
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    cells = C.OpenCells.of(grid, v)
    fill_open = settled_fill(v, grid, fraction)[0].ravel()[cells.index].astype(float)
    return cells, fill_open


@pytest.mark.parametrize("container", [Pyramid(1.0, 1.0), Cylinder(1.0, 1.0), Sphere(1.0)],
                         ids=["pyramid", "cylinder", "sphere"])
def test_single_segment_build_is_bit_for_bit_the_general_build(container):
    """Random lattices, random tilts up to 0.8, two windows and wall sections: every array of the model the same, and
    the compass neighbours the single build makes with them are ``compass_neighbours``' of the general build."""
    cells, fill_open = _cells(container, 18)
    side = 2 * cells.half_width + 1
    rng = np.random.default_rng(3)
    scratch = {}
    for trial in range(5):
        up = rng.normal(size=3)
        up /= np.linalg.norm(up)
        e1, e2 = C.initial_basis(up)
        t1, t2 = rng.uniform(-0.8, 0.8, side * side), rng.uniform(-0.8, 0.8, side * side)
        if trial == 0:
            t1[:] = t2[:] = 0.0
        for window, section in ((2.0, 0.2), (4.5, 0.0)):
            single = C.build_model(cells, fill_open, up, e1, e2, t1, t2, window, False, scratch, section)
            general = C._build_cut(cells, fill_open, up, e1, e2, t1, t2, window, False, {}, section)
            for name in MODEL_ARRAYS:
                a, b = getattr(single, name), getattr(general, name)
                assert a.shape == b.shape and np.array_equal(a, b), (trial, window, name)
            compass = np.full((general.size, 4), -1, np.int64)  # the general path's compass neighbours
            C.compass_neighbours(general.seg_b, general.seg_t, general.seg_col, side, general.xptr, general.xidx,
                                 general.yptr, general.yidx, compass)
            assert general.compass is None and np.array_equal(single.compass, compass)


def _held(ptr, lo, width, vol, h):
    """``V_s(h_s)`` of every segment, summed in numpy."""
    seg = np.repeat(np.arange(ptr.shape[0] - 1), np.diff(ptr))
    return np.add.reduceat(vol * np.clip((h[seg] - lo) / width, 0.0, 1.0), ptr[:-1])


def test_rest_ranges_hold_the_material_to_within_tau():
    """Each range's ends hold ``m -+ tau``; the level of a segment whose cells leave a gap is the whole gap."""
    # three unit columns: two partly filled, one whose cells leave a gap of 1.2 above two full cells, one full
    ptr = np.array([0, 4, 8, 11, 14])
    lo = np.array([0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 3.2, 0, 1, 2], dtype=float)
    width = np.ones(14)
    vol = np.array([1, 1, 1, 1, 1, 1, 1, 1, 1, 0.5, 1, 1, 1, 1], dtype=float)
    fill = np.array([1, 1, 0.3, 0, 1, 1, 0.6, 0, 1, 0.5, 0, 1, 1, 1], dtype=float)
    seg_col = np.array([0, 1, 2, 3])  # one row of the lattice (side 100)
    S, tau = 4, 1e-3
    hlo, hhi, h, level_lo, level_hi = (np.empty(S) for _ in range(5))
    crossed = np.empty(S, np.bool_)
    planar = R.rest_ranges(ptr, lo, width, vol, fill, seg_col, 100, tau, hlo, hhi, h, crossed, level_lo, level_hi,
                           R.rest_scratch(ptr))
    assert crossed.tolist() == [True, True, True, False]
    m = np.add.reduceat(fill, ptr[:-1])
    np.testing.assert_allclose(_held(ptr, lo, width, vol, hlo)[:3], m[:3] - tau, atol=1e-12)
    np.testing.assert_allclose(_held(ptr, lo, width, vol, hhi)[:3], m[:3] + tau, atol=1e-12)
    np.testing.assert_allclose(level_lo[:3], [2.3, 2.6, 2.0], atol=1e-12)
    np.testing.assert_allclose(level_hi[:3], [2.3, 2.6, 3.2], atol=1e-12)  # the gap: its material anywhere in it
    assert hlo[3] == pytest.approx(3.0 - tau) and hhi[3] == math.inf  # full: anywhere above m - tau
    # the crossed levels 2.3, 2.6 and [2.0, 3.2] lie on a line within half a cell: the full one is put on it
    assert planar and level_lo[2] <= h[2] <= level_hi[2]
    assert h[3] == pytest.approx(h[1] + (h[1] - h[0]), abs=0.2)


def test_rest_level_certifies_or_refuses_a_row_of_columns():
    """The unit-column row of ``test_newton``: a full column 1.8 above its neighbour is refused, a row of slopes 0.2
    and 0.3 is at rest, with its measures as ``interior_point.measure`` takes them at zero flux."""
    from granlab.solvers.reduced.interior_point import measure

    ptr = np.array([0, 4, 8, 12])
    lo = np.tile(np.arange(4.0), 3)
    width = np.ones(12)
    vol = np.ones(12)
    nbr = np.array([[-1, 1, -1, -1], [0, 2, -1, -1], [1, -1, -1, -1]])
    seg_col = np.array([0, 1, 2])
    for top, at_rest in (([1, 1, 1, 1.0], False), ([1, 1, 0.5, 0], True)):
        fill = np.array([1, 1, 0, 0, 1, 1, 0.2, 0] + top)
        S = 3
        hlo, hhi, h, level_lo, level_hi, out = (np.empty(S) for _ in range(6))
        crossed = np.empty(S, np.bool_)
        R.rest_ranges(ptr, lo, width, vol, fill, seg_col, 100, 0.0, hlo, hhi, h, crossed, level_lo, level_hi,
                      R.rest_scratch(ptr))
        steep = R.rest_level(ptr, lo, width, vol, fill, nbr, 0.7, hlo, hhi, h, 20, out)
        assert (steep <= 0.7) == at_rest
        stat, excess, gap = measure(h, np.zeros((S, 4, 2)), ptr, lo, width, vol, fill, nbr, 0.7)
        assert out[0] == pytest.approx(stat, abs=1e-12) and out[1] == pytest.approx(excess, abs=1e-12) and gap == 0
    np.testing.assert_allclose(h, [2.0, 2.2, 2.5])


def steepest(h, nbr):
    """The largest one-sided gradient ``(h_s - h_a, h_s - h_b)`` over every segment's four quadrants, in numpy."""
    west, east, south, north = (nbr[:, k] for k in range(4))
    top = 0.0
    for a, b in ((west, south), (west, north), (east, south), (east, north)):
        ux = np.where(a >= 0, h - h[a], 0.0)
        uy = np.where(b >= 0, h - h[b], 0.0)
        top = max(top, float(np.max(ux * ux + uy * uy)))
    return math.sqrt(top)


def test_the_rest_test_finds_the_pyramid_at_rest_where_its_heights_are_checked():
    """The pyramid about its diagonal up to 30 degrees (n = 20): every step at rest, and the heights the solver took
    for it checked independently: each within tau of its segment's material, every quadrant within gamma."""
    container = Pyramid(1.0, 1.0)
    grid = Grid.around(container, 20)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, 0.5)[0]
    s = NewtonSolver(grid, v, 0.7, container=container)
    tau = 0.5 * s.options.tol_mass
    checked = []
    at_rest = NewtonSolver._at_rest

    def check(self, model, nbr):
        out = at_rest(self, model, nbr)
        if out is not None:
            h = out[0]
            m = np.add.reduceat(model.fill, model.ptr[:-1])
            total = np.add.reduceat(model.vol, model.ptr[:-1])
            held = _held(model.ptr, model.lo, model.width, model.vol, h)
            off = np.where(m >= total, np.minimum(held - m, 0), np.where(m <= 0, np.maximum(held - m, 0), held - m))
            assert np.abs(off).max() <= tau * (1 + 1e-9)
            assert steepest(h, nbr) <= self.gamma + 1e-12
            checked.append(out[1])
        return out

    NewtonSolver._at_rest = check
    try:
        for t, Rm in V.rotating((1, 1, 0), 120, 10 / 120):  # 30 degrees
            before = fill.copy()
            r = s.step(fill, Rm.T @ np.array([0.0, 0.0, 1.0]))
            assert r.iterations == 0 and np.array_equal(r.fill, before)
            fill = r.fill
    finally:
        NewtonSolver._at_rest = at_rest
    assert len(checked) == 10


def test_carried_slopes_against_numpy():
    """``tilt_of`` and ``carry_normals`` against the same formulas in numpy (to rounding), NaN rows kept out."""
    rng = np.random.default_rng(0)
    N = 500
    normal = rng.normal(size=(N, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    normal[::7] = np.nan
    normal[3, 1] = np.nan  # one component not known: no normal either
    up = rng.normal(size=3)
    up /= np.linalg.norm(up)
    e1, e2 = C.initial_basis(up)
    g1, g2 = np.empty(N), np.empty(N)
    C.tilt_of(normal, up, e1, e2, MAX_TILT, g1, g2)
    nz = normal @ up
    with np.errstate(invalid="ignore", divide="ignore"):
        a, b = -(normal @ e1) / nz, -(normal @ e2) / nz
    bad = ~np.isfinite(a) | ~np.isfinite(b) | (nz <= 0)
    a[bad] = b[bad] = 0.0
    np.testing.assert_allclose(g1, np.clip(a, -MAX_TILT, MAX_TILT), rtol=0, atol=1e-13)
    np.testing.assert_allclose(g2, np.clip(b, -MAX_TILT, MAX_TILT), rtol=0, atol=1e-13)
    S = 200
    s1, s2 = rng.normal(size=S) * 0.5, rng.normal(size=S) * 0.5
    s1[::5] = np.nan
    s2[::7] = np.nan
    seg_col = rng.choice(N, S, replace=False)
    old1, old2 = rng.normal(size=N), rng.normal(size=N)
    known = np.isfinite(s1) | np.isfinite(s2)
    col = seg_col[known]
    a = np.where(np.isfinite(s1[known]), s1[known], old1[col])
    b = np.where(np.isfinite(s2[known]), s2[known], old2[col])
    n = -a[:, None] * e1 - b[:, None] * e2 + up
    expected = np.full((N, 3), np.nan)
    expected[col] = n / np.linalg.norm(n, axis=1)[:, None]
    got = np.full((N, 3), np.nan)
    assert C.carry_normals(s1, s2, seg_col, old1, old2, e1, e2, up, got) == known.sum()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)


def test_transport_basis_against_rodrigues_in_numpy():
    """The lattice's axes carried to a new up: orthonormal, perpendicular to it, and numpy's rotation to rounding."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        e1, e2 = C.initial_basis(u)
        w = u + rng.normal(size=3) * 10 ** rng.uniform(-4, 0)
        w /= np.linalg.norm(w)
        f1, f2 = C.transport_basis(e1, e2, u, w)
        axis = np.cross(u, w)
        k = axis / np.linalg.norm(axis)
        c = float(u @ w)
        s = float(np.linalg.norm(axis))
        ref = e1 * c + np.cross(k, e1) * s + k * (k @ e1) * (1 - c)
        ref -= (ref @ w) * w
        ref /= np.linalg.norm(ref)
        np.testing.assert_allclose(f1, ref, rtol=0, atol=1e-15)
        np.testing.assert_allclose(f2, np.cross(w, ref), rtol=0, atol=1e-15)
        assert abs(f1 @ w) < 1e-15 and abs(f2 @ w) < 1e-15 and abs(f1 @ f2) < 1e-15


def test_a_pickled_solver_goes_on_bit_for_bit():
    """A pickle keeps the state carried between steps, not the builds' caches: the solver read back from it turns on
    through the first flow exactly as the one it was made from."""
    import pickle

    container = Pyramid(1.0, 1.0)
    grid = Grid.around(container, 12)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, 0.5)[0]
    s = NewtonSolver(grid, v, 0.7, container=container)
    ups = [Rm.T @ np.array([0.0, 0.0, 1.0]) for _, Rm in V.rotating((1, 1, 0), 60, 16 / 60)]
    for up in ups[:8]:
        fill = s.step(fill, up).fill
    copy = pickle.loads(pickle.dumps(s))
    assert copy._scratch == {} and copy._compass is None
    a = b = fill
    moved = 0.0
    for up in ups[8:]:
        ra, rb = s.step(a, up), copy.step(b, up)
        a, b = ra.fill, rb.fill
        moved += ra.moved
        assert np.array_equal(a, b) and ra.iterations == rb.iterations
    assert moved > 0  # the steps compared include flowing ones
