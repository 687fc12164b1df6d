"""Projection onto the friction disc and its shadows (PHYSICS.md section 3).

The cell cost sigma(F) = up.F + gamma |P_perp F| is the support function of the flat disc
K = {up + w : w perpendicular to up, |w| <= gamma}.  At a cell with some faces closed the
flux has no component there, so the dual constraint is the *shadow* of K on the open
coordinates: the disc itself (3 open faces), an ellipse or a segment (2), an interval (1).

``project(q, up, gamma, mask)`` returns the nearest point of that shadow to ``q`` on the
open coordinates (closed coordinates are returned as they came, since no constraint acts
on them).  Everything is a small numba function so the ADMM kernels can inline it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: below this |up_c| the ellipse shadow is treated as the segment it degenerates to
DEGENERATE = 1e-9


@numba.njit(cache=True, inline="always")
def _project_disc(q0, q1, q2, k0, k1, k2, gamma):
    d0, d1, d2 = q0 - k0, q1 - k1, q2 - k2
    along = d0 * k0 + d1 * k1 + d2 * k2
    w0, w1, w2 = d0 - along * k0, d1 - along * k1, d2 - along * k2
    norm = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if norm > gamma:
        s = gamma / norm
        w0, w1, w2 = w0 * s, w1 * s, w2 * s
    return k0 + w0, k1 + w1, k2 + w2


@numba.njit(cache=True, inline="always")
def _project_ellipse(qa, qb, ka, kb, kc, gamma):
    """Shadow of the disc on the (a, b) plane: centre (ka, kb), semi-axes gamma|kc| along (ka, kb) and gamma across."""
    ra, rb = qa - ka, qb - kb
    norm_ab = math.sqrt(ka * ka + kb * kb)
    if norm_ab < 1e-14:  # up along the missing axis: the shadow is the disc itself
        r = math.sqrt(ra * ra + rb * rb)
        if r > gamma:
            ra, rb = ra * gamma / r, rb * gamma / r
        return ka + ra, kb + rb
    e1a, e1b = ka / norm_ab, kb / norm_ab
    q1 = ra * e1a + rb * e1b  # along the short axis
    q2 = -ra * e1b + rb * e1a  # along the long axis
    a1 = gamma * abs(kc)
    a2 = gamma
    if a1 < DEGENERATE * gamma:  # a segment across
        x1 = 0.0
        x2 = min(max(q2, -a2), a2)
    elif (q1 / a1) ** 2 + (q2 / a2) ** 2 <= 1.0:
        x1, x2 = q1, q2
    else:
        # nearest point: x_i = a_i^2 q_i / (a_i^2 + t), with t >= 0 the root of the convex,
        # decreasing g(t) = sum (a_i q_i / (a_i^2 + t))^2 - 1; Newton from t = 0 rises to it.
        t = 0.0
        for _ in range(100):
            s1 = a1 * q1 / (a1 * a1 + t)
            s2 = a2 * q2 / (a2 * a2 + t)
            g = s1 * s1 + s2 * s2 - 1.0
            dg = -2.0 * (s1 * s1 / (a1 * a1 + t) + s2 * s2 / (a2 * a2 + t))
            step = -g / dg
            t += step
            if abs(step) <= 1e-14 * (t + a1 * a1):
                break
        x1 = a1 * a1 * q1 / (a1 * a1 + t)
        x2 = a2 * a2 * q2 / (a2 * a2 + t)
    return ka + x1 * e1a - x2 * e1b, kb + x1 * e1b + x2 * e1a


@numba.njit(cache=True)
def project(q0, q1, q2, k0, k1, k2, gamma, m0, m1, m2):
    """Nearest point of the shadow of K on the open coordinates (``m*`` true where open)."""
    count = int(m0) + int(m1) + int(m2)
    if count == 3:
        return _project_disc(q0, q1, q2, k0, k1, k2, gamma)
    if count == 2:
        if not m0:
            a, b = _project_ellipse(q1, q2, k1, k2, k0, gamma)
            return q0, a, b
        if not m1:
            a, b = _project_ellipse(q0, q2, k0, k2, k1, gamma)
            return a, q1, b
        a, b = _project_ellipse(q0, q1, k0, k1, k2, gamma)
        return a, b, q2
    if count == 1:
        if m0:
            half = gamma * math.sqrt(max(0.0, 1.0 - k0 * k0))
            return min(max(q0, k0 - half), k0 + half), q1, q2
        if m1:
            half = gamma * math.sqrt(max(0.0, 1.0 - k1 * k1))
            return q0, min(max(q1, k1 - half), k1 + half), q2
        half = gamma * math.sqrt(max(0.0, 1.0 - k2 * k2))
        return q0, q1, min(max(q2, k2 - half), k2 + half)
    return q0, q1, q2


def project_array(q, up, gamma, mask):
    """Plain-numpy front end for tests: ``q`` and ``mask`` of shape (m, 3)."""
    out = np.empty_like(q, dtype=float)
    for i in range(len(q)):
        out[i] = project(*q[i], *up, gamma, *mask[i])
    return out
