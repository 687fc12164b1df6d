"""Projection onto the friction disc and its shadows, against brute force."""

import numpy as np
import pytest

from granlab.solvers.friction_disc import project_array

GAMMA = 0.7


def disc_points(up, gamma, count=400_000, seed=0):
    """Dense sample of the flat disc K = {up + w : w . up = 0, |w| <= gamma}."""
    rng = np.random.default_rng(seed)
    a = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    r = gamma * np.sqrt(rng.random(count))
    t = 2 * np.pi * rng.random(count)
    return up + np.outer(r * np.cos(t), a) + np.outer(r * np.sin(t), b)


@pytest.mark.parametrize("mask", [(1, 1, 1), (1, 1, 0), (1, 0, 1), (0, 1, 1), (1, 0, 0), (0, 0, 1)])
@pytest.mark.parametrize("up", [(0.3, -0.5, 0.81), (0.0, 0.0, 1.0), (-0.6, 0.0, 0.8)])
def test_projection_is_the_nearest_point_of_the_shadow(up, mask):
    up = np.array(up) / np.linalg.norm(up)
    m = np.array(mask, dtype=bool)
    shadow = disc_points(up, GAMMA)[:, m]
    rng = np.random.default_rng(1)
    q = up + rng.normal(scale=1.0, size=(20, 3))
    got = project_array(q, up, GAMMA, np.tile(m, (20, 1)))
    for qi, gi in zip(q, got):
        brute = shadow[np.argmin(((shadow - qi[m]) ** 2).sum(axis=1))]
        # brute force is a sample: the exact projection is never farther than it, and close to it
        assert np.linalg.norm(gi[m] - qi[m]) <= np.linalg.norm(brute - qi[m]) + 1e-9
        assert np.linalg.norm(gi[m] - brute) < 0.02
        assert np.allclose(gi[~m], qi[~m])  # closed coordinates are left alone


def test_projection_is_idempotent_and_fixes_points_of_the_disc():
    up = np.array([0.2, 0.4, 0.9]) / np.linalg.norm([0.2, 0.4, 0.9])
    pts = disc_points(up, GAMMA, count=50)
    mask = np.ones((50, 3), dtype=bool)
    assert np.allclose(project_array(pts, up, GAMMA, mask), pts)
    q = np.random.default_rng(2).normal(size=(50, 3))
    once = project_array(q, up, GAMMA, mask)
    assert np.allclose(project_array(once, up, GAMMA, mask), once)
    assert np.allclose(once @ up, 1.0)


def test_degenerate_shadow_is_a_segment():
    """Drum spun about y: up has no y component, so an end-cap cell (no +y face) sees a segment."""
    up = np.array([-0.6, 0.0, 0.8])
    q = np.array([[2.0, 0.0, 1.0], [-3.0, 0.0, -1.0]])
    got = project_array(q, up, GAMMA, np.array([[1, 0, 1], [1, 0, 1]], dtype=bool))
    tangent = np.array([0.8, 0.0, 0.6])
    for g in got:
        offset = g - up
        assert abs(offset @ up) < 1e-12  # on the disc's line through up ...
        assert np.linalg.norm(offset) <= GAMMA + 1e-12  # ... within gamma of its centre
        assert np.allclose(np.cross(offset, tangent), 0.0, atol=1e-12)
