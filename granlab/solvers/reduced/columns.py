"""Columns along gravity: the container-frame cells seen as vertical segments of a lab-frame lattice.

The reduced form of the paper's Eq. 14 (``docs/physics.md``, section "The reduced form
(solver newton)") lives on the segments of vertical lines inside the container.  Here a
step's lines form a square lattice of spacing ``h`` (the 3-D grid's) in the plane
perpendicular to gravity, fixed in the lab frame: its axes are carried
from step to step by parallel transport along the path of ``up``, which for a rotation
about a fixed horizontal axis keeps them fixed in the lab.  All lengths here are in cells.

**Cells to columns.** Every open cell belongs to the lattice column nearest its centre (the
cells whose centres project into the column's square), at the height ``z`` of its centre
along ``up``.  A cell's open volume is taken as spread evenly over ``[zeta - 1/2,
zeta + 1/2]``, where ``zeta = z - g . d`` is its height relative to the local surface slope
``g`` (carried from the last step) at its offset ``d`` from the column's axis: a plane
surface of any tilt is then represented by the columns exactly, whatever the binning (only
cells near the surface are partly filled, and those sit at different offsets).  Binning a
rotated grid spaces a column's cells unevenly, so their unit intervals need not tile the
segment: they may overlap or leave gaps, and the volume below a height is nondecreasing
through the segment, flat in a gap (where the interior-point method gives a height the
curvature that carries it out, ``interior_point._linearise``).  Unit intervals rather than
intervals from midpoint to midpoint between a column's cells, which tile the segment but
make each cell's fill depend on its neighbours in the column and roughen the surface.  A
cell the container cuts to less than ``wall_section`` of its volume has that volume
concentrated about its centre height instead: spread over the whole slab, such a sliver
leaves its segment's balance all but flat, where the interior-point method stalls (both
in ``_cell_intervals``).

The material of a column, and the volume below any height, are sums over its cells, so
refilling a column to the height the step finds conserves its material exactly, and a
column that no flux reaches keeps its cells untouched (the container-frame fill turns
with the container exactly, as material at rest does).

**Segments.** A column whose cells leave a vertical gap of two or more cells (a wall of the
container in between) is cut there into segments, each a node of its own; a segment is
joined to the segments of the four neighbouring columns that overlap it in height.  For a
convex container every column is one segment, at every orientation.

**Windows.** Only cells near the surface enter a step: the cells of a segment from ``K``
cells below its lowest not-full cell to ``K`` above its highest not-empty one (the window).
Those below are full and those above empty, and stay so while the surface stays inside
the window's valid range, which the solver checks after each step (and widens the windows
where it left them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

#: a column's cells leaving this many empty unit bins in a row are cut into two segments
GAP_BINS = 2
#: a segment whose lowest not-full and highest not-empty cells lie this far apart holds a void under material
UNSETTLED = 2.5
#: the narrowest height interval a wall cell's volume is concentrated over (cells; see ``_cell_intervals``)
MIN_WIDTH = 1e-3


def transport_basis(e1: np.ndarray, e2: np.ndarray, old_up: np.ndarray, new_up: np.ndarray):
    """Carry the lattice axes ``(e1, e2)`` (perpendicular to ``old_up``) to ``new_up`` by the smallest rotation.

    In scalar arithmetic: numpy's calls on 3-vectors cost more than their sums.
    """
    ax, ay, az = (float(v) for v in old_up)
    bx, by, bz = (float(v) for v in new_up)
    kx, ky, kz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    s = math.sqrt(kx * kx + ky * ky + kz * kz)
    c = ax * bx + ay * by + az * bz
    if s < 1e-15 and c > 0:
        return e1.copy(), e2.copy()
    if s < 1e-9:  # turned over: no smallest rotation, start again from the projection
        return initial_basis(new_up, e1)
    kx, ky, kz = kx / s, ky / s, kz / s
    vx, vy, vz = (float(v) for v in e1)
    kv = (kx * vx + ky * vy + kz * vz) * (1.0 - c)
    # Rodrigues' rotation of e1 about k by the angle between the two up vectors
    fx = vx * c + (ky * vz - kz * vy) * s + kx * kv
    fy = vy * c + (kz * vx - kx * vz) * s + ky * kv
    fz = vz * c + (kx * vy - ky * vx) * s + kz * kv
    along = fx * bx + fy * by + fz * bz
    fx, fy, fz = fx - along * bx, fy - along * by, fz - along * bz
    r = math.sqrt(fx * fx + fy * fy + fz * fz)
    fx, fy, fz = fx / r, fy / r, fz / r
    return np.array([fx, fy, fz]), np.array([by * fz - bz * fy, bz * fx - bx * fz, bx * fy - by * fx])


def initial_basis(up: np.ndarray, hint=(1.0, 0.0, 0.0)):
    """Lattice axes for ``up``: the projection of ``hint`` (else of y) and the axis completing a right-handed frame."""
    for v in (np.asarray(hint, dtype=float), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])):
        f1 = v - np.dot(v, up) * up
        n = float(np.linalg.norm(f1))
        if n > 1e-6:
            f1 /= n
            return f1, np.cross(up, f1)
    raise ValueError("no lattice axis perpendicular to up")  # pragma: no cover


@dataclass
class OpenCells:
    """The open cells of the container-frame grid, with their centres in cells from a reference cell centre."""

    index: np.ndarray  # flat index into the grid of each open cell
    position: np.ndarray  # (3, n) centre minus the reference centre, in cells (x, y, z)
    volume: np.ndarray  # open fraction
    half_width: int  # lattice columns span -half_width..half_width along each axis

    @classmethod
    def of(cls, grid, open_frac: np.ndarray) -> "OpenCells":
        """The open cells; the reference is the cell centre nearest the container-frame origin.

        Taking a cell centre as the lattice's origin puts the lattice lines through cell
        centres whenever ``up`` is along a grid axis, so no cell sits on a column boundary.
        """
        nz, ny, nx = open_frac.shape
        flat = np.flatnonzero(open_frac.ravel() > 0)
        k, j, i = np.unravel_index(flat, open_frac.shape)
        origin = np.asarray(grid.origin) / grid.h  # cell units
        ref = np.floor(-origin).astype(int)  # index of the cell holding the origin
        ref = np.clip(ref, 0, np.array([nx, ny, nz]) - 1)
        position = np.stack([i - ref[0], j - ref[1], k - ref[2]]).astype(float)
        reach = float(np.sqrt((position**2).sum(axis=0)).max()) if flat.size else 0.0
        return cls(flat.astype(np.int64), np.ascontiguousarray(position),
                   open_frac.ravel()[flat].astype(float), int(math.ceil(reach)) + 2)


@dataclass
class ColumnModel:
    """One step's segments: their windows of cells, their neighbours, and where their cells are."""

    up: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    window_k: float
    seg_col: np.ndarray  # lattice column of each segment
    seg_b: np.ndarray  # bottom and top of the segment's cells (cells)
    seg_t: np.ndarray
    valid_lo: np.ndarray  # the windows describe the segment for surface heights in [valid_lo, valid_hi]
    valid_hi: np.ndarray
    unsettled: np.ndarray  # material stands over a void in the segment
    ptr: np.ndarray  # window cells of segment s: ptr[s]:ptr[s+1], in order of height
    cell: np.ndarray  # open-cell index of each window cell
    lo: np.ndarray  # the cell's volume is spread over heights [lo, lo + width]
    width: np.ndarray
    vol: np.ndarray
    fill: np.ndarray
    xptr: np.ndarray  # neighbours along the lattice's first axis (CSR)
    xidx: np.ndarray
    yptr: np.ndarray
    yidx: np.ndarray
    col_seg_start: np.ndarray  # segments of lattice column c: col_seg_start[c] : + col_seg_count[c]
    col_seg_count: np.ndarray
    compass: np.ndarray | None = None  # (W, E, S, N) neighbour of each segment where the build made them, else None

    @property
    def size(self) -> int:
        return self.seg_col.shape[0]


@numba.njit(cache=True)
def bin_cells(position, e1, e2, up, half_width, col, z, d1, d2, col_ptr, perm):
    """Column, height and offset from the column's axis of every open cell; cells sorted by column.

    ``col_ptr``/``perm`` list the cells of each lattice column (a counting sort): the
    ``k``-th cell in column order is open cell ``perm[k]``.
    """
    n = position.shape[1]
    side = 2 * half_width + 1
    ncol = side * side
    for c in range(ncol + 1):
        col_ptr[c] = 0
    for i in range(n):
        x, y, w = position[0, i], position[1, i], position[2, i]
        p1 = x * e1[0] + y * e1[1] + w * e1[2]
        p2 = x * e2[0] + y * e2[1] + w * e2[2]
        a = math.floor(p1 + 0.5)
        b = math.floor(p2 + 0.5)
        d1[i] = p1 - a
        d2[i] = p2 - b
        z[i] = x * up[0] + y * up[1] + w * up[2]
        c = (int(a) + half_width) * side + (int(b) + half_width)
        col[i] = c
        col_ptr[c + 1] += 1
    for c in range(ncol):
        col_ptr[c + 1] += col_ptr[c]
    at = col_ptr[:ncol].copy()
    for i in range(n):
        c = col[i]
        perm[at[c]] = i
        at[c] += 1


@numba.njit(cache=True)
def _segment_bins(z, lo, hi, multi, bins, seg_of_bin):
    """Cut one column's cells (``lo:hi`` in column order) at runs of ``GAP_BINS`` empty unit bins.

    Returns ``(segments, zmin, bins used)``; ``seg_of_bin[k]`` is the segment of bin ``k``
    (heights ``zmin + k .. zmin + k + 1``).
    """
    zmin = math.inf
    zmax = -math.inf
    for k in range(lo, hi):
        zmin = min(zmin, z[k])
        zmax = max(zmax, z[k])
    nbins = int(zmax - zmin) + 1
    if not multi or nbins > bins.shape[0]:
        for k in range(min(nbins, bins.shape[0])):
            seg_of_bin[k] = 0
        return 1, zmin, nbins
    for k in range(nbins):
        bins[k] = False
    for k in range(lo, hi):
        bins[int(z[k] - zmin)] = True
    nseg = 0
    empty = 0
    for k in range(nbins):
        if bins[k]:
            if empty >= GAP_BINS and k > 0:
                nseg += 1
            empty = 0
        else:
            empty += 1
        seg_of_bin[k] = nseg
    return nseg + 1, zmin, nbins


@numba.njit(cache=True)
def cut_segments(col_ptr, z, multi, seg_col, seg_b, seg_t, col_seg_start, col_seg_count, cell_seg, bins,
                 seg_of_bin):
    """Cut every column into segments (from the cells' heights alone); returns the number of segments.

    Cells are in column order (``bin_cells``).  Segment ``s`` is in column ``seg_col[s]``
    and spans the heights ``seg_b[s]..seg_t[s]`` of its cells' slabs; a column's segments
    are ``col_seg_start[c] : + col_seg_count[c]``, bottom up, and ``cell_seg[k]`` is the
    segment within its column of cell ``k`` (written only for columns of two or more).
    """
    ncol = col_ptr.shape[0] - 1
    nseg = 0
    for c in range(ncol):
        lo, hi = col_ptr[c], col_ptr[c + 1]
        col_seg_start[c] = nseg
        col_seg_count[c] = 0
        if hi == lo:
            continue
        count = 1
        if multi:
            count, zmin, nbins = _segment_bins(z, lo, hi, multi, bins, seg_of_bin)
            if count > 1:
                for k in range(lo, hi):
                    cell_seg[k] = seg_of_bin[min(int(z[k] - zmin), nbins - 1)]
        col_seg_count[c] = count
        for q in range(count):
            s = nseg
            nseg += 1
            seg_col[s] = c
            b = math.inf
            t = -math.inf
            for k in range(lo, hi):
                if count > 1 and cell_seg[k] != q:
                    continue
                b = min(b, z[k] - 0.5)
                t = max(t, z[k] + 0.5)
            seg_b[s] = b
            seg_t[s] = t
    return nseg


@numba.njit(cache=True)
def window_segments(redo, col_ptr, z, d1, d2, fill, vol, tilt1, tilt2, window_k, col_seg_start, col_seg_count,
                    cell_seg, valid_lo, valid_hi, unsettled, win_start, win_count, cell_store, zeta_store, lo_store,
                    width_store, zeta_cell, wall_section):
    """Pick the window of cells of every segment of the columns ``c`` with ``redo[c]``; the others are left as they are.

    Cells are in column order (``bin_cells``), segments as ``cut_segments`` made them.  A
    cell's height relative to the local slope is ``zeta = z - tilt1 d1 - tilt2 d2`` (its
    column's tilt).  Window cells are written in order of ``zeta`` in place over the
    column's slice of column order (``cell_store``: their places in column order,
    ``zeta_store``, and their intervals in ``lo_store``/``width_store``, at
    ``win_start[s]``, ``win_count[s]`` of them): a column's windows depend on its own
    cells, tilt and fill alone, so a column not redone keeps windows bit for bit.
    """
    ncol = col_ptr.shape[0] - 1
    for c in range(ncol):
        count = col_seg_count[c]
        if not redo[c] or count == 0:
            continue
        lo, hi = col_ptr[c], col_ptr[c + 1]
        g1 = tilt1[c]
        g2 = tilt2[c]
        if count > 1:
            for k in range(lo, hi):
                zeta_cell[k] = z[k] - g1 * d1[k] - g2 * d2[k]
        write = lo
        for q in range(count):
            s = col_seg_start[c] + q
            za = math.inf  # lowest not-full cell
            zb = -math.inf  # highest not-empty cell
            zlo = math.inf
            zhi = -math.inf
            for k in range(lo, hi):
                if count > 1:
                    if cell_seg[k] != q:
                        continue
                    zc = zeta_cell[k]
                else:
                    zc = z[k] - g1 * d1[k] - g2 * d2[k]
                    zeta_cell[k] = zc
                zlo = min(zlo, zc)
                zhi = max(zhi, zc)
                if fill[k] < vol[k]:
                    za = min(za, zc)
                if fill[k] > 0.0:
                    zb = max(zb, zc)
            unsettled[s] = za < math.inf and zb > -math.inf and zb - za > UNSETTLED
            if za == math.inf:
                za = zhi
            if zb == -math.inf:
                zb = zlo
            wlo = min(za, zb) - window_k
            whi = max(za, zb) + window_k
            below = -math.inf
            above = math.inf
            win_start[s] = write
            for k in range(lo, hi):
                if count > 1 and cell_seg[k] != q:
                    continue
                zc = zeta_cell[k]
                if zc < wlo:
                    below = max(below, zc)
                elif zc > whi:
                    above = min(above, zc)
                else:
                    # insertion into the window, kept in order of height
                    j = write
                    while j > win_start[s] and zeta_store[j - 1] > zc:
                        cell_store[j] = cell_store[j - 1]
                        zeta_store[j] = zeta_store[j - 1]
                        j -= 1
                    cell_store[j] = k
                    zeta_store[j] = zc
                    write += 1
            win_count[s] = write - win_start[s]
            first = win_start[s]
            _cell_intervals(zeta_store, first, write, lo_store, width_store, cell_store, vol, wall_section)
            valid_lo[s] = lo_store[first] if below > -math.inf else -math.inf
            valid_hi[s] = lo_store[write - 1] + width_store[write - 1] if above < math.inf else math.inf


@numba.njit(cache=True)
def _cell_intervals(zeta, first, end, lo, width, cell, vol, wall_section):
    """Height interval of each window cell: around its height relative to the local slope, a unit one where it can.

    A cell is filled from the bottom of its vertical slab up to the surface (the stacked
    cell of the 3-D solver): the fill of a cell under a plane surface is then the fraction
    of its slab below that plane, whatever the binning, so the 3-D fill field carries the
    surface's sub-cell position exactly.  (Intervals tiling the segment, from midpoint to
    midpoint between a column's cells, keep the volume below a height strictly increasing
    but make each cell's fill depend on its neighbours in the column: the surface comes
    out rough, a fifth of a cell from the plane in the drum.)

    A wall cell whose open volume ``v`` is below ``wall_section`` (cell volumes) has it
    concentrated over the interval of width ``v / wall_section`` about its centre height
    instead, so that no height of a segment sees a cross-section between 0 and
    ``wall_section``: over a unit interval such a sliver (a corner of a cell the container
    cuts) made ``F_s`` all but flat while its segment's balance was off by about the
    sliver's volume, which the interior-point method could settle only through a cone it
    held away from its bound, and it stalled there.  Where in its slab a cut cell's open
    part lies is not known to the columns either way; a gap of zero cross-section is what
    the interior-point method's gap curvature handles.  With ``wall_section = 0`` every
    cell keeps its unit interval.
    """
    for k in range(first, end):
        w = _interval_width(vol[cell[k]], wall_section)
        lo[k] = zeta[k] - 0.5 * w
        width[k] = w


@numba.njit(cache=True)
def _interval_width(v, wall_section):
    """The width of the height interval of a window cell of open volume ``v`` (``_cell_intervals``)."""
    if wall_section > 0.0:
        return min(1.0, max(v / wall_section, MIN_WIDTH))
    return 1.0


@numba.njit(cache=True)
def compact_windows(win_start, win_count, nseg, cell_store, lo_store, width_store, fill, vol, ptr, cell, lo, width,
                    wvol, wfill):
    """Window cells of all segments as one CSR list (``ptr``), with their intervals, open volumes and fills."""
    ptr[0] = 0
    for s in range(nseg):
        ptr[s + 1] = ptr[s] + win_count[s]
    for s in range(nseg):
        src = win_start[s]
        dst = ptr[s]
        for k in range(win_count[s]):
            i = cell_store[src + k]
            cell[dst + k] = i
            lo[dst + k] = lo_store[src + k]
            width[dst + k] = width_store[src + k]
            wvol[dst + k] = vol[i]
            wfill[dst + k] = fill[i]


@numba.njit(cache=True)
def segment_neighbours(nseg, half_width, seg_col, seg_b, seg_t, col_seg_start, col_seg_count, axis, ptr, idx):
    """Neighbours of every segment along one lattice axis (0: first, 1: second): overlapping in height.

    Fills the CSR ``ptr``/``idx`` (``idx`` sized for the worst case); returns the count.
    """
    side = 2 * half_width + 1
    ptr[0] = 0
    n = 0
    for s in range(nseg):
        c = seg_col[s]
        a = c // side
        b = c - a * side
        for step in (-1, 1):
            aa = a + step if axis == 0 else a
            bb = b + step if axis == 1 else b
            if aa < 0 or aa >= side or bb < 0 or bb >= side:
                continue
            cn = aa * side + bb
            for q in range(col_seg_start[cn], col_seg_start[cn] + col_seg_count[cn]):
                if min(seg_t[s], seg_t[q]) - max(seg_b[s], seg_b[q]) > 0.0:
                    idx[n] = q
                    n += 1
        ptr[s + 1] = n
    return n


@dataclass
class _Cut:
    """The segments of one lattice orientation (what depends on the cells' heights alone), shared by its builds."""

    axes: np.ndarray
    nseg: int
    seg_col: np.ndarray
    seg_b: np.ndarray
    seg_t: np.ndarray
    col_seg_start: np.ndarray
    col_seg_count: np.ndarray
    neighbours: list  # xptr, xidx, yptr, yidx
    compass: np.ndarray | None = None  # (W, E, S, N) of each segment, where the build made them


def _scratch(scratch: dict, cells: OpenCells) -> dict:
    """The working arrays of ``build_model``, made on first use (per open cell, per column, per bin)."""
    if "col_ptr" not in scratch:
        n = cells.volume.shape[0]
        side = 2 * cells.half_width + 1
        ncol = side * side
        scratch.update({name: np.empty(n) for name in ("zeta_cell", "zeta_store", "lo_store", "width_store",
                                                        "valid_lo", "valid_hi")})
        scratch.update({name: np.empty(n, np.int64) for name in ("col", "perm", "cell_seg", "cell_store",
                                                                  "win_start", "win_count")})
        scratch.update(col_ptr=np.empty(ncol + 1, np.int64), unsettled=np.empty(n, np.bool_),
                       bins=np.zeros(4 * cells.half_width + 8, np.bool_),
                       seg_of_bin=np.zeros(4 * cells.half_width + 8, np.int64), cut=None, windows=None,
                       cell_record=np.empty((n, 4)), column_record=np.empty((n, 4)))
        scratch["cell_record"][:, 3] = cells.volume
        record = scratch["column_record"]  # its columns, as the kernels read them
        scratch.update(z=record[:, 0], d1=record[:, 1], d2=record[:, 2], vol=record[:, 3])
    return scratch


def _cut(cells: OpenCells, up, e1, e2, multi: bool, w: dict) -> _Cut:
    """The segments for the lattice ``(up, e1, e2)``: binned and cut once, then shared by the builds on it."""
    axes = np.concatenate([up, e1, e2])
    if w["cut"] is not None and np.array_equal(w["cut"].axes, axes):
        return w["cut"]
    n = cells.volume.shape[0]
    side = 2 * cells.half_width + 1
    ncol = side * side
    cell_record = w["cell_record"]  # (z, d1, d2, open volume) of each open cell
    bin_cells(cells.position, e1, e2, up, cells.half_width, w["col"], cell_record[:, 0], cell_record[:, 1],
              cell_record[:, 2], w["col_ptr"], w["perm"])
    # the cells' data in column order: the passes over a column's cells then read memory in order (a build takes
    # about two thirds of the time it takes on scattered cells); one gather of whole records along the first axis is
    # quicker than four gathers of one value each, or than writing them scattered (mode "clip": with "raise", numpy
    # gathers into a buffer first; perm holds valid places only, so nothing is clipped)
    np.take(cell_record, w["perm"], axis=0, out=w["column_record"], mode="clip")
    seg_col = np.empty(n, np.int64)
    seg_b = np.empty(n)
    seg_t = np.empty(n)
    col_seg_start = np.empty(ncol, np.int64)
    col_seg_count = np.empty(ncol, np.int64)
    nseg = cut_segments(w["col_ptr"], w["z"], bool(multi), seg_col, seg_b, seg_t, col_seg_start, col_seg_count,
                        w["cell_seg"], w["bins"], w["seg_of_bin"])
    seg_col, seg_b, seg_t = seg_col[:nseg], seg_b[:nseg], seg_t[:nseg]
    neighbours = []
    for axis in (0, 1):
        nptr = np.empty(nseg + 1, np.int64)
        nidx = np.empty(8 * nseg + 8, np.int64)
        count = segment_neighbours(nseg, cells.half_width, seg_col, seg_b, seg_t, col_seg_start, col_seg_count,
                                   axis, nptr, nidx)
        neighbours += [nptr, nidx[:count].copy()]
    w["cut"] = _Cut(axes, nseg, seg_col, seg_b, seg_t, col_seg_start, col_seg_count, neighbours)
    w["windows"] = None  # the stored windows were of other segments
    return w["cut"]


def _columns_to_redo(w: dict, cut: _Cut, fill_open, tilt1, tilt2, window_k: float, wall_section: float):
    """Which columns' windows must be picked again: all, unless the stored ones are of the same segments, fill,
    window and wall section, and then those whose tilt changed (compared bit for bit)."""
    kept = w["windows"]
    if (kept is None or kept["fill_open"] is not fill_open or kept["window_k"] != window_k
            or kept["wall_section"] != wall_section):
        return np.ones(cut.col_seg_start.shape[0], np.bool_)
    return (kept["tilt1"] != tilt1) | (kept["tilt2"] != tilt2)


@numba.njit(cache=True)
def single_columns(position, e1, e2, up, half_width, tilt1, tilt2, fill, vol, window_k, wall_section, cand, cand_zeta,
                   cand_col, cand_z, record, seg_of_col, placed, seg_col, seg_b, seg_t, col_seg_start, col_seg_count, valid_lo,
                   valid_hi, unsettled, ptr, cell, lo, width, wvol, wfill):
    """The segments and windows of a lattice where every column is one segment, from two passes over the open cells.

    What ``bin_cells``, ``cut_segments`` (one segment a column), ``window_segments`` and
    ``compact_windows`` make together, bit for bit, without ordering the cells by column:
    the first pass bins each cell (its column, height ``z`` and offsets, the same sums) and
    keeps per column the extremes the segment and its window need (the lowest and highest
    ``z``; of ``zeta = z - tilt1 d1 - tilt2 d2``, the lowest not-full and the highest
    not-empty ``zeta``: one record of four a column, ``record``, so that a cell updates one
    cache line); the second keeps the cells inside their column's window, in the order of
    the open cells, which is the order within a column that the counting sort of
    ``bin_cells`` gives.  Only those cells are then placed by height.  ``fill`` and ``vol``
    are per open cell.  Returns ``(segments, window cells)``; the outputs are written into
    the leading entries of the arrays given.
    """
    n = position.shape[1]
    side = 2 * half_width + 1
    ncol = side * side
    inf = math.inf
    for c in range(ncol):
        record[c, 0] = inf  # lowest z, then inf where a cell lies below the window
        record[c, 1] = -inf  # highest z, then -inf where a cell lies above it
        record[c, 2] = inf  # lowest zeta of a cell not full, then the window's bottom
        record[c, 3] = -inf  # highest zeta of a cell not empty, then the window's top
    # the axes as scalars: the stores below could alias the arrays for all the compiler knows, and it would load
    # them again for every cell
    a0, a1, a2 = e1[0], e1[1], e1[2]
    b0, b1, b2 = e2[0], e2[1], e2[2]
    u0, u1, u2 = up[0], up[1], up[2]
    for i in range(n):
        x, y, w = position[0, i], position[1, i], position[2, i]
        p1 = x * a0 + y * a1 + w * a2
        p2 = x * b0 + y * b1 + w * b2
        a = math.floor(p1 + 0.5)
        b = math.floor(p2 + 0.5)
        d1 = p1 - a
        d2 = p2 - b
        z = x * u0 + y * u1 + w * u2
        c = (int(a) + half_width) * side + (int(b) + half_width)
        cand_col[i] = c
        cand_zeta[i] = z - tilt1[c] * d1 - tilt2[c] * d2
        cand_z[i] = z
    # the columns' extremes in a loop of their own: with the binning in the same loop, its loads and stores wait on
    # the record's (the compiler cannot tell the arrays apart)
    for i in range(n):
        c = cand_col[i]
        z = cand_z[i]
        zc = cand_zeta[i]
        record[c, 0] = min(record[c, 0], z)
        record[c, 1] = max(record[c, 1], z)
        record[c, 2] = min(record[c, 2], zc if fill[i] < vol[i] else inf)
        record[c, 3] = max(record[c, 3], zc if fill[i] > 0.0 else -inf)
    nseg = 0
    for c in range(ncol):
        col_seg_start[c] = nseg
        r = record[c]
        if r[0] == inf:
            col_seg_count[c] = 0
            seg_of_col[c] = -1
            continue
        col_seg_count[c] = 1
        s = nseg
        nseg += 1
        seg_of_col[c] = s
        seg_col[s] = c
        seg_b[s] = r[0] - 0.5
        seg_t[s] = r[1] + 0.5
        lowest = r[2]
        highest = r[3]
        unsettled[s] = lowest < inf and highest > -inf and highest - lowest > UNSETTLED
        # a column of full cells has its window about its highest cell, one of empty cells about its lowest: its
        # cells are all not empty (all not full; an open cell's volume is > 0), so that is the one found
        if lowest == inf:
            lowest = highest
        if highest == -inf:
            highest = lowest
        r[2] = min(lowest, highest) - window_k
        r[3] = max(lowest, highest) + window_k
        r[0] = -inf
        r[1] = inf
        ptr[s + 1] = 0
    # second pass: the window cells of each column, in the order of the open cells (cand_col then holds the
    # window cell's segment)
    m = 0
    for i in range(n):
        c = cand_col[i]
        zc = cand_zeta[i]
        r = record[c]
        if zc < r[2]:
            r[0] = inf  # a cell below the window
        elif zc > r[3]:
            r[1] = -inf  # a cell above it
        else:
            s = seg_of_col[c]
            cand[m] = i
            cand_zeta[m] = zc
            cand_col[m] = s
            m += 1
            ptr[s + 1] += 1
    ptr[0] = 0
    for s in range(nseg):
        ptr[s + 1] += ptr[s]
        placed[s] = 0
    for k in range(m):
        s = cand_col[k]
        zc = cand_zeta[k]
        first = ptr[s]
        j = first + placed[s]
        # insertion into the window, kept in order of height (after the cells of the same height before it)
        while j > first and lo[j - 1] > zc:
            cell[j] = cell[j - 1]
            lo[j] = lo[j - 1]
            j -= 1
        cell[j] = cand[k]
        lo[j] = zc
        placed[s] += 1
    for s in range(nseg):
        first, end = ptr[s], ptr[s + 1]
        # lo holds the cells' heights zeta here: their intervals from them (``_cell_intervals``, with each cell's open
        # volume read once)
        for k in range(first, end):
            i = cell[k]
            v = vol[i]
            wvol[k] = v
            wfill[k] = fill[i]
            w = _interval_width(v, wall_section)
            lo[k] = lo[k] - 0.5 * w
            width[k] = w
        r = record[seg_col[s]]
        valid_lo[s] = lo[first] if r[0] > -inf else -inf
        valid_hi[s] = lo[end - 1] + width[end - 1] if r[1] < inf else inf
    return nseg, m


@numba.njit(cache=True)
def single_neighbours(seg_col, seg_b, seg_t, seg_of_col, side, xptr, xidx, yptr, yidx, nbr):
    """Where every column is one segment: each segment's neighbours along the two lattice axes (the CSR lists of
    ``segment_neighbours``) and its compass neighbours (``compass_neighbours``' ``(W, E, S, N)``), in one pass.

    The neighbour along an axis is the segment of the next column that way, where it
    overlaps ``s`` in height; a column holds one segment, so it is also the one
    overlapping most.
    """
    nx = 0
    ny = 0
    xptr[0] = 0
    yptr[0] = 0
    for s in range(seg_col.shape[0]):
        c = seg_col[s]
        a = c // side
        b = c - a * side
        for slot in range(4):
            nbr[s, slot] = -1
            if slot < 2:
                aa, bb = a + (1 if slot == 1 else -1), b
            else:
                aa, bb = a, b + (1 if slot == 3 else -1)
            if aa < 0 or aa >= side or bb < 0 or bb >= side:
                continue
            q = seg_of_col[aa * side + bb]
            if q < 0 or not min(seg_t[s], seg_t[q]) - max(seg_b[s], seg_b[q]) > 0.0:
                continue
            nbr[s, slot] = q
            if slot < 2:
                xidx[nx] = q
                nx += 1
            else:
                yidx[ny] = q
                ny += 1
        xptr[s + 1] = nx
        yptr[s + 1] = ny
    return nx, ny


def _build_single(cells: OpenCells, fill_open, up, e1, e2, tilt1, tilt2, window_k: float, scratch: dict,
                  wall_section: float) -> ColumnModel:
    """``build_model`` where every column is one segment (``single_columns``): the segments' neighbour lists are
    made once a lattice and shared by its builds."""
    n = cells.volume.shape[0]
    side = 2 * cells.half_width + 1
    ncol = side * side
    if "single" not in scratch:
        scratch["single"] = {
            **{name: np.empty(n) for name in ("cand_zeta", "cand_z", "seg_b", "seg_t")},
            **{name: np.empty(n, np.int64) for name in ("cand", "cand_col", "seg_col", "placed")},
            "record": np.empty((ncol, 4)), "seg_of_col": np.empty(ncol, np.int64),
            "col_seg_start": np.empty(ncol, np.int64), "col_seg_count": np.empty(ncol, np.int64), "cut": None,
        }
    w = scratch["single"]
    window_k, wall_section = float(window_k), float(wall_section)
    # the model's own arrays, written by the kernel and handed out as the leading parts (no copies)
    ptr, cell = np.empty(n + 1, np.int64), np.empty(n, np.int64)
    lo, width, wvol, wfill, valid_lo, valid_hi = (np.empty(n) for _ in range(6))
    unsettled = np.empty(n, np.bool_)
    nseg, total = single_columns(
        cells.position, e1, e2, up, cells.half_width, tilt1, tilt2, fill_open, cells.volume, window_k, wall_section,
        w["cand"], w["cand_zeta"], w["cand_col"], w["cand_z"], w["record"], w["seg_of_col"], w["placed"], w["seg_col"], w["seg_b"],
        w["seg_t"], w["col_seg_start"], w["col_seg_count"], valid_lo, valid_hi, unsettled, ptr, cell, lo, width, wvol,
        wfill)
    cut = w["cut"]
    if cut is None or not (np.array_equal(cut.axes[:3], up) and np.array_equal(cut.axes[3:6], e1)
                           and np.array_equal(cut.axes[6:], e2)):
        seg_col, seg_b, seg_t = w["seg_col"][:nseg].copy(), w["seg_b"][:nseg].copy(), w["seg_t"][:nseg].copy()
        col_seg_start, col_seg_count = w["col_seg_start"].copy(), w["col_seg_count"].copy()
        xptr, yptr = np.empty(nseg + 1, np.int64), np.empty(nseg + 1, np.int64)
        xidx, yidx = np.empty(2 * nseg + 2, np.int64), np.empty(2 * nseg + 2, np.int64)
        compass = np.empty((nseg, 4), np.int64)
        nx, ny = single_neighbours(seg_col, seg_b, seg_t, w["seg_of_col"], side, xptr, xidx, yptr, yidx, compass)
        cut = w["cut"] = _Cut(np.concatenate([up, e1, e2]), nseg, seg_col, seg_b, seg_t, col_seg_start,
                              col_seg_count, [xptr, xidx[:nx], yptr, yidx[:ny]], compass)
    return ColumnModel(up.copy(), e1.copy(), e2.copy(), window_k, cut.seg_col, cut.seg_b, cut.seg_t, valid_lo[:nseg],
                       valid_hi[:nseg], unsettled[:nseg], ptr[:nseg + 1], cell[:total], lo[:total], width[:total],
                       wvol[:total], wfill[:total], *cut.neighbours, cut.col_seg_start, cut.col_seg_count,
                       cut.compass)


def build_model(cells: OpenCells, fill_open: np.ndarray, up, e1, e2, tilt1, tilt2, window_k: float,
                multi: bool, scratch: dict, wall_section: float = 0.0) -> ColumnModel:
    """The segments of one step: bin the open cells into the lattice's columns, cut and window them.

    ``fill_open`` is the fill of the open cells (their order in ``cells``); ``tilt1``,
    ``tilt2`` the surface slope carried to each lattice column; ``wall_section`` the smallest
    cross-section a cell's interval gives its segment (``_cell_intervals``).  ``scratch``
    (a dict, empty at first, one per solver) keeps what the builds of one step share: the
    segments and their neighbours, which depend on the lattice alone, and the windows,
    which depend on each column's own tilt, cells and fill.  A build on the same lattice
    and the same ``fill_open`` object (a step's builds: the fill does not change between
    them) picks again only the windows of the columns whose tilt changed, and the model
    it returns is bit for bit the one a build from nothing gives (``tests/test_newton.py``).
    The model's segment arrays and neighbour lists are shared by the builds of one lattice:
    read them, do not write them.
    """
    if not multi:
        return _build_single(cells, fill_open, up, e1, e2, tilt1, tilt2, window_k, scratch, wall_section)
    return _build_cut(cells, fill_open, up, e1, e2, tilt1, tilt2, window_k, multi, scratch, wall_section)


def _build_cut(cells: OpenCells, fill_open: np.ndarray, up, e1, e2, tilt1, tilt2, window_k: float, multi: bool,
               scratch: dict, wall_section: float) -> ColumnModel:
    """``build_model`` through the cells ordered by column, cut into segments (any number a column)."""
    w = _scratch(scratch, cells)
    cut = _cut(cells, up, e1, e2, multi, w)
    nseg = cut.nseg
    window_k, wall_section = float(window_k), float(wall_section)
    redo = _columns_to_redo(w, cut, fill_open, tilt1, tilt2, window_k, wall_section)
    if w["windows"] is None or w["windows"]["fill_open"] is not fill_open:
        fills = fill_open[w["perm"]]  # the fill in column order, gathered once for the builds of a step
    else:
        fills = w["windows"]["fills"]
    if redo.any():
        window_segments(redo, w["col_ptr"], w["z"], w["d1"], w["d2"], fills, w["vol"], tilt1, tilt2, window_k,
                        cut.col_seg_start, cut.col_seg_count, w["cell_seg"], w["valid_lo"], w["valid_hi"],
                        w["unsettled"], w["win_start"], w["win_count"], w["cell_store"], w["zeta_store"],
                        w["lo_store"], w["width_store"], w["zeta_cell"], wall_section)
    w["windows"] = {"fill_open": fill_open, "fills": fills, "tilt1": np.array(tilt1, copy=True),
                    "tilt2": np.array(tilt2, copy=True), "window_k": window_k, "wall_section": wall_section}
    total = int(w["win_count"][:nseg].sum())
    ptr = np.empty(nseg + 1, np.int64)
    cell = np.empty(total, np.int64)
    lo = np.empty(total)
    width = np.empty(total)
    wvol = np.empty(total)
    wfill = np.empty(total)
    compact_windows(w["win_start"], w["win_count"], nseg, w["cell_store"], w["lo_store"], w["width_store"], fills,
                    w["vol"], ptr, cell, lo, width, wvol, wfill)
    cell = w["perm"][cell]  # from places in column order back to open cells
    return ColumnModel(up.copy(), e1.copy(), e2.copy(), window_k, cut.seg_col, cut.seg_b, cut.seg_t,
                       w["valid_lo"][:nseg].copy(), w["valid_hi"][:nseg].copy(), w["unsettled"][:nseg].copy(), ptr,
                       cell, lo, width, wvol, wfill, *cut.neighbours, cut.col_seg_start, cut.col_seg_count)


# -- back to cells ----------------------------------------------------------------------


@numba.njit(cache=True)
def compass_neighbours(seg_b, seg_t, seg_col, side, xptr, xidx, yptr, yidx, nbr):
    """Each segment's west, east, south and north neighbour (``nbr[s] = (W, E, S, N)``, -1 for none).

    Where a neighbouring column holds several segments overlapping ``s`` in height, the
    one overlapping most is the neighbour.
    """
    for s in range(seg_col.shape[0]):
        for axis in range(2):
            ptr = xptr if axis == 0 else yptr
            idx = xidx if axis == 0 else yidx
            back = ahead = 0.0  # the largest overlap found behind and ahead along this axis
            for k in range(ptr[s], ptr[s + 1]):
                q = idx[k]
                o = min(seg_t[s], seg_t[q]) - max(seg_b[s], seg_b[q])
                if seg_col[q] > seg_col[s]:
                    if o > ahead:
                        ahead = o
                        nbr[s, 2 * axis + 1] = q
                elif o > back:
                    back = o
                    nbr[s, 2 * axis] = q


@numba.njit(cache=True)
def overlapping(seg_col, seg_b, seg_t, prev_b, prev_t, prev_start, prev_count):
    """For each segment, the last step's segment in the same column that overlaps it most (-1 for none)."""
    out = np.full(seg_col.shape[0], -1, np.int64)
    for s in range(seg_col.shape[0]):
        c = seg_col[s]
        overlap = 0.0
        for q in range(prev_start[c], prev_start[c] + prev_count[c]):
            o = min(prev_t[q], seg_t[s]) - max(prev_b[q], seg_b[s])
            if o > overlap:
                overlap = o
                out[s] = q
    return out


def flux_pockets(nseg: int, nbr: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Label the pockets of material the step's flux connects: segments joined by a constraint carrying flux.

    A constraint with a positive multiplier moves material between its segment and the
    two neighbours it names, so those share a pocket; each pocket keeps its material.
    Labels 0, 1, ... in order of each pocket's first segment.
    """
    return _pockets(nseg, nbr, lam)


@numba.njit(cache=True)
def _root(parent, s):
    while parent[s] != s:
        parent[s] = parent[parent[s]]
        s = parent[s]
    return s


@numba.njit(cache=True)
def _pockets(nseg, nbr, lam):
    """``flux_pockets`` by union-find, compiled: cheaper a step than scipy's connected components on a sparse graph."""
    parent = np.arange(nseg)
    for s in range(nseg):
        for q in range(4):
            if not lam[s, q] > 0.0:
                continue
            for t in (nbr[s, 0 if q < 2 else 1], nbr[s, 2 if q % 2 == 0 else 3]):
                if t >= 0:
                    a = _root(parent, s)
                    b = _root(parent, t)
                    if a != b:
                        parent[max(a, b)] = min(a, b)
    label = np.full(nseg, -1, np.int64)
    count = 0
    for s in range(nseg):
        r = _root(parent, s)
        if label[r] < 0:
            label[r] = count
            count += 1
        label[s] = label[r]
    return label


@numba.njit(cache=True)
def refill(ptr, cell, lo, width, vol, fill, h, touched, new_fill_open):
    """Fill the window cells of every touched segment bottom-up to its height; returns the volume moved.

    Cells below a window are full and those above empty before and after (the surface stays
    in the window's valid range), so only window cells change.
    """
    moved = 0.0
    for s in range(h.shape[0]):
        if not touched[s]:
            continue
        for k in range(ptr[s], ptr[s + 1]):
            x = (h[s] - lo[k]) / width[k]
            x = 0.0 if x <= 0.0 else (1.0 if x >= 1.0 else x)
            c = vol[k] * x
            new_fill_open[cell[k]] = c
            moved += abs(c - fill[k])
    return 0.5 * moved


@numba.njit(cache=True)
def repair_pockets(ptr, cell, vol, fill, touched, label, npockets, new_fill_open):
    """Make every pocket hold exactly the material it held before (the solver stops at a finite tolerance).

    ``touched`` must hold whole pockets (the solver refills every segment of a pocket it
    refills one of), so that a pocket's defect is only the solver's tolerance on the
    segments that exchanged the material.  The defect is spread over the pocket's partly
    filled window cells (``_spread_over_partial``); what they cannot hold, as in a pocket
    whose refilled cells all came out full or empty, goes to the cells next to its surface
    (``_place_at_surface``).  No pocket's defect is handed to another: each keeps its own
    material.  Returns the largest defect left unplaced, zero unless a pocket's windows
    have no room at all, which the refill cannot cause (see ``_place_at_surface``).
    """
    defect = np.zeros(npockets)
    for s in range(label.shape[0]):
        if touched[s]:
            for k in range(ptr[s], ptr[s + 1]):
                defect[label[s]] += new_fill_open[cell[k]] - fill[k]
    _spread_over_partial(ptr, cell, vol, touched, label, defect, new_fill_open)
    _place_at_surface(ptr, cell, vol, touched, label, defect, new_fill_open)
    left = 0.0
    for q in range(npockets):
        left = max(left, abs(defect[q]))
    return left


@numba.njit(cache=True)
def _moved_share(c, v, share):
    """Cell fill ``c`` (open volume ``v``) less ``share`` of its room: of its material if positive, of its void if not.

    A share of one empties the cell and of minus one fills it, exactly.
    """
    if share >= 1.0:
        return 0.0
    if share <= -1.0:
        return v
    return c - share * c if share > 0.0 else c - share * (v - c)


@numba.njit(cache=True)
def _spread_over_partial(ptr, cell, vol, touched, label, defect, new_fill_open):
    """Take each pocket's defect out of its partly filled cells, in proportion to the room each has in the direction needed.

    Full and empty cells stay exact.  No cell is pushed past empty or full: a defect
    larger than the partly filled cells' room uses all of it and the rest stays in
    ``defect``.
    """
    npockets = defect.shape[0]
    take = np.zeros(npockets)  # material the partly filled cells can give up
    give = np.zeros(npockets)  # room they have left
    for s in range(label.shape[0]):
        if touched[s]:
            for k in range(ptr[s], ptr[s + 1]):
                c = new_fill_open[cell[k]]
                if 0.0 < c < vol[k]:
                    take[label[s]] += c
                    give[label[s]] += vol[k] - c
    share = _shares(defect, take, give)
    for s in range(label.shape[0]):
        f = share[label[s]]
        if touched[s] and f != 0.0:
            for k in range(ptr[s], ptr[s + 1]):
                i = cell[k]
                if 0.0 < new_fill_open[i] < vol[k]:
                    new_fill_open[i] = _moved_share(new_fill_open[i], vol[k], f)


@numba.njit(cache=True)
def _shares(defect, take, give):
    """Per pocket, the share of its room that removes its defect (signed as the defect, at most one in size).

    ``take`` is the material the chosen cells can give up, ``give`` the room they have
    left; ``defect`` keeps what the share leaves over (zero when the room suffices).
    """
    share = np.zeros(defect.shape[0])
    for q in range(defect.shape[0]):
        d = defect[q]
        room = take[q] if d > 0.0 else give[q]
        if d == 0.0 or room <= 0.0:
            continue
        if abs(d) <= room:
            share[q] = d / room
            defect[q] = 0.0
        else:
            share[q] = 1.0 if d > 0.0 else -1.0
            defect[q] = d - share[q] * room
    return share


@numba.njit(cache=True)
def _surface_cell(ptr, cell, vol, s, remove, new_fill_open):
    """The window cell of segment ``s`` next to its surface: the highest non-empty one, or the lowest non-full (-1: none)."""
    if remove:
        for k in range(ptr[s + 1] - 1, ptr[s] - 1, -1):
            if new_fill_open[cell[k]] > 0.0:
                return k
    else:
        for k in range(ptr[s], ptr[s + 1]):
            if new_fill_open[cell[k]] < vol[k]:
                return k
    return -1


@numba.njit(cache=True)
def _place_at_surface(ptr, cell, vol, touched, label, defect, new_fill_open):
    """Put what is left of each pocket's defect into the cells next to its surface, cell by cell.

    Material in excess is taken from the highest non-empty window cell of each of the
    pocket's refilled segments, material lacking is added to the lowest non-full one, in
    proportion to what each can give or hold, going on to the next cell while some is
    left: no void is left under material, no material over a void.  The refilled windows
    held the pocket's material before the refill, so they have room for all of its
    defect, and this ends with every pocket exact.
    """
    npockets = defect.shape[0]
    take = np.zeros(npockets)
    give = np.zeros(npockets)
    for _ in range(ptr[-1] + 1):
        for q in range(npockets):
            take[q] = 0.0
            give[q] = 0.0
        for s in range(label.shape[0]):
            d = defect[label[s]]
            if touched[s] and d != 0.0:
                k = _surface_cell(ptr, cell, vol, s, d > 0.0, new_fill_open)
                if k >= 0:
                    c = new_fill_open[cell[k]]
                    take[label[s]] += c
                    give[label[s]] += vol[k] - c
        share = _shares(defect, take, give)
        placed = False
        for s in range(label.shape[0]):
            f = share[label[s]]
            if touched[s] and f != 0.0:
                k = _surface_cell(ptr, cell, vol, s, f > 0.0, new_fill_open)
                if k >= 0:
                    new_fill_open[cell[k]] = _moved_share(new_fill_open[cell[k]], vol[k], f)
                    placed = True
        if not placed:
            break


@numba.njit(cache=True)
def surface_slopes(h, seg_col, seg_b, seg_t, half_width, xptr, xidx, yptr, yidx, g1, g2):
    """Slope of the surface at each segment along the lattice's two axes (NaN where it cannot be told).

    Central differences between neighbouring segments whose surface lies inside them
    (``b < h < t``), one-sided where only one side has one.
    """
    side = 2 * half_width + 1
    for s in range(h.shape[0]):
        g1[s] = np.nan
        g2[s] = np.nan
        if not (seg_b[s] < h[s] < seg_t[s]):
            continue
        for axis in range(2):
            ptr = xptr if axis == 0 else yptr
            idx = xidx if axis == 0 else yidx
            lo = np.nan
            hi = np.nan
            for k in range(ptr[s], ptr[s + 1]):
                q = idx[k]
                if not (seg_b[q] < h[q] < seg_t[q]):
                    continue
                d = seg_col[q] - seg_col[s]
                if axis == 0:
                    d //= side
                if d < 0:
                    lo = h[q]
                else:
                    hi = h[q]
            if lo == lo and hi == hi:
                g = 0.5 * (hi - lo)
            elif hi == hi:
                g = hi - h[s]
            elif lo == lo:
                g = h[s] - lo
            else:
                g = np.nan
            if axis == 0:
                g1[s] = g
            else:
                g2[s] = g


@numba.njit(cache=True)
def carry_normals(g1, g2, seg_col, old1, old2, e1, e2, up, normal):
    """The unit surface normal (container frame) of every column whose segment's slope is known, into ``normal``.

    ``g1``, ``g2`` are the slopes along the lattice's axes (``surface_slopes``; NaN where
    not known), ``old1``, ``old2`` the slopes carried to each column before, taken where
    only one of the two is known.  Returns how many columns were written.
    """
    written = 0
    for s in range(seg_col.shape[0]):
        k1 = g1[s] == g1[s]
        k2 = g2[s] == g2[s]
        if not (k1 or k2):
            continue
        c = seg_col[s]
        a = g1[s] if k1 else old1[c]
        b = g2[s] if k2 else old2[c]
        n0 = -a * e1[0] - b * e2[0] + up[0]
        n1 = -a * e1[1] - b * e2[1] + up[1]
        n2 = -a * e1[2] - b * e2[2] + up[2]
        r = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        normal[c, 0] = n0 / r
        normal[c, 1] = n1 / r
        normal[c, 2] = n2 / r
        written += 1
    return written


@numba.njit(cache=True)
def tilt_of(normal, up, e1, e2, max_tilt, g1, g2):
    """The slope along the lattice's axes of the surface with normal ``normal[c]`` (container frame) at every column
    (zero where it has none, or none facing up), each clipped to ``[-max_tilt, max_tilt]``."""
    for c in range(normal.shape[0]):
        n0, n1, n2 = normal[c, 0], normal[c, 1], normal[c, 2]
        if n0 != n0 or n1 != n1 or n2 != n2:
            # no normal (most columns of the lattice): the slope below would be NaN, taken as zero
            g1[c] = 0.0
            g2[c] = 0.0
            continue
        nz = n0 * up[0] + n1 * up[1] + n2 * up[2]
        a = -(n0 * e1[0] + n1 * e1[1] + n2 * e1[2]) / nz if nz != 0.0 else math.nan
        b = -(n0 * e2[0] + n1 * e2[1] + n2 * e2[2]) / nz if nz != 0.0 else math.nan
        if not (math.isfinite(a) and math.isfinite(b) and nz > 0.0):
            a = 0.0
            b = 0.0
        g1[c] = min(max(a, -max_tilt), max_tilt)
        g2[c] = min(max(b, -max_tilt), max_tilt)
