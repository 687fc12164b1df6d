"""The step where nothing slides: heights that certify that the fill as it stands is the step's answer.

Zero flux is optimal for a step of the reduced form (``docs/physics.md``, "The reduced
form (solver newton)") exactly when there are heights ``h_s``, each one its segment's own
material reaches (``V_s(h_s) = m_s``; a full segment anywhere above its material, an empty
one anywhere below), with no quadrant of the slope bound steeper than ``gamma``.  The
solver accepts heights within ``tau`` cell volumes of that (``NewtonSolver._at_rest`` says
why ``tau > 0``); where they are found, the step is at rest: no flux, the fill kept, no
interior-point iteration.

``rest_ranges`` gives each segment its range of heights ``[hlo, hhi]`` (where its window
holds between ``m - tau`` and ``m + tau``) and the height its material reaches, and fits a
plane to those of the segments the surface crosses: before the first avalanche of a run
the surface is a plane, and the full and empty segments are started on it.
``rest_level`` clips the heights into their ranges and levels them by Gauss-Seidel sweeps
until no quadrant is steeper than ``gamma``, and measures the heights it ends with as the
solver's stopping test does (mass balance and slope excess; with zero flux the friction gap
is zero).  One pass over the windows' cells a segment, no bisection: ``V_s`` is piecewise
linear, and its inverse is read off its breakpoints.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: the surface is taken as a plane where the crossed segments' heights lie this close to their fitted plane (cells)
PLANE_FIT = 0.5


@numba.njit(cache=True)
def _inverse(ptr, lo, width, vol, s, targets, out, level, breaks, slopes):
    """Heights where segment ``s``'s window holds each of ``targets`` below it (ascending, each in (0, total)): the
    lowest such height of each; returns the highest of ``level`` too (``V_s`` is flat where the cells' intervals
    leave a gap: its material's level is an interval there).

    ``V_s(h) = sum_k vol_k clip((h - lo_k) / width_k, 0, 1)`` is piecewise linear with
    breakpoints at every interval's ends: they are sorted (with the change of slope each
    brings), ``V_s`` is accumulated from one to the next, and each target is found on its
    linear piece.  ``breaks`` and ``slopes`` are scratch of twice the window's length.
    """
    count = 0
    for k in range(ptr[s], ptr[s + 1]):
        rate = vol[k] / width[k]
        for end in range(2):
            b = lo[k] + (width[k] if end else 0.0)
            d = -rate if end else rate
            j = count
            while j > 0 and breaks[j - 1] > b:
                breaks[j] = breaks[j - 1]
                slopes[j] = slopes[j - 1]
                j -= 1
            breaks[j] = b
            slopes[j] = d
            count += 1
    v = 0.0
    rate = 0.0
    t = 0
    top = breaks[count - 1]
    above = True  # the highest height holding level is still to be found
    # V_s accumulated piece by piece is off by rounding: a flat stretch at a target's level (a gap above full cells)
    # must still be seen as at that level, so a target counts as reached within ``slack``
    slack = 1e-12 * (1.0 + abs(level))
    for j in range(count):
        if j > 0:
            span = breaks[j] - breaks[j - 1]
            step = rate * span
            while t < targets.shape[0] and v + step >= targets[t] - slack:
                out[t] = breaks[j - 1] + min(max((targets[t] - v) / rate, 0.0), span) if rate > 0.0 else breaks[j - 1]
                t += 1
            if above and v + step > level + slack:
                top = breaks[j - 1] + min(max((level - v) / rate, 0.0), span)
                above = False
            if not above and t == targets.shape[0]:
                break  # all found: the pieces above change nothing returned
            v += step
        rate += slopes[j]
    while t < targets.shape[0]:  # rounding left a target at the top: the top of the window
        out[t] = breaks[count - 1]
        t += 1
    return top


@numba.njit(cache=True)
def rest_ranges(ptr, lo, width, vol, fill, seg_col, side, tau, hlo, hhi, h, crossed, level_lo, level_hi, scratch):
    """Each segment's range of heights at rest (``hlo``, ``hhi``), and the plane through the crossed segments.

    ``crossed[s]``: the segment's window holds material and room (``0 < m < total``);
    its material reaches the heights ``[level_lo[s], level_hi[s]]`` (one height unless its
    cells' intervals leave a gap there), and a plane ``c0 + c1 a + c2 b`` at the columns
    ``(a, b)`` (lattice coordinates, ``seg_col = a side + b``) is fitted to the middles of
    these.  Returns whether the plane holds: three crossed segments or more, each within
    ``PLANE_FIT`` cells of it; then ``h`` is the plane's height at every segment, clipped to
    its level at the crossed ones, else the middle of the level at the crossed ones and
    left as it was at the others.
    """
    S = ptr.shape[0] - 1
    # scratch: 6 entries, then twice the longest window twice (``rest_scratch``)
    targets = scratch[0:3]
    found = scratch[3:6]
    half = (scratch.shape[0] - 6) // 2
    breaks = scratch[6:6 + half]
    slopes = scratch[6 + half:6 + 2 * half]
    # sums for the least-squares plane, about the first crossed segment's column (well conditioned)
    n = 0
    a0 = b0 = 0.0
    saa = sab = sbb = sa = sb = sy = say = sby = 0.0
    for s in range(S):
        m = 0.0
        total = 0.0
        for k in range(ptr[s], ptr[s + 1]):
            m += fill[k]
            total += vol[k]
        crossed[s] = 0.0 < m < total
        hlo[s] = -math.inf
        hhi[s] = math.inf
        # the heights wanted: where the window holds m - tau (unless that is empty to within tau), m (where the
        # surface crosses) and m + tau (unless full to within tau)
        t = 0
        low = m - tau > 0.0 and (crossed[s] or m >= total)
        high = m + tau < total and (crossed[s] or not m - tau > 0.0)
        if low:
            targets[t] = m - tau
            t += 1
        if crossed[s]:
            targets[t] = m
            t += 1
        if high:
            targets[t] = m + tau
            t += 1
        if t == 0:
            continue
        top = _inverse(ptr, lo, width, vol, s, targets[:t], found, m, breaks, slopes)
        if low:
            hlo[s] = found[0]
        if high:
            hhi[s] = found[t - 1]
        if not crossed[s]:
            continue
        bottom = found[1] if low else found[0]
        level_lo[s] = bottom
        level_hi[s] = top
        h[s] = 0.5 * (bottom + top)
        a = float(seg_col[s] // side)
        b = float(seg_col[s] % side)
        if n == 0:
            a0, b0 = a, b
        a -= a0
        b -= b0
        n += 1
        saa += a * a
        sab += a * b
        sbb += b * b
        sa += a
        sb += b
        sy += h[s]
        say += a * h[s]
        sby += b * h[s]
    if n < 3:
        return False
    # the normal equations of the fit h = c0 + c1 a + c2 b about the crossed columns' mean, by Cramer's rule; where the
    # crossed columns lie on one line of the lattice (or at one column), the plane is level across it
    ma, mb, my = sa / n, sb / n, sy / n
    vaa, vab, vbb = saa - sa * ma, sab - sa * mb, sbb - sb * mb
    vay, vby = say - sa * my, sby - sb * my
    c1 = c2 = 0.0
    det = vaa * vbb - vab * vab
    if det > 1e-9 * max(vaa * vbb, 1.0):
        c1 = (vay * vbb - vby * vab) / det
        c2 = (vby * vaa - vay * vab) / det
    elif vaa > 1e-9:
        c1 = vay / vaa
    elif vbb > 1e-9:
        c2 = vby / vbb
    a0 += ma
    b0 += mb
    c0 = my
    for s in range(S):
        if crossed[s]:
            p = c0 + c1 * (float(seg_col[s] // side) - a0) + c2 * (float(seg_col[s] % side) - b0)
            if p < level_lo[s] - PLANE_FIT or p > level_hi[s] + PLANE_FIT:
                return False
    for s in range(S):
        p = c0 + c1 * (float(seg_col[s] // side) - a0) + c2 * (float(seg_col[s] % side) - b0)
        h[s] = min(max(p, level_lo[s]), level_hi[s]) if crossed[s] else p
    return True


def rest_scratch(ptr: np.ndarray) -> np.ndarray:
    """The scratch ``rest_ranges`` needs for the windows ``ptr``."""
    longest = int(np.diff(ptr).max()) if ptr.shape[0] > 1 else 0
    return np.empty(6 + 2 * (2 * longest + 2))


@numba.njit(cache=True, inline="always")
def segment_balance(height, s, ptr, lo, width, vol, fill):
    """``V_s(height) - m_s``: the material segment ``s``'s cells hold below ``height`` less what they hold (cell volumes)."""
    v = 0.0
    for k in range(ptr[s], ptr[s + 1]):
        u = (height - lo[k]) / width[k]
        u = 0.0 if u <= 0.0 else (1.0 if u >= 1.0 else u)
        v += vol[k] * u - fill[k]
    return v


@numba.njit(cache=True)
def _steepest(h, nbr):
    """The largest length of the one-sided gradients ``(h_s - h_a, h_s - h_b)`` of the slope bound (0: none)."""
    top = 0.0
    for s in range(h.shape[0]):
        for q in range(4):
            a = nbr[s, 0] if q < 2 else nbr[s, 1]
            b = nbr[s, 2] if q % 2 == 0 else nbr[s, 3]
            ux = h[s] - h[a] if a >= 0 else 0.0
            uy = h[s] - h[b] if b >= 0 else 0.0
            top = max(top, ux * ux + uy * uy)
    return math.sqrt(top)


@numba.njit(cache=True)
def level_sweep(h, nbr, hlo, hhi, which):
    """A Gauss-Seidel sweep over the segments ``which``: each height to the mean, clipped to ``[hlo, hhi]``, of the
    midpoints of its neighbours along each lattice axis that has both (else of the neighbour there is)."""
    for s in range(h.shape[0]):
        if not which[s]:
            continue
        total = 0.0
        count = 0
        for axis in range(2):
            a = nbr[s, 2 * axis]
            b = nbr[s, 2 * axis + 1]
            if a >= 0 and b >= 0:
                total += 0.5 * (h[a] + h[b])
                count += 1
            elif a >= 0:
                total += h[a]
                count += 1
            elif b >= 0:
                total += h[b]
                count += 1
        if count > 0:
            h[s] = min(max(total / count, hlo[s]), hhi[s])


@numba.njit(cache=True)
def rest_level(ptr, lo, width, vol, fill, nbr, gamma, hlo, hhi, h, sweeps, out):
    """Clip ``h`` into ``[hlo, hhi]`` and level it until no quadrant is steeper than ``gamma`` (at most ``sweeps``
    Gauss-Seidel sweeps); returns the steepest quadrant left.

    A sweep sets each height to the mean, clipped to its range, of the midpoints of its
    neighbours along each lattice axis that has both (else of the neighbour there is),
    which a plane keeps.  ``out`` gets the measures of the heights left, as
    ``interior_point.measure`` takes them with zero flux: ``out[0]`` the largest
    ``|V_s(h_s) - m_s|`` (cell volumes), ``out[1]`` the slope excess ``max(steepest -
    gamma, 0)``, ``out[2]`` the sweeps made.
    """
    S = h.shape[0]
    for s in range(S):
        h[s] = min(max(h[s], hlo[s]), hhi[s])
    every = np.ones(S, np.bool_)
    done = 0
    while True:
        steep = _steepest(h, nbr)
        if steep <= gamma or done >= sweeps:
            break
        level_sweep(h, nbr, hlo, hhi, every)
        done += 1
    stat = 0.0
    for s in range(S):
        stat = max(stat, abs(segment_balance(h[s], s, ptr, lo, width, vol, fill)))
    for s in range(S):
        if not math.isfinite(h[s]):
            stat = math.inf
    out[0] = stat
    out[1] = max(steep - gamma, 0.0)
    out[2] = done
    return steep
