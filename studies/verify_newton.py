"""Verification study of the reduced-form solver: the exact results, and agreement with alg2 on the paper's scenes.

Usage:  python studies/verify_newton.py [--n 32] [--revolutions 1.5] [--steps 120] [--exact 24 32 48]

1. The exact results of PHYSICS.md section 5 with ``newton`` (``studies/verify_exact.py``).
2. Agreement with ``alg2`` (issue 3's bar): the half-filled pyramid about its base diagonal
   and about a base edge, and the cone, gamma = 0.7: at every snapshot the sum of
   |fill_newton - fill_alg2| over the material volume (bar 0.02) and the largest distance
   between the two free surfaces inside the container, in cells (bar 1).
Prints one line per measurement and the wall time of both solvers on each scene (their
ratio is the speed-up of the reduced form).  Minutes to hours: alg2 is the slow half.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from granlab import verification as V
from granlab.containers import Cone, Pyramid
from granlab.testing import agreement

SCENES = {
    "pyramid_diag": (lambda: Pyramid(1.0, 1.0), (1.0, 1.0, 0.0)),
    "pyramid_edge": (lambda: Pyramid(1.0, 1.0), (1.0, 0.0, 0.0)),
    "cone": (lambda: Cone(), (1.0, 0.0, 0.0)),
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=32)
    parser.add_argument("--revolutions", type=float, default=1.5)
    parser.add_argument("--steps", type=int, default=120, help="steps per revolution")
    parser.add_argument("--exact", type=int, nargs="*", default=[24, 32, 48], help="grids of the exact cases")
    parser.add_argument("--scenes", nargs="*", default=list(SCENES))
    args = parser.parse_args(argv)
    warnings.simplefilter("default")
    if args.exact:
        from verify_exact import main as exact

        exact(["--solver", "newton", "--n", *map(str, args.exact)])
    for name in args.scenes:
        make, axis = SCENES[name]
        fills, seconds = {}, {}
        for solver in ("newton", "alg2"):
            start = time.perf_counter()
            run = V.march(make(), args.n, 0.7, 0.5, V.rotating(axis, args.steps, args.revolutions), solver)
            seconds[solver] = time.perf_counter() - start
            fills[solver] = np.array(run.fills)
        result = agreement(fills["newton"], fills["alg2"], run.open_frac, run.grid, min_wall_distance=1.0)
        print(f"{name} n={args.n}: fill difference {result.max_fill_difference:.4f} of the material (bar 0.02), "
              f"surfaces {result.max_surface_distance:.2f} cells apart (bar 1), worst snapshot {result.worst_frame}; "
              f"newton {seconds['newton']:.1f} s, alg2 {seconds['alg2']:.1f} s, ratio "
              f"{seconds['alg2'] / seconds['newton']:.1f}", flush=True)


if __name__ == "__main__":
    main()
