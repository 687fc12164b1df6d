"""Compile time of every numba dispatcher a granlab command compiles: the table of the cold start.

Usage (with an empty cache, else nothing compiles):
    NUMBA_CACHE_DIR=$(mktemp -d) python studies/compile_timing.py run pyramid_diag --set grid.n=12 \\
        --set rotation.steps_per_revolution=24 --set rotation.revolutions=3 -o /tmp/x.nc
    NUMBA_CACHE_DIR=$(mktemp -d) python studies/compile_timing.py --rest
    NUMBA_CACHE_DIR=$(mktemp -d) python studies/compile_timing.py --phases run pyramid_diag ...

The arguments are a ``granlab`` command line, run in this process; ``--rest`` instead
makes three steps at rest of the pyramid about its diagonal at n = 12 (the column model
and the stability test, no interior-point solve).  A listener on numba's
``numba:compile`` events takes the thread's processor time of every compile, exclusive
of the compiles it sets off (a caller compiles the callees it has not got first), and
the table lists them by dispatcher, largest first, with the signatures (a dispatcher
compiled for two signatures is listed with both).  Processor time, not wall time: on a
loaded machine a process's wall time is mostly its wait for a core.

``--phases`` (before the command) adds where the compiles' time goes, summed over all of
them: numba's lowering of the functions' bodies to LLVM IR (Python), the CPython and C
wrappers numba lowers for every dispatcher (called from Python or not), LLVM's function
passes, its module passes (run again on every callee linked into a caller's module) and
its machine code (likewise), writing the cache, and, spread over these, the cyclic garbage collector's pauses
while compiling; the rest is typing and numba's other passes.  It wraps methods of
numba's internals (``numba.core.codegen``, ``lowering``, ``caching``: numba 0.6x) for the
measurement; the command itself is unchanged.
"""

from __future__ import annotations

import sys
import time


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    start = time.thread_time()
    from numba.core import event

    stack, rows = [], []

    class Listener(event.Listener):
        def on_start(self, ev):
            stack.append([time.thread_time(), 0.0])

        def on_end(self, ev):
            begun, inner = stack.pop()
            spent = time.thread_time() - begun
            if stack:
                stack[-1][1] += spent
            d = ev.data["dispatcher"]
            rows.append((f"{d.py_func.__module__}.{d.py_func.__qualname__}", spent - inner, str(ev.data["args"])))

    event.register("numba:compile", Listener())
    phases = argv[:1] == ["--phases"]
    if phases:
        argv = argv[1:]
        spent_in = _instrument(stack)
    if argv[:1] == ["--rest"]:
        import warnings

        import numpy as np

        from granlab import verification as V
        from granlab.containers import Pyramid
        from granlab.geometry import Grid, open_fraction, settled_fill
        from granlab.solvers.reduced.solver import NewtonSolver

        warnings.simplefilter("ignore")
        container = Pyramid(1.0, 1.0)
        grid = Grid.around(container, 12)
        v = open_fraction(container, grid)
        fill = settled_fill(v, grid, 0.5)[0]
        solver = NewtonSolver(grid, v, 0.7, container=container)
        for _, R in V.rotating((1, 1, 0), 1200, 3 / 1200):
            fill = solver.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill
    else:
        from granlab.cli import main as granlab

        try:
            granlab(argv)
        except SystemExit:
            pass
    total = time.thread_time() - start
    table = {}
    for name, spent, args in rows:
        entry = table.setdefault(name, [0.0, []])
        entry[0] += spent
        entry[1].append(args)
    compiled = sum(v[0] for v in table.values())
    print(f"{total:.2f} s of processor time in all, {compiled:.2f} s compiling ({len(rows)} compiles, "
          f"{len(table)} dispatchers)")
    for name, (spent, signatures) in sorted(table.items(), key=lambda kv: -kv[1][0]):
        more = f"  ({len(signatures)} signatures)" if len(signatures) > 1 else ""
        print(f"{spent:7.2f} s  {name}{more}")
    if phases:
        print("where the compiles' processor time went:")
        collecting = spent_in.pop(GC, 0.0)
        for phase, spent in sorted(spent_in.items(), key=lambda kv: -kv[1]):
            print(f"{spent:7.2f} s  {100 * spent / compiled:4.1f} %  {phase}")
        rest = compiled - sum(spent_in.values())
        print(f"{rest:7.2f} s  {100 * rest / compiled:4.1f} %  typing and numba's other passes (the rest)")
        print(f"{collecting:7.2f} s  {100 * collecting / compiled:4.1f} %  of all these: {GC}")


GC = "Python's cyclic garbage collector's pauses, while compiling"


def _instrument(stack):
    """Wrap numba's compile phases to sum their thread time while a compile runs (``stack`` the listener's)."""
    import gc

    from numba.core import caching, codegen, lowering

    spent_in: dict = {}

    def timed(owner, method, phase):
        inner = getattr(owner, method)

        def wrapper(*args, **kwargs):
            begun = time.thread_time()
            try:
                return inner(*args, **kwargs)
            finally:
                spent_in[phase] = spent_in.get(phase, 0.0) + time.thread_time() - begun

        setattr(owner, method, wrapper)

    timed(lowering.Lower, "lower", "numba: lowering the bodies to LLVM IR")
    timed(lowering.Lower, "create_cpython_wrapper", "numba: lowering the CPython and C wrappers")
    timed(lowering.Lower, "create_cfunc_wrapper", "numba: lowering the CPython and C wrappers")
    timed(codegen.CPUCodeLibrary, "_optimize_functions", "LLVM: function passes")
    timed(codegen.CPUCodeLibrary, "_optimize_final_module", "LLVM: module passes (callees linked in)")
    timed(codegen.JITCodeLibrary, "_finalize_specific", "LLVM: machine code (callees linked in)")
    timed(caching.Cache, "save_overload", "numba: writing the cache")
    begun = [0.0]

    def collector(what, info):
        if not stack:
            return
        if what == "start":
            begun[0] = time.thread_time()
        else:
            spent_in[GC] = spent_in.get(GC, 0.0) + time.thread_time() - begun[0]

    gc.callbacks.append(collector)
    return spent_in


if __name__ == "__main__":
    main()
