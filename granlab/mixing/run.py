"""A run's species through the time loop: the field, its measures per step and its snapshots.

:func:`species_run` builds one for a scene with ``[species]`` (None without: the loop then
does nothing more); ``after_step`` moves the species with the solver's step and records
the measures, ``dataset_part`` hands the dataset its species variables
(:func:`granlab.dataset.species_variables`).
"""

from __future__ import annotations

import time

import numpy as np

from ..dataset import species_variables
from .measures import MixingMeter, MixingRecords, fit_tau_bias
from ..scene import SceneError
from .field import SpeciesError, SpeciesField, layer_spread


class SpeciesRun:
    """The species of one run: moved after every step, measured, kept at the snapshot steps."""

    def __init__(self, scene, run):
        spec = scene.species
        try:
            spread = layer_spread(spec.diffusivity, 2.0 * np.pi / scene.steps_per_revolution, run.grid.h)
            self.field = SpeciesField.initial(run.solver, spec.pattern, spec.count, run.initial_fill, run.grid,
                                              layer=spec.layer, spread=spread)
        except SpeciesError as e:
            raise SceneError(scene.source, "species", str(e)) from None
        self.spec = spec
        self.config = scene.config["species"]
        self.shape = run.initial_fill.shape
        self.index = self.field.index
        self.meter = MixingMeter(self.shape, self.index, spec.sample, self.field.volume)
        self.records = MixingRecords.empty(scene.n_steps, spec.count)
        self.snapshots = []
        self.seconds = 0.0  # spent moving and measuring the species, all steps
        self.records.record(0, self.meter, self.field, run.initial_fill.ravel()[self.index], True)

    def after_step(self, k: int, fill: np.ndarray, snapshot: bool) -> None:
        """Move the species with step ``k`` (new fill ``fill``) and record the measures; keep a snapshot if asked."""
        start = time.perf_counter()
        changed = self.field.advance(fill)
        if changed:
            fill_open = self.field.fill_open  # gathered once, by the transport
        else:
            fill_open = fill.ravel()[self.index] if snapshot else None
        self.records.record(k, self.meter, self.field, fill_open, changed)
        self.seconds += time.perf_counter() - start
        if snapshot:
            self.keep(fill_open)

    def keep(self, fill_open: np.ndarray) -> None:
        """Keep the concentrations now (float32, full grid)."""
        self.snapshots.append(self.meter.grid(self.field.concentration(fill_open)).astype(np.float32))

    def dataset_part(self, records, cell: float) -> dict:
        """The species variables of the run dataset (``records``: the loop's StepRecords, for the fit's time axis)."""
        revolutions = records.time / (2.0 * np.pi)
        tau_bias = fit_tau_bias(revolutions, self.records.segregation_intensity, records.moved_volume)
        part = species_variables(self.spec.names, self.records, np.stack(self.snapshots), self.spec.sample,
                                 self.config, cell, tau_bias)
        part["attrs"]["species_seconds"] = self.seconds
        lattice = getattr(self.field.solver, "lattice_axes", None)
        if lattice is not None:  # newton: whether its lattice followed the flow (docs/mixing.md)
            part["attrs"]["species_lattice"] = lattice
        return part


def species_note(ds) -> str | None:
    """The run summary's word on its species: the layer, the diffusivity, whether the grid's own mixing exceeds it, and
    whether a step's wedge is thicker than the layer orders (:func:`step_wedge`, ``WEDGE_MAX``).

    The stratified layer's own mixing is about a third of a cell a pass through the layer
    (``GRID_MIXING``, measured on the drum's exact cases); a diffusivity whose spread in a
    step, ``sqrt(2 D dt)``, is below it is therefore swamped by the grid's.  None for a run
    without species.
    """
    config = ds.attrs.get("species_config")
    if config is None:
        return None
    import json

    c = json.loads(config)
    layer = c.get("layer", "stratified")
    if layer == "mixed":
        return "species: mixed layer (an upper bound on mixing, not the model's answer)"
    note = _species_layer_note(ds, c)
    lattice = ds.attrs.get("species_lattice")
    if lattice is not None:
        note = f"{note}; lattice {LATTICE_WORDS.get(lattice, lattice)}"
    wedge = _wedge_note(ds)
    return note if wedge is None else f"{note}; {wedge}"


#: the stratified layer's own mixing a pass through the layer, in cells: the rms change of a tracer's distance from a
#: drum's axis in one pass (docs/mixing.md, "Within a node"), which a diffusivity's spread a step must exceed to show
GRID_MIXING = 0.36

#: the thickest wedge a step may erode at the rim before the step adds to the layer's own mixing, in cells: the layer
#: orders material node by node, and a node (a column of the solver's lattice) holds its cells only to about a cell,
#: so a wedge thicker than this is laid down out of order across nodes (docs/mixing.md, "The step's wedge")
WEDGE_MAX = 0.5

#: the run summary's words for the newton solver's lattice in a run with species
LATTICE_WORDS = {"flow": "along the flow", "carried": "carried (not turned with the flow)"}


def _species_layer_note(ds, c) -> str:
    D = float(c.get("diffusivity", 0.0))
    cell = float(ds.attrs.get("cell_size", 0.0)) or float(abs(ds.x.values[1] - ds.x.values[0]))
    spread = layer_spread(D, 2.0 * np.pi / int(ds.attrs["steps_per_revolution"]), cell)
    if D == 0:
        return (f"species: stratified layer, no diffusion (the flow alone); the grid's own mixing is about "
                f"{GRID_MIXING:g} of a cell ({GRID_MIXING * cell:.2g} m) a pass")
    if spread < GRID_MIXING:
        return (f"species: stratified layer, diffusivity {D:g} m2/rad; its spread a step ({spread * cell:.2g} m) is "
                f"below the grid's own mixing, about {GRID_MIXING:g} of a cell ({GRID_MIXING * cell:.2g} m) a pass: "
                "refine the grid to see it")
    return f"species: stratified layer, diffusivity {D:g} m2/rad (spread {spread * cell:.2g} m a step)"


def step_wedge(cells_across: int, steps_per_revolution: int) -> float:
    """The wedge a step erodes at the rim, in cells: a turn of ``2 pi / steps`` at half the grid's widest extent."""
    return 0.5 * cells_across * 2.0 * np.pi / steps_per_revolution


def _wedge_note(ds) -> str | None:
    """The summary's word where a step's wedge at the rim exceeds ``WEDGE_MAX`` cells (None where it does not)."""
    across = max(int(ds.sizes.get(d, 0)) for d in ("x", "y", "z"))
    steps = int(ds.attrs["steps_per_revolution"])
    wedge = step_wedge(across, steps)
    if wedge <= WEDGE_MAX:
        return None
    enough = int(np.ceil(step_wedge(across, 1) / WEDGE_MAX))  # the steps a revolution whose wedge is WEDGE_MAX
    return (f"a step turns the rim by {wedge:.2g} cells, more than the layer orders within a step "
            f"(about {WEDGE_MAX:g}): the step adds to the grid's own mixing; steps_per_revolution >= {enough} "
            "keeps it below")


def species_run(scene, run) -> SpeciesRun | None:
    """The species of ``scene``'s run, None when the scene declares none."""
    return SpeciesRun(scene, run) if getattr(scene, "species", None) is not None else None
