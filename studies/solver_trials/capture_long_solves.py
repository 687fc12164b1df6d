"""Run the half-filled sphere of studies/mixing_convergence.py and capture every solve of the heights that takes more
than LIMIT interior-point iterations, for studies/solver_trials/long_solves_clarabel.py.

    NUMBA_NUM_THREADS=1 python studies/solver_trials/capture_long_solves.py SCENE N STEPS REVOLUTIONS OUT.pkl [LIMIT]

SCENE is a key of ``mixing_convergence.SPHERE_ROTATIONS`` (``sphere`` is the bi-axial 90/90).  Prints each capture
(solve number, iterations, converged, stationarity) and the five steps that moved the most material.
"""
import os
import pickle
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from mixing_convergence import scene  # noqa: E402

from granlab.simulation import run_scene  # noqa: E402
from granlab.solvers.reduced import solver as N  # noqa: E402

kind, n, steps, revolutions, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5]
limit = int(sys.argv[6]) if len(sys.argv) > 6 else 60
solve_heights = N.solve_heights
captured, count = [], [0]


def capturing(h, flux, model, nbr, gamma, tol_mass, tol_slope, max_iterations, cones, order, *scratch):
    h0 = h.copy()
    result = solve_heights(h, flux, model, nbr, gamma, tol_mass, tol_slope, max_iterations, cones, order, *scratch)
    count[0] += 1
    r = result[0]
    if r.iterations > limit:
        captured.append(dict(k=count[0], ptr=model.ptr.copy(), lo=model.lo.copy(), width=model.width.copy(),
                             vol=model.vol.copy(), fill=model.fill.copy(), nbr=nbr.copy(), gamma=gamma,
                             tol_mass=tol_mass, tol_slope=tol_slope, up=model.up.copy(), h0=h0, h=h.copy(),
                             flux=flux.copy(), iters=r.iterations, conv=r.converged, stat=r.stationarity))
        print("capture", count[0], r.iterations, r.converged, r.stationarity, flush=True)
    return result


N.solve_heights = capturing
warnings.simplefilter("ignore")
start = time.time()
ds = run_scene(scene(n, revolutions, kind, steps))
moved = ds.moved_volume.values / ds.material_volume.values[0]
print("largest moved (step, share of the material):",
      [(int(i), round(float(moved[i]), 4)) for i in np.argsort(moved)[-5:]], f"{time.time() - start:.0f} s")
with open(out, "wb") as f:
    pickle.dump(dict(captures=captured, moved=moved), f)
