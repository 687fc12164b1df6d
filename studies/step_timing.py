"""Speed record: milliseconds per step of a solver on the drum and the paper's pyramid scene, optionally side by side
with another checkout of granlab (a git worktree of an older commit) in the same run.

Usage:
    python studies/step_timing.py [--solver alg2] [--n 32 48 60] [--steps-per-revolution 1200] [--flowing 60]
    python studies/step_timing.py --solver newton --n 32 60 --start 0.28 --end 0.5 --baseline /tmp/base

Without ``--start``: each scene starts at rest and turns (the drum about its axis y, the
half-filled pyramid about its base diagonal, gamma = 0.7) until material has flowed for
``--flowing`` steps; it reports the mean and largest milliseconds per flowing step and the
mean iterations, and the mean milliseconds of the steps of the rigid first part (left out
of the mean; its first step, which also compiles, left out of this one).

With ``--start S --end E`` (revolutions): the fill and the solver at ``S`` revolutions are
made once (by this checkout, pickled in ``--states``) and each code turns them on from
there to ``E``, in a subprocess of its own (``--baseline TREE`` adds TREE's code, run with
``PYTHONPATH=TREE``; the two alternate scene by scene).  The first ``WARM`` steps are left
out (the other code's first steps compile what is not cached); the rest are reported by
phase of the turn (``--phases``): ms per step, the loose and final solves'
iterations (mean, largest, how many reached 40), ms per iteration, the ms of a step in
its loose solves, in its final solves (a solve again with wider windows counts with its
kind) and in the rest (the column builds, the refill), and the unconverged steps, and at
the end how far the two codes' final fills lie apart (cell volumes).  The
pyramid's final solves are hard at 0.30-0.40 revolutions at 1200 steps a revolution (a
turn of 0.3 revolutions misses them).  Timings are of the computer that runs it, under its
load at the time: compare codes within one run, as ratios.  ``--clock process`` times the
workers by their processor time (``time.process_time``) rather than the wall clock: on a
machine shared with other jobs the wall clock counts the waits for a core too.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

SCENES = {"cylinder": ("cylinder", (0, 1, 0)), "pyramid_diag": ("pyramid", (1, 1, 0))}
#: steps after ``--start`` left out of the timing (the first compiles what is not cached)
WARM = 5


def _container(kind):
    from granlab.containers import Cylinder, Pyramid

    return Cylinder(1.0, 1.0) if kind == "cylinder" else Pyramid(1.0, 1.0)


def time_scene(name, n, solver, steps_per_revolution, flowing):
    from granlab import verification as V

    kind, axis = SCENES[name]
    repose = math.atan(0.7)
    rigid = int(math.ceil(repose / (2 * math.pi) * steps_per_revolution)) + 2
    run = V.march(_container(kind), n, 0.7, 0.5,
                  V.rotating(axis, steps_per_revolution, (rigid + flowing) / steps_per_revolution), solver)
    ms = 1e3 * np.array(run.seconds[rigid:])
    its = np.array(run.iterations[rigid:])
    still = 1e3 * np.array(run.seconds[1:rigid])  # the first step also compiles what is not cached
    return ms.mean(), ms.max(), its.mean(), run.converged.count(False), run.grid.shape, still.mean()


def make_state(name, n, solver, steps_per_revolution, start, path):
    """The fill and the solver after ``start`` revolutions from rest, by this checkout, pickled to ``path``.

    The solver is kept because what it carries from step to step (the surface's slope, the
    warm start) shapes the steps after: a fresh solver started from the same fill at 0.28
    revolutions misses the pyramid's hard phase.
    """
    from granlab.geometry import Grid, open_fraction, settled_fill
    from granlab.solvers import solver_class
    from granlab import verification as V

    kind, axis = SCENES[name]
    container = _container(kind)
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, 0.5)[0]
    s = solver_class(solver)(grid, v, 0.7, container=container)
    for _, R in V.rotating(axis, steps_per_revolution, start):
        fill = s.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill
    if hasattr(s, "_scratch"):
        s._scratch = {}  # the column builds' cache (rebuilt on the next step, bit for bit): not every checkout has its classes
    with open(path, "wb") as f:
        pickle.dump((fill, s), f)


def _clock():
    """The worker's clock: the wall clock, or the processor time where ``STEP_TIMING_CLOCK=process``."""
    return time.process_time if os.environ.get("STEP_TIMING_CLOCK") == "process" else time.perf_counter


def worker(name, n, solver, steps_per_revolution, start, end, state, fill_out):
    """Turn the stored fill and solver from ``start`` to ``end`` revolutions: per step (revolutions, seconds, loose
    iterations, final iterations, seconds in the solves, converged, moved), as JSON on stdout.  The solver pickled by
    one checkout is read by the other's classes (the same attributes)."""
    from granlab import verification as V
    from granlab.solvers.reduced import solver as N

    kind, axis = SCENES[name]
    with open(state, "rb") as f:
        fill, s = pickle.load(f)
    loose_tol = N.LOOSE * s.options.tol_mass if hasattr(s, "options") else math.inf
    solves = []
    inner = N.solve_heights
    clock = _clock()

    def timed(h, flux, model, nbr, gamma, tol_mass, *rest):
        t = clock()
        result, ended = inner(h, flux, model, nbr, gamma, tol_mass, *rest)
        solves.append((tol_mass >= 0.5 * loose_tol, result.iterations, clock() - t))
        return result, ended

    N.solve_heights = timed
    k0 = int(round(start * steps_per_revolution))
    rows = []
    for k, (t, R) in enumerate(V.rotating(axis, steps_per_revolution, end), start=1):
        if k <= k0:
            continue
        solves.clear()
        begin = clock()
        r = s.step(fill, R.T @ np.array([0.0, 0.0, 1.0]))
        seconds = clock() - begin
        fill = r.fill
        loose = sum(it for lo, it, _ in solves if lo)
        final = [it for lo, it, _ in solves if not lo]
        rows.append((k / steps_per_revolution, seconds, loose, final, sum(x for _, _, x in solves), bool(r.converged),
                     bool(r.moved > 0), sum(x for lo, _, x in solves if lo)))
    np.save(fill_out, fill)
    json.dump(rows, sys.stdout)


def run_worker(tree, args, name, n, state, fill_out):
    env = dict(os.environ, PYTHONPATH=str(tree), STEP_TIMING_CLOCK=args.clock)
    command = [sys.executable, str(Path(__file__).resolve()), "--worker", name, str(n), args.solver,
               str(args.steps_per_revolution), str(args.start), str(args.end), str(state), str(fill_out)]
    out = subprocess.run(command, env=env, capture_output=True, text=True, check=True, cwd=str(tree))
    return json.loads(out.stdout.strip().splitlines()[-1])


def summarise(rows, phases):
    """Per phase (lo, hi]: steps, ms per step, loose and final iterations, ms per iteration, unconverged."""
    rows = rows[WARM:]
    out = []
    for lo, hi in zip(phases[:-1], phases[1:]):
        sel = [r for r in rows if lo < r[0] <= hi + 1e-12 and r[6]]
        if not sel:
            continue
        ms = 1e3 * np.mean([r[1] for r in sel])
        loose = [r[2] for r in sel]
        final = [f for r in sel for f in r[3]]
        its = sum(r[2] + sum(r[3]) for r in sel)
        per_it = 1e3 * sum(r[4] for r in sel) / max(its, 1)
        in_loose = 1e3 * float(np.mean([r[7] for r in sel]))
        in_final = 1e3 * float(np.mean([r[4] - r[7] for r in sel]))
        out.append(dict(phase=f"{lo:.2f}-{hi:.2f}", steps=len(sel), ms=ms, loose=float(np.mean(loose)),
                        final=float(np.mean(final)) if final else 0.0, final_max=max(final) if final else 0,
                        final_40=sum(f >= 40 for f in final), ms_per_iteration=per_it, ms_loose=in_loose,
                        ms_final=in_final, ms_rest=ms - in_loose - in_final,
                        unconverged=sum(not r[5] for r in sel)))
    return out


def side_by_side(args):
    trees = {"new": Path(__file__).resolve().parent.parent}
    if args.baseline:
        trees = {"base": Path(args.baseline).resolve(), **trees}
    states = Path(args.states)
    states.mkdir(parents=True, exist_ok=True)
    phases = [args.start] + [p for p in args.phases if args.start < p < args.end] + [args.end]
    for n in args.n:
        for name in args.scenes:
            state = states / f"{name}_n{n}_{args.steps_per_revolution}_{args.start:g}.pkl"
            if not state.exists():
                make_state(name, n, args.solver, args.steps_per_revolution, args.start, state)
            results, fills = {}, {}
            order = list(trees) if (n + len(name)) % 2 == 0 else list(reversed(list(trees)))  # alternate who goes first
            for label in order:
                fills[label] = states / f"end_{label}_{name}_n{n}.npy"
                start = time.perf_counter()
                results[label] = summarise(run_worker(trees[label], args, name, n, state, fills[label]), phases)
                print(f"# {label} {name} n={n}: {time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
            for label in trees:
                for p in results[label]:
                    ratio = ""
                    if label == "new" and "base" in results:
                        same = [b for b in results["base"] if b["phase"] == p["phase"]]
                        if same:
                            ratio = f"  ({same[0]['ms'] / p['ms']:.2f}x faster than base)"
                    print(f"{label:4s} {name} n={n} {p['phase']} rev: {p['steps']} flowing steps, {p['ms']:.1f} ms/step, "
                          f"loose {p['loose']:.1f} + final {p['final']:.1f} iterations (final max {p['final_max']}, "
                          f">= 40: {p['final_40']}), {p['ms_per_iteration']:.2f} ms/iteration (a step: loose solves "
                          f"{p['ms_loose']:.1f} + final solves {p['ms_final']:.1f} + the rest {p['ms_rest']:.1f} ms), "
                          f"{p['unconverged']} unconverged{ratio}", flush=True)
            if len(fills) == 2:
                a, b = np.load(fills["base"]), np.load(fills["new"])
                print(f"     {name} n={n} final fills at {args.end:g} rev: largest cell difference {np.abs(a - b).max():.2e}, "
                      f"total material {a.sum():.6f} vs {b.sum():.6f} cell volumes", flush=True)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--worker":
        warnings.simplefilter("ignore")
        name, n, solver, spr, start, end, state, fill_out = argv[1:9]
        return worker(name, int(n), solver, int(spr), float(start), float(end), state, fill_out)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", default="alg2")
    parser.add_argument("--n", type=int, nargs="+", default=[32, 48, 60])
    parser.add_argument("--scenes", nargs="+", default=list(SCENES))
    parser.add_argument("--steps-per-revolution", type=int, default=1200)
    parser.add_argument("--flowing", type=int, default=60)
    parser.add_argument("--start", type=float, help="revolutions: turn on from the fill stored there (see above)")
    parser.add_argument("--end", type=float, default=0.5)
    parser.add_argument("--phases", type=float, nargs="+", default=[0.30, 0.40])
    parser.add_argument("--baseline", help="another granlab checkout (a worktree) timed in the same run")
    parser.add_argument("--states", default="/tmp/granlab_step_timing", help="where the stored fills are kept")
    parser.add_argument("--clock", choices=("wall", "process"), default="wall",
                        help="the workers' clock (with --start): the wall clock or their processor time")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    if args.start is not None:
        return side_by_side(args)
    for n in args.n:
        for name in args.scenes:
            start = time.perf_counter()
            mean, worst, its, bad, shape, still = time_scene(name, n, args.solver, args.steps_per_revolution,
                                                             args.flowing)
            print(f"{args.solver} {name} n={n} grid {shape} {args.steps_per_revolution} steps/rev: "
                  f"{mean:.1f} ms/step mean, {worst:.0f} max, {its:.1f} iterations/step, {bad} unconverged, "
                  f"{still:.1f} ms/step before the first flow "
                  f"(s/rev at this rate: {mean * args.steps_per_revolution / 1e3:.0f}; {time.perf_counter() - start:.0f} s)",
                  flush=True)


if __name__ == "__main__":
    main()
