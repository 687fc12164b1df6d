"""Per-kernel times of one interior-point iteration on a real final solve, for the checkout on PYTHONPATH.

Usage:  PYTHONPATH=TREE python studies/solver_trials/iteration_kernels.py STATE.pkl STEPS [REPS]

``STATE.pkl`` is a pickled (fill, solver) of the pyramid about its diagonal at 1200 steps a
revolution from ``studies/step_timing.py --start`` (0.28 revolutions: the step number is
read as 336); the solver is turned ``STEPS`` steps on and the last final solve's inputs
(the cones of its loose solve, recentred as the new code would) are kept; then each kernel
of an iteration is timed on them, the best of ``REPS`` calls. Works with main's kernels
(a545e50: ``_direction`` with its predictor/corrector flag, the stopping test in
``_flux`` and ``measure``) and the new ones. Run it for both checkouts in one session,
alternating, and compare ratios. Counts the band Cholesky's update flops over the
envelope's tile pairs.
"""
import inspect
import pickle
import sys
import time
import warnings

import numpy as np


def capture(state, steps):
    from granlab import verification as V
    from granlab.solvers.reduced import interior_point as Hs

    with open(state, "rb") as f:
        fill, s = pickle.load(f)
    k0 = 336
    kept = []
    inner = Hs.interior_point

    def keep(*args):
        kept.append([a.copy() if isinstance(a, np.ndarray) else a for a in args])
        return inner(*args)

    Hs.interior_point = keep
    for k, (t, R) in enumerate(V.rotating((1, 1, 0), 1200, (k0 + steps) / 1200), start=1):
        if k <= k0:
            continue
        kept.clear()
        fill = s.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill
    Hs.interior_point = inner
    finals = [a for a in kept if a[13].shape[0] > 0]
    return finals[-1]


def best_of(f, reps):
    f()
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return 1e3 * best


def main(state, steps, reps):
    from granlab.solvers.reduced import interior_point as Hs
    from granlab.solvers.reduced.band_cholesky import TILE, band_cholesky, band_solve

    args = capture(state, steps)
    h, y, ptr, lo, width, vol, fill, nbr, gamma, tol_mass = args[:10]
    cones = args[13]
    new = "jq" in inspect.signature(Hs._linearise.py_func).parameters
    S = h.shape[0]
    js, ja, jb, jq = Hs._constraints(nbr)
    m = js.shape[0]
    pos, P = Hs._lattice_order(nbr, js, ja, jb)
    NB = (S + TILE - 1) // TILE
    L = np.zeros((NB * TILE, (P + 1) * TILE))
    Lf = L.reshape(L.size)
    inv = np.empty(NB * TILE)
    rhs = np.zeros(NB * TILE)
    curv, rd, dh, kty = (np.empty(S) for _ in range(4))
    s = cones[:, :3].copy()
    z = cones[:, 3:].copy()
    s[:, 0] += Hs.START * gamma
    z[:, 0] += Hs.START
    rp, vr, ds, dz, u, wv, lam = (np.empty((m, 3)) for _ in range(7))
    sc = np.empty((m, 6))
    yy = np.zeros_like(y)
    first = Hs._envelope(pos, js, ja, jb, NB)
    ent, diag = Hs._entries(pos, js, ja, jb, P, L.shape[1], L.shape[0])
    t = {}
    t["per solve: lattice order"] = best_of(lambda: Hs._lattice_order(nbr, js, ja, jb), reps)
    t["per solve: envelope and entries"] = best_of(
        lambda: (Hs._envelope(pos, js, ja, jb, NB), Hs._entries(pos, js, ja, jb, P, L.shape[1], L.shape[0])), reps)
    if new:
        t["linearise (with the stopping test)"] = best_of(
            lambda: Hs._linearise(h, s, z, js, ja, jb, jq, pos, ptr, lo, width, vol, fill, gamma, 0.01, curv, rd, rp,
                                  vr, sc, lam, Lf, ent, diag, tol_mass, yy, kty), reps)
    else:
        t["linearise"] = best_of(lambda: Hs._linearise(h, s, z, js, ja, jb, pos, ptr, lo, width, vol, fill, gamma, 0.01,
                                                       curv, rd, rp, vr, sc, lam, Lf, ent, diag, tol_mass), reps)
        t["stopping test (_flux + measure)"] = best_of(
            lambda: (Hs._flux(js, jq, s, z, yy), Hs.measure(h, yy, ptr, lo, width, vol, fill, nbr, gamma)), reps)
    matrix = L.copy()
    copy = best_of(lambda: L.__setitem__(slice(None), matrix), reps)
    t["band Cholesky"] = best_of(lambda: (L.__setitem__(slice(None), matrix), band_cholesky(L, P, first, inv)),
                                 reps) - copy
    u[:] = lam
    if new:
        t["a direction (of two)"] = best_of(
            lambda: Hs._direction(pos, js, ja, jb, sc, rd, rp, vr, s, z, L, P, first, inv, rhs, dh, ds, dz, u, wv), reps)
        t["corrector's right-hand side"] = best_of(lambda: Hs._corrector_rc(lam, wv, 1e-6, u), reps)
    else:
        t["a direction (of two)"] = best_of(
            lambda: Hs._direction(True, 1e-6, pos, js, ja, jb, sc, lam, rd, rp, vr, s, z, L, P, first, inv, rhs, dh,
                                  ds, dz, u, wv), reps)
    t["  its band solve"] = best_of(lambda: band_solve(L, P, first, inv, rhs), reps)
    iteration = sum(v for k, v in t.items() if not k.startswith(("per solve", "  "))) + t["a direction (of two)"]
    flops = 0
    for J in range(NB):
        for I in range(J, min(J + P, NB - 1) + 1):
            if first[I] <= J:
                flops += 2 * TILE * TILE * TILE * max(J - max(first[I], first[J]), 0)
    print(f"{'new' if new else 'main'}: {S} segments, {m} cones, a band of {P + 1} tiles; "
          f"the Cholesky's updates {flops / 1e6:.1f} Mflop")
    for k, v in t.items():
        print(f"  {k:38s} {v:.3f} ms")
    print(f"  {'an iteration':38s} {iteration:.3f} ms")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 40)
