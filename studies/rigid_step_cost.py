"""Processor time of a step where nothing slides: alg2, newton, and the run loop's own work a step.

Usage:  python studies/rigid_step_cost.py [n] [--newton-only]        (default n = 60)

The half-filled pyramid turned about its base diagonal (gamma = 0.7, 1200 steps a
revolution): one jump to 40 steps before the angle of repose (it compiles), then 35 steps
in which nothing slides, each timed with ``time.process_time``, for each solver in turn in
this process; and the work the run loop does a step besides the solver (the orientation,
gravity's direction, the volume and moment it records).  Every timed step is checked to
have moved nothing.  Compare within one run: the numbers are this computer's, under its
load.  ``--newton-only`` leaves alg2 out (its rigid step is several times newton's and compiles longer).
"""
import math
import sys
import time
import warnings

import numpy as np

from granlab.containers import Pyramid
from granlab.geometry import Grid, open_fraction, settled_fill
from granlab.solvers import solver_class
from granlab.schedules import FixedAxis
from granlab import simulation

warnings.simplefilter("ignore")
args = [a for a in sys.argv[1:] if not a.startswith("--")]
n = int(args[0]) if args else 60
kinds = ("newton",) if "--newton-only" in sys.argv[1:] else ("alg2", "newton")
spr = 1200
container = Pyramid(1.0, 1.0)
grid = Grid.around(container, n)
v = open_fraction(container, grid)
fill0 = settled_fill(v, grid, 0.5)[0]
schedule = FixedAxis((1.0, 1.0, 0.0))
onset = int(math.floor(math.atan(0.7) / (2 * math.pi) * spr))
axes = tuple(a.ravel() for a in grid.centres())
ks = list(range(onset - 40, onset - 5))
for kind in kinds:
    solver = solver_class(kind)(grid, v, 0.7, container=container)
    fill = fill0.copy()
    R = schedule.orientation(2 * math.pi * (ks[0] - 1) / spr)
    fill = solver.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill  # the jump, compiles
    times = []
    for k in ks:
        R = schedule.orientation(2 * math.pi * k / spr)
        up = R.T @ np.array([0.0, 0.0, 1.0])
        before = fill
        t0 = time.process_time()
        r = solver.step(fill, up)
        times.append(time.process_time() - t0)
        assert np.array_equal(before, r.fill), (kind, k)
        fill = r.fill
    print(f"{kind} n={n}: step where nothing slides, step processor ms median {1e3*np.median(times):.2f}, min {1e3*min(times):.2f} over {len(times)}")
# the run loop's own work a step: orientation, up, the volume and moment record
t = []
for k in ks:
    t0 = time.process_time()
    for _ in range(10):
        tt = 2 * math.pi * k / spr
        up = np.asarray(schedule.up(tt), dtype=float)
        schedule.orientation(tt)
        vol, mom = simulation._volume_and_moment(fill, axes)
        float(mom @ up)
    t.append((time.process_time() - t0) / 10)
print(f"run loop's record a step (turning gravity, volume and moment): median {1e3*np.median(t):.3f} ms")
