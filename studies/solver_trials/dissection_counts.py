"""Cholesky fill and flops of the interior-point matrix's pattern under three orders: the band's (lattice rows), a
geometric nested dissection (the lattice lines), and minimum degree (SuperLU's MMD_AT_PLUS_A, and COLAMD).

Usage:  PYTHONPATH=TREE python studies/solver_trials/dissection_counts.py STATE.pkl.capSTEPS

``STATE.pkl.capSTEPS``: the final solve's inputs that ``iteration_kernels.py`` keeps.  Flops
per column j with c_j entries below the diagonal: c_j + c_j (c_j + 1), as ``iteration_kernels``
counts the band's over its tiled envelope; the exact fill by the elimination tree, the
dissection here a Python prototype of ``nested_dissection.dissection`` (the median rounded
as numpy's).
"""
import sys, pickle, time
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from granlab.solvers.reduced import interior_point as Hs
from granlab.solvers.reduced.band_cholesky import TILE

def graph(nbr):
    js, ja, jb, jq = Hs._constraints(nbr)
    S = nbr.shape[0]
    r, c = [np.arange(S)], [np.arange(S)]
    for p, q in ((js, ja), (js, jb), (ja, jb)):
        k = (p >= 0) & (q >= 0)
        r += [p[k], q[k]]; c += [q[k], p[k]]
    r = np.concatenate(r); c = np.concatenate(c)
    A = sp.csr_matrix((np.ones(r.size), (r, c)), shape=(S, S))
    A.sum_duplicates(); A.data[:] = 1.0
    return A, js, ja, jb

def coords(nbr):
    """The segments' lattice coordinates and pockets: the solver's own walk (``interior_point._lattice_coordinates``)."""
    return Hs._lattice_coordinates(nbr)[:3]

def column_counts(A, perm):
    """Column counts (below the diagonal) of the Cholesky factor of A[perm][:, perm], by the elimination tree."""
    B = A[perm][:, perm].tocsc()
    n = B.shape[0]
    struct = [None] * n
    children = [[] for _ in range(n)]
    counts = np.zeros(n, int)
    parent = np.full(n, -1)
    for j in range(n):
        rows = B.indices[B.indptr[j]:B.indptr[j + 1]]
        s = set(rows[rows > j].tolist())
        for c in children[j]:
            s |= struct[c]
            struct[c] = None
        s.discard(j)
        struct[j] = s
        counts[j] = len(s)
        if s:
            p = min(s); parent[j] = p; children[p].append(j)
    return counts, parent

def flops(counts):
    return int(np.sum(counts + counts * (counts + 1)))

def band_envelope(A, pos):
    """The band factor's flops over its tiled envelope (as iteration_kernels counts them) and the scalar envelope's."""
    S = A.shape[0]
    NB = (S + TILE - 1) // TILE
    Ac = A.tocoo()
    p, q = pos[Ac.row], pos[Ac.col]
    hi, lo = np.maximum(p, q), np.minimum(p, q)
    first = np.arange(NB)
    np.minimum.at(first, hi // TILE, lo // TILE)
    P = int(np.max(np.arange(NB) - first))
    fi = np.repeat(first, TILE) * TILE
    f = 0; nnz = 0
    for j in range(NB * TILE):
        below = int(np.count_nonzero(fi[j + 1:j + (P + 1) * TILE] <= j))
        f += below + below * (below + 1); nnz += below
    # scalar envelope: row i from its first nonzero column
    fr = np.arange(S); np.minimum.at(fr, hi, lo)
    col_below = np.zeros(S, int)
    for i in range(S):
        col_below[fr[i]:i] += 1
    return f, nnz, flops(col_below), int(col_below.sum()), P

def nested_dissection(x, y, comp, leaf):
    """Geometric nested dissection: each part split by the lattice line at its longer axis's median, separator last."""
    order = []
    def rec(idx):
        if idx.size <= leaf:
            # leaf: rows along the shorter axis
            xs, ys = x[idx], y[idx]
            key = (xs, ys) if np.ptp(xs) >= np.ptp(ys) else (ys, xs)
            order.extend(idx[np.lexsort(key)].tolist()); return
        xs, ys = x[idx], y[idx]
        c = xs if np.ptp(xs) >= np.ptp(ys) else ys
        m = int(np.median(c))
        left, sep, right = idx[c < m], idx[c == m], idx[c > m]
        if left.size == 0 and right.size == 0:
            order.extend(idx.tolist()); return
        rec(left); rec(right)
        order.extend(sep.tolist())  # the separator line, last
    for k in range(comp.max() + 1):
        rec(np.nonzero(comp == k)[0])
    return np.array(order)

def main(path):
    with open(path, "rb") as f:
        args = pickle.load(f)
    nbr = args[7]
    A, js, ja, jb = graph(nbr)
    S = A.shape[0]
    x, y, comp = coords(nbr)
    print(f"{path}: S = {S}, nnz(A) = {A.nnz}, lattice span {np.ptp(x)+1} x {np.ptp(y)+1}, {comp.max()+1} pockets")
    pos, P = Hs._lattice_order(nbr, js, ja, jb)
    bf, bnnz, ef, ennz, P2 = band_envelope(A, pos)
    perm_band = np.argsort(pos)
    cb, _ = column_counts(A, perm_band)
    print(f"band (lattice order, P = {P} tiles): tiled envelope {bnnz} entries, {bf/1e6:.2f} Mflop; "
          f"scalar envelope {ennz}, {ef/1e6:.2f} Mflop; true fill in that order {cb.sum()}, {flops(cb)/1e6:.2f} Mflop")
    res = {"band_tiled": bf}
    for leaf in (8, 16, 32, 64):
        perm = nested_dissection(x, y, comp, leaf)
        assert np.array_equal(np.sort(perm), np.arange(S))
        c, parent = column_counts(A, perm)
        res[f"nd{leaf}"] = flops(c)
        print(f"ND leaf {leaf}: L below diag {c.sum()}, {flops(c)/1e6:.2f} Mflop, band/ND {bf/flops(c):.2f}x")
    M = sp.csc_matrix(A + 10 * sp.eye(S))
    for spec in ("MMD_AT_PLUS_A", "COLAMD"):
        lu = spl.splu(M, permc_spec=spec, diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
        c, _ = column_counts(A, lu.perm_c.argsort() if False else np.argsort(lu.perm_c))
        print(f"{spec}: splu L.nnz-S {lu.L.nnz - S}; etree count {c.sum()}, {flops(c)/1e6:.2f} Mflop, band/it {bf/flops(c):.2f}x")

if __name__ == '__main__':
    main(sys.argv[1])
