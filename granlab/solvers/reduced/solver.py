"""Solver ``newton``: each Eq. 14 step in its reduced form, the free-surface height of every column segment.

Through its dual (the paper's Eq. 14, Elperin & Vikhansky, Physica A 303 (2002);
``docs/physics.md``, section "The reduced form (solver newton)"), a step is a problem on
the vertical segments of the container, one free-surface height per segment, subject to
the surface's slope never exceeding ``gamma``: about n^2 unknowns instead of the 3-D
form's n^3.  This solver

1. bins the container-frame cells into a lab-frame lattice of vertical columns of the 3-D
   grid's spacing, cut into segments where a column crosses the container more than once
   (``columns``: exact in material, and a column no flux reaches keeps its cells); the
   lattice's axes are carried from step to step by the smallest rotation, and where species
   ride the steps also turned about the vertical to lie along and across the axis gravity
   tilts about (``lattice``: the species move along the lattice's links, so they then
   follow the flow instead of zigzagging across it; the surface is as exact either way);
2. solves for the heights (``interior_point``): the slope bound on the four one-sided
   gradients of every segment (exact for planes of any tilt, mirror-symmetric), a
   weighted projection solved by a primal-dual interior-point method on second-order
   cones, Newton's method on the barrier problem (``interior_point`` says why not a
   semismooth Newton method, which stalls on this degenerate problem);
3. refills the segments whose material changed bottom-up to their new heights.

A step solves twice: a loose solve (``LOOSE`` times the tolerances) finds the new surface
slope, the cells are placed in their columns again with it, and the final solve goes on
from where the loose one ended.

**Steps where nothing slides** (``NewtonSolver._at_rest``): after a step that moved nothing,
heights are sought, each within half the mass tolerance of its segment's own material,
with no quadrant steeper than gamma; where they exist the step is at rest (zero flux, the
fill kept, no iteration).  Before the first avalanche of a run this is the common case,
and it costs a fraction of a solve.

**Stopping.** On measured optimality, in cell units: the mass balance of every segment,
full and empty ones too (``tol_mass``, cell volumes), the slope excess (``tol_slope``,
cells per cell) and the friction gap (``tol_mass * tol_slope``).  A step that stops short
says so (``converged = False``, the residual relative to the tolerances) and warns, or
raises with ``on_failure = "raise"``.  The default ``tol_mass = 1e-3`` is a surface height
error of about 1e-3 cell in open columns (a few times that in cut columns at the walls),
a few thousandths of a degree of slope at n = 32: far below the discretisation's error
(``docs/numerics-details.md`` has the measurements).

**Mass.** Each pocket of material that the step's flux connects holds exactly the
material it held: a pocket is refilled whole or not at all (its segments exchanged the
material), and the solver's tolerance is removed by spreading the pocket's defect over its
partly filled cells, else over the cells next to its surface; cells the flux does not
reach are not touched.

**Limits, refused with a message.** Walls thinner than three cells (the columns cannot tell
their two sides apart); gamma not positive.  The reduced form, like Eq. 14 itself, lets
material cross a ridge of the container when the two sides' levels differ by more than
gamma times the horizontal path between them (the step is a transport problem with no
cost for moving material up through void and back down): that is the model, not a limit
of this solver.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ... import compile_ahead
from ...parameters import check_fields, parameter
from ..base import SolverError, StepResult
from . import columns as C
from . import interior_point as Hs
from . import rest as R

#: container kinds known to be convex (one segment per column at every orientation)
CONVEX_KINDS = frozenset({"box", "cylinder", "sphere", "ellipsoid", "cone", "pyramid"})
#: solves again with the slope the step found, this many times at most (see ``NewtonSolver.step``)
SLOPE_SWEEPS = 1
#: the tolerances of the solves that only find the step's new slope, relative to the final one's: loose enough to
#: save iterations, tight enough (heights a few hundredths of a cell from their optimum) that the final solve, which
#: goes on from there, needs no more than from a tighter start (docs/numerics-details.md, "Design history")
LOOSE = 30.0
#: a step where nothing slides: Gauss-Seidel sweeps of the heights looking for a surface no steeper than gamma, and
#: how far from its own material (times tol_mass) each segment's height may be
REST_SWEEPS = 20
REST_TOL = 0.5
#: how much wider the windows grow where the surface left one: the widened solve goes on from where the last ended
#: and usually accepts that at once, so widening by a little costs no iterations and keeps the windows small
WIDEN = 2.0
#: Gauss-Seidel sweeps that bring the warm heights of new full and empty segments to their neighbours' level
NEW_SWEEPS = 10
#: ``lattice = "flow"``: the smallest tilt of gravity between two steps whose axis the lattice follows (radians), and
#: the smallest turn of the lattice about the vertical (radians; below it the axes are kept as carried)
FLOW_TILT = 1e-9
FLOW_DEADBAND = 1e-9
#: ``lattice = "flow"``: how far apart two successive tilt axes may lie (radians, modulo a quarter turn) for the
#: lattice to follow them
FLOW_AGREE = math.radians(10.0)
#: the steepest surface slope carried from one step to the next (cells per cell)
MAX_TILT = 3.0


@dataclass
class NewtonOptions:
    """Tolerances and method parameters (scene keys under ``[solver]``)."""

    tol_mass: float = parameter(1e-3, "stationarity: mass balance of every segment, cell volumes", low=0.0,
                                low_open=True)
    tol_slope: float = parameter(1e-4, "slope excess over gamma, cells per cell", low=0.0, low_open=True)
    max_iterations: int = parameter(100, "interior-point iterations per solve of the heights (a stalled one: 4x, "
                                         "restarted)", low=1)
    window: float = parameter(2.0, "cells around the surface a step sees, beyond how far the turn can move it",
                              low=0.0, low_open=True)
    wall_section: float = parameter(0.2, "a cut cell with less open volume (cell volumes) is concentrated about its "
                                         "centre height; 0 keeps every cell's own cross-section", low=0.0, high=1.0)
    on_failure: str = parameter("warn", "what an unconverged step does", choices=("warn", "raise"))
    factorisation: str = parameter("auto", "the interior-point method's Cholesky factorisation of its Newton matrix: "
                                           "'band' (the lattice's row order), 'dissection' (supernodal, in a "
                                           "nested-dissection order: fewer operations, a longer first compile) or "
                                           "'auto' (the dissection where the lattice holds DISSECTION_SEGMENTS "
                                           "segments or more)",
                                   choices=("auto", "band", "dissection"))
    lattice: str = parameter("auto", "the columns' lattice axes: 'carried' (moved with the container by the "
                                     "smallest rotation each step), 'flow' (also turned about the vertical so that "
                                     "they lie along and across the axis gravity tilted about, which the avalanches "
                                     "run across) or 'auto' ('flow' where the run carries species, else 'carried')",
                             choices=("auto", "carried", "flow"))

    def __post_init__(self):
        check_fields(self)


class ReducedFormLimit(ValueError):
    """A scene the reduced form cannot express at this grid (solver ``auto`` then runs ``alg2``)."""


def is_convex(container) -> bool:
    """Whether every vertical line meets the container in one segment, at every orientation."""
    if container is None:
        return False
    declared = getattr(container, "convex", None)
    if declared is not None:
        return bool(declared)
    return getattr(container, "kind", None) in CONVEX_KINDS and type(container).__module__ == "granlab.containers"


def thin_walls(open_frac: np.ndarray, thickness: int = 3, reach: int = 3) -> int:
    """Closed cells with open cells on both sides, closer than ``thickness`` cells apart along a grid axis.

    The columns of the reduced form cannot tell such a wall's two sides apart, so a
    container with one is refused.  Returns how many closed cells lie in such walls.
    Only the three axes are looked along: along a diagonal every corner of a wall of any
    thickness (the tip of a shelf) has open cells on both sides one step away, and a
    column that cuts such a corner crosses a sliver of it, not the wall.  A wall oblique
    to the grid is still found: its thickness along some axis is at most sqrt(3) times
    its true thickness.

    A wall separates two spaces; the tip of a solid wedge (the notch between a
    V-blender's arms) does not: its two sides are one space a cell or two above the
    tip, and every fine enough grid resolves a few thin cells there.  So a thin cell
    counts only where its two open sides are not connected (through faces of open
    cells) within the cube of ``reach`` cells about it.  The cells of a wall within
    about ``reach`` cells of its free edge are not counted either; the cells farther in
    are, so a wall of more than a few cells' extent is still found.
    """
    solid = open_frac <= 0.0
    open_cells = open_frac >= 0.5
    inside = np.pad(open_cells, thickness)
    shape = open_frac.shape
    directions = [(1, 0, 0), (0, 1, 0), (0, 0, 1)]

    def shifted(k, d):
        sl = tuple(slice(thickness + k * d[i], thickness + k * d[i] + shape[i]) for i in range(3))
        return inside[sl]

    pairs = [(d, back, ahead) for d in directions for back in range(1, thickness)
             for ahead in range(1, thickness - back + 1)]
    found = np.zeros(shape, dtype=bool)
    for d, back, ahead in pairs:
        found |= solid & shifted(-back, d) & shifted(ahead, d)
    return sum(1 for cell in np.argwhere(found) if _sides_apart(open_cells, cell, pairs, reach))


def _sides_apart(open_cells, cell, pairs, reach):
    """Whether some pair of open cells across ``cell`` (a ``thin_walls`` pair) lies in two spaces within ``reach``."""
    from scipy import ndimage

    lo = np.maximum(cell - reach, 0)
    hi = np.minimum(cell + reach + 1, open_cells.shape)
    labels, _ = ndimage.label(open_cells[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]])
    here = cell - lo
    for d, back, ahead in pairs:
        a, b = here - back * np.array(d), here + ahead * np.array(d)
        if min(a.min(), b.min()) < 0 or np.any(b >= labels.shape) or np.any(a >= labels.shape):
            continue
        la, lb = labels[tuple(a)], labels[tuple(b)]
        if la and lb and la != lb:
            return True
    return False


#: ``factorisation = "auto"`` factors in a nested-dissection order from this many segments on: its factor takes
#: about S^1.5 operations against the band's S^2 (S segments on a lattice about sqrt(S) wide), so it gains more the
#: larger the lattice, and below this size what it gains a step does not repay its first compile within a run
#: (docs/numerics-details.md, "Nested dissection")
DISSECTION_SEGMENTS = 6000
#: a solve that stalls is restarted from cones of its own with this many times the iterations (see ``solve_heights``)
RESTART_BUDGET = 4


def solve_heights(h, flux, model, nbr, gamma, tol_mass, tol_slope, max_iterations, cones, order, scratch=None,
                  restart=True):
    """The step's heights and fluxes, in place in ``h`` and ``flux``, by ``interior_point.interior_point``.

    ``cones`` (the slacks and duals a solve with the same constraints ended on, or empty)
    start the cones where they are given; ``order`` is the plan of these constraints
    (``interior_point.plan_size``: made by the first solve that iterates; or
    ``interior_point.dissection_plan``, for the supernodal factorisation); ``scratch`` the
    float memory the solves' arrays are laid in where it is long enough (None: made).  A
    solve can stall on the mass balance with the slope bound and the friction gap met: from
    warm cones the
    complementarity is already small, so the rounding of ``F_s'``'s kinks is at once at
    its narrowest and Newton's steps cycle across a kink.  Such steps occur in thin and
    narrow containers (needles, long boxes, thin discs, slender pyramids, steep cones,
    nearly full spheres).  A solve that stops short is restarted from the same heights and
    fluxes with cones of its own, whose complementarity starts large and narrows the
    rounding as the solve converges, with ``RESTART_BUDGET`` times the iterations (such a
    restart needs more iterations than a warm solve, rarely more than the normal budget).
    A solve that started from cones of its own already goes on instead, from the best
    iterate it met.  ``restart`` False: no second solve.  A step's loose solves take it:
    they only find the step's slope, a loose solve that stops short hands back its best
    iterate, and the final solve goes on from there with cones of its own, so a restart
    would spend up to ``RESTART_BUDGET`` times the iterations on a start the final solve
    does not need (``docs/numerics-details.md``).  Returns the
    :class:`~granlab.solvers.reduced.interior_point.HeightResult` (the iterations of both
    solves) and the cones the last solve ended on.
    """
    compile_ahead.wait()  # a kernel compiled ahead by the command line's worker is loaded, not compiled again
    h_start, flux_start = h.copy(), flux.copy()
    if scratch is None:
        scratch = np.empty(0)
    out = np.zeros(5)
    dissection = True if order[Hs.KIND] == Hs.DISSECTION else None
    ended = Hs.interior_point(h, flux, model.ptr, model.lo, model.width, model.vol, model.fill, nbr, gamma, tol_mass,
                              tol_slope, max_iterations, out, cones, order, scratch, dissection)
    iterations = int(out[0])
    if not out[3] and restart:
        if cones.shape[0]:
            h[:] = h_start
            flux[:] = flux_start
        # else the solve was already one from cones of its own: going on from the best iterate it handed back,
        # with fresh cones, is not a repeat of its first ``max_iterations``
        out = np.zeros(5)
        ended = Hs.interior_point(h, flux, model.ptr, model.lo, model.width, model.vol, model.fill, nbr, gamma,
                                  tol_mass, tol_slope, RESTART_BUDGET * max_iterations, out, np.empty((0, 6)), order,
                                  scratch, dissection)
        iterations += int(out[0])
    return Hs.HeightResult(h, flux, iterations, out[1], out[2], bool(out[3]), out[4]), ended


class NewtonSolver:
    """The reduced form of Eq. 14: one free-surface height per lab-frame column segment, by an interior-point method."""

    name = "newton"
    Options = NewtonOptions

    def __init__(self, grid, open_frac, gamma, *, container=None, **options):
        gamma = float(gamma)
        if not (math.isfinite(gamma) and gamma > 0):
            raise ValueError(f"newton: gamma must be positive, got {gamma!r}")
        self.grid = grid
        self.open_frac = np.asarray(open_frac, dtype=float)
        self.gamma = gamma
        self.options = NewtonOptions(**options)
        self.multi_segment = not is_convex(container)
        if self.multi_segment:
            walls = thin_walls(self.open_frac)
            if walls:
                raise ReducedFormLimit(
                    f"newton: the container has walls thinner than 3 cells at this grid ({walls} cells); "
                    "the reduced form cannot tell their two sides apart: raise grid.n or use solver 'alg2'"
                )
        self.cells = C.OpenCells.of(grid, self.open_frac)
        side = 2 * self.cells.half_width + 1
        self._normal = np.full((side * side, 3), np.nan)  # surface normal per lattice column, container frame
        self._scratch: dict = {}  # what a step's column builds share (columns.build_model)
        self._compass = None  # (seg_col, nbr) of the last build's segments: nbr is shared by the builds on them
        self._normals_made = 0  # how often _normal was written (the key of _tilt's cache, with the axes)
        self._has_normals = False  # some column of _normal holds a normal
        self._tilt_cache = None
        self._up = None
        self._e1 = self._e2 = None
        self._prev = None  # (seg_col, seg_b, seg_t, h, flux, col_seg_start, col_seg_count) of the last step
        self._model = None
        self._still = True  # the last step moved nothing: this one may be a step where nothing slides
        self._lattice = "flow" if self.options.lattice == "flow" else "carried"  # "auto": follow_flow() may turn it on
        self._tilt_axis = None  # the axis gravity tilted about in the last step (container frame), under "flow"
        #: (model, nbr, flux, touched, h) of the last step that refilled segments, else None (granlab.mixing.column_transport)
        self.last_transport = None

    def __getstate__(self):
        """What a pickle keeps: the state carried between steps, not the builds' caches (scratch arrays, the last
        lattice's segments and neighbours, the carried slope of the last lattice), which the next step remakes bit for
        bit; so a pickle is small and another version of this class, whose caches are laid out otherwise, can read it
        (``studies/step_timing.py`` turns one checkout's stored solver on with another's code)."""
        state = dict(self.__dict__)
        state.update(_scratch={}, _compass=None, _tilt_cache=None)
        state.pop("_fill_open_buffer", None)
        state.pop("_ipm_scratch", None)
        return state

    # -- the lattice and what is carried between steps ---------------------------------
    def _basis(self, up):
        if self._up is None:
            return C.initial_basis(up)
        return C.transport_basis(self._e1, self._e2, self._up, up)

    @property
    def lattice_axes(self) -> str:
        """How the lattice's axes are taken now: ``"flow"`` or ``"carried"`` (the ``lattice`` option, resolved)."""
        return self.__dict__.get("_lattice", "carried")

    def follow_flow(self):
        """Species ride this solver's steps (``granlab.mixing.column_transport``, which moves material along the
        lattice's links): under ``lattice = "auto"`` the lattice follows the flow from now on (``docs/mixing.md``)."""
        if self.options.lattice == "auto":
            self._lattice = "flow"

    def _along_flow(self, up, e1, e2):
        """``(e1, e2)`` turned about ``up`` so that ``e1`` lies along the axis about which gravity tilted since the last
        step (modulo a quarter turn: the lattice is the same under one), or as given.

        The container's turn tilts the surface about that axis, ``old up x up``, so the avalanches it drives run across
        it, along the lattice's other axis: exact for a fixed horizontal axis, whose tilt axis is the rotation axis.
        The axes turn only where two successive tilt axes agree within ``FLOW_AGREE`` (modulo a quarter turn), so
        that one step spanning two segments of a sequence does not turn the lattice there and back.
        """
        if self._up is None:
            return e1, e2
        k = np.cross(self._up, up)
        norm = float(np.linalg.norm(k))
        last = self.__dict__.get("_tilt_axis")
        if norm < FLOW_TILT:
            self._tilt_axis = None
            return e1, e2
        k /= norm
        self._tilt_axis = k
        if last is None:
            return e1, e2
        apart = math.acos(min(1.0, abs(float(k @ last))))
        if min(apart, math.pi / 2 - apart) > FLOW_AGREE:
            return e1, e2
        angle = math.atan2(float(k @ e2), float(k @ e1))
        angle = (angle + math.pi / 4) % (math.pi / 2) - math.pi / 4
        if abs(angle) < FLOW_DEADBAND:
            return e1, e2
        c, t = math.cos(angle), math.sin(angle)
        f1 = c * e1 + t * e2
        f1 -= (f1 @ up) * up
        f1 /= np.linalg.norm(f1)
        return f1, np.cross(up, f1)

    def _tilt(self, up, e1, e2):
        """The last surface's slope in the new lattice, per column (zero where there was none)."""
        key = (self._normals_made, up.tobytes(), e1.tobytes(), e2.tobytes())
        if self._tilt_cache is None or self._tilt_cache[0] != key:
            self._tilt_cache = (key, self._tilt_of(up, e1, e2))
        return self._tilt_cache[1]

    def _tilt_of(self, up, e1, e2):
        g1 = np.empty(self._normal.shape[0])
        g2 = np.empty(self._normal.shape[0])
        C.tilt_of(self._normal, up, e1, e2, MAX_TILT, g1, g2)
        return g1, g2

    def _remember_normals(self, model, h):
        g1 = np.empty(model.size)
        g2 = np.empty(model.size)
        C.surface_slopes(h, model.seg_col, model.seg_b, model.seg_t, self.cells.half_width, model.xptr, model.xidx,
                         model.yptr, model.yidx, g1, g2)
        old = self._tilt(model.up, model.e1, model.e2)
        if C.carry_normals(g1, g2, model.seg_col, old[0], old[1], model.e1, model.e2, model.up, self._normal):
            self._has_normals = True
        self._normals_made += 1

    def _restore_normals(self, normals):
        """Put back the surface normals a step began with (``(normal, has_normals)``), so that a retry solves the
        same step as the first try did: a failed solve's sweeps carry its own slope into ``_normal``, and the columns
        of the retry would be built with it."""
        self._normal[:] = normals[0]
        self._has_normals = normals[1]
        self._normals_made += 1  # a new key for _tilt's cache

    def _warm_start(self, model, nbr=None):
        """Heights and fluxes from the last step's segment in the same column overlapping most; else settled (a full
        or an empty segment at its neighbours' level, ``Hs.level_new``, where ``nbr`` is given)."""
        S = model.size
        h = np.empty(S)
        flux = np.zeros((S, 4, 2))
        have = np.zeros(S, dtype=bool)
        if self._prev is not None:
            pcol, pb, pt, ph, pflux, pstart, pcount = self._prev
            best = C.overlapping(model.seg_col, model.seg_b, model.seg_t, pb, pt, pstart, pcount)
            have = best >= 0
            h[have] = ph[best[have]]
            flux[have] = pflux[best[have]]
        for s in np.flatnonzero(~have):
            mid = 0.5 * (model.seg_b[s] + model.seg_t[s])
            h[s] = Hs.settle(model.ptr, model.lo, model.width, model.vol, model.fill, s, mid)
        if nbr is not None and not have.all():
            Hs.level_new(model.ptr, model.vol, model.fill, nbr, h, ~have, NEW_SWEEPS)
        return h, flux

    def _build(self, fill_open, up, e1, e2, window, wall_section=None):
        tilt = self._tilt(up, e1, e2)
        wall_section = self.options.wall_section if wall_section is None else wall_section
        model = C.build_model(self.cells, fill_open, up, e1, e2, tilt[0], tilt[1], window, self.multi_segment,
                              self._scratch, wall_section)
        if self._compass is not None and self._compass[0] is model.seg_col:
            return model, self._compass[1]  # the same segments (a step's builds share them): the same neighbours
        nbr = model.compass
        if nbr is None:
            nbr = np.full((model.size, 4), -1, np.int64)
            C.compass_neighbours(model.seg_b, model.seg_t, model.seg_col, 2 * self.cells.half_width + 1, model.xptr,
                                 model.xidx, model.yptr, model.yidx, nbr)
        self._compass = (model.seg_col, nbr)
        return model, nbr

    def _fill_open(self, fill):
        """The fill of the open cells, in their order.  Convex containers' builds keep nothing of it between steps, so
        it goes into one buffer (a new array of this size is fresh memory from the system, whose first writes fault);
        the general builds tell a step's fill by the array's identity and get a new one each step."""
        flat = np.asarray(fill, dtype=float).ravel()
        if self.multi_segment:
            return np.ascontiguousarray(flat[self.cells.index])
        buffer = self.__dict__.get("_fill_open_buffer")
        if buffer is None:
            buffer = self._fill_open_buffer = np.empty(self.cells.index.shape[0])
        return np.take(flat, self.cells.index, out=buffer, mode="clip")  # valid indices: "raise" gathers into a buffer first

    # -- the step -----------------------------------------------------------------------
    def step(self, fill: np.ndarray, up: np.ndarray) -> StepResult:
        """Relax ``fill`` under gravity ``-up`` (container frame); returns the new fill.

        Where nothing moves, the result's fill is ``fill`` itself, not a copy: a step never writes into the fill it
        is given, and the run loop writes into neither.
        """
        self.last_transport = None
        up = np.asarray(up, dtype=float)
        up = up / np.linalg.norm(up)
        e1, e2 = self._basis(up)
        if self.__dict__.get("_lattice") == "flow":
            e1, e2 = self._along_flow(up, e1, e2)
        fill_open = self._fill_open(fill)
        turn = 0.0 if self._up is None else math.acos(min(1.0, max(-1.0, float(up @ self._up))))
        window = self.options.window + turn * self.cells.half_width
        if not self.__dict__.get("_has_normals"):  # (a solver pickled before the flag existed has it found)
            self._has_normals = not np.isnan(self._normal).all()
        if not self._has_normals:
            # no surface yet to carry: take the slope from the material itself first
            model, _ = self._build(fill_open, up, e1, e2, window)
            h, _ = self._warm_start(model)
            self._remember_normals(model, h)
        o = self.options
        built = self._build(fill_open, up, e1, e2, window)
        rest = self._at_rest(*built) if self._still else None
        if rest is not None:
            model, nbr = built
            h, (stat, top) = rest
            flux = np.zeros((model.size, 4, 2))
            residual = max(stat / o.tol_mass, top / o.tol_slope)  # the friction gap of zero flux is zero
            # the fill as it stands is the answer: handed back as it came (no copy of the whole fill), and h and
            # flux, made for this step alone, carried as they are
            return self._finish(model, h, flux, up, e1, e2, StepResult(fill, 0, residual, 0.0, 0.0, True), copy=False)
        normals = self._normal.copy(), self._has_normals
        model, nbr, h, flux, result, iterations = self._solve(fill_open, up, e1, e2, window, built, o.wall_section)
        if not result.converged and o.wall_section > 0:
            # the other discretisation of the walls' slivers: a step that stalls with one mostly converges with
            # the other (a sliver's flat F_s against a cell's interval concentrated about its centre height)
            self._restore_normals(normals)
            retry = self._solve(fill_open, up, e1, e2, window, None, 0.0)
            iterations += retry[5]
            if retry[4].converged:
                model, nbr, h, flux, result = retry[:5]
        if not result.converged and self._prev is not None:
            # a cold start: the heights and fluxes carried from the last step can leave the interior-point method a
            # start from which it stalls on a problem it solves from settled heights (the previous step's answer is
            # no longer carried; _finish carries this step's)
            self._prev = None
            self._restore_normals(normals)
            retry = self._solve(fill_open, up, e1, e2, window, None, o.wall_section)
            iterations += retry[5]
            if retry[4].converged:
                model, nbr, h, flux, result = retry[:5]
        converged = result.converged
        residual = max(result.stationarity / o.tol_mass, result.slope_excess / o.tol_slope,
                       result.friction_gap / (o.tol_mass * o.tol_slope))
        if not converged:
            message = (f"newton did not converge: stationarity {result.stationarity:.2e} (tol {o.tol_mass:g} cell "
                       f"volumes), slope excess {result.slope_excess:.2e} (tol {o.tol_slope:g}), friction gap "
                       f"{result.friction_gap:.2e} (tol {o.tol_mass * o.tol_slope:g}) after {result.iterations} "
                       "iterations")
            if o.on_failure == "raise":
                raise SolverError(message)
            warnings.warn(message, RuntimeWarning, stacklevel=2)
        new_fill, moved = self._refill(fill, fill_open, model, nbr, h, flux)
        dissipation = self.gamma * float(np.sqrt((flux**2).sum(axis=2)).sum())
        return self._finish(model, h, flux, up, e1, e2,
                            StepResult(new_fill, iterations, residual, dissipation, moved, converged))

    def _dissects(self, nbr) -> bool:
        """Whether the solves on the segments' lattice ``nbr`` (a row per segment) factor in a nested-dissection order:
        as the ``factorisation`` option says, ``auto`` from ``DISSECTION_SEGMENTS`` segments on."""
        choice = self.options.factorisation
        return choice == "dissection" or (choice == "auto" and nbr.shape[0] >= DISSECTION_SEGMENTS)

    def _solve(self, fill_open, up, e1, e2, window, built, wall_section):
        """The step's loose and final solves on columns built with ``wall_section`` (``built``: the columns already
        built for the first solve, or None): ``(model, nbr, h, flux, result, iterations)``."""
        o = self.options
        iterations = 0
        carried = order = None
        final = False
        for sweep in range(SLOPE_SWEEPS + 2):
            # every solve but the last stops at LOOSE times the tolerances: it only finds the new slope
            loose = 1.0 if final else LOOSE
            while True:
                if built is None:
                    built = self._build(fill_open, up, e1, e2, window, wall_section)
                model, nbr = built
                built = None
                cones = np.empty((0, 6))
                if order is None or not np.array_equal(order[0], nbr):
                    # what the solves derive from the neighbours alone: the band's made by the first one that
                    # iterates, the dissection's (whose length depends on it) at once
                    order = (nbr, Hs.dissection_plan(nbr) if self._dissects(nbr)
                             else np.full(Hs.plan_size(nbr), -1, np.int64))
                if carried is not None and carried[0].shape[0] == model.size:
                    h, flux = carried[0].copy(), carried[1].copy()
                    if np.array_equal(carried[2], nbr):
                        cones = carried[3]  # the same constraints: go on from where the last solve ended
                else:
                    h, flux = self._warm_start(model, nbr)
                start = cones
                scratch = getattr(self, "_ipm_scratch", None)
                result, cones = solve_heights(h, flux, model, nbr, self.gamma, loose * o.tol_mass, loose * o.tol_slope,
                                              o.max_iterations, cones, order[1], scratch, restart=final)
                if scratch is None or order[1][3] > scratch.shape[0]:
                    # the solves' float memory, kept for the next ones (a little more than this one needed)
                    self._ipm_scratch = np.empty(int(1.25 * max(order[1][3], 0)))
                if result.iterations == 0 and result.converged:
                    cones = start  # accepted as it came: (h, flux) are still where those cones left them
                iterations += result.iterations
                outside = (h < model.valid_lo - 1e-9) | (h > model.valid_hi + 1e-9)
                if not outside.any():
                    break
                # the surface left some windows: widen them all and solve again, from where this solve ended
                # (the segments and their constraints are the same, only some windows are wider)
                window = WIDEN * window
                carried = (h, flux, nbr, cones)
            if final:
                break
            # the cells were placed in their columns with the slope of the surface before the step;
            # where the step changed it, place them with the new slope and solve again (warm), so that
            # the cells are refilled under the surface the step found
            before = self._tilt(up, e1, e2)
            self._remember_normals(model, h)
            after = self._tilt(up, e1, e2)
            carried = (h, flux, nbr, cones)
            if sweep >= SLOPE_SWEEPS - 1 or max(float(np.abs(after[0] - before[0]).max()),
                                                float(np.abs(after[1] - before[1]).max())) < 1e-3:
                final = True
        return model, nbr, h, flux, result, iterations

    def _finish(self, model, h, flux, up, e1, e2, result, copy=True):
        """Carry the step's segments, heights, fluxes and surface slope to the next step; returns ``result``
        (``copy = False``: ``h`` and ``flux`` are the step's own, carried without a copy)."""
        if copy:
            h, flux = h.copy(), flux.copy()
        self._prev = (model.seg_col, model.seg_b, model.seg_t, h, flux, model.col_seg_start, model.col_seg_count)
        self._remember_normals(model, h)
        self._up, self._e1, self._e2 = up, e1, e2
        self._model = model
        self._still = result.moved == 0.0
        return result

    def _at_rest(self, model, nbr):
        """Heights at which nothing slides this step and their measures ``(mass balance, slope excess)``, else None
        (the step then solves for them).

        ``rest.rest_ranges`` and ``rest.rest_level`` look for heights each within ``tau =
        REST_TOL * tol_mass`` cell volumes of its segment's own material (a full segment
        anywhere above, an empty one anywhere below) with no quadrant steeper than gamma:
        the segments the surface crosses start at the height their material reaches, the
        others on the plane fitted through those where the surface is a plane to within half
        a cell (at rest, as before the first avalanche), else where the last step left them
        (``_warm_start``).  With zero flux such heights are feasible, the friction gap is zero
        and the mass balance is met to within ``tau``: the solver's stopping test passes
        (``interior_point`` would accept them as its start with no iteration), and since no
        segment's balance is off by the refill's threshold (10 tol_mass) none is refilled:
        the fill as it stands is the step's answer.  With ``tau = 0`` this is the exact
        condition (KKT: every ``F_s'`` zero, slopes feasible, zero flux is the optimum iff
        such heights exist).  ``tau > 0`` because the exact condition fails at full columns
        by the walls whose top cell, of a small open volume, stands above the neighbouring
        surface by half a cell: the exact optimum moves a sliver of it, below the refill's
        threshold, so the solver's answer is the unchanged fill as well.  Not where a segment
        holds a void under material (the refill would settle it) or a height leaves its
        window.
        """
        if model.size == 0 or model.unsettled.any():
            return None
        S = model.size
        h, hlo, hhi, level_lo, level_hi = (np.empty(S) for _ in range(5))
        crossed = np.empty(S, np.bool_)
        tau = REST_TOL * self.options.tol_mass
        side = 2 * self.cells.half_width + 1
        if not R.rest_ranges(model.ptr, model.lo, model.width, model.vol, model.fill, model.seg_col, side, tau, hlo,
                             hhi, h, crossed, level_lo, level_hi, R.rest_scratch(model.ptr)):
            warm, _ = self._warm_start(model, nbr)
            h[~crossed] = warm[~crossed]
        measures = np.zeros(3)
        steep = R.rest_level(model.ptr, model.lo, model.width, model.vol, model.fill, nbr, self.gamma, hlo, hhi, h,
                             REST_SWEEPS, measures)
        if steep > self.gamma or ((h < model.valid_lo) | (h > model.valid_hi)).any():
            return None
        return h, (float(measures[0]), float(measures[1]))

    def _refill(self, fill, fill_open, model, nbr, h, flux):
        """The new fill: the pockets of segments whose material changed (or holding a void) refilled, each exact."""
        S = model.size
        value = np.empty(S)
        excess = np.empty(S)
        curv = np.empty(S)
        Hs.excess(h, model.ptr, model.lo, model.width, model.vol, model.fill, value, excess, curv)
        threshold = 10.0 * self.options.tol_mass
        touched = (np.abs(excess) > threshold) | model.unsettled
        if not touched.any():
            return fill, 0.0  # nothing moved: the fill as it came (``step``)
        label = C.flux_pockets(S, nbr, np.sqrt((flux**2).sum(axis=2)))
        # refill every segment of a pocket that has one to refill: a segment's new material came from (or went
        # to) the others of its pocket, whose own change can be below the threshold; left as they were, their
        # share would be made (or lost) and the repair would have to find it room in the refilled cells, of
        # which there is none where they all came out full or empty
        pockets = int(label.max()) + 1
        refilled = np.zeros(pockets, dtype=bool)
        refilled[label[touched]] = True
        touched = refilled[label]
        new_open = fill_open.copy()
        moved = C.refill(model.ptr, model.cell, model.lo, model.width, model.vol, model.fill, h, touched, new_open)
        left = C.repair_pockets(model.ptr, model.cell, model.vol, model.fill, touched, label, pockets, new_open)
        if left > 1e-12:  # pragma: no cover - the refilled windows always have room for their own defect
            warnings.warn(f"newton: a pocket's mass defect of {left:.3e} cell volumes found no room in its cells",
                          RuntimeWarning, stacklevel=3)
        new_fill = fill.copy()
        new_fill.ravel()[self.cells.index] = new_open
        self.last_transport = (model, nbr, flux, touched, h)
        return new_fill, moved
