"""Container shapes: an exact inside test, the exact volume and a bounding box.

Every container lives in its own frame (the container frame of PHYSICS.md), with the
placement the core issue fixes: box, sphere and ellipsoid centred at the origin, the
cylinder's axis along y through the origin, cone and pyramid standing on z = 0 with
their apex on the z axis.

A container is a small frozen dataclass; ``inside(x, y, z)`` takes arrays of points and
returns a boolean array; ``volume`` is exact; ``bounds`` is the axis-aligned box
``(lower, upper)`` that the grid covers.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np


class ContainerError(ValueError):
    """A container was given parameters that describe no solid."""


@dataclass(frozen=True)
class Container:
    """Base class: subclasses set ``kind`` and implement the three members."""

    kind = "container"

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ContainerError(
                    f"container '{self.kind}': {f.name} must be a positive number, got {value!r}"
                )

    def params(self) -> dict:
        """The parameters that define the shape (the cache key of its open fractions)."""
        return asdict(self)

    def inside(self, x, y, z) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def volume(self) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class Box(Container):
    """Rectangular box centred at the origin with sides ``lx, ly, lz``."""

    lx: float = 1.0
    ly: float = 1.0
    lz: float = 1.0
    kind = "box"

    def inside(self, x, y, z):
        return (np.abs(x) <= self.lx / 2) & (np.abs(y) <= self.ly / 2) & (np.abs(z) <= self.lz / 2)

    @property
    def volume(self):
        return self.lx * self.ly * self.lz

    @property
    def bounds(self):
        half = np.array([self.lx, self.ly, self.lz]) / 2
        return -half, half


@dataclass(frozen=True)
class Cylinder(Container):
    """Circular cylinder of ``radius`` and ``length``, axis along y, centred at the origin."""

    radius: float = 1.0
    length: float = 1.0
    kind = "cylinder"

    def inside(self, x, y, z):
        return (x * x + z * z <= self.radius**2) & (np.abs(y) <= self.length / 2)

    @property
    def volume(self):
        return math.pi * self.radius**2 * self.length

    @property
    def bounds(self):
        half = np.array([self.radius, self.length / 2, self.radius])
        return -half, half


@dataclass(frozen=True)
class Ellipsoid(Container):
    """Ellipsoid with semi-axes ``a, b, c`` along x, y, z, centred at the origin."""

    a: float = 1.0
    b: float = 1.0
    c: float = 1.0
    kind = "ellipsoid"

    def inside(self, x, y, z):
        return (x / self.a) ** 2 + (y / self.b) ** 2 + (z / self.c) ** 2 <= 1.0

    @property
    def volume(self):
        return 4.0 / 3.0 * math.pi * self.a * self.b * self.c

    @property
    def bounds(self):
        half = np.array([self.a, self.b, self.c])
        return -half, half


@dataclass(frozen=True)
class Sphere(Container):
    """Sphere of ``radius`` centred at the origin."""

    radius: float = 1.0
    kind = "sphere"

    def inside(self, x, y, z):
        return x * x + y * y + z * z <= self.radius**2

    @property
    def volume(self):
        return 4.0 / 3.0 * math.pi * self.radius**3

    @property
    def bounds(self):
        half = np.full(3, self.radius)
        return -half, half


@dataclass(frozen=True)
class Cone(Container):
    """Right circular cone: base of ``radius`` on z = 0 centred on the z axis, apex at z = ``height``."""

    radius: float = 1.0
    height: float = 1.0
    kind = "cone"

    def inside(self, x, y, z):
        allowed = self.radius * (1.0 - z / self.height)
        return (z >= 0) & (z <= self.height) & (np.hypot(x, y) <= allowed)

    @property
    def volume(self):
        return math.pi * self.radius**2 * self.height / 3.0

    @property
    def bounds(self):
        return np.array([-self.radius, -self.radius, 0.0]), np.array(
            [self.radius, self.radius, self.height]
        )


@dataclass(frozen=True)
class Pyramid(Container):
    """Square pyramid: base of side ``base`` on z = 0 centred on the z axis, apex at z = ``height``."""

    base: float = 1.0
    height: float = 1.0
    kind = "pyramid"

    def inside(self, x, y, z):
        half = 0.5 * self.base * (1.0 - z / self.height)
        return (z >= 0) & (z <= self.height) & (np.abs(x) <= half) & (np.abs(y) <= half)

    @property
    def volume(self):
        return self.base**2 * self.height / 3.0

    @property
    def bounds(self):
        b = self.base / 2
        return np.array([-b, -b, 0.0]), np.array([b, b, self.height])


BUILTIN_CONTAINERS: dict[str, type[Container]] = {
    cls.kind: cls for cls in (Box, Cylinder, Sphere, Ellipsoid, Cone, Pyramid)
}
