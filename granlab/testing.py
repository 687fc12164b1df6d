"""Checks a plugin author runs on a new container, schedule, solver, species pattern or report (each raises AssertionError with the numbers).

In pytest or anywhere::

    from granlab.testing import check_container, mirror, rotation_symmetry

    def test_my_drum():
        check_container(MyDrum(sides=6), symmetries=[mirror("y"), rotation_symmetry((0, 1, 0), 60)])

Containers (:func:`check_container` runs the first four):

- :func:`check_volume`: the open fractions on a grid of ``n`` cells hold the exact
  ``volume`` (granlab's bar: within 0.5 % at n = 60), and a Monte Carlo estimate over
  ``bounds`` agrees with it (an independent check of ``inside`` against ``volume``);
- :func:`check_inside`: ``inside`` broadcasts its arguments and keeps their shape, returns
  booleans, gives the same answer however the points are chunked, says nothing outside
  ``bounds`` is inside, and ``bounds`` is tight (the shape reaches each of its faces);
- :func:`check_symmetry`: the inside test is invariant under the shape's symmetries;
- :func:`check_hashable`: equal containers hash equal (open fractions are cached on them)
  and the cache returns the same array.

The other kinds:

- :func:`check_schedule`: ``orientation(t)`` is a rotation, the identity at t = 0, ``up(t)``
  is its transpose applied to lab z, the orientation repeats after ``period``, and it
  turns smoothly between the times a run steps to (no jump at a segment's or a cycle's
  end);
- :func:`check_solver`: on a small half-filled drum, the solver leaves material at rest
  alone, keeps every step's fill within the open fractions, conserves the material to
  round-off, returns a well-formed ``StepResult`` and moves material once the drum is
  turned past the angle of repose;
- :func:`check_species_pattern`: ``count`` and ``names`` agree, and ``labels`` gives every
  cell holding material one species in ``0..count-1``, the same on every call and for an
  equal pattern (and, asked, each species some material);
- :func:`check_report`: a report kind writes a granlab report folder from a store of a
  small study without changing the store, and writes it again over itself;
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
    """The grid's open volume within ``rtol`` of ``container.volume``, and a Monte Carlo estimate within 5 standard errors.

    The grid's error is that of the open fractions of the cells the wall cuts, which are
    sampled within each cell (``granlab.geometry``): it shrinks as ``n`` grows, though not
    monotonically (edges and corners fall on or between sample points), and 0.5 % at
    n = 60 is the bar granlab's own shapes meet (the paper's resolution).  A smaller ``n``
    with a looser ``rtol`` is a quicker check of the same thing, e.g. n = 24 with 2 %; a
    shape that needs a much larger ``n`` to meet 0.5 % has open fractions that converge
    slowly (a thin wall or a sharp edge under-resolved), and its runs will too.  The Monte
    Carlo estimate does not depend on ``n``.
    """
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
    """``name`` is registered in ``category`` (container, schedule, solver, species_pattern, report), by ``package`` if given."""
    from .plugins import registry

    kind = registry().get(category, name)
    if package is not None:
        assert kind.provider.package == package, f"{name} is provided by {kind.provider}, not {package}"


def check_container(container, symmetries: Iterable[Symmetry] = (), n: int = 60, rtol: float = 0.005) -> VolumeCheck:
    """Every container check above on one container; returns the volume check's numbers.

    ``n`` and ``rtol`` are :func:`check_volume`'s (its doc says when a smaller ``n`` will do).
    """
    check_hashable(container)
    check_inside(container)
    check_symmetry(container, symmetries)
    return check_volume(container, n=n, rtol=rtol)


# -- schedules ---------------------------------------------------------------------------


def check_schedule(schedule, samples: int = 64, seed: int = 3, atol: float = 1e-9, max_rate: float = 10.0,
                   steps_per_revolution: tuple[int, ...] = (24, 60, 360), revolutions: int = 20) -> None:
    """``orientation(t)`` is a rotation, the identity at t = 0; ``up(t) = orientation(t).T @ e_z``; it repeats after ``period``; it has no jumps.

    Checked at t = 0 and ``samples`` random angles in [0, 4 pi); ``atol`` is on matrix
    entries (round-off of a few trigonometric evaluations; a period's check allows it
    scaled by the period in revolutions, as errors of an accumulated angle grow with it).

    No jumps: at the times a run steps to, ``t_k = 2 pi k / N`` for each ``N`` of
    ``steps_per_revolution`` over ``revolutions``, the container turns from one step to
    the next by at most ``max_rate`` times the step's angle (radians of turn per radian of
    rotation angle; a schedule whose angular velocity is larger says so).  These are the
    instants where a piecewise schedule's segments and cycles end, up to round-off, and a
    jump there is one step's gravity a whole segment away.
    """
    e_z = np.array([0.0, 0.0, 1.0])
    R0 = np.asarray(schedule.orientation(0.0), dtype=float)
    assert R0.shape == (3, 3), f"orientation(t) must be a 3x3 matrix, got shape {R0.shape}"
    assert np.allclose(R0, np.eye(3), atol=atol), f"orientation(0) must be the identity (material settled), got\n{R0}"
    period = schedule.period
    assert period is None or (math.isfinite(period) and period > 0), f"period must be None or > 0, got {period!r}"
    times = np.concatenate([[0.0], np.random.default_rng(seed).uniform(0.0, 4 * math.pi, samples)])
    for t in times:
        R = np.asarray(schedule.orientation(float(t)), dtype=float)
        assert np.allclose(R.T @ R, np.eye(3), atol=atol) and np.linalg.det(R) > 0, (
            f"orientation({t:.6g}) is not a rotation (R^T R - I up to {np.abs(R.T @ R - np.eye(3)).max():.1e}, "
            f"det {np.linalg.det(R):.6g})")
        assert np.array_equal(R, np.asarray(schedule.orientation(float(t)), dtype=float)), (
            f"orientation({t:.6g}) is not deterministic")
        up = np.asarray(schedule.up(float(t)), dtype=float)
        assert np.allclose(up, R.T @ e_z, atol=atol), f"up({t:.6g}) = {up} but orientation(t).T @ e_z = {R.T @ e_z}"
        if period is not None:
            later = np.asarray(schedule.orientation(float(t + period)), dtype=float)
            tol = atol * max(1.0, (t + period) / (2 * math.pi))
            assert np.allclose(later, R, atol=tol), (
                f"orientation(t + period) differs from orientation(t) at t = {t:.6g} by "
                f"{np.abs(later - R).max():.1e} (period {period:.6g} rad)")
    for steps in steps_per_revolution:
        _check_steps_turn_smoothly(schedule, steps, revolutions, max_rate)


def _check_steps_turn_smoothly(schedule, steps: int, revolutions: int, max_rate: float) -> None:
    """Each of a run's steps (``t = 2 pi k / steps``, as ``granlab.simulation`` takes them) turns the container by at
    most ``max_rate`` times the step's angle."""
    step = 2.0 * math.pi / steps
    last = np.asarray(schedule.orientation(0.0), dtype=float)
    for k in range(1, steps * revolutions + 1):
        t = 2.0 * math.pi * k / steps
        R = np.asarray(schedule.orientation(t), dtype=float)
        turn = math.acos(min(1.0, max(-1.0, (float(np.trace(R @ last.T)) - 1.0) / 2.0)))
        assert turn <= max_rate * step, (
            f"orientation turns by {math.degrees(turn):.4g} degrees between t = {2.0 * math.pi * (k - 1) / steps:.9g} "
            f"and {t:.9g} (step {k} of {steps} a revolution), more than {max_rate:g} times the step's "
            f"{math.degrees(step):.4g} degrees: a jump")
        last = R


# -- solvers ----------------------------------------------------------------------------


@dataclass
class SolverCheck:
    """What :func:`check_solver` measured: the worst relative mass error, the volume moved at rest and in all."""

    mass_error: float  # largest |material after a step - before| / material, over the steps
    moved_at_rest: float  # cell volumes changed by the step of the settled fill, relative to the material
    moved: float  # cell volumes the turned steps moved, relative to the material


def check_solver(solver_class, options: dict | None = None, n: int = 10, gamma: float = 0.7, steps: int = 4,
                 mass_rtol: float = 1e-9, rest_rtol: float = 1e-6) -> SolverCheck:
    """The contract of ``granlab.solvers.base`` on a half-filled drum of ``n`` cells turned about its axis.

    ``solver_class`` is built as ``solver_class(grid, open_frac, gamma, [container=...],
    **options)`` (``container`` when it accepts one, as a run does) and stepped with
    ``step(fill, up)``.  First with the settled fill and ``up`` = +z: material at rest must
    stay (nothing moves by more than ``rest_rtol`` of the material; the paper's no-creep
    result).  Then ``steps`` steps of a quarter revolution each from the settled fill, so
    the surface stands past any angle of repose below 45 degrees: every step's fill is
    finite, within ``0 .. open_frac`` (to 1e-9 of a cell), holds the material to
    ``mass_rtol`` (round-off: Eq. 14 conserves it exactly), the ``StepResult`` fields have
    their types and signs, and material moves.
    """
    import inspect

    from .containers import Cylinder
    from .geometry import settled_fill
    from .solvers.base import StepResult

    container = Cylinder(radius=0.5, length=0.5)
    grid = Grid.around(container, n)
    open_frac = open_fraction(container, grid)
    fill, _ = settled_fill(open_frac, grid, 0.5)
    kwargs = dict(options or {})
    if "container" in inspect.signature(solver_class).parameters:
        kwargs["container"] = container
    material = float(fill.sum())

    def checked_step(solver, before, up):
        result = solver.step(before.copy(), np.asarray(up, dtype=float))
        assert isinstance(result, StepResult), f"step must return a StepResult, got {type(result).__name__}"
        after = np.asarray(result.fill)
        assert after.shape == before.shape and np.all(np.isfinite(after)), "the new fill must be finite, of the grid's shape"
        assert after.min() >= -1e-9 and np.all(after <= open_frac + 1e-9), (
            f"the new fill leaves 0..open_frac by {max(-after.min(), float((after - open_frac).max())):.2e} cell volumes")
        assert isinstance(result.iterations, (int, np.integer)) and result.iterations >= 0, "iterations: an int >= 0"
        assert isinstance(result.converged, (bool, np.bool_)), "converged must be a bool"
        for name in ("residual", "dissipation", "moved"):
            value = float(getattr(result, name))
            assert math.isfinite(value) and value >= -1e-12, f"{name} must be a finite number >= 0, got {value!r}"
        return after, result

    solver = solver_class(grid, open_frac, gamma, **kwargs)
    after, _ = checked_step(solver, fill, (0.0, 0.0, 1.0))
    at_rest = float(np.abs(after - fill).sum()) / material
    assert at_rest <= rest_rtol, f"material at rest moved: {at_rest:.2e} of it changed cell (allowed {rest_rtol:g})"
    solver = solver_class(grid, open_frac, gamma, **kwargs)
    worst = moved = 0.0
    state = fill
    for k in range(1, steps + 1):
        up = rotation_matrix((0.0, 1.0, 0.0), k * math.pi / 2).T @ np.array([0.0, 0.0, 1.0])
        after, _ = checked_step(solver, state, up)
        error = abs(float(after.sum()) - material) / material
        assert error <= mass_rtol, f"step {k} changed the material by {error:.2e} of it (allowed {mass_rtol:g})"
        worst, moved = max(worst, error), moved + float(np.abs(after - state).sum()) / material
        state = after
    assert moved > 0.01, f"turned by quarter revolutions, the material moved only {moved:.2e} of itself"
    return SolverCheck(worst, at_rest, moved)


# -- species patterns -----------------------------------------------------------------------


def check_species_pattern(pattern, container=None, n: int = 12, fill: float = 0.5,
                          every_species: bool = False) -> np.ndarray:
    """``count``, ``names`` and ``labels`` keep the pattern contract on ``container``'s settled fill (module doc).

    ``container`` defaults to a box of side 1 centred on the origin, half full; the
    material's cells are labelled as a run labels them (centres ``(3, m)`` in the
    container frame, their fill ``(m,)``).  ``every_species`` also asks that each species
    gets some material there (not by default: the built-in octants leave the upper four
    empty in a half-full box).  Returns the species volumes ``(count, m)``.
    """
    from .containers import Box
    from .geometry import settled_fill
    from .mixing.patterns import MAX_SPECIES, initial_volumes

    count, names = pattern.count, tuple(pattern.names)
    assert isinstance(count, (int, np.integer)) and 1 <= count <= MAX_SPECIES, (
        f"count must be an int in 1..{MAX_SPECIES}, got {count!r}")
    assert len(names) == count, f"count is {count} but names has {len(names)}: {names}"
    assert all(isinstance(s, str) and s for s in names) and len(set(names)) == count, (
        f"names must be {count} distinct non-empty strings, got {names}")
    container = container or Box(lx=1.0, ly=1.0, lz=1.0)
    grid = Grid.around(container, n)
    settled, _ = settled_fill(open_fraction(container, grid), grid, fill)
    x, y, z = grid.centres()
    holds = settled > 0
    points = np.stack([np.broadcast_to(a, settled.shape)[holds] for a in (x, y, z)]).astype(float)
    cells = settled[holds].astype(float)
    labels = np.asarray(pattern.labels(points.copy(), cells.copy()))
    assert labels.shape == cells.shape, f"labels returned shape {labels.shape} for {cells.size} cells"
    assert np.issubdtype(labels.dtype, np.integer), f"labels must be integers, got {labels.dtype}"
    assert labels.min() >= 0 and labels.max() < count, (
        f"labels must be in 0..{count - 1}, got {int(labels.min())}..{int(labels.max())}")
    assert np.array_equal(np.asarray(pattern.labels(points.copy(), cells.copy())), labels), "labels are not deterministic"
    twin = copy.deepcopy(pattern)
    assert twin == pattern and np.array_equal(np.asarray(twin.labels(points, cells)), labels), (
        "an equal copy of the pattern labels differently")
    volumes = initial_volumes(pattern, points, cells, count)
    assert np.allclose(volumes.sum(axis=0), cells, rtol=0, atol=0), "the species do not hold all the material"
    if every_species:
        empty = [names[i] for i in range(count) if not volumes[i].sum() > 0]
        assert not empty, f"species {empty} get no material"
    return volumes


# -- reports ----------------------------------------------------------------------------------

#: the small study :func:`check_report` runs when it is given none: two tiny runs of a drum
REPORT_STUDY = """\
[study]
name = "report_check"
[container]
kind = "cylinder"
radius = 0.5
length = 0.5
[rotation]
axis = [0.0, 1.0, 0.0]
steps_per_revolution = 12
revolutions = 0.5
[grid]
n = 8
[output]
every = 2
[sweep]
"material.fill" = [0.3, 0.5]
"""


def check_report(name: str, folder, study=None, store=None, **options):
    """The report kind ``name`` writes a granlab report folder from a store, read only, and writes it again over itself.

    Without ``study`` and ``store``, :data:`REPORT_STUDY` is written to ``folder`` and run
    into ``folder/results`` first (seconds).  The report goes to ``folder/report`` twice,
    with ``options``; each time the outcome names that folder, whose ``summary.json``'s
    ``generator`` starts with ``granlab `` (so it may be replaced), and the store's files
    are the same before and after.  Returns the second :class:`granlab.plugins.ReportOutcome`.
    """
    import json
    from pathlib import Path

    from .plugins import ReportOutcome, registry

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if study is None:
        from .runner import run_study
        from .store import Store
        from .study import load_study

        path = folder / "report_check.toml"
        path.write_text(REPORT_STUDY)
        study = load_study(path)
        store = Store(folder / "results")
        run_study(study, store)
    kind = registry().report(name)

    def files():
        return {str(p.relative_to(store.path)): (p.stat().st_size, p.stat().st_mtime_ns)
                for p in sorted(Path(store.path).rglob("*")) if p.is_file()}

    before = files()
    out = folder / "report"
    outcome = None
    for _ in range(2):
        lines = []
        outcome = kind.write(study, store, out_dir=out, progress=lines.append, **options)
        assert isinstance(outcome, ReportOutcome) and Path(outcome.folder).resolve() == out.resolve(), (
            f"the report went to {getattr(outcome, 'folder', outcome)}, not the folder asked for ({out})")
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        assert str(summary.get("generator", "")).startswith("granlab "), (
            f"summary.json's generator must start with 'granlab ', got {summary.get('generator')!r}")
        assert all(isinstance(line, str) for line in (*lines, *outcome.lines)), "progress and outcome lines are text"
        assert files() == before, "writing the report changed the store"
    return outcome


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
