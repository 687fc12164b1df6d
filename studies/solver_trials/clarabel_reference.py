"""Exact reference for a captured stalled solve (cvxpy + Clarabel): does the exact optimum pass granlab.solvers.reduced.interior_point.measure?

Usage: python studies/solver_trials/clarabel_reference.py stalls/fail_stress_059.pkl 0
"""
import sys, pickle, numpy as np
from granlab.solvers.reduced import interior_point as Hs
from long_solves_clarabel import clarabel
caps = pickle.load(open(sys.argv[1], "rb")); c = caps[int(sys.argv[2])]
ptr, lo, width, vol, fill, nbr, g = c["ptr"], c["lo"], c["width"], c["vol"], c["fill"], c["nbr"], c["gamma"]
S = nbr.shape[0]
seg = np.repeat(np.arange(S), np.diff(ptr))
status, hv, con = clarabel(c)  # the same problem as long_solves_clarabel.py
print(status)
js, ja, jb, jq = Hs._constraints(nbr)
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
