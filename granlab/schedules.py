"""Rotation schedules: the container's orientation R(t) and the up vector in its frame.

``R(t)`` maps container-frame vectors to the lab frame (lab z up), so the upward unit
vector seen from the container is ``up(t) = R(t)^T e_z`` (PHYSICS.md section 4).  With
the model rate-independent and omega = 1, ``t`` is the rotation angle in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

E_Z = np.array([0.0, 0.0, 1.0])


class ScheduleError(ValueError):
    """A schedule was given parameters that describe no motion."""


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

    axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind = "fixed_axis"
    _unit: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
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
