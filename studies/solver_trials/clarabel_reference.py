"""Exact reference for a captured stalled solve (cvxpy + Clarabel): does the exact optimum pass granlab.solvers.reduced.interior_point.measure?

Usage: python studies/solver_trials/clarabel_reference.py stalls/fail_stress_059.pkl 0
"""
import sys, pickle, numpy as np, cvxpy as cp, math
from granlab.solvers.reduced import interior_point as Hs
caps = pickle.load(open(sys.argv[1], "rb")); c = caps[int(sys.argv[2])]
ptr, lo, width, vol, fill, nbr, g = c["ptr"], c["lo"], c["width"], c["vol"], c["fill"], c["nbr"], c["gamma"]
S = nbr.shape[0]
seg = np.repeat(np.arange(S), np.diff(ptr))
h = cp.Variable(S)
x = (h[seg] - lo) / width - 0.5
F = cp.sum(cp.multiply(vol * width, 0.5 * cp.huber(x, 0.5) + 0.5 * x + 0.125)) - fill @ h[seg]
js, ja, jb, jq = Hs._constraints(nbr)
A = np.zeros((len(js), S)); Bm = np.zeros((len(js), S))
A[np.arange(len(js)), js] = 1; Bm[np.arange(len(js)), js] = 1
A[np.arange(len(js))[ja >= 0], ja[ja >= 0]] = -1; A[ja < 0] = 0
Bm[np.arange(len(js))[jb >= 0], jb[jb >= 0]] = -1; Bm[jb < 0] = 0
import scipy.sparse as sp
A = sp.csr_matrix(A); Bm = sp.csr_matrix(Bm)
gx = A @ h; gy = Bm @ h
con = cp.SOC(g * np.ones(len(js)), cp.vstack([gx, gy]), axis=0)
prob = cp.Problem(cp.Minimize(F), [con])
prob.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, max_iter=500)
print(prob.status)
hv = h.value
# duals of the SOC: (t, x) -> flux = x part
d = con.dual_value
print(type(d), [np.shape(v) for v in d] if isinstance(d, list) else np.shape(d))
for sgn in (1, -1):
    y = np.zeros((S, 4, 2))
    y[js, jq, 0] = sgn * d[1][0]; y[js, jq, 1] = sgn * d[1][1]
    y[js[ja < 0], jq[ja < 0], 0] = 0; y[js[jb < 0], jq[jb < 0], 1] = 0
    stat, top, gap = Hs.measure(hv, y, ptr, lo, width, vol, fill, nbr, g)
    print("clarabel sign", sgn, "measure", stat, top, gap)
yy = np.zeros((S, 4, 2)); yy[js, jq, 0] = d[1][0]; yy[js, jq, 1] = d[1][1]
h2 = c["h"].copy(); y2 = c["y"].copy(); out = np.zeros(5)
Hs.interior_point(h2, y2, ptr, lo, width, vol, fill, nbr, g, c["tol_mass"], c["tol_slope"], 100, out, c["cones"], np.full(Hs.plan_size(c["nbr"]), -1, np.int64), np.empty(0))
segv = lambda hh: np.bincount(seg, vol * np.clip((hh[seg] - lo) / width, 0, 1), minlength=S)
print("ipm out", out, "max |fill diff| ipm vs clarabel", np.abs(segv(h2) - segv(hv)).max(), "max |dh|", np.abs(h2 - hv).max())
w = int(np.argmax(np.abs(segv(h2) - segv(hv))))
print("worst seg", w, "h ipm", h2[w], "h clar", hv[w])
for s_ in (104,):
    print("seg", s_, "h ipm", h2[s_], "h clarabel", hv[s_], "flux ipm", y2[s_].round(5).tolist(), "flux clar", yy[s_].round(5).tolist())
