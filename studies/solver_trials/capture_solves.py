"""Every interior-point solve of newton's steps between two turns, captured for replay.

Usage:
    python studies/solver_trials/capture_solves.py STATE.pkl START END OUT.pkl [FROM] [--final]

``STATE.pkl`` is a pickled (fill, solver) at ``START`` revolutions (``studies/step_timing.py``
writes them: the pyramid about its base diagonal, 1200 steps a revolution); the solver is
turned on to ``END`` and each call of ``solve_heights`` whose step lies beyond ``FROM``
revolutions (default ``START``) is kept: its inputs (the warm heights, fluxes and cones, the
window cells, the neighbours, the tolerances), whether it is a loose or a final solve, and
its iterations.  ``replay_solves.py`` solves them again with a variant of the method.
"""
import pickle
import sys
import warnings

import numpy as np


#: whether the loose solves are kept too (``--final`` keeps the final solves only: a capture at n = 60 is large)
KEEP_LOOSE = True


def main(state, start, end, out, frm):
    from granlab import verification as V
    from granlab.solvers.reduced import solver as N

    with open(state, "rb") as f:
        fill, s = pickle.load(f)
    spr = 1200
    loose_tol = N.LOOSE * s.options.tol_mass
    inner = N.solve_heights
    kept = []
    current = {"k": 0}

    def hooked(h, flux, model, nbr, gamma, tol_mass, tol_slope, max_iterations, cones, order, scratch=None):
        record = None
        if current["k"] / spr > frm and (KEEP_LOOSE or tol_mass < 0.5 * loose_tol):
            record = dict(k=current["k"], loose=tol_mass >= 0.5 * loose_tol, h=h.copy(), flux=flux.copy(),
                          ptr=model.ptr.copy(), lo=model.lo.copy(), width=model.width.copy(), vol=model.vol.copy(),
                          fill=model.fill.copy(), nbr=nbr.copy(), gamma=gamma, tol_mass=tol_mass,
                          tol_slope=tol_slope, max_iterations=max_iterations, cones=cones.copy())
        result, ended = inner(h, flux, model, nbr, gamma, tol_mass, tol_slope, max_iterations, cones, order, scratch)
        if record is not None:
            record.update(iterations=result.iterations, converged=result.converged, h_end=h.copy(),
                          flux_end=flux.copy(), ended=ended.copy())
            kept.append(record)
        return result, ended

    N.solve_heights = hooked
    k0 = int(round(start * spr))
    for k, (t, R) in enumerate(V.rotating((1, 1, 0), spr, end), start=1):
        if k <= k0:
            continue
        current["k"] = k
        fill = s.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill
    with open(out, "wb") as f:
        pickle.dump(kept, f, protocol=pickle.HIGHEST_PROTOCOL)
    final = [r["iterations"] for r in kept if not r["loose"]]
    print(f"{len(kept)} solves kept, {len(final)} final: {np.mean(final):.2f} iterations on average, max {max(final)}")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    a = sys.argv[1:]
    if "--final" in a:
        a.remove("--final")
        KEEP_LOOSE = False
    main(a[0], float(a[1]), float(a[2]), a[3], float(a[4]) if len(a) > 4 else float(a[1]))
