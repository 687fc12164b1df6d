"""Run chosen stress scenes (by name) for a number of revolutions; count unconverged steps."""
import sys, time, warnings, re
import numpy as np
from granlab.study import load_study
from granlab.simulation import build_run
import math

names = sys.argv[1].split(",")
revs = float(sys.argv[2]) if len(sys.argv) > 2 else None
study = load_study("studies/stress.toml")
warnings.simplefilter("ignore")
for scene in study.runs:
    label = scene.name if hasattr(scene, "name") else ""
    if not any(nm == label or label.endswith(nm) for nm in names):
        continue
    run = build_run(scene)
    spr = scene.steps_per_revolution
    N = scene.n_steps if revs is None else int(revs * spr)
    fill = run.initial_fill.copy()
    bad = []; its = 0; t0 = time.perf_counter(); worst = 0
    for k in range(1, N + 1):
        up = np.asarray(scene.schedule.up(2 * math.pi * k / spr), dtype=float)
        r = run.solver.step(fill, up)
        fill = r.fill; its += r.iterations
        if not r.converged:
            bad.append(k); worst = max(worst, r.residual)
    print(f"{label}: {N} steps, {len(bad)} unconverged (first {bad[:5]}, worst residual {worst:.3g}), "
          f"{its / N:.1f} it/step, {time.perf_counter() - t0:.1f} s", flush=True)
