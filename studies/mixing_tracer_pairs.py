"""The same points of the material followed at two grids: how far apart the two grids carry them.

    NUMBA_NUM_THREADS=1 python studies/mixing_tracer_pairs.py N_COARSE N_FINE GAMMA [--steps-per-n 7.5]
    NUMBA_NUM_THREADS=1 python studies/mixing_tracer_pairs.py 32 64 0.7

The half-filled sphere (radius 0.5) under the bi-axial sequence 90/90 (90 degrees about x,
then 90 about y, repeated) for two revolutions at two grids, each with ``steps-per-n``
times its n steps a revolution (the same wedge at the rim, in cells, at both grids). 20,000
tracers start at the same points of the material at both grids: points drawn uniformly in
the ball of radius 0.45 below the plane z = -0.05, inside the settled half at any n. Every twentieth of a revolution the study prints the distance between each point's
two places (metres): rms, median and 90th percentile.

Each grid lands a tracer that passes the flowing layer within about a cell of where the
model would (``reports/mixing_landing``), differently at each grid. Where the rotation's
map is periodic, as the 90/90 map of a flat surface through the centre is (``gamma`` near
0: every point returns after six periods), those differences add up pass by pass. Where it
stretches the material (a tilted surface: ``gamma`` 0.7), it stretches the differences too,
and the two grids' places of one point part faster than the passes add.
"""

from __future__ import annotations

import argparse
import math
import warnings

import numpy as np

from granlab.mixing.motion import tracer_motion
from granlab.mixing.tracers import open_cell_centres, seed_points
from granlab.scene import scene_from_dict
from granlab.simulation import build_run

#: how many points are followed, where they may start, and how often the distances are printed
COUNT = 20000
INNER_RADIUS = 0.45
BELOW = -0.05
PRINTS_PER_REVOLUTION = 20
REVOLUTIONS = 2.0


class Grid:
    """One grid's run of the sequence with tracers: the solver, the tracers' motion and its open cells' centres."""

    def __init__(self, n: int, steps: int, gamma: float):
        d = {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5, "gamma": gamma},
             "grid": {"n": n},
             "rotation": {"kind": "sequence", "steps_per_revolution": steps, "revolutions": REVOLUTIONS,
                          "segments": [{"axis": [1, 0, 0], "angle": 90.0}, {"axis": [0, 1, 0], "angle": 90.0}]}}
        self.scene = scene_from_dict(d)
        self.run = build_run(self.scene)
        self.motion = tracer_motion(self.run)
        self.steps = steps
        self.fill = self.run.initial_fill.copy()
        self.k = 0
        self.centres = open_cell_centres(self.run.grid, self.motion.index)

    def place(self, points: np.ndarray) -> None:
        """Put the tracers at ``points`` (N, 3, m; each in the material at the start)."""
        fill_open = self.run.initial_fill.ravel()[self.motion.index]
        self.cell, self.offset = seed_points(points, self.run.grid, self.motion.index, fill_open)

    def turn_to(self, revolutions: float) -> None:
        """Step the run (and its tracers) up to ``revolutions``."""
        last = int(round(revolutions * self.steps))
        while self.k < last:
            self.k += 1
            up = np.asarray(self.scene.schedule.up(2 * math.pi * self.k / self.steps), dtype=float)
            self.fill = self.run.solver.step(self.fill, up).fill
            self.motion.move(self.cell, self.offset, self.fill)

    def positions(self) -> np.ndarray:
        return self.centres[self.cell] + self.offset * self.run.grid.h


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("coarse", type=int)
    ap.add_argument("fine", type=int)
    ap.add_argument("gamma", type=float)
    ap.add_argument("--steps-per-n", type=float, default=7.5)
    a = ap.parse_args()
    warnings.simplefilter("ignore")
    grids = [Grid(n, int(round(a.steps_per_n * n)), a.gamma) for n in (a.coarse, a.fine)]
    rng = np.random.default_rng(2)
    points = rng.uniform(-0.5, 0.5, (20 * COUNT, 3))
    points = points[(np.linalg.norm(points, axis=1) < INNER_RADIUS) & (points[:, 2] < BELOW)][:COUNT]
    for g in grids:
        g.place(points)
    print(f"sphere 90/90, gamma {a.gamma}, n = {a.coarse} / {a.fine}, {grids[0].steps} / {grids[1].steps} steps a "
          f"revolution, {len(points)} points")
    print("| revolutions | rms (m) | median (m) | 90th percentile (m) |")
    print("|---|---|---|---|")
    for t in range(1, int(REVOLUTIONS * PRINTS_PER_REVOLUTION) + 1):
        for g in grids:
            g.turn_to(t / PRINTS_PER_REVOLUTION)
        d = np.linalg.norm(grids[0].positions() - grids[1].positions(), axis=1)
        print(f"| {t / PRINTS_PER_REVOLUTION:.2f} | {np.sqrt((d**2).mean()):.4f} | {np.median(d):.4f} | "
              f"{np.quantile(d, 0.9):.4f} |", flush=True)


if __name__ == "__main__":
    main()
