"""Periodic-regime diagnostics of a run: pure functions over a run dataset (:mod:`granlab.dataset`).

For one run :func:`diagnose` measures

- the **period** ``T``: the schedule's own (``period`` of the schedule rebuilt from the
  dataset's ``scene_config``), or, when the schedule has none or cannot be rebuilt, one
  detected from the fill snapshots (:func:`detect_period`: the lag that minimises the
  distance between snapshots that lag apart);
- the **distance between states one period apart**, ``d(t) = sum |fill(t) - fill(t - T)|
  h^3 / V`` with ``V`` the material volume, at every snapshot ``t`` whose ``t - T`` is a
  snapshot too;
- **when the run became periodic**: the first time ``t*`` after which ``d`` stays below
  the tolerance to the end of the run, the stretch below it covering at least one whole
  period (otherwise "not periodic within this run").  The state at ``t* - T`` is then
  repeated one period later, so the run is periodic from ``t* - T`` on: "periodic after
  ``k`` revolutions" with ``k = ceil((t* - T) / 2 pi)``.
- **when the run became steady**: a run whose free surface stands still in the lab frame
  (a drum turned about its own axis) is told by the same ``t*``, with no whole period
  below the tolerance needed: it is **steady** from ``t* - T`` when, besides ``d(t*) <
  d_tol``, every snapshot from ``t* - T`` to the end has the lab-frame surface of the last
  one, to within the same mean displacement (:func:`lab_surface_distance` below
  ``TOLERANCE_CELLS`` cells, :func:`steady_from`).  A step depends only on the fill and the
  orientation, so the state at ``t*``, equal to the one a period earlier, repeats every
  period from there on; the surface standing still over that whole first period is what
  the stretch of a whole period below the tolerance checks otherwise.  "steady after ``k``
  revolutions", ``k`` as above; a steady run is periodic too.  The whole-period rule alone
  needs two periods after the onset, and a drum turned for two revolutions is not
  periodic by it although ``d`` ~ 1e-11 from 1.25 revolutions on.

  **The tolerance** is stated as a mean displacement of the free surface:
  ``d_tol = delta h A / V`` with ``A`` the free-surface area, ``h`` the cell side and
  ``delta = 0.01`` (:data:`TOLERANCE_CELLS`): two states count as equal when the material
  that differs between them would cover the free surface ``delta`` cells thick.  One
  hundredth of a cell is the solvers' own accuracy in surface position (alg2's
  complementarity tolerance is 0.01 cell lengths): a smaller ``delta`` would measure
  solver noise, a larger one would call a still-moving surface periodic.  Measured on the
  paper's pyramid at n = 12 (24 steps a revolution) the periodic regime has ``d`` ~ 2e-6
  to 3e-5 against ``d_tol`` = 3e-3, and the transient 0.06 to 0.45.

- over the **phase of the last period**, per snapshot: the inclination of the best-fit
  plane of the free surface (lab frame), its **curvature** ``kappa`` (:func:`fit_quadric`),
  and whether the surface narrows or widens downhill (:func:`downhill_narrowing`, the proxy
  for converging or diverging flow by which the paper's rule "convex where the flow
  converges, concave where it diverges" is checked phase by phase, :func:`paper_rule`);
  per step: material volume, potential energy, dissipation, solver iterations and wall
  time.

**Curvature sign convention: the paper's.**  A surface is *convex* where its height
function is convex (a bowl seen from above) and *concave* where it is a hump.  The
curvature reported is ``kappa = -(1/2) div n`` with ``n`` the unit normal pointing *out of
the material* (upward), i.e. the mean curvature measured with the normal pointing into the
material: **kappa > 0 is convex** (a bowl), **kappa < 0 is concave** (a hump, the top of a
ball).  For a height ``z = h(x, y)``, ``kappa = (1/2) div(grad h / sqrt(1 + |grad h|^2))``.
This is the sign in which the paper's rule holds on a flowing surface: there ``|grad h| =
gamma`` everywhere, so ``Hess(h) grad h = 0`` and the Hessian of ``h`` is ``(Delta h) t t^T``
(``t`` the unit vector across the slope); ``kappa = Delta h / (2 sqrt(1 + gamma^2))``, and
the lines of steepest descent, along ``s = -grad h / gamma``, have ``div s = -Delta h /
gamma``: they converge (``div s < 0``) exactly where ``kappa > 0``.  It is measured by
fitting, in the frame of the best-fit plane (``w`` along its upward normal, ``u, v`` in it),
the quadric ``w = a + b u + c v + (1/2) [u v] A [u v]^T``; then ``kappa = trace(A) / 2`` and
the principal curvatures (same sign) are the eigenvalues of ``A``.  A paraboloid ``z =
(k/2)(x^2 + y^2)`` (a bowl for k > 0) has ``kappa = k`` (tested).

Surface points are the interpolated crossings of ``fill / open_fraction = 1/2``
(:func:`granlab.surface.surface_points`), at least :data:`WALL_MARGIN` cells from a wall
(where the surface bends to meet it), moved to the lab frame by the snapshot's
orientation about the rotation axis's ``origin``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field

import numpy as np
import xarray as xr

from .geometry import Grid
from .surface import fit_plane, surface_points

TWO_PI = 2.0 * math.pi

#: the periodicity tolerance as a mean displacement of the free surface, in cells (see the module doc)
TOLERANCE_CELLS = 0.01

#: surface points closer than this many cells to a wall are left out of the plane and quadric fits
WALL_MARGIN = 1.5

#: |downhill_narrowing| below this counts as neither converging nor diverging
NARROWING_MIN = 0.05

#: fewest surface points a fit needs; with fewer the wall margin is dropped (tiny grids)
MIN_POINTS = 12


# -- the run's geometry --------------------------------------------------------------


def scene_config(ds: xr.Dataset) -> dict:
    """The resolved scene the run was made from (the ``scene_config`` attribute), as a dict."""
    return json.loads(ds.attrs["scene_config"])


def grid_of(ds: xr.Dataset) -> Grid:
    """The container-frame grid of the run (origin, cell side, shape)."""
    nz, ny, nx = ds.open_fraction.shape
    return Grid(tuple(float(v) for v in np.asarray(ds.attrs["grid_origin"]).ravel()), float(ds.attrs["grid_h"]),
                (nz, ny, nx))


def rotation_origin(ds: xr.Dataset) -> np.ndarray:
    """The point of the rotation axis (container frame) about which the container turns in the lab."""
    rot = scene_config(ds).get("rotation", {})
    return np.asarray(rot.get("origin", (0.0, 0.0, 0.0)), dtype=float)


def frame_orientations(ds: xr.Dataset) -> np.ndarray:
    """(frames, 3, 3) container-to-lab rotations of the snapshots."""
    return np.asarray(ds.orientation.values)[np.asarray(ds.frame.values)]


def to_lab(points: np.ndarray, orientation: np.ndarray, origin) -> np.ndarray:
    """Container-frame points (m, 3) in the lab frame: ``R (p - origin)``."""
    return (np.asarray(points) - np.asarray(origin)) @ np.asarray(orientation).T


# -- period --------------------------------------------------------------------------


def schedule_period(ds: xr.Dataset) -> float | None:
    """The period of the run's schedule, rebuilt from ``scene_config``; None when it has none or cannot be rebuilt.

    A schedule from a plugin that is not installed here cannot be rebuilt: the period is
    then detected from the data instead (:func:`run_period`).
    """
    from .plugins import registry

    rot = dict(scene_config(ds).get("rotation", {}))
    try:
        spec = registry().schedule(rot.get("kind", "fixed_axis"))
        schedule = spec.factory(**{p.name: p.value_for(rot[p.name]) for p in spec.parameters if p.name in rot})
        period = schedule.period
    except Exception:  # noqa: BLE001 - any failure to rebuild means: detect it from the data
        return None
    return None if period is None else float(period)


def _frame_index(ds: xr.Dataset) -> dict[int, int]:
    return {int(s): i for i, s in enumerate(ds.frame.values)}


def _pair_distance(ds: xr.Dataset, lag_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, times, d) for every snapshot whose step minus ``lag_steps`` is a snapshot too."""
    index = _frame_index(ds)
    steps = np.asarray(ds.frame.values, dtype=int)
    h3 = float(ds.attrs["grid_h"]) ** 3
    volume = np.asarray(ds.material_volume.values)
    fill = ds.fill
    out_steps, out_d = [], []
    for i, s in enumerate(steps):
        j = index.get(int(s) - lag_steps)
        if j is None or lag_steps <= 0:
            continue
        v = volume[s]
        diff = float(np.abs(fill[i].values - fill[j].values).sum()) * h3
        out_steps.append(int(s))
        out_d.append(diff / v if v > 0 else 0.0)
    out_steps = np.asarray(out_steps, dtype=int)
    times = np.asarray(ds.time.values)[out_steps] if len(out_steps) else np.zeros(0)
    return out_steps, times, np.asarray(out_d, dtype=float)


def detect_period(ds: xr.Dataset, tolerance: float | None = None) -> float | None:
    """The period seen in the fill snapshots: the smallest snapshot lag whose distance is near the least.

    For every lag ``L`` (in steps, a difference of snapshot steps up to half the run) the
    score is the mean of ``d`` over the pairs in the second half of the run; the period
    is the smallest lag whose score is within 1.5 times the least score, or below a
    tenth of ``tolerance`` (solver noise); None when the run is too short for two lags.
    """
    steps = np.asarray(ds.frame.values, dtype=int)
    if len(steps) < 3:
        return None
    n_steps = int(steps[-1])
    lags = sorted({int(b - a) for a in steps for b in steps if 0 < b - a <= n_steps // 2})
    half = n_steps / 2
    scores = {}
    for lag in lags:
        s, _, d = _pair_distance(ds, lag)
        late = d[s >= half]
        if len(late):
            scores[lag] = float(np.mean(late))
    if not scores:
        return None
    best = min(scores.values())
    floor = max(1.5 * best, 0.1 * tolerance if tolerance else 0.0)
    lag = min(L for L, score in scores.items() if score <= floor)
    return lag * TWO_PI / int(ds.attrs["steps_per_revolution"])


# -- surface area and the tolerance ----------------------------------------------------


def free_surface_area(fill, open_frac, h: float) -> float:
    """Area of the free surface (m^2) by the coarea formula: ``sum |grad(fill/open)| h^3`` over open cells.

    Differences are taken only between open cells (a wall is no surface), one-sided where
    a neighbour is closed.
    """
    fill = np.asarray(fill, dtype=float)
    open_frac = np.asarray(open_frac, dtype=float)
    is_open = open_frac > 1e-6
    ratio = np.where(is_open, fill / np.where(is_open, open_frac, 1.0), 0.0)
    grad2 = np.zeros_like(ratio)
    for axis in range(3):
        fwd = np.zeros_like(ratio)
        both = np.zeros_like(is_open)
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        diff = ratio[tuple(b)] - ratio[tuple(a)]
        ok = is_open[tuple(a)] & is_open[tuple(b)]
        # each face's difference is shared by its two cells: half to each keeps the coarea sum exact for a step
        fwd[tuple(a)] += np.where(ok, diff, 0.0) / 2
        fwd[tuple(b)] += np.where(ok, diff, 0.0) / 2
        both[tuple(a)] |= ok
        grad2 += fwd**2
    return float(np.sqrt(grad2).sum()) * h**2


def distance_tolerance(fill, open_frac, h: float, volume: float, cells: float = TOLERANCE_CELLS) -> float:
    """``d_tol = cells h A / V``: the distance of a state whose free surface is displaced ``cells`` cells on average."""
    if volume <= 0:
        return math.inf
    return cells * h * free_surface_area(fill, open_frac, h) / volume


# -- plane and quadric fits --------------------------------------------------------------


@dataclass
class QuadricFit:
    """A free surface fitted by a plane and by a quadric over that plane (lab frame, lengths in m)."""

    inclination_deg: float  # angle of the best-fit plane to the horizontal
    plane_rms: float  # RMS distance of the points from the plane
    normal: np.ndarray  # the plane's unit upward normal
    curvature: float  # kappa = trace(A) / 2: > 0 convex (a bowl, flow converges), < 0 concave (a hump); 1/m
    principal_curvatures: tuple[float, float]  # eigenvalues of A, largest first (> 0 bowl-like); 1/m
    quadric_rms: float  # RMS residual of the quadric
    count: int


def fit_quadric(points_lab: np.ndarray) -> QuadricFit:
    """Best-fit plane of lab-frame points, then the quadric ``w = a + b u + c v + (1/2) x^T A x`` over it.

    ``(u, v, w)`` are coordinates in the plane's frame, ``w`` along its upward normal, from
    the points' centroid.  Curvature ``kappa = trace(A) / 2``, in the paper's sign: positive
    for a bowl (convex), negative for a hump (concave); see the module doc.
    """
    pts = np.asarray(points_lab, dtype=float)
    plane = fit_plane(pts)
    nan = QuadricFit(plane.inclination_deg, plane.rms, plane.normal, math.nan, (math.nan, math.nan), math.nan,
                     len(pts))
    if len(pts) < 6 or not np.isfinite(plane.inclination_deg):
        return nan
    n = plane.normal
    e1 = np.cross(n, [0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    rel = pts - pts.mean(axis=0)
    u, v, w = rel @ e1, rel @ e2, rel @ n
    design = np.stack([np.ones_like(u), u, v, 0.5 * u * u, u * v, 0.5 * v * v], axis=1)
    coef, *_ = np.linalg.lstsq(design, w, rcond=None)
    if np.linalg.matrix_rank(design) < 6:
        return nan
    A = np.array([[coef[3], coef[4]], [coef[4], coef[5]]])
    k = np.sort(np.linalg.eigvalsh(A))[::-1]
    resid = w - design @ coef
    return QuadricFit(plane.inclination_deg, plane.rms, n, float(np.trace(A) / 2), (float(k[0]), float(k[1])),
                      float(np.sqrt(np.mean(resid**2))), len(pts))


def downhill_narrowing(points_lab: np.ndarray) -> float:
    """How much the free surface narrows downhill: ``(w_up - w_down) / (w_up + w_down)``, in [-1, 1].

    ``w_up`` and ``w_down`` are the surface's extents across the slope (2nd to 98th
    percentile) in its uphill and downhill thirds (along the line of steepest descent of
    the best-fit plane).  Material flows down that line, so a surface that narrows
    downhill (> 0) makes the flow converge, one that widens (< 0) makes it diverge: the
    proxy by which the report checks the paper's "convex where the flow converges,
    concave where it diverges".  NaN for a level surface or too few points.
    """
    pts = np.asarray(points_lab, dtype=float)
    if len(pts) < 9:
        return math.nan
    n = fit_plane(pts).normal
    down = -(np.array([0.0, 0.0, 1.0]) - n[2] * n)
    norm = float(np.linalg.norm(down))
    if not np.isfinite(norm) or norm < math.sin(math.radians(1.0)):
        return math.nan
    down /= norm
    across = np.cross(n, down)
    s = pts @ down
    w = pts @ across
    lo, hi = np.quantile(s, [1 / 3, 2 / 3])
    up_w, down_w = w[s <= lo], w[s >= hi]
    if len(up_w) < 3 or len(down_w) < 3:
        return math.nan
    wu = float(np.percentile(up_w, 98) - np.percentile(up_w, 2))
    wd = float(np.percentile(down_w, 98) - np.percentile(down_w, 2))
    return (wu - wd) / (wu + wd) if wu + wd > 0 else math.nan


def snapshot_surface(ds: xr.Dataset, index: int, wall_margin: float = WALL_MARGIN) -> np.ndarray:
    """Lab-frame free-surface points of snapshot ``index`` (at least ``wall_margin`` cells from a wall if enough)."""
    grid = grid_of(ds)
    fill = ds.fill[index].values
    open_frac = ds.open_fraction.values
    pts = surface_points(fill, open_frac, grid, wall_margin)
    if len(pts) < MIN_POINTS:
        pts = surface_points(fill, open_frac, grid, 0.0)
    if len(pts) < 3:  # a surface exactly through cell centres: see granlab.surface.surface_normal
        pts = surface_points(fill * (1 - 1e-9), open_frac, grid, 0.0)
    R = frame_orientations(ds)[index]
    return to_lab(pts, R, rotation_origin(ds))


def surface_series(ds: xr.Dataset, wall_margin: float = WALL_MARGIN) -> xr.Dataset:
    """The free surface's shape at every snapshot of a run, as a dataset over ``frame``.

    :func:`diagnose` measures the surface over the last period only; this is the same fit
    (:func:`snapshot_surface`, then :func:`fit_quadric`: lab frame, lengths in m) at each
    snapshot, the initial one included: ``inclination_deg`` (the best-fit plane's angle to
    the horizontal), ``plane_rms`` (m), ``curvature`` (kappa, 1/m, > 0 convex),
    ``principal_curvature_1`` and ``_2`` (1/m, the larger first), ``surface_points`` (how
    many points were fitted), with the coordinate ``frame_time`` (rad).
    """
    count = int(ds.sizes["frame"])
    fits = [fit_quadric(snapshot_surface(ds, i, wall_margin)) for i in range(count)]
    frame = ds.frame.values

    def series(values, units, doc):
        return xr.DataArray(np.asarray(values, dtype=float), dims=("frame",), attrs={"units": units, "long_name": doc})

    out = xr.Dataset(
        {
            "inclination_deg": series([f.inclination_deg for f in fits], "degree", "inclination of the best-fit plane"),
            "plane_rms": series([f.plane_rms for f in fits], "m", "RMS distance of the surface from that plane"),
            "curvature": series([f.curvature for f in fits], "1/m", "kappa = trace(A) / 2, > 0 convex"),
            "principal_curvature_1": series([f.principal_curvatures[0] for f in fits], "1/m", "larger principal curvature"),
            "principal_curvature_2": series([f.principal_curvatures[1] for f in fits], "1/m", "smaller principal curvature"),
            "surface_points": xr.DataArray(np.array([f.count for f in fits]), dims=("frame",)),
        },
        coords={"frame": frame, "frame_time": ("frame", np.asarray(ds.frame_time.values, dtype=float))},
    )
    return out


# -- the whole run ---------------------------------------------------------------------


@dataclass
class Periodicity:
    """Whether and when a run became periodic."""

    period: float | None  # rad
    period_source: str  # "schedule", "detected", or "none"
    lag_steps: int | None
    times: np.ndarray  # snapshot times t at which d(t) is measured, rad
    distance: np.ndarray  # d(t)
    tolerance: float  # d_tol
    tolerance_cells: float
    periodic_from: float | None  # rad: the state repeats from here on
    periodic_after_revolutions: int | None
    verdict: str
    steady: bool = False  # from periodic_from on the lab-frame surface stands still


@dataclass
class PhaseSeries:
    """Diagnostics over the phase of the last period: per snapshot and per step."""

    start: float  # time at phase 0, rad
    length: float  # the period (or one revolution when there is none), rad
    # per snapshot
    frame_index: np.ndarray
    frame_time: np.ndarray
    frame_phase: np.ndarray  # rad, in (0, length]
    inclination_deg: np.ndarray
    plane_rms: np.ndarray  # m
    curvature: np.ndarray  # kappa, 1/m: > 0 convex (bowl), < 0 concave (hump)
    principal_curvature_1: np.ndarray  # the larger principal curvature, same sign convention
    principal_curvature_2: np.ndarray
    surface_points: np.ndarray
    narrowing: np.ndarray  # downhill_narrowing of the whole surface (walls included): > 0 the flow converges
    # per step
    step_time: np.ndarray
    step_phase: np.ndarray
    material_volume: np.ndarray
    potential_energy: np.ndarray
    dissipation: np.ndarray
    solver_iterations: np.ndarray
    wall_seconds: np.ndarray


@dataclass
class RunDiagnostics:
    """Everything :func:`diagnose` measures of one run; :meth:`summary` is its JSON-ready digest."""

    periodicity: Periodicity
    phase: PhaseSeries
    scalars: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """Scalars plus the series, as plain JSON values (NaN becomes None)."""
        p = self.periodicity
        out = {
            **self.scalars,
            "distance_series": {"time": _floats(p.times), "d": _floats(p.distance)},
            "phase_series": {k: _floats(v) for k, v in asdict(self.phase).items()
                             if isinstance(v, np.ndarray) and k.startswith(("frame_", "inclination", "plane",
                                                                           "curvature", "principal", "surface",
                                                                           "narrowing"))},
        }
        return out


def _floats(a) -> list:
    return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, dtype=float).ravel()]


def periodicity(ds: xr.Dataset, tolerance_cells: float = TOLERANCE_CELLS) -> Periodicity:
    """The period, d(t), and when the run became periodic (see the module doc for the rule and the tolerance)."""
    spr = int(ds.attrs["steps_per_revolution"])
    dt = TWO_PI / spr
    last = int(ds.frame.values[-1])
    volume = float(ds.material_volume.values[last])
    tol = distance_tolerance(ds.fill[-1].values, ds.open_fraction.values, float(ds.attrs["grid_h"]), volume,
                             tolerance_cells)
    period, source = schedule_period(ds), "schedule"
    if period is None:
        period, source = detect_period(ds, tol), "detected"
        if period is None:
            source = "none"
    empty = np.zeros(0)
    if period is None:
        return Periodicity(None, source, None, empty, empty, tol, tolerance_cells, None, None,
                           "no period: the schedule has none and the run is too short to detect one")
    lag = period / dt
    if abs(lag - round(lag)) > 1e-6 * max(1.0, lag):
        return Periodicity(period, source, None, empty, empty, tol, tolerance_cells, None, None,
                           f"the period ({period / TWO_PI:.6g} rev) is not a whole number of steps: d not measured")
    lag = int(round(lag))
    steps, times, d = _pair_distance(ds, lag)
    if len(d) == 0:
        verdict = (f"not periodic within this run: it is shorter than two periods, or no two snapshots are one "
                   f"period ({period / TWO_PI:.6g} rev) apart")
        return Periodicity(period, source, lag, times, d, tol, tolerance_cells, None, None, verdict)
    above = np.nonzero(d >= tol)[0]
    first_below = 0 if len(above) == 0 else int(above[-1]) + 1
    if first_below < len(d):
        t_star = float(times[first_below])
        t_from = t_star - period
        k = max(0, math.ceil(t_from / TWO_PI - 1e-9))
        revolutions = f"{k} revolution{'s' if k != 1 else ''}"
        if steady_from(ds, t_from, tolerance_cells):
            verdict = (f"steady after {revolutions} (d < {tol:.2g} from t = {t_star / TWO_PI:.3g} rev on, the "
                       f"lab-frame surface unchanged from t = {t_from / TWO_PI:.3g} rev)")
            return Periodicity(period, source, lag, times, d, tol, tolerance_cells, t_from, k, verdict, True)
        if times[-1] - t_star >= period - 0.5 * dt:
            verdict = f"periodic after {revolutions} (d < {tol:.2g} from t = {t_star / TWO_PI:.3g} rev on)"
            return Periodicity(period, source, lag, times, d, tol, tolerance_cells, t_from, k, verdict)
    verdict = (f"not periodic within this run (d = {d[-1]:.2g} at the end, tolerance {tol:.2g}; d must stay below "
               f"it for a whole period)")
    return Periodicity(period, source, lag, times, d, tol, tolerance_cells, None, None, verdict)


def lab_surface_distance(reference: np.ndarray, other: np.ndarray) -> float:
    """Mean distance (m) between two lab-frame free surfaces, each given by its points, over the first one.

    Each surface is taken as its best-fit quadric over the best-fit plane of ``reference``
    (the fit of :func:`fit_quadric`, in one frame for both): the distance is the mean, over
    the points of ``reference``, of how far apart the two quadrics are along that plane's
    normal.  Fitted surfaces rather than the points themselves, which sample a surface
    standing still in the lab at other places as the grid turns under it.  Infinite when
    either surface has too few points for a quadric.
    """
    ref = np.asarray(reference, dtype=float)
    oth = np.asarray(other, dtype=float)
    if len(ref) < 6 or len(oth) < 6:
        return math.inf
    plane = fit_plane(ref)
    if not np.isfinite(plane.inclination_deg):
        return math.inf
    n = plane.normal
    e1 = np.cross(n, [0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    centre = ref.mean(axis=0)

    def quadric(pts):
        rel = pts - centre
        u, v = rel @ e1, rel @ e2
        design = np.stack([np.ones_like(u), u, v, 0.5 * u * u, u * v, 0.5 * v * v], axis=1)
        coef, _, rank, _ = np.linalg.lstsq(design, rel @ n, rcond=None)
        return design, coef, rank

    design, a, rank_a = quadric(ref)
    _, b, rank_b = quadric(oth)
    if rank_a < 6 or rank_b < 6:
        return math.inf
    return float(np.mean(np.abs(design @ (a - b))))


def steady_from(ds: xr.Dataset, t_from: float, tolerance_cells: float = TOLERANCE_CELLS) -> bool:
    """Whether every snapshot from ``t_from`` (rad) to the end has the lab-frame free surface of the last one.

    To within a mean distance (:func:`lab_surface_distance`) of ``tolerance_cells`` cells;
    the snapshots are compared from the end backwards, so a surface that moves is told at
    its first snapshot back.  False when fewer than two snapshots are that late.
    """
    frame_time = np.asarray(ds.frame_time.values)
    late = np.nonzero(frame_time >= t_from - 1e-9 * max(1.0, abs(t_from)))[0]
    if len(late) < 2:
        return False
    limit = tolerance_cells * float(ds.attrs["grid_h"])
    last = snapshot_surface(ds, int(late[-1]))
    return all(lab_surface_distance(last, snapshot_surface(ds, int(i))) < limit for i in late[-2::-1])


def phase_series(ds: xr.Dataset, length: float | None, wall_margin: float = WALL_MARGIN) -> PhaseSeries:
    """Per-snapshot surface shape and per-step series over the last ``length`` of the run (one revolution if None)."""
    length = TWO_PI if length is None else float(length)
    t = np.asarray(ds.time.values)
    t_end = float(t[-1])
    start = max(0.0, t_end - length)
    eps = 1e-9 * max(1.0, t_end)
    frame_time = np.asarray(ds.frame_time.values)
    idx = np.nonzero(frame_time > start + eps)[0] if t_end > start else np.arange(len(frame_time))[-1:]
    fits = [fit_quadric(snapshot_surface(ds, int(i), wall_margin)) for i in idx]
    narrowing = [downhill_narrowing(snapshot_surface(ds, int(i), 0.0)) for i in idx]
    step = np.nonzero(t > start + eps)[0] if t_end > start else np.arange(len(t))
    return PhaseSeries(
        start=start, length=length,
        frame_index=idx, frame_time=frame_time[idx], frame_phase=frame_time[idx] - start,
        inclination_deg=np.array([f.inclination_deg for f in fits]),
        plane_rms=np.array([f.plane_rms for f in fits]),
        curvature=np.array([f.curvature for f in fits]),
        principal_curvature_1=np.array([f.principal_curvatures[0] for f in fits]),
        principal_curvature_2=np.array([f.principal_curvatures[1] for f in fits]),
        surface_points=np.array([f.count for f in fits]),
        narrowing=np.array(narrowing, dtype=float),
        step_time=t[step], step_phase=t[step] - start,
        material_volume=np.asarray(ds.material_volume.values)[step],
        potential_energy=np.asarray(ds.potential_energy.values)[step],
        dissipation=np.asarray(ds.dissipation.values)[step],
        solver_iterations=np.asarray(ds.solver_iterations.values)[step],
        wall_seconds=np.asarray(ds.wall_seconds.values)[step],
    )


def curvature_word(kappa: float, scale: float) -> str:
    """"convex", "concave" or "flat" for a curvature ``kappa`` (1/m) against a container size ``scale`` (m).

    The paper's words: convex for ``kappa > 0`` (a bowl, where the flow converges), concave
    for ``kappa < 0`` (a hump); flat when ``|kappa| scale < 0.05`` (a radius of curvature
    over 20 container sizes); "unknown" for NaN.
    """
    if not np.isfinite(kappa):
        return "unknown"
    if abs(kappa) * scale < 0.05:
        return "flat"
    return "convex" if kappa > 0 else "concave"


def paper_rule(words, narrowing) -> tuple[int, int]:
    """The paper's rule, "convex where the flow converges, concave where it diverges", phase by phase.

    ``words`` are the snapshots' words from :func:`curvature_word`, ``narrowing`` their
    :func:`downhill_narrowing` (> 0: the flow converges).  Returns ``(judged, agree)``: how many phases
    are curved (convex or concave) with a clear narrowing or widening (``|narrowing| >=
    NARROWING_MIN``), and how many of those are convex and converging or concave and diverging.
    """
    judged = [(w, q) for w, q in zip(words, narrowing)
              if w in ("convex", "concave") and np.isfinite(q) and abs(q) >= NARROWING_MIN]
    return len(judged), int(sum((w == "convex") == (q > 0) for w, q in judged))


def diagnose(ds: xr.Dataset, tolerance_cells: float = TOLERANCE_CELLS, wall_margin: float = WALL_MARGIN) -> RunDiagnostics:
    """All diagnostics of one run dataset (see the module doc)."""
    per = periodicity(ds, tolerance_cells)
    phase = phase_series(ds, per.period, wall_margin)
    volume = np.asarray(ds.material_volume.values)
    iters = np.asarray(ds.solver_iterations.values)[1:]
    wall = np.asarray(ds.wall_seconds.values)[1:]
    spr = int(ds.attrs["steps_per_revolution"])
    grid = grid_of(ds)
    scale = grid.h * max(grid.shape)
    kappa = phase.curvature
    finite = np.isfinite(kappa)
    words = [curvature_word(x, scale) for x in kappa]
    judged, agree = paper_rule(words, phase.narrowing)
    s = {
        "period": per.period,
        "period_revolutions": None if per.period is None else per.period / TWO_PI,
        "period_source": per.period_source,
        "distance_tolerance": per.tolerance,
        "tolerance_cells": per.tolerance_cells,
        "distance_last": float(per.distance[-1]) if len(per.distance) else None,
        "distance_max_late": float(per.distance[per.times >= per.periodic_from + per.period - 1e-9].max())
        if per.periodic_from is not None else None,
        "periodic": per.periodic_after_revolutions is not None,
        "periodic_after_revolutions": per.periodic_after_revolutions,
        "periodic_from": per.periodic_from,
        "steady": per.steady,
        "verdict": per.verdict,
        "revolutions": float(ds.time.values[-1]) / TWO_PI,
        "steps": int(len(ds.time) - 1),
        "steps_per_revolution": spr,
        "grid_n": int(max(grid.shape)),
        "length_scale": scale,
        "phase_start": phase.start,
        "phase_length": phase.length,
        "phase_snapshots": int(len(phase.frame_index)),
        "inclination_mean_deg": _nanstat(np.nanmean, phase.inclination_deg),
        "inclination_min_deg": _nanstat(np.nanmin, phase.inclination_deg),
        "inclination_max_deg": _nanstat(np.nanmax, phase.inclination_deg),
        "curvature_mean": _nanstat(np.nanmean, kappa),
        "curvature_min": _nanstat(np.nanmin, kappa),
        "curvature_max": _nanstat(np.nanmax, kappa),
        "convex_phases": int(sum(w == "convex" for w in words)),
        "concave_phases": int(sum(w == "concave" for w in words)),
        "flat_phases": int(sum(w == "flat" for w in words)),
        "curvature_fits": int(finite.sum()),
        "paper_rule_phases": judged,
        "paper_rule_agree": agree,
        "material_volume": float(volume[-1]),
        "mass_drift": float(np.abs(volume - volume[0]).max() / volume[0]) if volume[0] > 0 else 0.0,
        "potential_energy_mean": float(phase.potential_energy.mean()) if len(phase.potential_energy) else None,
        "dissipation_per_period": float(phase.dissipation.sum()),
        "solver_iterations_total": int(iters.sum()),
        "solver_iterations_mean": float(iters.mean()) if len(iters) else 0.0,
        "solver_iterations_max": int(iters.max()) if len(iters) else 0,
        "solver_unconverged_steps": int((~np.asarray(ds.solver_converged.values, dtype=bool)).sum()),
        "wall_seconds_total": float(wall.sum()),
        "wall_seconds_per_step": float(wall.mean()) if len(wall) else 0.0,
        "solver": str(ds.attrs.get("solver", "")),
    }
    return RunDiagnostics(per, phase, s)


def _nanstat(fn, a):
    a = np.asarray(a, dtype=float)
    return float(fn(a)) if np.isfinite(a).any() else None


# -- sweeps ----------------------------------------------------------------------------


def dotted(config: dict, key: str):
    """``config["a"]["b"]`` for ``key = "a.b"`` (None when absent)."""
    node = config
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


#: the scalar diagnostics a sweep is tabulated and plotted by
SWEEP_COLUMNS = (
    "periodic_after_revolutions", "distance_last", "inclination_mean_deg", "curvature_mean",
    "dissipation_per_period", "potential_energy_mean", "mass_drift", "solver_iterations_mean",
    "wall_seconds_per_step",
)


def sweep_table(rows: list[dict], sweep_keys: list[str], columns=SWEEP_COLUMNS) -> list[dict]:
    """One row per run: its swept values (by dotted key, from ``row["config"]``) and the chosen scalars."""
    table = []
    for row in rows:
        entry = {k: dotted(row.get("config", {}), k) for k in sweep_keys}
        entry.update({c: row.get("diagnostics", {}).get(c) for c in columns})
        table.append(entry)
    return table


__all__ = [
    "TOLERANCE_CELLS", "WALL_MARGIN", "QuadricFit", "Periodicity", "PhaseSeries", "RunDiagnostics",
    "diagnose", "periodicity", "downhill_narrowing", "phase_series", "fit_quadric", "schedule_period", "detect_period",
    "free_surface_area", "distance_tolerance", "snapshot_surface", "lab_surface_distance", "steady_from", "to_lab", "grid_of", "rotation_origin",
    "frame_orientations", "scene_config", "curvature_word", "paper_rule", "sweep_table", "dotted", "SWEEP_COLUMNS",
]
