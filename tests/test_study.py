"""Study files and `granlab study`: sweeps, validation before anything runs, skip/resume/force/dry run, faults."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path

import pytest
import trimesh
import xarray as xr

from granlab.scene import SceneError
from granlab.store import Store
from granlab.study import StudyError, check_memory, estimated_bytes, load_study

from conftest import run_cli

#: the tiny drum of conftest as a study (8 cells across, 12 steps a revolution, half a revolution)
BASE = textwrap.dedent(
    """\
    [study]
    name = "tiny"
    description = "a tiny drum"

    [container]
    kind = "cylinder"
    radius = 0.5
    length = 0.5

    [material]
    gamma = 0.7
    fill = 0.5

    [rotation]
    axis = [0.0, 1.0, 0.0]
    revolutions = 0.5
    steps_per_revolution = 12

    [grid]
    n = 8

    [solver]
    kind = "alg2"

    [output]
    every = 4
    """
)

SWEEP = '\n[sweep]\n"material.fill" = [0.3, 0.5]\n'


def write(folder: Path, text: str, name: str = "study.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def tree(folder: Path) -> dict:
    """Every file under ``folder`` with its size and mtime: what 'untouched' compares."""
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(folder.rglob("*"))}


# -- sweeps ------------------------------------------------------------------------------


def test_product_sweep(tmp_path):
    path = write(tmp_path, BASE + '\n[sweep]\n"material.fill" = [0.3, 0.5]\n"grid.n" = [8, 10, 12]\n')
    study = load_study(path)
    assert (study.name, study.description, study.mode) == ("tiny", "a tiny drum", "product")
    assert study.sweep == {"material.fill": [0.3, 0.5], "grid.n": [8, 10, 12]}
    assert len(study.runs) == 6
    assert [(s.fill, s.n) for s in study.runs] == [(0.3, 8), (0.3, 10), (0.3, 12), (0.5, 8), (0.5, 10), (0.5, 12)]
    assert study.runs[4].swept == {"material.fill": 0.5, "grid.n": 10}
    assert [s.name for s in study.runs] == [f"tiny_{i}" for i in range(1, 7)]
    assert study.run_label(study.runs[4]) == "tiny_5 [material.fill=0.5, grid.n=10]"
    # everything else is the base scene's, resolved
    assert all(s.config["rotation"]["steps_per_revolution"] == 12 for s in study.runs)
    assert len({s.sha256 for s in study.runs}) == 6


def test_zip_sweep_and_dotted_table_keys(tmp_path):
    text = BASE + '\n[sweep]\nmode = "zip"\ngrid.n = [8, 10, 12]\nrotation.steps_per_revolution = [12, 16, 24]\n'
    study = load_study(write(tmp_path, text))
    assert study.mode == "zip"
    assert [(s.n, s.steps_per_revolution) for s in study.runs] == [(8, 12), (10, 16), (12, 24)]
    assert study.runs[1].swept == {"grid.n": 10, "rotation.steps_per_revolution": 16}


def test_no_sweep_is_one_run_named_after_the_study(tmp_path):
    study = load_study(write(tmp_path, BASE))
    assert [s.name for s in study.runs] == ["tiny"] and study.runs[0].swept == {}
    assert study.sweep == {}


def test_sweep_can_change_the_container_kind(tmp_path):
    text = BASE.replace("length = 0.5\n", "") + '\n[sweep]\n"container.kind" = ["cylinder", "sphere"]\n'
    study = load_study(write(tmp_path, text))
    assert [s.config["container"] for s in study.runs] == [
        {"kind": "cylinder", "radius": 0.5, "length": 1.0}, {"kind": "sphere", "radius": 0.5}]


def test_overrides_apply_to_every_run(tmp_path):
    study = load_study(write(tmp_path, BASE + SWEEP), overrides=["grid.n=10", "solver.tol_dual=5e-3"])
    assert [s.n for s in study.runs] == [10, 10]
    assert all(s.solver_options["tol_dual"] == 5e-3 for s in study.runs)


def test_relative_paths_resolve_against_the_study_file(tmp_path, monkeypatch):
    folder = tmp_path / "studies"
    folder.mkdir()
    trimesh.creation.box(extents=(1.0, 0.6, 0.4)).export(folder / "box.stl")
    text = BASE.replace('kind = "cylinder"\nradius = 0.5\nlength = 0.5', 'kind = "mesh"\npath = "box.stl"')
    path = write(folder, text + '\n[store]\npath = "../store"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    study = load_study(path)
    assert study.store_path == (tmp_path / "store").resolve()
    assert study.runs[0].config["container"]["path"] == str((folder / "box.stl").resolve())
    # without [store], the store is results/ in the working directory
    assert load_study(write(folder, BASE, "plain.toml")).store_path == (elsewhere / "results").resolve()


def test_memory_check_counts_runs_at_once(tmp_path):
    study = load_study(write(tmp_path, BASE + SWEEP))
    one = max(estimated_bytes(s) for s in study.runs)
    check_memory(study, jobs=1, available=one)
    check_memory(study, jobs=2, available=2 * one)
    with pytest.raises(StudyError, match=r"grid\.n: too large for this machine's memory: .* x 2 runs at once"):
        check_memory(study, jobs=2, available=2 * one - 1)


# -- bad input: one clear message, exit 2, the store untouched ---------------------------

MESH_SCENE = BASE.replace('kind = "cylinder"\nradius = 0.5\nlength = 0.5', 'kind = "mesh"\npath = "nowhere.stl"')

#: (id, study text, extra arguments, key, fragments of the message)
BAD = [
    ("toml", BASE.replace("[grid]", "[grid\n"), [], None, ["not valid TOML", "line"]),
    ("section", BASE.replace("[study]", "[studdy]"), [], "studdy", ["unknown section", "did you mean 'study'?"]),
    ("study-key", BASE.replace('name = "tiny"', 'nme = "tiny"'), [], "study.nme",
     ["unknown key", "did you mean 'name'?", "allowed: description, name"]),
    ("study-name-type", BASE.replace('name = "tiny"', "name = 3"), [], "study.name", ["must be a string", "3 (an integer)"]),
    ("study-name-slash", BASE.replace('name = "tiny"', 'name = "a/b"'), [], "study.name", ["without slashes"]),
    ("scene-key", BASE.replace("fill = 0.5", "fil = 0.5"), [], "material.fil", ["unknown key", "did you mean 'fill'?"]),
    ("type", BASE.replace("gamma = 0.7", 'gamma = "steep"'), [], "material.gamma",
     ["must be a number > 0", "'steep' (a string)"]),
    ("range", BASE.replace("fill = 0.5", "fill = 1.5"), [], "material.fill", ["must be a number in [0, 1], got 1.5"]),
    ("container-kind", BASE.replace('kind = "cylinder"', 'kind = "cylindr"'), [], "container.kind",
     ["unknown kind 'cylindr'", "did you mean 'cylinder'?", "known: "]),
    ("solver-kind", BASE.replace('kind = "alg2"', 'kind = "alg3"'), [], "solver.kind",
     ["unknown kind 'alg3'", "did you mean 'alg2'?"]),
    ("schedule-kind", BASE.replace("[rotation]\n", '[rotation]\nkind = "fixed_axes"\n'), [], "rotation.kind",
     ["unknown kind 'fixed_axes'", "did you mean 'fixed_axis'?"]),
    ("mesh-missing", MESH_SCENE, [], "container.path", ["no such file", "nowhere.stl", "relative paths are read from"]),
    ("steps", BASE.replace("revolutions = 0.5", "revolutions = 0.3"), [], "rotation.revolutions",
     ["whole number of steps"]),
    ("sweep-section", BASE + '\n[sweep]\n"materal.fill" = [0.3]\n', [], "sweep.materal.fill",
     ["unknown section 'materal'", "did you mean 'material'?"]),
    ("sweep-key", BASE + '\n[sweep]\n"material.fil" = [0.3, 0.4]\n', [], "material.fil",
     ["unknown key", "did you mean 'fill'?", "from [sweep] material.fil"]),
    ("sweep-no-section", BASE + '\n[sweep]\nfill = [0.3]\n', [], "sweep.fill", ["names one scene key as section.key"]),
    ("sweep-not-list", BASE + '\n[sweep]\n"material.fill" = 0.3\n', [], "sweep.material.fill",
     ["must be a list of values", "0.3 (a float)"]),
    ("sweep-empty", BASE + '\n[sweep]\n"material.fill" = []\n', [], "sweep.material.fill", ["at least one value"]),
    ("sweep-value", BASE + '\n[sweep]\n"material.fill" = [0.3, 1.5]\n', [], "material.fill",
     ["must be a number in [0, 1], got 1.5", "run 2 of 2, from [sweep] material.fill = [0.3,1.5]"]),
    ("zip-lengths", BASE + '\n[sweep]\nmode = "zip"\n"material.fill" = [0.3, 0.5]\n"grid.n" = [8, 10, 12]\n', [],
     "sweep", ["same length", "material.fill: 2", "grid.n: 3"]),
    ("sweep-mode", BASE + '\n[sweep]\nmode = "zipped"\n"material.fill" = [0.3]\n', [], "sweep.mode",
     ["unknown sweep mode 'zipped'", "did you mean 'zip'?", "allowed: product, zip"]),
    ("duplicate", BASE + '\n[sweep]\n"solver.tol_dual" = [2e-3, 0.002]\n', [], "sweep",
     ["runs 1 and 2 resolve to the same configuration"]),
    ("memory", BASE.replace("n = 8", "n = 100000"), [], "grid.n",
     ["too large for this machine's memory", "is available", "allowed here: grid.n <="]),
    ("store-type", BASE + "\n[store]\npath = 3\n", [], "store.path", ["must be a string"]),
    ("store-key", BASE + '\n[store]\nfolder = "x"\n', [], "store.folder", ["unknown key", "allowed: path"]),
    ("set-swept", BASE + SWEEP, ["--set", "material.fill=0.4"], "material.fill", ["is swept in [sweep]"]),
    ("set-bad", BASE, ["--set", "grid.n=three"], "grid.n", ["must be an integer >= 4", "set by --set grid.n='three'"]),
    ("no-kind", BASE.replace('kind = "cylinder"\n', ""), [], "container.kind", ["required; known kinds"]),
    ("spr-zero", BASE.replace("steps_per_revolution = 12", "steps_per_revolution = 0"), [],
     "rotation.steps_per_revolution", ["must be an integer >= 1"]),
    ("solver-option", BASE.replace('kind = "alg2"', 'kind = "alg2"\ntol_duall = 1e-3'), [], "solver.tol_duall",
     ["unknown key", "did you mean 'tol_dual'?"]),
]


@pytest.fixture(scope="module")
def filled_store(tmp_path_factory):
    """A store holding one complete run of the base study: bad input must leave it exactly as it is."""
    folder = tmp_path_factory.mktemp("filled")
    status, _, err = run_cli(["study", str(write(folder, BASE)), "--store", str(folder / "store"), "-q", "--no-report"])
    assert status == 0, err
    return folder / "store"


@pytest.mark.parametrize("text, extra, key, fragments", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_study_is_one_clear_error_and_the_store_is_untouched(tmp_path, filled_store, text, extra, key, fragments):
    store = tmp_path / "store"
    shutil.copytree(filled_store, store)
    before = tree(store)
    path = write(tmp_path, text)
    status, out, err = run_cli(["study", str(path), "--store", str(store), *extra])
    assert status == 2, (out, err)
    assert out == ""
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    prefix = f"granlab: error: {path}: " + (f"{key}: " if key else "")
    assert lines[0].startswith(prefix), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert tree(store) == before
    # nor does a store that did not exist appear
    fresh = tmp_path / "fresh"
    assert run_cli(["study", str(path), "--store", str(fresh), *extra])[0] == 2
    assert not fresh.exists()


def test_at_least_twenty_distinct_bad_inputs():
    assert len({b[0] for b in BAD}) == len(BAD) >= 20


def test_missing_study_file_and_store_that_is_a_file(tmp_path):
    status, _, err = run_cli(["study", str(tmp_path / "none.toml")])
    assert status == 2 and err.strip() == f"granlab: error: {tmp_path / 'none.toml'}: no such study file"
    path = write(tmp_path, BASE)
    (tmp_path / "afile").write_text("x")
    status, _, err = run_cli(["study", str(path), "--store", str(tmp_path / "afile")])
    assert status == 2 and "--store: the store must be a folder" in err
    assert (tmp_path / "afile").read_text() == "x"
    with pytest.raises(SceneError, match="not valid TOML"):
        load_study(write(tmp_path, "[grid\n", "broken.toml"))


# -- skip, resume, force, dry run --------------------------------------------------------


def test_dry_run_run_skip_force_and_resume(tmp_path):
    path = write(tmp_path, BASE + SWEEP)
    store_dir = tmp_path / "store"
    args = ["study", str(path), "--store", str(store_dir), "-q", "--no-report"]

    status, out, _ = run_cli(args + ["--dry-run"])
    assert status == 0
    assert out.splitlines()[0] == f"study tiny: 2 runs (product of material.fill (2)); store {store_dir}"
    assert out.count("would run") == 3 and "tiny_2 [material.fill=0.5]" in out
    assert out.splitlines()[-1] == "dry run: 2 would run, 0 already in the store; nothing run or written"
    assert not store_dir.exists()

    status, out, _ = run_cli(args)
    assert status == 0, out
    assert "running 2 runs; 0 already in the store" in out
    assert re.search(r"ran 2 runs in [\d.]+ s; 0 already in the store; 0 failed", out)
    assert out.splitlines()[-1] == f"results: {store_dir} (2 of 2 runs complete)"
    store = Store(store_dir)
    keys = [store.key(s) for s in load_study(path).runs]
    assert all(store.is_complete(k) for k in keys)
    stamps = {k: store.path_for(k).stat().st_mtime_ns for k in keys}

    status, out, _ = run_cli(args)
    assert status == 0
    assert out.splitlines()[-1] == f"nothing to run: all 2 runs are complete in {store_dir} (--force reruns them)"
    assert {k: store.path_for(k).stat().st_mtime_ns for k in keys} == stamps

    status, out, _ = run_cli(args + ["--dry-run"])
    assert out.count("stored ") == 2 and "dry run: 0 would run, 2 already in the store" in out

    status, out, _ = run_cli(args + ["--force"])
    assert status == 0 and "ran 2 runs" in out
    assert all(store.path_for(k).stat().st_mtime_ns != stamps[k] for k in keys)

    # a lost dataset is run again, and only it; a longer sweep runs only its new member
    store.path_for(keys[0]).unlink()
    status, out, _ = run_cli(args)
    assert "running 1 run; 1 already in the store" in out
    path.write_text(BASE + '\n[sweep]\n"material.fill" = [0.3, 0.5, 0.4]\n')
    status, out, _ = run_cli(args)
    assert "running 1 run; 2 already in the store" in out and "tiny_3 [material.fill=0.4]" in out
    assert len(store.records()) == 3 and {r["status"] for r in store.records()} == {"complete"}


def test_progress_is_shown_for_the_study_and_each_run(tmp_path):
    path = write(tmp_path, BASE + SWEEP)
    status, out, err = run_cli(["study", str(path), "--store", str(tmp_path / "s"), "--no-report",
                                "--progress", "always"])
    assert status == 0
    assert "study tiny: 2/2 runs" in err  # the study bar: runs done / total, [elapsed<remaining]
    assert "tiny_1: 100%" in err and "6/6 steps" in err  # each run's step bar
    assert "done     " in out
    status, out, err = run_cli(["study", str(path), "--store", str(tmp_path / "t"), "--no-report"])
    assert status == 0 and err == ""  # stderr is no terminal here: no bars by default


def test_failed_run_is_recorded_and_the_study_goes_on(tmp_path):
    path = write(tmp_path, BASE + SWEEP)
    store_dir = tmp_path / "store"
    status, out, err = run_cli(["study", str(path), "--store", str(store_dir), "-q", "--no-report",
                                "--set", "solver.max_iterations=1", "--set", 'solver.on_failure="raise"'])
    assert status == 1, (out, err)
    assert out.count("FAILED") == 2 and "SolverError" in out and "0 of 2 runs complete" in out
    records = Store(store_dir).records()
    assert [r["status"] for r in records] == ["failed", "failed"]
    assert all("SolverError" in r["error"] for r in records)
    assert not list(store_dir.glob("*.nc"))


def test_report_stage_is_called_unless_no_report(tmp_path, monkeypatch):
    calls = []
    fake = types.ModuleType("granlab.reports.standard")

    def write_report(study, store, out_dir=None, **options):
        calls.append((study.name, store.path, out_dir))
        return tmp_path / "report.html"

    fake.write_report = write_report
    monkeypatch.setitem(sys.modules, "granlab.reports.standard", fake)
    path = write(tmp_path, BASE)
    args = ["study", str(path), "--store", str(tmp_path / "s"), "-q"]
    status, out, _ = run_cli(args)
    assert status == 0 and calls == [("tiny", tmp_path / "s", None)]
    assert out.splitlines()[-1] == f"report: {tmp_path / 'report.html'}"
    run_cli(args)  # nothing to run: the report is still (re)written
    assert len(calls) == 2
    run_cli(args + ["--no-report"])
    assert len(calls) == 2


def test_jobs_run_in_processes(tmp_path):
    path = write(tmp_path, BASE + '\n[sweep]\n"material.fill" = [0.3, 0.4, 0.5]\n')
    store_dir = tmp_path / "store"
    status, out, err = run_cli(["study", str(path), "--store", str(store_dir), "-q", "--no-report", "--jobs", "2"])
    assert status == 0, (out, err)
    assert "running 3 runs, 2 at once" in out and "ran 3 runs" in out
    records = Store(store_dir).records()
    assert len(records) == 3 and len({r["pid"] for r in records} - {os.getpid()}) >= 1
    assert all(r["status"] == "complete" for r in records)


def test_dask_local_cluster(tmp_path):
    path = write(tmp_path, BASE + SWEEP)
    store_dir = tmp_path / "store"
    status, out, err = run_cli(["study", str(path), "--store", str(store_dir), "-q", "--no-report",
                                "--scheduler", "--jobs", "2"])
    assert status == 0, (out, err)
    assert "on dask (local)" in out and "ran 2 runs" in out
    assert all(r["status"] == "complete" for r in Store(store_dir).records())


# -- faults: SIGKILL mid-run, two studies on one store at once ---------------------------

#: runs that take about a second each, so that a kill lands inside one
SLOWER = BASE.replace("n = 8", "n = 12").replace("revolutions = 0.5", "revolutions = 1").replace(
    "steps_per_revolution = 12", "steps_per_revolution = 48")


def _study_process(path: Path, store_dir: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "granlab.cli", "study", str(path), "--store", str(store_dir), "-q", "--no-report"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _statuses(store_dir: Path) -> list[str]:
    out = []
    for p in store_dir.glob("*.json"):
        try:
            out.append(json.loads(p.read_text())["status"])
        except (OSError, ValueError):
            pass
    return out


def _check_store(store_dir: Path, n_runs: int) -> None:
    """Every record complete, every dataset whole and readable, no temporary file left."""
    store = Store(store_dir)
    records = store.records()
    assert len(records) == n_runs
    assert all(r["status"] == "complete" for r in records), records
    assert sorted(p.name for p in store_dir.iterdir() if p.name != ".locks") == sorted(
        [f"{r['key']}.nc" for r in records] + [f"{r['key']}.json" for r in records])
    for r in records:
        with store.open(r["key"]) as ds:
            assert ds.attrs["store_key"] == r["key"]
            assert ds.fill.shape[0] == len(ds.frame) and float(ds.material_volume[-1]) > 0


def test_sigkill_mid_run_then_rerun_completes(tmp_path):
    path = write(tmp_path, SLOWER + '\n[sweep]\n"material.fill" = [0.3, 0.4, 0.5]\n')
    store_dir = tmp_path / "store"
    proc = _study_process(path, store_dir)
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:  # one run done and the next one under way
            statuses = _statuses(store_dir) if store_dir.exists() else []
            if statuses.count("complete") >= 1 and "running" in statuses:
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        else:
            pytest.fail("the study did not get going")
        time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    store = Store(store_dir)
    records = {r["key"]: r["status"] for r in store.records()}
    assert "interrupted" in records.values()  # its lock died with it
    for key, status in records.items():
        if status == "complete":
            xr.open_dataset(store.path_for(key)).close()
        else:
            assert not store.is_complete(key)

    status, out, err = run_cli(["study", str(path), "--store", str(store_dir), "-q", "--no-report"])
    assert status == 0, (out, err)
    done = list(records.values()).count("complete")
    assert f"; {done} already in the store" in out
    _check_store(store_dir, 3)


def test_two_studies_on_one_store_at_once(tmp_path):
    path = write(tmp_path, SLOWER.replace("revolutions = 1", "revolutions = 0.5")
                 + '\n[sweep]\n"material.fill" = [0.2, 0.3, 0.4, 0.5]\n')
    store_dir = tmp_path / "store"
    first, second = _study_process(path, store_dir), _study_process(path, store_dir)
    outputs = [p.communicate(timeout=120) for p in (first, second)]
    assert (first.returncode, second.returncode) == (0, 0), outputs
    ran = [re.search(r"ran (\d+) runs?", out) for out, _ in outputs]
    counts = [int(m.group(1)) if m else 0 for m in ran]  # "nothing to run" when the other did it all
    assert sum(counts) == 4, outputs  # each run ran exactly once
    _check_store(store_dir, 4)


# -- the committed studies ---------------------------------------------------------------

STUDIES = Path(__file__).resolve().parent.parent / "studies"


@pytest.mark.parametrize("name", ["pyramid_diag", "pyramid_edge", "cone"])
def test_paper_studies_hold_the_papers_settings(name):
    from granlab.scene import load_scene, scene_from_dict

    study = load_study(STUDIES / f"{name}.toml")
    assert study.name == name and len(study.runs) == 1
    scene = study.runs[0]
    embedded = load_scene(name)
    assert scene.config["container"] == embedded.config["container"]
    # the studies stop once periodic (rotation.until); the embedded scenes turn all their revolutions
    assert scene.config["rotation"] == {**embedded.config["rotation"], "until": "periodic"}
    assert (scene.gamma, scene.fill, scene.n, scene.steps_per_revolution, scene.revolutions) == (0.7, 0.5, 60, 1200, 4)
    default = scene_from_dict({"container": scene.config["container"]})
    assert scene.config["solver"] == default.config["solver"]  # no solver named: the default, whatever it is
    assert "[solver]" not in (STUDIES / f"{name}.toml").read_text()
    assert "Assumed proportions" in (STUDIES / f"{name}.toml").read_text()


def test_validation_studies_load():
    planes = load_study(STUDIES / "exact_planes.toml")
    assert [(s.config["container"]["kind"], s.fill) for s in planes.runs] == [
        ("cylinder", 0.3), ("cylinder", 0.5), ("sphere", 0.3), ("sphere", 0.5)]
    convergence = load_study(STUDIES / "exact_convergence.toml")
    assert convergence.mode == "zip" and [s.n for s in convergence.runs] == [16, 24, 32, 48]
