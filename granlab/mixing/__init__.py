"""Species: what the material is made of, how each step moves it, and how well it is mixed.

Eq. 14 says how much material a step moves, not which; this subpackage carries the
identity of the material through the run (``docs/mixing.md``):

* :mod:`~granlab.mixing.patterns` -- the initial patterns of species (``[species] kind``);
* :mod:`~granlab.mixing.column_transport` -- the species' move with a step of ``newton``
  (the reduced form's segments), and :class:`SpeciesField`, the species of a run;
* :mod:`~granlab.mixing.cell_transport` -- the same with a step of ``alg2`` (its 3-D face
  fluxes);
* :mod:`~granlab.mixing.measures` -- intensity of segregation, Lacey index, unreached
  volume, the fitted time constant and bias;
* :mod:`~granlab.mixing.run` -- a run's species through the time loop (moved, measured,
  kept at the snapshots);
* :mod:`~granlab.mixing.tracers` -- tracer particles: seeded from ``[tracers]``, moved by
  :func:`tracer_motion`, their positions, surface visits and return intervals.

The measures and the tracers' motion are re-exported here: ``from granlab.mixing import
MixingMeter, tracer_motion``.
"""

from .measures import (MixingMeter, MixingRecords, block_sums, fit_tau_bias, segregated_variance,  # noqa: F401
                       variance)
from .tracers import tracer_motion  # noqa: F401

__all__ = ["MixingMeter", "MixingRecords", "block_sums", "fit_tau_bias", "segregated_variance", "tracer_motion",
           "variance"]
