"""The same step by two checkouts: captured states of the pyramid's hard phase, each stepped once by each code.

Usage:
    python studies/solver_trials/same_answer.py capture STATE.pkl END DIR [EVERY]   (this checkout's code)
    PYTHONPATH=TREE python studies/solver_trials/same_answer.py step DIR LABEL      (once per checkout)
    python studies/solver_trials/same_answer.py compare DIR LABEL_A LABEL_B

``capture`` turns the pickled (fill, solver) ``STATE.pkl`` (``studies/step_timing.py``
writes them; the pyramid about its diagonal, 1200 steps a revolution) on to ``END``
revolutions and pickles the state before every ``EVERY``-th step; ``step`` takes each
captured state one step on with the code on ``PYTHONPATH`` and saves the fill, its
iterations and whether it converged; ``compare`` prints, per step, the largest difference
of a cell's fill between the two codes and its sum over the cells (cell volumes): the
same step from the same state, unlike a whole run, whose avalanches drift apart.
"""
import glob
import os
import pickle
import sys
import warnings

import numpy as np


def orientation(k, spr=1200, axis=(1, 1, 0)):
    from granlab import verification as V

    for i, (t, R) in enumerate(V.rotating(axis, spr, k / spr), start=1):
        if i == k:
            return R


def capture(state, end, out, every):
    from granlab import verification as V

    with open(state, "rb") as f:
        fill, s = pickle.load(f)
    k0 = int(os.path.basename(state).split("_k")[-1].split(".")[0]) if "_k" in state else int(round(0.28 * 1200))
    for k, (t, R) in enumerate(V.rotating((1, 1, 0), 1200, end), start=1):
        if k <= k0:
            continue
        if (k - k0) % every == 0:
            with open(os.path.join(out, f"state_{k:05d}.pkl"), "wb") as f:
                pickle.dump((k, fill, s), f)
        fill = s.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill


def step(out, label):
    rows = {}
    for path in sorted(glob.glob(os.path.join(out, "state_*.pkl"))):
        with open(path, "rb") as f:
            k, fill, s = pickle.load(f)
        r = s.step(fill, orientation(k + 1).T @ np.array([0.0, 0.0, 1.0]))
        rows[k] = (r.fill, r.iterations, r.converged)
    with open(os.path.join(out, f"stepped_{label}.pkl"), "wb") as f:
        pickle.dump(rows, f)


def compare(out, a, b):
    with open(os.path.join(out, f"stepped_{a}.pkl"), "rb") as f:
        A = pickle.load(f)
    with open(os.path.join(out, f"stepped_{b}.pkl"), "rb") as f:
        B = pickle.load(f)
    worst = 0.0
    for k in sorted(A):
        fa, ia, ca = A[k]
        fb, ib, cb = B[k]
        cell = float(np.abs(fa - fb).max())
        moved = float(np.abs(fa - fb).sum())
        worst = max(worst, cell)
        print(f"step {k + 1}: {a} {ia} iterations ({'converged' if ca else 'NOT converged'}), {b} {ib} "
              f"({'converged' if cb else 'NOT converged'}); largest cell difference {cell:.2e}, "
              f"summed over the cells {moved:.2e} cell volumes")
    print(f"largest cell difference over {len(A)} steps: {worst:.2e}")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    what = sys.argv[1]
    if what == "capture":
        capture(sys.argv[2], float(sys.argv[3]), sys.argv[4], int(sys.argv[5]) if len(sys.argv) > 5 else 10)
    elif what == "step":
        step(sys.argv[2], sys.argv[3])
    else:
        compare(sys.argv[2], sys.argv[3], sys.argv[4])
