"""`granlab run` end to end, the run dataset's contract (docs/guide/running.md, "The run dataset"), and the Python API."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest
import xarray as xr

from granlab import __version__
from granlab.dataset import write_dataset
from granlab.geometry import Grid, open_fraction, settled_fill
from granlab.scene import load_scene, scene_from_dict
from granlab.simulation import SolverWarningSummary, run_scene

from conftest import run_cli

N_STEPS = 6  # 0.5 revolution at 12 steps a revolution
FRAMES = [0, 4, 6]  # every 4 steps, plus the last

STEP_VARIABLES = [
    "material_volume",
    "potential_energy",
    "dissipation",
    "moved_volume",
    "solver_iterations",
    "solver_residual",
    "solver_converged",
    "wall_seconds",
]


@pytest.fixture(scope="module")
def ds(tiny_run):
    path, _, status, _, _ = tiny_run
    assert status == 0
    with xr.open_dataset(path) as opened:
        yield opened.load()


def test_cli_reports_where_and_a_summary(tiny_run):
    path, _, status, stdout, stderr = tiny_run
    assert status == 0
    lines = stdout.splitlines()
    assert lines[0] == f"wrote {path.resolve()}"
    assert lines[1].startswith(f"{N_STEPS} steps (0.5 rev) in ")
    assert "mass drift" in lines[1] and "solver iterations" in lines[1] and "unconverged" in lines[1]
    assert f"{N_STEPS}/{N_STEPS} steps" in stderr  # the progress bar
    assert "Traceback" not in stderr
    leftovers = [p.name for p in path.parent.iterdir() if p.name not in (path.name, "tiny.toml")]
    assert leftovers == []  # the temporary file was renamed into place


def test_dimensions_and_coordinates(ds, tiny_run):
    scene = load_scene(tiny_run[1])
    grid = Grid.around(scene.container, scene.n)
    nz, ny, nx = grid.shape
    assert dict(ds.sizes) == {
        "time": N_STEPS + 1, "frame": len(FRAMES), "z": nz, "y": ny, "x": nx, "row": 3, "col": 3, "component": 3,
    }
    np.testing.assert_allclose(ds.time, 2 * math.pi * np.arange(N_STEPS + 1) / 12)
    for name in "xyz":
        np.testing.assert_allclose(ds[name], grid.axis(name))
        assert "axis" not in ds[name].attrs  # container frame: not the lab's vertical, no CF axis (test_cf.py)
    assert "axis" not in ds.time.attrs and ds.time.attrs["units"] == "rad"  # an angle, not a time axis
    assert list(ds.frame.values) == FRAMES  # first and last kept
    np.testing.assert_allclose(ds.frame_time, ds.time.values[FRAMES])
    assert ds.frame_time.dims == ("frame",)
    assert list(ds.component.values) == ["x", "y", "z"]


def test_variables_shapes_and_types(ds):
    assert ds.fill.dims == ("frame", "z", "y", "x")
    assert ds.fill.dtype == np.float64
    assert ds.open_fraction.dims == ("z", "y", "x")
    assert ds.orientation.dims == ("time", "row", "col")
    assert ds.up.dims == ("time", "component")
    for name in STEP_VARIABLES:
        assert ds[name].dims == ("time",), name
    assert ds.solver_converged.dtype == bool
    assert np.issubdtype(ds.solver_iterations.dtype, np.integer)
    assert float(ds.fill.min()) >= 0.0
    assert bool((ds.fill <= ds.open_fraction + 1e-12).all())


def test_cf_attributes(ds):
    for name in ("Conventions", "title", "source", "history", "created"):
        assert ds.attrs[name], name
    assert ds.attrs["Conventions"].startswith("CF-")
    assert ds.attrs["source"] == f"granlab {__version__}"
    assert "granlab run" in ds.attrs["history"]
    for name, var in ds.variables.items():
        assert var.attrs.get("long_name"), name
        if var.dtype.kind in "fiub" and "flag_values" not in var.attrs:  # a flag variable has no units (CF 3.5)
            assert "units" in var.attrs, name
    units = {name: ds[name].attrs["units"] for name in ("material_volume", "potential_energy", "dissipation",
                                                        "wall_seconds", "fill", "open_fraction")}
    assert units == {"material_volume": "m3", "potential_energy": "m4", "dissipation": "m4",
                     "wall_seconds": "s", "fill": "1", "open_fraction": "1"}


def test_provenance_attributes(ds, tiny_run):
    scene = load_scene(tiny_run[1])
    config = ds.attrs["scene_config"]
    assert json.loads(config) == scene.config
    assert ds.attrs["scene_sha256"] == hashlib.sha256(config.encode()).hexdigest() == scene.sha256
    assert ds.attrs["scene_source"] == str(tiny_run[1])
    for name in ("granlab_version", "python_version", "numpy_version", "numba_version", "xarray_version",
                 "netcdf4_version"):
        assert ds.attrs[name], name
    assert ds.attrs["granlab_version"] == __version__
    assert int(ds.attrs["n_steps"]) == N_STEPS
    assert int(ds.attrs["solver_warning_steps"]) == 0


def test_initial_state_is_settled_and_solver_quantities_start_at_zero(ds, tiny_run):
    scene = load_scene(tiny_run[1])
    grid = Grid.around(scene.container, scene.n)
    v = open_fraction(scene.container, grid)
    fill0, _ = settled_fill(v, grid, scene.fill)
    np.testing.assert_array_equal(ds.fill.sel(frame=0), fill0)
    np.testing.assert_array_equal(ds.open_fraction, v)
    for name in ("dissipation", "moved_volume", "solver_iterations", "solver_residual", "wall_seconds"):
        assert ds[name].values[0] == 0, name
    assert bool(ds.solver_converged.values[0])
    assert (ds.solver_iterations.values[1:] >= 0).all()
    assert (ds.wall_seconds.values[1:] > 0).all()
    assert float(ds.dissipation.max()) > 0  # the drum turned past the angle of repose: material flowed


def test_mass_is_conserved_in_the_stored_data(ds):
    h = float(ds.attrs["grid_h"])
    stored = ds.fill.sum(("z", "y", "x")).values * h**3
    initial = float(ds.material_volume[0])
    assert initial == pytest.approx(0.5 * float(ds.open_fraction.sum()) * h**3, rel=1e-12)
    np.testing.assert_allclose(stored, initial, rtol=1e-12, atol=0)
    np.testing.assert_allclose(ds.material_volume, initial, rtol=1e-12, atol=0)


def test_orientation_and_up_agree(ds):
    R = ds.orientation.values
    np.testing.assert_allclose(np.einsum("tij,tik->tjk", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(R[:, 2, :], ds.up.values, atol=1e-12)  # up = R^T e_z
    np.testing.assert_allclose(ds.up.values[0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(ds.up.values[-1], [0, 0, -1], atol=1e-12)  # half a revolution about y
    assert np.allclose(ds.up.sel(component="y"), 0.0)


def test_potential_energy_is_the_height_integral(ds):
    h = float(ds.attrs["grid_h"])
    last = ds.fill.sel(frame=N_STEPS)
    up = ds.up.values[-1]
    height = ds.x * up[0] + ds.y * up[1] + ds.z * up[2]
    assert float(ds.potential_energy[-1]) == pytest.approx(float((last * height).sum()) * h**3, rel=1e-12)


def test_default_output_name_is_the_scene_stem(tmp_path, tiny_scene_file, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    status, stdout, _ = run_cli(["run", str(tiny_scene_file), "--set", "rotation.revolutions=0.25", "--quiet"])
    assert status == 0
    assert stdout == ""  # --quiet
    assert [p.name for p in work.iterdir()] == ["tiny.nc"]
    with xr.open_dataset(work / "tiny.nc") as ds:
        assert ds.sizes["time"] == 4
        assert json.loads(ds.attrs["scene_config"])["rotation"]["revolutions"] == 0.25
        assert "--set rotation.revolutions=0.25" in ds.attrs["history"]


def test_embedded_scene_runs_with_overrides(tmp_path):
    out = tmp_path / "cone.nc"
    status, _, stderr = run_cli(["run", "cone", "--set", "grid.n=8", "--set", "rotation.steps_per_revolution=12",
                                 "--set", "rotation.revolutions=0.25", "-q", "-o", str(out)])
    assert status == 0, stderr
    with xr.open_dataset(out) as ds:
        assert ds.attrs["scene_source"] == "cone"
        assert list(ds.frame.values) == [0, 1, 2, 3]  # 12 snapshots a revolution by default: every step at 12


def test_run_scene_from_a_dict_touches_no_file(tmp_path, tiny_scene_dict, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ds = run_scene(tiny_scene_dict)
    assert isinstance(ds, xr.Dataset)
    assert list(tmp_path.iterdir()) == []
    assert list(ds.frame.values) == FRAMES
    assert ds.attrs["scene_source"] == "<dict>"
    assert ds.attrs["scene_sha256"] == scene_from_dict(tiny_scene_dict).sha256


def test_solver_warnings_are_counted_and_reported(tmp_path, tiny_scene_dict, tiny_scene_file):
    tiny_scene_dict["solver"].update(max_iterations=1, check_every=1)
    with pytest.warns(SolverWarningSummary, match=r"alg2: \d+ of 6 steps warned; first at step \d+: alg2 did not"):
        ds = run_scene(tiny_scene_dict)
    warned = int(ds.attrs["solver_warning_steps"])
    assert 0 < warned <= N_STEPS
    assert int((~ds.solver_converged).sum()) == warned
    assert ds.attrs["solver_first_warning"].startswith("step ")

    out = tmp_path / "warned.nc"
    status, stdout, stderr = run_cli(["run", str(tiny_scene_file), "--set", "solver.max_iterations=1",
                                      "--set", "solver.check_every=1", "-q", "-o", str(out)])
    assert status == 0
    assert stdout == ""
    assert stderr.startswith(f"granlab: warning: alg2 warned in {warned} of 6 steps ({warned} did not converge)")
    assert out.exists()


def test_solver_told_to_raise_fails_cleanly(tmp_path, tiny_scene_file):
    out = tmp_path / "raised.nc"
    out.write_bytes(b"an older result")
    status, _, stderr = run_cli(["run", str(tiny_scene_file), "--set", "solver.max_iterations=1",
                                 "--set", "solver.check_every=1", "--set", "solver.on_failure=raise",
                                 "-q", "-o", str(out)])
    assert status == 1
    assert stderr.startswith(f"granlab: error: {tiny_scene_file}: solver: alg2 did not converge")
    assert stderr.count("\n") == 1
    assert out.read_bytes() == b"an older result"


def test_write_is_atomic(tmp_path):
    ds = xr.Dataset({"a": ("t", np.arange(3.0), {"units": "1", "long_name": "a"})})
    path = tmp_path / "run.nc"
    path.write_bytes(b"old")
    write_dataset(ds, path)
    with xr.open_dataset(path) as back:
        np.testing.assert_array_equal(back.a, [0.0, 1.0, 2.0])
    bad = ds.assign_attrs(unserialisable={"a": 1})
    with pytest.raises(TypeError):
        write_dataset(bad, path)
    assert [p.name for p in tmp_path.iterdir()] == ["run.nc"]  # no temporary left behind
    with xr.open_dataset(path) as back:  # and the previous result intact
        np.testing.assert_array_equal(back.a, [0.0, 1.0, 2.0])


@pytest.mark.parametrize("kind,convex", [("auto", True), ("newton", True)])
def test_the_default_solver_is_told_the_container(kind, convex):
    # auto's constructor is __new__: it must still get the container, or newton treats a
    # pyramid as non-convex (found with the cone's mass defect)
    from granlab.scene import load_scene
    from granlab.simulation import build_run

    scene = load_scene("pyramid_diag", overrides=["grid.n=12", f"solver.kind={kind}"])
    run = build_run(scene)
    assert run.solver.multi_segment is (not convex)


# -- checks before the first step ----------------------------------------------------------


def _no_step(monkeypatch):
    """Make any step a failure: a refusal must come before the run."""
    import granlab.simulation

    def boom(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(granlab.simulation, "run_scene", boom)


def test_an_existing_directory_as_output_is_refused_before_the_run(tmp_path, tiny_scene_file, monkeypatch):
    _no_step(monkeypatch)
    folder = tmp_path / "results"
    folder.mkdir()
    status, _, stderr = run_cli(["run", str(tiny_scene_file), "-q", "-o", str(folder)])
    assert status == 2
    assert stderr == f"granlab: error: {folder}: -o: is a directory; name the dataset file, e.g. {folder / 'run.nc'}\n"


def test_an_output_under_a_file_is_refused_before_the_run(tmp_path, tiny_scene_file, monkeypatch):
    _no_step(monkeypatch)
    (tmp_path / "notes.txt").write_text("a file")
    out = tmp_path / "notes.txt" / "run.nc"
    status, _, stderr = run_cli(["run", str(tiny_scene_file), "-q", "-o", str(out)])
    assert status == 2
    assert stderr == f"granlab: error: {out}: -o: {tmp_path / 'notes.txt'} is a file, not a folder\n"


def test_an_unwritable_output_folder_is_refused_before_the_run(tmp_path, tiny_scene_file, monkeypatch):
    import tempfile

    _no_step(monkeypatch)

    def denied(*args, **kwargs):  # root writes through chmod, so the refusal is simulated at the probe
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    out = tmp_path / "run.nc"
    status, _, stderr = run_cli(["run", str(tiny_scene_file), "-q", "-o", str(out)])
    assert status == 2
    assert stderr == f"granlab: error: {out}: -o: cannot write in {tmp_path}: Permission denied\n"
    assert list(tmp_path.iterdir()) == [tiny_scene_file]  # the probe leaves nothing


def test_the_probe_file_is_removed(tmp_path, tiny_scene_file):
    from granlab.cli import output_problem

    assert output_problem(tmp_path / "run.nc") is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]


def test_a_run_too_large_for_memory_is_refused_before_the_run(tmp_path, tiny_scene_file, monkeypatch):
    _no_step(monkeypatch)
    status, _, stderr = run_cli(["run", str(tiny_scene_file), "--set", "grid.n=100000", "-q",
                                 "-o", str(tmp_path / "big.nc")])
    assert status == 2
    assert stderr.startswith(f"granlab: error: {tiny_scene_file}: grid.n: too large for this machine's memory:")
    assert "allowed here: grid.n <= " in stderr and stderr.count("\n") == 1 and "Traceback" not in stderr


@pytest.mark.slow
def test_the_readme_first_command_shows_periodicity(tmp_path):
    """README's first command: enough snapshots (12 a revolution by default) and revolutions for a verdict."""
    from granlab import diagnostics

    out = tmp_path / "pyramid_diag.nc"
    status, _, stderr = run_cli(["run", "pyramid_diag", "--set", "grid.n=12", "--set", "rotation.steps_per_revolution=24",
                                 "--set", "rotation.revolutions=3", "-q", "-o", str(out)])
    assert status == 0, stderr
    with xr.open_dataset(out) as ds:
        ds.load()
    assert list(ds.frame.values) == list(range(0, 73, 2))
    verdict = diagnostics.diagnose(ds).summary()["verdict"]
    assert verdict.startswith("periodic after 1 revolution"), verdict


# -- version, progress, JSON -----------------------------------------------------------------


def test_version(capsys):
    from granlab import cli

    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == f"granlab {__version__}\n"


def test_progress_bar_only_on_a_terminal_unless_asked(tmp_path, tiny_scene_file):
    args = ["run", str(tiny_scene_file), "--set", "rotation.revolutions=0.25"]
    status, _, stderr = run_cli(args + ["-o", str(tmp_path / "a.nc")])  # stderr is a StringIO, not a terminal
    assert status == 0 and "steps" not in stderr and stderr == ""
    status, _, stderr = run_cli(args + ["--progress", "always", "-o", str(tmp_path / "b.nc")])
    assert status == 0 and "3/3 steps" in stderr
    status, _, stderr = run_cli(args + ["--progress", "never", "-o", str(tmp_path / "c.nc")])
    assert status == 0 and stderr == ""


def test_progress_auto_follows_isatty():
    import argparse
    import io

    from granlab.cli import show_progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    import sys

    saved = sys.stderr
    try:
        sys.stderr = Terminal()
        assert show_progress(argparse.Namespace(progress="auto", quiet=False))
        assert not show_progress(argparse.Namespace(progress="auto", quiet=True))
        sys.stderr = io.StringIO()
        assert not show_progress(argparse.Namespace(progress="auto", quiet=False))
        assert show_progress(argparse.Namespace(progress="always", quiet=False))
    finally:
        sys.stderr = saved


def test_run_json_prints_the_summary_as_one_json_line(tmp_path, tiny_scene_file):
    out = tmp_path / "j.nc"
    status, stdout, stderr = run_cli(["run", str(tiny_scene_file), "--json", "-o", str(out)])
    assert status == 0, stderr
    assert stdout.count("\n") == 1
    summary = json.loads(stdout)
    assert summary["output"] == str(out.resolve())
    assert summary["steps"] == N_STEPS and summary["revolutions"] == 0.5 and summary["snapshots"] == len(FRAMES)
    with xr.open_dataset(out) as ds:
        volume = ds.material_volume.values
        assert summary["mass_drift"] == pytest.approx(abs(volume - volume[0]).max() / volume[0], abs=1e-18)
        assert summary["solver_iterations"] == int(ds.solver_iterations.sum())
        assert summary["unconverged_steps"] == int((~ds.solver_converged.values).sum())
        assert summary["wall_seconds"] == pytest.approx(ds.attrs["setup_seconds"] + ds.attrs["loop_seconds"])


def test_until_periodic_stops_early_with_the_full_runs_diagnostics(tmp_path):
    """``rotation.until = "periodic"``: the run stops at the end of the first whole period at which it is periodic.

    The paper's pyramid about its diagonal at n = 16, 24 steps a revolution, 4 revolutions at most: periodic from
    1.33 revolutions, a whole period below the tolerance by 3 (after the onset d stays within 0.65 of the
    tolerance).  The last period of the short run is the full run's one period earlier, step for step.  (At n = 12
    a step near the threshold of an avalanche lands two tolerances off in the third revolution or not, by
    round-off: no grid for a verdict.)
    """
    from granlab import diagnostics as D

    overrides = ["grid.n=16", "rotation.steps_per_revolution=24", "rotation.revolutions=4"]
    full = run_scene(load_scene("pyramid_diag", overrides=overrides))
    short = run_scene(load_scene("pyramid_diag", overrides=overrides + ['rotation.until="periodic"']))
    assert full.attrs["until"] == "turned all 4 revolutions" and full.attrs["n_steps"] == 96
    assert short.attrs["n_steps"] == 72 and len(short.time) == 73
    assert short.attrs["until"].startswith("stopped after 3 revolutions: periodic after 1 revolution")
    from granlab.store import Store

    store = Store(tmp_path / "store")
    record = store.run(load_scene("pyramid_diag", overrides=overrides + ['rotation.until="periodic"']))
    assert record["status"] == "complete" and record["n_steps"] == 72 and record["until"] == short.attrs["until"]
    b = D.diagnose(short)
    # the short run is judged periodic, on the full run's own states: what it stopped at is the full run's step 72
    # bit for bit (the full run's verdict is taken on its own last period, which the short run never turns)
    assert b.scalars["periodic"] and b.scalars["revolutions"] == 3.0
    assert np.allclose(D.diagnose(full).phase.frame_phase, b.phase.frame_phase)
    np.testing.assert_array_equal(short.fill.values[-1], full.fill.values[list(full.frame.values).index(72)])


def test_until_periodic_stops_a_steady_drum_after_its_first_whole_period_below_the_tolerance():
    """A drum about its own axis stands still in the lab from its onset: it stops at 2 revolutions of at most 4."""
    ds = run_scene(scene_from_dict({
        "container": {"kind": "cylinder", "radius": 0.5, "length": 0.5}, "material": {"fill": 0.4},
        "rotation": {"axis": [0, 1, 0], "revolutions": 4, "steps_per_revolution": 24, "until": "periodic"},
        "grid": {"n": 16}, "output": {"every": 6}}))
    assert ds.attrs["n_steps"] == 48
    assert ds.attrs["until"].startswith("stopped after 2 revolutions: steady after 1 revolution")
