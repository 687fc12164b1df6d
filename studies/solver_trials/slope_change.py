"""How much the loose solve's slope differs from the slope carried from the last step, per flowing step.

Usage:
    python studies/solver_trials/slope_change.py STATE.pkl START END

``STATE.pkl``: a pickled (fill, solver) at ``START`` revolutions (``studies/step_timing.py``), the
pyramid about its base diagonal at 1200 steps a revolution.  For each step that solves, the
largest change over the columns of the carried tilt (cells per cell) between the slope the
step started from and the one its loose solve found, and the share of columns changed by more
than 1e-3 (the solver's test, ``solver.NewtonSolver._solve``): a step whose loose solve finds
the carried slope again to 1e-3 could skip it.
"""
import pickle
import sys
import warnings

import numpy as np


def main(state, start, end):
    from granlab import verification as V
    from granlab.solvers.reduced import solver as N

    with open(state, "rb") as f:
        fill, s = pickle.load(f)
    rows = []
    inside = {"on": False, "first": True}
    solve, remember = N.NewtonSolver._solve, N.NewtonSolver._remember_normals

    def wrapped_solve(self, *a, **k):
        inside.update(on=True, first=True)
        try:
            return solve(self, *a, **k)
        finally:
            inside["on"] = False

    def wrapped_remember(self, model, h):
        if inside["on"] and inside["first"]:
            inside["first"] = False
            before = [x.copy() for x in self._tilt(model.up, model.e1, model.e2)]
            remember(self, model, h)
            after = self._tilt(model.up, model.e1, model.e2)
            cols = np.unique(model.seg_col)
            d = np.maximum(np.abs(after[0] - before[0]), np.abs(after[1] - before[1]))[cols]
            rows.append((float(d.max()), float(np.mean(d > 1e-3)), float(np.percentile(d, 50)),
                         float(np.percentile(d, 99))))
            return None
        return remember(self, model, h)

    N.NewtonSolver._solve = wrapped_solve
    N.NewtonSolver._remember_normals = wrapped_remember
    spr = 1200
    k0 = int(round(start * spr))
    for k, (t, R) in enumerate(V.rotating((1, 1, 0), spr, end), start=1):
        if k <= k0:
            continue
        fill = s.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill
    r = np.array(rows)
    print(f"{len(r)} solving steps: largest tilt change a step median {np.median(r[:, 0]):.3g} (min {r[:, 0].min():.3g}); "
          f"columns changed by > 1e-3: {100 * r[:, 1].mean():.0f} % on average (min {100 * r[:, 1].min():.0f} %); "
          f"median column's change {np.median(r[:, 2]):.2g}, 99th percentile {np.median(r[:, 3]):.2g}; "
          f"steps whose every column changed by < 1e-3: {(r[:, 0] < 1e-3).sum()}")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    main(sys.argv[1], float(sys.argv[2]), float(sys.argv[3]))
