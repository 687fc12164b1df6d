"""The species of a run on a solver's open cells, moved along by each step of the solver.

:class:`SpeciesField` holds each open cell's species volumes and, under the default
stratified layer, the sub-cell markers they are made of (:mod:`granlab.mixing.markers`);
:func:`transport_for` picks the solver's own transport (``newton``: its segments,
:mod:`granlab.mixing.column_transport`; ``alg2``: its 3-D face fluxes,
:mod:`granlab.mixing.cell_transport`; ``auto`` builds one of the two).

**The untouched volume.**  A hidden tracer, the material no step has yet moved, starts as
all of the material and is carried like a species that no deposit replenishes: its volume
is the volume never yet reached by the flow (:mod:`granlab.mixing.measures`).
"""

from __future__ import annotations

import math

import numpy as np

from .layer import STRATUM, LayerWork
from .markers import CAPACITY, Markers

#: the species.layer rules: the model's (thin-layer theory) and an upper bound on mixing
LAYERS = ("stratified", "mixed")
#: the layer keeps its material's place across the stream where the flow splits (granlab.mixing.layer.stream_geometry)
LATERAL = True


class SpeciesError(ValueError):
    """Species asked of a solver that cannot carry them."""


def _column_transport(solver):
    from .column_transport import ColumnTransport

    return ColumnTransport(solver)


def _cell_transport(solver):
    from .cell_transport import CellTransport

    return CellTransport(solver)


#: solver name -> the species' transport of its steps
TRANSPORTS = {"newton": _column_transport, "alg2": _cell_transport}


def transport_for(solver):
    """The species' transport of ``solver``'s steps, chosen by the solver (``auto`` builds one of the two).

    ``newton``: its segments as the flowing layer's nodes; ``alg2``: its band cells.  Any
    other solver raises :class:`SpeciesError`.
    """
    name = getattr(solver, "name", type(solver).__name__)
    make = TRANSPORTS.get(name)
    if make is None or not hasattr(solver, "last_transport"):
        raise SpeciesError(f"species need solver newton or alg2 (or auto, which builds one of them); "
                           f"this run's solver is {name!r}")
    return make(solver)


def layer_spread(diffusivity: float, angle_step: float, cell: float) -> float:
    """The diffusion's spread across the layer in one step, in cells: ``sqrt(2 D dt) / h``.

    ``diffusivity`` D is in m^2 per radian of rotation (time is the rotation angle),
    ``angle_step`` dt in radians, ``cell`` h in metres.
    """
    return math.sqrt(2.0 * diffusivity * angle_step) / cell if diffusivity > 0 else 0.0


class SpeciesField:
    """The species' volumes on a solver's open cells, moved along by each step (``transport_for``).

    ``volume`` (count, n_open): cell volumes of each species in each open cell (order of
    ``index``, the transport's open cells); ``unreached`` (n_open,): the volume of each
    cell's material that no step has moved; ``markers``: the sub-cell markers (None under
    ``layer = "mixed"``).  ``layer`` is the rule of the flowing layer (``LAYERS``),
    ``spread`` the layer's diffusion a step, in cells (:func:`layer_spread`); ``lateral``:
    the stratified layer keeps its material's place across the stream where the flow splits
    (the default; False splits every stratum in proportion to the flows, kept to measure
    the difference: ``docs/mixing.md``).
    """

    def __init__(self, solver, volume: np.ndarray, layer: str = "stratified", spread: float = 0.0,
                 stratum: float = STRATUM, capacity: int = CAPACITY, lateral: bool = LATERAL):
        if layer not in LAYERS:
            raise ValueError(f"species layer must be one of {', '.join(LAYERS)}, got {layer!r}")
        self.solver = solver
        self.transport = transport_for(solver)
        self.index = self.transport.index
        self.volume = np.ascontiguousarray(volume, dtype=float)
        self.unreached = self.volume.sum(axis=0)
        self.layer = layer
        self.spread = float(spread)
        self.stratum = float(stratum)
        self.lateral = bool(lateral)
        self.markers = Markers.initial(self.volume, capacity) if layer == "stratified" else None
        self.layer_work = LayerWork()  # the stratified layer's room, kept from step to step
        self.pooled = 0.0  # what the last step routed through the pools (cell volumes)
        #: the open cells' fill (n_open,) after the last step that moved material, as its transport gathered it
        self.fill_open = None
        #: the open cells (indices into ``index``) whose fill the last step that moved material changed, as its
        #: transport lists them: every other open cell kept its fill and its species
        self.changed_cells = None
        #: tracers riding the layer (cell, offset, draw, moved arrays: granlab.mixing.motion), None without
        self.tracers = None

    def tracer_arrays(self):
        """The tracers' arrays for the layer's kernel (empty without tracers); their ``moved`` flags cleared."""
        if self.tracers is None:
            return (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.bool_))
        cell, offset, draw, moved = self.tracers
        moved[:] = False
        return cell, offset, draw, moved

    @classmethod
    def initial(cls, solver, pattern, count: int, fill: np.ndarray, grid, **options) -> "SpeciesField":
        """The pattern's species over the fill ``fill`` (z, y, x) of ``solver``'s grid (``options``: see the class)."""
        from .patterns import initial_volumes

        index = transport_for(solver).index
        x, y, z = grid.centres()
        shape = fill.shape
        points = np.stack([np.broadcast_to(a, shape).ravel()[index] for a in (x, y, z)])
        return cls(solver, initial_volumes(pattern, points, fill.ravel()[index].astype(float), count), **options)

    def advance(self, fill: np.ndarray, up: np.ndarray | None = None) -> bool:
        """Move the species with the solver's last step, whose new fill (z, y, x) is ``fill`` and gravity's up ``up``.

        Returns whether anything changed (False, at no cost, after a step that moved nothing).
        """
        pooled = self.transport.advance(fill, self, up)
        if pooled is None:
            return False
        self.pooled = pooled
        return True

    def concentration(self, fill_open: np.ndarray) -> np.ndarray:
        """Concentrations (count, n_open): each species' share of a cell's material, zero in empty cells."""
        out = np.zeros_like(self.volume)
        full = fill_open > 0
        out[:, full] = self.volume[:, full] / self.volume[:, full].sum(axis=0)
        return out


__all__ = ["LAYERS", "SpeciesError", "SpeciesField", "TRANSPORTS", "transport_for", "layer_spread"]
