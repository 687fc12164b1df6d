"""Where a species step's time goes: the phases of ``SpeciesRun.after_step`` for the cost study's scenes.

Runs a scene of ``studies/mixing_cost.py`` (a warm-up run first, so nothing compiles
while timed) with each function a species step of ``newton`` calls wrapped in a timer of
processor time, and prints the milliseconds per flowing step of each phase:

* ``flux pockets`` (``columns.flux_pockets`` on the fluxes' sizes), ``edge flows``,
  ``balanced flows``, ``downhill order``: the flow graph the layer sweeps;
* ``layer kernel``: ``layer.stratified_carry`` (erosion, the sweep, settling);
* ``rest of carry``: the window's changes of material, the heights of the window cells,
  the sort by height (what ``column_transport.carry`` does itself);
* ``advance, outside carry``: the new fill gathered on the open cells;
* ``measures``: ``MixingRecords.record`` (species volumes, intensity, Lacey index, ...);
* ``after_step, rest``: what ``after_step`` does besides.

    NUMBA_NUM_THREADS=1 python studies/mixing_species_phases.py [sphere|drum] [revolutions]

The kernel's own phases: ``studies/mixing_layer_capture.py`` saves its arguments on chosen
steps for replaying it.  Processor time is what a process spent on a core; on a machine
shared with other work it still varies with what the caches hold: compare phases within
one run.
"""

from __future__ import annotations

import copy
import os
import sys
import time
from collections import defaultdict

import granlab.mixing.column_transport as ct
import granlab.mixing.run as species_run
from granlab.simulation import run_scene

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mixing_cost import SCENES  # noqa: E402

SECONDS = defaultdict(float)


def _timed(label, fn):
    def wrapper(*args, **kwargs):
        start = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            SECONDS[label] += time.process_time() - start
    return wrapper


def _instrument():
    ct.C.flux_pockets = _timed("flux pockets", ct.C.flux_pockets)
    ct.edge_flows = _timed("edge flows", ct.edge_flows)
    ct.balanced_flows = _timed("balanced flows", ct.balanced_flows)
    ct.downhill_order = _timed("downhill order", ct.downhill_order)
    ct.stratified_carry = _timed("layer kernel", ct.stratified_carry)
    ct.carry = _timed("carry", ct.carry)
    ct.ColumnTransport.advance = _timed("advance", ct.ColumnTransport.advance)
    species_run.MixingRecords.record = _timed("measures", species_run.MixingRecords.record)
    species_run.SpeciesRun.after_step = _timed("after_step", species_run.SpeciesRun.after_step)


def main():
    which = sys.argv[1] if len(sys.argv) > 1 else "sphere"
    name = next(k for k in SCENES if k.startswith(which))
    scene = copy.deepcopy(SCENES[name])
    if len(sys.argv) > 2:
        scene["rotation"]["revolutions"] = float(sys.argv[2])
    warm = copy.deepcopy(scene)
    warm["rotation"]["revolutions"] = 0.3
    run_scene(warm)
    _instrument()
    SECONDS.clear()
    ds = run_scene(scene)
    flowing = ds.moved_volume.values > 0
    nflow = int(flowing.sum())
    s = {k: 1e3 * v / nflow for k, v in SECONDS.items()}
    graph = ("flux pockets", "edge flows", "balanced flows", "downhill order")
    rows = [(k, s.get(k, 0.0)) for k in graph]
    rows.append(("layer kernel", s["layer kernel"]))
    rows.append(("rest of carry", s["carry"] - s["layer kernel"] - sum(s.get(k, 0.0) for k in graph)))
    rows.append(("advance, outside carry", s["advance"] - s["carry"]))
    rows.append(("measures", s["measures"]))
    rows.append(("after_step, rest", s["after_step"] - s["advance"] - s["measures"]))
    print(f"# {name}: {nflow} flowing steps, processor ms a flowing step\n")
    print("| phase | ms | share |")
    print("|---|---|---|")
    for k, v in rows:
        print(f"| {k} | {v:.2f} | {v / s['after_step']:.0%} |")
    print(f"| all (after_step) | {s['after_step']:.2f} | |")
    solver = 1e3 * float(ds.wall_seconds.values[flowing].sum()) / nflow
    print(f"\nsolver {solver:.2f} ms a flowing step (wall), species (wall) "
          f"{1e3 * float(ds.attrs['species_seconds']) / nflow:.2f} ms")


if __name__ == "__main__":
    main()
