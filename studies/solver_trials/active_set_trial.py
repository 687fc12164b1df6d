"""Prototype: active-set Newton polish with a penalty on the active cones, certified by interior_point.measure."""
import pickle, sys, time, math
import numpy as np, scipy.sparse as sp, scipy.sparse.linalg as spl
from granlab.solvers.reduced import interior_point as Hs

def exactF(P, seg, S, h):
    x = (h[seg] - P["lo"]) / P["width"]
    g = np.bincount(seg, P["vol"] * np.clip(x, 0, 1) - P["fill"], minlength=S)
    d = np.bincount(seg, np.where((x > 0) & (x < 1), P["vol"] / P["width"], 0.0), minlength=S)
    return g, d

def polish(P, h, flux, eps=1e-6, delta=1e-8, act_margin=1e-3, maxit=6, verbose=False, tol_mass=1e-3, tol_slope=1e-4):
    nbr = P["nbr"]; S = nbr.shape[0]; gamma = P["gamma"]
    js, ja, jb, jq = Hs._constraints(nbr)
    m = len(js)
    seg = np.repeat(np.arange(S), np.diff(P["ptr"]))
    hasa = ja >= 0; hasb = jb >= 0
    ia = np.where(hasa, ja, 0); ib = np.where(hasb, jb, 0)
    def grads(h):
        gx = np.where(hasa, h[js] - h[ia], 0.0); gy = np.where(hasb, h[js] - h[ib], 0.0)
        return gx, gy
    y0 = flux[js, jq]  # (m, 2)
    gx, gy = grads(h); r = np.hypot(gx, gy)
    A = (np.abs(y0).sum(1) > 0) | (r > gamma - act_margin)
    h = h.copy()
    for it in range(maxit):
        gx, gy = grads(h); r = np.hypot(gx, gy)
        F1, F2 = exactF(P, seg, S, h)
        idx = np.flatnonzero(A)
        n1 = gx[idx] / np.maximum(r[idx], 1e-300); n2 = gy[idx] / np.maximum(r[idx], 1e-300)
        k = len(idx)
        rows = np.concatenate([np.arange(k), np.arange(k)[hasa[idx]], np.arange(k)[hasb[idx]]])
        cols = np.concatenate([js[idx], ja[idx][hasa[idx]], jb[idx][hasb[idx]]])
        vals = np.concatenate([n1 + n2, -n1[hasa[idx]], -n2[hasb[idx]]])
        B = sp.csr_matrix((vals, (rows, cols)), shape=(k, S))
        r2 = gamma - r[idx]
        H = sp.diags(F2 + delta) + (B.T @ B) / eps
        rhs = -F1 + B.T @ r2 / eps
        dh = spl.spsolve(H.tocsc(), rhs)
        t = (B @ dh - r2) / eps
        h = h + dh
        # flux certificate along the new gradients
        gx, gy = grads(h); r = np.hypot(gx, gy)
        y = np.zeros((m, 2))
        tt = np.maximum(t, 0.0)
        y[idx, 0] = tt * np.where(hasa[idx], gx[idx] / np.maximum(r[idx], 1e-300), 0)
        y[idx, 1] = tt * np.where(hasb[idx], gy[idx] / np.maximum(r[idx], 1e-300), 0)
        fl = np.zeros((S, 4, 2)); fl[js, jq] = y
        stat, top, gap = Hs.measure(h, fl, P["ptr"], P["lo"], P["width"], P["vol"], P["fill"], nbr, gamma)
        neg = (t < 0).sum(); viol = ((r > gamma + 0.5 * tol_slope) & ~A).sum()
        if verbose:
            print(f"   polish {it}: |A|={k} neg t={neg} new violated={viol} stat {stat:.2e} top {top:.2e} gap {gap:.2e} |dh|max {np.abs(dh).max():.2e}")
        if stat <= tol_mass and top <= tol_slope and gap <= tol_mass * tol_slope:
            return h, fl, it + 1, True, (stat, top, gap)
        # update active set: drop negative multipliers, add violated
        A[idx[t < 0]] = False
        A |= r > gamma + 0.5 * tol_slope
    return h, fl, maxit, False, (stat, top, gap)

if __name__ == "__main__":
    caps = pickle.load(open(sys.argv[1], "rb"))
    which = sys.argv[2] if len(sys.argv) > 2 else "final"
    for i, P in enumerate(caps):
        if which == "final" and P["tol"] > 2e-3: continue
        if which == "loose" and P["tol"] < 2e-3: continue
        t0 = time.perf_counter()
        h, fl, its, ok, res = polish(P, P["h0"], P["flux0"], verbose="-v" in sys.argv)
        seg = np.repeat(np.arange(len(h)), np.diff(P["ptr"]))
        def vols(hh):
            return np.bincount(seg, P["vol"] * np.clip((hh[seg] - P["lo"]) / P["width"], 0, 1), minlength=len(hh))
        err = np.abs(vols(h) - vols(P["h"])).max()
        print(f"cap {i} tol {P['tol']:g} ipm {P['iters']} -> polish {its} {'OK' if ok else 'FAIL'} res {res[0]:.1e} {res[1]:.1e} {res[2]:.1e}; fill vs ipm {err:.1e}")
