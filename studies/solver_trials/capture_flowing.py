"""Profile newton's flowing steps on the pyramid at n (breakdown by phase) and capture problems."""
import math, sys, time, pickle, warnings
import numpy as np
from granlab import verification as V
from granlab.containers import Pyramid, Cylinder
from granlab.solvers.reduced import columns as C, interior_point as Hs, solver as N

n = int(sys.argv[1]) if len(sys.argv) > 1 else 60
scene = sys.argv[2] if len(sys.argv) > 2 else "pyramid"
capture = sys.argv[3] if len(sys.argv) > 3 else None
T = {}
def wrap(mod, name, key=None):
    f = getattr(mod, name)
    key = key or name
    def g(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            T[key] = T.get(key, 0.0) + time.perf_counter() - t
    setattr(mod, name, g)
    return f
wrap(C, "build_model")
wrap(C, "compass_neighbours")
orig_solve = N.solve_heights
captured = []
def solve(h, flux, model, nbr, gamma, tol_mass, tol_slope, maxit, cones, order, *scratch):
    h0, f0 = h.copy(), flux.copy()
    t = time.perf_counter()
    r = orig_solve(h, flux, model, nbr, gamma, tol_mass, tol_slope, maxit, cones, order, *scratch)
    T["solve"] = T.get("solve", 0.0) + time.perf_counter() - t
    T["iters"] = T.get("iters", 0) + r[0].iterations
    T["solves"] = T.get("solves", 0) + 1
    if capture is not None:
        captured.append(dict(ptr=model.ptr, lo=model.lo, width=model.width, vol=model.vol, fill=model.fill, nbr=nbr,
                             gamma=gamma, tol=tol_mass, cones_in=cones.shape[0], h0=h0, flux0=f0, h=h.copy(), flux=flux.copy(), iters=r[0].iterations))
    return r
N.solve_heights = solve
for cls_name in ("_at_rest", "_refill", "_remember_normals", "_warm_start"):
    wrap(N.NewtonSolver, cls_name)
container, axis = (Pyramid(1.0, 1.0), (1, 1, 0)) if scene == "pyramid" else (Cylinder(1.0, 1.0), (0, 1, 0))
spr = 1200
rigid = int(math.ceil(math.atan(0.7) / (2 * math.pi) * spr)) + 2
flowing = int(sys.argv[4]) if len(sys.argv) > 4 else 40
warnings.simplefilter("ignore")
gen = V.rotating(axis, spr, (rigid + flowing) / spr)
from granlab.geometry import Grid, open_fraction, settled_fill
grid = Grid.around(container, n); v = open_fraction(container, grid)
fill = settled_fill(v, grid, 0.5)[0]
s = N.NewtonSolver(grid, v, 0.7, container=container)
rows = []
for k, (t, R) in enumerate(gen):
    T.clear()
    t0 = time.perf_counter()
    r = s.step(fill, R.T @ np.array([0, 0, 1.0]))
    dt = time.perf_counter() - t0
    fill = r.fill
    rows.append((k, dt, dict(T), r.moved > 0))
def summ(sel, label):
    if not sel: return
    tot = np.mean([d for _, d, _, _ in sel]) * 1e3
    keys = sorted({kk for _, _, T_, _ in sel for kk in T_})
    parts = {kk: np.mean([T_.get(kk, 0) for _, _, T_, _ in sel]) for kk in keys}
    print(f"{label}: {len(sel)} steps, {tot:.1f} ms/step; " + ", ".join(
        f"{kk} {parts[kk]*1e3:.2f}" if kk not in ('iters', 'solves') else f"{kk} {parts[kk]:.1f}" for kk in keys))
summ([r for r in rows[3:rigid]], "rigid")
summ([r for r in rows[rigid + 5:]], "flowing")
if capture:
    with open(capture, "wb") as f:
        pickle.dump(captured[-40:], f)
    print("captured", len(captured[-20:]))
