"""Tracer particles carried by the stratified flowing layer: the motion a run's tracers follow.

A tracer is a point of the material: its open cell and its place in the cell (cells from
the cell's centre, container frame).  At rest it turns with the container, so neither
changes; when a step erodes the part of its cell it sits in, it enters the flowing layer
with the piece of its cell's eroded material it sits in (by the cell's material below
it), so at that material's place along the stream, and is laid down with the stratum it entered in
(:func:`granlab.mixing.layer.stratified_carry`): at a place within that stratum's volume,
drawn from a number the tracer carries (reproducible, and distributed as the material
is).  Where the flow splits it goes into the branch that takes the material at its own
place across the stream (the branch drawn by the flows' shares only where the layer
splits its strata in proportion).  A tracer thus goes where the material around it goes.

The layer needs the step's markers, so the motion keeps a field of its own: one species,
all the material, carried exactly as a run's species are (a run with tracers and no
``[species]`` works the same).
"""

from __future__ import annotations

import numpy as np

from .field import SpeciesField


class TracerMotion:
    """The motion of a run's tracers: ``move(cell, offset, fill)`` after each step of ``solver``."""

    def __init__(self, solver, initial_fill: np.ndarray):
        from .field import transport_for

        index = transport_for(solver).index
        material = np.ascontiguousarray(initial_fill.ravel()[index], dtype=float)[None, :]
        self.field = SpeciesField(solver, material)
        self.index = self.field.index

    def move(self, cell: np.ndarray, offset: np.ndarray, fill: np.ndarray, draw: np.ndarray | None = None,
             up: np.ndarray | None = None) -> np.ndarray:
        """Carry the tracers (``cell`` open-cell indices, ``offset`` (N, 3) cells) with the last step, in place.

        ``fill`` is the step's new fill (z, y, x); ``draw`` (N,) the tracers' numbers in
        [0, 1) (kept by the caller between steps; default: spread by the golden ratio).
        Returns which tracers the step's layer carried (bool, N).
        """
        if draw is None:
            if not hasattr(self, "_draw") or self._draw.shape[0] != cell.shape[0]:
                self._draw = (np.arange(cell.shape[0]) * 0.6180339887498949 + 0.5) % 1.0
            draw = self._draw
        moved = np.zeros(cell.shape[0], np.bool_)
        self.field.tracers = (cell, offset, draw, moved)
        try:
            self.field.advance(fill, up)
        finally:
            self.field.tracers = None
        return moved


class SharedMotion:
    """The motion of tracers riding a run's own species field: no second layer a step.

    The tracers' arrays are attached to ``field`` once (:meth:`attach`), so each of the
    species' steps (``SpeciesField.advance``, which runs before the tracers' record in the
    time loop) moves them in the same kernel call; :meth:`move` then only reports which
    the step carried.
    """

    def __init__(self, field: SpeciesField):
        self.field = field
        self.index = field.index
        self._arrays = None

    def attach(self, cell: np.ndarray, offset: np.ndarray) -> None:
        """Let the field's steps carry the tracers ``cell``, ``offset`` (in place)."""
        draw = (np.arange(cell.shape[0]) * 0.6180339887498949 + 0.5) % 1.0
        self._arrays = (cell, offset, draw, np.zeros(cell.shape[0], np.bool_))
        self.field.tracers = self._arrays

    def move(self, cell, offset, fill=None, draw=None, up=None) -> np.ndarray:
        """Which tracers the step the field just took carried (they were moved then)."""
        if self._arrays is None or self._arrays[0] is not cell or self._arrays[1] is not offset:
            raise ValueError("SharedMotion.move: attach() these tracers' arrays first")
        if self.field.solver.last_transport is None:  # the step moved nothing: the field did not run its layer
            return np.zeros(cell.shape[0], np.bool_)
        return self._arrays[3].copy()


def tracer_motion(run, field: SpeciesField | None = None):
    """The motion of ``run``'s tracers (a :class:`granlab.simulation` run: its solver and initial fill).

    With the run's species ``field``, the tracers ride its layer (:class:`SharedMotion`:
    the caller attaches them); without, a field of one species of its own carries them.
    """
    if field is not None:
        return SharedMotion(field)
    return TracerMotion(run.solver, run.initial_fill)


__all__ = ["TracerMotion", "SharedMotion", "tracer_motion"]
