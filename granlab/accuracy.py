"""How far a stored run is from the exact answer: exact result 1 of ``docs/physics.md`` ("Exact results").

A body of revolution spun about its own axis (a cylinder about its axis y, a sphere about
any diameter) keeps a *plane* free surface inclined at exactly the angle of repose
``mu = atan(gamma)``, placed so that the material volume is conserved.  :func:`measure`
puts a run dataset (:mod:`granlab.dataset`) against that answer and returns the numbers a
work-precision study plots (:mod:`granlab.reports.bench`).

**The exact plane, any axis.**  The lab-frame axis ``a`` of a fixed-axis rotation is the
scene's ``rotation.axis`` (``R(t) = Rot(a, t)`` leaves it fixed).  The rotation lifts a
plane surface of unit normal ``n`` at the rate ``r . (n x a)``; that source is linear along
the line of steepest descent ``d`` and antisymmetric about each downhill chord's midpoint
(the container is mirror-symmetric about the plane through its centre normal to ``d``)
exactly when ``a . d = 0``.  So the steady surface has ``n . e_z = cos mu`` and
``a . (n cos mu - e_z) = 0``: with ``n = (sin mu cos phi, sin mu sin phi, cos mu)`` and
``psi`` the axis's elevation, ``cos(phi - phi_a) = tan(psi) tan(mu)``, solvable while
``psi <= 90 deg - mu``.  Of the two roots the rotation picks the one whose uphill side is
the side the container carries up: ``(a x d)_z < 0``.  A horizontal axis gives the plane
that contains it; a tilted one (``rotation.axis = [1, 2, 1]`` of a sphere: not along a
grid axis, 24 degrees out of the horizontal) a plane still at ``mu`` whose downhill
direction is normal to the axis.  Its offset from the container's centre is the one that
holds the run's material: a sphere's cap or a cylinder's circular segment of the volume
fraction ``material_volume / open volume`` (the discrete container's own fraction, so the
open fractions' small volume error does not move the plane).

**The measures** (per snapshot, from the interpolated free-surface points of
:func:`granlab.diagnostics.snapshot_surface` at least ``wall_margin`` = 2.5 cells from a
wall, as :mod:`granlab.verification` measures them, fitted by
:func:`granlab.surface.fit_plane`): the best-fit plane's inclination and its error
``|inclination - mu|`` (degrees), the angle between its normal and the exact plane's
(degrees: also sees a surface turned about the vertical), the RMS distance of the points
from the best-fit plane and from the exact plane (cells).  The run's numbers are the
largest over the snapshots of the **last revolution** (snapshot times ``t > t_end - 2 pi``),
never earlier than a quarter revolution (the surface reaches the angle of repose after
``mu`` radians: 0.1 revolution at gamma = 0.7).

**The cost** is wall seconds per revolution of the solver's steps in that same window: the
mean of the dataset's per-step ``wall_seconds`` there times ``steps_per_revolution``.
Setting up (open fractions, the first step's kernel compilation, the transient) is left
out; ``setup_seconds`` and the whole loop's time are reported beside it.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import brentq

from .diagnostics import grid_of, rotation_origin, snapshot_surface, to_lab
from .surface import fit_plane

TWO_PI = 2.0 * math.pi

#: surface points closer than this many cells to a wall are left out (as in granlab.verification)
WALL_MARGIN = 2.5

#: the earliest snapshot measured, rad: the surface reaches the angle of repose after mu
SETTLE = math.pi / 2

#: the containers with an exact plane, and the axis each must spin about (None: any)
EXACT_CONTAINERS = {"cylinder": (0.0, 1.0, 0.0), "sphere": None}


class AccuracyError(ValueError):
    """The run is not a case with an exact plane (container, schedule or axis), or has nothing to measure."""


@dataclass(frozen=True)
class ExactPlane:
    """The exact steady surface of a body of revolution: unit normal (lab) and offset from the centre."""

    container: str
    radius: float
    length: float | None
    axis: tuple[float, float, float]  # unit, lab frame (= container frame for a fixed axis)
    gamma: float

    @property
    def repose_deg(self) -> float:
        return math.degrees(math.atan(self.gamma))

    def normal(self) -> np.ndarray:
        """The upward unit normal of the exact plane in the lab frame (see the module doc)."""
        return exact_normal(self.axis, self.gamma)

    def offset(self, volume_fraction: float) -> float:
        """Signed distance of the plane from the container's centre along :meth:`normal`, material below."""
        f = min(max(float(volume_fraction), 0.0), 1.0)
        R = self.radius
        if f <= 0.0 or f >= 1.0:
            return -R if f <= 0.0 else R
        if self.container == "sphere":
            cap = lambda c: math.pi * (R + c) ** 2 * (2 * R - c) / 3 / (4 / 3 * math.pi * R**3) - f  # noqa: E731
        else:
            cap = lambda c: (R * R * math.acos(-c / R) + c * math.sqrt(max(R * R - c * c, 0.0))) / (math.pi * R * R) - f  # noqa: E731
        return float(brentq(cap, -R, R, xtol=1e-13 * R))


def exact_normal(axis, gamma: float) -> np.ndarray:
    """Upward unit normal of the plane at ``atan(gamma)`` whose downhill direction is normal to ``axis``.

    Raises :class:`AccuracyError` when the axis is too steep for such a plane (elevation
    above ``90 deg - mu``), where the surface never reaches the angle of repose steadily.
    """
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    mu = math.atan(gamma)
    horizontal = math.hypot(a[0], a[1])
    if horizontal < 1e-12:
        raise AccuracyError("a vertical axis never lifts the surface: no plane at the angle of repose")
    c = a[2] * math.tan(mu) / horizontal
    if abs(c) > 1.0 + 1e-12:
        psi = math.degrees(math.asin(abs(a[2])))
        raise AccuracyError(f"the axis is {psi:.3g} deg out of the horizontal, above 90 - {math.degrees(mu):.4g} deg: "
                            "no steady plane at the angle of repose")
    phi_a = math.atan2(a[1], a[0])
    spread = math.acos(min(1.0, max(-1.0, c)))
    z = np.array([0.0, 0.0, 1.0])
    for phi in (phi_a + spread, phi_a - spread):
        n = np.array([math.sin(mu) * math.cos(phi), math.sin(mu) * math.sin(phi), math.cos(mu)])
        down = n * math.cos(mu) - z  # downhill along the plane
        if np.cross(a, down)[2] < 0:  # the uphill side is the side the rotation carries up
            return n
    return n  # pragma: no cover - gamma = 0 (a level plane): both roots are the same


def exact_plane(config: dict) -> ExactPlane:
    """The exact plane of a resolved scene (``scene_config``); :class:`AccuracyError` when it has none."""
    container = dict(config.get("container", {}))
    rotation = dict(config.get("rotation", {}))
    kind = container.get("kind")
    if kind not in EXACT_CONTAINERS:
        raise AccuracyError(f"container {kind!r} has no exact plane; known: {', '.join(EXACT_CONTAINERS)}")
    if rotation.get("kind", "fixed_axis") != "fixed_axis":
        raise AccuracyError(f"schedule {rotation.get('kind')!r}: the exact plane needs a fixed axis (fixed_axis)")
    axis = np.asarray(rotation.get("axis", (0.0, 1.0, 0.0)), dtype=float)
    axis = axis / np.linalg.norm(axis)
    own = EXACT_CONTAINERS[kind]
    if own is not None and abs(abs(float(axis @ np.asarray(own))) - 1.0) > 1e-9:
        raise AccuracyError(f"a {kind} has an exact plane only spun about its own axis {list(own)}, "
                            f"not {rotation.get('axis')}")
    gamma = float(config.get("material", {}).get("gamma", 0.7))
    plane = ExactPlane(kind, float(container.get("radius", 1.0)),
                       float(container["length"]) if "length" in container else None,
                       tuple(float(v) for v in axis), gamma)
    plane.normal()  # raises for an axis too steep
    return plane


@dataclass
class SnapshotError:
    """One snapshot against the exact plane."""

    time: float  # rad
    inclination_deg: float
    inclination_error_deg: float
    normal_error_deg: float
    rms_fit_cells: float  # RMS distance from the best-fit plane
    rms_exact_cells: float  # RMS distance from the exact plane
    points: int


@dataclass
class PlaneAccuracy:
    """A run against the exact plane: the largest errors over the measured snapshots, and the cost."""

    inclination_error_deg: float
    normal_error_deg: float
    rms_fit_cells: float
    rms_exact_cells: float
    seconds_per_revolution: float  # solver steps of the measured window, per revolution
    setup_seconds: float
    loop_seconds: float
    iterations_per_step: float
    unconverged_steps: int
    mass_drift: float
    window: tuple[float, float]  # rad: the snapshot times measured
    snapshots: list  # SnapshotError per measured snapshot

    def summary(self) -> dict:
        """Plain JSON values (NaN as None)."""
        out = asdict(self)
        out["window"] = [self.window[0] / TWO_PI, self.window[1] / TWO_PI]  # revolutions
        return _jsonable(out)


def _jsonable(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    return v


def measured_frames(ds, settle: float = SETTLE) -> np.ndarray:
    """Indices of the snapshots of the last revolution (and from ``settle`` rad on)."""
    times = np.asarray(ds.frame_time.values, dtype=float)
    t_end = float(ds.time.values[-1])
    start = max(t_end - TWO_PI, settle)
    idx = np.nonzero(times > start + 1e-9 * max(1.0, t_end))[0]
    if not len(idx) and times[-1] >= settle - 1e-12:
        idx = np.array([len(times) - 1])
    return idx


def measure(ds, wall_margin: float = WALL_MARGIN, settle: float = SETTLE) -> PlaneAccuracy:
    """The run dataset ``ds`` against its exact plane (see the module doc); :class:`AccuracyError` if it has none."""
    config = json.loads(ds.attrs["scene_config"])
    plane = exact_plane(config)
    frames = measured_frames(ds, settle)
    if not len(frames):
        raise AccuracyError(f"the run ends at {float(ds.time.values[-1]) / TWO_PI:.3g} revolutions, before the "
                            f"surface settles ({settle / TWO_PI:.3g} rev): nothing to measure")
    grid = grid_of(ds)
    h = grid.h
    n_exact = plane.normal()
    volume = np.asarray(ds.material_volume.values, dtype=float)
    open_volume = float(np.asarray(ds.open_fraction.values).sum()) * h**3
    orientations = np.asarray(ds.orientation.values)
    steps = np.asarray(ds.frame.values, dtype=int)
    origin = rotation_origin(ds)
    snaps = []
    for i in frames:
        step = int(steps[i])
        pts = snapshot_surface(ds, int(i), wall_margin)
        fit = fit_plane(pts)
        centre = to_lab(np.zeros((1, 3)), orientations[step], origin)[0]
        offset = plane.offset(volume[step] / open_volume)
        dist = (pts - centre) @ n_exact - offset if len(pts) else np.zeros(0)
        normal_err = math.degrees(math.acos(min(1.0, abs(float(fit.normal @ n_exact))))) if len(pts) >= 3 else math.nan
        snaps.append(SnapshotError(
            time=float(ds.frame_time.values[i]),
            inclination_deg=fit.inclination_deg,
            inclination_error_deg=abs(fit.inclination_deg - plane.repose_deg),
            normal_error_deg=normal_err,
            rms_fit_cells=fit.rms / h,
            rms_exact_cells=float(np.sqrt(np.mean(dist**2))) / h if len(dist) else math.nan,
            points=int(len(pts)),
        ))
    times = np.asarray(ds.time.values, dtype=float)
    spr = int(ds.attrs["steps_per_revolution"])
    window = (float(snaps[0].time), float(snaps[-1].time))
    start = max(float(times[-1]) - TWO_PI, min(settle, float(times[-1]) - TWO_PI / spr))
    in_window = np.nonzero(times > start + 1e-9)[0]
    in_window = in_window[in_window > 0]
    wall = np.asarray(ds.wall_seconds.values, dtype=float)
    iters = np.asarray(ds.solver_iterations.values)[1:]
    worst = lambda name: _nanmax([getattr(s, name) for s in snaps])  # noqa: E731
    return PlaneAccuracy(
        inclination_error_deg=worst("inclination_error_deg"),
        normal_error_deg=worst("normal_error_deg"),
        rms_fit_cells=worst("rms_fit_cells"),
        rms_exact_cells=worst("rms_exact_cells"),
        seconds_per_revolution=float(wall[in_window].mean()) * spr if len(in_window) else math.nan,
        setup_seconds=float(ds.attrs.get("setup_seconds", math.nan)),
        loop_seconds=float(ds.attrs.get("loop_seconds", wall.sum())),
        iterations_per_step=float(iters.mean()) if len(iters) else 0.0,
        unconverged_steps=int((~np.asarray(ds.solver_converged.values, dtype=bool)).sum()),
        mass_drift=float(np.abs(volume - volume[0]).max() / volume[0]) if volume[0] > 0 else 0.0,
        window=window,
        snapshots=snaps,
    )


def _nanmax(values) -> float:
    a = np.asarray(values, dtype=float)
    return float(np.nanmax(a)) if np.isfinite(a).any() else math.nan


__all__ = ["AccuracyError", "ExactPlane", "PlaneAccuracy", "SnapshotError", "exact_normal", "exact_plane",
           "measure", "measured_frames", "WALL_MARGIN", "SETTLE"]
