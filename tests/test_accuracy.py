"""The error measure of the work-precision studies (granlab.accuracy) on run datasets with known answers.

The synthetic datasets are real run datasets (granlab.dataset.build_dataset, from a real
scene, grid and open fractions) whose snapshots hold the fill of a chosen plane, cell by
cell by sub-sampling, turned with the container by the scene's own schedule.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from granlab import accuracy
from granlab.dataset import StepRecords, build_dataset
from granlab.geometry import Grid, open_fraction
from granlab.scene import scene_from_dict

REPOSE = math.degrees(math.atan(0.7))


def scene_of(kind="sphere", axis=(0.0, 1.0, 0.0), n=20, spr=24, revolutions=1.25, every=3):
    container = {"kind": kind, "radius": 1.0} | ({"length": 1.0} if kind == "cylinder" else {})
    return scene_from_dict({
        "container": container, "material": {"gamma": 0.7, "fill": 0.5},
        "rotation": {"kind": "fixed_axis", "axis": list(axis), "revolutions": revolutions, "steps_per_revolution": spr},
        "grid": {"n": n}, "solver": {"kind": "alg2"}, "output": {"every": every},
    })


def below(grid, open_frac, normal, offset, sub=5):
    """Fill of the cells below the container-frame plane ``normal . p = offset``: open fraction x sub-sampled fraction."""
    x, y, z = grid.centres()
    frac = np.zeros(grid.shape)
    offs = (np.arange(sub) + 0.5) / sub - 0.5
    for dz in offs:
        for dy in offs:
            for dx in offs:
                p = (x + dx * grid.h) * normal[0] + (y + dy * grid.h) * normal[1] + (z + dz * grid.h) * normal[2]
                frac += p < offset
    return open_frac * frac / sub**3


def plane_run(scene, lab_normal, offset_fn=None, wall=0.01):
    """A run dataset whose every snapshot is the plane of lab ``lab_normal(t)`` through the material of fill 0.5."""
    grid = Grid.around(scene.container, scene.n)
    v = np.asarray(open_fraction(scene.container, grid))
    steps = scene.n_steps
    rec = StepRecords.empty(steps)
    frame_steps = sorted(set(range(0, steps + 1, scene.output_every)) | {steps})
    snaps = []
    for k in range(steps + 1):
        t = 2 * math.pi * k / scene.steps_per_revolution
        R = scene.schedule.orientation(t)
        rec.time[k], rec.orientation[k], rec.up[k] = t, R, R.T @ [0.0, 0.0, 1.0]
        rec.wall_seconds[k] = 0.0 if k == 0 else wall
        n = np.asarray(lab_normal(t), dtype=float)
        c = 0.0 if offset_fn is None else offset_fn(t)
        fill = below(grid, v, R.T @ n, c)  # the container frame's centre is the rotation origin
        rec.material_volume[k] = fill.sum() * grid.h**3
        if k in frame_steps:
            snaps.append(fill)
    ds = build_dataset(scene, grid, v, rec, frame_steps, np.stack(snaps),
                       extra_attrs={"setup_seconds": 0.5, "loop_seconds": wall * steps})
    return ds


def tilted(deg, azimuth_deg=0.0):
    a, b = math.radians(deg), math.radians(azimuth_deg)
    return np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), math.cos(a)])


def test_exact_normal_horizontal_axis_contains_the_axis_and_rises_on_the_lifted_side():
    n = accuracy.exact_normal((0, 1, 0), 0.7)
    assert math.degrees(math.acos(n[2])) == pytest.approx(REPOSE, abs=1e-12)
    assert abs(n[1]) < 1e-12
    # Rot(y, t) carries +x downwards (x -> x cos t - z sin t): the -x side rises, so the surface rises towards -x
    assert n[0] > 0


def test_exact_normal_of_a_tilted_axis_keeps_the_angle_of_repose_and_falls_normal_to_the_axis():
    a = np.array([1.0, 2.0, 1.0]) / math.sqrt(6)
    n = accuracy.exact_normal(a, 0.7)
    mu = math.atan(0.7)
    assert math.acos(n[2]) == pytest.approx(mu, abs=1e-12)
    down = n * math.cos(mu) - [0, 0, 1]
    assert abs(a @ down) < 1e-12
    with pytest.raises(accuracy.AccuracyError, match="out of the horizontal"):
        accuracy.exact_normal((1, 0, 3), 0.7)
    with pytest.raises(accuracy.AccuracyError, match="vertical axis"):
        accuracy.exact_normal((0, 0, 1), 0.7)


@pytest.mark.parametrize("kind, f", [("sphere", 0.3), ("sphere", 0.5), ("cylinder", 0.3), ("cylinder", 0.9)])
def test_exact_offset_holds_the_volume(kind, f):
    plane = accuracy.ExactPlane(kind, 1.0, 1.0, (0.0, 1.0, 0.0), 0.7)
    c = plane.offset(f)
    if kind == "sphere":
        cap = math.pi * (1 + c) ** 2 * (2 - c) / 3
        assert cap / (4 / 3 * math.pi) == pytest.approx(f, abs=1e-12)
    else:
        rng = np.random.default_rng(0)
        pts = rng.uniform(-1, 1, (400_000, 2))
        disc = (pts**2).sum(axis=1) <= 1
        assert np.mean(pts[disc] @ [plane.normal()[0], plane.normal()[2]] < c) == pytest.approx(f, abs=3e-3)
    assert plane.offset(0.5) == pytest.approx(0.0, abs=1e-12)


def test_a_plane_at_a_known_angle_is_measured_within_a_tenth_of_a_degree():
    scene = scene_of("sphere", n=20)
    ds = plane_run(scene, lambda t: tilted(30.0))
    acc = accuracy.measure(ds)
    for snap in acc.snapshots:
        assert snap.inclination_deg == pytest.approx(30.0, abs=0.1)
        assert snap.rms_fit_cells < 0.1  # the level set of exact cell fractions: ~0.06 cell
    assert acc.inclination_error_deg == pytest.approx(REPOSE - 30.0, abs=0.1)


@pytest.mark.parametrize("kind, axis", [("cylinder", (0, 1, 0)), ("sphere", (0, 1, 0)), ("sphere", (1, 2, 1))])
def test_the_exact_plane_measures_no_error(kind, axis):
    scene = scene_of(kind, axis=axis, n=20)
    n = accuracy.exact_normal(np.asarray(axis) / np.linalg.norm(axis), 0.7)
    ds = plane_run(scene, lambda t: n)
    acc = accuracy.measure(ds)
    # the floor of the measure at n = 20: the level set of exact cell fractions (0.14 deg for the tilted axis)
    assert acc.inclination_error_deg < 0.2
    assert acc.normal_error_deg < 0.25
    assert acc.rms_fit_cells < 0.1
    assert acc.rms_exact_cells < 0.1
    assert acc.mass_drift < 1e-3


def test_the_last_revolution_is_measured_and_the_cost_is_per_revolution():
    scene = scene_of("sphere", n=12, spr=24, revolutions=1.25, every=3)
    ds = plane_run(scene, lambda t: tilted(REPOSE), wall=0.01)
    acc = accuracy.measure(ds)
    assert [round(s.time / (2 * math.pi), 4) for s in acc.snapshots] == [0.375, 0.5, 0.625, 0.75, 0.875, 1.0, 1.125,
                                                                         1.25]
    assert acc.seconds_per_revolution == pytest.approx(0.24)  # 24 steps of 10 ms
    assert acc.setup_seconds == 0.5
    short = accuracy.measure(plane_run(scene_of("sphere", n=12, spr=24, revolutions=0.75, every=3),
                                       lambda t: tilted(REPOSE)))
    assert [round(s.time / (2 * math.pi), 4) for s in short.snapshots] == [0.375, 0.5, 0.625, 0.75]


def test_a_turned_plane_shows_in_the_normal_error_and_a_moved_one_moves_the_exact_plane_with_it():
    scene = scene_of("sphere", n=20)
    n = accuracy.exact_normal((0, 1, 0), 0.7)
    h = float(scene.container.bounds[1][0] - scene.container.bounds[0][0]) / scene.n
    shifted = accuracy.measure(plane_run(scene, lambda t: n, offset_fn=lambda t: 0.5 * h))
    assert shifted.inclination_error_deg < 0.1 and shifted.rms_fit_cells < 0.1
    # the exact plane holds the run's own material (here 0.5 cell higher), so it moves with it
    assert shifted.rms_exact_cells < 0.1
    turned = accuracy.measure(plane_run(scene, lambda t: tilted(REPOSE, 10.0)))
    mu = math.radians(REPOSE)
    expected = math.degrees(math.acos(math.cos(mu) ** 2 + math.sin(mu) ** 2 * math.cos(math.radians(10.0))))
    assert turned.inclination_error_deg < 0.1
    assert turned.normal_error_deg == pytest.approx(expected, abs=0.15)
    assert turned.rms_exact_cells > 0.2  # 0.1 rad over a surface ~7 cells in radius


@pytest.mark.parametrize("config, match", [
    ({"container": {"kind": "pyramid"}, "rotation": {"kind": "fixed_axis"}}, "no exact plane"),
    ({"container": {"kind": "sphere"}, "rotation": {"kind": "wobbled_axis"}}, "fixed axis"),
    ({"container": {"kind": "cylinder"}, "rotation": {"kind": "fixed_axis", "axis": [1, 0, 0]}}, "own axis"),
    ({"container": {"kind": "sphere"}, "rotation": {"kind": "fixed_axis", "axis": [0, 0, 1]}}, "vertical"),
])
def test_runs_without_an_exact_plane_are_refused(config, match):
    with pytest.raises(accuracy.AccuracyError, match=match):
        accuracy.exact_plane(config)


def test_a_real_alg2_run_of_the_drum_is_close_to_its_exact_plane():
    """The solver's plane and the exact one agree in sign and place (n = 10, 24 steps a revolution)."""
    from granlab.simulation import run_scene

    scene = scene_from_dict({
        "container": {"kind": "cylinder", "radius": 0.5, "length": 0.5}, "material": {"gamma": 0.7, "fill": 0.5},
        "rotation": {"kind": "fixed_axis", "axis": [0, 1, 0], "revolutions": 1.25, "steps_per_revolution": 24},
        "grid": {"n": 10}, "solver": {"kind": "alg2"}, "output": {"every": 3},
    })
    acc = accuracy.measure(run_scene(scene))
    assert acc.inclination_error_deg < 3.0
    assert acc.normal_error_deg < 3.0
    assert acc.rms_exact_cells < 0.5
    assert acc.mass_drift < 1e-12
    assert acc.seconds_per_revolution > 0
