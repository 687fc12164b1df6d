"""What crosses the mid-plane of a drum or sphere about a fixed horizontal axis, and why.

Halves split by the plane y = 0 across the axis (y): the model moves nothing along the
axis, so with exact mirror symmetry nothing would cross.  Per run, every step:

* ``crossed``: species 0 found at y > 0 plus species 1 at y < 0, of one half's material;
* ``forced``: the sum over the steps of |change of the material at y > 0| (of one half):
  the solver's new fill is mirror-symmetric only to its tolerance, so each half's material
  changes a little each step, and an exact transport must carry that change across the
  plane; what crosses is at least about this (the material carried back is mostly of the
  other side's species again);
* ``mirror``: the largest |fill(y) - fill(-y)| of a cell over the run (cell volumes).

    NUMBA_NUM_THREADS=1 python studies/mixing_axial.py > reports/mixing_axial/README.md
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from test_mixing_transport import drum, steps  # noqa: E402

RUNS = [
    ("drum", "newton", 24, 60, 5),
    ("sphere", "newton", 24, 60, 5),
    ("drum", "alg2", 12, 40, 1),
    ("sphere", "alg2", 12, 40, 1),
]

#: the mass tolerances of the sphere's tolerance sweep
TOLERANCES = (1e-3, 1e-4, 1e-5)


def measure(container, solver, n, spr, revolutions, **options):
    d = drum(fill=0.5, n=n, spr=spr, revolutions=revolutions, species={"kind": "halves", "normal": [0, 1, 0]})
    d["solver"] = {"kind": solver, **options}
    if container == "sphere":
        d["container"] = {"kind": "sphere", "radius": 0.5}
    forced = 0.0
    mirror = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for run, field, k, old, new, before, changed in steps(d):
            if k == 1:
                x, y, z = run.grid.centres()
                Y = np.broadcast_to(y, run.initial_fill.shape).ravel()[field.index]
                half = float(field.volume.sum()) / 2
            upper = Y > 0
            forced += abs(float(new.ravel()[field.index][upper].sum() - old.ravel()[field.index][upper].sum()))
            mirror = max(mirror, float(np.abs(new - new[:, ::-1, :]).max()))
    v = field.volume
    crossed = float(v[0][Y > 0].sum() + v[1][Y < 0].sum())
    return crossed / half, forced / half, mirror


def main():
    print("# What crosses the mid-plane about a fixed axis\n")
    print("`NUMBA_NUM_THREADS=1 python studies/mixing_axial.py` (its docstring says what each number is). "
          "Fill 0.5, halves split by y = 0, axis y.\n")
    print("| container | solver | n | steps/rev | revolutions | crossed | forced | crossed / forced | mirror |")
    print("|---|---|---|---|---|---|---|---|---|")
    for container, solver, n, spr, revolutions in RUNS:
        crossed, forced, mirror = measure(container, solver, n, spr, revolutions)
        ratio = crossed / forced if forced > 0 else math.nan
        print(f"| {container} | {solver} | {n} | {spr} | {revolutions} | {crossed:.2e} | {forced:.2e} | {ratio:.2f} "
              f"| {mirror:.1e} |")
        sys.stdout.flush()
    print("\nThe sphere with newton (n = 24, 60 steps a revolution, 5 revolutions) at tighter mass tolerances: "
          "what crosses follows the solver's tolerance.\n")
    print("| solver.tol_mass | crossed | forced | mirror |")
    print("|---|---|---|---|")
    for tol in TOLERANCES:
        crossed, forced, mirror = measure("sphere", "newton", 24, 60, 5, tol_mass=tol)
        print(f"| {tol:g} | {crossed:.2e} | {forced:.2e} | {mirror:.1e} |")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
