"""The report stage on the committed regression study (studies/regression_small.toml), rendering, VTK export.

The study (a pyramid about its base diagonal at n = 10, 24 steps a revolution, 3
revolutions, fill 0.3 and 0.5, solver alg2 named explicitly so a change of the default
solver does not move the baselines) runs once per session, its report once with pictures
and the interactive 3-D view (which a headless browser then opens) and once without.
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
from granlab import store as store_mod
from granlab import study as study_mod
from granlab import runner as runner_mod
from granlab.reports.standard import ReportError, write_report

from conftest import run_cli
from synthetic import fill_below, run_dataset

ROOT = Path(__file__).resolve().parent.parent
STUDY = ROOT / "studies" / "regression_small.toml"

needs_rendering = pytest.mark.skipif(not render.rendering_available()[0],
                                     reason=f"offscreen rendering unavailable: {render.rendering_available()[1]}")


@pytest.fixture(scope="session")
def regression_store(tmp_path_factory):
    study = study_mod.load_study(STUDY)
    store = store_mod.Store(tmp_path_factory.mktemp("regression_store"))
    outcome = runner_mod.run_study(study, store)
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
    ~0.1 deg; a BLAS or numba other than the stored values' may take other iterations);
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
        data[f"{tag}_curvature"] = np.array(ph["curvature"], dtype=float)
        data[f"{tag}_transient_d"] = dist[dist >= tol]
        data[f"{tag}_volume"] = np.array([d["material_volume"]])
        data[f"{tag}_energy"] = np.array([d["potential_energy_mean"], d["dissipation_per_period"]])
        data[f"{tag}_periodic_after"] = np.array([d["periodic_after_revolutions"]])
    tolerances = {}
    for k in data:
        if k.endswith("inclination_deg"):
            tolerances[k] = {"atol": 0.1, "rtol": 0.0}
        elif k.endswith("_curvature"):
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

    Threshold 1 % (diff_threshold is the mean absolute difference over all pixels and
    channels, in percent of full scale, not a share of pixels): Mesa's software renderer
    draws the same picture run after run (0 % here); another Mesa or VTK may move
    anti-aliased edge pixels and the label's glyphs.  A changed label line alone differs
    by ~0.9 %, so the stored picture is regenerated whenever the label's text changes.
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
    write_report(study, store, out_dir=out, images=False, view3d=False)
    assert not list(out.glob("run-*/surface_*")) and not (out / "plotly.min.js").exists()
    assert "switched off" in _summary(out)["images_note"]
    (out / "stale.png").write_bytes(b"x")
    write_report(study, store, out_dir=out, images=False, view3d=False)  # a rewrite replaces the whole folder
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
                                      str(tmp_path / "rep"), "--no-images", "--no-3d-view"])
    assert status == 0, stderr
    assert "report: " in stdout and (tmp_path / "rep" / "index.html").is_file()
    assert not (tmp_path / "rep" / "plotly.min.js").exists()
    assert 'id="view3d-' not in (tmp_path / "rep" / "index.html").read_text()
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


def _coloured_fraction(png: bytes) -> tuple[float, float]:
    """(fraction of pixels not near white, fraction clearly red or blue) of a screenshot."""
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    not_white = (np.abs(rgb - 255).max(axis=2) > 30).mean()
    red_or_blue = (np.abs(rgb[..., 0] - rgb[..., 2]) > 80).mean()
    return float(not_white), float(red_or_blue)


def test_view3d_in_a_headless_browser(regression_report):
    """The report's 3-D view in a real headless Chromium, offline.

    The page loads with no console error (the browser's proxy refuses every network
    request, so a fetch would log one) and reads only files; the first run's view draws a
    canvas that is not blank (over 3 % of its pixels not white; over 0.2 % clearly red or
    blue: the surface's height colours, which the axes and the grey container are not); a
    mouse drag turns the camera; opening the second run's view releases the first's WebGL
    context.
    """
    import browser

    browser.require_browser()
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.support.ui import WebDriverWait

    folder, _ = regression_report
    assert (folder / "plotly.min.js").stat().st_size > 1_000_000
    eye = ("var v = document.getElementById(arguments[0]); return v && v._fullLayout && v.querySelector('canvas')"
           " ? JSON.stringify(v._fullLayout.scene.camera.eye) : null")
    driver = browser.start()
    try:
        driver.get((folder / "index.html").as_uri())
        start = WebDriverWait(driver, 120, poll_frequency=0.2).until(lambda d: d.execute_script(eye, "view3d-run-00"))
        view = driver.find_element("id", "view3d-run-00")
        driver.execute_script("arguments[0].scrollIntoView()", view)
        shot = WebDriverWait(driver, 60, poll_frequency=0.5).until(
            lambda d: (lambda png: png if _coloured_fraction(png)[1] > 0.002 else None)(view.screenshot_as_png))
        not_white, coloured = _coloured_fraction(shot)
        assert not_white > 0.03 and coloured > 0.002, (not_white, coloured)
        ActionChains(driver).move_to_element(view).click_and_hold().move_by_offset(150, 40).release().perform()
        turned = WebDriverWait(driver, 30, poll_frequency=0.2).until(
            lambda d: (lambda e: e if e != start else None)(d.execute_script(eye, "view3d-run-00")))
        assert json.loads(turned) != json.loads(start)
        driver.execute_script("granlabShowView('run-01')")
        WebDriverWait(driver, 60, poll_frequency=0.2).until(lambda d: d.execute_script(eye, "view3d-run-01"))
        counts = driver.execute_script("return [...document.querySelectorAll('div.view3d')]"
                                       ".map(v => v.querySelectorAll('canvas').length)")
        assert counts[0] == 0 and counts[1] > 0
        resources = driver.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
        assert all(name.startswith("file:") for name in resources), resources
        errors = [entry for entry in driver.get_log("browser") if entry["level"] == "SEVERE"]
        assert errors == []
    finally:
        driver.quit()


def test_header_shows_the_settings_the_runs_used(regression_report):
    """Read from the datasets: the swept fill differs, the solver's defaults (not in the study file) are there."""
    folder, _ = regression_report
    settings = _summary(folder)["settings"]
    assert settings["differing"] == {"material.fill": [0.3, 0.5]}
    common = settings["common"]
    assert common["grid.n"] == 10 and common["rotation.steps_per_revolution"] == 24 and common["output.every"] == 2
    assert "solver.tol_primal" in common and "tol_primal" not in STUDY.read_text()
    assert common["granlab.version"] and "granlab.git_commit" in common
    page = (folder / "index.html").read_text()
    assert "<h2>Settings</h2>" in page and "<b>fill = 0.3 | 0.5</b>" in page and "steps_per_revolution = 24" in page


def test_step_time_leaves_compilation_out():
    """Two compiling steps of 5 s among 0.01 s steps: the median is a step's time, the mean is not."""
    from granlab.reports.standard import SWEEP_COLUMNS, step_seconds

    f = fill_below(lambda x, y: 0.0 * x, n=8)
    ds = run_dataset([f] * 25, list(range(25)), 24, n=8)
    wall = np.full(25, 0.01)
    wall[0], wall[1], wall[3] = 0.0, 5.0, 5.0
    ds["wall_seconds"] = ("time", wall)
    assert step_seconds(ds) == pytest.approx(0.01)
    assert float(wall[1:].mean()) > 0.4
    assert "step_seconds" in SWEEP_COLUMNS and "wall_seconds_per_step" not in SWEEP_COLUMNS


def test_sweep_plot_labels_have_units():
    from granlab.reports import plots
    from granlab.reports.standard import SWEEP_COLUMNS

    assert set(SWEEP_COLUMNS) <= set(plots.SWEEP_LABELS)
    assert plots.SWEEP_LABELS["step_seconds"] == ("wall time a step, median (ms)", 1e3)
    assert plots.key_label("material.fill") == "material.fill (fraction of the container)"
    assert plots.key_label("container.radius") == "container.radius (m)"
    assert plots.key_label("container.angle") == "container.angle (deg)"
    assert plots.key_label("solver.relax") == "solver.relax"
