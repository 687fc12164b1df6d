"""The stratified flowing layer: which material a step lays down where (``docs/mixing.md``).

Eq. 14 gives a step's fluxes -- how much material crosses each part of the surface -- but
every plan that moves the same amounts costs the same, so it does not say *which*
material is laid down where.  Thin-layer theory of tumblers does: material enters the
flowing layer from below, as the bed rises into it, and leaves it from below, onto the
bed, so what entered last leaves first.  Along one path of the flow the material eroded
nearest upstream of a deposit is laid down first, and what eroded farthest upstream
travels farthest (in a drum: a particle that enters at distance s from the middle of the
surface is laid down at -s, at its own distance from the axis).

**The order where flows merge and split.**  The nodes of the flow graph (a segment of
``newton``, a cell of ``alg2``) are swept once, upstream before downstream, every flow
from an earlier node to a later one (``downhill_order``, with the flows balanced to each
node's change of material: ``balanced_flows``).  That order is the order in which the
layer picks its material up, so each piece of the layer carries its *entry*: the sweep
position of the node where it eroded, and within one node its place along the stream
(:func:`along_keys`: its foot on a surface of slope ``gamma`` through the node, the most
upstream first).  A node lays down the material that entered last first, into its most
upstream gaining cell first, each cell's band from its top down; where flows merge, their strata
interleave by entry; where the flow splits, each branch takes the material on its side of
the stream (below).  On a single path this is exactly last-in-first-out, whatever the
slope (an order by the height at which material eroded would be the same on a steep path,
but a surface near the horizontal leaves its heights to the cells' sub-cell offsets).

**Across the stream** (``lateral_on``).  Each piece also keeps its place across the
stream as a place in the container: the middle of its lateral extent (a point, cells) and
its half-width.  At a node it spans ``(p - centre) . perp`` plus or minus its half-width
(:func:`stream_geometry`: a node's lateral direction ``perp`` is ``up x v``, ``v`` the
direction of its outflow); what a node erodes spans half a cell either side of its
centre.  Where the flow splits, the branches, ordered across the stream, cut the strata's
lateral spread at the quantiles of their shares of the flow (:func:`_pass_lateral`): each
gets exactly its share, the material on its side, and each part keeps the place it took.
A place relative to each node's stream (a share of its width, its inflows side by side)
would keep the order across one node but not the distances: every node where material is
laid down from one side moves the next cut, a kick across the stream that no later node
undoes.  Splitting every stratum in proportion to
the flows instead is crosswind diffusion, about a node across the stream at every split
of a flow oblique to the lattice; it remains where a node's flow is too near the vertical
to have a lateral direction (``LATERAL_MIN``).

**Resolution.**  Pieces that eroded at one node within ``STRATUM`` cells of each other
along its stream are one stratum at every node they reach (pieces of different nodes never
are: the order along the flow is kept whatever ``STRATUM``; within one node the place along
the stream is the sub-cell part of the order along the path: ``docs/mixing.md``, "Within a
node" and "The layer's resolution"), neighbouring
strata (in entry order) of one composition are one where they lie side by side across
the stream (``LATERAL_SAME``; nothing is lost: the order among them does not matter to
the species; where tracers ride the layer they are kept apart), and a layer of more than
``MAX_STRATA`` strata merges neighbouring strata (in entry order, across nodes) until it
has no more: the layer's own resolution, and a mixing of the layer's order wherever it
acts, which finer strata of a node's erosion make more frequent.  Material leaves a
cell from its highest markers and is laid down as new markers at the height of the band
it fills (:mod:`granlab.mixing.markers`).

Where the strata split in proportion, a branch that takes less than ``THIN_BRANCH`` of a
node's outflow (the round-off and balancing corrections sideways of the flow) gets one
piece of the layer's mixture instead of a share of every stratum: the strata would
otherwise spread into every neighbouring lane, each carrying a sliver of all of them.

**Diffusion** (``spread`` > 0): physical mixing across the layer, explicit and optional, as
a Gaussian average of the strata's concentrations over the layer's depth (the volume of
the strata between two, in cell volumes) with standard deviation ``spread`` at each node
(``granlab.mixing.field`` derives it from ``species.diffusivity``).  With ``spread = 0``
the flow alone decides.

**Exact by construction.**  Every species moves only between markers and the layer, so its
volume is conserved to round-off; what the sweep cannot route (round-off: a node with
material left and no outflow, one short of what it lays down) goes through one pool per
pocket of connected flow and is laid down where material was lacking.  Each changed cell
is made to hold exactly its new fill; a cell whose fill the step leaves as it was keeps
its markers bit for bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .. import compile_ahead
from .markers import add_marker, marker_heights, merge_nearest, remove_marker, settle_cells

# The sweep's helpers called once a node, and its smallest ones, are inlined (numba's IR
# inlining, ``inline="always"``); the lay-down writes each new marker out and the changed
# cells are settled by one call (``settle_cells``): a helper called for each part or cell,
# inlined or not, would pass each array argument's reference in and out (an atomic count each).
# Arrays are copied and cleared by loops rather than slice assignments: numba compiles each slice
# assignment's shape check with its error message, the larger part of these helpers' compile time.

#: pieces that eroded at one node within this many cells of each other along its stream are one stratum (half a
#: cell: below the grid's own scale, where the order along the stream still tells the pieces' places apart; a
#: quarter cell keeps a little more and costs a tenth more time; docs/mixing.md, "Within a node")
STRATUM = 0.5
#: neighbouring strata whose concentrations differ by less than this are one
SAME_COMPOSITION = 1e-9
#: the most strata a node's layer keeps (neighbours in entry order merge beyond it): a bound on the layer's work in
#: a pathological flow, far above what a layer of one-cell strata holds (docs/mixing.md, "The layer's resolution")
MAX_STRATA = 4096
#: a branch taking less than this share of a node's outflow gets one piece of the layer's mixture, not its strata
THIN_BRANCH = 0.02
#: a piece's entry is its node's sweep position minus this times its place along the node's stream (cells,
#: ``along_keys``): within a node, the most upstream first
PLACE_IN_ENTRY = 1e-4


@numba.njit(cache=True)
def out_lists(ea, eb, ef, pos, n):
    """The flows down the sweep's order as out-lists per sweep position (CSR): ``nout`` (n + 1), ``dst``, ``wt``.

    Flow ``e`` runs from ``ea[e]`` to ``eb[e]`` where ``ef[e] > 0`` (the other way where it
    is negative); ``pos`` is each node's sweep position (-1: not swept).  The weight is the
    flow's size.
    """
    nout = np.zeros(n + 1, np.int64)
    for e in range(ea.shape[0]):
        u, v = pos[ea[e]], pos[eb[e]]
        if ef[e] < 0.0:
            u, v = v, u
        if u >= 0 and v > u and ef[e] != 0.0:
            nout[u + 1] += 1
    for r in range(n):
        nout[r + 1] += nout[r]
    dst = np.empty(nout[n], np.int64)
    wt = np.empty(nout[n])
    at = nout[:n].copy()
    for e in range(ea.shape[0]):
        u, v = pos[ea[e]], pos[eb[e]]
        if ef[e] < 0.0:
            u, v = v, u
        if u >= 0 and v > u and ef[e] != 0.0:
            dst[at[u]] = v
            wt[at[u]] = abs(ef[e])
            at[u] += 1
    return nout, dst, wt


@numba.njit(cache=True)
def _grow(h, g, f, nxt, u, need):
    """The pieces' arrays (entry, composition row, share of it, next piece, lateral interval) with room for ``need``.

    Callers make room before a loop that adds pieces: array variables reassigned inside a
    hot loop cost numba reference counting at every iteration.
    """
    if need <= h.shape[0]:
        return h, g, f, nxt, u
    cap = max(2 * h.shape[0], need)
    h2 = np.empty(cap)
    g2 = np.empty(cap, np.int64)
    f2 = np.empty(cap)
    n2 = np.empty(cap, np.int64)
    u2 = np.empty((cap, u.shape[1]))
    for i in range(h.shape[0]):
        h2[i] = h[i]
        g2[i] = g[i]
        f2[i] = f[i]
        n2[i] = nxt[i]
        for k in range(u.shape[1]):
            u2[i, k] = u[i, k]
    return h2, g2, f2, n2, u2


@numba.njit(cache=True)
def _room(C, n, more):
    """The composition store ``C`` (rows, count) with room for ``more`` rows after its first ``n``."""
    if n + more <= C.shape[0]:
        return C
    C2 = np.empty((max(2 * C.shape[0], n + more), C.shape[1]))
    for i in range(n):
        for k in range(C.shape[1]):
            C2[i, k] = C[i, k]
    return C2


#: lateral intervals whose ends differ by less than this (cells across the stream) are one
LATERAL_SAME = 0.02
#: a node's stream has a lateral direction where its flow's horizontal part is at least this share of it
LATERAL_MIN = 0.3


@numba.njit(cache=True)
def stream_geometry(ptr, cell, order, position, up, nout, dst, wt):
    """Each swept node's centre and lateral direction: the frame in which the layer places its material across the stream.

    A node's centre is the mean of its cells' ``position`` (3, n_open, cells); its stream
    runs along ``v``, the flows' directions to the nodes it feeds weighted by their size
    (the directions from the nodes feeding it where it feeds none), and its lateral
    direction is ``up x v`` normalised: across the stream, in the free surface.
    ``lateral[r]`` is False where ``v`` is too near the vertical (``LATERAL_MIN``) to have one.
    A piece of the layer at the point ``p`` (cells, container frame) lies at
    ``(p - centre[r]) . perp[r]`` across node ``r``'s stream.
    """
    n = order.shape[0]
    centre = np.zeros((n, 3))
    for r in range(n):
        s = order[r]
        k0, k1 = ptr[s], ptr[s + 1]
        for k in range(k0, k1):
            for x in range(3):
                centre[r, x] += position[x, cell[k]]
        if k1 > k0:
            for x in range(3):
                centre[r, x] /= k1 - k0
    v = np.zeros((n, 3))
    vin = np.zeros((n, 3))
    for r in range(n):
        for e in range(nout[r], nout[r + 1]):
            b = dst[e]
            d0 = centre[b, 0] - centre[r, 0]
            d1 = centre[b, 1] - centre[r, 1]
            d2 = centre[b, 2] - centre[r, 2]
            norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if norm > 0.0:  # the components one by one: no array made a flow
                v[r, 0] += wt[e] * d0 / norm
                v[r, 1] += wt[e] * d1 / norm
                v[r, 2] += wt[e] * d2 / norm
                vin[b, 0] += wt[e] * d0 / norm
                vin[b, 1] += wt[e] * d1 / norm
                vin[b, 2] += wt[e] * d2 / norm
    perp = np.zeros((n, 3))
    lateral = np.zeros(n, np.bool_)
    for r in range(n):
        w = v[r] if (v[r, 0] != 0.0 or v[r, 1] != 0.0 or v[r, 2] != 0.0) else vin[r]
        p0 = up[1] * w[2] - up[2] * w[1]
        p1 = up[2] * w[0] - up[0] * w[2]
        p2 = up[0] * w[1] - up[1] * w[0]
        pn = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        wn = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        if wn > 0.0 and pn >= LATERAL_MIN * wn:
            lateral[r] = True
            perp[r, 0], perp[r, 1], perp[r, 2] = p0 / pn, p1 / pn, p2 / pn
    return centre, perp, lateral


@numba.njit(cache=True)
def along_keys(up, perp, has_dir, slope):
    """Each swept node's direction along its stream: a piece at ``p`` lies at ``(p - centre[r]) . key[r]`` (cells).

    The place along a surface of slope ``slope`` (the angle of repose's tangent, ``b = atan
    slope``) through the node, larger upstream: ``sin(b) up - cos(b) v``, ``v = perp x up``
    the stream's horizontal direction.  Material crosses the surface along its normal where
    the bed rises into the layer (a drum turned about its axis: the bed's velocity at the
    surface of a half-full drum is normal to it), so a piece's place is its foot on the
    surface.  A node with no stream direction (``has_dir`` False) keeps the height (``up``).
    """
    n = perp.shape[0]
    key = np.empty((n, 3))
    c = 1.0 / math.sqrt(1.0 + slope * slope)
    sn = slope * c
    for r in range(n):
        if has_dir[r]:
            v0 = perp[r, 1] * up[2] - perp[r, 2] * up[1]
            v1 = perp[r, 2] * up[0] - perp[r, 0] * up[2]
            v2 = perp[r, 0] * up[1] - perp[r, 1] * up[0]
            key[r, 0] = sn * up[0] - c * v0
            key[r, 1] = sn * up[1] - c * v1
            key[r, 2] = sn * up[2] - c * v2
        else:
            for x in range(3):
                key[r, x] = up[x]
    return key


@numba.njit(cache=True, inline="always")
def place_along(position, j, centre, key):
    """Open cell ``j``'s centre's place along a node's stream: ``(position[:, j] - centre) . key`` (cells)."""
    return ((position[0, j] - centre[0]) * key[0] + (position[1, j] - centre[1]) * key[1]
            + (position[2, j] - centre[2]) * key[2])


@numba.njit(cache=True)
def lay_order(ks, m, cell, position, centre, key, along, seq, kbuf):
    """The order in which a node lays down into its window cells ``ks[:m]``: ``seq[:m]``, places in ``ks``.

    Along the stream (``along``): the most upstream cell first (by its centre's place along
    ``key`` from ``centre``, ties in the given order); otherwise the given order (the cells'
    heights, lowest first).
    """
    for q in range(m):
        seq[q] = q
    if not along:
        return
    for q in range(m):
        kbuf[q] = place_along(position, cell[ks[q]], centre, key)
    for p in range(1, m):  # insertion sort, descending (a node has a few cells)
        q = p
        while q > 0 and kbuf[q - 1] < kbuf[q]:
            kbuf[q - 1], kbuf[q] = kbuf[q], kbuf[q - 1]
            seq[q - 1], seq[q] = seq[q], seq[q - 1]
            q -= 1


@numba.njit(cache=True, inline="always")
def _mass_below(lo, hi, dens, n, x):
    """The material below ``x`` of ``n`` uniform spreads, spread ``k`` with density ``dens[k]`` over ``[lo[k], hi[k]]``.

    Monotone in ``x`` in floating point as in exact arithmetic (each term is, and so is a
    sum taken in a fixed order), which is what lets :func:`_lateral_cuts` bracket a cut by
    comparisons alone.
    """
    b0 = b1 = b2 = b3 = 0.0  # four sums, four spreads at a time: independent chains of additions
    k = 0
    while k + 4 <= n:
        b0 += dens[k] * (min(max(x, lo[k]), hi[k]) - lo[k])
        b1 += dens[k + 1] * (min(max(x, lo[k + 1]), hi[k + 1]) - lo[k + 1])
        b2 += dens[k + 2] * (min(max(x, lo[k + 2]), hi[k + 2]) - lo[k + 2])
        b3 += dens[k + 3] * (min(max(x, lo[k + 3]), hi[k + 3]) - lo[k + 3])
        k += 4
    while k < n:
        b0 += dens[k] * (min(max(x, lo[k]), hi[k]) - lo[k])
        k += 1
    return (b0 + b1) + (b2 + b3)


@numba.njit(cache=True, inline="always")
def _lateral_cuts(S_u, S_v, t, share, cuts, pts, lo, hi, dens):
    """Where across the stream (cells from the node's centre) the strata ``0..t``'s material reaches each cumulative ``share``.

    The strata's material spreads evenly over their lateral intervals ``S_u`` (none of zero
    width), so the material below ``x``, :func:`_mass_below`, is piecewise linear between the
    intervals' ends.  ``share`` (the branches' cumulative shares of it, the last 1) is cut at
    its quantiles into ``cuts`` (one more than the branches: the strata's lowest end first,
    their highest last): the cut for ``share[e]`` is the leftmost ``x`` where the material
    below reaches ``share[e]`` of it, on the stretch from the last end with less below it
    to the next end, where it rises linearly.  The ends are bracketed by selection (a
    pivot's material compared with the amount discards the ends on one side of it), so a
    cut costs ``O(t log t)`` operations, not the ``O(t^2)`` of sorting the ends and summing
    the densities stretch by stretch.  ``pts``, ``lo``, ``hi``, ``dens``: room for the
    intervals' ends (at least ``2 t + 2``) and for the strata with material (``t + 1``).
    """
    nb = share.shape[0]
    total = 0.0
    n = 0
    for q in range(t + 1):  # the strata with material, their intervals and densities side by side
        if S_v[q] > 0.0:
            total += S_v[q]
            lo[n] = S_u[q, 0]
            hi[n] = S_u[q, 1]
            dens[n] = S_v[q] / (S_u[q, 1] - S_u[q, 0])
            n += 1
    lo_all = np.inf
    hi_all = -np.inf
    for k in range(n):
        lo_all = min(lo_all, lo[k])
        hi_all = max(hi_all, hi[k])
    cuts[0] = lo_all
    for e in range(1, nb):
        target = share[e - 1] * total
        for k in range(n):
            pts[2 * k] = lo[k]
            pts[2 * k + 1] = hi[k]
        npts = 2 * n
        a = -np.inf  # the largest end known to have less than ``target`` below it
        b = np.inf  # the smallest end known to have at least ``target`` below it
        mass_a = mass_b = 0.0
        while npts > 0:
            pivot = pts[npts // 2]
            below = _mass_below(lo, hi, dens, n, pivot)
            if below < target:
                a, mass_a = pivot, below
            else:
                b, mass_b = pivot, below
            kept = 0
            for p in range(npts):  # the ends strictly between the two brackets remain
                x = pts[p]
                pts[kept] = x
                kept += (x > a) & (x < b)
            npts = kept
        if a == -np.inf:
            cuts[e] = lo_all
        elif b == np.inf:
            cuts[e] = hi_all
        else:  # no end lies between a and b: the material below rises linearly from mass_a to mass_b there
            cuts[e] = min(a + (target - mass_a) / (mass_b - mass_a) * (b - a), b)
    for e in range(1, nb + 1):
        cuts[e] = max(cuts[e], cuts[e - 1])
    cuts[nb] = hi_all


@numba.njit(cache=True, inline="always")
def _pass_lateral(r, t, S_h, S_v, S_u, base, nout, dst, wt, total, perp, centre, cuts, share, P_h, P_g, P_f,
                  P_next, P_u, head, npieces, side, by, pts, lo, hi, dens):
    """Node ``r`` passes its strata ``0..t`` on, each branch taking the material on its side of the stream.

    The branches are ordered across the stream (by the side of ``r``'s lateral direction
    ``perp[r]`` their node lies on) and cut the strata's lateral spread at the quantiles of
    their shares of the flow (:func:`_lateral_cuts`): each gets exactly its share of the
    material, the part of every stratum that lies within its cut, and that part keeps its
    place (``P_u[:, 2:5]``, the middle of the part put back in the container frame along
    ``perp[r]``, and ``P_u[:, 5]``, its half-width): a piece refers to its stratum's
    composition (row ``base + q`` of the store) and the share of it it takes.
    Returns the pieces' new count; the caller makes room for ``(t + 1)`` pieces a branch.
    ``side``, ``by``: room for the branches; ``pts``, ``lo``, ``hi``, ``dens``: for :func:`_lateral_cuts`.
    """
    e0, e1 = nout[r], nout[r + 1]
    nb = e1 - e0
    for k in range(nb):
        e = e0 + k
        d0 = centre[dst[e], 0] - centre[r, 0]
        d1 = centre[dst[e], 1] - centre[r, 1]
        d2 = centre[dst[e], 2] - centre[r, 2]
        norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        side[k] = (d0 * perp[r, 0] + d1 * perp[r, 1] + d2 * perp[r, 2]) / norm if norm > 0.0 else 0.0
    for k in range(nb):
        by[k] = k
    _sort_by(by, nb, side)
    acc = 0.0
    for k in range(nb):
        acc += wt[e0 + by[k]]
        share[k] = acc / total
    share[nb - 1] = 1.0
    for q in range(t + 1):  # a stratum of no lateral extent: the narrowest interval round it
        if S_u[q, 1] - S_u[q, 0] < 1e-9:
            mid = 0.5 * (S_u[q, 0] + S_u[q, 1])
            S_u[q, 0] = mid - 5e-10
            S_u[q, 1] = mid + 5e-10
    _lateral_cuts(S_u, S_v, t, share[:nb], cuts[: nb + 1], pts, lo, hi, dens)
    for k in range(nb):
        e = e0 + by[k]
        b = dst[e]
        u0, u1 = cuts[k], cuts[k + 1]
        if u1 <= u0:
            continue
        for q in range(t + 1):
            if S_v[q] <= 0.0:
                continue
            a0 = max(S_u[q, 0], u0)
            a1 = min(S_u[q, 1], u1)
            if a1 <= a0:
                continue
            frac = (a1 - a0) / (S_u[q, 1] - S_u[q, 0])
            P_h[npieces] = S_h[q]
            mid = 0.5 * (a0 + a1)  # its interval at the receiving node follows from its place
            for x in range(3):
                P_u[npieces, 2 + x] = centre[r, x] + perp[r, x] * mid
            P_u[npieces, 5] = 0.5 * (a1 - a0)
            P_g[npieces] = base + q
            P_f[npieces] = frac
            P_next[npieces] = head[b]
            head[b] = npieces
            npieces += 1
    return npieces


@numba.njit(cache=True)
def _erode_cell(parcel, offset, used, j, amount, everything, up, base, heights, order_buf, out_h, out_c, n_out,
                gone, key):
    """Take ``amount`` (cell volumes) from the top of cell ``j``'s markers into pieces ``out_*`` from ``n_out``.

    A piece's ``out_h`` is its place along the stream, ``base`` (the cell centre's) plus its
    marker's offset along ``key`` (:func:`along_keys`).  Returns the new number of pieces;
    the caller makes room for ``capacity`` more.
    """
    count = parcel.shape[2] - 1
    n = used[j]
    marker_heights(offset, used, j, up, heights)
    for m in range(n):
        order_buf[m] = m
    for p in range(1, n):  # insertion sort, highest first
        q = p
        while q > 0 and heights[order_buf[q - 1]] < heights[order_buf[q]]:
            order_buf[q - 1], order_buf[q] = order_buf[q], order_buf[q - 1]
            q -= 1
    need = amount
    for i in range(n):
        gone[i] = False
    for p in range(n):
        if need <= 0.0 and not everything:
            break
        m = order_buf[p]
        v = 0.0
        for i in range(count):
            v += parcel[j, m, i]
        if v <= 0.0:
            gone[m] = True
            continue
        take = 1.0 if (everything or v <= need) else need / v
        out_h[n_out] = base + offset[j, m, 0] * key[0] + offset[j, m, 1] * key[1] + offset[j, m, 2] * key[2]
        for i in range(count):
            out_c[n_out, i] = parcel[j, m, i] * take
        n_out += 1
        need -= v * take
        if take >= 1.0:
            gone[m] = True
        else:
            for i in range(count + 1):
                parcel[j, m, i] *= 1.0 - take
    for m in range(n - 1, -1, -1):  # from the end: remove_marker moves the last marker into the gap
        if gone[m]:
            remove_marker(parcel, offset, used, j, m)
    return n_out


#: lists up to this long are sorted by insertion (no allocation), longer ones by numpy
SHORT_SORT = 32


@numba.njit(cache=True)
def _sort_by(idx, n, key):
    """Sort ``idx[:n]`` in place by ``key[idx]``, ascending (ties keep their order)."""
    if n > SHORT_SORT:
        ks = np.empty(n)
        for p in range(n):
            ks[p] = key[idx[p]]
        srt = np.argsort(ks, kind="mergesort")
        tmp = idx[:n].copy()
        for p in range(n):
            idx[p] = tmp[srt[p]]
        return
    for p in range(1, n):
        v = idx[p]
        kv = key[v]
        q = p
        while q > 0 and key[idx[q - 1]] > kv:
            idx[q] = idx[q - 1]
            q -= 1
        idx[q] = v


@numba.njit(cache=True)
def _sort_values(a, n):
    """Sort ``a[:n]`` in place, ascending."""
    if n > SHORT_SORT:
        b = np.sort(a[:n])
        for i in range(n):
            a[i] = b[i]
        return
    for p in range(1, n):
        v = a[p]
        q = p
        while q > 0 and a[q - 1] > v:
            a[q] = a[q - 1]
            q -= 1
        a[q] = v


@numba.njit(cache=True, inline="always")
def _side_by_side(S_u, w, q):
    """Whether strata ``w`` and ``q`` span nearly one lateral interval, or two that touch (merged: the union)."""
    w0, w1, q0, q1 = S_u[w, 0], S_u[w, 1], S_u[q, 0], S_u[q, 1]
    return ((abs(w0 - q0) <= LATERAL_SAME) & (abs(w1 - q1) <= LATERAL_SAME)) | (abs(w1 - q0) <= LATERAL_SAME) | (
        abs(q1 - w0) <= LATERAL_SAME)  # every test made: no branch to mispredict


@numba.njit(cache=True, inline="always")
def _sort_pieces(idx, n, key, buf, kbuf, runs):
    """Sort the pieces ``idx[:n]`` by ``key`` (their entry), ascending, the later piece first among equal keys.

    ``idx`` comes as a node's list holds it, the latest piece first; what reaches a node
    from one source arrives in entry order, so oldest first the list is a few ascending
    runs, merged here pairwise (``buf``: room for ``2 n``, ``kbuf``: for their keys, as
    many; ``runs``: for ``n + 1``), each piece's key carried beside it.  The order is total
    (pieces are numbered as they are made), so it is the one any stable sort of the list by
    entry gives.  Returns where the sorted keys lie: ``kbuf[at:at + n]`` (``idx[:n]``'s).
    """
    for p in range(n):  # oldest first
        k = idx[n - 1 - p]
        buf[p] = k
        kbuf[p] = key[k]
    nr = 0
    runs[0] = 0
    for p in range(1, n):
        if not kbuf[p - 1] < kbuf[p]:
            nr += 1
            runs[nr] = p
    nr += 1
    runs[nr] = n
    src = 0  # the runs are in buf[src:src + n], merged into buf[dst:dst + n]
    while nr > 1:
        dst = n - src
        w = 0
        for q in range(0, nr, 2):
            a0 = runs[q]
            if q + 1 < nr:
                a1, b1 = runs[q + 1], runs[q + 2]
                i, j, o = a0, a1, a0
                while i < a1 and j < b1:
                    ei = kbuf[src + i]
                    ej = kbuf[src + j]
                    if ei < ej:
                        buf[dst + o] = buf[src + i]
                        kbuf[dst + o] = ei
                        i += 1
                    else:  # on a tie the later piece (the right run's) first
                        buf[dst + o] = buf[src + j]
                        kbuf[dst + o] = ej
                        j += 1
                    o += 1
                while i < a1:
                    buf[dst + o] = buf[src + i]
                    kbuf[dst + o] = kbuf[src + i]
                    i += 1
                    o += 1
                while j < b1:
                    buf[dst + o] = buf[src + j]
                    kbuf[dst + o] = kbuf[src + j]
                    j += 1
                    o += 1
            else:
                for o in range(a0, runs[q + 1]):
                    buf[dst + o] = buf[src + o]
                    kbuf[dst + o] = kbuf[src + o]
            runs[w] = a0
            w += 1
        runs[w] = n
        nr = w
        src = dst
    for p in range(n):
        idx[p] = buf[src + p]
    return src


@numba.njit(cache=True)
def _merge_same(m, S_e, S_c, S_v, S_first, S_u):
    """Merge neighbouring strata ``0..m-1`` (in entry order) of one composition lying side by side; returns their number.

    Nothing is lost: the order among them is moot to the species.  Each stratum is
    compared with the last one kept (itself possibly merged) and merged into it or kept
    after it: one pass, left to right, in place.
    """
    count = S_c.shape[1]
    w = -1  # the last stratum kept
    for c in range(m):
        if w >= 0 and S_v[w] > 0.0 and S_v[c] > 0.0 and _side_by_side(S_u, w, c):
            same = True
            for i in range(count):
                if abs(S_c[c, i] * S_v[w] - S_c[w, i] * S_v[c]) > SAME_COMPOSITION * S_v[w] * S_v[c]:
                    same = False
                    break
            if same:
                _absorb(w, c, S_e, S_c, S_v, S_u)
                continue
        w += 1
        if w < c:
            _move(w, c, S_e, S_c, S_v, S_first, S_u)
    return w + 1


@numba.njit(cache=True)
def _absorb(w, c, S_e, S_c, S_v, S_u):
    """Stratum ``c`` merged into ``w``, its neighbour before it in entry order: one stratum with the later entry."""
    S_e[w] = S_e[c]  # the merged stratum is laid down with the later one
    S_v[w] += S_v[c]
    S_u[w, 0] = min(S_u[w, 0], S_u[c, 0])
    S_u[w, 1] = max(S_u[w, 1], S_u[c, 1])
    for i in range(S_c.shape[1]):
        S_c[w, i] += S_c[c, i]


@numba.njit(cache=True)
def _move(w, c, S_e, S_c, S_v, S_first, S_u):
    """Stratum ``c`` copied into slot ``w``."""
    S_e[w] = S_e[c]
    S_first[w] = S_first[c]
    S_v[w] = S_v[c]
    S_u[w, 0] = S_u[c, 0]
    S_u[w, 1] = S_u[c, 1]
    for i in range(S_c.shape[1]):
        S_c[w, i] = S_c[c, i]


@numba.njit(cache=True, inline="always")
def _strata(idx, n, P_e, P_g, P_f, C, stratum, S_e, S_c, S_v, S_first, merge_same, P_u, S_u, tmp, ktmp, runs):
    """Merge the pieces ``idx[:n]`` into strata sorted by entry (first in first); returns the number of strata.

    A piece holds ``P_f`` of the composition in row ``P_g`` of the store ``C``; ``S_c`` (the
    strata's compositions) are rows of the store after every row a piece refers to.
    ``S_e`` is a stratum's entry as it passes on (its latest piece's), ``S_first`` its
    earliest piece's (where a tracer's entry finds its stratum).  ``merge_same``: merge
    neighbours of one composition (not where tracers ride the layer: they need the order
    whatever the species).  ``P_u[:, :2]`` / ``S_u`` (., 2): the lateral interval across this node's stream
    a piece / stratum spans (cells from its centre; a piece's place in the container is ``P_u[:, 2:]``,
    :func:`_pass_lateral`); merged strata span the union.  ``tmp``,
    ``ktmp``, ``runs``: for :func:`_sort_pieces`.
    """
    count = C.shape[1]
    at = _sort_pieces(idx, n, P_e, tmp, ktmp, runs)
    # the pieces within ``stratum`` of the first one's entry are one stratum
    c = -1  # the stratum being built
    first = -np.inf
    for p in range(n):
        k = idx[p]
        e = ktmp[at + p]  # P_e[k]
        if c < 0 or e - first > stratum * PLACE_IN_ENTRY:
            c += 1
            first = e
            S_e[c] = e
            S_first[c] = e
            S_v[c] = 0.0
            S_u[c, 0] = P_u[k, 0]
            S_u[c, 1] = P_u[k, 1]
            for i in range(count):
                S_c[c, i] = 0.0
        S_u[c, 0] = min(S_u[c, 0], P_u[k, 0])
        S_u[c, 1] = max(S_u[c, 1], P_u[k, 1])
        g = P_g[k]
        f = P_f[k]
        v = 0.0
        for i in range(count):
            y = C[g, i] * f
            v += y
            S_c[c, i] += y
        S_v[c] += v
    m = c + 1
    if merge_same:
        m = _merge_same(m, S_e, S_c, S_v, S_first, S_u)
    if m > MAX_STRATA:
        m = _coarsen(m, S_e, S_c, S_v, S_first, S_u)
    return m


@numba.njit(cache=True)
def _coarsen(m, S_e, S_c, S_v, S_first, S_u):
    """A layer of more than ``MAX_STRATA`` strata merges neighbours in entry order, pair by pair, until it has no more.

    The layer's own resolution; returns the number of strata.
    """
    while m > MAX_STRATA:
        w = 0
        for q in range(0, m, 2):
            _move(w, q, S_e, S_c, S_v, S_first, S_u)
            if q + 1 < m:
                _absorb(w, q + 1, S_e, S_c, S_v, S_u)
            w += 1
        m = w
    return m


@numba.njit(cache=True)
def _lay_down(s, t, cptr, kch, cell, width, vol, old, new, S_c, S_v, parcel, offset, used, up, heights, comp, laid_in,
              ch_q, ch_kk, ch_take, ch_rise, seq, along):
    """Node ``s`` lays down its strata ``0..t``, what entered last first, into its gaining cells in the order
    ``seq`` (:func:`lay_order`: along the stream, the most upstream first, each cell's band from its top down; else
    from the lowest up).

    Each part laid down is a new marker at the height of the band it fills (``cptr``,
    ``kch``: the node's changing window cells, :func:`_stratified_carry`; ``width``,
    ``vol``: each node cell's height interval and open volume; ``old``/``new``: fills
    before and after the step); the strata keep what is left (``S_c``, ``S_v``) and
    ``laid_in`` what each changing window cell (by its place in ``kch``) received.  The
    parts are recorded in the chunk arrays ``ch_q, ch_kk, ch_take, ch_rise`` (stratum,
    window cell, volume, rise) as far as they have room (none: no tracers to place).
    ``heights``, ``comp``: room for a cell's markers' heights and a composition.  Returns
    the stratum left being laid down (-1: none), the parts recorded and the place in ``seq``
    of the first window cell short of material (-1: none).
    """
    count = S_c.shape[1]
    nchunk = 0
    short = -1
    c0 = cptr[s]
    for qq in range(cptr[s + 1] - c0):
        c = c0 + seq[qq]
        kk = kch[c]
        j = cell[kk]
        f = old[kk]
        g = new[j]
        if g <= f:
            continue
        need = g - f
        below = f  # the cell's fill under the part being laid down
        while need > 0.0 and t >= 0:
            v = S_v[t]
            if v <= 0.0:
                t -= 1
                continue
            take = min(v, need)
            share = take / v
            for i in range(count):
                comp[i] = S_c[t, i] * share
            # along the stream the band fills from its top down (the first part laid the most upstream)
            level = (g - (below - f) - 0.5 * take) if along else (below + 0.5 * take)
            rise = min(max(width[kk] * (level / vol[kk] - 0.5), -0.5), 0.5)
            if used[j] == parcel.shape[1]:  # add_marker written out (no call a part): a full cell merges two first
                merge_nearest(parcel, offset, used, j, up, heights)
            mk = used[j]
            for i in range(count):
                parcel[j, mk, i] = comp[i]
            parcel[j, mk, count] = 0.0
            for x in range(3):
                offset[j, mk, x] = rise * up[x]
            used[j] = mk + 1
            if nchunk < ch_q.shape[0]:
                ch_q[nchunk], ch_kk[nchunk], ch_take[nchunk], ch_rise[nchunk] = t, kk, take, rise
                nchunk += 1
            for i in range(count):
                S_c[t, i] -= comp[i]
            S_v[t] -= take
            if S_v[t] <= 1e-300 or take == v:
                S_v[t] = 0.0
                t -= 1
            need -= take
            below += take
            laid_in[c] += take
        if need > 0.0 and short < 0:
            short = qq
    return t, nchunk, short


@numba.njit(cache=True)
def _diffuse(m, S_c, S_v, spread):
    """Average the strata's concentrations over the layer's depth with a Gaussian of std ``spread`` (volumes kept).

    A stratum's depth is the volume of the strata laid before it plus half its own (cell volumes).
    """
    count = S_c.shape[1]
    depth = np.empty(m)
    below = 0.0
    for s in range(m - 1, -1, -1):
        depth[s] = below + 0.5 * S_v[s]
        below += S_v[s]
    conc = np.zeros((m, count))
    for s in range(m):
        wsum = 0.0
        for t in range(m):
            if S_v[t] <= 0.0:
                continue
            d = (depth[s] - depth[t]) / spread
            w = math.exp(-0.5 * d * d) * S_v[t]
            wsum += w
            for i in range(count):
                conc[s, i] += w * S_c[t, i] / S_v[t]
        for i in range(count):
            conc[s, i] /= wsum if wsum > 0.0 else 1.0
    for s in range(m):
        for i in range(count):
            S_c[s, i] = conc[s, i] * S_v[s]


@numba.njit(cache=True)
def _draw(u):
    """The next of a tracer's draws in [0, 1) (a fixed irrational rotation of the last: reproducible, well spread)."""
    x = u * 7.0 + 0.6180339887498949
    return x - math.floor(x)


@numba.njit(cache=True)
def _erode_tracers(keys, sorted_idx, j, f, g, vol, width, up, r, tr_off, tr_entry, tr_head, tr_next, moved,
                   piece_entry, piece_c, got, position, tr_place):
    """Send the tracers of cell ``j`` that sit in its eroded part (above the fill ``g`` of its slab) into node ``r``.

    Each keeps its place in the container, ``tr_place`` (cells: its cell's centre in
    ``position`` plus its offset), for its side of the stream where the flow splits
    (:func:`_route_across`).

    Each enters with the piece of the cell's eroded material it sits in (``piece_entry``,
    ``piece_c``: the entries and compositions of the ``got`` pieces :func:`_erode_cell` took
    from the cell, highest first, from its fill ``f`` down), found by the cell's material
    below the tracer.  A tracer's own place along the stream would not do: where it lies
    upstream of every piece its cell gave (a tracer off its marker's place, as after a
    merge of markers or at the start), it would fall into an earlier stratum and be laid
    down downstream of its material: an outward drift in a drum.
    """
    count = piece_c.shape[1]
    a = np.searchsorted(keys, j)
    while a < keys.shape[0] and keys[a] == j:
        i = sorted_idx[a]
        a += 1
        rise = tr_off[i, 0] * up[0] + tr_off[i, 1] * up[1] + tr_off[i, 2] * up[2]
        below = (rise / width + 0.5) * vol  # the cell's material under the tracer
        if g <= 0.0 or below >= g:
            entry = float(r)
            top = f
            for p in range(got):  # the piece whose span of the cell's volume holds the tracer (else the lowest)
                entry = piece_entry[p]
                v = 0.0
                for x in range(count):
                    v += piece_c[p, x]
                top -= v
                if below >= top:
                    break
            tr_entry[i] = entry
            for x in range(3):
                tr_place[i, x] = position[x, j] + tr_off[i, x]
            tr_next[i] = tr_head[r]
            tr_head[r] = i
            moved[i] = True


@numba.njit(cache=True)
def _unit_hash(u, k):
    """A number in [0, 1) from the draw ``u`` and a stream ``k`` (splitmix64 of their bits): independent-looking
    numbers for one tracer's several coordinates, reproducible, with no generator state."""
    z = np.uint64(int(u * 4503599627370496.0)) + np.uint64(k + 1) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * 1.1102230246251565e-16


@numba.njit(cache=True, inline="always")
def _place_in_band(tr_off, i, rise, half, up, u):
    """Put tracer ``i`` at a point of its cell drawn from ``u``: across the cell uniformly, at a height uniform
    within ``rise +- half`` (cells, along ``up``), each coordinate held within the cell.

    A tracer samples the material of the part it was laid down with, which fills a band of
    the cell; the band's centre would put every tracer of one part at one point, and once
    the container has turned they would share one height and leave the cell all together
    or not at all, where the material leaves from the top in proportion.
    """
    level = rise + half * (2.0 * _unit_hash(u, 3) - 1.0)
    h = 0.0
    for x in range(3):
        tr_off[i, x] = _unit_hash(u, x) - 0.5
        h += tr_off[i, x] * up[x]
    for x in range(3):
        tr_off[i, x] = min(max(tr_off[i, x] + (level - h) * up[x], -0.5), 0.5)


@numba.njit(cache=True)
def _lay_tracers(r, tr_head, tr_next, tr_entry, tr_u, tr_cell, tr_off, S_e, m, first_volume, ch_q, ch_kk, ch_take,
                 ch_rise, nchunk, cell, up, nout, dst, wt, route, width, vol):
    """The tracers in node ``r``'s layer: laid down with the part of their stratum they sit in, or passed on.

    A tracer laid down takes a place in the band its part fills (:func:`_place_in_band`;
    ``width``, ``vol``: each node cell's height interval and open volume, by its place in
    the node's cells, as ``ch_kk`` gives it).

    ``route``: pass those not laid down on to a branch drawn by the flows' shares
    (:func:`_route_by_flow`); otherwise they are returned as a list (its first tracer, -1
    for none, linked by ``tr_next``) for :func:`_route_across` once the node's strata are cut
    across the stream.
    """
    pending = -1
    i = tr_head[r]
    tr_head[r] = -1
    while i >= 0:
        after = tr_next[i]
        q = np.searchsorted(S_e[:m], tr_entry[i], side="right") - 1
        q = min(max(q, 0), m - 1) if m > 0 else -1
        placed = False
        if q >= 0:
            target = tr_u[i] * first_volume[q]
            tr_u[i] = _draw(tr_u[i])
            seen = 0.0
            for c in range(nchunk):
                if ch_q[c] != q:
                    continue
                seen += ch_take[c]
                if target < seen:
                    tr_cell[i] = cell[ch_kk[c]]
                    kk = ch_kk[c]
                    _place_in_band(tr_off, i, ch_rise[c], 0.5 * width[kk] * ch_take[c] / vol[kk], up, tr_u[i])
                    placed = True
                    break
        if not placed:
            if route:
                _route_by_flow(i, r, tr_u, nout, dst, wt, tr_next, tr_head)
            else:
                tr_next[i] = pending
                pending = i
        i = after
    return pending


@numba.njit(cache=True)
def _route_by_flow(i, r, tr_u, nout, dst, wt, tr_next, tr_head):
    """Pass tracer ``i`` on from node ``r`` into a branch drawn in proportion to the flows (none: round-off, it stays
    where it was)."""
    total = 0.0
    for e in range(nout[r], nout[r + 1]):
        total += wt[e]
    if total > 0.0:
        pick = tr_u[i] * total
        tr_u[i] = _draw(tr_u[i])
        seen = 0.0
        for e in range(nout[r], nout[r + 1]):
            seen += wt[e]
            if pick < seen or e == nout[r + 1] - 1:
                b = dst[e]
                tr_next[i] = tr_head[b]
                tr_head[b] = i
                break


@numba.njit(cache=True)
def _route_across(pending, r, t, tr_entry, tr_u, tr_place, S_e, m, S_u, cuts, by, nout, dst, wt, perp, centre,
                  tr_next, tr_head):
    """Pass node ``r``'s tracers not laid down (the list from ``pending``) on to the branch on their side of the stream.

    The material of a split goes branch by branch across the stream, each taking the part of
    every stratum within its cut (``cuts``, in the order ``by`` of :func:`_pass_lateral`); a
    tracer goes with the material at its own place across the stream, its ``tr_place``
    along ``perp[r]``, held within its stratum's interval ``S_u``, and keeps that place.
    Drawn in proportion instead, a tracer would cross the stream at every split: the
    crosswind mixing the strata's cuts avoid.  A tracer whose stratum was laid down here to
    the last (round-off) goes by the flows' shares.
    """
    nb = nout[r + 1] - nout[r]
    i = pending
    while i >= 0:
        after = tr_next[i]
        q = np.searchsorted(S_e[:m], tr_entry[i], side="right") - 1
        q = min(max(q, 0), m - 1)
        if q > t:
            _route_by_flow(i, r, tr_u, nout, dst, wt, tr_next, tr_head)
            i = after
            continue
        u = 0.0
        for x in range(3):
            u += (tr_place[i, x] - centre[r, x]) * perp[r, x]
        u = min(max(u, S_u[q, 0]), S_u[q, 1])
        pick = -1
        for k in range(nb):
            if cuts[k + 1] > cuts[k]:
                pick = k
                if u < cuts[k + 1]:
                    break
        if pick < 0:
            _route_by_flow(i, r, tr_u, nout, dst, wt, tr_next, tr_head)
        else:
            b = dst[nout[r] + by[pick]]
            for x in range(3):
                tr_place[i, x] = centre[r, x] + perp[r, x] * u
            tr_next[i] = tr_head[b]
            tr_head[b] = i
        i = after


class LayerWork:
    """Room the layer's kernel keeps from one step to the next: its pieces and compositions.

    Fresh memory costs a page fault for every page the kernel first writes, so a run hands
    the kernel the same room every step; it grows where a step needs more.
    """

    def __init__(self):
        self.arrays = (np.empty(0), np.empty(0, np.int64), np.empty(0), np.empty(0, np.int64), np.empty((0, 6)),
                       np.empty((0, 1)))

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays)


def stratified_carry(ptr, cell, width, vol, old, new, ea, eb, ef, order, label, npockets, slope, up,
                     parcel, offset, used, stratum, spread, volume, unreached, tr_cell, tr_off, tr_u, tr_moved,
                     position, lateral_on, work=None, kch=None):
    """Move the markers (and ``volume``, ``unreached`` of the changed cells) with one step; returns the pooled volume.

    The arguments are :func:`_stratified_carry`'s; ``work``: a :class:`LayerWork` whose room
    the kernel reuses (a new one without); ``kch``: the window cells whose fill changes,
    where the caller has them (found here without).
    """
    compile_ahead.wait("layer")  # a kernel compiled ahead by the command line's worker is loaded, not compiled again
    work = LayerWork() if work is None else work
    if kch is None:
        kch = np.flatnonzero(new[cell] != old)  # the window cells whose fill changes: the only ones the step moves
    cptr = np.searchsorted(kch, ptr)
    pooled, *arrays = _stratified_carry(ptr, cell, width, vol, old, new, ea, eb, ef, order, label, npockets, slope,
                                        up, parcel, offset, used, stratum, spread, volume, unreached, tr_cell, tr_off,
                                        tr_u, tr_moved, position, lateral_on, cptr, kch, *work.arrays)
    work.arrays = tuple(arrays)
    return pooled


@numba.njit(cache=True)
def _stratified_carry(ptr, cell, width, vol, old, new, ea, eb, ef, order, label, npockets, slope, up,
                      parcel, offset, used, stratum, spread, volume, unreached, tr_cell, tr_off, tr_u, tr_moved,
                      position, lateral_on, cptr, kch, P_h, P_g, P_f, P_next, P_u, C):
    """Move the markers (and ``volume``, ``unreached`` of the changed cells) with one step; returns the pooled volume.

    Tracers (``tr_cell``, ``tr_off``: each one's open cell and place in it, cells from the
    centre; may be empty) ride the layer with the material around them: one in the part of
    its cell that erodes enters the layer with the piece of its cell's material it sits in and is laid down with its
    stratum, at a place within the stratum's volume drawn from its ``tr_u`` (a number in
    [0, 1) each tracer carries, advanced at each draw, so a run is reproducible); where the
    flow splits it takes the branch on its side of the stream (:func:`_route_across`; drawn
    by the flows' shares where the strata split in proportion); ``tr_moved`` is set for the
    tracers the step carried.

    ``ptr``/``cell``: each node's cells (open-cell indices) in order of height; ``width``,
    ``vol``, ``old``: each node cell's height interval (cells), open volume and fill before
    the step; ``new``: every open cell's fill after it; ``ea, eb, ef``: the balanced flows
    between nodes; ``order``: the nodes swept (flows run down the order); ``label``: each
    node's pocket; ``slope``: the material's angle of repose as a slope (``gamma``), which
    sets a piece's place along the stream within a node (:func:`along_keys`; ``position``
    (3, n_open): the open cells' centres, cells).

    ``lateral_on``: the layer keeps its material's place across the stream
    (:func:`stream_geometry`, ``position`` (3, n_open): the open cells' centres, cells):
    where the flow splits, each branch takes the material on its side of the stream, cut
    at the share of its flow; otherwise every stratum splits in proportion to the flows.

    ``kch``: the window cells (indices into ``cell``) whose fill the step changes, in
    ascending order, and ``cptr`` (S + 1): where each node's cells start in it (node ``s``'s
    are ``kch[cptr[s]:cptr[s + 1]]``, in its order of height): the erosion, the lay-down and
    the pools visit only these, the cells a step moves.  ``P_h, P_g, P_f, P_next, P_u, C``: room
    for the pieces and compositions (used where large enough); returned with the pooled
    volume, grown where the step needed more.
    """
    count = parcel.shape[2] - 1
    cap_m = parcel.shape[1]
    S = label.shape[0]
    n = order.shape[0]
    pos = np.full(S, -1, np.int64)
    for r in range(n):
        pos[order[r]] = r
    # pieces of the layer: a linked list per sweep position; each piece a share of a row of the composition store
    cap = 64
    for r in range(n):
        cap += cap_m * (cptr[order[r] + 1] - cptr[order[r]])
    if P_h.shape[0] < cap:
        P_h = np.empty(cap)
        P_g = np.empty(cap, np.int64)
        P_f = np.empty(cap)
        P_next = np.empty(cap, np.int64)
        P_u = np.empty((cap, 6))
    head = np.full(n, -1, np.int64)
    npieces = 0
    if C.shape[0] < cap or C.shape[1] != count:  # compositions: the eroded pieces', each node's strata, trickles'
        C = np.empty((cap, count))
    nrows = 0
    heights = np.empty(cap_m)
    order_buf = np.empty(cap_m, np.int64)
    tmp_h = np.empty(cap_m)
    tmp_c = np.empty((cap_m, count))
    gone_buf = np.zeros(cap_m, np.bool_)
    erode = np.zeros(n)
    lay = np.zeros(n)
    NT = tr_cell.shape[0]
    tr_sorted = np.argsort(tr_cell)
    tr_keys = tr_cell[tr_sorted]
    tr_head = np.full(n, -1, np.int64)
    tr_next = np.full(NT, -1, np.int64)
    tr_entry = np.zeros(NT)
    tr_place = np.zeros((NT, 3))  # a tracer's place in the container while the layer carries it (cells)
    changed = np.empty(kch.shape[0], np.int64)  # the window cells whose fill changes, in sweep order
    nchanged = 0
    nout, dst, wt = out_lists(ea, eb, ef, pos, n)
    centre, perp, has_dir = stream_geometry(ptr, cell, order, position, up, nout, dst, wt)
    lateral = has_dir if lateral_on else np.zeros(n, np.bool_)
    key = along_keys(up, perp, has_dir, slope)
    # erosion: every cell whose fill drops gives its highest markers to its node's layer, each piece entering at its
    # place along the stream, the most upstream first
    for r in range(n):
        s = order[r]
        for c in range(cptr[s], cptr[s + 1]):
            k = kch[c]
            j = cell[k]
            f = old[k]
            g = new[j]
            changed[nchanged] = k
            nchanged += g != f
            if g < f:
                erode[r] += f - g
                base = place_along(position, j, centre[r], key[r])
                got = _erode_cell(parcel, offset, used, j, f - g, g <= 0.0, up, base, heights, order_buf,
                                  tmp_h, tmp_c, 0, gone_buf, key[r])
                for p in range(got):
                    tmp_h[p] = r - PLACE_IN_ENTRY * tmp_h[p]
                for p in range(got):  # room: at most cap_m pieces and rows a window cell, made above
                    P_h[npieces] = tmp_h[p]
                    P_u[npieces, 0] = 0.0
                    P_u[npieces, 1] = 1.0
                    for x in range(3):
                        P_u[npieces, 2 + x] = centre[r, x]
                    P_u[npieces, 5] = 0.5
                    for i in range(count):
                        C[nrows, i] = tmp_c[p, i]
                    P_g[npieces] = nrows
                    P_f[npieces] = 1.0
                    nrows += 1
                    P_next[npieces] = head[r]
                    head[r] = npieces
                    npieces += 1
                if NT:
                    _erode_tracers(tr_keys, tr_sorted, j, f, g, vol[k], width[k], up, r, tr_off, tr_entry, tr_head,
                                   tr_next, tr_moved, tmp_h, tmp_c, got, position, tr_place)
            elif g > f:
                lay[r] += g - f
    pool = np.zeros(npockets)
    pool_c = np.zeros((npockets, count))
    owed_from = np.full(n, -1, np.int64)  # sweep position -> place in its lay order of its first cell short of material
    most = 1
    for r in range(n):
        most = max(most, cptr[order[r] + 1] - cptr[order[r]])
    seq = np.empty(most, np.int64)
    seq_key = np.empty(most)
    laid_in = np.zeros(kch.shape[0])  # what each changing window cell has received
    idx = np.empty(16, np.int64)
    comp = np.empty(count)
    S_h = np.empty(64)
    S_v = np.empty(64)
    S_first = np.empty(64)
    S_u = np.empty((64, 2))
    max_out = 1
    for r in range(n):
        max_out = max(max_out, nout[r + 1] - nout[r])
    cuts = np.empty(max_out + 1)
    branch_share = np.empty(max_out)
    side_buf = np.empty(max_out)
    by_buf = np.empty(max_out, np.int64)
    pts_buf = np.empty(2 * 64 + 4)
    lo_buf = np.empty(64)
    hi_buf = np.empty(64)
    dens_buf = np.empty(64)
    sort_tmp = np.empty(128, np.int64)
    sort_key = np.empty(128)
    sort_runs = np.empty(65, np.int64)
    first_volume = np.empty(0)
    ch_q = np.empty(0, np.int64)
    ch_kk = np.empty(0, np.int64)
    ch_take = np.empty(0)
    ch_rise = np.empty(0)
    for r in range(n):
        s = order[r]
        if npieces > idx.shape[0]:  # room for every piece so far: a node's list is walked once
            idx = np.empty(max(2 * idx.shape[0], npieces), np.int64)
        m_in = 0
        k = head[r]
        while k >= 0:
            idx[m_in] = k
            m_in += 1
            k = P_next[k]
        if m_in == 0:  # nothing reached this node: it lays nothing down (a gain owed to the pools, every cell short)
            if lay[r] > 0.0:
                owed_from[r] = 0
            if NT and tr_head[r] >= 0:
                _lay_tracers(r, tr_head, tr_next, tr_entry, tr_u, tr_cell, tr_off, S_h, 0, first_volume, ch_q,
                             ch_kk, ch_take, ch_rise, 0, cell, up, nout, dst, wt, True, width, vol)
            continue
        if m_in > S_h.shape[0]:
            S_h = np.empty(2 * m_in)
            S_v = np.empty(2 * m_in)
            S_first = np.empty(2 * m_in)
            S_u = np.empty((2 * m_in, 2))
            pts_buf = np.empty(4 * m_in + 4)
            lo_buf = np.empty(2 * m_in)
            hi_buf = np.empty(2 * m_in)
            dens_buf = np.empty(2 * m_in)
            sort_tmp = np.empty(4 * m_in, np.int64)
            sort_key = np.empty(4 * m_in)
            sort_runs = np.empty(2 * m_in + 1, np.int64)
        if lateral_on:  # each piece's interval across this node's stream, from its place in the container
            for p in range(m_in):
                k = idx[p]
                x = 0.0
                for d in range(3):
                    x += (P_u[k, 2 + d] - centre[r, d]) * perp[r, d]
                P_u[k, 0] = x - P_u[k, 5]
                P_u[k, 1] = x + P_u[k, 5]
        nb = nout[r + 1] - nout[r]
        if nrows + m_in + nb > C.shape[0]:  # called only to grow: a call passes its arrays' references in and out
            C = _room(C, nrows, m_in + nb)
        if npieces + nb * m_in > P_h.shape[0]:
            P_h, P_g, P_f, P_next, P_u = _grow(P_h, P_g, P_f, P_next, P_u, npieces + nb * m_in)
        base = nrows  # this node's strata: rows base.. of the store
        S_c = C[base: base + m_in]
        m = _strata(idx, m_in, P_h, P_g, P_f, C, stratum, S_h, S_c, S_v, S_first, NT == 0, P_u, S_u, sort_tmp,
                    sort_key, sort_runs)
        nrows = base + m
        if spread > 0.0 and m > 1:
            _diffuse(m, S_c, S_v, spread)
        if NT:
            first_volume = S_v[:m].copy()
            ch_q = np.empty(m + ptr[s + 1] - ptr[s] + 1, np.int64)
            ch_kk = np.empty_like(ch_q)
            ch_take = np.empty(ch_q.shape[0])
            ch_rise = np.empty(ch_q.shape[0])
        # lay down: what entered last first, into the node's gaining cells, the most upstream first
        t, nchunk = m - 1, 0
        if lay[r] > 0.0:  # a node that gains nothing lays nothing down
            lay_order(kch[cptr[s]:], cptr[s + 1] - cptr[s], cell, position, centre[r], key[r], has_dir[r], seq,
                      seq_key)
            t, nchunk, short = _lay_down(s, m - 1, cptr, kch, cell, width, vol, old, new, S_c, S_v, parcel, offset,
                                         used, up, heights, comp, laid_in, ch_q, ch_kk, ch_take, ch_rise, seq,
                                         has_dir[r])
            if short >= 0:
                owed_from[r] = short
        total = 0.0
        for e in range(nout[r], nout[r + 1]):
            total += wt[e]
        split = total > 0.0 and lateral[r] and nout[r + 1] - nout[r] > 1  # each branch takes its side of the stream
        pending = -1
        if NT and tr_head[r] >= 0:
            pending = _lay_tracers(r, tr_head, tr_next, tr_entry, tr_u, tr_cell, tr_off, S_first, m, first_volume,
                                   ch_q, ch_kk, ch_take, ch_rise, nchunk, cell, up, nout, dst, wt, not split, width, vol)
        # what is left flows on: each branch its side of the stream, or every stratum in proportion to the flows
        rest = 0.0
        for q in range(t + 1):
            rest += S_v[q]
        if rest <= 0.0:
            while pending >= 0:  # (round-off) nothing left to cut: by the flows' shares
                after = tr_next[pending]
                _route_by_flow(pending, r, tr_u, nout, dst, wt, tr_next, tr_head)
                pending = after
            continue
        if split:
            npieces = _pass_lateral(r, t, S_h, S_v, S_u, base, nout, dst, wt, total,
                                                                perp, centre, cuts, branch_share, P_h, P_g, P_f,
                                                                P_next, P_u, head, npieces, side_buf, by_buf, pts_buf,
                                   lo_buf, hi_buf, dens_buf)
            if pending >= 0:
                _route_across(pending, r, t, tr_entry, tr_u, tr_place, S_first, m, S_u, cuts, by_buf, nout, dst, wt,
                              perp, centre, tr_next, tr_head)
        elif total > 0.0:
            for e in range(nout[r], nout[r + 1]):
                part = wt[e] / total
                b = dst[e]
                if part < THIN_BRANCH:  # a trickle: one piece of the layer's mixture, entering with its next stratum
                    P_h[npieces] = S_h[t]
                    P_u[npieces, 0] = 0.0
                    P_u[npieces, 1] = 1.0
                    for x in range(3):
                        P_u[npieces, 2 + x] = centre[r, x]
                    P_u[npieces, 5] = 0.5
                    for i in range(count):
                        C[nrows, i] = 0.0
                        for q in range(t + 1):
                            C[nrows, i] += S_c[q, i] * part
                    P_g[npieces] = nrows
                    P_f[npieces] = 1.0
                    nrows += 1
                    P_next[npieces] = head[b]
                    head[b] = npieces
                    npieces += 1
                    continue
                for q in range(t + 1):
                    if S_v[q] <= 0.0:
                        continue
                    P_h[npieces] = S_h[q]
                    P_u[npieces, 0] = S_u[q, 0]
                    P_u[npieces, 1] = S_u[q, 1]
                    mid = 0.5 * (S_u[q, 0] + S_u[q, 1])
                    for x in range(3):
                        P_u[npieces, 2 + x] = centre[r, x] + perp[r, x] * mid
                    P_u[npieces, 5] = 0.5 * (S_u[q, 1] - S_u[q, 0])
                    P_g[npieces] = base + q
                    P_f[npieces] = part
                    P_next[npieces] = head[b]
                    head[b] = npieces
                    npieces += 1
        else:
            p = label[s]
            for q in range(t + 1):
                pool[p] += S_v[q]
                for i in range(count):
                    pool_c[p, i] += S_c[q, i]
    pooled = 0.0
    for p in range(npockets):
        pooled += pool[p]
    # the pools: laid down where material was lacking, as one mixed marker a cell
    for r in range(n):
        if owed_from[r] < 0:
            continue
        s = order[r]
        p = label[s]
        lay_order(kch[cptr[s]:], cptr[s + 1] - cptr[s], cell, position, centre[r], key[r], has_dir[r], seq, seq_key)
        for qq in range(owed_from[r], cptr[s + 1] - cptr[s]):
            c = cptr[s] + seq[qq]
            kk = kch[c]
            j = cell[kk]
            short = new[j] - old[kk] - laid_in[c]
            if short <= 0.0 or pool[p] <= 0.0:
                continue
            for i in range(count):
                comp[i] = pool_c[p, i] * (short / pool[p])
            # the gap left under the parts laid down along the stream (from the band's top), else above them
            below = old[kk] if has_dir[r] else old[kk] + laid_in[c]
            rise = min(max(width[kk] * ((below + 0.5 * short) / vol[kk] - 0.5), -0.5), 0.5)
            add_marker(parcel, offset, used, j, comp, rise, up, heights)
    # the changed cells hold exactly their new fill; their species volumes are their markers' sums
    for q in range(nchanged):  # their open-cell indices
        changed[q] = cell[changed[q]]
    settle_cells(parcel, offset, used, changed[:nchanged], new, volume, unreached)
    return pooled, P_h, P_g, P_f, P_next, P_u, C


__all__ = ["STRATUM", "MAX_STRATA", "LayerWork", "stream_geometry", "stratified_carry"]
