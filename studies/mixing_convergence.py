"""Convergence of the intensity of segregation with the grid: the half-filled sphere under the bi-axial sequence.

The sphere (radius 0.5, fill 0.5, gamma 0.7) starts in octants and is turned 90 degrees
about x, then 90 about y, repeated, 60 steps a revolution of rotation angle, for
``--revolutions`` (10); at each ``--n`` (24 32 48; add 64 where time allows) the table
gives the intensity of segregation at chosen revolutions, the fitted tau and bias, and the
largest difference of the curve from the finest grid's.  The transport's numerical
diffusion shows as a faster fall on coarser grids (a cell is a larger share of the
container).

    NUMBA_NUM_THREADS=1 python studies/mixing_convergence.py --n 24 32 48 > reports/mixing_convergence/README.md
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from granlab.simulation import run_scene

AT = (0.5, 1, 2, 5, 10, 20)


def scene(n: int, revolutions: float) -> dict:
    return {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5, "gamma": 0.7},
            "grid": {"n": n}, "output": {"every": 600},
            "rotation": {"kind": "sequence", "segments": [{"axis": [1, 0, 0], "angle": 90.0},
                                                           {"axis": [0, 1, 0], "angle": 90.0}],
                         "steps_per_revolution": 60, "revolutions": revolutions},
            "species": {"kind": "octants"}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[24, 32, 48])
    ap.add_argument("--revolutions", type=float, default=10.0)
    args = ap.parse_args()
    curves, rows = {}, []
    for n in args.n:
        start = time.perf_counter()
        ds = run_scene(scene(n, args.revolutions))
        rev = ds.time.values / (2 * np.pi)
        curves[n] = (rev, ds.segregation_intensity.values)
        drift = float(np.abs(ds.species_volume.values - ds.species_volume.values[0]).max()
                      / ds.material_volume.values[0])
        rows.append((n, ds, time.perf_counter() - start, drift))
    finest = max(args.n)
    at = [a for a in AT if a <= args.revolutions]
    print("# Convergence of the intensity of segregation: half-filled sphere, bi-axial 90/90\n")
    print(f"`NUMBA_NUM_THREADS=1 python studies/mixing_convergence.py --n {' '.join(map(str, args.n))} "
          f"--revolutions {args.revolutions:g}`: octants, fill 0.5, gamma 0.7, 60 steps a revolution.\n")
    print("| n | " + " | ".join(f"I at {a:g} rev" for a in at) + " | tau (rev) | bias | max abs(I - I_finest) | "
          "species drift | wall s |")
    print("|---|" + "---|" * (len(at) + 5))
    for n, ds, seconds, drift in rows:
        rev, intensity = curves[n]
        values = [float(np.interp(a, rev, intensity)) for a in at]
        diff = float(np.abs(intensity - curves[finest][1]).max()) if n != finest else 0.0
        print(f"| {n} | " + " | ".join(f"{v:.4f}" for v in values)
              + f" | {ds.attrs['mixing_tau']:.3f} | {ds.attrs['mixing_bias']:.4f} | {diff:.4f} | {drift:.1e} | "
              f"{seconds:.0f} |")


if __name__ == "__main__":
    main()
