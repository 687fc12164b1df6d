"""Checks a container author runs on a new shape (in pytest or anywhere: each raises AssertionError with the numbers).

::

    from granlab.testing import check_container, mirror, rotation_symmetry

    def test_my_drum():
        check_container(MyDrum(sides=6), symmetries=[mirror("y"), rotation_symmetry((0, 1, 0), 60)])

- :func:`check_volume`: the open fractions on a grid of ``n`` cells hold the exact
  ``volume`` (granlab's bar: within 0.5 % at n = 60), and a Monte Carlo estimate over
  ``bounds`` agrees with it (an independent check of ``inside`` against ``volume``);
- :func:`check_inside`: ``inside`` broadcasts its arguments and keeps their shape, returns
  booleans, gives the same answer however the points are chunked, says nothing outside
  ``bounds`` is inside, and ``bounds`` is tight (the shape reaches each of its faces);
- :func:`check_symmetry`: the inside test is invariant under the shape's symmetries;
- :func:`check_hashable`: equal containers hash equal (open fractions are cached on them)
  and the cache returns the same array;
- :func:`check_registered`: the name is registered with the registry, by the expected package.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from .geometry import Grid, open_fraction
from .schedules import rotation_matrix

Symmetry = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def mirror(axis: str) -> Symmetry:
    """The reflection that flips coordinate ``axis`` (``'x'``, ``'y'`` or ``'z'``)."""
    a = "xyz".index(axis)

    def flip(x, y, z):
        p = [x, y, z]
        p[a] = -p[a]
        return tuple(p)

    flip.__name__ = f"mirror_{axis}"
    return flip


def rotation_symmetry(axis, angle_deg: float, centre=(0.0, 0.0, 0.0)) -> Symmetry:
    """The rotation by ``angle_deg`` about ``axis`` through ``centre``."""
    R = rotation_matrix(axis, math.radians(angle_deg))
    c = np.asarray(centre, dtype=float)

    def turn(x, y, z):
        p = np.stack([x - c[0], y - c[1], z - c[2]], axis=-1) @ R.T
        return p[..., 0] + c[0], p[..., 1] + c[1], p[..., 2] + c[2]

    turn.__name__ = f"rotation_{angle_deg:g}deg"
    return turn


def _samples(container, count: int, seed: int, margin: float = 0.0):
    lo, hi = (np.asarray(b, dtype=float) for b in container.bounds)
    pad = margin * (hi - lo)
    rng = np.random.default_rng(seed)
    p = rng.uniform(lo - pad, hi + pad, size=(count, 3))
    return p[:, 0], p[:, 1], p[:, 2], lo, hi


@dataclass
class VolumeCheck:
    grid_error: float  # sum of open fractions times h^3, relative to the exact volume
    monte_carlo_error: float  # relative
    monte_carlo_sigma: float  # its standard error, relative


def check_volume(container, n: int = 60, rtol: float = 0.005, samples: int = 400_000, seed: int = 0) -> VolumeCheck:
    """The grid's open volume within ``rtol`` of ``container.volume``, and a Monte Carlo estimate within 5 standard errors."""
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    exact = float(container.volume)
    assert exact > 0 and math.isfinite(exact), f"volume must be a positive number, got {exact!r}"
    grid_error = float(v.sum()) * grid.cell_volume / exact - 1.0
    assert abs(grid_error) <= rtol, (
        f"open fractions at n = {n} hold {float(v.sum()) * grid.cell_volume:.6g}, volume says {exact:.6g}: "
        f"relative error {grid_error:+.2e} exceeds {rtol:g}"
    )
    x, y, z, lo, hi = _samples(container, samples, seed)
    box = float(np.prod(hi - lo))
    frac = float(np.mean(container.inside(x, y, z)))
    estimate = frac * box
    sigma = math.sqrt(max(frac * (1 - frac), 1e-12) / samples) * box / exact
    mc_error = estimate / exact - 1.0
    assert abs(mc_error) <= 5 * sigma + 1e-9, (
        f"a Monte Carlo estimate over the bounds gives {estimate:.6g} ({mc_error:+.2e} relative, 5 sigma = "
        f"{5 * sigma:.1e}): inside and volume disagree"
    )
    return VolumeCheck(grid_error, mc_error, sigma)


def check_inside(container, n: int = 24, seed: int = 1) -> None:
    """``inside`` broadcasts, keeps shapes, returns booleans, is chunk-independent and agrees with ``bounds``."""
    lo, hi = (np.asarray(b, dtype=float) for b in container.bounds)
    assert lo.shape == (3,) and hi.shape == (3,) and np.all(hi > lo), f"bounds must be two 3-vectors lo < hi, got {lo}, {hi}"
    grid = Grid.around(container, n)
    x, y, z = grid.centres()
    full = container.inside(x, y, z)
    assert isinstance(full, np.ndarray) and full.dtype == bool, f"inside must return a boolean array, got {type(full)}"
    assert full.shape == grid.shape, f"inside of broadcast (z, y, x) arrays has shape {full.shape}, want {grid.shape}"
    X, Y, Z = np.broadcast_arrays(x, y, z)
    flat = container.inside(X.ravel(), Y.ravel(), Z.ravel())
    assert flat.shape == (X.size,) and np.array_equal(flat, full.ravel()), "inside depends on the arrays' shape"
    half = X.size // 2
    parts = np.concatenate([container.inside(X.ravel()[:half], Y.ravel()[:half], Z.ravel()[:half]),
                            container.inside(X.ravel()[half:], Y.ravel()[half:], Z.ravel()[half:])])
    assert np.array_equal(parts, flat), "inside depends on how the points are chunked"
    assert np.array_equal(container.inside(X, Y, Z), full), "inside is not deterministic"
    assert full.any(), f"no cell centre of a {n}-cell grid is inside"
    px, py, pz, _, _ = _samples(container, 200_000, seed, margin=0.2)
    inside = container.inside(px, py, pz)
    p = np.stack([px, py, pz], axis=1)
    outside_bounds = np.any((p < lo - 1e-9 * (hi - lo)) | (p > hi + 1e-9 * (hi - lo)), axis=1)
    assert not np.any(inside & outside_bounds), (
        f"{int(np.sum(inside & outside_bounds))} points outside bounds are inside, e.g. {p[inside & outside_bounds][0]}"
    )
    # bounds are tight: the shape comes within a cell of each face of its box
    ins = p[inside]
    h = grid.h
    for axis in range(3):
        assert ins[:, axis].min() <= lo[axis] + h and ins[:, axis].max() >= hi[axis] - h, (
            f"bounds are loose along {'xyz'[axis]}: the shape spans [{ins[:, axis].min():.4g}, "
            f"{ins[:, axis].max():.4g}] of [{lo[axis]:.4g}, {hi[axis]:.4g}]"
        )


def check_symmetry(container, symmetries: Iterable[Symmetry], samples: int = 200_000, seed: int = 2,
                   max_mismatch: float = 1e-4) -> None:
    """``inside(p) == inside(S(p))`` for random points p and each symmetry S (up to points on the surface)."""
    x, y, z, _, _ = _samples(container, samples, seed, margin=0.05)
    base = container.inside(x, y, z)
    for sym in symmetries:
        moved = container.inside(*sym(x, y, z))
        bad = float(np.mean(base != moved))
        assert bad <= max_mismatch, (
            f"{getattr(sym, '__name__', sym)}: {bad:.2%} of random points change side (allowed {max_mismatch:.0e})"
        )


def check_hashable(container) -> None:
    """Equal containers are equal and hash alike; open fractions are cached on them."""
    twin = copy.deepcopy(container)
    assert twin == container and hash(twin) == hash(container), "a copy of the container is not equal / hashes apart"
    grid = Grid.around(container, 8)
    assert open_fraction(twin, grid) is open_fraction(container, grid), "open fractions are not cached per container"


def check_registered(name: str, package: str | None = None, category: str = "container") -> None:
    """``name`` is registered (by ``package`` when given)."""
    from .plugins import registry

    kind = registry().get(category, name)
    if package is not None:
        assert kind.provider.package == package, f"{name} is provided by {kind.provider}, not {package}"


def check_container(container, symmetries: Iterable[Symmetry] = (), n: int = 60, rtol: float = 0.005) -> VolumeCheck:
    """Every check above on one container; returns the volume check's numbers."""
    check_hashable(container)
    check_inside(container)
    check_symmetry(container, symmetries)
    return check_volume(container, n=n, rtol=rtol)


@dataclass
class Agreement:
    """How far two runs of one scene are apart, worst over the snapshots compared."""

    max_fill_difference: float  # sum |fill_a - fill_b| / material volume
    max_surface_distance: float  # cells: farthest point of either free surface from the other
    worst_frame: int


def agreement(fills_a, fills_b, open_frac, grid, min_wall_distance: float = 1.0) -> Agreement:
    """Compare two runs' fill snapshots (``(frame, z, y, x)``): what the solvers must agree on.

    The surface distance is taken from the points of each free surface more than
    ``min_wall_distance`` cells inside the container to the whole other surface (so a
    surface that meets a wall a little earlier in one run is not counted as apart).
    """
    from scipy.spatial import cKDTree

    from .surface import surface_points

    worst_fill = worst_surface = 0.0
    worst_frame = 0
    material = float(np.asarray(fills_a[0]).sum())
    for f, (a, b) in enumerate(zip(fills_a, fills_b)):
        diff = float(np.abs(np.asarray(a) - np.asarray(b)).sum()) / material if material > 0 else 0.0
        distance = 0.0
        for p, q in ((a, b), (b, a)):
            inner = surface_points(p, open_frac, grid, min_wall_distance)
            other = surface_points(q, open_frac, grid, 0.0)
            if len(inner) and len(other):
                distance = max(distance, float(cKDTree(other).query(inner)[0].max()) / grid.h)
            elif len(inner):
                distance = math.inf
        if diff > worst_fill or distance > worst_surface:
            worst_frame = f
        worst_fill, worst_surface = max(worst_fill, diff), max(worst_surface, distance)
    return Agreement(worst_fill, worst_surface, worst_frame)
