"""The exact results of ``docs/physics.md`` ("Exact results the code reproduces"), as measurements for any solver.

Each function runs one exact case with a named solver and returns plain numbers (angles in
degrees, distances in cells, relative mass drift), so the tests assert on them and the
verification study prints them.  They drive a solver directly, step by step, because
some cases need gravity sequences no rotation schedule gives (turned once, then held).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .containers import Box, Container, Cylinder, Pyramid, Sphere
from .geometry import Grid, open_fraction, settled_fill
from .schedules import FixedAxis, rotation_matrix
from .solvers import solver_class
from .surface import fit_plane, surface_points

#: the free surface is measured more than this many cells from any wall: next to a wall the cut cells' fills do not
#: place the surface as a plane would, and the angle of the fit is what is checked
WALL_MARGIN = 2.5


@dataclass
class Marched:
    """A run's snapshots and per-step series."""

    grid: Grid
    open_frac: np.ndarray
    times: list = field(default_factory=list)
    fills: list = field(default_factory=list)
    orientations: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    dissipation: list = field(default_factory=list)
    moved: list = field(default_factory=list)
    converged: list = field(default_factory=list)
    seconds: list = field(default_factory=list)

    def mass_drift(self) -> float:
        m = [float(f.sum()) for f in self.fills]
        return max(abs(x / m[0] - 1.0) for x in m)

    def inclination(self, index: int) -> tuple[float, float]:
        """(inclination in degrees, RMS distance from the plane in cells) of snapshot ``index``."""
        pts = surface_points(self.fills[index], self.open_frac, self.grid, WALL_MARGIN)
        fit = fit_plane(pts @ self.orientations[index].T)
        return fit.inclination_deg, fit.rms / self.grid.h


def march(container: Container, n: int, gamma: float, fill_fraction: float, orientations, solver="alg2",
          options=None, initial=None) -> Marched:
    """Settle the material at t = 0 and step it through the orientations R_k (container to lab)."""
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, fill_fraction)[0] if initial is None else initial(grid, v)
    cls = solver_class(solver)
    s = cls(grid, v, gamma, container=container, **(options or {}))
    out = Marched(grid, v)
    out.times.append(0.0)
    out.fills.append(fill)
    out.orientations.append(np.eye(3))
    for t, R in orientations:
        start = time.perf_counter()
        r = s.step(fill, R.T @ np.array([0.0, 0.0, 1.0]))
        out.seconds.append(time.perf_counter() - start)
        fill = r.fill
        out.times.append(t)
        out.fills.append(fill)
        out.orientations.append(R)
        out.iterations.append(r.iterations)
        out.dissipation.append(r.dissipation)
        out.moved.append(r.moved)
        out.converged.append(r.converged)
    return out


def rotating(axis, steps_per_revolution: int, revolutions: float):
    """Orientations of a fixed-axis rotation, one per step."""
    schedule = FixedAxis(tuple(axis))
    steps = int(round(revolutions * steps_per_revolution))
    for k in range(1, steps + 1):
        t = 2 * math.pi * k / steps_per_revolution
        yield t, schedule.orientation(t)


@dataclass
class PlaneResult:
    """Worst inclination error and RMS over the snapshots from a quarter revolution on."""

    max_error_deg: float
    max_rms_cells: float
    mass_drift: float
    ms_per_step: float
    unconverged: int


def plane_case(shape: str, n: int, fill_fraction: float, solver="alg2", options=None, gamma=0.7,
               steps_per_revolution=120, revolutions=0.75) -> PlaneResult:
    """Exact result 1: a body of revolution spun about its axis keeps a plane surface at the angle of repose."""
    container = Cylinder(1.0, 1.0) if shape == "cylinder" else Sphere(1.0)
    run = march(container, n, gamma, fill_fraction, rotating((0, 1, 0), steps_per_revolution, revolutions),
                solver, options)
    repose = math.degrees(math.atan(gamma))
    errors, rms = [], []
    for i, t in enumerate(run.times):
        if t >= math.pi / 2 - 1e-12:
            incl, r = run.inclination(i)
            errors.append(abs(incl - repose))
            rms.append(r)
    return PlaneResult(max(errors), max(rms), run.mass_drift(), 1e3 * float(np.mean(run.seconds)),
                       run.converged.count(False))


@dataclass
class TransientResult:
    rigid_error_deg: float  # worst |inclination - rotation angle| before the angle of repose
    early_dissipation_ratio: float  # largest dissipation before repose / mean steady dissipation
    steps_late: int  # steps after the angle of repose before material flows
    mass_drift: float


def transient_case(n: int, solver="alg2", options=None, gamma=0.7, steps_per_revolution=120) -> TransientResult:
    """Exact result 2: from rest the surface turns rigidly until it reaches the angle of repose, then flows."""
    run = march(Cylinder(1.0, 1.0), n, gamma, 0.5, rotating((0, 1, 0), steps_per_revolution, 0.25), solver, options)
    repose = math.atan(gamma)
    rigid, early, late_steps = [], [], None
    for i in range(1, len(run.times)):
        t = run.times[i]
        if t < repose:
            rigid.append(abs(run.inclination(i)[0] - math.degrees(t)))
            early.append(run.dissipation[i - 1])
        elif late_steps is None and run.moved[i - 1] > 1e-3 * float(run.fills[0].sum()):
            late_steps = int(math.floor((t - repose) / (2 * math.pi / steps_per_revolution)))
    steady = float(np.mean([d for t, d in zip(run.times[1:], run.dissipation) if t > repose + 0.2]))
    return TransientResult(max(rigid), max(early) / steady, late_steps if late_steps is not None else 10**6,
                           run.mass_drift())


@dataclass
class CreepResult:
    first_moved_fraction: float
    later_max_change: float
    later_iterations: int
    mass_drift: float


def creep_case(n: int, solver="alg2", options=None, gamma=0.7, tilt_deg=20.0, steps=500) -> CreepResult:
    """Exact result 3a: gravity turned once below the angle of repose, then held: nothing creeps."""
    R = rotation_matrix((0, 1, 0), math.radians(tilt_deg))
    run = march(Cylinder(1.0, 1.0), n, gamma, 0.5, ((math.radians(tilt_deg), R) for _ in range(steps)),
                solver, options)
    material = float(run.fills[0].sum())
    first = float(np.abs(run.fills[1] - run.fills[0]).sum()) / 2 / material
    later = max(float(np.abs(run.fills[i + 1] - run.fills[i]).max()) for i in range(1, steps))
    return CreepResult(first, later, int(sum(run.iterations[1:])), run.mass_drift())


@dataclass
class CliffResult:
    mean_slope_ratio: float  # slope of the line fitted to the sloping column heights / gamma
    max_step_ratio: float  # steepest neighbouring-column slope / gamma (a staircase of cells reaches 1/gamma)
    max_deviation_cells: float  # largest distance of a sloping column's height from that line
    mass_drift: float
    moved_fraction: float


def cliff_case(n: int, solver="alg2", options=None, gamma=0.7, steps=3) -> CliffResult:
    """Exact result 3b: a vertical cliff of material in a box relaxes to slope gamma, mass conserved.

    The box (1 x 0.25 x 0.5) is full for x < 0 and empty beyond, gravity along -z.  Column
    heights (material per column, in cells) along x are averaged over y; the sloping part
    (columns neither full nor empty, one column clear of each end of the slope) is fitted
    by a line whose slope must be gamma.  The 3-D solver's cells end up full or empty, so
    its profile is a staircase whose single steps are 1 cell high: the fitted slope, not
    the steepest step, is the measure for it.
    """
    box = Box(1.0, 0.25, 0.5)

    def half_full(grid, v):
        fill = np.zeros_like(v)
        x = grid.axis("x")
        fill[:, :, x < 0] = v[:, :, x < 0]
        return fill

    run = march(box, n, gamma, 0.0, ((0.0, np.eye(3)) for _ in range(steps)), solver, options, initial=half_full)
    profile = run.fills[-1].sum(axis=0).mean(axis=0)  # column height along x, in cells
    top = run.open_frac.shape[0]
    sloping = np.flatnonzero((profile > 0.5) & (profile < top - 0.5))[1:-1]
    x = sloping.astype(float)
    slope, intercept = np.polyfit(x, profile[sloping], 1)
    deviation = np.abs(profile[sloping] - (slope * x + intercept)).max()
    steps_ = np.abs(np.diff(profile))
    material = float(run.fills[0].sum())
    moved = float(np.abs(run.fills[-1] - run.fills[0]).sum()) / 2 / material
    return CliffResult(float(abs(slope)) / gamma, float(steps_.max()) / gamma, float(deviation), run.mass_drift(), moved)


@dataclass
class SymmetryResult:
    max_asymmetry: float  # largest sum |fill(x,y,z) - fill(-y,-x,z)| / material volume over snapshots
    mass_drift: float


def symmetry_case(n: int, solver="alg2", options=None, gamma=0.7, steps_per_revolution=120,
                  revolutions=0.5, every=5) -> SymmetryResult:
    """Exact result 5: the pyramid about its base diagonal is symmetric under (x, y, z) -> (-y, -x, z)."""
    run = march(Pyramid(1.0, 1.0), n, gamma, 0.5, rotating((1, 1, 0), steps_per_revolution, revolutions),
                solver, options)
    material = float(run.fills[0].sum())
    worst = 0.0
    for f in run.fills[::every] + [run.fills[-1]]:
        mirrored = np.transpose(f, (0, 2, 1))[:, ::-1, ::-1]  # f(-y, -x, z) on the [z, y, x] grid
        worst = max(worst, float(np.abs(f - mirrored).sum()) / material)
    return SymmetryResult(worst, run.mass_drift())


@dataclass
class CurvedResult:
    sideways_fraction: float  # material carried between lab columns / material volume
    largest_column_change: float  # cells
    dissipation: float  # friction work the solver reports, cell units
    energy_released: float  # potential energy given up, cell units (material volume x cells of height)
    mass_drift: float


def lab_column_material(fill: np.ndarray, grid: Grid, R: np.ndarray, per_cell: int = 2, sub: int = 8) -> np.ndarray:
    """Material on each vertical line of the lab frame (cells), sampled ``per_cell`` lines a cell across.

    Trilinear samples of the fill every ``1/sub`` cell along the line: the difference of two
    fields sampled alike is the material that crossed between lab columns, which is what
    friction pays for (a rearrangement inside a column is free).
    """
    from scipy.ndimage import map_coordinates

    reach = grid.h * max(fill.shape) * 0.9
    across = np.arange(-reach, reach + 1e-12, grid.h / per_cell)
    along = np.arange(-reach, reach + 1e-12, grid.h / sub)
    X, Y, Z = np.meshgrid(across, across, along, indexing="ij")
    index = (np.stack([X, Y, Z], -1) @ R - np.asarray(grid.origin)) / grid.h - 0.5  # lab -> container cells
    sampled = map_coordinates(fill, [index[..., 2], index[..., 1], index[..., 0]], order=1, mode="constant")
    return sampled.sum(-1) / sub / per_cell**2


@dataclass(frozen=True)
class _BelowTrough(Container):
    """The part of the unit cube turned by ``tilt_deg`` about (1, 2, 0) below the lab surface z = -0.1 + k x^2 / 2.

    A container only so that ``open_fraction``'s sampling gives the cells' fills.
    """

    tilt_deg: float = 25.0
    k: float = 1.0
    kind = "below_trough"

    def inside(self, x, y, z):
        R = rotation_matrix((1.0, 2.0, 0.0), math.radians(self.tilt_deg))
        lab = np.stack(np.broadcast_arrays(x, y, z), -1) @ R.T
        return Box(1.0, 1.0, 1.0).inside(x, y, z) & (lab[..., 2] < -0.1 + 0.5 * self.k * lab[..., 0] ** 2)

    @property
    def bounds(self):
        return Box(1.0, 1.0, 1.0).bounds


def curved_still_case(n: int, solver="newton", options=None, gamma=0.7, tilt_deg=25.0, ratio=0.9,
                      steps=2) -> CurvedResult:
    """Exact result 3 on a curved surface: a parabolic trough, nowhere steeper than ``ratio`` gamma, stays still.

    A unit cube turned by ``tilt_deg`` about (1, 2, 0) (gravity oblique to every grid axis)
    holds material under ``z = -0.1 + k x^2 / 2`` (lab frame), ``k`` chosen so that the
    slope reaches ``ratio * gamma`` only at the cube's farthest lab x.  Gravity is held
    fixed for ``steps`` steps.  Nothing may cross between lab columns: the fill is sampled
    along lab verticals (``lab_column_material``) before and after.
    """
    cube = Box(1.0, 1.0, 1.0)
    R = rotation_matrix((1.0, 2.0, 0.0), math.radians(tilt_deg))
    reach = float(np.abs(np.array([[sx, sy, sz] for sx in (-.5, .5) for sy in (-.5, .5) for sz in (-.5, .5)]) @ R.T)[:, 0].max())
    k = ratio * gamma / reach

    material = _BelowTrough(tilt_deg, k)

    run = march(cube, n, gamma, 0.0, ((0.0, R) for _ in range(steps)), solver, options,
                initial=lambda grid, v: np.array(open_fraction(material, grid)))
    before = lab_column_material(run.fills[0], run.grid, R)
    after = lab_column_material(run.fills[-1], run.grid, R)
    volume = float(run.fills[0].sum())
    up = R.T @ np.array([0.0, 0.0, 1.0])
    x, y, z = run.grid.centres()
    height = (x * up[0] + y * up[1] + z * up[2]) / run.grid.h
    released = -float(((run.fills[-1] - run.fills[0]) * height).sum())
    return CurvedResult(float(np.abs(after - before).sum()) / 2 / volume, float(np.abs(after - before).max()),
                        float(sum(run.dissipation)), released, run.mass_drift())
