"""Per-kernel times of one interior-point iteration on a real final solve, for the checkout on PYTHONPATH.

Usage:  PYTHONPATH=TREE python studies/solver_trials/iteration_kernels.py STATE.pkl STEPS [REPS]

``STATE.pkl`` is a pickled (fill, solver) of the pyramid about its diagonal at 1200 steps a
revolution from ``studies/step_timing.py --start`` (0.28 revolutions: the step number is
read as 336); the solver is turned ``STEPS`` steps on and the last final solve's inputs
(the cones of its loose solve, recentred as the new code would) are kept; then each kernel
of an iteration is timed on them, the best of ``REPS`` calls. The captured inputs are kept
next to the state (``STATE.pkl.capSTEPS``) and reused, so that two checkouts time the same
solve. Works with a545e50's kernels (``_direction`` with its predictor/corrector flag, the
stopping test in ``_flux`` and ``measure``), with 1592128's (the cones' arrays (m, 3)) and
with the structure-of-arrays ones (the cones' arrays (3, m), the cone arithmetic in loops
of its own), and with the cells' sums across the segments (``_cell_rows``, ``_cell_sums``). Run it for both checkouts in one session, alternating, and compare ratios.
Counts the band Cholesky's flops over the envelope (each column's entries below the
diagonal, m: m + m (m + 1)).
"""
import os
import inspect
import pickle
import sys
import time
import warnings

import numpy as np


def capture(state, steps):
    kept_at = f"{state}.cap{steps}"
    if os.path.exists(kept_at):
        with open(kept_at, "rb") as f:
            return pickle.load(f)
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
    with open(kept_at, "wb") as f:
        pickle.dump(finals[-1], f)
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
    params = inspect.signature(Hs._linearise.py_func).parameters
    api = "soa" if "K" in params else ("folded" if "jq" in params else "a545e50")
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
    shape = (3, m) if api == "soa" else (m, 3)
    s = np.empty(shape)
    z = np.empty(shape)
    if api == "soa":
        K = np.empty((8, m))
        D = np.empty((getattr(Hs, "D_ROWS", Hs.OUT + 9), m))
        E = np.empty((10, m))
        U = np.empty((2, m))
        K[Hs.S0:Hs.S0 + 3] = cones[:, :3].T
        K[Hs.Z0:Hs.Z0 + 3] = cones[:, 3:].T
        K[Hs.S0] += Hs.START * gamma
        K[Hs.Z0] += Hs.START
    s[:] = cones[:, :3] if api != "soa" else 0.0
    z[:] = cones[:, 3:] if api != "soa" else 0.0
    if api != "soa":
        s[:, 0] += Hs.START * gamma
        z[:, 0] += Hs.START
    rp, vr, ds, dz, u, wv, lam = (np.empty(shape) for _ in range(7))
    sc = np.empty((m, 6))
    yy = np.zeros_like(y)
    first = Hs._envelope(pos, js, ja, jb, NB)
    ent, diag = Hs._entries(pos, js, ja, jb, P, L.shape[1], L.shape[0])
    t = {}
    t["per solve: lattice order"] = best_of(lambda: Hs._lattice_order(nbr, js, ja, jb), reps)
    if api == "soa":
        t["per solve: envelope, entries, cone indices"] = best_of(
            lambda: (Hs._envelope(pos, js, ja, jb, NB), Hs._entries(pos, js, ja, jb, P, L.shape[1], L.shape[0]),
                     Hs._cone_indices(js, ja, jb, pos, K)), reps)
        jA, jB, pjs, pjA, pjB = Hs._cone_indices(js, ja, jb, pos, K)
    else:
        t["per solve: envelope and entries"] = best_of(
            lambda: (Hs._envelope(pos, js, ja, jb, NB), Hs._entries(pos, js, ja, jb, P, L.shape[1], L.shape[0])), reps)
    if api == "soa" and "cells" in params:
        # the cells laid out across the segments (_cell_rows, once a solve) for the sums over them (_cell_sums)
        into = np.empty((3, ptr[S])), np.empty(S)  # the solve's scratch, reused from solve to solve
        t["per solve: the cells' layout"] = best_of(lambda: Hs._cell_rows(ptr, lo, width, vol, fill, *into), reps)
        cells, rank, rows, mass = Hs._cell_rows(ptr, lo, width, vol, fill, *into)
        A = np.empty((4, S))
        A[3] = h[rank]
        t["linearise (with the stopping test)"] = best_of(
            lambda: Hs._linearise(h, K, js, jA, jB, jq, pos, ptr, lo, width, cells, rank, rows, mass, gamma, 0.01,
                                  curv, rd, D, Lf, ent, diag, tol_mass, yy, kty, U, A), reps)
        t["  its cone arithmetic (_cone_terms)"] = best_of(lambda: Hs._cone_terms(U, K, gamma, D), reps)
        t["  its cells' sums (_cell_sums)"] = best_of(lambda: Hs._cell_sums(cells, rows, A[3], 0.01, A[0], A[1], A[2]),
                                                      reps)
    elif api == "soa":
        t["linearise (with the stopping test)"] = best_of(
            lambda: Hs._linearise(h, K, js, jA, jB, jq, pos, ptr, lo, width, vol, fill, gamma, 0.01, curv, rd, D,
                                  Lf, ent, diag, tol_mass, yy, kty, U), reps)
        t["  its cone arithmetic (_cone_terms)"] = best_of(lambda: Hs._cone_terms(U, K, gamma, D), reps)
    elif api == "folded":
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
    # LAPACK's band Cholesky (dpbtrf, scipy, threads as OPENBLAS_NUM_THREADS says) on the same matrix, and the factors
    from scipy.linalg import lapack

    from granlab.solvers.reduced.band_cholesky import unpack
    A = unpack(matrix, P, S)
    A = A + np.tril(A, -1).T
    kd = int(max(abs(p - q) for p, q in zip(*np.nonzero(np.tril(A)))))
    ab = np.zeros((kd + 1, S))
    for d in range(kd + 1):
        ab[d, :S - d] = np.diagonal(A, -d)
    ab = np.asfortranarray(ab)
    t["  LAPACK dpbtrf on the same matrix"] = best_of(lambda: lapack.dpbtrf(ab, lower=1), reps)
    factor, info = lapack.dpbtrf(ab, lower=1)
    ours = unpack(L, P, S)
    lapack_flops = sum(min(kd, S - 1 - j) * (min(kd, S - 1 - j) + 2) for j in range(S))
    difference = max(float(np.max(np.abs(np.diagonal(ours, -d) - factor[d, :S - d]))) for d in range(kd + 1))
    u[:] = lam
    # the band's path of a _direction that also takes the dissection's factor (dissection=None, then its arrays)
    none = np.empty(0, np.int64)
    band_only = ((None, Lf) + (none,) * 5) if "dissection" in inspect.signature(Hs._direction.py_func).parameters else ()
    if api == "soa":
        Hs._take_lam(u, D)
        t["a direction (of two)"] = best_of(
            lambda: Hs._direction(pos, js, jA, jB, pjs, pjA, pjB, K, D, rd, L, P, first, inv, rhs, dh, u, E, U, *band_only),
            reps)
        t["corrector's right-hand side"] = best_of(lambda: Hs._corrector_rc(D, E, 1e-6, u), reps)
        t["  its cone arithmetic (_rhs_terms + _cone_steps)"] = best_of(
            lambda: (Hs._rhs_terms(D, u, K, U), Hs._cone_steps(D, u, K, U, E)), reps)
    elif api == "folded":
        t["a direction (of two)"] = best_of(
            lambda: Hs._direction(pos, js, ja, jb, sc, rd, rp, vr, s, z, L, P, first, inv, rhs, dh, ds, dz, u, wv), reps)
        t["corrector's right-hand side"] = best_of(lambda: Hs._corrector_rc(lam, wv, 1e-6, u), reps)
    else:
        t["a direction (of two)"] = best_of(
            lambda: Hs._direction(True, 1e-6, pos, js, ja, jb, sc, lam, rd, rp, vr, s, z, L, P, first, inv, rhs, dh,
                                  ds, dz, u, wv), reps)
    t["  its band solve"] = best_of(lambda: band_solve(L, P, first, inv, rhs), reps)
    t["  zeroing L (in the linearisation)"] = best_of(lambda: Lf.fill(0.0), reps)
    iteration = sum(v for k, v in t.items() if not k.startswith(("per solve", "  "))) + t["a direction (of two)"]
    T = TILE
    fi = np.repeat(first, T) * T
    flops = 0
    for j in range(NB * T):
        below = int(np.count_nonzero(fi[j + 1:j + (P + 1) * T] <= j))
        flops += below + below * (below + 1)
    chol_gflops = flops / t["band Cholesky"] / 1e6
    print(f"{api}: {S} segments, {m} cones, a band of {P + 1} tiles; the Cholesky's {flops / 1e6:.1f} Mflop over "
          f"the envelope at {chol_gflops:.1f} GFLOP/s")
    print(f"  dpbtrf: band {kd}, {lapack_flops / 1e6:.1f} Mflop at "
          f"{lapack_flops / t['  LAPACK dpbtrf on the same matrix'] / 1e6:.1f} GFLOP/s; its factor and ours differ by "
          f"{difference:.1e} (largest entry {np.abs(factor).max():.2g})")
    for k, v in t.items():
        print(f"  {k:38s} {v:.3f} ms")
    print(f"  {'an iteration':38s} {iteration:.3f} ms")
    print(f"  ns a cone an iteration outside the Cholesky and the band solves: "
          f"{1e6 * (iteration - t['band Cholesky'] - 2 * t['  its band solve']) / m:.0f}")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 40)
