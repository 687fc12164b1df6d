"""Species with solver alg2: exactness, cost per step, and the mixing curve against newton's on one drum.

Per scene (run by hand, step by step, so every step is checked): the largest drift of a
species' volume over the run (of the material), the largest gap between a cell's species
and its fill, the most negative species volume, the volume through the pool, the number
of flowing steps, and the time of the species' transport per flowing step against the
solver's (same process; timings are noisy where other jobs share the cores: read the ratio).  Then the
drum is run with both solvers and the intensity of segregation, the Lacey index and the
unreached volume are printed at a few fractions of a revolution.

    NUMBA_NUM_THREADS=1 python studies/mixing_alg2.py > reports/mixing_alg2/README.md
"""

from __future__ import annotations

import math
import sys
import time
import warnings

import numpy as np

from granlab.mixing import MixingMeter
from granlab.scene import scene_from_dict
from granlab.simulation import build_run
from granlab.mixing.field import SpeciesField


def drum(n, solver, revolutions=1.0):
    return {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": 0.5},
            "grid": {"n": n}, "solver": {"kind": solver},
            "rotation": {"axis": [0, 1, 0], "steps_per_revolution": 40, "revolutions": revolutions},
            "species": {"kind": "halves", "normal": [1, 0, 0]}}


def core_shell_drum(n, solver, revolutions=1.0):
    """The drum a third full with a coaxial core: the stratified layer keeps it unmixed in the limit (I stays 1)."""
    return {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": 0.3},
            "grid": {"n": n}, "solver": {"kind": solver},
            "rotation": {"axis": [0, 1, 0], "steps_per_revolution": 40, "revolutions": revolutions},
            "species": {"kind": "core_shell", "radius": 0.35, "axis": [0, 1, 0]}}


SCENES = {
    "drum n=16 fill 0.5, halves, 40 steps/rev, 1 rev": drum(16, "alg2"),
    "sphere n=16 fill 0.5, octants, axis (1, 2, 1), 24 steps/rev, 1 rev": {
        "container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5}, "grid": {"n": 16},
        "solver": {"kind": "alg2"}, "species": {"kind": "octants"},
        "rotation": {"axis": [1, 2, 1], "steps_per_revolution": 24, "revolutions": 1}},
    "pyramid n=16 fill 0.3, 3 layers, axis (1, 1, 0), 24 steps/rev, 1 rev": {
        "container": {"kind": "pyramid", "base": 1.0, "height": 1.0}, "material": {"fill": 0.3}, "grid": {"n": 16},
        "solver": {"kind": "alg2"}, "species": {"kind": "layers", "layers": 3},
        "rotation": {"axis": [1, 1, 0], "steps_per_revolution": 24, "revolutions": 1}},
}


def run(d):
    """Step scene ``d`` by hand with species; returns the checks, the timings and the per-step measures."""
    scene = scene_from_dict(d)
    r = build_run(scene)
    spec = scene.species
    field = SpeciesField.initial(r.solver, spec.pattern, spec.count, r.initial_fill, r.grid)
    meter = MixingMeter(r.initial_fill.shape, field.index, spec.sample, field.volume)
    start = field.volume.sum(axis=1)
    material = float(start.sum())
    fill = r.initial_fill.copy()
    out = dict(drift=0.0, sum=0.0, low=0.0, pooled=0.0, flowing=0, solver=0.0, species=0.0,
               intensity=[1.0], lacey=[0.0], unreached=[material])
    for k in range(1, scene.n_steps + 1):
        up = np.asarray(scene.schedule.up(2 * math.pi * k / scene.steps_per_revolution), dtype=float)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = r.solver.step(fill, up)
        t1 = time.perf_counter()
        changed = field.advance(result.fill)
        t2 = time.perf_counter()
        fill = result.fill
        f = fill.ravel()[field.index]
        if changed:
            out["flowing"] += 1
            out["solver"] += t1 - t0
            out["species"] += t2 - t1
            out["pooled"] = max(out["pooled"], field.pooled / material)
        out["drift"] = max(out["drift"], float(np.abs(field.volume.sum(axis=1) - start).max()) / material)
        out["sum"] = max(out["sum"], float(np.abs(field.volume.sum(axis=0) - f).max()))
        out["low"] = min(out["low"], float(field.volume.min()))
        out["intensity"].append(meter.intensity(field.volume, f))
        out["lacey"].append(meter.lacey(field.volume, f))
        out["unreached"].append(float(field.unreached.sum()))
    out["material"] = material
    return out


def flow_below_surface(d):
    """The share of alg2's face flow (sum of |net face flow| over the steps) through faces between full cells."""
    from scipy import ndimage

    from granlab.mixing.cell_transport import face_flows

    scene = scene_from_dict(d)
    r = build_run(scene)
    fill = r.initial_fill.copy()
    below = total = 0.0
    for k in range(1, scene.n_steps + 1):
        up = np.asarray(scene.schedule.up(2 * math.pi * k / scene.steps_per_revolution), dtype=float)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = r.solver.step(fill, up)
        if r.solver.last_transport is not None:
            cells, forward, F, signs, old, height = r.solver.last_transport
            a, b, flow, size = face_flows(F, forward, signs)
            full = (fill >= r.open_frac - 1e-9) & (r.open_frac > 0)
            depth = ndimage.distance_transform_cdt(full, metric="chessboard").ravel()[cells]
            deep = np.minimum(depth[a], depth[b]) >= 1
            below += float(np.abs(flow[deep]).sum())
            total += float(np.abs(flow).sum())
        fill = result.fill
    return below / total


def main():
    run(drum(12, "alg2", 0.25))  # compile
    run(drum(12, "newton", 0.25))
    print("# Species with solver alg2\n")
    print("`NUMBA_NUM_THREADS=1 python studies/mixing_alg2.py`; every step checked; timings noisy (2 shared cores): "
          "read the ratio.\n")
    print("| scene | flowing steps | max species drift (of the material) | max abs(species sum - fill) (cell volumes) "
          "| min species volume | max pooled (of the material) | solver ms / flowing step | species ms / flowing step "
          "| ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, d in SCENES.items():
        o = run(d)
        fl = max(o["flowing"], 1)
        print(f"| {name} | {o['flowing']} | {o['drift']:.1e} | {o['sum']:.1e} | {o['low']:.1e} | {o['pooled']:.1e} "
              f"| {1e3 * o['solver'] / fl:.1f} | {1e3 * o['species'] / fl:.2f} | {o['species'] / max(o['solver'], 1e-12):.4f} |")
        sys.stdout.flush()
    share = flow_below_surface(drum(16, "alg2", 0.5))
    print(f"\nThe drum at n = 16, its first half revolution with alg2: {100 * share:.0f} % of the face flow "
          "(sum of |net flow| over the faces and steps) runs between two full cells.")
    against_newton(drum, "The half-full drum, halves",
                   "Drum, fill 0.5, halves split by the vertical plane through the axis, 40 steps a revolution.")
    against_newton(core_shell_drum, "The core-shell drum",
                   "Drum, fill 0.3, a coaxial core of radius 0.35 and its shell, 40 steps a revolution "
                   "(the stratified layer's limit: I = 1 throughout).")


def against_newton(make, title, what):
    """Both solvers on the scene ``make(n, solver)`` at n = 16 and 24: I, Lacey and unreached at fractions of a rev."""
    for n in (16, 24):
        print(f"\n## {title} at n = {n}: alg2 against newton\n")
        print(f"{what} Unreached: the fraction of the material no step has moved.\n")
        print("| revolutions | I newton | I alg2 | Lacey newton | Lacey alg2 | unreached newton | unreached alg2 |")
        print("|---|---|---|---|---|---|---|")
        a = run(make(n, "alg2"))
        b = run(make(n, "newton"))
        for k in (5, 10, 20, 30, 40):
            print(f"| {k / 40:.3g} | {b['intensity'][k]:.4f} | {a['intensity'][k]:.4f} | {b['lacey'][k]:.4f} "
                  f"| {a['lacey'][k]:.4f} | {b['unreached'][k] / b['material']:.4f} "
                  f"| {a['unreached'][k] / a['material']:.4f} |")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
