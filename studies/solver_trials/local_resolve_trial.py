"""Prototype: re-solve small neighbourhoods of the segments whose mass balance is off (outside heights fixed)."""
import sys, pickle, glob, numpy as np, math
from granlab.solvers.reduced import interior_point as Hs

STIFF = 1e4
REACH = 100.0

def balance(h, y, c):
    ptr, lo, width, vol, fill, nbr = c["ptr"], c["lo"], c["width"], c["vol"], c["fill"], c["nbr"]
    S = len(h)
    js, ja, jb, jq = Hs._constraints(nbr)
    fx = np.where(ja >= 0, y[js, jq, 0], 0.0); fy = np.where(jb >= 0, y[js, jq, 1], 0.0)
    kty = np.bincount(js, fx + fy, minlength=S) - np.bincount(ja[ja >= 0], fx[ja >= 0], minlength=S) \
        - np.bincount(jb[jb >= 0], fy[jb >= 0], minlength=S)
    seg = np.repeat(np.arange(S), np.diff(ptr))
    v = np.bincount(seg, vol * np.clip((h[seg] - lo) / width, 0, 1) - fill, minlength=S)
    return v + kty

def rings(nbr, core, k):
    mark = np.full(nbr.shape[0], -1); mark[core] = 0; front = list(core)
    for r in range(1, k + 1):
        new = []
        for s in front:
            for t in nbr[s]:
                if t >= 0 and mark[t] < 0:
                    mark[t] = r; new.append(t)
        front = new
    return mark

def polish(h, y, c, k=2):
    """Re-solve the segments within k rings of those whose balance is off, every other height and every flux of a
    cone reaching outside fixed (their flux a fixed source in the balance)."""
    nbr = c["nbr"]; ptr, lo, width, vol, fill = c["ptr"], c["lo"], c["width"], c["vol"], c["fill"]
    res = balance(h, y, c)
    bad = np.flatnonzero(np.abs(res) > c["tol_mass"])
    if bad.size == 0:
        return h, y, 0
    mark = rings(nbr, bad, k)
    R = mark >= 0
    sub = np.flatnonzero(R)
    index = np.full(len(h), -1); index[sub] = np.arange(len(sub))
    js, ja, jb, jq = Hs._constraints(nbr)
    inside = R[js] & ((ja < 0) | R[np.maximum(ja, 0)]) & ((jb < 0) | R[np.maximum(jb, 0)])
    touch = R[js] | ((ja >= 0) & R[np.maximum(ja, 0)]) | ((jb >= 0) & R[np.maximum(jb, 0)])
    boundary = touch & ~inside
    # the fixed fluxes of the boundary cones as sources of the segments of R
    fx = np.where(ja >= 0, y[js, jq, 0], 0.0) * boundary; fy = np.where(jb >= 0, y[js, jq, 1], 0.0) * boundary
    S = len(h)
    src = np.bincount(js, fx + fy, minlength=S) - np.bincount(ja[ja >= 0], fx[ja >= 0], minlength=S) \
        - np.bincount(jb[jb >= 0], fy[jb >= 0], minlength=S)
    snbr = np.where((nbr[sub] >= 0) & R[np.maximum(nbr[sub], 0)], index[np.maximum(nbr[sub], 0)], -1)
    counts = ptr[sub + 1] - ptr[sub]
    sptr = np.concatenate([[0], np.cumsum(counts)])
    cells = np.concatenate([np.arange(ptr[s], ptr[s + 1]) for s in sub])
    slo, swid, svol = lo[cells], width[cells], vol[cells]
    sfill = fill[cells].copy()
    sfill[sptr[:-1][counts > 0]] -= src[sub][counts > 0]   # V - (m - src) + internal = 0
    sh = h[sub].copy(); sy = y[sub].copy()
    out = np.zeros(5)
    order = np.full(Hs.plan_size(snbr), -1, np.int64)
    Hs.interior_point(sh, sy, sptr, slo, swid, svol, sfill, snbr, c["gamma"], c["tol_mass"] * 0.5, c["tol_slope"] * 0.5,
                      200, out, np.empty((0, 6)), order, np.empty(0))
    h2 = h.copy(); y2 = y.copy()
    h2[sub] = sh
    for j in np.flatnonzero(inside):
        y2[js[j], jq[j]] = sy[index[js[j]], jq[j]]
    return h2, y2, int(out[0])

if __name__ == "__main__":
    tot = ok0 = ok = 0
    for f in sorted(glob.glob("stalls/fail*.pkl")):
        for c in pickle.load(open(f, "rb")):
            if c["tol_mass"] > 2e-3:
                continue
            h = c["h"].copy(); y = c["y"].copy(); out = np.zeros(5)
            Hs.interior_point(h, y, c["ptr"], c["lo"], c["width"], c["vol"], c["fill"], c["nbr"], c["gamma"], c["tol_mass"],
                              c["tol_slope"], 100, out, c["cones"], np.full(Hs.plan_size(c["nbr"]), -1, np.int64), np.empty(0))
            tot += 1
            if out[3]:
                ok0 += 1; ok += 1; continue
            msg = []
            for k in (2, 4, 8):
                h2, y2, its = polish(h, y, c, k)
                stat, top, gap = Hs.measure(h2, y2, c["ptr"], c["lo"], c["width"], c["vol"], c["fill"], c["nbr"], c["gamma"])
                passed = stat <= c["tol_mass"] and top <= c["tol_slope"] and gap <= c["tol_mass"] * c["tol_slope"]
                msg.append(f"k={k}: {its} it stat {stat:.1e} top {top:.1e} gap {gap:.1e}")
                if passed:
                    ok += 1; break
            print(f.split('/')[-1], f"before stat {out[1]:.1e}", "; ".join(msg), "PASS" if passed else "FAIL")
    print(f"{ok0}/{tot} converged by the IPM, {ok}/{tot} after the local polish")
