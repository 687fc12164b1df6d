"""Rotation schedules: the container's orientation R(t) and the up vector in its frame.

``R(t)`` maps container-frame vectors to the lab frame (lab z up), so the upward unit
vector seen from the container is ``up(t) = R(t)^T e_z`` (``docs/physics.md``, "Kinematics").  With
the model rate-independent and omega = 1, ``t`` is the rotation angle in radians.  Every
schedule starts from ``R(0) = I`` (the material starts settled along the container
frame's -z) and states its ``period``: the angle after which the orientation repeats,
``R(t + period) = R(t)``, or None when it never does.

- ``fixed_axis``: ``R(t) = Rot(a, t)``; period 2 pi.
- ``wobbled_axis``: the spin axis itself moves.  The container spins at unit rate about
  its ``axis``, whose position in the lab, ``a(t)``, precesses on a cone of half-angle
  ``beta`` about a mean axis or rocks in a plane with amplitude ``beta``, at ``ratio``
  times the spin frequency.  The container's angular velocity (lab frame) is the spin about
  the current axis plus the axis's own motion: ``omega(t) = a(t) + ratio m`` (precession
  about the mean axis ``m``) or ``a(t) + psi'(t) n`` (rocking by ``psi(t)`` about the
  normal ``n`` of the rocking plane).  Period ``2 pi q`` when ``ratio = p / q`` in lowest
  terms (q <= 1000), None for other ratios.
- ``sequence``: piecewise rotations about lab-fixed axes: ``angle_1`` about ``axis_1``,
  then ``angle_2`` about ``axis_2``, ..., repeated (the biaxial protocols of spherical
  tumbler studies).  The angular velocity is piecewise constant, ``omega = axis_i``; the
  protocol's cycle is the sum of the angles, and the period is ``k`` cycles for the
  smallest ``k`` (<= 1000) at which the cycle's net rotation, turned ``k`` times, is the
  identity (None if there is none: the orientation then never repeats).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from .parameters import TABLES, VECTOR, ParameterError, parameter, parameters_of

E_Z = np.array([0.0, 0.0, 1.0])


class ScheduleError(ValueError):
    """A schedule was given parameters that describe no motion."""


def _check_declared(schedule) -> None:
    """Check the declared parameters of a schedule built in Python (the scene checks them before)."""
    for p in parameters_of(type(schedule)):
        if p.type is float:
            try:
                p.check(getattr(schedule, p.name))
            except ParameterError as e:
                raise ScheduleError(f"rotation.{p.name} {e}") from None
        elif p.type is str and p.choices and getattr(schedule, p.name) not in p.choices:
            raise ScheduleError(f"rotation.{p.name} must be {p.allowed()}; got {getattr(schedule, p.name)!r}")


def rotation_matrix(axis, angle: float) -> np.ndarray:
    """Right-handed rotation by ``angle`` (rad) about the unit vector ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def unit_vector(value, key: str) -> np.ndarray:
    """``value`` as a unit 3-vector, or a ScheduleError naming ``key``."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScheduleError(f"{key} must be three numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ScheduleError(f"{key} must be three finite numbers, got {value!r}")
    norm = float(np.linalg.norm(v))
    if norm < 1e-12:
        raise ScheduleError(f"{key} must not be the zero vector")
    return v / norm


@dataclass(frozen=True)
class FixedAxis:
    """Rotation about one fixed ``axis`` (container frame; any direction, tilted included).

    At t = 0 the container frame coincides with the lab frame.  ``origin`` is where the
    axis passes; it places the container in pictures only, since only the direction of
    gravity in the container frame enters the physics.
    """

    axis: tuple[float, float, float] = parameter(
        (0.0, 1.0, 0.0), "rotation axis in the container frame, any direction (tilted drums too); not zero", type=VECTOR)
    origin: tuple[float, float, float] = parameter(
        (0.0, 0.0, 0.0), "a point of the axis; places the container in pictures only", type=VECTOR)
    kind = "fixed_axis"
    _unit: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        _check_declared(self)
        object.__setattr__(self, "_unit", unit_vector(self.axis, "rotation.axis"))

    @property
    def period(self) -> float:
        """The orientation repeats after one revolution."""
        return 2.0 * math.pi

    def orientation(self, t: float) -> np.ndarray:
        """R(t): container frame to lab frame."""
        return rotation_matrix(self._unit, t)

    def up(self, t: float) -> np.ndarray:
        """Upward unit vector in the container frame, R(t)^T e_z."""
        return self.orientation(t).T @ E_Z


def _perpendicular(v: np.ndarray, towards: np.ndarray, key: str) -> np.ndarray:
    """The unit part of ``towards`` perpendicular to the unit vector ``v``."""
    w = towards - (towards @ v) * v
    norm = float(np.linalg.norm(w))
    if norm < 1e-9:
        raise ScheduleError(f"{key} must not be parallel to rotation.axis")
    return w / norm


def _period_of_ratio(ratio: float) -> float | None:
    """2 pi q for ratio = p / q (q <= 1000), else None."""
    frac = Fraction(ratio).limit_denominator(1000)
    if abs(float(frac) - ratio) > 1e-12 * max(1.0, abs(ratio)):
        return None
    return 2.0 * math.pi * frac.denominator


@dataclass(frozen=True)
class WobbledAxis:
    """Spin about an axis that moves itself: it precesses on a cone of half-angle ``beta``, or rocks with amplitude ``beta``.

    The container spins at unit rate about its ``axis`` (container frame; at t = 0 the
    container frame is the lab frame).  In the lab that axis is ``a(t)``:

    - ``mode = "precess"``: ``a(t) = Rot(m, ratio t) a(0)``, with the mean axis ``m`` the
      axis tilted by ``-beta`` away from ``towards`` (so ``a(0) = axis`` leans ``beta``
      from ``m`` towards ``towards``); ``R(t) = Rot(m, ratio t) Rot(axis, t)`` and the
      angular velocity is ``a(t) + ratio m``.
    - ``mode = "rock"``: ``a(t) = Rot(n, psi(t)) axis`` with ``psi(t) = beta sin(ratio t)``,
      swinging in the plane of ``axis`` and ``towards`` (``n`` its normal, ``axis x
      towards``); ``R(t) = Rot(n, psi(t)) Rot(axis, t)`` and the angular velocity is
      ``a(t) + psi'(t) n``.

    Both keep ``R(0) = I``.  The period is ``2 pi q`` for ``ratio = p / q`` (2 pi for a
    ratio or beta of zero), None when the ratio is no fraction with q <= 1000.
    """

    axis: tuple[float, float, float] = parameter(
        (0.0, 1.0, 0.0), "the container's spin axis, container frame (the lab frame at t = 0); not zero", type=VECTOR)
    beta: float = parameter(10.0, "half-angle of the cone (precess) or amplitude of the rocking (rock), degrees",
                            low=0.0, high=90.0, high_open=True)
    ratio: float = parameter(0.25, "frequency of the axis's motion over the spin frequency (negative: against the spin)")
    mode: str = parameter("rock", "'rock' (to and fro in a plane) or 'precess' (round a cone about the mean axis)",
                          choices=("rock", "precess"))
    towards: tuple[float, float, float] = parameter(
        (0.0, 0.0, 1.0), "where the axis leans (precess) or first swings (rock): with the axis it spans the plane "
        "of the motion; not parallel to the axis", type=VECTOR)
    origin: tuple[float, float, float] = parameter(
        (0.0, 0.0, 0.0), "a point of the axis; places the container in pictures only", type=VECTOR)
    kind = "wobbled_axis"
    _unit: np.ndarray = field(init=False, repr=False, compare=False)
    _normal: np.ndarray = field(init=False, repr=False, compare=False)
    _mean: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        _check_declared(self)
        a = unit_vector(self.axis, "rotation.axis")
        towards = _perpendicular(a, unit_vector(self.towards, "rotation.towards"), "rotation.towards")
        n = np.cross(a, towards)
        object.__setattr__(self, "_unit", a)
        object.__setattr__(self, "_normal", n / np.linalg.norm(n))
        object.__setattr__(self, "_mean", rotation_matrix(self._normal, -math.radians(self.beta)) @ a)

    @property
    def mean_axis(self) -> np.ndarray:
        """The axis the spin axis precesses about (precess) or swings about (rock: the axis itself), lab frame."""
        return self._mean.copy() if self.mode == "precess" else self._unit.copy()

    @property
    def period(self) -> float | None:
        if self.beta == 0 or self.ratio == 0:
            return 2.0 * math.pi
        return _period_of_ratio(self.ratio)

    def swing(self, t: float) -> float:
        """psi(t), the rocking angle in radians (rock); 0 for a precession."""
        return math.radians(self.beta) * math.sin(self.ratio * t) if self.mode == "rock" else 0.0

    def spin_axis(self, t: float) -> np.ndarray:
        """a(t): the spin axis in the lab frame."""
        if self.mode == "precess":
            return rotation_matrix(self._mean, self.ratio * t) @ self._unit
        return rotation_matrix(self._normal, self.swing(t)) @ self._unit

    def angular_velocity(self, t: float) -> np.ndarray:
        """omega(t), lab frame: the spin about a(t) plus the axis's own motion."""
        if self.mode == "precess":
            return self.spin_axis(t) + self.ratio * self._mean
        rate = math.radians(self.beta) * self.ratio * math.cos(self.ratio * t)
        return self.spin_axis(t) + rate * self._normal

    def orientation(self, t: float) -> np.ndarray:
        """R(t): container frame to lab frame."""
        spin = rotation_matrix(self._unit, t)
        if self.mode == "precess":
            return rotation_matrix(self._mean, self.ratio * t) @ spin
        return rotation_matrix(self._normal, self.swing(t)) @ spin

    def up(self, t: float) -> np.ndarray:
        return self.orientation(t).T @ E_Z


@dataclass(frozen=True)
class Segment:
    """One piece of a sequence: ``angle`` degrees about ``axis`` (lab frame)."""

    axis: tuple[float, float, float]
    angle: float


def _segments(value) -> tuple[Segment, ...]:
    if not isinstance(value, (list, tuple)) or not value:
        raise ScheduleError(f"rotation.segments must be a non-empty array of tables {{axis = [x, y, z], angle = "
                            f"degrees}}, got {value!r}")
    out = []
    for i, item in enumerate(value, start=1):
        where = f"rotation.segments entry {i}"
        if isinstance(item, Segment):
            item = {"axis": item.axis, "angle": item.angle}
        if not isinstance(item, dict):
            raise ScheduleError(f"{where}: must be a table {{axis = [x, y, z], angle = degrees}}, got {item!r}")
        unknown = sorted(set(item) - {"axis", "angle"})
        if unknown or "axis" not in item or "angle" not in item:
            problem = f"unknown key '{unknown[0]}'" if unknown else "needs both 'axis' and 'angle'"
            raise ScheduleError(f"{where}: {problem}; allowed: angle, axis")
        axis = item["axis"]
        if not (isinstance(axis, (list, tuple)) and len(axis) == 3 and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in axis)):
            raise ScheduleError(f"{where}: axis must be three numbers [x, y, z], got {axis!r}")
        unit = unit_vector(axis, f"{where}: axis")
        angle = item["angle"]
        if not (isinstance(angle, (int, float)) and not isinstance(angle, bool) and math.isfinite(angle) and angle > 0):
            raise ScheduleError(f"{where}: angle must be a number > 0 (degrees), got {angle!r}")
        out.append(Segment(tuple(float(c) for c in unit), float(angle)))
    return tuple(out)


@dataclass(frozen=True)
class Sequence:
    """Piecewise rotations about lab-fixed axes, repeated: ``angle_1`` about ``axis_1``, then ``angle_2`` about ``axis_2``, ...

    ``R(t) = Rot(axis_i, t - t_i) R(t_i)`` during segment i, which starts at ``t_i`` (the
    angles before it, in radians); after a cycle of ``C = sum of the angles`` the protocol
    starts again, so ``R(t + C) = R(t) R(C)``.  The period is the smallest whole number
    of cycles after which ``R(C)`` turned that many times is the identity (None when no
    number up to 1000 is).  The default, 90 degrees about y then 90 about x, nets a 120
    degree turn per cycle: period 3 cycles = 3 pi.
    """

    segments: tuple = parameter(
        (Segment((0.0, 1.0, 0.0), 90.0), Segment((1.0, 0.0, 0.0), 90.0)),
        "the pieces of a cycle, in order: an array of tables {axis = [x, y, z], angle = degrees > 0}", type=TABLES)
    origin: tuple[float, float, float] = parameter(
        (0.0, 0.0, 0.0), "the centre of the rotations; places the container in pictures only", type=VECTOR)
    kind = "sequence"
    _starts: np.ndarray = field(init=False, repr=False, compare=False)
    _start_orientations: np.ndarray = field(init=False, repr=False, compare=False)
    _cycle_rotation: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        segments = _segments(self.segments)
        object.__setattr__(self, "segments", segments)
        starts, orientations, R = [0.0], [], np.eye(3)
        for seg in segments:
            orientations.append(R)
            R = rotation_matrix(seg.axis, math.radians(seg.angle)) @ R
            starts.append(starts[-1] + math.radians(seg.angle))
        object.__setattr__(self, "_starts", np.array(starts))
        object.__setattr__(self, "_start_orientations", np.array(orientations))
        object.__setattr__(self, "_cycle_rotation", R)

    @property
    def cycle(self) -> float:
        """The angle of one pass through the segments, rad."""
        return float(self._starts[-1])

    @property
    def cycle_rotation(self) -> np.ndarray:
        """R(cycle): the net rotation of one cycle."""
        return self._cycle_rotation.copy()

    @property
    def period(self) -> float | None:
        R = np.eye(3)
        for k in range(1, 1001):
            R = self._cycle_rotation @ R
            if np.abs(R - np.eye(3)).max() < 1e-9:
                return k * self.cycle
        return None

    def _place(self, t: float) -> tuple[int, int, float]:
        """``(cycles, i, r)``: the whole cycles before ``t``, the segment running at ``t`` and the angle into the cycle.

        ``r`` lies in ``[0, cycle)`` and ``i`` among the segments for every ``t``.  Where ``t`` is a whole number of
        cycles up to round-off, ``t / cycle`` may round up to it while ``t - cycles * cycle`` is just below zero: that
        is taken as the end of the cycle before (the same orientation up to round-off), never as a segment index of -1,
        which would place the container a whole segment's turn away for that one instant.
        """
        cycles = math.floor(t / self.cycle)
        r = t - cycles * self.cycle
        if r < 0.0:
            cycles -= 1
            r += self.cycle
        elif r >= self.cycle:
            cycles += 1
            r -= self.cycle
        i = int(np.searchsorted(self._starts, r, side="right")) - 1
        return cycles, min(max(i, 0), len(self.segments) - 1), r

    def segment_at(self, t: float) -> int:
        """Index of the segment running at ``t``."""
        return self._place(t)[1]

    def angular_velocity(self, t: float) -> np.ndarray:
        """omega(t), lab frame: the current segment's axis."""
        return np.array(self.segments[self.segment_at(t)].axis)

    def orientation(self, t: float) -> np.ndarray:
        """R(t): container frame to lab frame."""
        cycles, i, r = self._place(t)
        seg = self.segments[i]
        R = rotation_matrix(seg.axis, r - self._starts[i]) @ self._start_orientations[i]
        if cycles:
            R = R @ np.linalg.matrix_power(self._cycle_rotation, cycles)
        return R

    def up(self, t: float) -> np.ndarray:
        return self.orientation(t).T @ E_Z


BUILTIN_SCHEDULES = {cls.kind: cls for cls in (FixedAxis, WobbledAxis, Sequence)}
