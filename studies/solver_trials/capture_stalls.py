"""Capture the failing solves of a stress scene (inputs of interior_point) to a pickle."""
import sys, math, pickle, warnings
import numpy as np
from granlab.study import load_study
from granlab.simulation import build_run
from granlab.solvers.reduced import interior_point as Hs, solver as N
name, upto, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
study = load_study("studies/stress.toml")
scene = [s for s in study.runs if s.name == name][0]
run = build_run(scene)
warnings.simplefilter("ignore")
caps = []
orig = Hs.interior_point
def ip(h, y, ptr, lo, width, vol, fill, nbr, gamma, tol_mass, tol_slope, maxit, out_, cones, order):
    args = dict(h=h.copy(), y=y.copy(), ptr=ptr, lo=lo, width=width, vol=vol, fill=fill, nbr=nbr, gamma=gamma,
                tol_mass=tol_mass, tol_slope=tol_slope, maxit=maxit, cones=cones.copy(), order=order.copy())
    r = orig(h, y, ptr, lo, width, vol, fill, nbr, gamma, tol_mass, tol_slope, maxit, out_, cones, order)
    if not out_[3]:
        args["out"] = out_.copy()
        caps.append(args)
    return r
Hs.interior_point = ip
fill = run.initial_fill
spr = scene.steps_per_revolution
for k in range(1, upto + 1):
    r = run.solver.step(fill, np.asarray(scene.schedule.up(2 * math.pi * k / spr), dtype=float))
    fill = r.fill
    if not r.converged:
        print("step", k, "unconverged", r.residual)
pickle.dump(caps, open(out, "wb"))
print(len(caps), "failed solves captured")
