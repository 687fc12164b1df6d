"""The report stage on the committed regression study (studies/regression_small.toml), rendering, VTK export.

The study (a pyramid about its base diagonal at n = 10, 24 steps a revolution, 3
revolutions, fill 0.3 and 0.5, solver alg2 named explicitly so a change of the default
solver does not move the baselines) runs once per session (~15 s), its report once with
pictures (~8 s) and once without.
"""

from __future__ import annotations

import html
import io
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from granlab import diagnostics as D
from granlab import render
from granlab.report import ReportError, write_report

from conftest import run_cli
from synthetic import fill_below, run_dataset

ROOT = Path(__file__).resolve().parent.parent
STUDY = ROOT / "studies" / "regression_small.toml"

study_mod = pytest.importorskip("granlab.study")
store_mod = pytest.importorskip("granlab.store")

needs_rendering = pytest.mark.skipif(not render.rendering_available()[0],
                                     reason=f"offscreen rendering unavailable: {render.rendering_available()[1]}")


@pytest.fixture(scope="session")
def regression_store(tmp_path_factory):
    study = study_mod.load_study(STUDY)
    store = store_mod.Store(tmp_path_factory.mktemp("regression_store"))
    outcome = study_mod.run_study(study, store)
    assert not outcome.failed
    return study, store


@pytest.fixture(scope="session")
def regression_report(regression_store, tmp_path_factory):
    study, store = regression_store
    out = tmp_path_factory.mktemp("reports") / "regression_small"
    images = render.rendering_available()[0]
    return write_report(study, store, out_dir=out, images=images), images


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def test_report_files_and_verdicts(regression_report):
    folder, images = regression_report
    summary = _summary(folder)
    assert summary["generator"] == "granlab report" and summary["study"]["name"] == "regression_small"
    assert [r["status"] for r in summary["runs"]] == ["complete", "complete"]
    assert [r["swept"] for r in summary["runs"]] == [{"material.fill": 0.3}, {"material.fill": 0.5}]
    page = (folder / "index.html").read_text()
    for run in summary["runs"]:
        d = run["diagnostics"]
        assert d["verdict"].startswith("periodic after 1 revolution")
        assert d["period_source"] == "schedule" and d["period_revolutions"] == 1.0
        assert d["mass_drift"] < 1e-12
        assert html.escape(d["verdict"]) in page
        for name in ("distance.png", "phase.png", "energy.png", "solver.png"):
            assert (folder / run["dir"] / name).stat().st_size > 1000
        if images:
            assert len(run["files"]["surfaces"]) == 6
            assert [round(s["phase_deg"]) for s in run["files"]["surfaces"]] == [60, 120, 180, 240, 300, 360]
            assert (folder / run["dir"] / "surface_period.gif").stat().st_size > 1000
            assert f'{run["dir"]}/surface_00.png' in page
    assert (folder / "sweep_material_fill.png").is_file()
    assert [row["material.fill"] for row in summary["sweep_table"]] == [0.3, 0.5]


def test_diagnostics_regression(regression_report, ndarrays_regression):
    """Diagnostics of both runs against stored values.

    Tolerances and why: inclinations 0.1 deg and curvatures 0.02 /m (the solver stops at
    a surface position good to ~0.01 cell, 1e-3 m here, which moves a 10-cell fit by
    ~0.1 deg; a BLAS or numba other than this machine's may take other iterations);
    material volume 1e-12 relative (conserved to round-off); potential energy and
    dissipation 1e-3 relative (the solver's tolerances); d(t) only where it is above the
    tolerance (the transient), 2 % relative: below it d is solver noise (1e-6..1e-4) and
    is checked only as being below.
    """
    folder, _ = regression_report
    data = {}
    for run in _summary(folder)["runs"]:
        d = run["diagnostics"]
        tag = f"fill{run['swept']['material.fill']}"
        ph = d["phase_series"]
        dist = np.array(d["distance_series"]["d"], dtype=float)
        tol = d["distance_tolerance"]
        assert np.all(dist[np.array(d["distance_series"]["time"]) >= 2 * math.pi * 1.25] < tol)
        data[f"{tag}_inclination_deg"] = np.array(ph["inclination_deg"], dtype=float)
        data[f"{tag}_mean_curvature"] = np.array(ph["mean_curvature"], dtype=float)
        data[f"{tag}_transient_d"] = dist[dist >= tol]
        data[f"{tag}_volume"] = np.array([d["material_volume"]])
        data[f"{tag}_energy"] = np.array([d["potential_energy_mean"], d["dissipation_per_period"]])
        data[f"{tag}_periodic_after"] = np.array([d["periodic_after_revolutions"]])
    tolerances = {}
    for k in data:
        if k.endswith("inclination_deg"):
            tolerances[k] = {"atol": 0.1, "rtol": 0.0}
        elif k.endswith("mean_curvature"):
            tolerances[k] = {"atol": 0.02, "rtol": 0.0}
        elif k.endswith("transient_d"):
            tolerances[k] = {"rtol": 0.02}
        elif k.endswith("volume"):
            tolerances[k] = {"rtol": 1e-12}
        elif k.endswith("energy"):
            tolerances[k] = {"rtol": 1e-3}
    ndarrays_regression.check(data, default_tolerance={"atol": 0, "rtol": 0}, tolerances=tolerances)


@needs_rendering
def test_picture_regression(regression_store, image_regression):
    """The fill-0.5 run's last snapshot at 320 x 240 against a stored picture.

    Threshold 1 % of pixels (diff_threshold is a percentage): Mesa's software renderer
    draws the same picture run after run (0 % here); another Mesa or VTK may move
    anti-aliased edge pixels and the label's glyphs.
    """
    study, store = regression_store
    ds = store.open(store.key(study.runs[1])).load()
    pics = render.RunPictures(ds, window=(320, 240))
    index = len(ds.frame) - 1
    (_, img), = list(pics.images([index], phase_start=float(ds.frame_time[-1]) - 2 * math.pi))
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    image_regression.check(buf.getvalue(), diff_threshold=1.0)


def test_report_without_images_and_rewrite(regression_store, tmp_path):
    study, store = regression_store
    out = tmp_path / "rep"
    write_report(study, store, out_dir=out, images=False)
    assert not list(out.glob("run-*/surface_*"))
    assert "switched off" in _summary(out)["images_note"]
    (out / "stale.png").write_bytes(b"x")
    write_report(study, store, out_dir=out, images=False)  # a rewrite replaces the whole folder
    assert not (out / "stale.png").exists() and (out / "index.html").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_report_refuses_a_foreign_folder(regression_store, tmp_path):
    study, store = regression_store
    (tmp_path / "mine.txt").write_text("not a report")
    with pytest.raises(ReportError, match="not a granlab report folder"):
        write_report(study, store, out_dir=tmp_path, images=False)
    assert (tmp_path / "mine.txt").read_text() == "not a report"


def test_report_lists_missing_runs(tmp_path):
    study = study_mod.load_study(STUDY)
    out = write_report(study, store_mod.Store(tmp_path / "empty"), out_dir=tmp_path / "rep", images=False)
    summary = _summary(out)
    assert [r["status"] for r in summary["runs"]] == ["not in the store", "not in the store"]
    assert "not reported" in (out / "index.html").read_text()


def test_cli_report_and_export(regression_store, tmp_path):
    study, store = regression_store
    status, stdout, stderr = run_cli(["report", str(STUDY), "--store", str(store.path), "--out",
                                      str(tmp_path / "rep"), "--no-images"])
    assert status == 0, stderr
    assert "report: " in stdout and (tmp_path / "rep" / "index.html").is_file()
    status, _, stderr = run_cli(["report", str(STUDY), "--store", str(tmp_path / "none")])
    assert status == 2 and "is not a folder" in stderr

    run = store.path_for(store.key(study.runs[1]))
    status, stdout, stderr = run_cli(["export", str(run), "--vtk", str(tmp_path / "vtk")])
    assert status == 0, stderr
    import pyvista

    ds = store.open(store.key(study.runs[1])).load()
    pvd = tmp_path / "vtk" / f"{run.stem}.pvd"
    assert pvd.is_file() and pvd.read_text().count("<DataSet") == 5 * len(ds.frame)
    cells = pyvista.read(tmp_path / "vtk" / f"{run.stem}_material_{len(ds.frame) - 1:04d}.vts")
    h = ds.attrs["grid_h"]
    assert cells.cell_data["fill"].sum() * h**3 == pytest.approx(float(ds.material_volume[-1]), rel=1e-12)
    surf = pyvista.read(tmp_path / "vtk" / f"{run.stem}_surface_0000.vtp")
    assert surf.n_points > 0 and "height" in surf.point_data
    status, _, stderr = run_cli(["export", str(tmp_path / "nothing.nc"), "--vtk", str(tmp_path / "v2")])
    assert status == 2 and "cannot open" in stderr


def test_free_surface_mesh_of_a_plane():
    """The drawn surface of a plane at 25 degrees in a box lies on it and stops at the walls."""
    slope = math.tan(math.radians(25))
    f = fill_below(lambda x, y: 0.02 + slope * x)
    ds = run_dataset([f, f], [0, 1], 8)
    g = D.grid_of(ds)
    surf = render.free_surface_mesh(f, ds.open_fraction.values, g.origin, g.h)
    p = np.asarray(surf.points)
    err = np.abs(p[:, 2] - (0.02 + slope * p[:, 0]))
    inner = np.abs(p[:, :2]).max(axis=1) < 0.5 - g.h
    assert err[inner].max() < 0.15 * g.h  # the level set of volume fractions, linearly interpolated: ~0.1 cell
    assert err.max() < 0.5 * g.h  # the last half cell at a wall follows the extended ratio
    assert p[:, 0].min() == pytest.approx(-0.5 + g.h / 2, abs=0.6 * g.h)  # reaches the wall (the 1/2 contour)
    assert np.abs(p[:, 1]).max() <= 0.5
    box = render.container_mesh(ds.open_fraction.values, g.origin, g.h)
    assert box.n_points and np.allclose(box.bounds, [-0.5, 0.5, -0.5, 0.5, -0.5, 0.5], atol=g.h)


def test_choose_phases():
    ph = np.radians(np.arange(30, 361, 30.0))
    assert list(render.choose_phases(ph, 6)) == [1, 3, 5, 7, 9, 11]
    assert list(render.choose_phases(ph[:4], 6)) == [0, 1, 2, 3]
