"""Run captured failing solves through a variant of interior_point.py (as solver.solve_heights does: warm cones, then a restart)."""
import sys, pickle, glob, importlib.util, numpy as np, time
variant = sys.argv[1]
spec = importlib.util.spec_from_file_location("hv_" + variant, f"variants/hv_{variant}.py")
Hs = importlib.util.module_from_spec(spec); sys.modules[spec.name] = Hs; spec.loader.exec_module(Hs)
files = sorted(glob.glob("stalls/fail*.pkl"))
tot = ok = 0; its = 0; worst = []
t0 = time.perf_counter()
for f in files:
    for c in pickle.load(open(f, "rb")):
        if c["tol_mass"] > 2e-3:
            continue
        h = c["h"].copy(); y = c["y"].copy(); out = np.zeros(5)
        Hs.interior_point(h, y, c["ptr"], c["lo"], c["width"], c["vol"], c["fill"], c["nbr"], c["gamma"], c["tol_mass"],
                          c["tol_slope"], 100, out, c["cones"], np.full(Hs.plan_size(c["nbr"]), -1, np.int64), np.empty(0))
        n_it = out[0]
        if not out[3]:
            if c["cones"].shape[0]:
                h = c["h"].copy(); y = c["y"].copy()
            out = np.zeros(5)
            Hs.interior_point(h, y, c["ptr"], c["lo"], c["width"], c["vol"], c["fill"], c["nbr"], c["gamma"], c["tol_mass"],
                              c["tol_slope"], 400, out, np.empty((0, 6)), np.full(Hs.plan_size(c["nbr"]), -1, np.int64), np.empty(0))
            n_it += out[0]
        tot += 1; ok += bool(out[3]); its += n_it
        if not out[3]:
            worst.append(f"{f.split('/')[-1]}:{out[1]:.1e}")
print(f"{variant}: {ok}/{tot} converge, {its / max(tot,1):.0f} iterations a solve; failing: {' '.join(worst[:12])} ({time.perf_counter()-t0:.0f} s)")
