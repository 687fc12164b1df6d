"""granlab plugin: ``polygon_drum``, a drum whose section is a regular polygon.

The drum's axis is y (like granlab's ``cylinder``), its section in the x-z plane is a
regular polygon with ``sides`` corners on a circle of ``radius`` (a corner on +x), and it
is ``length`` long, centred at the origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import granlab
from granlab.containers import Container, ContainerError
from granlab.plugins import ContainerKind
from granlab.parameters import parameter

__version__ = "0.1.0"


@dataclass(frozen=True)
class PolygonDrum(Container):
    """Drum of regular-polygon section: ``sides`` corners on a circle of ``radius``, axis along y, ``length`` long."""

    sides: int = parameter(6, "number of sides of the section", low=3)
    radius: float = parameter(0.5, "circumradius of the section (centre to a corner)", low=0.0, low_open=True)
    length: float = parameter(0.5, "length along the axis (y)", low=0.0, low_open=True)
    kind = "polygon_drum"
    convex = True

    def __post_init__(self):
        super().__post_init__()  # checks every declared parameter against its type and range
        if self.sides > 720:
            raise ContainerError(f"container '{self.kind}': sides must be at most 720, got {self.sides}")

    @property
    def apothem(self) -> float:
        return self.radius * math.cos(math.pi / self.sides)

    def inside(self, x, y, z):
        x, y, z = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(z, float))
        # face k's outward normal points at angle (2k + 1) pi / sides in the x-z plane
        angle = np.arctan2(z, x)
        k = np.floor(angle * self.sides / (2 * math.pi))
        normal = (2 * k + 1) * math.pi / self.sides
        reach = x * np.cos(normal) + z * np.sin(normal)
        return (reach <= self.apothem * (1 + 1e-12)) & (np.abs(y) <= self.length / 2)

    @property
    def volume(self):
        return 0.5 * self.sides * self.radius**2 * math.sin(2 * math.pi / self.sides) * self.length

    @property
    def bounds(self):
        corners = 2 * math.pi * np.arange(self.sides) / self.sides
        xs, zs = self.radius * np.cos(corners), self.radius * np.sin(corners)
        return (np.array([xs.min(), -self.length / 2, zs.min()]),
                np.array([xs.max(), self.length / 2, zs.max()]))


@granlab.hookimpl
def granlab_containers():
    return [ContainerKind.of(PolygonDrum)]
