"""Steps of the pyramid about its diagonal from a stored state (``step_timing.py``'s, at 0.25 revolutions), with the
band's factorisation and with the dissection's, twice each, in one process: ms a step (processor time) over steps
K0 to K1, iterations, and the time in the solves and in making the plans.

Usage:  PYTHONPATH=TREE python studies/solver_trials/dissection_steps.py STATE.pkl K0 K1
"""
import sys, pickle, time, warnings, copy
import numpy as np
warnings.simplefilter("ignore")
from granlab import verification as V
from granlab.solvers.reduced import solver as N, interior_point as Hs
state, k0, k1 = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
T = {}
def wrap(mod, name):
    f = getattr(mod, name)
    def g(*a, **k):
        t = time.process_time()
        try:
            return f(*a, **k)
        finally:
            T[name] = T.get(name, 0.0) + time.process_time() - t
            T[name + "#"] = T.get(name + "#", 0) + 1
    setattr(mod, name, g)
wrap(Hs, "dissection_plan"); wrap(Hs, "plan_size"); wrap(N, "solve_heights")
with open(state, "rb") as f:
    fill0, s0 = pickle.load(f)
k_start = int(round(0.25 * 1200))
rots = [R for k, (t, R) in enumerate(V.rotating((1, 1, 0), 1200, k1 / 1200), start=1) if k > k_start]
res = {}
for rep in range(2):
    for kind in ("band", "dissection"):
        fill, s = copy.deepcopy(fill0), copy.deepcopy(s0)
        s.options.factorisation = kind
        T.clear(); its = 0
        t = time.process_time()
        for i, R in enumerate(rots):
            if i == k0 - k_start:
                T.clear(); its = 0; t = time.process_time()
            r = s.step(fill, R.T @ np.array([0, 0, 1.0])); fill = r.fill; its += r.iterations
        tot = time.process_time() - t
        nsteps = len(rots) - (k0 - k_start)
        print(f"{kind:10s} {nsteps} steps: {tot / nsteps * 1e3:.1f} ms/step, {its / nsteps:.1f} it/step; " +
              ", ".join(f"{k} {v / nsteps * 1e3:.2f} ms" if not k.endswith('#') else f"{k} {v / nsteps:.1f}" for k, v in sorted(T.items())), flush=True)
        res[kind] = fill
print("largest difference", np.abs(res["band"] - res["dissection"]).max())
