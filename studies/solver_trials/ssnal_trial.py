"""Prototype: proximal ALM + semismooth Newton for the reduced problem (counts iterations)."""
import pickle, sys, time, math
import numpy as np, scipy.sparse as sp, scipy.sparse.linalg as spl
from granlab.solvers.reduced import interior_point as Hs

def setup(P):
    nbr = P["nbr"]; S = nbr.shape[0]
    js, ja, jb, jq = Hs._constraints(nbr)
    m = len(js)
    # G: (2m, S)
    rows, cols, vals = [], [], []
    for comp, other in ((0, ja), (1, jb)):
        ok = other >= 0
        r = 2 * np.arange(m)[ok] + comp
        rows += [r, r]; cols += [js[ok], other[ok]]; vals += [np.ones(ok.sum()), -np.ones(ok.sum())]
    G = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * m, S))
    seg = np.repeat(np.arange(S), np.diff(P["ptr"]))
    return dict(S=S, m=m, js=js, ja=ja, jb=jb, jq=jq, G=G, seg=seg)

def Fparts(P, D, h):
    x = (h[D["seg"]] - P["lo"]) / P["width"]
    c = np.clip(x, 0, 1)
    g = np.bincount(D["seg"], P["vol"] * c - P["fill"], minlength=D["S"])
    r = np.where(x <= 0, 0.0, np.where(x >= 1, x - 0.5, 0.5 * x * x))
    f = np.bincount(D["seg"], P["vol"] * P["width"] * r - P["fill"] * h[D["seg"]], minlength=D["S"])
    d = np.bincount(D["seg"], np.where((x > 0) & (x < 1), P["vol"] / P["width"], 0.0), minlength=D["S"])
    return f.sum(), g, d

def proj_excess(v, gamma):
    """p = v - Pi_B(v) per constraint (m,2), and the Jacobian data."""
    r = np.sqrt((v ** 2).sum(1))
    act = r > gamma
    scale = np.where(act, 1 - gamma / np.maximum(r, 1e-300), 0.0)
    return v * scale[:, None], r, act

def flux_to_y(D, flux):
    return np.stack([flux[D["js"], D["jq"], 0], flux[D["js"], D["jq"], 1]], 1) * 1.0

def y_to_flux(D, y):
    out = np.zeros((D["S"], 4, 2))
    out[D["js"], D["jq"]] = y
    return out

def mask(D, y):
    y = y.copy(); y[D["ja"] < 0, 0] = 0; y[D["jb"] < 0, 1] = 0; return y

def solve(P, h, flux, sigma=100.0, tau=1e-4, tol_mass=1e-3, tol_slope=1e-4, maxnewton=200, verbose=False):
    D = setup(P); G = D["G"]; gamma = P["gamma"]
    y = mask(D, flux_to_y(D, flux))
    newton = 0; outer = 0; factors = 0
    while True:
        hk = h.copy()
        # inner: minimise phi
        def phi(h):
            f, g, d = Fparts(P, D, h)
            v = y / sigma + (G @ h).reshape(-1, 2)
            p, r, act = proj_excess(v, gamma)
            val = f + 0.5 * sigma * (p ** 2).sum() - (y ** 2).sum() / (2 * sigma) + 0.5 * tau * ((h - hk) ** 2).sum()
            p = sigma * p
            return val, g, d, v, p, r, act
        for inner in range(50):
            val, g, d, v, p, r, act = phi(h)
            grad = g + G.T @ p.ravel() + tau * (h - hk)
            # Hessian
            vh = v / np.maximum(r, 1e-300)[:, None]
            a = np.where(act, 1 - gamma / np.maximum(r, 1e-300), 0.0)
            b = np.where(act, gamma / np.maximum(r, 1e-300), 0.0)
            # M = a I + b vh vh^T per constraint, block-diag 2x2
            M11 = a + b * vh[:, 0] ** 2; M22 = a + b * vh[:, 1] ** 2; M12 = b * vh[:, 0] * vh[:, 1]
            m = D["m"]
            idx = np.arange(m)
            Mb = sp.csr_matrix((np.concatenate([M11, M12, M12, M22]),
                                (np.concatenate([2 * idx, 2 * idx, 2 * idx + 1, 2 * idx + 1]),
                                 np.concatenate([2 * idx, 2 * idx + 1, 2 * idx, 2 * idx + 1]))), shape=(2 * m, 2 * m))
            H = sp.diags(d + tau) + sigma * (G.T @ Mb @ G)
            gn = np.abs(grad).max()
            # stop inner when gradient small relative to tol
            if gn < 0.1 * tol_mass:
                break
            dh = -spl.spsolve(H.tocsc(), grad)
            newton += 1; factors += 1
            t = 1.0
            while True:
                hn = h + t * dh
                vn = phi(hn)[0]
                if vn <= val + 1e-4 * t * (grad @ dh) or t < 1e-8:
                    break
                t *= 0.5
            h = hn
            if verbose:
                print(f"    newton t={t:.3g} |grad|={gn:.2e} act={act.sum()}")
        # outer update
        v = y / sigma + (G @ h).reshape(-1, 2)
        y = mask(D, sigma * proj_excess(v, gamma)[0])
        outer += 1
        fl = y_to_flux(D, y)
        stat, top, gap = Hs.measure(h, fl, P["ptr"], P["lo"], P["width"], P["vol"], P["fill"], P["nbr"], gamma)
        if verbose:
            print(f"  outer {outer} newton {newton} stat {stat:.2e} top {top:.2e} gap {gap:.2e}")
        if (stat <= tol_mass and top <= tol_slope and gap <= tol_mass * tol_slope) or newton >= maxnewton:
            break
    return h, fl, newton, outer, (stat, top, gap)

if __name__ == "__main__":
    caps = pickle.load(open(sys.argv[1], "rb"))
    sigma = float(sys.argv[2]) if len(sys.argv) > 2 else 100.0
    tau = float(sys.argv[3]) if len(sys.argv) > 3 else 1e-4
    for i, P in enumerate(caps[:int(sys.argv[4]) if len(sys.argv) > 4 else 6]):
        t = time.perf_counter()
        tol = P["tol"]
        h, fl, nn, no, res = solve(P, P["h0"].copy(), P["flux0"].copy(), sigma, tau, tol_mass=tol, tol_slope=tol / 10, verbose="-v" in sys.argv)
        D = setup(P)
        def vols(hh):
            x = np.clip((hh[D["seg"]] - P["lo"]) / P["width"], 0, 1)
            return np.bincount(D["seg"], P["vol"] * x, minlength=D["S"])
        err = np.abs(vols(h) - vols(P["h"])).max()
        print(f"cap {i} S={P['nbr'].shape[0]} tol={tol:g} cones_in={P['cones_in']} ipm_iters={P['iters']} -> newton {nn} outer {no} res {res[0]:.1e} {res[1]:.1e} {res[2]:.1e} |dh| vs ipm {err:.2e} ({time.perf_counter()-t:.1f}s)")
