"""Speed record: milliseconds per step of a solver on the drum and the paper's pyramid scene.

Usage:  python studies/step_timing.py [--solver alg2] [--n 32 48 60] [--steps-per-revolution 1200] [--flowing 60]

Each scene starts at rest and turns (the drum about its axis y, the half-filled pyramid
about its base diagonal, gamma = 0.7) until material has flowed for ``--flowing`` steps;
it reports the mean and largest milliseconds per flowing step and the mean iterations,
and the mean milliseconds of the steps of the rigid first part (left out of the mean;
its first step, which also compiles, left out of this one).  Timings are of the computer
that runs it, under its load at the time: compare solvers within one run.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

from granlab import verification as V
from granlab.containers import Cylinder, Pyramid

SCENES = {"cylinder": (Cylinder(1.0, 1.0), (0, 1, 0)), "pyramid_diag": (Pyramid(1.0, 1.0), (1, 1, 0))}


def time_scene(name, n, solver, steps_per_revolution, flowing):
    container, axis = SCENES[name]
    repose = math.atan(0.7)
    rigid = int(math.ceil(repose / (2 * math.pi) * steps_per_revolution)) + 2
    run = V.march(container, n, 0.7, 0.5, V.rotating(axis, steps_per_revolution, (rigid + flowing) / steps_per_revolution),
                  solver)
    ms = 1e3 * np.array(run.seconds[rigid:])
    its = np.array(run.iterations[rigid:])
    still = 1e3 * np.array(run.seconds[1:rigid])  # the first step also compiles what is not cached
    return ms.mean(), ms.max(), its.mean(), run.converged.count(False), run.grid.shape, still.mean()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", default="alg2")
    parser.add_argument("--n", type=int, nargs="+", default=[32, 48, 60])
    parser.add_argument("--scenes", nargs="+", default=list(SCENES))
    parser.add_argument("--steps-per-revolution", type=int, default=1200)
    parser.add_argument("--flowing", type=int, default=60)
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    for n in args.n:
        for name in args.scenes:
            start = time.perf_counter()
            mean, worst, its, bad, shape, still = time_scene(name, n, args.solver, args.steps_per_revolution,
                                                             args.flowing)
            print(f"{args.solver} {name} n={n} grid {shape} {args.steps_per_revolution} steps/rev: "
                  f"{mean:.1f} ms/step mean, {worst:.0f} max, {its:.1f} iterations/step, {bad} unconverged, "
                  f"{still:.1f} ms/step before the first flow "
                  f"(s/rev at this rate: {mean * args.steps_per_revolution / 1e3:.0f}; {time.perf_counter() - start:.0f} s)",
                  flush=True)


if __name__ == "__main__":
    main()
