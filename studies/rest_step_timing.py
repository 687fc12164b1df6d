"""Speed record of the step where nothing slides: where its time goes, phase by phase, two code trees in one run.

Usage:
    python studies/rest_step_timing.py --base /work/wt/base-a545e50 [--new .] [--n 60] [--steps 100] [--rounds 2]
    python studies/rest_step_timing.py --base /work/wt/base-a545e50 --onset [--n 24 32 60] [--scene pyramid_diag]

Each tree runs in a process of its own (``PYTHONPATH`` set to it), the two alternating
``--rounds`` times.  A run turns the half-filled pyramid about its base diagonal (or
about a base edge, or the drum about its axis), gamma = 0.7, 1200 steps a revolution,
from rest with solver ``newton``; the steps 6 to ``--steps`` that the solver finds at
rest (no iteration, nothing moved) are timed with the thread's processor time
(``time.thread_time``: on a loaded machine a process's wall time is mostly its wait for
a core), each of the solver's methods and kernels that a tree has wrapped with the same
clock (exclusive of what it calls): the phases of the table in
``reports/solver_trials/README.md`` ("Issue 23, part C").  A name one tree lacks is
left out of its table.

With ``--onset``: the step at which each tree's run first moves material, the steps it
solved without moving any, and the last step up to which the two trees' fills are equal
bit for bit.  Timings are of the computer that runs it under its load at the time: read
them as ratios within one run.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SCENES = {"pyramid_diag": ("pyramid", (1, 1, 0)), "pyramid_edge": ("pyramid", (1, 0, 0)), "cylinder": ("cylinder", (0, 1, 0))}
#: steps left out at the start (the first compiles what the numba cache lacks)
WARM = 5


def _setup(scene, n):
    from granlab import verification as V
    from granlab.containers import Cylinder, Pyramid
    from granlab.geometry import Grid, open_fraction, settled_fill
    from granlab.solvers.reduced import solver as S

    kind, axis = SCENES[scene]
    container = Pyramid(1.0, 1.0) if kind == "pyramid" else Cylinder(1.0, 1.0)
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, 0.5)[0]
    return S.NewtonSolver(grid, v, 0.7, container=container), fill, axis, V


def phases(scene: str, n: int, steps: int) -> dict:
    """One tree's breakdown: ms a step at rest by phase (thread time, exclusive)."""
    from granlab.solvers.reduced import columns as C
    from granlab.solvers.reduced import interior_point as Hs
    from granlab.solvers.reduced import solver as S

    spent, stack = {}, []

    def wrap(owner, name, label):
        f = getattr(owner, name, None)
        if f is None:
            return

        @functools.wraps(f)
        def timed(*a, **k):
            start = time.thread_time()
            stack.append(0.0)
            try:
                return f(*a, **k)
            finally:
                dt = time.thread_time() - start
                inner = stack.pop()
                if stack:
                    stack[-1] += dt
                spent[label] = spent.get(label, 0.0) + dt - inner

        setattr(owner, name, timed)

    build = "column model: binning, cutting, windows, gathers"
    wraps = [(S.NewtonSolver, "step", "the rest of step (the fill's gather and copy)"),
             (S.NewtonSolver, "_finish", "the rest of step (the fill's gather and copy)"),
             (S.NewtonSolver, "_fill_open", "the fill's gather (the open cells)"),
             (S.NewtonSolver, "_basis", "the lattice's axes"),
             (S.NewtonSolver, "_tilt", "slopes carried (tilt, surface slopes, normals)"),
             (S.NewtonSolver, "_remember_normals", "slopes carried (tilt, surface slopes, normals)"),
             (C, "surface_slopes", "slopes carried (tilt, surface slopes, normals)"),
             (S.NewtonSolver, "_build", build), (C, "build_model", build),
             (C, "single_columns", "its kernel (single_columns: binning, windows, placing by height)"),
             (C, "segment_neighbours", "neighbour lists and compass neighbours"),
             (C, "compass_neighbours", "neighbour lists and compass neighbours"),
             (S.NewtonSolver, "_at_rest", "stability test"), (S.NewtonSolver, "_warm_start", "stability test"),
             (S.NewtonSolver, "_plane_guess", "stability test"), (Hs, "rest_heights", "stability test"),
             (Hs, "measure", "its residual (measure)")]
    try:
        from granlab.solvers.reduced import rest as R

        wraps += [(R, "rest_ranges", "stability test: rest_ranges (ranges, plane)"),
                  (R, "rest_level", "stability test: rest_level (sweeps, measures)")]
    except ImportError:
        pass
    for owner, name, label in wraps:
        wrap(owner, name, label)
    s, fill, axis, V = _setup(scene, n)
    ups = [R_.T @ np.array([0.0, 0.0, 1.0]) for _, R_ in V.rotating(axis, 1200, steps / 1200)]
    for up in ups[:WARM]:
        fill = s.step(fill, up).fill
    spent.clear()
    total, rest, solved = 0.0, 0, 0
    for up in ups[WARM:]:
        before = dict(spent)
        start = time.thread_time()
        r = s.step(fill, up)
        dt = time.thread_time() - start
        if r.iterations or r.moved:  # solved: not a step at rest
            spent.clear()
            spent.update(before)
            solved += 1
            fill = r.fill
            continue
        total += dt
        rest += 1
        fill = r.fill
    return {"n": n, "steps_at_rest": rest, "solved": solved, "ms_per_step": 1e3 * total / max(rest, 1),
            "phases_ms": {k: 1e3 * v / max(rest, 1) for k, v in sorted(spent.items(), key=lambda kv: -kv[1])}}


def onset(scene: str, n: int, steps: int) -> dict:
    """One tree's run from rest: per step (iterations, moved, fill's hash)."""
    import hashlib

    s, fill, axis, V = _setup(scene, n)
    rows = []
    for k, (_, R_) in enumerate(V.rotating(axis, 1200, steps / 1200), start=1):
        r = s.step(fill, R_.T @ np.array([0.0, 0.0, 1.0]))
        fill = r.fill
        rows.append((k, int(r.iterations), float(r.moved), hashlib.md5(fill.tobytes()).hexdigest()))
        if r.moved > 0 and len([x for x in rows if x[2] > 0]) >= 3:
            break
    return {"rows": rows}


def run_tree(tree: str, mode: str, scene: str, n: int, steps: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(Path(tree).resolve())}
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", mode, scene, str(n), str(steps)],
                         env=env, check=True, cwd=tree, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", help="the code tree to compare against (a worktree; required)")
    parser.add_argument("--new", default=".", help="the code tree measured (default: this checkout)")
    parser.add_argument("--n", type=int, nargs="+", default=[60])
    parser.add_argument("--scene", default="pyramid_diag", choices=list(SCENES))
    parser.add_argument("--steps", type=int, default=100, help="steps from rest (--onset: at most this many)")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--onset", action="store_true", help="the first step that moves material, per tree")
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    import warnings

    warnings.simplefilter("ignore")
    if args.child:
        mode, scene, n, steps = args.child
        print(json.dumps((phases if mode == "phases" else onset)(scene, int(n), int(steps))))
        return
    if not args.base:
        parser.error("--base is required")
    trees = {"base": args.base, "new": args.new}
    for n in args.n:
        if args.onset:
            steps = max(args.steps, int(math.ceil(1200 * math.atan(0.7) / (2 * math.pi))) + 20)
            runs = {name: run_tree(tree, "onset", args.scene, n, steps)["rows"] for name, tree in trees.items()}
            out = {"scene": args.scene, "n": n}
            for name, rows in runs.items():
                out[name] = {"first_moved": next((r[0] for r in rows if r[2] > 0), None),
                             "solved_not_moved": [r[0] for r in rows if r[1] > 0 and r[2] == 0]}
            a, b = runs["base"], runs["new"]
            same = 0
            while same < min(len(a), len(b)) and a[same][3] == b[same][3]:
                same += 1
            out["fills_equal_through_step"] = same
            print(json.dumps(out), flush=True)
            continue
        for r in range(args.rounds):
            for name, tree in trees.items():
                result = run_tree(tree, "phases", args.scene, n, args.steps)
                print(json.dumps({"tree": name, "round": r + 1, **result}), flush=True)


if __name__ == "__main__":
    main()
