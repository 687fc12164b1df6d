"""The 90/90 sphere's intensity of segregation over blocks, from its species and from tracers riding the same layer.

    NUMBA_NUM_THREADS=1 python studies/mixing_sphere_tracers.py N STEPS REVOLUTIONS TRACERS
    NUMBA_NUM_THREADS=1 python studies/mixing_sphere_tracers.py 32 240 10 40000

The half-filled sphere (gamma 0.7) starts in octants and turns 90 degrees about x, then 90
about y, repeated (``studies/mixing_convergence.py --scene sphere``). ``TRACERS`` tracers
are seeded in proportion to the material, each labelled by the octant it starts in, and
ride the species' own layer (:class:`granlab.mixing.motion.SharedMotion`). At 1, 2, 5, 10,
15 and 20 revolutions it prints the intensity of segregation over blocks of a quarter of
the grid's side (faces through the centre), from the species' volumes and from the
tracers' labels, each relative to its start. The tracers keep their places below the cell
scale and are never averaged within a cell or a stratum, so where the two agree the
species' own averaging is not what sets the curve, and where both move with n, the plan
(where the flow and the layer send the material) does.
"""

from __future__ import annotations

import math
import sys
import time
import warnings

import numpy as np

from granlab.mixing.field import SpeciesField
from granlab.mixing.measures import variance
from granlab.mixing.motion import SharedMotion
from granlab.scene import scene_from_dict
from granlab.simulation import build_run

#: blocks a side (faces through the centre)
BLOCKS = 4
AT = (1, 2, 5, 10, 15, 20)


def sphere(n: int, steps: int, revolutions: float) -> dict:
    return {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5, "gamma": 0.7}, "grid": {"n": n},
            "rotation": {"kind": "sequence", "steps_per_revolution": steps, "revolutions": revolutions,
                         "segments": [{"axis": [1, 0, 0], "angle": 90.0}, {"axis": [0, 1, 0], "angle": 90.0}]},
            "species": {"kind": "octants"}}


def block_of(p: np.ndarray) -> np.ndarray:
    """The block of each point of ``p`` (N, 3; metres from the centre of the grid's box, a box of side 1)."""
    k = np.clip(np.floor((p + 0.5) * BLOCKS).astype(int), 0, BLOCKS - 1)
    return (k[:, 2] * BLOCKS + k[:, 1]) * BLOCKS + k[:, 0]


def main(n: int, steps: int, revolutions: float, count: int) -> None:
    scene = scene_from_dict(sphere(n, steps, revolutions))
    run = build_run(scene)
    fill = run.initial_fill.copy()
    field = SpeciesField.initial(run.solver, scene.species.pattern, scene.species.count, fill, run.grid)
    material = fill.ravel()[field.index]
    rng = np.random.default_rng(1)
    cell = rng.choice(material.size, count, p=material / material.sum()).astype(np.int64)
    offset = rng.uniform(-0.5, 0.5, (count, 3))
    SharedMotion(field).attach(cell, offset)
    x, y, z = run.grid.centres()
    centres = np.stack([np.broadcast_to(c, fill.shape).ravel()[field.index] for c in (x, y, z)], axis=1)
    start = centres[cell] + offset * run.grid.h
    label = (start[:, 0] > 0) * 1 + (start[:, 1] > 0) * 2 + (start[:, 2] > 0) * 4
    cell_block = block_of(centres)

    def of_species() -> float:
        amount = np.zeros((scene.species.count, BLOCKS**3))
        for s in range(scene.species.count):
            np.add.at(amount[s], cell_block, field.volume[s])
        return variance(amount, amount.sum(axis=0))

    def of_tracers() -> float:
        amount = np.zeros((8, BLOCKS**3))
        np.add.at(amount, (label, block_of(centres[cell] + offset * run.grid.h)), 1.0)
        return variance(amount, amount.sum(axis=0))

    species0, tracers0 = of_species(), of_tracers()
    at = {int(round(r * steps)): r for r in AT if r <= revolutions}
    print("| n | steps | revolutions | I, species | I, tracers | seconds |")
    print("|---|---|---|---|---|---|")
    clock = time.perf_counter()
    for k in range(1, scene.n_steps + 1):
        up = np.asarray(scene.schedule.up(2 * math.pi * k / steps), dtype=float)
        fill = run.solver.step(fill, up).fill
        field.advance(fill)
        if k in at:
            print(f"| {n} | {steps} | {at[k]:g} | {of_species() / species0:.4f} | {of_tracers() / tracers0:.4f} | "
                  f"{time.perf_counter() - clock:.0f} |", flush=True)


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    main(int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]))
