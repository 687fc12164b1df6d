"""Containers, grids, open fractions and the settled initial state."""

import math

import numpy as np
import pytest

from granlab.containers import BUILTIN_CONTAINERS, Box, Cone, ContainerError, Cylinder, Ellipsoid, Pyramid, Sphere
from granlab.geometry import Grid, open_fraction, settled_fill

SHAPES = [Box(1.0, 0.6, 0.4), Cylinder(1.0, 1.0), Sphere(1.0), Ellipsoid(1.0, 0.5, 0.7), Cone(0.5, 1.0),
          Pyramid(1.0, 1.0)]


@pytest.mark.parametrize("container", SHAPES, ids=lambda c: c.kind)
def test_open_volume_within_half_a_percent_at_n60(container):
    grid = Grid.around(container, 60)
    v = open_fraction(container, grid)
    assert abs(v.sum() * grid.cell_volume / container.volume - 1) < 0.005


@pytest.mark.parametrize("container", SHAPES, ids=lambda c: c.kind)
def test_grid_covers_bounds_with_n_cells_on_longest_side(container):
    grid = Grid.around(container, 20)
    lo, hi = container.bounds
    assert max(grid.shape) == 20
    assert grid.axis("x")[0] - grid.h / 2 <= lo[0] + 1e-12 and grid.axis("z")[-1] + grid.h / 2 >= hi[2] - 1e-12


def test_inside_tests_are_exact_on_known_points():
    assert Pyramid(1.0, 1.0).inside(np.array([0.249]), np.array([0.0]), np.array([0.5]))[0]
    assert not Pyramid(1.0, 1.0).inside(np.array([0.251]), np.array([0.0]), np.array([0.5]))[0]
    assert Cone(1.0, 2.0).inside(np.array([0.0]), np.array([0.49]), np.array([1.0]))[0]
    assert not Cone(1.0, 2.0).inside(np.array([0.0]), np.array([0.51]), np.array([1.0]))[0]
    assert Cylinder(1.0, 1.0).inside(np.array([0.7]), np.array([0.49]), np.array([0.7]))[0]
    assert not Cylinder(1.0, 1.0).inside(np.array([0.7]), np.array([0.51]), np.array([0.7]))[0]
    assert not Ellipsoid(1.0, 0.5, 0.7).inside(np.array([0.0]), np.array([0.51]), np.array([0.0]))[0]


def test_exact_volumes():
    assert Cone(1.0, 3.0).volume == pytest.approx(math.pi)
    assert Pyramid(2.0, 3.0).volume == pytest.approx(4.0)
    assert Sphere(2.0).volume == pytest.approx(32 * math.pi / 3)


@pytest.mark.parametrize("kind", sorted(BUILTIN_CONTAINERS))
def test_bad_parameters_are_refused(kind):
    cls = BUILTIN_CONTAINERS[kind]
    first = next(iter(cls().params()))
    with pytest.raises(ContainerError, match=first):
        cls(**{first: -1.0})


def test_open_fraction_is_cached_and_read_only():
    grid = Grid.around(Sphere(1.0), 12)
    a = open_fraction(Sphere(1.0), grid)
    assert open_fraction(Sphere(1.0), grid) is a
    with pytest.raises(ValueError):
        a[0, 0, 0] = 1.0


@pytest.mark.parametrize("fraction", [0.02, 0.3, 0.5, 0.97])
@pytest.mark.parametrize("container", SHAPES, ids=lambda c: c.kind)
def test_settled_state_holds_the_requested_volume(container, fraction):
    grid = Grid.around(container, 24)
    v = open_fraction(container, grid)
    fill, level = settled_fill(v, grid, fraction)
    assert abs(fill.sum() / (fraction * v.sum()) - 1) < 1e-9
    assert np.all(fill >= 0) and np.all(fill <= v + 1e-15)
    z = grid.axis("z")
    assert np.all(fill[z + grid.h / 2 <= level] == v[z + grid.h / 2 <= level])  # full below the surface
    assert np.all(fill[z - grid.h / 2 >= level] == 0)  # empty above
