"""The step's wedge: how the layer's error in a half-full drum depends on the steps a revolution at fine grids.

    NUMBA_NUM_THREADS=1 python studies/mixing_step_wedge.py   # the last section of reports/mixing_step_wedge/README.md

A half-full drum (radius 0.5, length 1) turned about its own axis: after half a revolution
the model's species field is the field half a revolution earlier reflected through the axis
(every point crosses the surface once and is laid down at its mirror place, for any step
size: each step's eroded wedge is the mirror image of its deposit). The study reports

1. the share of the material whose species differs from that reflection after half a
   revolution from 0.25 revolutions (four layers across the axis, as
   ``reflection_mismatch`` of ``tests/test_stratified_layer.py``), at n = 32, 48, 64 and
   60, 120, 240 steps a revolution, and its split by distance from the axis (quarters of
   the radius), with the layer's strata at their default and at a fifth of it;
2. the same with the steps a revolution in proportion to n (240 at n = 32), so that a
   step's wedge is as many cells thick at every grid;
3. one step's map of depth at 1.25 revolutions: the markers relabelled by their distance
   above the step's new surface, in bands of half a cell, and where each band is laid
   down (its mean depth below the new surface, cells). The exact map lays a band at
   ``d`` above the surface at ``d`` below it.

At a fixed number of steps a revolution the wedge a step erodes is ``r tan(360 / steps)``
thick at the distance ``r`` from the axis: 1.6 cells at the rim at n = 32 and 60 steps,
3.4 at n = 64.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from granlab.mixing.field import SpeciesField
from granlab.mixing.layer import STRATUM
from granlab.mixing.measures import reflected_through_y_axis, share_off
from granlab.scene import scene_from_dict
from granlab.simulation import build_run

GRIDS = (32, 48, 64)
STEPS = (60, 120, 240)
BANDS = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, np.inf])


def drum(n, steps, revolutions, species):
    return {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": 0.5},
            "grid": {"n": n}, "rotation": {"axis": [0, 1, 0], "steps_per_revolution": steps,
                                           "revolutions": revolutions}, "species": species}


def turn(n, steps, revolutions, species, stratum, until=None):
    """Run the drum with its species: yields (k, scene, run, field, fill, up) after each step."""
    scene = scene_from_dict(drum(n, steps, revolutions, species))
    run = build_run(scene)
    fill = run.initial_fill.copy()
    field = SpeciesField.initial(run.solver, scene.species.pattern, scene.species.count, fill, run.grid,
                                 stratum=stratum)
    for k in range(1, scene.n_steps + 1):
        up = np.asarray(scene.schedule.up(2 * math.pi * k / steps), dtype=float)
        fill = run.solver.step(fill, up).fill
        field.advance(fill, up)
        yield k, scene, run, field, fill, up


def radii(run, field, fill):
    x, _, z = run.grid.centres()
    shape = fill.shape
    X = np.broadcast_to(x, shape).ravel()[field.index]
    Z = np.broadcast_to(z, shape).ravel()[field.index]
    return np.hypot(X, Z) / run.grid.h


def reflection(n, steps, stratum, t0=0.25):
    """(share off the reflection, its split by quarters of the radius, seconds)."""
    start = time.perf_counter()
    species = {"kind": "layers", "axis": [1, 0, 0.3], "layers": 4}
    k0 = round(t0 * steps)
    for k, scene, run, field, fill, up in turn(n, steps, t0 + 0.5, species, stratum):
        if k == k0:
            v0 = field.volume.copy()
    off = share_off(field.volume, reflected_through_y_axis(v0, field.index, fill.shape))
    total = field.volume.sum()
    r = radii(run, field, fill)
    edges = np.linspace(0, n / 2, 5)
    split = [float(off[(r >= a) & (r < b)].sum() / total) for a, b in zip(edges[:-1], edges[1:])]
    return float(off.sum() / total), split, time.perf_counter() - start


def surface_frame(run, field, fill, up, n):
    """Each open cell's centre (cells) and the signed distance of a point above the surface fitted to the fill."""
    x, y, z = run.grid.centres()
    shape = fill.shape
    centres = np.stack([np.broadcast_to(a, shape).ravel()[field.index] for a in (x, y, z)], axis=1) / run.grid.h
    along = np.cross(up, [0.0, 1.0, 0.0])
    along /= np.linalg.norm(along)
    f = fill.ravel()[field.index]
    part = (f > 0.05) & (f < 0.95) & (np.hypot(centres[:, 0], centres[:, 2]) < 0.42 * n)
    slope, level = np.polyfit(centres[part] @ along, centres[part] @ up, 1)
    normal = np.array([-slope, 1.0]) / math.hypot(slope, 1.0)

    def above(p):
        return np.stack([p @ along, p @ up], axis=-1) @ normal - level * normal[1]

    tangent = np.array([1.0, slope]) / math.hypot(slope, 1.0)
    return centres, above, (np.stack([centres @ along, centres @ up], axis=1) @ tangent)


def depth_map(n, steps, stratum, at=1.25):
    """Where one step lays each band of its wedge: {quarter of the radius: [(band, mean depth)]}."""
    species = {"kind": "layers", "axis": [1, 0, 0.3], "layers": len(BANDS)}
    k0 = round(at * steps)
    for k, scene, run, field, fill, up in turn(n, steps, at, species, stratum):
        pass
    new_up = np.asarray(scene.schedule.up(2 * math.pi * (k0 + 1) / steps), dtype=float)
    old = fill.ravel()[field.index].copy()
    new = run.solver.step(fill, new_up).fill
    centres, above, along = surface_frame(run, field, new, new_up, n)
    m = field.markers
    count = m.count
    for j in range(field.index.size):  # every marker labelled by the band of its own place
        for q in range(m.used[j]):
            v = m.parcel[j, q, :count].sum()
            d = float(above(centres[j] + m.offset[j, q]))
            band = 0 if d <= 0 else min(int(np.searchsorted(BANDS, d, side="right")), count - 1)
            m.parcel[j, q, :count] = 0.0
            m.parcel[j, q, band] = v
    field.volume[:] = m.cell_volumes()[0]
    field.advance(new, new_up)
    gain = new.ravel()[field.index] - old > 0
    depth = -above(centres)
    out = {}
    for lo, hi in [(0.0, 0.5), (0.5, 0.75), (0.75, 1.01)]:
        sel = gain & (np.abs(along) >= lo * n / 2) & (np.abs(along) < hi * n / 2)
        rows = []
        for b in range(1, count):
            w = field.volume[b, sel]
            if w.sum() > 1e-6:
                rows.append((b, float((w * depth[sel]).sum() / w.sum())))
        out[(lo, hi)] = rows
    return out


def main():
    print("# The step's wedge: the half drum's reflection against the steps a revolution\n")
    print("Written by `studies/mixing_step_wedge.py` (its docstring says what each table measures).\n")
    for stratum in (STRATUM, STRATUM / 5):
        print(f"## Share of the material off the reflection after half a revolution, strata of {stratum:g} cells\n")
        print("| n | steps | off the reflection | by quarter of the radius (inner to outer) | s |")
        print("|---|---|---|---|---|")
        for n in GRIDS:
            for steps in STEPS:
                share, split, secs = reflection(n, steps, stratum)
                print(f"| {n} | {steps} | {share:.4f} | {' / '.join(f'{s:.4f}' for s in split)} | {secs:.0f} |",
                      flush=True)
        print()
    print("## Steps in proportion to the grid (the wedge at the rim about 0.42 cells)\n")
    print("| n | steps | off the reflection, strata of " + f"{STRATUM:g}" + " | strata of " + f"{STRATUM / 5:g}" + " |")
    print("|---|---|---|---|")
    for n in GRIDS:
        steps = 240 * n // 32
        a = reflection(n, steps, STRATUM)[0]
        b = reflection(n, steps, STRATUM / 5)[0]
        print(f"| {n} | {steps} | {a:.4f} | {b:.4f} |", flush=True)
    print()
    print("## One step's map of depth (60 steps a revolution, at 1.25 revolutions)\n")
    print("Mean depth below the new surface (cells) at which each band of the eroded wedge is laid down; "
          "exactly, a band at d above the surface is laid at d below it.\n")
    print("| n | distance from the axis (of the radius) | " + " | ".join(
        f"{BANDS[b - 1]:g}-{BANDS[b]:g}" for b in range(1, len(BANDS))) + " |")
    print("|---|---|" + "---|" * (len(BANDS) - 1))
    for n in (32, 64):
        for (lo, hi), rows in depth_map(n, 60, STRATUM).items():
            cells = {b: d for b, d in rows}
            print(f"| {n} | {lo:g}-{min(hi, 1):g} | " + " | ".join(
                f"{cells[b]:.2f}" if b in cells else "" for b in range(1, len(BANDS))) + " |", flush=True)


if __name__ == "__main__":
    sys.exit(main())
