"""The plugin's own tests: granlab's checker for each kind, the registrations, and a scene that uses all three scene kinds."""

import csv

import numpy as np
import pytest

from granlab.mixing.patterns import PatternError
from granlab.scene import SceneError, scene_from_dict
from granlab.schedules import ScheduleError
from granlab.simulation import run_scene
from granlab.testing import check_registered, check_report, check_schedule, check_solver, check_species_pattern

from granlab_example_kinds.pour import PourSolver
from granlab_example_kinds.rocking import Rocking
from granlab_example_kinds.stripes import Stripes


@pytest.mark.parametrize("amplitude", [10.0, 90.0, 180.0])
def test_rocking_passes_the_schedule_check(amplitude):
    check_schedule(Rocking(axis=(1.0, 1.0, 0.0), amplitude=amplitude))


def test_rocking_refuses_a_zero_axis():
    with pytest.raises(ScheduleError, match="rotation.axis must not be the zero vector"):
        Rocking(axis=(0.0, 0.0, 0.0))


@pytest.mark.parametrize("relax", [1.0, 0.3])
def test_pour_passes_the_solver_check(relax):
    check_solver(PourSolver, {"relax": relax})


@pytest.mark.parametrize("stripes", [2, 3, 8])
def test_stripes_pass_the_pattern_check(stripes):
    check_species_pattern(Stripes(width=1.0 / stripes, stripes=stripes), every_species=True)


def test_stripes_refuse_a_zero_normal():
    with pytest.raises(PatternError, match="species.normal must not be the zero vector"):
        Stripes(normal=(0.0, 0.0, 0.0))


def test_each_kind_is_registered_through_the_entry_point():
    for category, name in (("schedule", "rocking"), ("solver", "pour"), ("species_pattern", "stripes"),
                           ("report", "inclinations")):
        check_registered(name, package="granlab-example-kinds", category=category)


def test_the_inclinations_report_passes_the_report_check(tmp_path):
    outcome = check_report("inclinations", tmp_path, wall_margin=1.0)
    with open(outcome.folder / "inclinations.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {row["run"] for row in rows} == {"report_check_1", "report_check_2"}
    assert len(rows) == 2 * 4  # two runs, 6 steps, a snapshot every 2 and the initial one
    assert all(0.0 <= float(row["inclination_deg"]) <= 90.0 for row in rows)


def test_scenes_with_the_three_run_and_are_checked_from_the_declarations():
    scene = {"container": {"kind": "box", "lx": 1.0, "ly": 1.0, "lz": 1.0}, "grid": {"n": 8},
             "rotation": {"kind": "rocking", "amplitude": 60.0, "steps_per_revolution": 12, "revolutions": 0.5},
             "solver": {"kind": "pour"}}
    volume = run_scene(scene).material_volume.values
    np.testing.assert_allclose(volume, volume[0], rtol=1e-12)  # pour conserves the material to round-off
    # species move with the built-in solvers only (granlab.mixing): stripes in a drum turned by newton
    ds = run_scene({**scene, "solver": {"kind": "newton"}, "species": {"kind": "stripes", "width": 0.5}})
    assert list(ds.species.values) == ["stripe0", "stripe1"]
    with pytest.raises(SceneError, match=r"rotation.amplitude: must be a number in \(0, 180\]"):
        scene_from_dict({**scene, "rotation": {"kind": "rocking", "amplitude": 200.0}})
    with pytest.raises(SceneError, match="solver.relax"):
        scene_from_dict({**scene, "solver": {"kind": "pour", "relax": 0.0}})
