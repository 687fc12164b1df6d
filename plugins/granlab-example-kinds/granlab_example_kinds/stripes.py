"""granlab plugin: the species pattern ``stripes``, parallel stripes of ``width`` taking turns."""

from dataclasses import dataclass

import numpy as np

import granlab
from granlab.mixing.patterns import MAX_SPECIES, PatternError
from granlab.parameters import VECTOR, parameter
from granlab.plugins import SpeciesPatternKind


@dataclass(frozen=True)
class Stripes:
    """Stripes across ``normal``, ``width`` wide, of ``stripes`` species in turn (species 0 from the origin on)."""

    normal: tuple[float, float, float] = parameter((1.0, 0.0, 0.0), "the direction across the stripes",
                                                   type=VECTOR)
    width: float = parameter(0.25, "width of a stripe (container-frame length)", low=0.0, low_open=True)
    stripes: int = parameter(2, "number of species taking turns", low=2, high=MAX_SPECIES)
    kind = "stripes"

    def __post_init__(self):
        if not np.linalg.norm(self.normal) > 0:
            raise PatternError("species.normal must not be the zero vector")

    @property
    def count(self) -> int:
        return self.stripes

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f"stripe{i}" for i in range(self.stripes))

    def labels(self, points, fill):
        """The species of each cell's material: which stripe its centre ``points[:, i]`` lies in."""
        normal = np.asarray(self.normal, dtype=float) / np.linalg.norm(self.normal)
        across = np.tensordot(normal, points, axes=1) / self.width
        return np.mod(np.floor(across), self.stripes).astype(np.int64)


@granlab.hookimpl
def granlab_species_patterns():
    return [SpeciesPatternKind.of(Stripes)]
