"""The stratified layer's kernel as it was before its sweep was made faster: the reference its tests compare with.

``granlab.mixing.layer`` must give the same markers, species volumes and tracers bit for
bit (``tests/test_stratified_layer.py``, random flows): the faster sweep keeps the plan
(which material is laid down where) and the order of every floating-point operation.
The physics is documented there and in ``docs/mixing.md``; this copy is not used by runs.
Only what the faster sweep rewrote is copied here (pieces carrying their compositions, the
strata's sums, the lateral cuts, the pass-on, the kernel's sweep and the lay-down over
every window cell of a node); what it kept unchanged is imported from it: the erosion, the
merges of the strata (by composition, ``_merge_same``, and beyond ``MAX_STRATA``,
``_coarsen``), the tracers and the stream's geometry.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from granlab.mixing.markers import add_marker, settle_cells
from granlab.mixing.layer import (  # the helpers the faster sweep kept as they were
    _coarsen, _diffuse, _erode_cell, _erode_tracers, _lay_tracers, _merge_same, _route_across, _route_by_flow,
    _sort_by, _sort_values,
    along_keys, out_lists, place_along, stream_geometry,
)

#: pieces of one node within this many cells of height of each other are one stratum
STRATUM = 0.05
#: the most strata a node's layer keeps (neighbours in entry order merge beyond it)
MAX_STRATA = 4096
#: a branch taking less than this share of a node's outflow gets one piece of the layer's mixture, not its strata
THIN_BRANCH = 0.02
#: a piece's entry is its node's sweep position minus this times its place along the stream: the most upstream first
PLACE_IN_ENTRY = 1e-4


@numba.njit(cache=True)
def _lay_order(s, ptr, cell, position, centre, key, along):
    """Node ``s``'s window cells in the order it lays down into them: along the stream the most upstream first (a
    stable sort by the centres' places along ``key``, descending), else by height."""
    m = ptr[s + 1] - ptr[s]
    seq = np.arange(ptr[s], ptr[s + 1])
    if along:
        place = np.empty(m)
        for q in range(m):
            place[q] = place_along(position, cell[ptr[s] + q], centre, key)
        seq = seq[np.argsort(-place, kind="mergesort")]
    return seq


@numba.njit(cache=True)
def _lay_down(s, t, ptr, cell, width, vol, old, new, S_c, S_v, parcel, offset, used, up, heights, comp, laid_in,
              ch_q, ch_kk, ch_take, ch_rise, seq, along):
    """Node ``s`` lays down its strata ``0..t``, what entered last first, into its gaining cells in the order
    ``seq`` (along the stream each band from its top down, else from the lowest up).

    Each part laid down is a new marker at the height of the band it fills (``width``,
    ``vol``: each node cell's height interval and open volume; ``old``/``new``: fills
    before and after the step); the strata keep what is left (``S_c``, ``S_v``) and
    ``laid_in`` what each window cell received.  The parts are recorded in the chunk
    arrays ``ch_q, ch_kk, ch_take, ch_rise`` (stratum, window cell, volume, rise) as far as
    they have room (none: no tracers to place).  ``heights``, ``comp``: room for a cell's
    markers' heights and a composition.  Returns the stratum left being laid down (-1:
    none), the parts recorded and the place in ``seq`` of the first window cell short of
    material (-1: none).
    """
    count = S_c.shape[1]
    nchunk = 0
    short = -1
    for qq in range(seq.shape[0]):
        kk = seq[qq]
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
            level = (g - (below - f) - 0.5 * take) if along else (below + 0.5 * take)
            rise = min(max(width[kk] * (level / vol[kk] - 0.5), -0.5), 0.5)
            add_marker(parcel, offset, used, j, comp, rise, up, heights)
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
            laid_in[kk] += take
        if need > 0.0 and short < 0:
            short = qq
    return t, nchunk, short


@numba.njit(cache=True)
def _grow(h, c, nxt, u):
    cap = 2 * h.shape[0]
    h2 = np.empty(cap)
    c2 = np.empty((cap, c.shape[1]))
    n2 = np.empty(cap, np.int64)
    u2 = np.empty((cap, u.shape[1]))
    h2[: h.shape[0]] = h
    c2[: h.shape[0]] = c
    n2[: h.shape[0]] = nxt
    u2[: h.shape[0]] = u
    return h2, c2, n2, u2


#: lateral intervals whose ends differ by less than this (a share of the stream's width) are one
LATERAL_SAME = 0.02
#: a node's stream has a lateral direction where its flow's horizontal part is at least this share of it
LATERAL_MIN = 0.3


@numba.njit(cache=True)
def _mass_below(S_u, S_v, t, x):
    """The strata ``0..t``'s material below ``x`` across the stream, each spread evenly over its interval.

    Summed as the kernel sums it: the strata with material in order, the ``k``-th into sum
    ``k % 4`` (those after the last whole four into the first), the sums added in pairs.
    """
    n = 0
    for q in range(t + 1):
        n += S_v[q] > 0.0
    whole = 4 * (n // 4)
    sums = np.zeros(4)
    k = 0
    for q in range(t + 1):
        if S_v[q] > 0.0:
            lo, hi = S_u[q, 0], S_u[q, 1]
            term = S_v[q] / (hi - lo) * (min(max(x, lo), hi) - lo)
            sums[k % 4 if k < whole else 0] += term
            k += 1
    return (sums[0] + sums[1]) + (sums[2] + sums[3])


@numba.njit(cache=True)
def _lateral_cuts(S_u, S_v, t, share, cuts, pts):
    """Where across the stream the strata ``0..t``'s material reaches each cumulative ``share``.

    The cut for ``share[e]`` is the leftmost place where the material below reaches that
    share: on the stretch from the last of the sorted ends with less below it to the next
    end, the material below rising linearly there.  ``cuts``: one more than the branches,
    the strata's lowest end first, their highest last; ``pts``: room for the intervals'
    ends (at least ``2 t + 2``).
    """
    nb = share.shape[0]
    npts = 0
    total = 0.0
    lo_all = np.inf
    hi_all = -np.inf
    for q in range(t + 1):
        if S_v[q] > 0.0:
            pts[npts] = S_u[q, 0]
            pts[npts + 1] = S_u[q, 1]
            npts += 2
            total += S_v[q]
            lo_all = min(lo_all, S_u[q, 0])
            hi_all = max(hi_all, S_u[q, 1])
    _sort_values(pts, npts)
    cuts[0] = lo_all
    for e in range(1, nb):
        target = share[e - 1] * total
        a, b, mass_a, mass_b = -np.inf, np.inf, 0.0, 0.0
        for p in range(npts):
            below = _mass_below(S_u, S_v, t, pts[p])
            if below < target:
                a, mass_a = pts[p], below
            else:
                b, mass_b = pts[p], below
                break
        if a == -np.inf:
            cuts[e] = lo_all
        elif b == np.inf:
            cuts[e] = hi_all
        else:
            cuts[e] = min(a + (target - mass_a) / (mass_b - mass_a) * (b - a), b)
    for e in range(1, nb + 1):
        cuts[e] = max(cuts[e], cuts[e - 1])
    cuts[nb] = hi_all


@numba.njit(cache=True)
def _pass_lateral(r, t, S_h, S_c, S_v, S_u, nout, dst, wt, total, perp, centre, cuts, share, P_h, P_c, P_next,
                  P_u, head, npieces, side, by, pts):
    """Node ``r`` passes its strata ``0..t`` on, each branch taking the material on its side of the stream.

    The branches are ordered across the stream (by the side of ``r``'s lateral direction
    ``perp[r]`` their node lies on) and cut the strata's lateral spread at the quantiles of
    their shares of the flow (:func:`_lateral_cuts`): each gets exactly its share of the
    material, the part of every stratum that lies within its cut, and that part keeps its
    place in the container (its middle along ``perp[r]``, its half-width).  Returns the pieces' new
    count and arrays (grown where needed).  ``side``, ``by``: room for the branches; ``pts``:
    for :func:`_lateral_cuts`.
    """
    count = S_c.shape[1]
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
    _lateral_cuts(S_u, S_v, t, share[:nb], cuts[: nb + 1], pts)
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
            if npieces == P_h.shape[0]:
                P_h, P_c, P_next, P_u = _grow(P_h, P_c, P_next, P_u)
            P_h[npieces] = S_h[q]
            mid = 0.5 * (a0 + a1)
            for x in range(3):
                P_u[npieces, 2 + x] = centre[r, x] + perp[r, x] * mid
            P_u[npieces, 5] = 0.5 * (a1 - a0)
            for i in range(count):
                P_c[npieces, i] = S_c[q, i] * frac
            P_next[npieces] = head[b]
            head[b] = npieces
            npieces += 1
    return npieces, P_h, P_c, P_next, P_u


#: lists up to this long are sorted by insertion (no allocation), longer ones by numpy
SHORT_SORT = 32


@numba.njit(cache=True)
def _strata(idx, n, P_e, P_c, stratum, S_e, S_c, S_v, S_first, merge_same, P_u, S_u):
    """Merge the pieces ``idx[:n]`` into strata sorted by entry (first in first); returns the number of strata.

    ``S_e`` is a stratum's entry as it passes on (its latest piece's), ``S_first`` its
    earliest piece's (where a tracer's entry finds its stratum).  ``merge_same``: merge
    neighbours of one composition (not where tracers ride the layer: they need the order
    whatever the species).  ``P_u``/``S_u`` (., 2): the lateral interval across the stream a
    piece / stratum spans (:func:`_pass_lateral`); merged strata span the union.
    """
    count = P_c.shape[1]
    _sort_by(idx, n, P_e)
    m = -1
    first = -np.inf
    for p in range(n):
        k = idx[p]
        v = 0.0
        for i in range(count):
            v += P_c[k, i]
        if m < 0 or P_e[k] - first > stratum * PLACE_IN_ENTRY:
            m += 1
            first = P_e[k]
            S_e[m] = P_e[k]
            S_first[m] = P_e[k]
            S_v[m] = 0.0
            S_u[m, 0] = P_u[k, 0]
            S_u[m, 1] = P_u[k, 1]
            for i in range(count):
                S_c[m, i] = 0.0
        S_u[m, 0] = min(S_u[m, 0], P_u[k, 0])
        S_u[m, 1] = max(S_u[m, 1], P_u[k, 1])
        S_v[m] += v
        for i in range(count):
            S_c[m, i] += P_c[k, i]
    m += 1
    if merge_same:  # neighbours in entry order of one composition are one stratum
        m = _merge_same(m, S_e, S_c, S_v, S_first, S_u)
    return _coarsen(m, S_e, S_c, S_v, S_first, S_u)


@numba.njit(cache=True)
def stratified_carry(ptr, cell, width, vol, old, new, ea, eb, ef, order, label, npockets, slope, up,
                     parcel, offset, used, stratum, spread, volume, unreached, tr_cell, tr_off, tr_u, tr_moved,
                     position, lateral_on):
    """Move the markers (and ``volume``, ``unreached`` of the changed cells) with one step; returns the pooled volume.

    Tracers (``tr_cell``, ``tr_off``: each one's open cell and place in it, cells from the
    centre; may be empty) ride the layer with the material around them: one in the part of
    its cell that erodes enters the layer at its own place along the stream and is laid down with its
    stratum, at a place within the stratum's volume, or the branch of a split, drawn from
    its ``tr_u`` (a number in [0, 1) each tracer carries, advanced at each draw, so a run is
    reproducible); ``tr_moved`` is set for the tracers the step carried.

    ``ptr``/``cell``: each node's cells (open-cell indices) in order of height; ``width``,
    ``vol``, ``old``: each node cell's height interval (cells), open volume and fill before
    the step; ``new``: every open cell's fill after it; ``ea, eb, ef``: the balanced flows
    between nodes; ``order``: the nodes swept (flows run down the order); ``label``: each
    node's pocket; ``slope``: the angle of repose's tangent (a piece's place along the stream).

    ``lateral_on``: the layer keeps its material's place across the stream
    (:func:`stream_geometry`, ``position`` (3, n_open): the open cells' centres, cells):
    where the flow splits, each branch takes the material on its side of the stream, cut
    at the share of its flow; otherwise every stratum splits in proportion to the flows.
    """
    count = parcel.shape[2] - 1
    cap_m = parcel.shape[1]
    S = label.shape[0]
    n = order.shape[0]
    pos = np.full(S, -1, np.int64)
    for r in range(n):
        pos[order[r]] = r
    # pieces of the layer: a linked list per sweep position
    cap = 64
    for r in range(n):
        cap += cap_m * (ptr[order[r] + 1] - ptr[order[r]])
    P_h = np.empty(cap)
    P_c = np.empty((cap, count))
    P_next = np.empty(cap, np.int64)
    P_u = np.empty((cap, 6))
    head = np.full(n, -1, np.int64)
    npieces = 0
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
    tr_place = np.zeros((NT, 3))
    nout, dst, wt = out_lists(ea, eb, ef, pos, n)
    centre, perp, has_dir = stream_geometry(ptr, cell, order, position, up, nout, dst, wt)
    lateral = has_dir if lateral_on else np.zeros(n, np.bool_)
    key = along_keys(up, perp, has_dir, slope)
    # erosion: every cell whose fill drops gives its highest markers to its node's layer
    for r in range(n):
        s = order[r]
        for k in range(ptr[s], ptr[s + 1]):
            j = cell[k]
            f = old[k]
            g = new[j]
            if g < f:
                erode[r] += f - g
                base = place_along(position, j, centre[r], key[r])
                got = _erode_cell(parcel, offset, used, j, f - g, g <= 0.0, up, base, heights, order_buf,
                                  tmp_h, tmp_c, 0, gone_buf, key[r])
                for p in range(got):
                    tmp_h[p] = r - PLACE_IN_ENTRY * tmp_h[p]
                for p in range(got):
                    if npieces == P_h.shape[0]:
                        P_h, P_c, P_next, P_u = _grow(P_h, P_c, P_next, P_u)
                    P_h[npieces] = tmp_h[p]
                    P_u[npieces, 0] = 0.0
                    P_u[npieces, 1] = 1.0
                    for x in range(3):
                        P_u[npieces, 2 + x] = centre[r, x]
                    P_u[npieces, 5] = 0.5
                    for i in range(count):
                        P_c[npieces, i] = tmp_c[p, i]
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
    laid_in = np.zeros(ptr[S] if S > 0 else 0)  # what each window cell has received
    idx = np.empty(16, np.int64)
    comp = np.empty(count)
    S_h = np.empty(64)
    S_c = np.empty((64, count))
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
    first_volume = np.empty(0)
    ch_q = np.empty(0, np.int64)
    ch_kk = np.empty(0, np.int64)
    ch_take = np.empty(0)
    ch_rise = np.empty(0)
    for r in range(n):
        s = order[r]
        m_in = 0
        k = head[r]
        while k >= 0:
            if m_in == idx.shape[0]:
                idx2 = np.empty(2 * idx.shape[0], np.int64)
                idx2[:m_in] = idx[:m_in]
                idx = idx2
            idx[m_in] = k
            m_in += 1
            k = P_next[k]
        if m_in == 0:  # nothing reached this node: it lays nothing down (a gain owed to the pools)
            if lay[r] > 0.0:
                owed_from[r] = 0
            if NT and tr_head[r] >= 0:
                _lay_tracers(r, tr_head, tr_next, tr_entry, tr_u, tr_cell, tr_off, S_h, 0, first_volume, ch_q,
                             ch_kk, ch_take, ch_rise, 0, cell, up, nout, dst, wt, True, width, vol)
            continue
        if m_in > S_h.shape[0]:
            S_h = np.empty(2 * m_in)
            S_c = np.empty((2 * m_in, count))
            S_v = np.empty(2 * m_in)
            S_first = np.empty(2 * m_in)
            S_u = np.empty((2 * m_in, 2))
            pts_buf = np.empty(4 * m_in + 4)
        if lateral_on:  # each piece's interval across this node's stream, from its place in the container
            for p in range(m_in):
                k = idx[p]
                x = 0.0
                for d in range(3):
                    x += (P_u[k, 2 + d] - centre[r, d]) * perp[r, d]
                P_u[k, 0] = x - P_u[k, 5]
                P_u[k, 1] = x + P_u[k, 5]
        m = _strata(idx, m_in, P_h, P_c, stratum, S_h, S_c, S_v, S_first, NT == 0, P_u, S_u)
        if spread > 0.0 and m > 1:
            _diffuse(m, S_c, S_v, spread)
        if NT:
            first_volume = S_v[:m].copy()
            ch_q = np.empty(m + ptr[s + 1] - ptr[s] + 1, np.int64)
            ch_kk = np.empty_like(ch_q)
            ch_take = np.empty(ch_q.shape[0])
            ch_rise = np.empty(ch_q.shape[0])
        # lay down: what entered last first, into the node's gaining cells, the most upstream first
        seq = _lay_order(s, ptr, cell, position, centre[r], key[r], has_dir[r])
        t, nchunk, short = _lay_down(s, m - 1, ptr, cell, width, vol, old, new, S_c, S_v, parcel, offset, used, up,
                                     heights, comp, laid_in, ch_q, ch_kk, ch_take, ch_rise, seq, has_dir[r])
        if short >= 0:
            owed_from[r] = short
        total = 0.0
        for e in range(nout[r], nout[r + 1]):
            total += wt[e]
        split = total > 0.0 and lateral[r] and nout[r + 1] - nout[r] > 1
        pending = -1
        if NT and tr_head[r] >= 0:
            pending = _lay_tracers(r, tr_head, tr_next, tr_entry, tr_u, tr_cell, tr_off, S_first, m, first_volume,
                                   ch_q, ch_kk, ch_take, ch_rise, nchunk, cell, up, nout, dst, wt, not split, width, vol)
        # what is left flows on: each branch its side of the stream, or every stratum in proportion to the flows
        rest = 0.0
        for q in range(t + 1):
            rest += S_v[q]
        if rest <= 0.0:
            while pending >= 0:
                after = tr_next[pending]
                _route_by_flow(pending, r, tr_u, nout, dst, wt, tr_next, tr_head)
                pending = after
            continue
        if split:
            npieces, P_h, P_c, P_next, P_u = _pass_lateral(r, t, S_h, S_c, S_v, S_u, nout, dst, wt, total, perp,
                                                           centre,
                                                           cuts, branch_share, P_h, P_c, P_next, P_u, head, npieces,
                                                           side_buf, by_buf, pts_buf)
            if pending >= 0:
                _route_across(pending, r, t, tr_entry, tr_u, tr_place, S_first, m, S_u, cuts, by_buf, nout, dst, wt,
                              perp, centre, tr_next, tr_head)
        elif total > 0.0:
            for e in range(nout[r], nout[r + 1]):
                part = wt[e] / total
                b = dst[e]
                if part < THIN_BRANCH:  # a trickle: one piece of the layer's mixture, entering with its next stratum
                    if npieces == P_h.shape[0]:
                        P_h, P_c, P_next, P_u = _grow(P_h, P_c, P_next, P_u)
                    P_h[npieces] = S_h[t]
                    P_u[npieces, 0] = 0.0
                    P_u[npieces, 1] = 1.0
                    for x in range(3):
                        P_u[npieces, 2 + x] = centre[r, x]
                    P_u[npieces, 5] = 0.5
                    for i in range(count):
                        P_c[npieces, i] = 0.0
                        for q in range(t + 1):
                            P_c[npieces, i] += S_c[q, i] * part
                    P_next[npieces] = head[b]
                    head[b] = npieces
                    npieces += 1
                    continue
                for q in range(t + 1):
                    if S_v[q] <= 0.0:
                        continue
                    if npieces == P_h.shape[0]:
                        P_h, P_c, P_next, P_u = _grow(P_h, P_c, P_next, P_u)
                    P_h[npieces] = S_h[q]
                    P_u[npieces, 0] = S_u[q, 0]
                    P_u[npieces, 1] = S_u[q, 1]
                    mid = 0.5 * (S_u[q, 0] + S_u[q, 1])
                    for x in range(3):
                        P_u[npieces, 2 + x] = centre[r, x] + perp[r, x] * mid
                    P_u[npieces, 5] = 0.5 * (S_u[q, 1] - S_u[q, 0])
                    for i in range(count):
                        P_c[npieces, i] = S_c[q, i] * part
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
        seq = _lay_order(s, ptr, cell, position, centre[r], key[r], has_dir[r])
        for qq in range(owed_from[r], seq.shape[0]):
            kk = seq[qq]
            j = cell[kk]
            short = new[j] - old[kk] - laid_in[kk]
            if short <= 0.0 or pool[p] <= 0.0:
                continue
            for i in range(count):
                comp[i] = pool_c[p, i] * (short / pool[p])
            below = old[kk] if has_dir[r] else old[kk] + laid_in[kk]
            rise = min(max(width[kk] * ((below + 0.5 * short) / vol[kk] - 0.5), -0.5), 0.5)
            add_marker(parcel, offset, used, j, comp, rise, up, heights)
    # the changed cells hold exactly their new fill; their species volumes are their markers' sums
    for r in range(n):
        s = order[r]
        for kk in range(ptr[s], ptr[s + 1]):
            j = cell[kk]
            g = new[j]
            if g == old[kk]:
                continue
            settle_cells(parcel, offset, used, np.array([j]), new, volume, unreached)
            for i in range(count):
                volume[i, j] = 0.0
            unreached[j] = 0.0
            for mm in range(used[j]):
                for i in range(count):
                    volume[i, j] += parcel[j, mm, i]
                unreached[j] += parcel[j, mm, count]
    return pooled


__all__ = ["STRATUM", "MAX_STRATA", "stream_geometry", "stratified_carry"]
