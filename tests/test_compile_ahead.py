"""The interior-point method compiled ahead in a worker process (``granlab.compile_ahead``)."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from granlab import compile_ahead
from granlab.containers import Pyramid
from granlab.geometry import Grid, open_fraction, settled_fill
from granlab.scene import load_scene
from granlab.solvers.reduced import interior_point as Hs
from granlab.solvers.reduced.solver import NewtonSolver


def flowing_steps(count=3, n=10):
    """A half-full pyramid tipped past its angle of repose and stepped ``count`` times (the solves iterate)."""
    c = Pyramid(1.0, 1.0)
    grid = Grid.around(c, n)
    v = open_fraction(c, grid)
    fill, _ = settled_fill(v, grid, 0.5)
    s = NewtonSolver(grid, v, 0.7, container=c)
    for k in range(count):
        a = 0.8 + 0.05 * k
        fill = s.step(fill, np.array([math.sin(a), 0.0, math.cos(a)])).fill


def record_types(monkeypatch, module, name):
    """Replace the kernel ``module.name`` by a wrapper that records the numba types of every call's arguments (the
    list returned) and calls it."""
    seen = []
    kernel = getattr(module, name)

    def recording(*args):
        seen.append(tuple(numba.typeof(a) for a in args))
        return kernel(*args)

    monkeypatch.setattr(module, name, recording)
    return seen


def test_the_worker_compiles_the_signature_the_solver_calls(monkeypatch):
    """The worker is of use only if its machine code is the solver's: the argument types ``solve_heights`` passes
    are ``signature()``'s (a kernel compiled for other types would be compiled again by the run)."""
    seen = record_types(monkeypatch, Hs, "interior_point")
    flowing_steps()
    assert seen, "no solve iterated"
    assert set(seen) == {compile_ahead.signature(False)}


def test_a_kernel_in_the_cache_is_not_compiled_again(monkeypatch):
    """Once the solver's kernel is in numba's cache (the test above, or any earlier run, put it there), no worker
    starts: a warm run costs nothing more."""
    flowing_steps(1)
    assert compile_ahead.is_cached(Hs.interior_point, compile_ahead.signature(False))
    monkeypatch.setattr(compile_ahead, "_workers", {})
    monkeypatch.setattr(compile_ahead, "_processors", lambda: 4)
    assert not compile_ahead.start(load_scene("pyramid_diag", overrides=["grid.n=12"]))
    assert compile_ahead._workers == {}


def test_which_kernel_a_scene_wants():
    scene = load_scene("pyramid_diag", overrides=["grid.n=12"])
    assert compile_ahead.wanted(scene) is False  # auto is newton here; a small lattice factors in the band
    assert compile_ahead.wanted(load_scene("pyramid_diag", overrides=["grid.n=120"])) is True
    assert compile_ahead.wanted(load_scene("pyramid_diag", overrides=["grid.n=12",
                                                                      'solver.factorisation="dissection"'])) is True
    assert compile_ahead.wanted(load_scene("pyramid_diag", overrides=['solver.factorisation="band"'])) is False
    assert compile_ahead.wanted(load_scene("pyramid_diag", overrides=['solver.kind="alg2"'])) is None


@pytest.mark.parametrize("env", [{"GRANLAB_COMPILE_AHEAD": "0"}, {"NUMBA_DISABLE_JIT": "1"}])
def test_no_worker_where_told_not_or_where_nothing_compiles(monkeypatch, env):
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    monkeypatch.setattr(compile_ahead, "_workers", {})
    monkeypatch.setattr(compile_ahead, "is_cached", lambda *a: False)
    monkeypatch.setattr(compile_ahead, "_processors", lambda: 4)
    assert not compile_ahead.start(load_scene("pyramid_diag", overrides=["grid.n=12"]))


def test_no_worker_on_a_single_processor(monkeypatch):
    monkeypatch.setattr(compile_ahead, "_workers", {})
    monkeypatch.setattr(compile_ahead, "is_cached", lambda *a: False)
    monkeypatch.setattr(compile_ahead, "_processors", lambda: 1)
    assert not compile_ahead.start(load_scene("pyramid_diag", overrides=["grid.n=12"]))


def test_the_first_solve_waits_for_the_worker_and_then_no_more(monkeypatch):
    """``wait`` blocks until the worker has ended, once; without a worker it returns at once."""
    worker = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.3)"])
    monkeypatch.setattr(compile_ahead, "_workers", {"solver": worker})
    flowing_steps(1)  # solve_heights waits before its first solve
    assert worker.poll() == 0 and compile_ahead._workers == {}
    compile_ahead.wait()


def test_a_worker_no_solve_waited_for_is_stopped_at_exit(monkeypatch):
    workers = {job: subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
               for job in ("solver", "layer")}
    monkeypatch.setattr(compile_ahead, "_workers", dict(workers))
    compile_ahead._stop()
    assert all(w.poll() is not None for w in workers.values()) and compile_ahead._workers == {}


def worker_into_an_empty_cache(tmp_path, dissection):
    """``python -m granlab.compile_ahead`` (with ``--dissection`` for the dissection's kernel), as the command line
    starts it, into the empty cache ``tmp_path``; then, in a fresh process, whether the cache holds the kernel of
    :func:`signature` and which entries of this process's share it lacks for their listed types (the printed line)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    share = "HERE_DISSECTION" if dissection else "HERE"
    code = ("from granlab import compile_ahead as ca; from granlab.solvers.reduced import interior_point as Hs; "
            f"print(ca.is_cached(Hs.interior_point, ca.signature({dissection})), "
            f"[name for name, spec in ca.{share} if not ca.is_cached(getattr(Hs, name), ca.types_of(spec))])")
    done = subprocess.run([sys.executable, "-m", "granlab.compile_ahead"] + (["--dissection"] if dissection else []),
                          env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    check = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
    assert check.returncode == 0, check.stderr
    return check.stdout.strip()


def test_the_worker_compiles_into_an_empty_cache_what_this_process_does_not(tmp_path):
    """The worker writes the kernel of :func:`signature`, and its typing compiled each callee of :data:`HERE` for
    exactly the types listed there (this process's share is of use only if the worker's ``interior_point`` asks for
    those very signatures; a kernel whose arguments changed fails here).  About 20 s: the whole interior-point
    method compiles."""
    out = worker_into_an_empty_cache(tmp_path, False)
    assert out == "True []", out


def test_the_dissection_worker_compiles_what_this_process_does_not(tmp_path):
    """The same for the nested dissection's ``interior_point`` (``--dissection``) and :data:`HERE_DISSECTION`, whose
    ``_direction`` takes the dissection's flag.  About 30 s."""
    out = worker_into_an_empty_cache(tmp_path, True)
    assert out == "True []", out


@pytest.mark.parametrize("share", ["HERE", "HERE_DISSECTION"])
def test_this_processs_share_compiles_for_the_listed_types(monkeypatch, share):
    """``compile_here`` asks each kernel of the share for its listed types (cached: loaded, not compiled)."""
    listed = getattr(compile_ahead, share)
    compiled = []
    for name, _ in listed:
        monkeypatch.setattr(Hs, name, type("K", (), {"compile": lambda self, sig, name=name: compiled.append(
            (name, sig))})())
    compile_ahead.compile_here(None if share == "HERE" else listed)
    assert compiled == [(name, compile_ahead.types_of(spec)) for name, spec in listed]


def test_a_dissection_scene_compiles_its_share_beside_the_worker(monkeypatch):
    """A scene solved by the nested dissection starts the ``--dissection`` worker and compiles
    :data:`HERE_DISSECTION` meanwhile."""
    spawned, shares = [], []
    monkeypatch.setattr(compile_ahead, "_workers", {})
    monkeypatch.setattr(compile_ahead, "_processors", lambda: 2)
    monkeypatch.setattr(compile_ahead, "is_cached", lambda *a: False)
    monkeypatch.setattr(compile_ahead, "_spawn", lambda job, options: spawned.append((job, options)) or True)
    monkeypatch.setattr(compile_ahead, "compile_here", lambda share=None: shares.append(share))
    monkeypatch.delenv(compile_ahead.ENV, raising=False)
    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)
    assert compile_ahead.start(load_scene("pyramid_diag", overrides=["grid.n=12", 'solver.factorisation="dissection"']))
    assert spawned == [("solver", ["--dissection"])] and shares == [compile_ahead.HERE_DISSECTION]


def test_a_stale_entry_of_this_processs_share_is_skipped(monkeypatch):
    """An entry of :data:`HERE` whose types no longer fit its kernel (here one argument short) does not stop the
    command: the others compile, and the worker compiles that one itself."""
    name, spec = compile_ahead.HERE[0]
    monkeypatch.setattr(compile_ahead, "HERE", ((name, spec.rsplit(" ", 1)[0]),) + compile_ahead.HERE[1:2])
    compile_ahead.compile_here()


def test_granlab_run_starts_the_worker_for_its_scene(monkeypatch, tmp_path):
    from conftest import run_cli

    started = []
    monkeypatch.setattr(compile_ahead, "start", lambda scene: started.append(scene.name) or False)
    status, _, _ = run_cli(["run", "pyramid_diag", "--set", "grid.n=8", "--set", "rotation.steps_per_revolution=12",
                            "--set", "rotation.revolutions=0.25", "-o", str(tmp_path / "x.nc"), "--quiet"])
    assert status == 0 and started == ["pyramid_diag"]


def test_a_study_in_processes_compiles_the_method_once_before_its_runs(monkeypatch, tmp_path):
    """``granlab study --jobs 2``: the run processes would each compile the whole method from an empty cache; the
    command compiles it first (worker and its share), waits, and only then starts them.  One process: the worker
    runs beside the command's own run, which waits at its first solve."""
    from conftest import TINY_SCENE_TOML, run_cli

    calls = []
    monkeypatch.setattr(compile_ahead, "start", lambda scene: calls.append(("start", scene.name)) or True)
    monkeypatch.setattr(compile_ahead, "wait", lambda job="solver": calls.append(("wait", job)))
    path = tmp_path / "study.toml"
    path.write_text('[study]\nname = "s"\n' + TINY_SCENE_TOML + '\n[sweep]\n"material.fill" = [0.3, 0.4]\n')
    status, out, err = run_cli(["study", str(path), "--store", str(tmp_path / "a"), "-q", "--no-report", "--jobs",
                                "2"])
    assert status == 0, (out, err)
    assert calls == [("start", "s_1"), ("wait", "solver"), ("wait", "layer")]  # the first run of the sweep
    calls.clear()
    status, out, err = run_cli(["study", str(path), "--store", str(tmp_path / "b"), "-q", "--no-report"])
    assert status == 0, (out, err)
    assert calls == [("start", "s_1")]  # no wait before the run: its first solve waits (alg2 has none)


SPECIES_DRUM = {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": 0.5},
                "grid": {"n": 10}, "rotation": {"axis": [0, 1, 0], "steps_per_revolution": 24, "revolutions": 0.5},
                "species": {"kind": "halves", "normal": [1.0, 0.0, 0.0]}}


def test_the_layer_worker_compiles_the_types_the_layer_calls_with(monkeypatch):
    """A species run calls ``layer._stratified_carry`` with :data:`LAYER`'s types, every step (so the layer
    worker's machine code is the run's)."""
    from granlab.mixing import layer
    from granlab.simulation import run_scene

    seen = record_types(monkeypatch, layer, "_stratified_carry")
    run_scene(SPECIES_DRUM)
    assert seen and set(seen) == {compile_ahead.types_of(compile_ahead.LAYER)}


def test_a_species_scene_starts_the_layer_worker_and_the_layer_waits_for_it(monkeypatch):
    spawned = []
    monkeypatch.setattr(compile_ahead, "_workers", {})
    monkeypatch.setattr(compile_ahead, "_processors", lambda: 4)
    monkeypatch.setattr(compile_ahead, "is_cached", lambda *a: False)
    monkeypatch.setattr(compile_ahead, "compile_here", lambda share=None: None)
    monkeypatch.setattr(compile_ahead, "_spawn", lambda job, options: spawned.append((job, options)) or True)
    from granlab.scene import scene_from_dict

    assert compile_ahead.start(scene_from_dict(SPECIES_DRUM))
    assert spawned == [("solver", []), ("layer", ["--layer"])]
    spawned.clear()
    assert compile_ahead.start(load_scene("pyramid_diag", overrides=["grid.n=12"]))
    assert spawned == [("solver", [])]  # no species: no layer worker

    worker = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.3)"])
    monkeypatch.setattr(compile_ahead, "_workers", {"layer": worker})
    from granlab.simulation import run_scene

    run_scene(SPECIES_DRUM)  # its first species step waits for the layer worker
    assert worker.poll() == 0 and compile_ahead._workers == {}


def test_the_layer_workers_entry_point_runs():
    """``python -m granlab.compile_ahead --layer``, as :func:`start` starts it (here the cache holds the kernel, which
    the test above compiled, so it loads it and ends)."""
    from granlab.simulation import run_scene

    run_scene(SPECIES_DRUM)
    done = subprocess.run([sys.executable, "-m", "granlab.compile_ahead", "--layer"], capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr
