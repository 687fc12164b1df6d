"""Solver ``alg2``: the paper's 3-D Eq. 14 step by an augmented Lagrangian (ALG2 / ADMM).

The paper's own method (Elperin & Vikhansky, Physica A 303 (2002); ``docs/physics.md``,
section "The 3-D form (solver alg2)"): face fluxes per cell of the container grid, the
continuity equation exact by construction.  The step is solved on the narrow band around
the free surface (``narrow_band``; the band doubles in width and the step is solved again
when material moves at its edge), warm-started from the previous step's multipliers (the
dual potential ``u`` shifted by ``r . (up_k - up_{k-1})`` so it stays consistent with the
turned gravity), and stopped on measured optimality:

* primal feasibility: the new fill ``c - div F`` lies in [0, open fraction] (``tol_primal``,
  in cell volumes);
* dual feasibility: the potential's gradient lies in the shadow of the friction set at every
  cell and grouping (``tol_dual``, in slope units); the set is the half-cylinder K+, which
  forbids upward flux and so leaves no friction-free sideways move on a grid oblique to
  gravity (docs/alg2.md), or the flat disc (``friction_set = "disc"``);
* complementarity: material only where the potential is below zero, void only where it is
  above (``tol_complementarity``, cell lengths, weighted by the fill that violates it);
* friction complementarity: the flux runs where the potential's slope is on the edge of
  the friction set, ``sum sigma(F) - <D u, F>`` per unit flux (``tol_gap``, slope units).

Before iterating, the candidate "nothing moves" (F = 0) is tested with the same measures
against the warm-started potential (right for a surface at rest in the lab) and against
the potential of a plane through the material's surface (right for a surface at rest in
the container, before the first avalanche); when one passes, the step costs no
iteration, which is what makes a state with every slope below the angle of repose stay
exactly still.  Otherwise the iteration starts from the better of the two.

Mass is conserved by construction: the new fill is ``c - div F``.  The box violation that a
finite tolerance leaves (at most ``tol_primal``) is removed by moving that material among
the band's partly filled cells, which keeps the total to round-off.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass

import numba
import numpy as np

from ...parameters import check_fields, parameter
from ..base import SolverError, StepResult
from . import kernels as K
from .narrow_band import narrow_band

log = logging.getLogger(__name__)

#: the penalty stays within these multiples of ``solver.rho`` under the "measures" rule
RHO_RANGE = (1e-4, 1e4)


@dataclass
class Alg2Options:
    """Tolerances and method parameters (scene keys under ``[solver]``)."""

    tol_primal: float = parameter(1e-4, "box violation of the new fill, cell volumes", low=0.0, low_open=True)
    tol_dual: float = parameter(2e-3, "distance of the potential's gradient from the friction set, slope units",
                                low=0.0, low_open=True)
    tol_gap: float = parameter(1e-3, "friction complementarity per unit flux, slope units", low=0.0, low_open=True)
    max_iterations: int = parameter(20000, "ADMM iterations per step", low=1)
    band_width: int = parameter(3, "cells (Chebyshev distance) around the free surface that take part in a step, "
                                "in a container that is not convex", low=0)
    band_width_convex: int = parameter(1, "the band width in a convex container (every vertical line meets it in "
                                       "one segment), widened to the cells the surface can move in the step", low=0)
    rho: float = parameter(1.0, "penalty on p = D u", low=0.0, low_open=True)
    rho_ratio: float = parameter(3.0, "penalty on w = u, relative to rho (centred cells need 0.3: docs/alg2.md)",
                                 low=0.0, low_open=True)
    relax: float = parameter(1.6, "over-relaxation of ADMM", low=0.0, low_open=True, high=2.0, high_open=True)
    tol_complementarity: float = parameter(1e-2, "material where the potential is above 0, void where below, cell lengths",
                                           low=0.0, low_open=True)
    check_every: int = parameter(10, "iterations between two tests of the stopping measures", low=1)
    cg_tol: float = parameter(1e-6, "relative residual of the warm-started conjugate-gradient solve", low=0.0,
                              low_open=True)
    u_solve: str = parameter("cg", "cg: Jacobi-preconditioned, warm-started; splu: one sparse LU a band",
                             choices=("cg", "splu"))
    adapt_rho: bool = parameter(True, "balance primal and dual residuals by rescaling rho (Boyd et al. 2011, 3.4.1)")
    adapt_rule: str = parameter("measures", "measures: balance the stopping measures; residuals: ADMM's own",
                                choices=("measures", "residuals"))
    adapt_every: int = parameter(20, "iterations between two changes of rho under the measures rule", low=1)
    threads: int = parameter(1, "threads of the parallel kernels (numba, at most NUMBA_NUM_THREADS); more than one "
                             "pays only on a machine with idle cores", low=1)
    on_failure: str = parameter("warn", "what an unconverged step does", choices=("warn", "raise"))
    groupings: str = parameter("octants", "octants: symmetric; forward: one-sided", choices=("octants", "forward"))
    cell_energy: str = parameter("stacked", "stacked: material at the bottom of its cell; centred: at its centre",
                                 choices=("stacked", "centred"))
    friction_set: str = parameter("half_cylinder", "half_cylinder: no upward flux (docs/alg2.md); disc: the flat disc",
                                  choices=("half_cylinder", "disc"))

    def __post_init__(self):
        check_fields(self)


def grouping_signs(name: str) -> np.ndarray:
    """Side (+1 or -1) of each axis's face in every grouping: (G, 3)."""
    if name == "forward":
        return np.ones((1, 3))
    if name == "octants":
        return np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], dtype=float)
    raise ValueError(f"solver.groupings must be 'octants' or 'forward', got {name!r}")


def grouping_neighbours(band, signs: np.ndarray) -> np.ndarray:
    """nbr[g, b, a]: the band cell across b's face on side signs[g, a] of axis a, or -1."""
    nbr = np.empty((len(signs), band.size, 3), dtype=np.int32)
    for gi, s in enumerate(signs):
        for a in range(3):
            nbr[gi, :, a] = band.forward[:, a] if s[a] > 0 else band.backward[:, a]
    return nbr


class Alg2Solver:
    """Augmented-Lagrangian solver of Eq. 14 on the container-frame grid."""

    name = "alg2"
    Options = Alg2Options

    def __init__(self, grid, open_frac, gamma, *, container=None, **options):
        self.grid = grid
        self.open_frac = np.asarray(open_frac, dtype=float)
        self.gamma = float(gamma)
        self.options = Alg2Options(**options)
        shape = self.open_frac.shape
        self._origin_cells = np.asarray(grid.origin) / grid.h
        nz, ny, nx = shape
        k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
        self._position = np.stack([i, j, k], axis=-1).reshape(-1, 3) + 0.5 + self._origin_cells
        size = self.open_frac.size
        self._signs = grouping_signs(self.options.groupings)
        self._convex = container is not None and bool(getattr(container, "convex", False))
        #: half the grid's largest extent, cells: the farthest a surface point turning with gravity about the
        #: grid's middle can be from the axis
        self._reach = 0.5 * max(shape)
        self._half = self.options.friction_set == "half_cylinder"
        G = len(self._signs)
        # the multipliers between steps, kept in the frame of the current gravity: the
        # potential and its split w less r . up, the split p less up (_shift_to)
        self._u = None  # dual potential less r . up, cell lengths
        self._w = np.zeros(size)
        self._lam = np.zeros(size)
        # the splits p and fluxes F of the groupings, cell-major (cell, grouping, axis) as the kernels keep them
        self._p = np.zeros((size, G, 3))
        self._F = np.zeros((size, G, 3))  # zero outside the cells of the last band (self._F_cells)
        self._F_cells = np.zeros(0, dtype=np.int64)
        self._band_cache = None  # (width, fill, band, grouping neighbours) of the last band built
        self._up = None
        self._rho = None  # penalty carried from step to step when adapted
        #: what the last step moved, for the species (granlab.mixing.cell_transport): (band cells, forward table, F
        #: as (grouping, cell, axis), grouping signs, band fill before the step, heights along up), or None when it
        #: moved nothing
        self.last_transport = None

    # -- warm start -------------------------------------------------------------------
    def _initial_potential(self, fill, up):
        """u = r.up - s: a plane through the material's free surface (level s by volume)."""
        heights = self._position @ up
        v = self.open_frac.ravel()
        order = np.argsort(heights)
        material = fill.sum()
        cum = np.cumsum(v[order])
        idx = min(int(np.searchsorted(cum, material)), len(order) - 1)
        return heights - heights[order[idx]]

    def _shift_to(self, fill, up):
        """Start from the plane through the surface on the first step; later steps keep the multipliers.

        Turning gravity from ``up_{k-1}`` to ``up_k`` shifts the potential by ``r . (up_k -
        up_{k-1})`` and its split p by ``up_k - up_{k-1}`` (the shift's gradient), which keeps
        them consistent with the turned gravity.  The shifts add up to ``r . up_k`` and
        ``up_k`` plus constants, so the stored values are kept less those (the loads add
        them back on the band): a step costs nothing on the cells outside its band.
        """
        if self._u is None:
            self._u = self._initial_potential(fill.ravel(), up) - self._position @ up
            self._w = self._u.copy()
            self._p -= up[None, None, :]
        self._up = up.copy()

    def _load_potential(self, cells):
        """u on the band's cells, in the frame of the current gravity."""
        return self._u[cells] + self._position[cells] @ self._up

    def _load_splits(self, cells):
        """(w, lam, p, F) on the band's cells, in the frame of the current gravity (only a step that iterates needs them)."""
        return (self._w[cells] + self._position[cells] @ self._up, self._lam[cells].copy(),
                self._p[cells] + self._up[None, None, :], self._F[cells])

    def _store_still(self, cells, u):
        """Keep a certified "nothing moves": the potential u (and w = u), no multiplier of the fill, no flux."""
        lift = self._position[cells] @ self._up
        self._u[cells] = u - lift
        self._w[cells] = u - lift
        self._lam[cells] = 0.0
        self._F[self._F_cells] = 0.0
        self._F_cells = cells[:0]

    def _store(self, cells, u, w, lam, p, F):
        """Keep the band's multipliers for the next step (the inverse of the loads); F is zero off the band."""
        lift = self._position[cells] @ self._up
        self._u[cells] = u - lift
        self._w[cells] = w - lift
        self._lam[cells] = lam
        self._p[cells] = p - self._up[None, None, :]
        self._F[self._F_cells] = 0.0
        self._F[cells] = F
        self._F_cells = cells

    # -- the step ---------------------------------------------------------------------
    def step(self, fill: np.ndarray, up: np.ndarray) -> StepResult:
        """Relax ``fill`` under gravity ``-up`` (container frame); returns the new fill."""
        up = np.asarray(up, dtype=float)
        up = up / np.linalg.norm(up)
        threads = numba.get_num_threads()
        numba.set_num_threads(min(self.options.threads, numba.config.NUMBA_NUM_THREADS))
        try:
            return self._step(fill, up)
        finally:
            numba.set_num_threads(threads)

    def _step(self, fill, up):
        width = self._initial_width(up)
        self._shift_to(fill, up)
        total_iterations = 0
        while True:
            band, closed = self._band(fill, width)
            result, iterations, shell_moved = self._solve_band(fill, up, band, closed)
            total_iterations += iterations
            grown = max(1, 2 * width)
            if not shell_moved or band.size == int((self.open_frac > 0).sum()) or grown > max(self.open_frac.shape):
                break
            width = grown
        result.iterations = total_iterations
        return result

    def _initial_width(self, up):
        """The band width a step starts from (it doubles when material reaches the band's outer layer).

        ``band_width`` in a container that is not convex, where material pouring off an
        overhang may need a path away from the surface that a narrower band would cut.  In a
        convex one ``band_width_convex``, widened to the cells the surface can move in the
        step: the angle gravity turns by times half the grid's extent (``band_width`` on the
        first step, when that angle is unknown).
        """
        o = self.options
        if not self._convex:
            return o.band_width
        if self._up is None:
            return max(o.band_width_convex, o.band_width)
        angle = math.acos(min(1.0, max(-1.0, float(self._up @ up))))
        return max(o.band_width_convex, math.ceil(angle * self._reach - 1e-9))

    def _band(self, fill, width):
        """The narrow band of ``fill`` and its closed faces per grouping, cell-major (cell, grouping, axis).

        The band depends on the fill and the width only, so after a step that moved
        nothing the last one is reused (checked against the fill it was built for).
        """
        cached = self._band_cache
        if cached is not None and cached[0] == width and np.array_equal(cached[1], fill):
            return cached[2], cached[3]
        band = narrow_band(fill, self.open_frac, width, self._origin_cells)
        closed = grouping_neighbours(band, self._signs).transpose(1, 0, 2) < 0
        self._band_cache = (width, fill.copy(), band, closed)
        return band, closed

    def _solve_band(self, fill, up, band, closed):
        o = self.options
        cells = band.cells
        self.last_transport = None
        if band.size == 0:  # no free surface (a full or an empty container): nothing can move
            return StepResult(fill.copy(), 0, 0.0, 0.0, 0.0), 0, False
        fwd, bwd = band.forward, band.backward
        sgn = self._signs
        extent = 1.0 / float(np.abs(up).max()) if o.cell_energy == "stacked" else 0.0
        G = len(sgn)
        c = fill.ravel()[cells].copy()
        v = self.open_frac.ravel()[cells].copy()
        degree = ((fwd >= 0).sum(axis=1) + (bwd >= 0).sum(axis=1)).astype(float)
        u = self._load_potential(cells)
        div = np.zeros(len(cells))

        # the candidate "nothing moves", certified by the warm-started potential (shifted with
        # gravity: right for a surface at rest in the lab) or by the potential of a plane
        # surface (right for a surface at rest in the container, before the first avalanche)
        best = None
        for first in (True, False):
            candidate = u if first else self._planar_candidate(cells, band, c, v, up, extent)
            if candidate is None:
                continue
            ok, residual, _ = self._acceptable(candidate, None, band, c, v, up, div, extent)
            if ok:
                self._store_still(cells, candidate)
                return StepResult(fill.copy(), 0, 0.0, 0.0, 0.0), 0, False
            if best is None or residual < best[0]:
                best = (residual, candidate)
        w, lam, p, F = self._load_splits(cells)
        F[closed] = 0.0
        if best[1] is not u:  # start from the better candidate
            u = best[1].copy()
            w = u.copy()
            lam[:] = 0.0
            F[:] = 0.0

        rho_p = self._rho if self._rho is not None else o.rho
        rhs = np.zeros(len(cells))
        tmp = np.zeros((len(cells), G, 3))
        iterations = 0
        converged = False
        residual = math.inf
        primal_res = dual_res = 0.0
        last_adapt = 0
        lu = screened_laplacian_factor(fwd, o.rho_ratio, G) if o.u_solve == "splu" else None
        load_rho = None  # the penalty tmp = rho_p p - F was formed with (by the last sweep), or None
        while iterations < o.max_iterations:
            rho_w = rho_p * o.rho_ratio
            if load_rho == rho_p:
                K.admm_rhs_of_load(tmp, w, lam, fwd, bwd, sgn, rho_w, rhs)
            else:
                K.admm_rhs(w, lam, p, F, fwd, bwd, sgn, rho_w, rho_p, tmp, rhs)
            if lu is not None:  # (rho_w I + G rho_p L) = rho_p (rho_ratio I + G L): one factor for every rho
                u[:] = lu.solve(rhs / rho_p)
            else:
                K.conjugate_gradient(u, rhs, fwd, bwd, degree, rho_w, G * rho_p, o.cg_tol, 200)
            change, primal = K.admm_sweep(u, w, lam, p, F, fwd, bwd, sgn, c, v, up, self.gamma, self._half, rho_w, rho_p,
                                          o.relax, extent, tmp)
            load_rho = rho_p
            primal_res = max(primal_res, primal)
            dual_res = max(dual_res, rho_p * change)
            iterations += 1
            if o.adapt_rho and o.adapt_rule == "residuals" and iterations % 50 == 0:
                if primal_res > 10 * dual_res:
                    rho_p *= 2.0
                elif dual_res > 10 * primal_res:
                    rho_p /= 2.0
                primal_res = dual_res = 0.0
            if iterations % o.check_every == 0:
                ok, residual, ms = self._acceptable(u, F, band, c, v, up, div, extent)
                if iterations % 200 == 0 and log.isEnabledFor(logging.DEBUG):
                    log.debug("iteration %d, band %d cells, rho %.3g: %s", iterations, band.size, rho_p,
                              {k: f"{x:.2e}" for k, x in ms.items()})
                if ok:
                    converged = True
                    break
                if o.adapt_rho and o.adapt_rule == "measures" and iterations - last_adapt >= o.adapt_every:
                    factor = rho_factor(ms, o)
                    if factor != 1.0 and RHO_RANGE[0] <= rho_p * factor / o.rho <= RHO_RANGE[1]:
                        rho_p *= factor
                        last_adapt = iterations
        _, residual, measures = self._acceptable(u, F, band, c, v, up, div, extent)
        if not converged:
            message = (
                f"alg2 did not converge in {iterations} iterations: box violation "
                f"{measures['box']:.2e} (tol {o.tol_primal:g}), dual infeasibility "
                f"{measures['dual']:.2e} (tol {o.tol_dual:g}), complementarity "
                f"{measures['comp']:.2e}, relative gap {measures['gap']:.2e} (tol {o.tol_gap:g})"
            )
            if o.on_failure == "raise":
                raise SolverError(message)
            warnings.warn(message, RuntimeWarning, stacklevel=3)
        K.grad_t(F, fwd, bwd, sgn, div)
        c_new = repair_box(c + div, v, snap=10 * o.tol_primal)
        new_fill = fill.copy()
        new_fill.ravel()[cells] = c_new
        self._store(cells, u, w, lam, p, F)
        self._rho = rho_p
        self.last_transport = (cells, fwd, np.ascontiguousarray(F.transpose(1, 0, 2)), sgn, c, band.position @ up)
        shell_moved = bool(np.any(np.abs(c_new - c)[band.shell] > 10 * o.tol_primal))
        result = StepResult(
            new_fill, iterations, residual, measures["dissipation"], measures["moved"], converged
        )
        return result, iterations, shell_moved

    def _planar_candidate(self, cells, band, c, v, up, extent):
        """The potential of a plane free surface, r.n / (n.up) plus the constant that matches its fills.

        Before the first avalanche the surface is the settled plane turning with the
        container; this potential certifies it: its gradient n / (n.up) lies in the
        friction disc while the plane is less steep than the angle of repose.  The plane is
        fitted through the surface points: in each partly filled cell the top of its
        material stacked vertically in its layer (or the cell centre, for centred cells),
        and the faces between full and empty neighbours.  The constant makes
        the potential ask each partly filled cell for its own fill.
        """
        ratio = c / v
        partial = (ratio > 1e-6) & (ratio < 1 - 1e-6)
        full = ratio >= 1 - 1e-6
        points = [band.position[partial] + extent * (ratio[partial, None] - 0.5) * up[None, :]]
        for a in range(3):
            n = band.forward[:, a]
            has = n >= 0
            b = np.flatnonzero(has)
            nb = n[has]
            step = (full[b] & (ratio[nb] <= 1e-6)) | (full[nb] & (ratio[b] <= 1e-6))
            points.append(0.5 * (band.position[b[step]] + band.position[nb[step]]))
        pos = np.concatenate(points)
        if len(pos) < 3:
            return None
        centre = pos.mean(axis=0)
        _, sv, vt = np.linalg.svd(pos - centre, full_matrices=False)
        if sv[-1] > 1e-6 * math.sqrt(len(pos)) or sv[1] < 1e-6:
            return None
        normal = vt[-1] if vt[-1] @ up > 0 else -vt[-1]
        along = float(normal @ up)
        if along <= 1e-9:
            return None
        u = (band.position - centre) @ normal / along
        if partial.any():
            u -= float(np.mean(u[partial] + extent * ratio[partial]))
        else:
            u -= 0.5 * extent
        return u

    def _acceptable(self, u, F, band, c, v, up, div, extent):
        """Measured optimality of (u, F); returns (ok, residual, measures).

        ``F = None`` is the candidate "nothing moves": no flux, so ``div`` is zero, the box
        violation is the fill's own and only the dual infeasibility needs the groupings.
        """
        o = self.options
        if F is None:
            div[:] = 0.0
            box = max(float(np.max(-c)), float(np.max(c - v)), 0.0) if len(c) else 0.0
            dual = K.dual_infeasibility(u, band.forward, band.backward, self._signs, up, self.gamma, self._half)
            prim = friction_gap = flux = diss = moved = 0.0
        else:
            box, dual, prim, friction_gap, flux, diss, moved = K.optimality(
                u, F, band.forward, band.backward, self._signs, c, v, up, self.gamma, self._half, div
            )
        c_new = c + div
        if extent > 0:  # the fill the potential asks for, against the fill the flux gives (cell lengths)
            comp_cell = extent * np.abs(np.clip(-u * v / extent, 0, v) - c_new) / v
        else:  # material only where u <= 0, void only where u >= 0, weighted by the fill at fault
            comp_cell = (np.clip(c_new, 0, None) * np.maximum(u, 0) + np.clip(v - c_new, 0, None) * np.maximum(-u, 0)) / v
        comp = float(comp_cell.max()) if len(comp_cell) else 0.0
        # friction complementarity: sigma(F) = <D u, F> where material flows, per unit flux
        gap = abs(friction_gap) / flux if flux > 0 else 0.0
        measures = dict(box=box, dual=dual, comp=comp, gap=gap, dissipation=diss, moved=moved)
        ok = box <= o.tol_primal and dual <= o.tol_dual and comp <= o.tol_complementarity and gap <= o.tol_gap
        residual = max(box / o.tol_primal, dual / o.tol_dual, comp / o.tol_complementarity, gap / o.tol_gap)
        return ok, residual, measures


def screened_laplacian_factor(fwd: np.ndarray, ratio: float, groupings: int):
    """Sparse LU of ``ratio I + groupings L`` on the band (L its graph Laplacian over open faces).

    The u-update's matrix is ``rho_p`` times this one whatever the penalty, so one
    factorisation serves a band's whole solve, across every change of rho.
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    count = fwd.shape[0]
    b, a = np.nonzero(fwd >= 0)
    n = fwd[b, a].astype(np.int64)
    A = sp.coo_matrix((np.full(len(b), -1.0), (b, n)), shape=(count, count))
    A = (A + A.T).tocsr()
    degree = -np.asarray(A.sum(axis=1)).ravel()
    A = groupings * (A + sp.diags(degree)) + ratio * sp.identity(count)
    return splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")


def rho_factor(measures: dict, options: Alg2Options, imbalance: float = 5.0, factor: float = 2.0) -> float:
    """Factor for the penalty rho that balances the stopping measures, each relative to its tolerance.

    The box violation of c + div F is ADMM's dual residual (the u-stationarity that a large
    rho slows down); the dual infeasibility of D u measures the split p = D u, ADMM's primal
    residual (that a small rho slows down).  When one side exceeds the other ``imbalance``
    times and is itself above its tolerance, rho moves by ``factor`` towards the lagging
    side (residual balancing, Boyd et al. 2011, section 3.4.1, on the measures the step is
    stopped by).  Complementarity is left out: it couples both splits, and counting it on
    either side drove rho without bound on steps where it lagged.
    """
    dual_side = measures["box"] / options.tol_primal
    primal_side = measures["dual"] / options.tol_dual
    if dual_side > imbalance * primal_side and dual_side > 1.0:
        return 1.0 / factor
    if primal_side > imbalance * dual_side and primal_side > 1.0:
        return factor
    return 1.0


def repair_box(c_new: np.ndarray, v: np.ndarray, snap: float) -> np.ndarray:
    """Snap fills within ``snap`` of empty or full, clip into [0, v], and keep the sum.

    A finite tolerance leaves dust: cells a few ``tol_primal`` away from empty or full, and
    slightly outside [0, v].  Left alone, dust spreads the interface over the whole band.
    The volume that snapping and clipping remove (or add) is put back into the partly
    filled cells in proportion to their room (or content), so the total changes only by
    round-off.
    """
    out = np.clip(c_new, 0.0, v)
    out[out < snap] = 0.0
    full = out > v - snap
    out[full] = v[full]
    defect = float(c_new.sum() - out.sum())
    if defect == 0.0:
        return out
    partial = (out > 0.0) & (out < v)
    for candidates in (partial, np.ones_like(partial)):
        room = np.where(candidates, (v - out) if defect > 0 else out, 0.0)
        total = float(room.sum())
        if total >= abs(defect):
            return out + defect * room / total
    return c_new  # nowhere to put it: leave the unclipped values (mass first)
