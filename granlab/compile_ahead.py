"""The interior-point method compiled by two processes at once while a run's first steps compile.

A run from an empty compile cache spends most of its first minute in numba (the first
run after installing granlab, or after a change to a kernel's source).  numba compiles
under one lock a process, so a process compiles one kernel at a time; most of that
compile is the interior-point method of the reduced form (``interior_point.interior_point``
and its callees), which a run needs only at its first flowing step, and the rest (the
column model, the test for a surface at rest) is what it needs before.  So the command
line (``granlab run``, ``granlab study`` in one process) calls :func:`start`: a worker
process compiles ``interior_point`` into numba's cache (its typing compiles the callees
in the order the body calls them, and loads from the cache each one already there),
while this process compiles the callees that the worker reaches last (:data:`HERE`, in
the reverse order; :data:`HERE_DISSECTION` for the nested dissection's) and then the run's
own first kernels.  The run's first solve (:func:`wait`, called by ``solve_heights``)
waits for the worker and loads the kernel from the cache instead of compiling it.  A scene
with ``[species]`` also starts a second worker for the stratified layer's kernel
(``layer._stratified_carry``, about as long a compile as the interior-point method's),
which a species run needs only after its first flowing step (:func:`wait` with
``"layer"``, called by ``layer.stratified_carry``).  ``granlab study --jobs N`` calls
:func:`start` and :func:`wait` before it starts its run processes, which would otherwise
each compile the same kernels at the same time, and which then load them.

Nothing depends on the worker: where it is not started (the kernel already cached, a
single usable processor, ``alg2``, ``NUMBA_DISABLE_JIT``, ``GRANLAB_COMPILE_AHEAD=0``),
where it fails, or where it compiled another signature than the solver calls, the run
compiles what it lacks itself, as it would have without it.  Both processes compile the
same code with the same options (``band_cholesky`` registers its compile listener on
import, in the worker too) and the kernels carry no licence to reassociate (``FAST`` is
off), so the answers are the same bit for bit whichever process compiled what.
``reports/cold_start/`` measures the gain.
"""

from __future__ import annotations

import atexit
import os
import subprocess
import sys

#: set to "0" to never start the worker
ENV = "GRANLAB_COMPILE_AHEAD"

#: seconds the first solve waits for the worker at most (then it compiles the kernel itself): several times the
#: worker's compile on a loaded machine
WAIT_AT_MOST = 300.0

#: the workers of this process by job ("solver": the interior-point method; "layer": the stratified layer's kernel),
#: each until the first call that needs its kernel has waited for it
_workers: dict[str, subprocess.Popen] = {}

#: the argument types ``layer.stratified_carry`` calls ``layer._stratified_carry`` with (:func:`types_of`'s letters;
#: ``tests/test_compile_ahead.py`` checks them against a species run)
LAYER = ("i1 i1 f1 f1 f1 f1 i1 i1 f1 i1 i1 i f f1 f3 f3 i1 f f f2 f1 i1 f2 f1 b1 f2 b i1 i1 f1 i1 f1 i1 f2 f2")

#: callees of the band's ``interior_point`` that this process compiles while the worker compiles the rest: the ones
#: the worker's typing of ``interior_point`` reaches last, in the reverse of that order, so that each is in the cache
#: by the time the worker needs it (one the worker reaches first it compiles itself as well: the same code, no harm).
#: Their argument types in :func:`types_of`'s letters; ``tests/test_compile_ahead.py`` checks them against what
#: ``interior_point`` calls.
HERE = (
    ("_centrality_u", "f2 f2 f2 f f f f2"),
    ("_corrector_rc", "f2 f2 f f2"),
    ("_complementarity", "f2 f2 f"),
    ("_direction", "i1 i1 i1 i1 i1 i1 i1 f2 f2 f1 f2 i i1 f1 f1 f1 f2 f2 f2 none f1 i1 i1 i1 i1 i1"),
    ("_flux", "i1 i1 f2 f3"),
    ("band_cholesky", "f2 i i1 f1"),
    ("_linearise", "f1 f2 i1 i1 i1 i1 i1 i1 f1 f1 f2 i1 i1 f1 f f f1 f1 f2 f1 i2 i1 f f3 f1 f2 f2"),
    ("_cell_rows", "i1 f1 f1 f1 f1 f2 f1"),
)

#: this process's share where the worker compiles the nested dissection's ``interior_point``: the correctors and
#: ``_direction`` for a ``True`` flag (the dissection's solve with the band's), only these because this process then
#: compiles the dissection's plan (``interior_point.dissection_plan``, about as long again) before its first solve
HERE_DISSECTION = tuple((name, spec.replace(" none ", " b ")) for name, spec in HERE
                        if name in ("_centrality_u", "_corrector_rc", "_complementarity", "_direction"))


def signature(dissection: bool = False) -> tuple:
    """The numba argument types ``solve_heights`` calls ``interior_point.interior_point`` with: C-contiguous float64
    and int64 arrays, Python floats and an int, and ``dissection`` (None for the band's iteration, True for the
    nested dissection's)."""
    return types_of("f1 f3 i1 f1 f1 f1 f1 i2 f f f i f1 f2 i1 f1 " + ("b" if dissection else "none"))


def types_of(spec: str) -> tuple:
    """numba argument types from letters: ``f1``/``f2``/``f3`` a C-contiguous float64 array of 1/2/3 dimensions,
    ``i1``/``i2`` int64 arrays, ``b1`` a bool array, ``f`` float64, ``i`` int64, ``b`` bool, ``none`` None."""
    from numba import types

    scalars = {"f": types.float64, "i": types.int64, "b": types.boolean, "none": types.none}
    dtypes = {"f": types.float64, "i": types.int64, "b": types.boolean}
    return tuple(scalars[t] if t in scalars else types.Array(dtypes[t[0]], int(t[1:]), "C") for t in spec.split())


def is_cached(dispatcher, sig: tuple) -> bool:
    """Whether numba's cache holds machine code of ``dispatcher`` for ``sig`` that this process would load (the
    index's key: the signature, the code generator's target processor and features, the function's bytecode).
    False where that cannot be told (a dispatcher without a cache)."""
    try:
        cache = dispatcher._cache
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # noqa: BLE001 - numba's cache internals: an answer of "no" only costs the worker's start
        return False


def wanted(scene) -> bool | None:
    """The ``dissection`` flag of the interior-point kernel that ``scene`` will solve with first, or ``None`` where
    its solver is not the reduced form (``newton``, or ``auto``, which is ``newton`` but for walls thinner than three
    cells).  ``factorisation = "auto"`` is taken as the band below 80 cells a side (the lattices of up to about
    ``DISSECTION_SEGMENTS`` segments); a wrong guess costs the run its own compile."""
    if getattr(scene, "solver_kind", None) not in ("newton", "auto"):
        return None
    choice = (getattr(scene, "solver_options", None) or {}).get("factorisation", "auto")
    return choice == "dissection" or (choice == "auto" and scene.n > 80)


def _processors() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def start(scene) -> bool:
    """Start the workers for ``scene`` where they would help (see the module's docstring); returns whether one
    started.  The interior-point method's for the reduced form; the stratified layer's kernel's for a scene with
    ``[species]`` (about as long a compile as the interior-point method's, and a species run needs it only
    after its first flowing step).  The interior-point method's worker has this process compile a share beside it
    (:func:`compile_here`).  One worker a job and process: a call while one is pending starts no other for that
    job."""
    if (os.environ.get(ENV, "1") == "0" or os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")
            or _processors() < 2):
        return False
    started = False
    dissection = wanted(scene)
    if dissection is not None and "solver" not in _workers:
        from granlab.solvers.reduced import interior_point as Hs

        if not is_cached(Hs.interior_point, signature(dissection)):
            started = _spawn("solver", ["--dissection"] if dissection else [])
            if started:
                compile_here(HERE_DISSECTION if dissection else HERE)
    if getattr(scene, "species", None) is not None and "layer" not in _workers:
        from granlab.mixing import layer

        if not is_cached(layer._stratified_carry, types_of(LAYER)):
            started = _spawn("layer", ["--layer"]) or started
    return started


def _spawn(job: str, options: list) -> bool:
    """A worker process for ``job`` (``python -m granlab.compile_ahead OPTIONS``), kept in :data:`_workers`."""
    try:
        _workers[job] = subprocess.Popen([sys.executable, "-m", "granlab.compile_ahead", *options],
                                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return False
    return True


def compile_here(share=None) -> None:
    """This process's share of the interior-point method (``share``: :data:`HERE` where None, or
    :data:`HERE_DISSECTION`), compiled into the cache now.  A kernel whose listed types no longer fit its arguments
    (a stale entry) is left to the worker: the share is a saving, never a condition of the run."""
    from granlab.solvers.reduced import interior_point as Hs

    for name, spec in HERE if share is None else share:
        try:
            getattr(Hs, name).compile(types_of(spec))
        except Exception:  # noqa: BLE001 - numba's typing and signature errors alike
            continue


def wait(job: str = "solver") -> None:
    """Before the first call of ``job``'s kernel: wait for its worker, if one was started (at most
    ``WAIT_AT_MOST`` seconds)."""
    worker = _workers.pop(job, None)
    if worker is None:
        return
    try:
        worker.wait(WAIT_AT_MOST)
    except subprocess.TimeoutExpired:
        worker.kill()
        worker.wait()


def _stop() -> None:
    """At exit: a worker no call waited for (a run that never flowed, or that failed) is stopped, not left behind
    (numba writes each cache file whole, by renaming a finished one into place)."""
    for job in list(_workers):
        worker = _workers.pop(job)
        if worker.poll() is None:
            worker.terminate()
            worker.wait()


atexit.register(_stop)


def _compile_into_cache(kernel, sig: tuple) -> None:
    """A worker's job: ``kernel`` compiled for ``sig`` into numba's cache, with the command line's garbage-collector
    thresholds (:class:`~granlab.compile_notice.CollectLess`)."""
    from numba.core import event

    from granlab.compile_notice import CollectLess

    event.register("numba:compile", CollectLess())
    kernel.compile(sig)


def compile_kernel(dissection: bool = False) -> None:
    """The solver worker's job: ``interior_point.interior_point`` for :func:`signature`."""
    from granlab.solvers.reduced import interior_point as Hs

    _compile_into_cache(Hs.interior_point, signature(dissection))


def compile_layer() -> None:
    """The layer worker's job: ``layer._stratified_carry`` for :data:`LAYER`."""
    from granlab.mixing import layer

    _compile_into_cache(layer._stratified_carry, types_of(LAYER))


if __name__ == "__main__":
    if "--layer" in sys.argv[1:]:
        compile_layer()
    else:
        compile_kernel("--dissection" in sys.argv[1:])
