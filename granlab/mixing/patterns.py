"""Species: the identity of the material, an initial pattern of up to 8 of them over the settled fill.

A scene's ``[species]`` section names a pattern (``kind``) and its parameters, plus two
keys every pattern has::

    [species]
    kind = "halves"            # halves, layers, octants, core_shell, or a plugin's pattern
    normal = [0, 1, 0]         # the pattern's own parameters
    offset = 0.0
    names = ["left", "right"]  # optional: one name per species (default: the pattern's)
    sample = 2                 # cells on a side of the Lacey index's samples (granlab.mixing)
    layer = "stratified"       # the flowing layer's rule: "stratified" (the model's) or "mixed" (an upper bound)
    diffusivity = 0.0          # physical diffusion across the layer, m^2 per radian of rotation (0: none)

A pattern is a frozen dataclass with a ``kind``, its parameters as fields (declared with
:func:`granlab.parameters.parameter`), ``count`` (how many species it makes), ``names`` and
``labels(points, fill) -> int array``: the species of the material in each cell, given
the cell centres ``points`` (3, n) in the container frame and the cells' settled fill
(n,).  Every cell's material starts as one species; a cell's centre decides which.
Patterns are registered through the hook ``granlab_species_patterns``
(:mod:`granlab.hookspecs`), as containers are; the built-in ones are in
``BUILTIN_PATTERNS``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..parameters import parameter

#: the most species a scene may declare
MAX_SPECIES = 8
#: the keys of [species] that are not a pattern's parameters, with their defaults
COMMON_KEYS = {"kind": "halves", "names": None, "sample": 2, "layer": "stratified", "diffusivity": 0.0}


class PatternError(ValueError):
    """A pattern's parameters that make no pattern (a zero normal, too many layers)."""


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    norm = float(np.linalg.norm(v))
    if not norm > 0:
        raise PatternError(f"{name} must not be the zero vector")
    return v / norm


@dataclass(frozen=True)
class Halves:
    """Two species split by the plane ``x . normal = offset``: species 0 below, 1 on and above."""

    normal: tuple[float, float, float] = parameter((0.0, 1.0, 0.0), "normal of the splitting plane (container frame)")
    offset: float = parameter(0.0, "the plane's distance from the container-frame origin along the normal")
    kind = "halves"
    count = 2
    names = ("below", "above")

    def __post_init__(self):
        _unit(self.normal, "normal")

    def labels(self, points, fill):
        return (np.tensordot(_unit(self.normal, "normal"), points, axes=1) >= self.offset).astype(np.int64)


@dataclass(frozen=True)
class Layers:
    """``layers`` layers of (nearly) equal material stacked along ``axis`` (species 0 lowest along it).

    A level of cells along the axis is never split: each boundary falls between levels,
    so a layer's material is off its share by at most half a level's.
    """

    axis: tuple[float, float, float] = parameter((0.0, 0.0, 1.0), "the direction the layers are stacked along")
    layers: int = parameter(2, "number of layers (species)", low=2, high=MAX_SPECIES)
    kind = "layers"

    def __post_init__(self):
        _unit(self.axis, "axis")

    @property
    def count(self) -> int:
        return self.layers

    @property
    def names(self):
        return tuple(f"layer{i}" for i in range(self.layers))

    def labels(self, points, fill):
        """Cells at one level along the axis share a layer: the one holding the level's middle material."""
        along = np.round(np.tensordot(_unit(self.axis, "axis"), points, axes=1), 9)
        levels, inverse = np.unique(along, return_inverse=True)
        held = np.bincount(inverse, fill, minlength=levels.size)
        middle = np.cumsum(held) - 0.5 * held  # the material below each level's middle
        total = float(fill.sum())
        if total <= 0:
            return np.zeros(along.shape[0], np.int64)
        layer = np.minimum((middle / total * self.layers).astype(np.int64), self.layers - 1)
        return layer[inverse]


@dataclass(frozen=True)
class Octants:
    """Eight species, one per octant about ``centre`` along the container-frame axes: 4 (z) + 2 (y) + 1 (x)."""

    centre: tuple[float, float, float] = parameter((0.0, 0.0, 0.0), "the octants' common corner (container frame)")
    kind = "octants"
    count = 8
    names = tuple(f"{'-+'[z]}{'-+'[y]}{'-+'[x]}" for z in (0, 1) for y in (0, 1) for x in (0, 1))

    def labels(self, points, fill):
        c = np.asarray(self.centre, dtype=float)[:, None]
        above = (points >= c).astype(np.int64)
        return above[0] + 2 * above[1] + 4 * above[2]


@dataclass(frozen=True)
class CoreShell:
    """A core (species 0) within ``radius`` of ``centre`` (of the line through it along ``axis``, if given), the shell (1)."""

    radius: float = parameter(0.25, "radius of the core", low=0.0, low_open=True)
    centre: tuple[float, float, float] = parameter((0.0, 0.0, 0.0), "centre of the core (container frame)")
    axis: tuple[float, float, float] = parameter((0.0, 0.0, 0.0), "axis of a cylindrical core ([0, 0, 0]: a ball)")
    kind = "core_shell"
    count = 2
    names = ("core", "shell")

    def labels(self, points, fill):
        d = points - np.asarray(self.centre, dtype=float)[:, None]
        if np.any(np.asarray(self.axis, dtype=float) != 0):
            a = _unit(self.axis, "axis")
            d = d - np.outer(a, a @ d)
        return (np.sqrt((d**2).sum(axis=0)) >= self.radius).astype(np.int64)


BUILTIN_PATTERNS = {cls.kind: cls for cls in (Halves, Layers, Octants, CoreShell)}


@dataclass(frozen=True)
class SpeciesSpec:
    """The checked ``[species]`` section: the built pattern, the species' names, the Lacey sample side (cells).

    ``layer`` is the flowing layer's rule (``stratified``, the model's; ``mixed``, an upper
    bound on mixing) and ``diffusivity`` the layer's physical diffusion (m^2 per radian of
    rotation; 0: none, the flow alone).
    """

    pattern: object
    names: tuple[str, ...]
    sample: int
    layer: str = "stratified"
    diffusivity: float = 0.0

    @property
    def count(self) -> int:
        return len(self.names)


def initial_volumes(pattern, points: np.ndarray, fill: np.ndarray, count: int) -> np.ndarray:
    """The species' volumes (count, n) of cells with centres ``points`` (3, n) and fill ``fill``: one species a cell.

    Raises :class:`PatternError` when the pattern labels a cell outside ``0..count-1``.
    """
    labels = np.asarray(pattern.labels(points, fill), dtype=np.int64)
    if labels.shape != fill.shape:
        raise PatternError(f"pattern {pattern.kind!r} returned {labels.shape} labels for {fill.shape[0]} cells")
    if labels.size and (labels.min() < 0 or labels.max() >= count):
        raise PatternError(f"pattern {pattern.kind!r} labelled a cell {int(labels.max())}, outside 0..{count - 1}")
    out = np.zeros((count, fill.shape[0]))
    out[labels, np.arange(fill.shape[0])] = fill
    return out


__all__ = ["BUILTIN_PATTERNS", "Halves", "Layers", "Octants", "CoreShell", "SpeciesSpec", "PatternError",
           "initial_volumes", "MAX_SPECIES", "COMMON_KEYS"]
