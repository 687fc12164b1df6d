"""The stress measures (granlab.reports.stress) on known fields, and the stress study's smoke subset in the default suite.

The smoke subset (studies/stress_smoke.toml: 10 scenes at the extremes, tiny grids, alg2)
runs in about 30 s on 2 cores; the full study (studies/stress.toml, 120 scenes, 20 revolutions)
runs outside the suite.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli
from granlab.reports import stress
from test_accuracy import plane_run, scene_of, tilted

STUDIES = Path(__file__).resolve().parent.parent / "studies"


@pytest.mark.parametrize("n", [12, 20])
@pytest.mark.parametrize("angle", [10.0, 35.0, 60.0, 80.0])
def test_surface_inclinations_read_an_exact_plane_within_the_limit(n, angle):
    scene = scene_of("sphere", n=n, spr=12, revolutions=0.25, every=1)
    ds = plane_run(scene, lambda t: tilted(angle, 30.0))
    for i, step in enumerate(ds.frame.values):
        incl = stress.surface_inclinations(ds.fill[i].values, ds.open_fraction.values, ds.up.values[int(step)])
        assert len(incl) > 10
        assert incl.max() - angle < 2.0 < stress.SLOPE_LIMIT_DEG
        assert abs(float(np.median(incl)) - angle) < 1.0


def _plane_fill(container, n, slope_deg, fill, azimuth_deg=30.0):
    """The exact plane of lab inclination ``slope_deg`` holding ``fill`` of ``container``, sampled cell by cell."""
    from granlab.geometry import Grid, open_fraction
    from granlab.scene import scene_from_dict
    from test_accuracy import below

    scene = scene_from_dict({"container": container, "grid": {"n": n}})
    grid = Grid.around(scene.container, n)
    v = np.asarray(open_fraction(scene.container, grid))
    normal = tilted(slope_deg, azimuth_deg)
    lo, hi = -2.0, 2.0
    for _ in range(30):
        c = 0.5 * (lo + hi)
        lo, hi = (c, hi) if below(grid, v, normal, c, sub=3).sum() < fill * v.sum() else (lo, c)
    return below(grid, v, normal, c, sub=5), v


@pytest.mark.parametrize("container", [{"kind": "sphere", "radius": 0.5}, {"kind": "box", "lx": 1, "ly": 1, "lz": 1}])
@pytest.mark.parametrize("fill", [0.1, 0.3, 0.9])
@pytest.mark.parametrize("angle", [3.0, 35.0, 71.6])
def test_surface_inclinations_read_an_exact_plane_near_the_walls_within_the_limit(container, fill, angle):
    # at fills far from one half most of the surface is near a wall
    fill_cells, open_frac = _plane_fill(container, 32, angle, fill)
    incl = stress.surface_inclinations(fill_cells, open_frac, np.array([0.0, 0.0, 1.0]))
    assert len(incl) > 10
    assert incl.max() - angle < 2.0 < stress.SLOPE_LIMIT_DEG


def test_the_wall_margin_keeps_the_smoothing_inside_the_container():
    # the stress study's first run flagged 8 of 12 runs (thin layers, fills 0.9-0.98): with the smoothing's stencil
    # crossing the wall (1 + 1.5 cells from it) an exact plane at fill 0.1 reads too steep by more than the limit
    fill_cells, open_frac = _plane_fill({"kind": "sphere", "radius": 0.5}, 24, 35.0, 0.1)
    up = np.array([0.0, 0.0, 1.0])
    assert stress.surface_inclinations(fill_cells, open_frac, up, wall_margin=1.0).max() - 35.0 > stress.SLOPE_LIMIT_DEG
    assert stress.surface_inclinations(fill_cells, open_frac, up).max() - 35.0 < 2.0


def _steep_static_run(angle=50.0):
    ds = plane_run(scene_of("sphere", n=16, spr=12, revolutions=0.5, every=2), lambda t: tilted(angle))
    ds.attrs.update(solver_warning_steps=0, solver_first_warning="")
    return ds  # moved_volume is 0 at every step: nothing flowed


def test_a_slope_above_gamma_where_nothing_flows_is_a_failure():
    m = stress.measure_run(_steep_static_run(50.0))
    assert m.static_snapshots == 3 and m.slope_cells > 0
    assert m.static_slope_excess_deg == pytest.approx(50.0 - math.degrees(math.atan(0.7)), abs=2.0)
    (why,) = stress.failures(m)
    assert "where nothing flows" in why
    calm = stress.measure_run(_steep_static_run(30.0))
    assert calm.static_slope_excess_deg < 0 and stress.failures(calm) == []


def test_nan_drift_bounds_and_non_convergence_are_failures():
    ds = _steep_static_run(30.0)
    fill = ds.fill.values.copy()
    fill[1, 5, 5, 5] = np.nan
    fill[2] *= 1.001  # the last snapshot holds 0.1 % more material, cells above their open fraction
    ds["fill"] = (ds.fill.dims, fill)
    volume = ds.material_volume.values.copy()
    volume[-1] *= 1.001
    ds["material_volume"] = (("time",), volume)
    converged = ds.solver_converged.values.copy()
    converged[3] = False
    ds["solver_converged"] = (("time",), converged)
    ds.attrs.update(solver_warning_steps=1, solver_first_warning="step 3: did not converge")
    m = stress.measure_run(ds)
    assert m.nonfinite == 1 and m.nonfinite_fields == ["fill"]
    assert m.mass_drift == pytest.approx(1e-3, rel=1e-6)
    assert m.fill_high > 1e-4
    assert m.unconverged_steps == 1
    text = "; ".join(stress.failures(m))
    for fragment in ("1 NaN or infinite", "drifts by 1.00e-03", "fill outside", "did not converge in 1 of 6 steps",
                     "step 3: did not converge"):
        assert fragment in text


@pytest.fixture(scope="module")
def smoke_store(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stress_smoke")
    status, out, err = run_cli(["study", str(STUDIES / "stress_smoke.toml"), "--store", str(folder / "store"), "-q",
                                "--no-report"])
    assert status == 0, err
    return folder / "store"


def test_the_stress_smoke_study_has_no_nan_or_drift(smoke_store, tmp_path):
    status, out, err = run_cli(["stress", str(STUDIES / "stress_smoke.toml"), "--store", str(smoke_store),
                                "--out", str(tmp_path / "report")])
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert summary["generator"] == "granlab stress"
    runs = summary["runs"]
    assert len(runs) == 10 and all(r["status"] == "complete" for r in runs)
    for r in runs:
        m = r["measures"]
        assert m["nonfinite"] == 0, r["name"]
        assert m["mass_drift"] < 1e-12, r["name"]
        assert m["fill_low"] <= stress.BOX_LIMIT and m["fill_high"] <= stress.BOX_LIMIT, r["name"]
        assert m["steps"] > 0 and m["loop_seconds"] > 0 and m["iterations_mean"] >= 0
        assert isinstance(m["unconverged_steps"], int)
    measured = [r for r in runs if r["measures"]["slope_cells"] > 0]
    assert len(measured) >= 3  # the slope measure needs cells > 4.25 from a wall: the two spheres and the pyramid
    assert all(r["measures"]["slope_excess_deg"] < stress.SLOPE_LIMIT_DEG for r in measured)
    counts = summary["counts"]
    assert counts["with_nonfinite"] == 0 and counts["with_mass_drift"] == 0
    assert status == (1 if counts["failed"] else 0)
    assert f"stress: {counts['passed']} of 10 runs pass" in out
    for name in ("index.html", "failures.md"):
        assert (tmp_path / "report" / name).is_file()


def test_a_missing_run_is_listed_as_a_failure_with_its_scene(smoke_store, tmp_path):
    store = tmp_path / "store"
    shutil.copytree(smoke_store, store)
    record = sorted(store.glob("*.json"))[0]
    key = record.stem
    record.unlink()
    (store / f"{key}.nc").unlink()
    status, out, err = run_cli(["stress", str(STUDIES / "stress_smoke.toml"), "--store", str(store),
                                "--out", str(tmp_path / "report")])
    assert status == 1, err
    line = next(line for line in out.splitlines() if line.startswith("FAILED"))
    assert "run not in the store" in line and "solver auto" in line
    text = (tmp_path / "report" / "failures.md").read_text()
    assert key in text and "run not in the store" in text


def test_the_committed_stress_study_covers_the_ranges():
    from granlab.study import load_study

    study = load_study(STUDIES / "stress.toml")
    assert study.report == "stress" and len(study.runs) >= 100
    assert {s.gamma for s in study.runs} >= {0.05, 3.0}
    assert min(s.fill for s in study.runs) == 0.02 and max(s.fill for s in study.runs) == 0.98
    assert min(s.steps_per_revolution for s in study.runs) == 12
    assert max(s.steps_per_revolution for s in study.runs) == 6000
    assert all(s.revolutions == (2 if s.steps_per_revolution == 6000 else 20) for s in study.runs)  # make_stress.py
    kinds = {s.container.kind for s in study.runs}
    assert {"pyramid", "v_blender", "ellipsoid", "box", "cylinder"} <= kinds
    schedules = {s.config["rotation"]["kind"] for s in study.runs}
    assert {"fixed_axis", "wobbled_axis"} <= schedules
    aspect = max(max(b - a for a, b in zip(*s.container.bounds)) / min(b - a for a, b in zip(*s.container.bounds))
                 for s in study.runs)
    assert aspect == pytest.approx(20.0)
    smoke = load_study(STUDIES / "stress_smoke.toml")
    assert len(smoke.runs) == 10 and all(s.solver_kind == "auto" for s in smoke.runs)  # as the full study
