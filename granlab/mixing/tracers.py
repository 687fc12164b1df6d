"""Tracer particles: points of the material followed through the run, in the container frame.

A scene's ``[tracers]`` section seeds them (:class:`TracerSpec`, checked by
:mod:`granlab.scene`)::

    [tracers]
    count = 100                # how many, seeded at random ...
    seed = 0                   # ... by this seed (numpy's default generator)
    within = "material"        # anywhere in the material (default), or a box:
                               # within = [[x0, y0, z0], [x1, y1, z1]] (container frame, m)
    species = "core"           # optional: only in the material of this species ([species])
    # or, instead of count/seed/within/species, explicit points (container frame, m):
    # points = [[0.1, 0.0, -0.2], [0.0, 0.1, -0.3]]

**Seeding.**  A random tracer falls in an open cell with probability proportional to the
material the cell holds at the start (its settled fill; with ``species``, the volume of
that species in it), at a uniform offset inside the cell; with a box, draws outside the
box are drawn again.  So the tracers sample the material uniformly to the grid's
resolution.  An explicit point must lie in a cell that holds material at the start.

**State.**  Each tracer is an open cell (an index into the species' open cells,
``transport_for(solver).index``: the cells the solver's transport moves material
between) and an offset from that cell's centre in cells, each component in
[-1/2, 1/2].  Its position is ``centre + offset * h`` (container frame, m).

**Motion.**  After every step the tracers move with the material through the protocol
of :func:`tracer_motion`: ``motion.move(cell, offset, fill, up=up)`` updates both arrays
in place and returns which tracers the step's flowing layer carried.  The motion is the
stratified layer's (:mod:`granlab.mixing.motion`): a tracer at rest turns with the
container, one the step erodes is laid down with the stratum it entered the layer in, at a
place drawn in the band of its new cell that its part of the stratum fills (across the
whole cell, and within the band's height), so that the tracers stay a sample of the
material they sit in.

**Surface and layer.**  A tracer is *at the surface* after a step when its cell holds
material and lies within one cell of the free surface: the cell is only partly full, or
a face neighbour above it (a positive step along ``up`` in x, y or z) is open and not
full; "full" is to :data:`FULL_TOLERANCE`.  A tracer is *in the layer* after a step when
that step's motion carried it.  A *visit* to the surface is a run of consecutive steps at
the surface; the *return interval* is the time from the start of one visit to the start
of the next (the residence-time distribution of DEM studies of tumblers: one circulation
through the bed), in revolutions; the time before a tracer's first visit is not one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

#: a cell counts as full when its fill is within this of its open fraction (cell volumes): above the
#: round-off of the solvers' fills, far below the deficit of a cell the free surface crosses
FULL_TOLERANCE = 1e-6

#: the most tracers a scene may seed: their positions take (steps + 1) * count * 24 bytes of the dataset
MAX_TRACERS = 100_000

#: how many candidate points a box seeding draws, per tracer asked for, before it gives up
BOX_DRAWS = 200


class TracerError(ValueError):
    """Tracers that cannot be seeded: ``key`` names the scene key at fault (``tracers.points``, ...)."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(message)


@dataclass(frozen=True)
class TracerSpec:
    """The checked ``[tracers]`` section.

    Either ``points`` (explicit container-frame positions, m) or ``count`` random tracers
    drawn with ``seed``, ``within`` the material (``None``) or a box ``(lo, hi)``, and of
    species number ``species`` (``None``: any).
    """

    count: int
    seed: int = 0
    box: tuple | None = None
    species: int | None = None
    points: tuple | None = None


# -- seeding ------------------------------------------------------------------------------


def open_cell_centres(grid, index: np.ndarray) -> np.ndarray:
    """(n_open, 3) container-frame centres (m) of the open cells ``index`` (flat grid indices)."""
    nz, ny, nx = grid.shape
    k, rem = np.divmod(np.asarray(index, dtype=np.int64), ny * nx)
    j, i = np.divmod(rem, nx)
    ijk = np.stack([i, j, k], axis=1).astype(float)
    return np.asarray(grid.origin, dtype=float) + (ijk + 0.5) * grid.h


def seed_random(spec: TracerSpec, weight: np.ndarray, centres: np.ndarray, h: float):
    """``spec.count`` tracers drawn in proportion to ``weight`` (n_open,): (cell, offset)."""
    rng = np.random.default_rng(spec.seed)
    total = float(weight.sum())
    key = "tracers.species" if spec.species is not None else "tracers.within"
    if not total > 0:
        raise TracerError(key, "there is no material to seed tracers in at the start")
    p = weight / total
    if spec.box is None:
        cell = rng.choice(len(weight), size=spec.count, p=p)
        return cell.astype(np.int64), rng.uniform(-0.5, 0.5, (spec.count, 3))
    lo, hi = (np.asarray(b, dtype=float) for b in spec.box)
    cells, offsets = [], []
    kept = 0
    for _ in range(BOX_DRAWS):
        cell = rng.choice(len(weight), size=spec.count, p=p)
        offset = rng.uniform(-0.5, 0.5, (spec.count, 3))
        x = centres[cell] + offset * h
        inside = np.all((x >= lo) & (x <= hi), axis=1)
        cells.append(cell[inside])
        offsets.append(offset[inside])
        kept += int(inside.sum())
        if kept >= spec.count:
            return (np.concatenate(cells)[: spec.count].astype(np.int64), np.concatenate(offsets)[: spec.count])
    raise TracerError("tracers.within", f"the box {lo.tolist()} .. {hi.tolist()} holds too little of the "
                                        f"material{' of that species' if spec.species is not None else ''} to seed "
                                        f"{spec.count} tracers in (found {kept} in {BOX_DRAWS * spec.count} draws)")


def seed_points(points, grid, index: np.ndarray, fill_open: np.ndarray):
    """Explicit container-frame ``points`` (m) as (cell, offset).

    A point outside the material (outside the grid, the container, or in a cell with no
    material at the start) raises :class:`TracerError`.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    nz, ny, nx = grid.shape
    where = np.full(nz * ny * nx, -1, dtype=np.int64)
    where[np.asarray(index, dtype=np.int64)] = np.arange(len(index))
    rel = (points - np.asarray(grid.origin, dtype=float)) / grid.h
    ijk = np.floor(rel).astype(np.int64)
    cells = np.empty(len(points), dtype=np.int64)
    for n, (p, (i, j, k)) in enumerate(zip(points, ijk)):
        inside_grid = 0 <= i < nx and 0 <= j < ny and 0 <= k < nz
        local = where[(k * ny + j) * nx + i] if inside_grid else -1
        if local < 0 or not fill_open[local] > 0:
            what = "outside the grid" if not inside_grid else (
                "outside the container" if local < 0 else "in a cell with no material at the start")
            raise TracerError("tracers.points", f"point {n} {p.tolist()} is outside the material ({what}); "
                                                "tracers start inside the settled fill")
        cells[n] = local
    offsets = rel - ijk - 0.5
    return cells, offsets


def seed(spec: TracerSpec, grid, index, fill_open, species_labels=None):
    """The tracers of ``spec`` over the open cells ``index`` with start fill ``fill_open``: (cell, offset).

    ``species_labels`` (n_open,): each open cell's species at the start (needed when
    ``spec.species`` is set).
    """
    if spec.points is not None:
        return seed_points(spec.points, grid, index, fill_open)
    weight = np.asarray(fill_open, dtype=float).copy()
    if spec.species is not None:
        weight = np.where(np.asarray(species_labels) == spec.species, weight, 0.0)
    return seed_random(spec, weight, open_cell_centres(grid, index), grid.h)


# -- motion -------------------------------------------------------------------------------


def tracer_motion(run):
    """The motion of the tracers of ``run`` (a :class:`granlab.simulation.Run`) through its steps.

    The protocol: ``motion.move(cell, offset, fill, up=up)``, called after each step with
    its new fill (z, y, x) and upward vector, moves the tracers (open-cell indices
    ``cell`` (N,) and offsets ``offset`` (N, 3), in cells) in place and returns a bool
    (N,): which tracers the step's flowing layer carried.  The stratified layer's motion
    (:func:`granlab.mixing.motion.tracer_motion`).
    """
    from .motion import tracer_motion as layer_motion

    return layer_motion(run)


# -- surface, visits ----------------------------------------------------------------------


def at_surface(fill: np.ndarray, open_frac: np.ndarray, flat: np.ndarray, up) -> np.ndarray:
    """Which of the cells ``flat`` (flat grid indices) lie within one cell of the free surface (module doc).

    ``fill``, ``open_frac``: (z, y, x); ``up``: the upward unit vector (container frame).
    """
    shape = np.shape(fill)
    f, o = np.ravel(fill), np.ravel(open_frac)
    flat = np.asarray(flat, dtype=np.int64)
    here = f[flat]
    out = (here > 0) & (here < o[flat] - FULL_TOLERANCE)
    ijk = np.unravel_index(flat, shape)  # (k, j, i)
    for axis, component in ((2, 0), (1, 1), (0, 2)):  # grid axis (z, y, x order) of each up component
        step = int(np.sign(up[component])) if abs(up[component]) > 1e-12 else 0
        if not step:
            continue
        moved = list(ijk)
        moved[axis] = ijk[axis] + step
        ok = (moved[axis] >= 0) & (moved[axis] < shape[axis])
        above = np.ravel_multi_index(tuple(np.clip(m, 0, s - 1) for m, s in zip(moved, shape)), shape)
        open_above = ok & (o[above] > 0) & (f[above] < o[above] - FULL_TOLERANCE)
        out |= (here > 0) & open_above
    return out


def visit_starts(at_surface_series: np.ndarray) -> list[np.ndarray]:
    """Per tracer, the steps ``k >= 1`` at which a visit to the surface starts (at the surface at k, not at k - 1)."""
    s = np.asarray(at_surface_series, dtype=bool)
    starts = s[1:] & ~s[:-1]
    return [np.flatnonzero(starts[:, n]) + 1 for n in range(s.shape[1])]


def return_intervals(at_surface_series: np.ndarray, steps_per_revolution: int):
    """(intervals in revolutions, concatenated tracer by tracer; count per tracer): start of a visit to the next's."""
    starts = visit_starts(at_surface_series)
    per = [np.diff(k) / float(steps_per_revolution) for k in starts]
    counts = np.array([len(p) for p in per], dtype=np.int32)
    values = np.concatenate(per) if per else np.zeros(0)
    return values.astype(float), counts


def time_fraction(series: np.ndarray) -> np.ndarray:
    """(N,) the fraction of the steps 1..n at which a (time, tracer) flag is set (0 for a run of no steps)."""
    s = np.asarray(series, dtype=bool)[1:]
    return s.mean(axis=0) if len(s) else np.zeros(s.shape[1])


# -- through the run ----------------------------------------------------------------------


class TracerRun:
    """The tracers of one run: moved after every step, their positions, surface and layer flags recorded."""

    def __init__(self, scene, run, motion=None):
        from ..scene import SceneError
        from .field import SpeciesError, transport_for

        spec = scene.tracers
        try:
            self.index = transport_for(run.solver).index
        except SpeciesError as e:
            raise SceneError(scene.source, "tracers", str(e).replace("species need", "tracers need")) from None
        self.grid = run.grid
        self.open_frac = run.open_frac
        self.config = scene.config["tracers"]
        self.steps_per_revolution = scene.steps_per_revolution
        self.centres = open_cell_centres(run.grid, self.index)
        fill_open = run.initial_fill.ravel()[self.index].astype(float)
        labels = None
        if spec.species is not None:
            x, y, z = run.grid.centres()
            shape = run.initial_fill.shape
            points = np.stack([np.broadcast_to(a, shape).ravel()[self.index] for a in (x, y, z)])
            labels = scene.species.pattern.labels(points, fill_open)
        try:
            self.cell, self.offset = seed(spec, run.grid, self.index, fill_open, labels)
        except TracerError as e:
            raise SceneError(scene.source, e.key, str(e)) from None
        self.motion = tracer_motion(run) if motion is None else motion
        if hasattr(self.motion, "attach"):  # riding the run's species field: its steps carry the tracers
            self.motion.attach(self.cell, self.offset)
        m = scene.n_steps + 1
        count = len(self.cell)
        self.position = np.zeros((m, count, 3))
        self.surface = np.zeros((m, count), dtype=bool)
        self.layer = np.zeros((m, count), dtype=bool)
        self.seconds = 0.0  # spent moving and recording the tracers, all steps
        self.record(0, run.initial_fill, scene.schedule.up(0.0), np.zeros(count, dtype=bool))

    def positions(self) -> np.ndarray:
        """(N, 3) container-frame positions now (m)."""
        return self.centres[self.cell] + self.offset * self.grid.h

    def record(self, k: int, fill: np.ndarray, up, moved: np.ndarray) -> None:
        self.position[k] = self.positions()
        self.surface[k] = at_surface(fill, self.open_frac, self.index[self.cell], np.asarray(up, dtype=float))
        self.layer[k] = moved

    def after_step(self, k: int, fill: np.ndarray, up) -> None:
        """Move the tracers with step ``k`` (new fill ``fill``, z, y, x; ``up`` after it) and record them."""
        start = time.perf_counter()
        moved = np.asarray(self.motion.move(self.cell, self.offset, fill, up=np.asarray(up, dtype=float)), dtype=bool)
        self.record(k, fill, up, moved)
        self.seconds += time.perf_counter() - start

    def dataset_part(self) -> dict:
        """The tracer variables of the run dataset (:func:`granlab.dataset.tracer_variables`)."""
        from ..dataset import tracer_variables

        part = tracer_variables(self.position, self.surface, self.layer, self.steps_per_revolution, self.config)
        part["attrs"]["tracer_seconds"] = self.seconds
        return part


def tracer_run(scene, run, species=None) -> TracerRun | None:
    """The tracers of ``scene``'s run, None when the scene declares none.

    With the run's ``species`` (a :class:`granlab.mixing.run.SpeciesRun`, which the time
    loop advances first), the tracers ride its field's layer instead of one of their own.
    """
    if getattr(scene, "tracers", None) is None:
        return None
    if species is not None and species.field.layer == "stratified":
        from .motion import SharedMotion

        return TracerRun(scene, run, SharedMotion(species.field))
    return TracerRun(scene, run)


__all__ = ["TracerSpec", "TracerError", "TracerRun", "tracer_motion", "tracer_run", "seed",
           "seed_points", "seed_random", "at_surface", "visit_starts", "return_intervals", "time_fraction",
           "open_cell_centres", "FULL_TOLERANCE", "MAX_TRACERS"]
