"""granlab plugin: the schedule ``rocking``, a container rocked back and forth about a fixed axis."""

import math
from dataclasses import dataclass

import numpy as np

import granlab
from granlab.parameters import VECTOR, parameter
from granlab.plugins import ScheduleKind
from granlab.schedules import ScheduleError, rotation_matrix, unit_vector


@dataclass(frozen=True)
class Rocking:
    """Rocking about ``axis``: the angle swings as ``amplitude * sin(t)`` degrees; period one revolution of t."""

    axis: tuple[float, float, float] = parameter((0.0, 1.0, 0.0), "the axis rocked about (container frame)",
                                                 type=VECTOR)
    amplitude: float = parameter(60.0, "largest angle either way, degrees", low=0.0, low_open=True, high=180.0)
    kind = "rocking"

    def __post_init__(self):
        unit_vector(self.axis, "rotation.axis")  # a ScheduleError for a zero axis
        if not 0 < self.amplitude <= 180:  # the scene checks the declared range; a schedule built in Python too
            raise ScheduleError(f"rotation.amplitude must be in (0, 180], got {self.amplitude!r}")

    @property
    def period(self) -> float:
        """The orientation repeats after 2 pi."""
        return 2.0 * math.pi

    def orientation(self, t: float) -> np.ndarray:
        """R(t), container frame to lab frame: the identity at t = 0."""
        return rotation_matrix(unit_vector(self.axis, "rotation.axis"), math.radians(self.amplitude) * math.sin(t))

    def up(self, t: float) -> np.ndarray:
        """The lab's up, e_z, in the container frame: R(t)^T e_z."""
        return self.orientation(t).T @ np.array([0.0, 0.0, 1.0])


@granlab.hookimpl
def granlab_schedules():
    return [ScheduleKind.of(Rocking)]
