"""Moving the species with a step of the reduced form (solver ``newton``): its segments as the flowing layer's nodes.

**What the step reports.**  A step of ``newton`` that refills segments leaves
``solver.last_transport = (model, nbr, flux, touched, h)``: the step's column model (its
segments' window cells, in order of height, with their height intervals, open volumes and
fills before the step), the segments' compass neighbours, the flux between them
(``flux (S, 4, 2)``, positive from ``s`` to the neighbour a quadrant names), which
segments it refilled and their surface heights.  A step of Eq. 14 moves material only in
a layer of zero thickness at the free surface: a refilled segment changes only in the
cells near its surface, and the flux between segments runs down the surface.

**Balanced flows.**  The solver's fluxes balance the segments' changes only to its
tolerance (~1e-3 cell volumes).  The net flow between each pair of neighbouring refilled
segments is first corrected along a spanning tree of the pairs, the pairs that carry the
most flux first (``balanced_flows``): afterwards every segment's net outflow is exactly
what it lost.

**The sweep.**  The flux runs downhill, so the segments are swept once upstream before
downstream: a topological order of the graph of flows, the highest segment first where
there is a choice (``downhill_order``).  A loop of flows (round-off between segments at
one level) is opened by cancelling its circulation, which changes no segment's net
outflow.

**Which material goes where.**  ``stratified`` (the default, the thin-layer theory of
tumblers): the layer lays down what entered it last first, ordered by the height at
which its material eroded (:mod:`granlab.mixing.layer`), on sub-cell markers
(:mod:`granlab.mixing.markers`).  ``mixed`` (``species.layer = "mixed"``, an upper bound on
mixing, not the model's answer): at every segment the inflow and the segment's erosion
are mixed, ``D_s`` of the mixture laid down and the rest passed on (:func:`_carry`), which
homogenises each step's eroded material over the whole deposit.

**Exact by construction.**  What the sweep cannot route (round-off: a segment with
material left and no downstream neighbour, one that lacks material to lay down) is booked
in a pool per pocket (the segments a step's flux connects, each of which keeps its material
exactly), laid down where it was lacking at the end; ``SpeciesField.pooled`` is its
volume (~1e-16 of the material in the tests).  Each changed cell's species are made to
sum to its new fill (to round-off); cells whose fill the step leaves as it was keep their
species bit for bit, and a step that refills nothing (``solver.last_transport is None``)
costs nothing.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..solvers.reduced import columns as C
from ..solvers.reduced.interior_point import QUADRANTS
from .layer import out_lists, stratified_carry


class ColumnTransport:
    """The species' transport for a ``newton`` solver: its open cells and the move of each refill."""

    def __init__(self, solver):
        self.solver = solver
        solver.follow_flow()  # the layer moves along the lattice's links: under lattice = "auto" they follow the flow
        #: the solver's open cells (flat grid indices): the species field's cells
        self.index = solver.cells.index
        #: the open cells' centres (3, n_open), cells from a reference cell: their places along the stream
        self.position = solver.cells.position

    def advance(self, fill: np.ndarray, field, up=None) -> float | None:
        """Move ``field``'s species with the solver's last step (new fill ``fill``, z, y, x); None if it refilled nothing."""
        last = self.solver.last_transport
        if last is None:
            return None
        model, nbr, flux, touched, h = last
        new_open = np.ascontiguousarray(fill.ravel()[self.index], dtype=float)
        field.fill_open = new_open
        up = np.ascontiguousarray(model.up if up is None else up, dtype=float)
        return carry(model, nbr, flux, touched, h, new_open, field, up, self.position)


#: the quadrants (q, component) whose flux runs to the neighbour in each compass slot (west, east, south, north)
_SLOT_FLUX = tuple(tuple((q, c) for q, pair in enumerate(QUADRANTS) for c in (0, 1) if pair[c] == slot)
                   for slot in range(4))
#: the weight every neighbour pair gets in the balancing of the flows besides its own flux (cell volumes)
BALANCE_FLOOR = 1e-3


_SLOT_Q = np.array([[q for q, c in pairs] for pairs in _SLOT_FLUX], dtype=np.int64)
_SLOT_C = np.array([[c for q, c in pairs] for pairs in _SLOT_FLUX], dtype=np.int64)


@numba.njit(cache=True)
def flux_sizes(flux):
    """Each constraint's flux size (S, 4): ``|flux[s, q]|`` over the two neighbours a quadrant names."""
    S, Q = flux.shape[0], flux.shape[1]
    out = np.empty((S, Q))
    for s in range(S):
        for q in range(Q):
            out[s, q] = math.sqrt(flux[s, q, 0] * flux[s, q, 0] + flux[s, q, 1] * flux[s, q, 1])
    return out


def edge_flows(nbr, flux, touched):
    """The net flow between neighbouring refilled segments: (a, b, flow from a to b, |flux| on the pair), a < b."""
    return _edge_flows(nbr, flux, touched, _SLOT_Q, _SLOT_C)


@numba.njit(cache=True)
def _edge_flows(nbr, flux, touched, slot_q, slot_c):
    """``edge_flows``: each pair's entries bucketed by its first segment, a bucket's few sorted by the second."""
    S = nbr.shape[0]
    start = np.zeros(S + 1, np.int64)
    for s in range(S):
        if not touched[s]:
            continue
        for slot in range(4):
            t = nbr[s, slot]
            if t < 0 or t == s or not touched[t]:
                continue
            start[min(s, t) + 1] += 1
    for s in range(S):
        start[s + 1] += start[s]
    m = start[S]
    other = np.empty(m, np.int64)
    f = np.empty(m)
    at = start[:S].copy()
    for s in range(S):
        if not touched[s]:
            continue
        for slot in range(4):
            t = nbr[s, slot]
            if t < 0 or t == s or not touched[t]:
                continue
            v = flux[s, slot_q[slot, 0], slot_c[slot, 0]] + flux[s, slot_q[slot, 1], slot_c[slot, 1]]
            lo = min(s, t)
            q = at[lo]
            at[lo] += 1
            other[q] = max(s, t)
            f[q] = v if s < t else -v
            while q > start[lo] and other[q - 1] > other[q]:  # a bucket holds a few: insertion
                other[q - 1], other[q] = other[q], other[q - 1]
                f[q - 1], f[q] = f[q], f[q - 1]
                q -= 1
    a = np.empty(m, np.int64)
    b = np.empty(m, np.int64)
    flow = np.zeros(m)
    size = np.zeros(m)
    n = -1
    for lo in range(S):
        last = -1
        for q in range(start[lo], start[lo + 1]):
            if other[q] != last:
                n += 1
                last = other[q]
                a[n] = lo
                b[n] = last
            flow[n] += f[q]
            size[n] += abs(f[q])
    n += 1
    return a[:n], b[:n], flow[:n], size[:n]


def balanced_flows(a, b, flow, size, change, S):
    """The flows made to balance every segment's change of material exactly (to round-off).

    The solver's fluxes move what the segments gain and lose only to its tolerance: each
    segment's imbalance ``r = -change - div(flow)`` is ~1e-3 cell volumes.  It is carried
    along a spanning tree of the pairs, the heaviest first (Kruskal on ``w = |flux| +
    BALANCE_FLOOR``): a tree edge carries the imbalance of the subtree beyond it, which
    balances every segment exactly and puts the correction where the material flows most.
    (The smallest correction in the ``1/w`` norm needs a weighted graph Laplacian solved
    every step, which cost more than the rest of the species' transport together: see
    ``reports/mixing_cost``.)
    """
    div = np.bincount(a, flow, minlength=S) - np.bincount(b, flow, minlength=S)
    r = -change - div
    out = flow.copy()
    if a.size:
        key = -(size + BALANCE_FLOOR)
        by_weight = np.argsort(key)  # the stable order itself where no two weights are equal, as is usual
        ranked = key[by_weight]
        if (ranked[1:] == ranked[:-1]).any():
            by_weight = np.argsort(key, kind="stable")
        _tree_balance(a, b, by_weight, r, S, out)
    return out


@numba.njit(cache=True)
def _tree_balance(a, b, by_weight, r, S, flow):
    """Add to ``flow`` the correction along the heaviest spanning forest whose divergence is ``r`` (see balanced_flows)."""
    parent = np.arange(S)
    degree = np.zeros(S + 1, np.int64)
    tree = np.zeros(a.shape[0], np.bool_)
    for e in by_weight:
        x, y = C._root(parent, a[e]), C._root(parent, b[e])
        if x != y:
            parent[max(x, y)] = min(x, y)
            tree[e] = True
            degree[a[e] + 1] += 1
            degree[b[e] + 1] += 1
    for s in range(S):
        degree[s + 1] += degree[s]
    adj_edge = np.empty(degree[S], np.int64)
    at = degree[:S].copy()
    for e in range(a.shape[0]):
        if tree[e]:
            adj_edge[at[a[e]]] = e
            at[a[e]] += 1
            adj_edge[at[b[e]]] = e
            at[b[e]] += 1
    up_edge = np.full(S, -1, np.int64)  # the tree edge towards each node's root
    seen = np.zeros(S, np.bool_)
    queue = np.empty(S, np.int64)
    n = 0
    for root in range(S):
        if seen[root] or degree[root + 1] == degree[root]:
            continue
        seen[root] = True
        queue[n] = root
        n += 1
        head = n - 1
        while head < n:
            u = queue[head]
            head += 1
            for k in range(degree[u], degree[u + 1]):
                e = adj_edge[k]
                v = b[e] if a[e] == u else a[e]
                if not seen[v]:
                    seen[v] = True
                    up_edge[v] = e
                    queue[n] = v
                    n += 1
    sub = r.copy()
    for q in range(n - 1, -1, -1):  # leaves first: each node hands its subtree's imbalance to its parent
        u = queue[q]
        e = up_edge[u]
        if e < 0:
            continue
        if a[e] == u:
            flow[e] += sub[u]
            sub[b[e]] += sub[u]
        else:
            flow[e] -= sub[u]
            sub[a[e]] += sub[u]


def carry(model, nbr, flux, touched, h, new_open, field, up, position) -> float:
    """Move ``field``'s species with one refill, in place, by its layer rule (``field.layer``).

    ``position`` (3, n_open): the open cells' centres (cells); the layer places material
    along each node's stream on a surface of the solver's slope ``gamma``.

    ``stratified`` (the default): the flowing layer lays down what entered it last first
    (:func:`granlab.mixing.layer.stratified_carry`, on the field's markers); ``mixed``: the
    inflow and each segment's erosion mixed (:func:`_carry`, an upper bound on mixing).
    Returns the volume that went through the pools (cell volumes): what the balanced flows
    could not route down the sweep's order, round-off where the flows are consistent.
    """
    S = model.size
    label = C.flux_pockets(S, nbr, flux_sizes(flux))
    new_window = new_open[model.cell]
    change = np.zeros(S)
    if model.ptr[-1]:
        change = np.add.reduceat(new_window - model.fill, model.ptr[:-1])
        change[model.ptr[1:] == model.ptr[:-1]] = 0.0
    change[~touched] = 0.0
    changing = np.flatnonzero(new_window != model.fill)  # the window cells whose fill the step changes
    field.changed_cells = model.cell[changing]
    a, b, flow, size = edge_flows(nbr, flux, touched)
    flow = balanced_flows(a, b, flow, size, change, S)
    segs = np.flatnonzero(touched)
    order = downhill_order(segs[np.lexsort((segs, -h[segs]))], a, b, flow, S)
    npockets = int(label.max()) + 1
    if field.layer == "mixed":
        return _carry(model.ptr, model.cell, model.fill, new_open, a, b, flow, order, label, npockets,
                      field.volume, field.unreached)
    m = field.markers
    return stratified_carry(model.ptr, model.cell, model.width, model.vol, model.fill, new_open, a, b, flow, order,
                            label, npockets, float(field.solver.gamma), up, m.parcel, m.offset, m.used, field.stratum,
                            field.spread, field.volume, field.unreached, *field.tracer_arrays(), position, field.lateral,
                            field.layer_work, changing)


@numba.njit(cache=True)
def _heap_push(heap, size, v):
    """Push ``v`` onto the binary min-heap ``heap[:size]``; returns the new size."""
    heap[size] = v
    i = size
    while i > 0 and heap[(i - 1) // 2] > heap[i]:
        p = (i - 1) // 2
        heap[i], heap[p] = heap[p], heap[i]
        i = p
    return size + 1


@numba.njit(cache=True)
def downhill_order(by_height, ea, eb, ef, S):
    """The segments ``by_height`` (in order of decreasing height) ordered so that every flow runs down the order.

    Kahn's topological sort of the graph of flows, taking the highest segment first among
    those all of whose inflow is placed.  Where the flows close a loop (round-off and
    balancing corrections between segments at one level) the loop's circulation is
    cancelled: its smallest flow is taken off every flow of the loop, which leaves every
    segment's net outflow as it was and opens the loop (``ef`` is changed in place).
    """
    n = by_height.shape[0]
    rank = np.full(S, -1, np.int64)
    for r in range(n):
        rank[by_height[r]] = r
    m = ea.shape[0]
    tail = np.full(m, -1, np.int64)
    head = np.full(m, -1, np.int64)
    indeg = np.zeros(n, np.int64)
    optr = np.zeros(n + 1, np.int64)
    iptr = np.zeros(n + 1, np.int64)
    for e in range(m):
        u, v = rank[ea[e]], rank[eb[e]]
        if ef[e] < 0.0:
            u, v = v, u
        if u >= 0 and v >= 0 and ef[e] != 0.0:
            tail[e] = u
            head[e] = v
            optr[u + 1] += 1
            iptr[v + 1] += 1
            indeg[v] += 1
    for r in range(n):
        optr[r + 1] += optr[r]
        iptr[r + 1] += iptr[r]
    oedge = np.empty(optr[n], np.int64)
    iedge = np.empty(iptr[n], np.int64)
    oat = optr[:n].copy()
    iat = iptr[:n].copy()
    for e in range(m):
        if tail[e] >= 0:
            oedge[oat[tail[e]]] = e
            oat[tail[e]] += 1
            iedge[iat[head[e]]] = e
            iat[head[e]] += 1
    done = np.zeros(n, np.bool_)
    heap = np.empty(n, np.int64)  # ready segments, a min-heap on rank (the highest first)
    size = 0
    for r in range(n):
        if indeg[r] == 0:
            heap[size] = r  # ranks pushed in increasing order form a valid heap
            size += 1
    out = np.empty(n, np.int64)
    stamp = np.full(n, -1, np.int64)
    via = np.full(n, -1, np.int64)
    placed = 0
    scan = 0
    walks = 0
    while placed < n:
        if size == 0:  # every segment left has inflow from another left: cancel one loop's circulation
            while done[scan]:
                scan += 1
            x = scan
            walks += 1
            while stamp[x] != walks:
                stamp[x] = walks
                for k in range(iptr[x], iptr[x + 1]):
                    e = iedge[k]
                    if ef[e] != 0.0 and not done[tail[e]]:
                        via[x] = e
                        break
                x = tail[via[x]]
            # x is on the loop: x <- tail(via[x]) <- ... <- x
            least = math.inf
            y = x
            while True:
                least = min(least, abs(ef[via[y]]))
                y = tail[via[y]]
                if y == x:
                    break
            y = x
            while True:
                e = via[y]
                if abs(ef[e]) <= least:
                    ef[e] = 0.0
                    indeg[head[e]] -= 1
                    if indeg[head[e]] == 0:
                        size = _heap_push(heap, size, head[e])
                else:
                    ef[e] -= least if ef[e] > 0.0 else -least
                y = tail[e]
                if y == x:
                    break
            continue
        r = heap[0]
        size -= 1
        heap[0] = heap[size]
        i = 0
        while True:
            c = 2 * i + 1
            if c >= size:
                break
            if c + 1 < size and heap[c + 1] < heap[c]:
                c += 1
            if heap[i] <= heap[c]:
                break
            heap[i], heap[c] = heap[c], heap[i]
            i = c
        done[r] = True
        out[placed] = by_height[r]
        placed += 1
        for k in range(optr[r], optr[r + 1]):
            e = oedge[k]
            if ef[e] == 0.0:
                continue  # cancelled: its head's count was taken down then
            v = head[e]
            indeg[v] -= 1
            if indeg[v] == 0:
                size = _heap_push(heap, size, v)
    return out


@numba.njit(cache=True)
def _carry(ptr, cell, old, new, ea, eb, ef, order, label, npockets, volume, unreached):
    """The ``mixed`` layer: per node in the sweep's order, inflow and erosion mixed, the node's gain laid from the mix."""
    count = volume.shape[0]
    S = label.shape[0]
    n = order.shape[0]
    pos = np.full(S, -1, np.int64)
    for r in range(n):
        pos[order[r]] = r
    # what each segment erodes (and its species) and lays down
    erode = np.zeros(S)
    lay = np.zeros(S)
    eroded = np.zeros((S, count))
    for r in range(n):
        s = order[r]
        for k in range(ptr[s], ptr[s + 1]):
            f = old[k]
            g = new[cell[k]]
            if g < f:
                erode[s] += f - g
                share = (f - g) / f
                for i in range(count):
                    eroded[s, i] += volume[i, cell[k]] * share
            elif g > f:
                lay[s] += g - f
    nout, dst, wt = out_lists(ea, eb, ef, pos, n)  # the balanced flows down the sweep's order
    # the sweep
    inflow = np.zeros(n)
    inflow_sp = np.zeros((n, count))
    laid = np.zeros((n, count))
    owed = np.zeros(n)
    pool = np.zeros(npockets)
    pool_sp = np.zeros((npockets, count))
    for r in range(n):
        s = order[r]
        avail = inflow[r] + erode[s]
        rest = 0.0
        if avail >= lay[s]:
            if avail > 0.0:
                keep = lay[s] / avail
                rest = avail - lay[s]
                for i in range(count):
                    a = inflow_sp[r, i] + eroded[s, i]
                    laid[r, i] = a * keep
                    inflow_sp[r, i] = a * (rest / avail)  # reused: what flows on
        else:
            for i in range(count):
                laid[r, i] = inflow_sp[r, i] + eroded[s, i]
            owed[r] = lay[s] - avail
        if rest > 0.0:
            total = 0.0
            for e in range(nout[r], nout[r + 1]):
                total += wt[e]
            if total > 0.0:
                for e in range(nout[r], nout[r + 1]):
                    part = wt[e] / total
                    b = dst[e]
                    inflow[b] += rest * part
                    for i in range(count):
                        inflow_sp[b, i] += inflow_sp[r, i] * part
            else:
                p = label[s]
                pool[p] += rest
                for i in range(count):
                    pool_sp[p, i] += inflow_sp[r, i]
    pooled = 0.0
    for p in range(npockets):
        pooled += pool[p]
    # the pools: laid down where material was lacking (each pocket's pool holds what its segments lacked)
    for r in range(n):
        if owed[r] > 0.0:
            p = label[order[r]]
            if pool[p] > 0.0:
                for i in range(count):
                    laid[r, i] += pool_sp[p, i] * (owed[r] / pool[p])
            else:  # round-off: lay it down as what this segment lays down already, else as species 0
                total = 0.0
                for i in range(count):
                    total += laid[r, i]
                for i in range(count):
                    laid[r, i] += owed[r] * (laid[r, i] / total if total > 0.0 else (1.0 if i == 0 else 0.0))
    # the cells
    for r in range(n):
        s = order[r]
        for k in range(ptr[s], ptr[s + 1]):
            f = old[k]
            j = cell[k]
            g = new[j]
            if g == f:
                continue
            if g < f:
                keep = g / f
                for i in range(count):
                    volume[i, j] *= keep
                unreached[j] *= keep
            else:
                share = (g - f) / lay[s]
                for i in range(count):
                    volume[i, j] += laid[r, i] * share
            total = 0.0
            for i in range(count):
                if volume[i, j] < 0.0:
                    volume[i, j] = 0.0
                total += volume[i, j]
            if g <= 0.0:
                for i in range(count):
                    volume[i, j] = 0.0
                unreached[j] = 0.0
            elif total <= 0.0:  # round-off: a gain with no species to lay down
                volume[0, j] = g
            else:
                scale = g / total
                for i in range(count):
                    volume[i, j] *= scale
                if unreached[j] > g:
                    unreached[j] = g
    return pooled
