"""Moving the species with a step of the 3-D solver ``alg2``: upwind transport along its face fluxes.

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

**The rule (donor cell, the step's flux as a transport).**  Eq. 14's flux is the
displacement of the step: it carries material from the cells whose fill drops to the cells
whose fill rises, along the flux, and costs friction per unit flux; it is not a velocity of
the material in the cells it crosses.  So, per band cell, in an order where every flow runs
from earlier to later cells (a topological order of the flows, the highest cell first where
there is a choice, a loop of flows opened by cancelling its circulation:
:func:`granlab.mixing.column_transport.downhill_order`):

* a cell whose fill drops by ``E`` gives up ``E`` with its start-of-step composition and
  keeps its composition;
* the material flowing out of a cell is what flows in (from its upwind neighbours, each with
  what that neighbour sends) plus what it gave up, mixed; a cell whose fill rises by ``D``
  keeps ``D`` of that mixture, and the rest leaves through its outflow faces in proportion to
  their flows (upwind: what crosses a face is the upwind cell's mixture).

**Why a sweep.**  A cell's outflow can exceed its own content (through-flow: an avalanche
step carries more through a surface cell than it holds, and the flux even crosses empty
cells), so the one-pass donor cell, every face's flux with its donor's start-of-step
composition, drives species negative.  Under this rule what leaves a cell is at most what
it received plus what it gave up, so no species goes negative and no limiter is needed.

**Exact by construction.**  Every species' change is a sum of exchanges between cells and
the pool, so each species' volume is conserved to round-off.  What the sweep cannot route
(material left at a cell with no outflow face, or a cell short of what it lays down:
round-off, or the repair's exchange between parts of the band no face connects) goes
through one pool for the band and is laid down where it was lacking
(``SpeciesField.pooled``).  Each changed cell's species are made non-negative and to sum
to its new fill; a cell whose fill the step leaves as it was keeps its species bit for bit
(whatever flows through it), and a step with ``last_transport is None`` costs nothing.

The sweep is the reduced form's (``granlab.mixing.column_transport``) with every band cell a segment of
one cell; its numerical diffusion is the same kind: what flows through a cell whose fill
rises mixes with what that cell gives to the flow.
"""

from __future__ import annotations

import numba
import numpy as np

from .column_transport import _carry, balanced_flows, downhill_order
from .layer import stratified_carry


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
    centres, for the stratified layer's origin heights.  Returns the volume that went
    through the pool (cell volumes).
    """
    S = local.shape[0]
    change = new_open[local] - old
    balanced = balanced_flows(a, b, flow, size, change, S)
    cells = np.arange(S)
    order = downhill_order(cells[np.lexsort((cells, -height))], a, b, balanced, S)
    ptr = np.arange(S + 1, dtype=np.int64)
    label = np.zeros(S, np.int64)
    if field.layer == "mixed":
        return _carry(ptr, local, old, new_open, a, b, balanced, order, label, 1, field.volume, field.unreached)
    centre_h = np.zeros(new_open.shape[0])
    centre_h[local] = up @ position[:, local]
    vol = np.asarray(field.transport.open_volume[local], dtype=float)
    m = field.markers
    return stratified_carry(ptr, local, np.ones(S), vol, old, new_open, a, b, balanced, order, label, 1, centre_h,
                            np.ascontiguousarray(up, dtype=float), m.parcel, m.offset, m.used, field.stratum,
                            field.spread, field.volume, field.unreached, *field.tracer_arrays(),
                            np.ascontiguousarray(position, dtype=float), field.lateral)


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
        a, b, flow, size = face_flows(F, forward, signs)
        return carry_cells(local, np.ascontiguousarray(old, dtype=float), new_open, a, b, flow, size,
                           np.asarray(height, dtype=float), field, up, self.position)


__all__ = ["face_flows", "face_flows_numpy", "carry_cells", "CellTransport"]
