"""The captures of capture_long_solves.py solved again by Clarabel (cvxpy): does the exact optimum move the same
material as the interior-point solve?

    python studies/solver_trials/long_solves_clarabel.py OUT.pkl

The heights are unique wherever a segment's cross-section is positive (each F_s strictly convex there), so the fill a
solve leaves is the model's answer, whatever the quadrants' split of the flux; a large move that both solvers make is
the step's, not a degenerate solve's.
"""
import pickle
import sys

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from granlab.solvers.reduced import interior_point as Hs


def segments(c):
    return np.repeat(np.arange(c["nbr"].shape[0]), np.diff(c["ptr"]))


def volume_below(c, h):
    seg = segments(c)
    return np.bincount(seg, c["vol"] * np.clip((h[seg] - c["lo"]) / c["width"], 0, 1), minlength=c["nbr"].shape[0])


def clarabel(c):
    """Clarabel's optimum of the captured solve ``c``: (status, heights, the slope cones' constraint with its duals)."""
    seg, S = segments(c), c["nbr"].shape[0]
    h = cp.Variable(S)
    x = (h[seg] - c["lo"]) / c["width"] - 0.5
    F = cp.sum(cp.multiply(c["vol"] * c["width"], 0.5 * cp.huber(x, 0.5) + 0.5 * x + 0.125)) - c["fill"] @ h[seg]
    js, ja, jb, _ = Hs._constraints(c["nbr"])
    rows = np.arange(len(js))
    A, B = sp.lil_matrix((len(js), S)), sp.lil_matrix((len(js), S))
    ok = ja >= 0
    A[rows[ok], js[ok]] = 1
    A[rows[ok], ja[ok]] = -1
    ok = jb >= 0
    B[rows[ok], js[ok]] = 1
    B[rows[ok], jb[ok]] = -1
    cone = cp.SOC(c["gamma"] * np.ones(len(js)), cp.vstack([A.tocsr() @ h, B.tocsr() @ h]), axis=0)
    problem = cp.Problem(cp.Minimize(F), [cone])
    problem.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, max_iter=500)
    return problem.status, h.value, cone


def main(path):
    with open(path, "rb") as f:
        captures = pickle.load(f)["captures"]
    for c in captures:
        material = np.bincount(segments(c), c["fill"], minlength=c["nbr"].shape[0])
        total = material.sum()
        status, h, _ = clarabel(c)
        ipm, exact = volume_below(c, c["h"]), volume_below(c, h)
        print(f"solve {c['k']}: {c['iters']} iterations, up {np.round(c['up'], 4)}; moved between segments: "
              f"interior point {np.abs(ipm - material).sum() / 2 / total:.4f}, "
              f"Clarabel {np.abs(exact - material).sum() / 2 / total:.4f} ({status}); "
              f"largest fill difference {np.abs(ipm - exact).max():.2e} cell volumes")


if __name__ == "__main__":
    main(sys.argv[1])
