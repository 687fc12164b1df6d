"""Trial: a granlab command whose interior-point method is compiled by a worker process meanwhile.

Usage (with an empty cache, else nothing compiles):
    NUMBA_CACHE_DIR=$(mktemp -d) /usr/bin/time python studies/cold_start_workers.py run pyramid_diag \\
        --set grid.n=12 --set rotation.steps_per_revolution=24 --set rotation.revolutions=3 -o /tmp/x.nc

numba compiles under one lock a process, so the only way to compile two kernels at once
is two processes: this one starts a worker that compiles
``interior_point.interior_point`` (with its 38 callees, most of the compile) for the
signature the reduced form's solver calls it with and writes it to the cache, while this
process runs the command (the column model and the rest test compile here); the first
call of ``interior_point`` here waits for the worker and then loads the kernel from the
cache.  The signature is the solver's (C-contiguous float64 and int64 arrays, Python
floats and an int); where it differed, this process would compile the kernel again
itself, and the line printed at the end says whether it loaded the worker's (a cache hit)
or compiled its own.  The answers are the command's own: the same kernel, compiled with
the same options (``band_cholesky``'s compile-event listener is registered in the worker
too).
"""

from __future__ import annotations

import subprocess
import sys
import time


def worker() -> None:
    """Compile ``interior_point`` for the solver's signature into the cache (the worker's whole job)."""
    import numba
    import numpy as np
    from numba.core import event

    from granlab.compile_notice import CollectLess
    from granlab.solvers.reduced import interior_point as Hs

    event.register("numba:compile", CollectLess())
    f1, i1 = np.zeros(1), np.zeros(1, np.int64)
    args = (f1, np.zeros((1, 4, 2)), i1, f1, f1, f1, f1, np.zeros((1, 4), np.int64), 0.7, 1e-9, 1e-9, 100, f1,
            np.zeros((0, 6)), i1, f1)
    Hs.interior_point.compile(tuple(numba.typeof(a) for a in args))


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    begun = time.perf_counter()
    proc = subprocess.Popen([sys.executable, __file__, "--worker"])
    from granlab.cli import main as granlab
    from granlab.solvers.reduced import interior_point as Hs

    kernel = Hs.interior_point
    waited = [0.0]

    def interior_point(*args):
        start = time.perf_counter()
        proc.wait()
        waited[0] = time.perf_counter() - start
        Hs.interior_point = kernel
        return kernel(*args)

    Hs.interior_point = interior_point
    try:
        granlab(argv)
    except SystemExit:
        pass
    proc.wait()
    hits = sum(kernel.stats.cache_hits.values())
    print(f"worker exit {proc.returncode}; waited {waited[0]:.1f} s for it; interior_point "
          f"{'loaded from the worker' if hits else 'compiled here'} ({len(kernel.signatures)} signature); "
          f"{time.perf_counter() - begun:.1f} s in all", file=sys.stderr)


if __name__ == "__main__":
    if sys.argv[1:] == ["--worker"]:
        worker()
    else:
        main()
