"""The cost of species per flowing step, relative to the solver's step (same process).

For each scene: the run with ``[species]`` records the solver's time per step
(``wall_seconds``) and the time spent moving and measuring the species
(``species_seconds``, all steps); the ratio per flowing step is the species' seconds over
the solver's seconds on the steps that moved material, and the species' share of the whole
flowing step (solver and species together: the reading of "species <= 30 % of a flowing
step").  The same scene without species is
run in the same process, in alternating order, as a check on the loop's total.  Timings
are noisy wherever other work shares the cores: read the ratios, not the milliseconds.
The last column runs the scene once more with the layer's kernel as it was before its sweep
was made faster (``tests/stratified_reference.py``), in the same process, for the
comparison the timings' noise allows.  The memory table gives the markers' places and the
room the stratified layer's kernel keeps between steps (``LayerWork``, as large as the
run's largest step needed).

    NUMBA_NUM_THREADS=1 python studies/mixing_cost.py > reports/mixing_cost/README.md
"""

from __future__ import annotations

import copy
import os
import sys

import numpy as np

import granlab.mixing.column_transport as column_transport
import granlab.mixing.run as species_run
from granlab.simulation import run_scene

_fields = []  # the species field of each run, for the layer's room after it
_init = species_run.SpeciesRun.__init__


def _keep_field(self, *args, **kwargs):
    _init(self, *args, **kwargs)
    _fields.append(self.field)


species_run.SpeciesRun.__init__ = _keep_field
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import stratified_reference  # noqa: E402

_kernel = column_transport.stratified_carry


def _reference_kernel(*args):
    """The reference kernel, with the arguments of ``stratified_carry`` (its ``work`` room dropped)."""
    return stratified_reference.stratified_carry(*args[:27])

SCENES = {
    "drum n=48 fill 0.5, 60 steps/rev, 3 rev": {
        "container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": 0.5},
        "grid": {"n": 48}, "output": {"every": 30},
        "rotation": {"axis": [0, 1, 0], "steps_per_revolution": 60, "revolutions": 3},
        "species": {"kind": "halves", "normal": [1, 0, 0]}},
    "sphere n=48 fill 0.5, bi-axial 90/90, 60 steps/rev, 3 rev": {
        "container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5},
        "grid": {"n": 48}, "output": {"every": 30},
        "rotation": {"kind": "sequence", "segments": [{"axis": [1, 0, 0], "angle": 90.0},
                                                       {"axis": [0, 1, 0], "angle": 90.0}],
                     "steps_per_revolution": 60, "revolutions": 3},
        "species": {"kind": "octants"}},
}


def main():
    warm = copy.deepcopy(next(iter(SCENES.values())))
    warm["rotation"]["revolutions"] = 0.5
    run_scene(warm)  # compile and cache every kernel first
    column_transport.stratified_carry = _reference_kernel
    run_scene(warm)
    column_transport.stratified_carry = _kernel
    print("# Cost of species per flowing step\n")
    print("`NUMBA_NUM_THREADS=1 python studies/mixing_cost.py`; ratios within one process, timings noisy "
          "(on a loaded machine).\n")
    print("| scene | flowing steps | solver ms / flowing step | species ms / flowing step | ratio species / solver | "
          "share of the flowing step, species / (solver + species) | "
          "solver ms / flowing step without species | loop s with species | loop s without | loop ratio | "
          "ratio, the reference kernel |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for name, d in SCENES.items():
        plain = {k: v for k, v in d.items() if k != "species"}
        loops = {}
        for label, scene in (("with", d), ("without", plain), ("with2", d), ("without2", plain), ("reference", d)):
            column_transport.stratified_carry = _reference_kernel if label == "reference" else _kernel
            ds = run_scene(scene)
            loops[label] = float(ds.attrs["loop_seconds"])
            flowing = ds.moved_volume.values > 0
            if label == "with2":
                solver = float(ds.wall_seconds.values[flowing].sum())
                species = float(ds.attrs["species_seconds"])
                nflow = int(flowing.sum())
                room = _fields[-1].layer_work.nbytes
            if label == "without2":
                plain_solver = float(ds.wall_seconds.values[flowing].sum()) / int(flowing.sum())
            if label == "reference":
                reference = float(ds.attrs["species_seconds"]) / float(ds.wall_seconds.values[flowing].sum())
        column_transport.stratified_carry = _kernel
        with_s = min(loops["with"], loops["with2"])
        without_s = min(loops["without"], loops["without2"])
        print(f"| {name} | {nflow} | {1e3 * solver / nflow:.2f} | {1e3 * species / nflow:.2f} | "
              f"{species / solver:.3f} | {species / (solver + species):.3f} | {1e3 * plain_solver:.2f} | {with_s:.2f} | {without_s:.2f} | "
              f"{with_s / without_s:.3f} | {reference:.3f} |")
        rows.append((name, d, room))
    print("\nMarkers (sub-cell species): memory of the marker places, all open cells, and the room the layer's kernel "
          "keeps between steps (after the run).\n")
    print("| scene | open cells | species | marker places | MB | bytes a place | layer's room MB | "
          "MB per million places, markers + room |")
    print("|---|---|---|---|---|---|---|---|")
    for name, d, room in rows:
        from granlab.mixing.field import SpeciesField
        from granlab.scene import scene_from_dict
        from granlab.simulation import build_run

        scene = scene_from_dict(d)
        run = build_run(scene)
        field = SpeciesField.initial(run.solver, scene.species.pattern, scene.species.count, run.initial_fill,
                                     run.grid)
        places = field.markers.parcel.shape[0] * field.markers.parcel.shape[1]
        print(f"| {name} | {field.index.size} | {scene.species.count} | {places} | "
              f"{field.markers.nbytes / 1e6:.1f} | {field.markers.nbytes / places:.0f} | {room / 1e6:.1f} | "
              f"{(field.markers.nbytes + room) / places:.0f} |")


if __name__ == "__main__":
    main()
