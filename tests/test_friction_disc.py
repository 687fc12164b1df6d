"""Projection onto the friction sets (flat disc K and half-cylinder K+) and their shadows.

The reference is the projection solved directly as a small second-order cone program
(cvxpy with Clarabel): the point x = up (1 + s) + w, w . up = 0, |w| <= gamma, s >= 0 (s = 0
for the disc), nearest to q on the open coordinates.  Clarabel, asked for 1e-10 gaps, places
the point to ~1e-5 (the distance is flat near its minimiser), so the tests ask that ours is
never farther from q than Clarabel's, within 1e-4 of it, and exactly optimal: q - x is a
normal of the set at x, which the support function checks to round-off.
"""

import numpy as np
import pytest

from granlab.solvers.alg2.friction_set import project_array

GAMMA = 0.7
MASKS = [(1, 1, 1), (1, 1, 0), (1, 0, 1), (0, 1, 1), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
UPS = [(0.3, -0.5, 0.81), (0.0, 0.0, 1.0), (-0.6, 0.0, 0.8), (0.05, 0.02, 1.0)]


def reference_projection(q, up, gamma, mask, half):
    """Nearest point of the shadow of K (or K+) on the open coordinates, by Clarabel."""
    import cvxpy as cp  # the test extra; imported here because it is slow to import
    w = cp.Variable(3)
    s = cp.Variable(nonneg=True)
    x = up * (1 + s) + w if half else up + w
    constraints = [up @ w == 0, cp.norm(w) <= gamma] + ([] if half else [s == 0])
    open_axes = np.flatnonzero(mask)
    problem = cp.Problem(cp.Minimize(cp.norm(x[open_axes] - q[open_axes])), constraints)
    problem.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    return np.asarray(x.value)[open_axes]


def support(d, up, gamma, half):
    """sup over the set of <d, x>: up.d + gamma |P_perp d|, and +inf for K+ where up.d > 0."""
    along = d @ up
    if half and along > 1e-12:
        return np.inf
    return along + gamma * np.linalg.norm(d - along * up)


@pytest.mark.parametrize("half", [True, False])
@pytest.mark.parametrize("mask", MASKS)
@pytest.mark.parametrize("up", UPS)
def test_projection_is_the_direct_projection(up, mask, half):
    up = np.array(up) / np.linalg.norm(up)
    m = np.array(mask, dtype=bool)
    rng = np.random.default_rng(1)
    q = up + rng.normal(scale=1.5, size=(12, 3))
    got = project_array(q, up, GAMMA, np.tile(m, (len(q), 1)), half)
    for qi, gi in zip(q, got):
        ref = reference_projection(qi, up, GAMMA, m, half)
        assert np.linalg.norm(gi[m] - qi[m]) <= np.linalg.norm(ref - qi[m]) + 1e-9  # never farther
        assert np.linalg.norm(gi[m] - ref) < 1e-4, (qi, gi, ref)
        # exact optimality: q - x is a normal of the set at x, i.e. support(q - x) = <q - x, x>
        d = np.where(m, qi - gi, 0.0)
        assert support(d, up, GAMMA, half) == pytest.approx(d @ np.where(m, gi, 0.0), abs=1e-10)
        assert np.allclose(gi[~m], qi[~m])  # closed coordinates are left alone


@pytest.mark.parametrize("half", [True, False])
def test_projection_is_idempotent_and_lands_in_the_set(half):
    up = np.array([0.2, 0.4, 0.9]) / np.linalg.norm([0.2, 0.4, 0.9])
    mask = np.ones((50, 3), dtype=bool)
    q = np.random.default_rng(2).normal(scale=2.0, size=(50, 3))
    once = project_array(q, up, GAMMA, mask, half)
    assert np.allclose(project_array(once, up, GAMMA, mask, half), once)
    along = once @ up
    across = np.linalg.norm(once - np.outer(along, up), axis=1)
    assert np.all(across <= GAMMA + 1e-12)
    if half:
        assert np.all(along >= 1.0 - 1e-12)
        assert np.any(along > 1.5)  # points above the disc keep their vertical excess
    else:
        assert np.allclose(along, 1.0)


def test_half_cylinder_keeps_only_a_non_negative_vertical_excess():
    """Above the disc a point keeps its height; below it, it is lifted to the disc (all faces open)."""
    up = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
    mask = np.ones((2, 3), dtype=bool)
    q = np.array([up * 3.0, up * -1.0])
    got = project_array(q, up, GAMMA, mask, True)
    assert np.allclose(got[0], up * 3.0)
    assert np.allclose(got[1], up)


def test_degenerate_shadow_is_a_segment_or_its_half_strip():
    """Drum spun about y: up has no y component, so an end-cap cell (no +y face) sees a segment (K) or a half-strip (K+)."""
    up = np.array([-0.6, 0.0, 0.8])
    q = np.array([[2.0, 0.0, 1.0], [-3.0, 0.0, -1.0]])
    mask = np.array([[1, 0, 1], [1, 0, 1]], dtype=bool)
    tangent = np.array([0.8, 0.0, 0.6])
    for g in project_array(q, up, GAMMA, mask):
        offset = g - up
        assert abs(offset @ up) < 1e-12  # on the disc's line through up ...
        assert np.linalg.norm(offset) <= GAMMA + 1e-12  # ... within gamma of its centre
        assert np.allclose(np.cross(offset, tangent), 0.0, atol=1e-12)
    for qi, g in zip(q, project_array(q, up, GAMMA, mask, True)):
        assert np.linalg.norm(g[mask[0]] - reference_projection(qi, up, GAMMA, mask[0], True)) < 1e-4
