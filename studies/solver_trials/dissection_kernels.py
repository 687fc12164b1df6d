"""The captured final solve's Newton matrix (its first iteration's): the band Cholesky and solve against the
supernodal one in a nested-dissection order, in one process: the factors' agreement and the times (best of REPS
calls, processor time).

Usage:  PYTHONPATH=TREE python studies/solver_trials/dissection_kernels.py STATE.pkl.capSTEPS LEAF [REPS]
"""
import sys, pickle, time
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl
sys.path.insert(0, __import__("os").path.dirname(__file__))
from granlab.solvers.reduced import interior_point as Hs
from granlab.solvers.reduced import nested_dissection as ND
from granlab.solvers.reduced.band_cholesky import TILE, band_cholesky, band_solve
import dissection_counts as CT

def newton_matrix(args):
    """The band-stored Newton matrix of the first iteration of the captured solve (as iteration_kernels makes it)."""
    h, y, ptr, lo, width, vol, fill, nbr, gamma, tol_mass = args[:10]
    cones = args[13]
    S = h.shape[0]
    js, ja, jb, jq = Hs._constraints(nbr)
    m = js.shape[0]
    pos, P = Hs._lattice_order(nbr, js, ja, jb)
    NB = (S + TILE - 1) // TILE
    L = np.zeros((NB * TILE, (P + 1) * TILE)); Lf = L.reshape(L.size)
    curv, rd, kty = (np.empty(S) for _ in range(3))
    K = np.empty((8, m)); D = np.empty((Hs.D_ROWS, m)); U = np.empty((2, m))
    K[Hs.S0:Hs.S0 + 3] = cones[:, :3].T; K[Hs.Z0:Hs.Z0 + 3] = cones[:, 3:].T
    K[Hs.S0] += Hs.START * gamma; K[Hs.Z0] += Hs.START
    Hs._neighbour_masks(ja, jb, K)
    yy = np.zeros_like(y)
    first = Hs._envelope(pos, js, ja, jb, NB)
    ent, diag = Hs._entries(pos, js, ja, jb, P, L.shape[1], L.shape[0])
    jA, jB, pjs, pjA, pjB = Hs._cone_indices(js, ja, jb, pos, K)
    into = np.empty((3, ptr[S])), np.empty(S)
    cells, rank, rows, mass = Hs._cell_rows(ptr, lo, width, vol, fill, *into)
    A = np.empty((4, S)); A[3] = h[rank]
    Hs._linearise(h, K, js, jA, jB, jq, pos, ptr, lo, width, cells, rank, rows, mass, gamma, 0.01,
                  curv, rd, D, Lf, ent, diag, tol_mass, yy, kty, U, A)
    return L, P, first, pos, nbr

def band_to_sparse(L, P, S):
    """The symmetric matrix held in band storage, sparse (band numbering)."""
    n = L.shape[0]
    i = np.repeat(np.arange(n), L.shape[1])
    j = (i // TILE - P) * TILE + np.tile(np.arange(L.shape[1]), n)
    v = L.ravel()
    k = (j >= 0) & (j <= i) & (v != 0) & (i < S)
    Lo = sp.csr_matrix((v[k], (i[k], j[k])), shape=(S, S))
    return (Lo + sp.tril(Lo, -1).T).tocsr()

def best_of(f, reps):
    f(); best = np.inf
    for _ in range(reps):
        t = time.process_time(); f(); best = min(best, time.process_time() - t)
    return 1e3 * best

def setup(path, leaf):
    with open(path, "rb") as f:
        args = pickle.load(f)
    L, P, first, pos, nbr = newton_matrix(args)
    S = pos.shape[0]
    A = band_to_sparse(L, P, S)[pos][:, pos]                           # segment numbering
    x, y, comp, nc = Hs._lattice_coordinates(nbr)
    order, parts = ND.dissection(x, y, comp, nc, leaf)
    An = A[order][:, order]
    Cl = sp.tril(An).tocsc(); Cl.sort_indices()
    pattern = (An - sp.diags(An.diagonal())).tocsr(); pattern.eliminate_zeros()
    t0 = time.perf_counter()
    sym = ND.analyse(pattern.indptr.astype(np.int64), pattern.indices.astype(np.int64), parts)
    tsym = time.perf_counter() - t0
    rptr, rows, width, base, size, sptr, seg, relptr, rel = sym
    Lx = ND.pack(Cl.indptr, Cl.indices, Cl.data, parts, rptr, rows, width, base, size)
    return L, P, first, S, An, parts, sym, Lx, tsym

def main(path, leaf, reps):
    L, P, first, S, An, parts, sym, Lx, tsym = setup(path, leaf)
    rptr, rows, width, base, size, sptr, seg, relptr, rel = sym
    N = parts.shape[0] - 1
    work = np.empty(int(np.max(np.diff(rptr))))
    F = Lx.copy()
    fargs = (parts, rptr, rows, width, base, sptr, seg, relptr, rel)
    ok = ND.supernodal_cholesky(F, *fargs)
    b = np.random.default_rng(1).standard_normal(S)
    xs = b.copy(); ND.supernodal_solve(F, parts, rptr, rows, width, base, xs, work)
    xr = spl.splu(An.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True)).solve(b)
    serr = np.abs(xs - xr).max() / np.abs(xr).max()
    res = np.abs(An @ xs - b).max() / np.abs(b).max()
    if S < 4000:
        ref = np.linalg.cholesky(An.toarray())
        Ld = ND.unpack(F, parts, rptr, rows, width, base, S)
        ferr = f"{np.abs(Ld - ref).max() / np.abs(ref).max():.1e}"
    else:
        ferr = "(not formed)"
    bf = 0
    for J in range(N):
        nr = int(np.count_nonzero(rows[rptr[J]:rptr[J + 1]] >= 0))
        for c in range(parts[J + 1] - parts[J]):
            mm = nr - c - 1; bf += mm + mm * (mm + 1)
    NB = L.shape[0] // TILE
    fi = np.repeat(first, TILE) * TILE
    bandf = 0
    for j in range(NB * TILE):
        below = int(np.count_nonzero(fi[j + 1:j + (P + 1) * TILE] <= j)); bandf += below + below * (below + 1)
    print(f"{path} leaf {leaf}: S {S}, {N} supernodes (largest {np.diff(rptr).max()} rows), {size} stored entries vs band "
          f"{L.size}; analysis {tsym*1e3:.1f} ms (its first call compiles); pos.def {ok}; factor rel err {ferr}, solve vs splu {serr:.1e}, residual {res:.1e}")
    print(f"  flops: band envelope {bandf/1e6:.2f} M, ND blocks {bf/1e6:.2f} M")
    rhs = np.zeros(L.shape[0]); inv = np.empty(L.shape[0])
    matrix = L.copy()
    for rnd in range(2):
        t_bc = best_of(lambda: (L.__setitem__(slice(None), matrix), band_cholesky(L, P, first, inv)), reps) \
            - best_of(lambda: L.__setitem__(slice(None), matrix), reps)
        t_bs = best_of(lambda: band_solve(L, P, first, inv, rhs), reps)
        t_nc = best_of(lambda: (F.__setitem__(slice(None), Lx), ND.supernodal_cholesky(F, *fargs)), reps) \
            - best_of(lambda: F.__setitem__(slice(None), Lx), reps)
        t_ns = best_of(lambda: ND.supernodal_solve(F, parts, rptr, rows, width, base, xs, work), reps)
        print(f"  round {rnd}: band cholesky {t_bc:.3f} ms ({bandf/t_bc/1e6:.1f} GFLOP/s), solve {t_bs:.3f} ms | "
              f"ND cholesky {t_nc:.3f} ms ({bf/t_nc/1e6:.1f} GFLOP/s of its blocks), solve {t_ns:.3f} ms; "
              f"factor + 3 solves: band {t_bc + 3 * t_bs:.3f}, ND {t_nc + 3 * t_ns:.3f} ({(t_bc + 3 * t_bs) / (t_nc + 3 * t_ns):.2f}x)")

if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 200)
