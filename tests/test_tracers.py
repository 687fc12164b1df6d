"""Tracer particles (granlab.mixing.tracers): seeding, scene errors, dataset variables, visit statistics, export,
report figures."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr

from granlab.dataset import write_dataset
from granlab.mixing import tracers as T
from granlab.scene import SceneError, scene_from_dict
from granlab.simulation import build_run, run_scene

#: a drum turned about its own axis, species core and shell
DRUM = {
    "container": {"kind": "cylinder", "radius": 0.5, "length": 0.5},
    "material": {"fill": 0.4},
    "rotation": {"axis": [0.0, 1.0, 0.0], "revolutions": 0.5, "steps_per_revolution": 24},
    "grid": {"n": 12},
    "solver": {"kind": "newton"},
    "output": {"every": 4},
    "species": {"kind": "core_shell", "radius": 0.3, "axis": [0.0, 1.0, 0.0]},
    "tracers": {"count": 40, "seed": 3},
}

#: a drum turned about the vertical: gravity is fixed in the container frame, so the fill never changes
STILL = {
    "container": {"kind": "cylinder", "radius": 0.5, "length": 0.5},
    "material": {"fill": 0.5},
    "rotation": {"axis": [0.0, 0.0, 1.0], "revolutions": 1, "steps_per_revolution": 20},
    "grid": {"n": 10},
    "solver": {"kind": "newton"},
    "output": {"every": 5},
    "tracers": {"points": [[0.0, 0.0, -0.2], [0.1, 0.0, -0.3]]},
}


def scene(base, **tracers):
    d = {k: dict(v) for k, v in base.items()}
    d["tracers"] = tracers
    return scene_from_dict(d, source="drum.toml")


def seeded(base, **tracers):
    s = scene(base, **tracers)
    run = build_run(s)
    return s, run, T.TracerRun(s, run)


# -- seeding ------------------------------------------------------------------------------


def test_random_tracers_lie_in_the_material_and_repeat_with_their_seed():
    _, run, tr = seeded(DRUM, count=200, seed=5)
    fill_open = run.initial_fill.ravel()[tr.index]
    assert len(tr.cell) == 200 and np.all(fill_open[tr.cell] > 0)
    assert np.all(np.abs(tr.offset) <= 0.5)
    p = tr.position[0]
    assert np.allclose(p, tr.centres[tr.cell] + tr.offset * run.grid.h, rtol=0, atol=1e-15)
    _, _, again = seeded(DRUM, count=200, seed=5)
    _, _, other = seeded(DRUM, count=200, seed=6)
    assert np.array_equal(again.position[0], p) and not np.array_equal(other.position[0], p)


def test_seeding_follows_the_material_volume():
    """Cells drawn in proportion to their weight: each of 4 cells' count within 5 binomial sigmas of its share."""
    weight = np.array([0.0, 1.0, 0.25, 0.75, 2.0])
    spec = T.TracerSpec(count=40_000, seed=1)
    cell, offset = T.seed_random(spec, weight, np.zeros((5, 3)), 1.0)
    counts = np.bincount(cell, minlength=5)
    share = weight / weight.sum()
    sigma = np.sqrt(spec.count * share * (1 - share))
    assert counts[0] == 0 and np.all(np.abs(counts - spec.count * share) <= 5 * sigma + 1e-9)
    assert np.all((offset >= -0.5) & (offset <= 0.5))


def test_tracers_of_one_species_start_in_its_cells():
    s, run, tr = seeded(DRUM, count=60, species="core")
    p = tr.centres[tr.cell]
    radius = np.hypot(p[:, 0], p[:, 2])  # the core is coaxial with the drum (axis y through the origin)
    assert np.all(radius < 0.3)
    assert s.config["tracers"]["species"] == "core"


def test_tracers_in_a_box_start_inside_it():
    box = [[-0.5, -0.25, -0.5], [0.0, 0.25, -0.2]]
    _, _, tr = seeded(DRUM, count=50, within=box)
    p = tr.position[0]
    assert np.all(p >= np.array(box[0])) and np.all(p <= np.array(box[1]))


def test_explicit_points_are_kept_exactly():
    s, run, tr = seeded(STILL, points=[[0.0, 0.0, -0.2], [0.1, 0.05, -0.3]])
    assert np.allclose(tr.position[0], [[0.0, 0.0, -0.2], [0.1, 0.05, -0.3]], rtol=0, atol=1e-14)
    assert s.config["tracers"] == {"points": [[0.0, 0.0, -0.2], [0.1, 0.05, -0.3]]}


# -- errors -------------------------------------------------------------------------------


def one_line_error(base, key, **tracers):
    with pytest.raises(SceneError) as e:
        seeded(base, **tracers)
    message = str(e.value)
    assert e.value.key == key and "\n" not in message and message.startswith(f"drum.toml: {key}: ")
    return message


@pytest.mark.parametrize("tracers, key, words", [
    ({"cout": 10}, "tracers.cout", "did you mean 'count'"),
    ({"count": 0}, "tracers.count", "in [1, 100000]"),
    ({"count": "many"}, "tracers.count", "integer"),
    ({"seed": -1}, "tracers.seed", ">= 0"),
    ({"within": "bed"}, "tracers.within", '"material" or a box'),
    ({"within": [[0, 0, 0], [0, 1, 1]]}, "tracers.within", "x0 < x1"),
    ({"species": "crust"}, "tracers.species", "allowed: core, shell"),
    ({"points": [[0, 0]]}, "tracers.points", "points [x, y, z]"),
    ({"points": [[0, 0, -0.2]], "count": 3}, "tracers.count", "not with tracers.points"),
])
def test_bad_tracer_keys_are_one_line_naming_the_key(tracers, key, words):
    assert words in one_line_error(DRUM, key, **tracers)


def test_species_tracers_need_a_species_section():
    base = {k: v for k, v in DRUM.items() if k != "species"}
    assert "no [species]" in one_line_error(base, "tracers.species", species="core")


@pytest.mark.parametrize("point, why", [([0.0, 0.0, 0.45], "no material"), ([0.0, 0.0, 0.9], "outside the grid")])
def test_a_point_outside_the_material_is_one_line(point, why):
    message = one_line_error(STILL, "tracers.points", points=[[0.0, 0.0, -0.2], point])
    assert "point 1" in message and "outside the material" in message and why in message


def test_an_override_reaches_the_tracers():
    d = {k: dict(v) for k, v in DRUM.items()}
    s = scene_from_dict(d, overrides=["tracers.count=7"])
    assert s.tracers.count == 7 and s.config["tracers"]["count"] == 7


def test_a_scene_without_tracers_hashes_as_before():
    d = {k: dict(v) for k, v in DRUM.items() if k != "tracers"}
    s = scene_from_dict(d)
    assert s.tracers is None and "tracers" not in s.config


# -- surface ------------------------------------------------------------------------------


def test_at_surface_against_a_plain_python_reference():
    rng = np.random.default_rng(4)
    shape = (5, 4, 6)
    open_frac = np.where(rng.uniform(size=shape) < 0.85, 1.0, 0.0)
    open_frac[rng.uniform(size=shape) < 0.1] = 0.4
    fill = np.where(rng.uniform(size=shape) < 0.5, open_frac, rng.uniform(size=shape) * open_frac)
    fill[rng.uniform(size=shape) < 0.1] = 0.0
    flat = np.arange(fill.size)
    for up in ([0.0, 0.0, 1.0], [0.6, 0.0, -0.8], [-0.5, 0.5, 0.7071]):
        got = T.at_surface(fill, open_frac, flat, up)
        want = []
        for n in flat:
            k, j, i = np.unravel_index(n, shape)
            f, o = fill[k, j, i], open_frac[k, j, i]
            hit = 0 < f < o - T.FULL_TOLERANCE
            for axis, comp in ((2, 0), (1, 1), (0, 2)):
                if up[comp] == 0:
                    continue
                m = [k, j, i]
                m[axis] += int(np.sign(up[comp]))
                if 0 <= m[axis] < shape[axis]:
                    fa, oa = fill[tuple(m)], open_frac[tuple(m)]
                    hit |= f > 0 and oa > 0 and fa < oa - T.FULL_TOLERANCE
            want.append(hit)
        assert np.array_equal(got, np.array(want)), up


def test_return_intervals_of_a_scripted_series():
    s = np.zeros((13, 3), dtype=bool)
    s[[0, 1, 4, 5, 9], 0] = True  # visits start at 4 and 9 (the one at step 0 is not a start): one interval, 5 steps
    s[[2, 6, 10, 12], 1] = True  # starts 2, 6, 10, 12: intervals 4, 4, 2
    intervals, counts = T.return_intervals(s, steps_per_revolution=4)
    assert counts.tolist() == [1, 3, 0]
    assert intervals.tolist() == [1.25, 1.0, 1.0, 0.5]
    assert T.time_fraction(s).tolist() == pytest.approx([4 / 12, 4 / 12, 0.0])


class ScriptedMotion:
    """Tracer 0 to a surface cell at the given steps and back to a deep cell after; tracer 1 never moves."""

    def __init__(self, surface_cell, deep_cell, surface_steps):
        self.surface_cell, self.deep_cell = surface_cell, deep_cell
        self.surface_steps = set(surface_steps)
        self.k = 0

    def move(self, cell, offset, fill, up=None):
        self.k += 1
        moved = np.zeros(len(cell), dtype=bool)
        target = self.surface_cell if self.k in self.surface_steps else self.deep_cell
        if cell[0] != target:
            cell[0] = target
            offset[0] = 0.0
            moved[0] = True
        return moved


def test_visit_statistics_of_a_scripted_motion(monkeypatch):
    """A still fill, tracer 0 sent to the surface at steps 3-4, 9 and 15-17: visits start at 3, 9, 15."""
    s = scene_from_dict({k: dict(v) for k, v in STILL.items()}, source="still.toml")
    run = build_run(s)
    from granlab.mixing.field import transport_for

    index = transport_for(run.solver).index
    fill = run.initial_fill
    surface = T.at_surface(fill, run.open_frac, index, [0.0, 0.0, 1.0])
    deep = (fill.ravel()[index] > 0) & ~surface
    surface_cell, deep_cell = int(np.flatnonzero(surface)[0]), int(np.flatnonzero(deep)[0])
    steps = [3, 4, 9, 15, 16, 17]
    monkeypatch.setattr(T, "tracer_motion", lambda run: ScriptedMotion(surface_cell, deep_cell, steps))
    ds = run_scene(s)
    assert np.array_equal(ds.fill.values[-1], ds.fill.values[0])  # the fill did not change: the flags are the script's
    at = ds.tracer_at_surface.values
    assert np.flatnonzero(at[1:, 0]).tolist() == [k - 1 for k in steps]
    assert ds.surface_visits.values[0] == 3 and ds.surface_return_count.values.tolist()[0] == 2
    assert ds.surface_return_interval.values[:2].tolist() == pytest.approx([6 / 20, 6 / 20])
    assert ds.surface_fraction.values[0] == pytest.approx(len(steps) / 20)
    in_layer = np.flatnonzero(ds.tracer_in_layer.values[:, 0]).tolist()
    assert in_layer == [1, 3, 5, 9, 10, 15, 18]  # each step that changed tracer 0's cell
    assert not ds.tracer_in_layer.values[:, 1].any() and ds.layer_fraction.values[0] == pytest.approx(7 / 20)
    p0 = T.open_cell_centres(run.grid, index[[surface_cell]])[0]
    assert np.allclose(ds.tracer_position.values[3, 0], p0, rtol=0, atol=1e-15)
    assert np.allclose(ds.tracer_position.values[:, 1], ds.tracer_position.values[0, 1], rtol=0, atol=0)


def test_a_run_without_return_intervals_writes_and_reads(tmp_path):
    """Tracers at rest below a still surface never start a visit: zero intervals, a dimension of length 0."""
    ds = run_scene({k: dict(v) for k, v in STILL.items()})
    assert ds.sizes["surface_return"] == 0 and ds.surface_return_count.values.tolist() == [0, 0]
    with xr.open_dataset(write_dataset(ds, tmp_path / "still.nc")) as back:
        assert back.sizes["surface_return"] == 0 and back.surface_visits.values.tolist() == [0, 0]


def test_the_memory_estimate_counts_the_tracers():
    from granlab.study import BYTES_PER_TRACER_STEP, estimated_bytes

    few, many = scene(DRUM, count=10), scene(DRUM, count=1010)
    assert estimated_bytes(many) - estimated_bytes(few) == 1000 * (few.n_steps + 1) * BYTES_PER_TRACER_STEP


def test_the_layer_moves_only_the_tracers_it_carries(drum_run):
    """With the stratified layer's motion: a tracer the step's layer did not carry keeps its container-frame
    position bit for bit (the material at rest turns with the container); some are carried in half a
    revolution of a drum; and at every snapshot each tracer lies in a cell that holds material."""
    ds = drum_run
    p = ds.tracer_position.values
    carried = ds.tracer_in_layer.values
    still = ~carried[1:]
    assert np.array_equal(p[1:][still], p[:-1][still])
    assert carried.any() and float(ds.layer_fraction.max()) > 0
    assert np.all(np.any(p[1:][carried[1:]] != p[:-1][carried[1:]], axis=-1))  # every carried tracer changed place
    grid_origin, h = np.asarray(ds.attrs["grid_origin"]), float(ds.attrs["grid_h"])
    for f, step in enumerate(ds.frame.values):
        i, j, k = np.floor((p[step] - grid_origin) / h).astype(int).T
        assert np.all(ds.fill.values[f][k, j, i] > 0), step


def test_tracers_ride_the_species_layer_as_they_ride_their_own(drum_run):
    """With ``[species]`` the tracers ride the species' field (one layer a step, not two); without, a field of one
    species of their own.  Both have the same markers' geometry and strata volumes, so the paths are the same."""
    alone = run_scene({k: dict(v) for k, v in DRUM.items() if k != "species"})
    np.testing.assert_allclose(drum_run.tracer_position.values, alone.tracer_position.values, rtol=0, atol=1e-12)
    assert np.array_equal(drum_run.tracer_in_layer.values, alone.tracer_in_layer.values)


# -- the dataset --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def drum_run():
    return run_scene({k: dict(v) for k, v in DRUM.items()})


def test_dataset_has_the_tracer_variables(drum_run, tmp_path):
    ds = drum_run
    steps = 12
    p = ds.tracer_position
    assert p.dims == ("time", "tracer", "component") and p.shape == (steps + 1, 40, 3)
    assert p.attrs["units"] == "m" and "container frame" in p.attrs["long_name"]
    for name in ("tracer_at_surface", "tracer_in_layer"):
        v = ds[name]
        assert v.dims == ("time", "tracer") and v.dtype == bool
        assert list(v.attrs["flag_values"]) == [0, 1] and len(v.attrs["flag_meanings"].split()) == 2
    for name in ("surface_fraction", "layer_fraction", "surface_visits", "surface_return_count"):
        assert ds[name].dims == ("tracer",) and "long_name" in ds[name].attrs
    assert ds.surface_return_interval.attrs["units"] == "revolution"
    assert ds.surface_return_count.attrs["sample_dimension"] == "surface_return"
    assert int(ds.surface_return_count.sum()) == ds.sizes["surface_return"]
    assert json.loads(ds.attrs["tracers_config"]) == {"count": 40, "seed": 3, "within": "material"}
    assert np.all((ds.surface_fraction >= 0) & (ds.surface_fraction <= 1))
    path = write_dataset(ds, tmp_path / "run.nc")
    with xr.open_dataset(path) as back:
        assert np.array_equal(back.tracer_position.values, p.values)
        assert np.array_equal(back.tracer_at_surface.values, ds.tracer_at_surface.values)
        assert back.tracer_position.encoding["zlib"]


def test_tracer_dataset_passes_the_cf_checker(drum_run, tmp_path):
    from test_cf import NAME_HEURISTIC, check, findings

    path = write_dataset(drum_run, tmp_path / "run.nc")
    unexpected = [f for f in findings(check(path, tmp_path)) if not f.endswith(NAME_HEURISTIC)]
    assert unexpected == []


# -- export and report --------------------------------------------------------------------


@pytest.mark.parametrize("frame", ["lab", "container"])
def test_export_writes_the_tracers_as_points(drum_run, tmp_path, frame):
    import pyvista

    from granlab import diagnostics as D
    from granlab.export import export_vtk

    ds = drum_run
    pvd = export_vtk(ds, tmp_path, stem="drum", frame=frame)
    assert pvd.read_text().count('name="tracers"') == ds.sizes["frame"]
    orientations = D.frame_orientations(ds)
    for i in (0, ds.sizes["frame"] - 1):
        cloud = pyvista.read(tmp_path / f"drum_tracers_{i:04d}.vtp")
        step = int(ds.frame.values[i])
        p = ds.tracer_position.values[step]
        want = D.to_lab(p, orientations[i], D.rotation_origin(ds)) if frame == "lab" else p
        assert cloud.n_points == cloud.n_verts == 40
        assert np.allclose(cloud.points, want, rtol=0, atol=1e-6)  # VTK's points are float32
        assert cloud.point_data["tracer"].tolist() == list(range(40))
        assert np.array_equal(cloud.point_data["at_surface"], ds.tracer_at_surface.values[step].astype(np.int8))


@pytest.mark.parametrize("frame", ["lab", "container"])
def test_export_writes_every_step_of_the_paths(drum_run, tmp_path, frame):
    import pyvista

    from granlab import diagnostics as D
    from granlab.export import export_vtk

    ds = drum_run
    export_vtk(ds, tmp_path, stem="drum", frame=frame)
    paths = pyvista.read(tmp_path / "drum_tracer_paths.vtp")
    steps = ds.sizes["time"]
    assert paths.n_lines == 40 and paths.n_points == 40 * steps
    tracer = 7
    mine = paths.point_data["tracer"] == tracer
    p = ds.tracer_position.values[:, tracer]
    R = ds.orientation.values
    want = np.array([D.to_lab(p[k][None], R[k], D.rotation_origin(ds))[0] for k in range(steps)]) if frame == "lab" \
        else p
    assert np.allclose(np.asarray(paths.points)[mine], want, rtol=0, atol=1e-6)  # VTK's points are float32
    assert np.allclose(paths.point_data["time"][mine], ds.time.values, rtol=0, atol=1e-12)
    assert np.array_equal(paths.point_data["at_surface"][mine], ds.tracer_at_surface.values[:, tracer].astype(np.int8))


def test_return_histogram_bins_hold_whole_steps():
    from granlab.reports.mixing import step_bins

    intervals = np.array([5, 5, 7, 12]) / 24
    edges = step_bins(intervals, 24)
    counts, _ = np.histogram(intervals, edges)
    assert np.allclose(np.diff(edges), 1 / 24) and counts.tolist() == [2, 0, 1, 0, 0, 0, 0, 1]
    wide = step_bins(np.arange(1, 200) / 24, 24, most=50)
    assert len(wide) - 1 <= 50 and np.allclose(np.diff(wide), 4 / 24)
    assert np.histogram(np.arange(1, 200) / 24, wide)[0].sum() == 199


def test_report_draws_the_tracer_figures(drum_run, tmp_path):
    from granlab.reports.mixing import report_run_tracers, tracers_html

    out = report_run_tracers(drum_run, tmp_path)
    for key in ("paths", "returns"):
        assert (tmp_path / out["files"][key]).stat().st_size > 5000
    assert out["tracers"] == 40 and out["return_intervals"] == int(drum_run.sizes["surface_return"])
    html = "".join(tracers_html({"dir": "run-00", "tracers": out}))
    assert "tracer_paths.png" in html and "surface_returns.png" in html
    assert report_run_tracers(drum_run.drop_vars([v for v in drum_run.data_vars if "tracer" in v
                                                   or "surface_" in v or v == "layer_fraction"]), tmp_path) == {}


def test_a_study_report_carries_the_tracers(tmp_path):
    """The standard report of a study with [tracers] (no images): the numbers in summary.json, the figures on the page."""
    from granlab.reports.standard import write_report
    from granlab.runner import run_study
    from granlab.store import Store
    from granlab.study import load_study

    path = tmp_path / "tracer_study.toml"
    path.write_text(STUDY)
    study = load_study(path)
    store = Store(tmp_path / "store")
    assert not run_study(study, store).failed
    out = write_report(study, store, out_dir=tmp_path / "report", images=False, view3d=False)
    summary = json.loads((out / "summary.json").read_text())
    page = (out / "index.html").read_text()
    for run in summary["runs"]:
        t = run["tracers"]
        assert t["tracers"] == 12 and 0 <= t["mean_surface_fraction"] <= 1
        for key in ("paths", "returns"):
            assert (out / run["dir"] / t["files"][key]).stat().st_size > 5000
            assert f'{run["dir"]}/{t["files"][key]}' in page


STUDY = """
[study]
name = "tracer_study"
description = "a drum with tracers, two seeds"

[container]
kind = "cylinder"
radius = 0.5
length = 0.5

[rotation]
axis = [0.0, 1.0, 0.0]
revolutions = 0.5
steps_per_revolution = 12

[grid]
n = 8

[solver]
kind = "newton"

[tracers]
count = 12

[sweep]
"tracers.seed" = [0, 1]
"""
