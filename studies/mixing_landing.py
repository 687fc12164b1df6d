"""Where the stratified layer lands what it carries, against the drum's mirror map, and what sets its error.

    NUMBA_NUM_THREADS=1 python studies/mixing_landing.py            # every table (a few minutes)
    NUMBA_NUM_THREADS=1 python studies/mixing_landing.py --only landing --n 24 48 --steps-per-n 7.5

A drum (radius 0.5, length 1) a third full, turned about its own axis y. In the model a
particle that the bed carries into the flowing layer at a distance ``s`` along the
surface from the foot of the axis's perpendicular is laid down at ``-s``, at the depth
below the surface that it had above it: the mirror map, which keeps its distance from the
axis. Three tables:

1. **landing**: tracers (4,000, at random places in full cells) followed through the
   steps from 0.25 to 0.75 revolutions. For every move of a tracer through the layer, its
   place along the surface after the move against the mirror of its place before
   (``s_after + s_before``, cells; also over the moves that eroded within 0.3 of the
   radius of the middle of the surface) and its depth against its height (``d_after +
   d_before`` about the surface), rms over the moves, at each grid ``n`` with the steps a
   revolution given as multiples of ``n`` (``--steps-per-n``: 2.5 gives a step's wedge of
   1.26 cells at the rim, 7.5 one of 0.42 cells at every n);
2. **jitter**: the rms change of a column's height (cells) between consecutive flowing
   steps, against the wedge a step erodes at the rim. In the steady flow the free
   surface stands still in the frame of gravity, and so does the flow lattice's column
   at each place: the exact surface would not change, so the change is the discrete
   surface's own jitter as the container's cells pass through the columns. The layer
   pairs each step's erosion with its deposit by volume along the path, last in first
   out, so a jitter that is not in proportion to the step moves where a step's material
   lands by the jitter's volume over the wedge's thickness;
3. **steps**: the coaxial core's intensity of segregation (``core_shell``, radius 0.35)
   at one grid for several steps a revolution: exactly 1 at every step size.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

from granlab.mixing.motion import tracer_motion
from granlab.mixing.tracers import open_cell_centres
from granlab.scene import scene_from_dict
from granlab.simulation import build_run, run_scene

#: tan(angle of repose) of the runs (the scene's default)
GAMMA = 0.7
FILL = 0.3


def drum(n: int, steps: int, revolutions: float, species: dict | None = None) -> dict:
    d = {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": FILL, "gamma": GAMMA},
         "grid": {"n": n}, "solver": {"kind": "newton", "lattice": "flow"},
         "rotation": {"axis": [0, 1, 0], "steps_per_revolution": steps, "revolutions": revolutions}}
    if species is not None:
        d["species"] = species
    return d


def wedge_at_rim(n: int, steps: int) -> float:
    """The wedge a step erodes at the rim, in cells (the drum's radius is n / 2 cells)."""
    return 0.5 * n * 2.0 * math.pi / steps


def landing(n: int, steps: int, count: int = 4000, seed: int = 0) -> dict:
    """The tracers' landing errors over the moves from 0.25 to 0.75 revolutions (see the module's table 1)."""
    scene = scene_from_dict(drum(n, steps, 0.75))
    run = build_run(scene)
    motion = tracer_motion(run)
    f0 = run.initial_fill.ravel()[motion.index]
    rng = np.random.default_rng(seed)
    cell = rng.choice(np.flatnonzero(f0 > 0.99), count).astype(np.int64)
    offset = rng.uniform(-0.5, 0.5, (cell.size, 3))
    centres = open_cell_centres(run.grid, motion.index)
    h = run.grid.h
    fill = run.initial_fill.copy()
    before, after = [], []
    for k in range(1, scene.n_steps + 1):
        t = 2 * math.pi * k / steps
        fill = run.solver.step(fill, np.asarray(scene.schedule.up(t), dtype=float)).fill
        p0 = (centres[cell] + offset * h) / h
        moved = motion.move(cell, offset, fill)
        if k > steps // 4 and moved.any():
            R = np.asarray(scene.schedule.orientation(t))  # container frame -> lab frame, gravity -z
            before.append(p0[moved] @ R.T)
            after.append(((centres[cell[moved]] + offset[moved] * h) / h) @ R.T)
    before, after = np.concatenate(before), np.concatenate(after)
    b = math.atan(GAMMA)
    # the surface's downhill direction and normal in the lab frame: the sign that puts the eroded material uphill
    for sign in (1.0, -1.0):
        along = np.array([sign * math.cos(b), 0.0, -math.sin(b)])
        if (before @ along).mean() < 0:
            break
    normal = np.array([sign * math.sin(b), 0.0, math.cos(b)])
    s0, s1 = before @ along, after @ along
    d0, d1 = before @ normal, after @ normal
    level = np.median(np.concatenate([d0, d1]))
    err_s = s1 + s0
    err_d = (d1 - level) + (d0 - level)
    middle = np.abs(s0) < 0.3 * (0.5 * n)  # eroded within 0.3 of the radius of the middle of the surface
    return {"moves": err_s.size, "along_rms": float(np.sqrt((err_s**2).mean())), "along_mean": float(err_s.mean()),
            "middle_rms": float(np.sqrt((err_s[middle]**2).mean())) if middle.any() else float("nan"),
            "depth_rms": float(np.sqrt((err_d**2).mean())), "depth_mean": float(err_d.mean())}


def jitter(n: int, steps: int, revolutions: float = 0.7) -> float:
    """The rms change of a column's height between consecutive steps after half a revolution (cells)."""
    scene = scene_from_dict(drum(n, steps, revolutions))
    run = build_run(scene)
    fill = run.initial_fill.copy()
    last, changes = None, []
    for k in range(1, scene.n_steps + 1):
        fill = run.solver.step(fill, np.asarray(scene.schedule.up(2 * math.pi * k / steps), dtype=float)).fill
        column, _, _, height = run.solver._prev[:4]
        now = dict(zip(column.tolist(), height.tolist()))
        if k > steps // 2 and last is not None:
            d = np.array([now[c] - last[c] for c in now if c in last])
            changes.append(float(np.sqrt((d**2).mean())))
        last = now
    return float(np.mean(changes))


def core_intensity(n: int, steps: int, at=(0.5, 1, 2, 5)) -> list[float]:
    ds = run_scene(drum(n, steps, max(at), {"kind": "core_shell", "radius": 0.35, "axis": [0, 1, 0]}))
    intensity = ds.segregation_intensity.values
    return [float(intensity[int(round(r * steps))]) for r in at]


def main():
    warnings.simplefilter("ignore")
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", choices=("landing", "jitter", "steps"))
    ap.add_argument("--n", type=int, nargs="+", default=[24, 32, 48, 64])
    ap.add_argument("--steps-per-n", type=float, nargs="+", default=[2.5, 7.5],
                    help="steps a revolution as multiples of n (2.5: a wedge of 1.26 cells at the rim, 7.5: 0.42)")
    ap.add_argument("--core-n", type=int, default=24)
    ap.add_argument("--core-steps", type=int, nargs="+", default=[60, 180, 540])
    a = ap.parse_args()
    print(f"Drum radius 0.5, length 1, fill {FILL}, gamma {GAMMA}, about its axis y; solver newton, lattice along "
          "the flow.\n")
    if a.only in (None, "landing"):
        print("### Landing: tracers' moves through the layer against the mirror map (cells)\n")
        print("| n | steps | wedge at the rim | moves | along the surface: rms | mean | rms, eroded within 0.3 R of the "
              "middle | depth: rms | mean | seconds |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for n in a.n:
            for m in a.steps_per_n:
                steps = int(round(m * n))
                start = time.perf_counter()
                r = landing(n, steps)
                print(f"| {n} | {steps} | {wedge_at_rim(n, steps):.2f} | {r['moves']} | {r['along_rms']:.3f} | "
                      f"{r['along_mean']:+.3f} | {r['middle_rms']:.3f} | {r['depth_rms']:.3f} | {r['depth_mean']:+.3f} | "
                      f"{time.perf_counter() - start:.0f} |", flush=True)
        print()
    if a.only in (None, "jitter"):
        print("### Jitter: a column's height from one flowing step to the next (cells)\n")
        print("| n | steps | wedge at the rim | rms change of a column's height | change / wedge |")
        print("|---|---|---|---|---|")
        for n in a.n:
            for m in a.steps_per_n:
                steps = int(round(m * n))
                j = jitter(n, steps)
                w = wedge_at_rim(n, steps)
                print(f"| {n} | {steps} | {w:.2f} | {j:.4f} | {j / w:.3f} |", flush=True)
        print()
    if a.only in (None, "steps"):
        print(f"### Steps: the coaxial core's intensity of segregation at n = {a.core_n} (exactly 1)\n")
        print("| steps | wedge at the rim | I at 0.5 rev | 1 | 2 | 5 |")
        print("|---|---|---|---|---|---|")
        for steps in a.core_steps:
            vals = " | ".join(f"{v:.4f}" for v in core_intensity(a.core_n, steps))
            print(f"| {steps} | {wedge_at_rim(a.core_n, steps):.2f} | {vals} |", flush=True)


if __name__ == "__main__":
    main()
