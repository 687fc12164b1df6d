"""Projection onto the friction set of a cell and its shadows (docs/alg2.md).

Two friction sets are available.  The *flat disc* K = {up + w : w perpendicular to up,
|w| <= gamma} has the support function sigma(F) = up.F + gamma |P_perp F|: flux along
gravity, up or down, costs nothing.  The *half-cylinder* K+ = {up (1 + s) + w : s >= 0,
w perpendicular to up, |w| <= gamma} has the same support function where up.F <= 0 and
+infinity where up.F > 0: it forbids upward flux in every cell and grouping.  On a grid
oblique to gravity the disc leaves an energy-neutral sideways move (down in one grouping,
up in another); K+ removes it, and loses nothing in the continuum, where an optimal flux
never needs to rise (docs/alg2.md derives both statements).

At a cell with some faces closed the flux has no component there, so the dual constraint
is the *shadow* of the set on the open coordinates.  For the disc: the disc itself (3 open
faces), an ellipse or a segment (2), an interval (1).  For K+: the shadow of the disc
swept along the shadow of ``up`` (a half-cylinder, an ellipse swept along its short axis,
a half-line).

``project(q, up, gamma, mask, half)`` returns the nearest point of that shadow to ``q`` on
the open coordinates (closed coordinates are returned as they came, since no constraint
acts on them); ``half`` selects K+.  Everything is a small numba function so the ADMM
kernels can inline it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: below this |up_c| the ellipse shadow is treated as the segment it degenerates to
DEGENERATE = 1e-9
#: below this length the shadow of ``up`` on the open coordinates is taken as zero (no sweep)
NO_SWEEP = 1e-14


@numba.njit(cache=True, inline="always")
def _project_disc(q0, q1, q2, k0, k1, k2, gamma, half):
    d0, d1, d2 = q0 - k0, q1 - k1, q2 - k2
    along = d0 * k0 + d1 * k1 + d2 * k2
    w0, w1, w2 = d0 - along * k0, d1 - along * k1, d2 - along * k2
    norm = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if norm > gamma:
        s = gamma / norm
        w0, w1, w2 = w0 * s, w1 * s, w2 * s
    t = 1.0 + along if (half and along > 0.0) else 1.0
    return t * k0 + w0, t * k1 + w1, t * k2 + w2


@numba.njit(cache=True, inline="always")
def _nearest_on_ellipse(q1, q2, a1, a2):
    """Nearest point of the ellipse (x1/a1)^2 + (x2/a2)^2 <= 1 to (q1, q2)."""
    if (q1 / a1) ** 2 + (q2 / a2) ** 2 <= 1.0:
        return q1, q2
    # x_i = a_i^2 q_i / (a_i^2 + t), with t >= 0 the root of the convex, decreasing
    # g(t) = sum (a_i q_i / (a_i^2 + t))^2 - 1; Newton from below the root rises to it.
    # Each term alone reaches 1 at t = a_i |q_i| - a_i^2, so g >= 0 there: the larger of
    # those (and 0) is below the root, and starting there halves the Newton steps of
    # starting from 0 on points just outside the ellipse, the usual case in ADMM.
    t = max(0.0, a1 * abs(q1) - a1 * a1, a2 * abs(q2) - a2 * a2)
    for _ in range(100):
        s1 = a1 * q1 / (a1 * a1 + t)
        s2 = a2 * q2 / (a2 * a2 + t)
        g = s1 * s1 + s2 * s2 - 1.0
        dg = -2.0 * (s1 * s1 / (a1 * a1 + t) + s2 * s2 / (a2 * a2 + t))
        step = -g / dg
        t += step
        if abs(step) <= 1e-14 * (t + a1 * a1):
            break
    return a1 * a1 * q1 / (a1 * a1 + t), a2 * a2 * q2 / (a2 * a2 + t)


@numba.njit(cache=True, inline="always")
def _project_ellipse(qa, qb, ka, kb, kc, gamma, half):
    """Shadow on the (a, b) plane: centre (ka, kb), semi-axes gamma|kc| along (ka, kb) and gamma across.

    With ``half`` the ellipse is swept along +(ka, kb), its short axis: the set becomes the
    ellipse's lower half (towards -(ka, kb)) joined to the half-strip beyond its centre.
    """
    ra, rb = qa - ka, qb - kb
    norm_ab = math.sqrt(ka * ka + kb * kb)
    if norm_ab < NO_SWEEP:  # up along the missing axis: the shadow is the disc itself
        r = math.sqrt(ra * ra + rb * rb)
        if r > gamma:
            ra, rb = ra * gamma / r, rb * gamma / r
        return ka + ra, kb + rb
    e1a, e1b = ka / norm_ab, kb / norm_ab
    q1 = ra * e1a + rb * e1b  # along the short axis (the sweep's direction)
    q2 = -ra * e1b + rb * e1a  # along the long axis
    a1 = gamma * abs(kc)
    a2 = gamma
    if half and q1 >= 0.0:  # in the swept half-strip's reach: only the width binds
        x1 = q1
        x2 = min(max(q2, -a2), a2)
    elif a1 < DEGENERATE * gamma:  # a segment across (for K+: the edge of the half-strip)
        x1 = 0.0
        x2 = min(max(q2, -a2), a2)
    else:
        x1, x2 = _nearest_on_ellipse(q1, q2, a1, a2)
    return ka + x1 * e1a - x2 * e1b, kb + x1 * e1b + x2 * e1a


@numba.njit(cache=True, inline="always")
def _project_interval(q, k, gamma, half):
    """Shadow on one axis: [k - r, k + r] with r = gamma sqrt(1 - k^2), for K+ open towards sign(k)."""
    r = gamma * math.sqrt(max(0.0, 1.0 - k * k))
    low, high = k - r, k + r
    if half and k > NO_SWEEP:
        return max(q, low)
    if half and k < -NO_SWEEP:
        return min(q, high)
    return min(max(q, low), high)


@numba.njit(cache=True, inline="always")
def project_full(q0, q1, q2, k0, k1, k2, gamma, half):
    """Nearest point of K (``half`` false) or K+ (true) itself, for a cell and grouping with all three faces open."""
    return _project_disc(q0, q1, q2, k0, k1, k2, gamma, half)


@numba.njit(cache=True, inline="always")
def project(q0, q1, q2, k0, k1, k2, gamma, m0, m1, m2, half):
    """Nearest point of the shadow of K (``half`` false) or K+ (true) on the open coordinates (``m*`` true where open)."""
    count = int(m0) + int(m1) + int(m2)
    if count == 3:
        return _project_disc(q0, q1, q2, k0, k1, k2, gamma, half)
    if count == 2:
        if not m0:
            a, b = _project_ellipse(q1, q2, k1, k2, k0, gamma, half)
            return q0, a, b
        if not m1:
            a, b = _project_ellipse(q0, q2, k0, k2, k1, gamma, half)
            return a, q1, b
        a, b = _project_ellipse(q0, q1, k0, k1, k2, gamma, half)
        return a, b, q2
    if count == 1:
        if m0:
            return _project_interval(q0, k0, gamma, half), q1, q2
        if m1:
            return q0, _project_interval(q1, k1, gamma, half), q2
        return q0, q1, _project_interval(q2, k2, gamma, half)
    return q0, q1, q2


def project_array(q, up, gamma, mask, half=False):
    """Plain-numpy front end for tests: ``q`` and ``mask`` of shape (m, 3)."""
    out = np.empty_like(q, dtype=float)
    for i in range(len(q)):
        out[i] = project(*q[i], *up, gamma, *mask[i], half)
    return out
