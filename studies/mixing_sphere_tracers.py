"""The sphere's intensity of segregation over blocks, from its species and from tracers riding the same layer.

    NUMBA_NUM_THREADS=1 python studies/mixing_sphere_tracers.py N STEPS REVOLUTIONS TRACERS [--rotation R] [--blocks B]
    NUMBA_NUM_THREADS=1 python studies/mixing_sphere_tracers.py 32 240 10 40000
    NUMBA_NUM_THREADS=1 python studies/mixing_sphere_tracers.py 64 60 20 100000 --blocks 8 --fit

The half-filled sphere (gamma 0.7) starts in octants and turns under one of the rotations
of ``studies/mixing_sphere.toml`` (``--rotation``, the names of
``studies/mixing_convergence.py``; default ``sphere``: 90 degrees about x, then 90 about
y, repeated). ``TRACERS`` tracers are seeded in proportion to the material, each labelled
by the octant it starts in, and ride the species' own layer
(:class:`granlab.mixing.motion.SharedMotion`). At 1, 2, 5, 10, 15 and 20 revolutions it
prints the intensity of segregation over ``--blocks`` blocks a side (default 4: a quarter
of the grid's side; faces through the centre), from the species' volumes and from the
tracers' labels, each relative to its start (``--at`` other revolutions). ``--diffusivity``
sets ``species.diffusivity`` (m^2 per radian). With ``--fit`` it also takes both every
quarter revolution and fits tau and bias to each curve as the mixing reports do
(:func:`granlab.mixing.measures.fit_tau_bias`).

The tracers keep their places below the cell scale and are never averaged within a cell
or a stratum, so where the two agree the species' own averaging is not what sets the
curve, and where both move with n, the plan (where the flow and the layer send the
material) does.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

from granlab.mixing.field import SpeciesField, layer_spread
from granlab.mixing.measures import fit_tau_bias, variance
from granlab.mixing.motion import SharedMotion
from granlab.mixing.tracers import open_cell_centres
from granlab.scene import scene_from_dict
from granlab.simulation import build_run
from mixing_convergence import SPHERE_ROTATIONS

AT = (1, 2, 5, 10, 15, 20)
#: the fitted curves' samples a revolution
FRAMES = 4


def sphere(n: int, steps: int, revolutions: float, rotation: str = "sphere", diffusivity: float = 0.0) -> dict:
    return {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5, "gamma": 0.7}, "grid": {"n": n},
            "rotation": dict(SPHERE_ROTATIONS[rotation], steps_per_revolution=steps, revolutions=revolutions),
            "species": {"kind": "octants", "diffusivity": diffusivity}}


def block_of(p: np.ndarray, blocks: int) -> np.ndarray:
    """The block of each point of ``p`` (N, 3; metres from the centre of the grid's box, a box of side 1)."""
    k = np.clip(np.floor((p + 0.5) * blocks).astype(int), 0, blocks - 1)
    return (k[:, 2] * blocks + k[:, 1]) * blocks + k[:, 0]


def main(n: int, steps: int, revolutions: float, count: int, rotation: str, blocks: int, fit: bool,
         diffusivity: float = 0.0, at_revolutions=AT) -> None:
    scene = scene_from_dict(sphere(n, steps, revolutions, rotation, diffusivity))
    run = build_run(scene)
    fill = run.initial_fill.copy()
    spread = layer_spread(scene.species.diffusivity, 2.0 * math.pi / steps, run.grid.h)
    field = SpeciesField.initial(run.solver, scene.species.pattern, scene.species.count, fill, run.grid,
                                 layer=scene.species.layer, spread=spread)
    material = fill.ravel()[field.index]
    rng = np.random.default_rng(1)
    cell = rng.choice(material.size, count, p=material / material.sum()).astype(np.int64)
    offset = rng.uniform(-0.5, 0.5, (count, 3))
    SharedMotion(field).attach(cell, offset)
    centres = open_cell_centres(run.grid, field.index)
    start = centres[cell] + offset * run.grid.h
    label = (start[:, 0] > 0) * 1 + (start[:, 1] > 0) * 2 + (start[:, 2] > 0) * 4
    cell_block = block_of(centres, blocks)

    def of_species() -> float:
        amount = np.zeros((scene.species.count, blocks**3))
        for s in range(scene.species.count):
            np.add.at(amount[s], cell_block, field.volume[s])
        return variance(amount, amount.sum(axis=0))

    def of_tracers() -> float:
        amount = np.zeros((8, blocks**3))
        np.add.at(amount, (label, block_of(centres[cell] + offset * run.grid.h, blocks)), 1.0)
        return variance(amount, amount.sum(axis=0))

    species0, tracers0 = of_species(), of_tracers()
    at = {int(round(r * steps)): r for r in at_revolutions if r <= revolutions}
    curve = [(0.0, 1.0, 1.0)]
    print(f"rotation {rotation}, blocks of n / {blocks} cells, diffusivity {diffusivity:g} m^2/rad "
          f"(the strata spread {spread:.3f} cells a step)")
    print("| n | steps | revolutions | I, species | I, tracers | seconds |")
    print("|---|---|---|---|---|---|")
    clock = time.perf_counter()
    for k in range(1, scene.n_steps + 1):
        up = np.asarray(scene.schedule.up(2 * math.pi * k / steps), dtype=float)
        fill = run.solver.step(fill, up).fill
        field.advance(fill)
        if k in at or (fit and k % (steps // FRAMES) == 0):
            species, tracers = of_species() / species0, of_tracers() / tracers0
            curve.append((k / steps, species, tracers))
            if k in at:
                print(f"| {n} | {steps} | {at[k]:g} | {species:.4f} | {tracers:.4f} | "
                      f"{time.perf_counter() - clock:.0f} |", flush=True)
    if fit:
        rev, species, tracers = (np.array(c) for c in zip(*curve))
        for name, values in (("species", species), ("tracers", tracers)):
            tau, bias = fit_tau_bias(rev, values)
            print(f"fit, {name}: tau {tau:.3f} rev, bias {bias:.3f}")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int)
    ap.add_argument("steps", type=int, help="steps a revolution")
    ap.add_argument("revolutions", type=float)
    ap.add_argument("tracers", type=int)
    ap.add_argument("--rotation", choices=tuple(SPHERE_ROTATIONS), default="sphere")
    ap.add_argument("--blocks", type=int, default=4, help="blocks a side (4: a quarter of the grid's side)")
    ap.add_argument("--fit", action="store_true", help="fit tau and bias to both curves (every quarter revolution)")
    ap.add_argument("--diffusivity", type=float, default=0.0, help="species.diffusivity, m^2 per radian (0)")
    ap.add_argument("--at", type=float, nargs="+", default=list(AT), help="revolutions to print at")
    a = ap.parse_args()
    main(a.n, a.steps, a.revolutions, a.tracers, a.rotation, a.blocks, a.fit, a.diffusivity, a.at)
