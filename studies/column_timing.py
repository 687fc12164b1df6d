"""Speed record of the reduced form's column model: milliseconds a step, two code trees side by side in one run.

Usage:  python studies/column_timing.py --base /tmp/base-cols23 [--new .] [--n 32 60] [--until 0.32]
        [--repeats 2] [--scene pyramid_diag]
        python studies/column_timing.py --base /tmp/base-cols23 --builds [--n 60] [--repeats 3]

Each tree (``--base``: a worktree of the code to compare against, e.g. ``git worktree add
/tmp/base a545e50``; ``--new``: this checkout) runs in a process of its own
(``PYTHONPATH`` set to it), the two alternating ``--repeats`` times, so that both see the
same load.  A run turns the half-filled pyramid about its base diagonal (or the drum
about its axis), gamma = 0.7, 1200 steps a revolution, from rest to ``--until``
revolutions with solver ``newton``, and records per step the processor time of the step and of
the column model in it (the thread's, ``time.thread_time``: on a loaded machine a
process's wall time is mostly its wait for a core): ``NewtonSolver._build`` (binning the cells into columns, cutting
and windowing the segments, their neighbours) and ``NewtonSolver._remember_normals``
(the surface slopes carried to the next build).  A step is *rigid* when the solver found
it at rest (no iteration, nothing moved) and *flowing* when it moved material; the mean
over the flowing steps from 0.25 revolutions on is reported (the onset of flow is at about
0.1).  The first step, which also compiles what the numba cache lacks, is left out.

With ``--builds`` it times ``columns.build_model`` alone, both trees' modules loaded into
one process and called in turn (the steadiest comparison on a loaded machine): on the
pyramid's open cells, 40 times a build on a new lattice (slightly turned each time) and
then one on the same lattice with the slope of 60 % of the columns changed, as a flowing
step's two builds are; the fastest of ``--repeats`` rounds of each.

The fills of every 40th step are kept, and the largest difference between the trees'
fills at those steps is printed: the column model is the same model, so they agree to
the solver's tolerance (bit for bit where the model is bit-identical).  Timings are of the
computer that runs it under its load at the time: read them as ratios within one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

STEPS_PER_REVOLUTION = 1200
KEEP_EVERY = 40


def child(scene: str, n: int, until: float, out: str) -> None:
    """One tree's run: per-step times written to ``out`` (.npz)."""
    import warnings

    from granlab import verification as V
    from granlab.containers import Cylinder, Pyramid
    from granlab.geometry import Grid, open_fraction, settled_fill
    from granlab.solvers.reduced import solver as S

    warnings.simplefilter("ignore")
    container, axis = {"pyramid_diag": (Pyramid(1.0, 1.0), (1, 1, 0)), "cylinder": (Cylinder(0.5, 1.0), (0, 1, 0))}[scene]
    spent = {"build": 0.0, "normals": 0.0}

    def timed(name, method):
        def wrapper(self, *a, **k):
            start = time.thread_time()
            try:
                return method(self, *a, **k)
            finally:
                spent[name] += time.thread_time() - start
        return wrapper

    S.NewtonSolver._build = timed("build", S.NewtonSolver._build)
    S.NewtonSolver._remember_normals = timed("normals", S.NewtonSolver._remember_normals)
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, 0.5)[0]
    solver = S.NewtonSolver(grid, v, 0.7, container=container)
    rows, kept, kept_steps = [], [], []
    for k, (t, R) in enumerate(V.rotating(axis, STEPS_PER_REVOLUTION, until), start=1):
        spent["build"] = spent["normals"] = 0.0
        start = time.thread_time()
        r = solver.step(fill, R.T @ np.array([0.0, 0.0, 1.0]))
        total = time.thread_time() - start
        fill = r.fill
        rows.append((t / (2 * math.pi), total, spent["build"], spent["normals"], r.iterations, r.moved,
                     float(r.converged)))
        if k % KEEP_EVERY == 0:
            kept.append(fill)
            kept_steps.append(k)
    np.savez(out, rows=np.array(rows), fills=np.array(kept), steps=np.array(kept_steps),
             columns=np.array([solver.cells.volume.shape[0]]))


def time_builds(trees: dict, n: int, repeats: int) -> dict:
    """Milliseconds of a build on a new lattice and of the rebuild after a slope change, per tree (see the doc)."""
    import importlib.util

    from granlab.containers import Pyramid
    from granlab.geometry import Grid, open_fraction, settled_fill

    modules = {}
    for name, tree in trees.items():
        path = Path(tree).resolve() / "granlab" / "solvers" / "reduced" / "columns.py"
        spec = importlib.util.spec_from_file_location(f"columns_{name}", path)
        modules[name] = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = modules[name]
        spec.loader.exec_module(modules[name])
    C = modules["new"]
    container = Pyramid(1.0, 1.0)
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    cells = C.OpenCells.of(grid, v)
    fill_open = settled_fill(v, grid, 0.5)[0].ravel()[cells.index]
    side = 2 * cells.half_width + 1
    rng = np.random.default_rng(0)
    tilt1, tilt2 = rng.uniform(-0.3, 0.3, side * side), rng.uniform(-0.3, 0.3, side * side)
    changed = [np.where(rng.random(side * side) < 0.6, tilt1 + 1e-3, tilt1) for _ in range(40)]

    def lattice(k):
        up = np.array([0.3 + 0.001 * k, -0.2, 0.93])
        up /= np.linalg.norm(up)
        return (up, *C.initial_basis(up))

    best = {name: {"new_lattice_ms": math.inf, "slope_changed_ms": math.inf} for name in trees}
    for _ in range(repeats):
        for name, M in modules.items():
            scratch = {}
            M.build_model(cells, fill_open, *lattice(0), tilt1, tilt2, 2.0, False, scratch, 0.2)  # compiles
            first = second = 0.0
            for k in range(1, 41):
                fill = fill_open.copy()  # a new step's fill
                start = time.thread_time()
                M.build_model(cells, fill, *lattice(k), tilt1, tilt2, 2.0, False, scratch, 0.2)
                middle = time.thread_time()
                M.build_model(cells, fill, *lattice(k), changed[k - 1], tilt2, 2.0, False, scratch, 0.2)
                first += middle - start
                second += time.thread_time() - middle
            best[name]["new_lattice_ms"] = min(best[name]["new_lattice_ms"], 1e3 * first / 40)
            best[name]["slope_changed_ms"] = min(best[name]["slope_changed_ms"], 1e3 * second / 40)
    return {"n": n, "open_cells": int(cells.volume.shape[0]), "repeats": repeats, **best}


def summary(rows: np.ndarray) -> dict:
    rev, total, build, normals, its, moved = (rows[1:, i] for i in range(6))
    rigid = (its == 0) & (moved == 0)
    flowing = (moved > 0) & (rev >= 0.25)
    ms = lambda a, m: float(1e3 * a[m].mean()) if m.any() else math.nan  # noqa: E731
    return {"flowing_steps": int(flowing.sum()), "rigid_steps": int(rigid.sum()),
            "flowing_step_ms": ms(total, flowing), "flowing_columns_ms": ms(build + normals, flowing),
            "flowing_build_ms": ms(build, flowing), "flowing_normals_ms": ms(normals, flowing),
            "flowing_iterations": float(its[flowing].mean()) if flowing.any() else math.nan,
            "rigid_step_ms": ms(total, rigid), "rigid_columns_ms": ms(build + normals, rigid),
            "unconverged": int((rows[1:, 6] == 0).sum())}


def run_tree(tree: str, scene: str, n: int, until: float) -> np.lib.npyio.NpzFile:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run.npz")
        env = {**os.environ, "PYTHONPATH": str(Path(tree).resolve())}
        subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", scene, str(n), str(until), out],
                       env=env, check=True, cwd=tree)
        with np.load(out) as data:
            return {k: data[k] for k in data.files}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", help="the code tree to compare against (a worktree; required)")
    parser.add_argument("--new", default=".", help="the code tree measured (default: this checkout)")
    parser.add_argument("--n", type=int, nargs="+", default=[32, 60])
    parser.add_argument("--scene", default="pyramid_diag", choices=("pyramid_diag", "cylinder"))
    parser.add_argument("--until", type=float, default=0.32, help="revolutions each run turns")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--builds", action="store_true", help="time columns.build_model alone, in one process")
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        scene, n, until, out = args.child
        child(scene, int(n), float(until), out)
        return
    if not args.base:
        parser.error("--base is required")
    trees = {"base": args.base, "new": args.new}
    if args.builds:
        for n in args.n:
            print(json.dumps(time_builds(trees, n, args.repeats)), flush=True)
        return
    for n in args.n:
        runs = {name: [] for name in trees}
        for _ in range(args.repeats):
            for name, tree in trees.items():
                runs[name].append(run_tree(tree, args.scene, n, args.until))
        result = {"scene": args.scene, "n": n, "until_rev": args.until, "repeats": args.repeats}
        for name in trees:
            per = [summary(r["rows"]) for r in runs[name]]
            result[name] = {k: (min(p[k] for p in per) if k.endswith("_ms") else per[0][k]) for k in per[0]}
        a, b = runs["base"][0], runs["new"][0]
        result["fill_max_difference"] = float(np.abs(a["fills"] - b["fills"]).max())
        result["fills_identical_steps"] = int(sum(np.array_equal(x, y) for x, y in zip(a["fills"], b["fills"])))
        result["fills_compared_steps"] = int(len(a["fills"]))
        result["ratio_flowing_columns"] = result["base"]["flowing_columns_ms"] / result["new"]["flowing_columns_ms"]
        result["ratio_rigid_step"] = result["base"]["rigid_step_ms"] / result["new"]["rigid_step_ms"]
        print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
