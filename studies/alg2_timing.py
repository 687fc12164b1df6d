"""Speed record of alg2 on the paper's pyramid scene, optionally side by side with another checkout.

Usage:  python studies/alg2_timing.py [--n 32 48 60] [--flowing 8] [--rigid 4] [--steps-per-revolution 1200]
                                      [--base /path/to/checkout] [--option key=value ...]

The half-filled pyramid turned about its base diagonal (gamma = 0.7), 1200 steps a
revolution.  To keep the record short the run starts with one rigid jump to a few steps
before the angle of repose; then ``--rigid`` steps turn it rigidly (nothing slides) and
``--flowing`` steps follow from the first one in which material moves (0: the rigid
steps only).  For each grid it
prints the milliseconds of a rigid step, of a flowing step (mean and largest), the ADMM
iterations of a flowing step, the milliseconds an iteration, and the split of the
flowing steps' time among the kernels (the names the solver calls them by).

With ``--base`` the same record is taken of that checkout's ``granlab`` (e.g. a
``git worktree`` of an older commit), alternating the two per grid, each in its own
process: the ratio of the two is the speed-up, measured under the same load.  Timings are
of the computer that runs it, under its load at the time: compare within one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

#: functions whose time is reported, where the solver has them (module, attribute)
TIMED = (("kernels", "admm_rhs"), ("kernels", "admm_rhs_of_load"), ("kernels", "conjugate_gradient"), ("kernels", "admm_sweep"),
         ("kernels", "optimality"), ("kernels", "dual_infeasibility"), ("solver", "narrow_band"),
         ("solver", "grouping_neighbours"))


def option_value(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def instrument(timers: dict):
    """Wrap the functions of TIMED that exist so that their wall time adds up in ``timers``."""
    import importlib

    for module_name, attr in TIMED:
        module = importlib.import_module(f"granlab.solvers.alg2.{module_name}")
        function = getattr(module, attr, None)
        if function is None:
            continue

        def timed(*args, _f=function, _name=attr, **kwargs):
            start = time.perf_counter()
            try:
                return _f(*args, **kwargs)
            finally:
                timers[_name] = timers.get(_name, 0.0) + time.perf_counter() - start

        setattr(module, attr, timed)


def orientations(steps_per_revolution: int, rigid: int, total: int):
    """One jump to ``rigid`` steps before the angle of repose, then ``total`` regular steps."""
    from granlab.schedules import FixedAxis

    schedule = FixedAxis((1.0, 1.0, 0.0))
    start = int(math.floor(math.atan(0.7) / (2 * math.pi) * steps_per_revolution)) - rigid
    for k in range(start, start + total + 1):
        t = 2 * math.pi * k / steps_per_revolution
        yield t, schedule.orientation(t)


def worker(n: int, steps_per_revolution: int, rigid: int, flowing: int, options: dict) -> dict:
    """Time one run in this process (the granlab on sys.path); returns the record."""
    import numpy as np

    from granlab.containers import Pyramid
    from granlab.geometry import Grid, open_fraction, settled_fill
    from granlab.solvers import solver_class

    warnings.simplefilter("ignore")
    container = Pyramid(1.0, 1.0)
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    fill = settled_fill(v, grid, 0.5)[0]
    solver = solver_class("alg2")(grid, v, 0.7, container=container, **options)
    timers: dict = {}
    rigid_ms, flowing_ms, iterations, unconverged = [], [], [], 0
    steps = orientations(steps_per_revolution, rigid, rigid + flowing + 40)
    for k, (_, R) in enumerate(steps):
        if flowing == 0 and k > rigid:  # the rigid steps only
            break
        if k == 1:
            instrument(timers)  # the jump (and the compilation it may need) is left out
        before = fill
        start = time.perf_counter()
        result = solver.step(fill, R.T @ np.array([0.0, 0.0, 1.0]))
        seconds = time.perf_counter() - start
        fill = result.fill
        if k == 0:
            continue
        if not flowing_ms and np.array_equal(before, fill):
            rigid_ms.append(1e3 * seconds)
            continue
        flowing_ms.append(1e3 * seconds)
        iterations.append(result.iterations)
        unconverged += not result.converged
        if len(flowing_ms) == flowing:
            break
    total_iterations = max(sum(iterations), 1)
    return dict(n=n, shape=list(v.shape), rigid_ms=float(np.mean(rigid_ms)) if rigid_ms else float("nan"),
                flowing_ms=float(np.mean(flowing_ms)) if flowing_ms else float("nan"),
                flowing_max_ms=float(np.max(flowing_ms)) if flowing_ms else float("nan"),
                iterations=float(np.mean(iterations)) if iterations else float("nan"), ms_per_iteration=sum(flowing_ms) / total_iterations,
                unconverged=unconverged, split={k: round(v / max(sum(timers.values()), 1e-300), 3) for k, v in timers.items()})


def run_checkout(root: str, args, n: int) -> dict:
    """The worker in a fresh process with ``root`` first on the path."""
    command = [sys.executable, str(Path(__file__).resolve()), "--worker", "--n", str(n), "--flowing", str(args.flowing),
               "--rigid", str(args.rigid), "--steps-per-revolution", str(args.steps_per_revolution)]
    if root == os.path.abspath(os.path.join(os.path.dirname(__file__), "..")):
        command += ["--option", *args.option]
    env = dict(os.environ, PYTHONPATH=root)
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def describe(label: str, r: dict) -> str:
    split = ", ".join(f"{k} {100 * v:.0f} %" for k, v in sorted(r["split"].items(), key=lambda kv: -kv[1]))
    return (f"{label} n={r['n']} grid {tuple(r['shape'])}: rigid {r['rigid_ms']:.0f} ms/step; flowing "
            f"{r['flowing_ms']:.0f} ms/step mean, {r['flowing_max_ms']:.0f} max, {r['iterations']:.0f} iterations/step, "
            f"{r['ms_per_iteration']:.2f} ms/iteration, {r['unconverged']} unconverged; split: {split}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[32, 48, 60])
    parser.add_argument("--flowing", type=int, default=8)
    parser.add_argument("--rigid", type=int, default=4)
    parser.add_argument("--steps-per-revolution", type=int, default=1200)
    parser.add_argument("--base", default=None, help="another checkout to time side by side")
    parser.add_argument("--option", nargs="*", default=[], help="alg2 options (this checkout only) as key=value")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    options = {k: option_value(v) for k, v in (kv.split("=", 1) for kv in args.option)}
    if args.worker:
        print(json.dumps(worker(args.n[0], args.steps_per_revolution, args.rigid, args.flowing, options)))
        return
    here = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
    for n in args.n:
        mine = run_checkout(here, args, n)
        print(describe("this checkout", mine), flush=True)
        if args.base:
            base = run_checkout(os.path.abspath(args.base), args, n)
            print(describe("base", base), flush=True)
            print(f"n={n}: flowing step {base['flowing_ms'] / mine['flowing_ms']:.1f}x faster, rigid step "
                  f"{base['rigid_ms'] / mine['rigid_ms']:.1f}x faster, iterations {base['iterations']:.0f} -> "
                  f"{mine['iterations']:.0f}, ms/iteration {base['ms_per_iteration']:.2f} -> "
                  f"{mine['ms_per_iteration']:.2f}", flush=True)


if __name__ == "__main__":
    main()
