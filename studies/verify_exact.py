"""Verification study: the exact results of ``docs/physics.md`` ("Exact results") at n = 24, 32 and 48.

Usage:  python studies/verify_exact.py [--solver alg2] [--n 24 32 48] [--cases plane transient creep cliff symmetry curved]

Prints one line per case and grid: the measured numbers the tests' tolerances apply to
(inclination error in degrees, RMS distance from the plane in cells, mass drift,
ms per step), so a note or a report can quote them.  Runs for minutes, not seconds:
it is not part of the test suite (the suite runs the same cases on coarse grids).
"""

from __future__ import annotations

import argparse
import time
import warnings

from granlab import verification as V


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", default="alg2")
    parser.add_argument("--n", type=int, nargs="+", default=[24, 32, 48])
    parser.add_argument("--cases", nargs="+", default=["plane", "transient", "creep", "cliff", "symmetry", "curved"])
    args = parser.parse_args(argv)
    warnings.simplefilter("default")
    for n in args.n:
        for case in args.cases:
            start = time.perf_counter()
            if case == "plane":
                for shape in ("cylinder", "sphere"):
                    for fill in (0.5, 0.3):
                        r = V.plane_case(shape, n, fill, args.solver)
                        print(f"{args.solver} n={n} plane {shape} fill={fill}: max inclination error "
                              f"{r.max_error_deg:.3f} deg, max RMS {r.max_rms_cells:.3f} cells, mass drift "
                              f"{r.mass_drift:.1e}, {r.ms_per_step:.0f} ms/step, unconverged steps {r.unconverged}",
                              flush=True)
                continue
            if case == "transient":
                r = V.transient_case(n, args.solver)
            elif case == "creep":
                r = V.creep_case(n, args.solver)
            elif case == "cliff":
                r = V.cliff_case(n, args.solver)
            elif case == "symmetry":
                r = V.symmetry_case(n, args.solver)
            elif case == "curved":  # gravity oblique to the grid (25 degrees), then along it
                for tilt in (25.0, 0.0):
                    r = V.curved_still_case(n, args.solver, tilt_deg=tilt)
                    print(f"{args.solver} n={n} curved tilt={tilt:g}: {r} ({time.perf_counter() - start:.0f} s)", flush=True)
                continue
            else:
                parser.error(f"unknown case {case!r}")
            print(f"{args.solver} n={n} {case}: {r} ({time.perf_counter() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
