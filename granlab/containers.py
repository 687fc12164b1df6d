"""Container shapes: an exact inside test, the exact volume and a bounding box.

Every container lives in its own frame (the container frame: ``docs/physics.md``, section
"Kinematics"), in a fixed placement that scene files refer to: box, sphere and ellipsoid
centred at the origin, the cylinder's axis along y through the origin, cone and pyramid
standing on z = 0 with their apex on the z axis.

A container is a small frozen dataclass; ``inside(x, y, z)`` takes arrays of points and
returns a boolean array; ``volume`` is exact; ``bounds`` is the axis-aligned box
``(lower, upper)`` that the grid covers.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .parameters import ParameterError, parameter, parameters_of


class ContainerError(ValueError):
    """A container was given parameters that describe no solid."""


@dataclass(frozen=True)
class Container:
    """Base class: subclasses set ``kind`` and implement the three members."""

    kind = "container"
    #: whether every vertical line meets the container in one segment, at every orientation
    convex = True

    def __post_init__(self):
        for p in parameters_of(type(self)):
            try:
                p.check(getattr(self, p.name))
            except ParameterError as e:
                raise ContainerError(f"container '{self.kind}': {p.name} {e}") from None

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

    lx: float = parameter(1.0, "side along x", low=0.0, low_open=True)
    ly: float = parameter(1.0, "side along y", low=0.0, low_open=True)
    lz: float = parameter(1.0, "side along z", low=0.0, low_open=True)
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

    radius: float = parameter(1.0, "radius", low=0.0, low_open=True)
    length: float = parameter(1.0, "length along the axis (y)", low=0.0, low_open=True)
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

    a: float = parameter(1.0, "semi-axis along x", low=0.0, low_open=True)
    b: float = parameter(1.0, "semi-axis along y", low=0.0, low_open=True)
    c: float = parameter(1.0, "semi-axis along z", low=0.0, low_open=True)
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

    radius: float = parameter(1.0, "radius", low=0.0, low_open=True)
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

    radius: float = parameter(1.0, "radius of the base (on z = 0)", low=0.0, low_open=True)
    height: float = parameter(1.0, "height of the apex above the base", low=0.0, low_open=True)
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

    base: float = parameter(1.0, "side of the square base (on z = 0)", low=0.0, low_open=True)
    height: float = parameter(1.0, "height of the apex above the base", low=0.0, low_open=True)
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


# -- industrial blenders ------------------------------------------------------------------


def _positive(default, doc):
    return parameter(default, doc, low=0.0, low_open=True)


@dataclass(frozen=True)
class VBlender(Container):
    """Twin-shell V blender: two cylinders (arms) of ``radius`` joined in a mitre, opening upwards in the x-z plane.

    Each arm's axis starts at the origin and rises at ``angle / 2`` from the z axis, one
    towards +x, one towards -x; an arm is the part of its (infinite) cylinder on its side
    of the plane x = 0 and below its flat end, ``length`` along the axis from the origin.
    The two arms meet in the elliptic mitre on x = 0, whose lowest point (the V's bottom)
    is at z = -radius / sin(angle / 2).  The V is not convex: a vertical line through the
    notch between the arms crosses the container twice.

    Volume: the mitre cuts each arm's axis at the origin, so each arm holds exactly
    pi radius^2 length (an obliquely cut cylinder holds its area times its axial length),
    provided the mitre stays below the flat ends: ``length > radius / tan(angle / 2)``.
    """

    radius: float = _positive(0.25, "radius of each arm")
    length: float = _positive(1.0, "length of each arm's axis, from the bottom of the V to its flat end")
    angle: float = parameter(80.0, "included angle between the two arms, degrees", low=0.0, high=180.0,
                             low_open=True, high_open=True)
    kind = "v_blender"
    convex = False

    def __post_init__(self):
        super().__post_init__()
        if self.length <= self.radius / math.tan(math.radians(self.angle) / 2):
            raise ContainerError(
                f"container '{self.kind}': length must exceed radius / tan(angle / 2) = "
                f"{self.radius / math.tan(math.radians(self.angle) / 2):.6g} (the mitre would cut the arms' ends)"
            )

    def _axis(self):
        half = math.radians(self.angle) / 2
        return math.sin(half), math.cos(half)

    def inside(self, x, y, z):
        sa, ca = self._axis()
        ax = np.abs(x)  # the arm on -x is the mirror image of the arm on +x
        s = ax * sa + z * ca  # position along the +x arm's axis
        rx, rz = ax - s * sa, z - s * ca
        return (rx * rx + y * y + rz * rz <= self.radius**2) & (s <= self.length)

    @property
    def volume(self):
        return 2.0 * math.pi * self.radius**2 * self.length

    @property
    def bounds(self):
        sa, ca = self._axis()
        r, L = self.radius, self.length
        half_x = L * sa + r * ca
        return np.array([-half_x, -r, -r / sa]), np.array([half_x, r, L * ca + r * sa])


@dataclass(frozen=True)
class DoubleCone(Container):
    """Double-cone blender: a cylinder of ``radius`` and ``cylinder_length`` with a cone frustum on each end, axis along z.

    Centred at the origin; each frustum narrows over ``cone_height`` from ``radius`` to
    ``end_radius`` (0 gives pointed ends).  Convex.
    """

    radius: float = _positive(0.5, "radius of the cylindrical middle")
    cylinder_length: float = parameter(0.2, "length of the cylindrical middle along z (0: two cones base to base)",
                                       low=0.0)
    cone_height: float = _positive(0.4, "height of each cone frustum")
    end_radius: float = parameter(0.1, "radius of each flat end (0: pointed ends); below radius", low=0.0)
    kind = "double_cone"

    def __post_init__(self):
        super().__post_init__()
        if self.end_radius >= self.radius:
            raise ContainerError(
                f"container '{self.kind}': end_radius must be below radius ({self.radius:g}), got {self.end_radius!r}"
            )

    def inside(self, x, y, z):
        c = self.cylinder_length / 2
        out = np.maximum(np.abs(z) - c, 0.0) / self.cone_height  # 0 in the middle, 1 at the ends
        allowed = self.radius - (self.radius - self.end_radius) * out
        return (np.abs(z) <= c + self.cone_height) & (x * x + y * y <= allowed * allowed)

    @property
    def volume(self):
        R, r, h = self.radius, self.end_radius, self.cone_height
        return math.pi * R * R * self.cylinder_length + 2.0 * math.pi * h * (R * R + R * r + r * r) / 3.0

    @property
    def bounds(self):
        half = np.array([self.radius, self.radius, self.cylinder_length / 2 + self.cone_height])
        return -half, half


@dataclass(frozen=True)
class BinBlender(Container):
    """Bin (tote) blender: a box of ``lx`` by ``ly`` and ``box_height`` over a pyramidal hopper narrowing to a square outlet.

    The hopper stands on its outlet (side ``outlet``, centred on the z axis at z = 0) and
    widens linearly over ``hopper_height`` to the box's section; the box sits on top, up
    to z = hopper_height + box_height.  Convex.
    """

    lx: float = _positive(1.0, "side of the box along x")
    ly: float = _positive(1.0, "side of the box along y")
    box_height: float = _positive(0.6, "height of the box part")
    hopper_height: float = _positive(0.5, "height of the hopper below the box")
    outlet: float = _positive(0.25, "side of the square outlet at the bottom; at most lx and ly")
    kind = "bin_blender"

    def __post_init__(self):
        super().__post_init__()
        if self.outlet > min(self.lx, self.ly):
            raise ContainerError(
                f"container '{self.kind}': outlet must be at most min(lx, ly) = {min(self.lx, self.ly):g}, "
                f"got {self.outlet!r}"
            )

    def inside(self, x, y, z):
        t = np.clip(z / self.hopper_height, 0.0, 1.0)  # 1 in the box
        half_x = 0.5 * (self.outlet + (self.lx - self.outlet) * t)
        half_y = 0.5 * (self.outlet + (self.ly - self.outlet) * t)
        top = self.hopper_height + self.box_height
        return (z >= 0) & (z <= top) & (np.abs(x) <= half_x) & (np.abs(y) <= half_y)

    @property
    def volume(self):
        o, ax, ay = self.outlet, self.lx - self.outlet, self.ly - self.outlet
        hopper = self.hopper_height * (o * o + o * (ax + ay) / 2 + ax * ay / 3)
        return hopper + self.lx * self.ly * self.box_height

    @property
    def bounds(self):
        return (np.array([-self.lx / 2, -self.ly / 2, 0.0]),
                np.array([self.lx / 2, self.ly / 2, self.hopper_height + self.box_height]))


BUILTIN_CONTAINERS: dict[str, type[Container]] = {
    cls.kind: cls for cls in (Box, Cylinder, Sphere, Ellipsoid, Cone, Pyramid, VBlender, DoubleCone, BinBlender)
}
"""The analytic shapes; the mesh container is in :mod:`granlab.mesh`."""
