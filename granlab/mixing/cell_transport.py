"""Moving the species with a step of the 3-D solver ``alg2``: the stratified layer on the band's columns.

**What the solver reports.**  A step of ``alg2`` that moves material leaves
``solver.last_transport = (cells, forward, F, signs, old, height)``: the flat grid indices
of its narrow band's cells, their forward neighbours along x, y, z (local indices, -1 at a
wall or the band's edge), the flux ``F`` (groupings, cells, 3), the groupings' signs, the
band's fill before the step and each band cell's height along the step's up vector.  Its
new fill is ``old - div F`` followed by the box repair (``repair_box``); a step that moves
nothing leaves ``None``.

**Face flows.**  The net flow through each open face between band cells, from a cell to
its forward neighbour, is the sum over the groupings of the flux through that face
(:func:`face_flows`, the per-face loop of the solver's own divergence).

**Balanced flows.**  The flows balance each cell's change ``c_new - c`` to round-off up to
the box repair, which moves up to ``10 tol_primal`` of a cell volume in or out of partly
filled cells.  They are corrected along a spanning tree of the band's faces, the faces
that carry the most flux first (:func:`granlab.mixing.column_transport.balanced_flows`): afterwards every
cell's net outflow is exactly what it lost, so the repair travels with the flow, a few
cells at most.  What a tree cannot carry (the repair's exchange between parts of the band
the faces do not connect) goes through one pool (below).

**The nodes: columns along gravity** (:func:`band_columns`).  Eq. 14's flux is the
displacement of the step: it carries material from the cells whose fill drops to the cells
whose fill rises and costs friction per unit flux; it is not a velocity of the material in
the cells it crosses, and the 3-D form spreads it over the band's depth (a third of a
drum's face flow runs between full cells).  Read cell by cell, its streamlines split the
layer into parallel streams that never meet, each laid down where its stream happens to
end, and a drum's coaxial core mixed into its shell at any resolution.  The thin layer is
one stack over each point of the surface, so the band's cells are grouped into columns
along gravity (the reduced form's lattice): the net flow between two columns is the sum of
the balanced face flows between their cells, the flux inside a column moves nothing along
the surface, and the columns are swept in an order in which every flow runs from an
earlier column to a later one (:func:`granlab.mixing.column_transport.downhill_order`, the
highest first where there is a choice).

**Which material goes where.**  ``stratified`` (the default): the layer of
:mod:`granlab.mixing.layer` on the columns, as on the reduced form's segments: what entered
last is laid down first, on the sub-cell markers.  ``mixed`` (an upper bound on mixing):
every band cell a node, the inflow and the cell's erosion mixed, the donor-cell sweep of
:func:`granlab.mixing.column_transport._carry`.  Under either, what leaves a node is at
most what it received plus what it gave up, so no species goes negative and no limiter is
needed (the one-pass donor cell, every face's flux with its donor's start-of-step
composition, drives species negative: an avalanche step carries more through a surface
cell than it holds).

**Exact by construction.**  Every species' change is a sum of exchanges between cells and
the pool, so each species' volume is conserved to round-off.  What the sweep cannot route
(material left at a node with no outflow, or a node short of what it lays down:
round-off, or the repair's exchange between parts of the band no face connects) goes
through one pool for the band and is laid down where it was lacking
(``SpeciesField.pooled``).  Each changed cell's species are made non-negative and to sum
to its new fill; a cell whose fill the step leaves as it was keeps its species bit for bit
(whatever flows through it), and a step with ``last_transport is None`` costs nothing.
"""

from __future__ import annotations

import numba
import numpy as np

from .column_transport import _carry, balanced_flows, downhill_order
from .layer import stratified_carry

#: cells: two cells of one bin further apart in height than this belong to different columns
GAP = 2.0


def face_flows(F: np.ndarray, forward: np.ndarray, signs: np.ndarray):
    """The net flow through each open face of the band: (a, b, flow from a to b, sum of |flux| on the face).

    ``F[g, b, x]`` is the flux of grouping ``g`` through cell ``b``'s face on side
    ``signs[g, x]`` of axis ``x`` (towards +x), so the flux through ``b``'s forward face is
    held by ``b`` in the groupings on the + side and by its forward neighbour in the others.
    """
    return _face_flows(np.ascontiguousarray(F, dtype=float), np.ascontiguousarray(forward),
                       np.ascontiguousarray(signs, dtype=float))


@numba.njit(cache=True)
def _face_flows(F, forward, signs):
    G, n = F.shape[0], F.shape[1]
    m = 0
    for b in range(n):
        for x in range(3):
            if forward[b, x] >= 0:
                m += 1
    a = np.empty(m, np.int64)
    t = np.empty(m, np.int64)
    flow = np.zeros(m)
    size = np.zeros(m)
    e = 0
    for b in range(n):
        for x in range(3):
            nb = forward[b, x]
            if nb < 0:
                continue
            f = 0.0
            s = 0.0
            for g in range(G):
                v = F[g, b, x] if signs[g, x] > 0 else F[g, nb, x]
                f += v
                s += abs(v)
            a[e] = b
            t[e] = nb
            flow[e] = f
            size[e] = s
            e += 1
    return a, t, flow, size


def face_flows_numpy(F: np.ndarray, forward: np.ndarray, signs: np.ndarray):
    """:func:`face_flows` in plain numpy (its reference in the tests)."""
    b, x = np.nonzero(forward >= 0)
    nb = forward[b, x].astype(np.int64)
    held = np.where(signs[:, x] > 0, F[:, b, x], F[:, nb, x])  # (G, faces)
    return b.astype(np.int64), nb, held.sum(axis=0), np.abs(held).sum(axis=0)


def carry_cells(local, old, new_open, a, b, flow, size, height, field, up=None, position=None) -> float:
    """Move ``field``'s species with one alg2 step, in place, by its layer rule (``field.layer``).

    ``local`` (S,): the open-cell index of each band cell; ``old`` (S,): their fill before
    the step; ``new_open`` (n_open,): every open cell's fill after it; ``a, b, flow, size``:
    the face flows (:func:`face_flows`); ``height`` (S,): the cells' heights (the order's
    tie-break); ``up`` and ``position`` (3, n_open, cells): gravity and the open cells'
    centres.  The stratified layer runs on the band's columns (:func:`band_columns`), the
    mixed one on its cells.  Returns the volume that went through the pool (cell volumes).
    """
    S = local.shape[0]
    change = new_open[local] - old
    field.changed_cells = local[change != 0.0]
    balanced = balanced_flows(a, b, flow, size, change, S)
    if field.layer == "mixed":
        cells = np.arange(S)
        order = downhill_order(cells[np.lexsort((cells, -height))], a, b, balanced, S)
        return _carry(np.arange(S + 1, dtype=np.int64), local, old, new_open, a, b, balanced, order,
                      np.zeros(S, np.int64), 1, field.volume, field.unreached)
    up = np.ascontiguousarray(up, dtype=float)
    column, ptr, member = band_columns(position[:, local], up)
    nc = ptr.shape[0] - 1
    col_a, col_b = column[a], column[b]
    across = col_a != col_b
    ca, cb, cflow = _pair_flows(col_a[across], col_b[across], balanced[across], nc)
    top = np.full(nc, -np.inf)  # each column's highest cell holding material before or after the step
    present = (old > 0) | (new_open[local] > 0)
    np.maximum.at(top, column[present], height[present])
    columns = np.arange(nc)
    order = downhill_order(columns[np.lexsort((columns, -top))], ca, cb, cflow, nc)
    cell = local[member]
    vol = np.asarray(field.transport.open_volume[cell], dtype=float)
    width = np.ones(cell.shape[0])  # a cell's height along its column: unit volume over a unit cross-section
    m = field.markers
    return stratified_carry(ptr, cell, width, vol, np.ascontiguousarray(old[member]), new_open, ca, cb, cflow,
                            order, np.zeros(nc, np.int64), 1, float(field.solver.gamma), up, m.parcel, m.offset, m.used,
                            field.stratum, field.spread, field.volume, field.unreached, *field.tracer_arrays(),
                            np.ascontiguousarray(position, dtype=float), field.lateral, field.layer_work)


def band_columns(position, up, gap=GAP):
    """The band's cells grouped into columns along gravity: (column of each cell, ptr, members).

    ``position`` (3, S): the band cells' centres (cells, x y z); ``up`` (3,): the step's up
    vector.  The cells are binned by their centre's place across ``up`` (unit bins on two
    axes normal to it, the reduced form's lattice of columns); within a bin, cells in order
    of height form one column as long as no two in a row are more than ``gap`` cells apart
    in height (a bin that crosses the material twice gives two).  ``members[ptr[c]:ptr[c +
    1]]`` are column ``c``'s cells (indices into the band) from the lowest to the highest.

    Why columns: Eq. 14's flux is the step's displacement, not the material's velocity, and
    the 3-D form spreads it over the band's depth, so a plan read off its streamlines sends
    the layer down parallel streams that never meet and lays each down where its stream
    happens to end (a drum's coaxial core mixed into its shell at every n).  The thin layer
    is one stack over each point of the surface: columns along gravity are its nodes, as
    the reduced form's segments are, the face flows between two columns their flow, and
    the flux inside a column moves nothing along the surface.
    """
    up = np.asarray(up, dtype=float) / np.linalg.norm(up)
    e1, e2 = _across(up)
    b1 = np.floor(e1 @ position + 0.5).astype(np.int64)
    b2 = np.floor(e2 @ position + 0.5).astype(np.int64)
    h = up @ position
    member = np.lexsort((h, b2, b1))
    k1, k2, z = b1[member], b2[member], h[member]
    first = np.ones(member.shape[0], bool)
    first[1:] = (k1[1:] != k1[:-1]) | (k2[1:] != k2[:-1]) | (z[1:] > z[:-1] + gap)
    ptr = np.append(np.flatnonzero(first), member.shape[0]).astype(np.int64)
    column = np.empty(member.shape[0], np.int64)
    column[member] = np.cumsum(first) - 1
    return column, ptr, member.astype(np.int64)


def _across(up):
    """Two unit vectors normal to the unit vector ``up`` and to each other."""
    t = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(up, t)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def _pair_flows(ca, cb, flow, nc):
    """The net flow between each pair of columns: the face flows from ``ca`` to ``cb`` summed, (a, b, flow), a < b."""
    swap = ca > cb
    lo = np.where(swap, cb, ca)
    hi = np.where(swap, ca, cb)
    key, inverse = np.unique(lo * nc + hi, return_inverse=True)
    return key // nc, key % nc, np.bincount(inverse, np.where(swap, -flow, flow), minlength=key.size)


class CellTransport:
    """The species' transport for an ``alg2`` solver: its open cells and the move of each step."""

    def __init__(self, solver):
        self.solver = solver
        open_frac = np.asarray(solver.open_frac)
        #: the open cells (flat grid indices, ascending): the species field's cells
        self.index = np.flatnonzero(open_frac.ravel() > 0)
        #: their open fractions, and centres (3, n_open) in cells (x, y, z)
        self.open_volume = open_frac.ravel()[self.index].astype(float)
        k, j, i = np.unravel_index(self.index, open_frac.shape)
        self.position = np.stack([i, j, k]).astype(float)

    def advance(self, fill: np.ndarray, field, up=None) -> float | None:
        """Move ``field``'s species with the solver's last step (new fill ``fill``, z, y, x); None if it moved nothing."""
        last = self.solver.last_transport
        if last is None:
            return None
        cells, forward, F, signs, old, height = last
        if up is None:
            up = self.solver._up
        local = np.searchsorted(self.index, cells)
        new_open = np.ascontiguousarray(fill.ravel()[self.index], dtype=float)
        field.fill_open = new_open
        a, b, flow, size = face_flows(F, forward, signs)
        return carry_cells(local, np.ascontiguousarray(old, dtype=float), new_open, a, b, flow, size,
                           np.asarray(height, dtype=float), field, up, self.position)


__all__ = ["face_flows", "face_flows_numpy", "carry_cells", "band_columns", "CellTransport"]
