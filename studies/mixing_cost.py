"""The cost of species per flowing step, relative to the solver's step (same process).

For each scene: the run with ``[species]`` records the solver's time per step
(``wall_seconds``) and the time spent moving and measuring the species
(``species_seconds``, all steps); the ratio per flowing step is the species' seconds over
the solver's seconds on the steps that moved material.  The same scene without species is
run in the same process, in alternating order, as a check on the loop's total.  Timings
are noisy wherever other work shares the cores: read the ratios, not the milliseconds.

    NUMBA_NUM_THREADS=1 python studies/mixing_cost.py > reports/mixing_cost/README.md
"""

from __future__ import annotations

import copy
import time

import numpy as np

from granlab.simulation import run_scene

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
    print("# Cost of species per flowing step\n")
    print("`NUMBA_NUM_THREADS=1 python studies/mixing_cost.py`; ratios within one process, timings noisy "
          "(on a loaded machine).\n")
    print("| scene | flowing steps | solver ms / flowing step | species ms / flowing step | ratio | "
          "solver ms / flowing step without species | loop s with species | loop s without | loop ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for name, d in SCENES.items():
        plain = {k: v for k, v in d.items() if k != "species"}
        loops = {}
        for label, scene in (("with", d), ("without", plain), ("with2", d), ("without2", plain)):
            start = time.perf_counter()
            ds = run_scene(scene)
            loops[label] = float(ds.attrs["loop_seconds"])
            flowing = ds.moved_volume.values > 0
            if label == "with2":
                solver = float(ds.wall_seconds.values[flowing].sum())
                species = float(ds.attrs["species_seconds"])
                nflow = int(flowing.sum())
            if label == "without2":
                plain_solver = float(ds.wall_seconds.values[flowing].sum()) / int(flowing.sum())
        with_s = min(loops["with"], loops["with2"])
        without_s = min(loops["without"], loops["without2"])
        print(f"| {name} | {nflow} | {1e3 * solver / nflow:.2f} | {1e3 * species / nflow:.2f} | "
              f"{species / solver:.3f} | {1e3 * plain_solver:.2f} | {with_s:.2f} | {without_s:.2f} | "
              f"{with_s / without_s:.3f} |")
        rows.append((name, d))
    print("\nMarkers (sub-cell species): memory of the marker places, all open cells.\n")
    print("| scene | open cells | species | marker places | MB | bytes a place |")
    print("|---|---|---|---|---|---|")
    for name, d in rows:
        from granlab.mixing.field import SpeciesField
        from granlab.scene import scene_from_dict
        from granlab.simulation import build_run

        scene = scene_from_dict(d)
        run = build_run(scene)
        field = SpeciesField.initial(run.solver, scene.species.pattern, scene.species.count, run.initial_fill,
                                     run.grid)
        places = field.markers.parcel.shape[0] * field.markers.parcel.shape[1]
        print(f"| {name} | {field.index.size} | {scene.species.count} | {places} | "
              f"{field.markers.nbytes / 1e6:.1f} | {field.markers.nbytes / places:.0f} |")


if __name__ == "__main__":
    main()
