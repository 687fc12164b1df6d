"""The full exact checks of the species transport: 20 revolutions, the stress scenes, the convergence of the curve.

Slow (``-m slow``); the same checks at small n and short runs are in tests/test_mixing_transport.py.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from granlab.study import load_study
from test_mixing_transport import check_exact, drum, steps, unmixed_core

pytestmark = pytest.mark.slow

STUDIES = Path(__file__).resolve().parent.parent / "studies"


def crossed_and_forced(d):
    """Halves split by y = 0 across the axis: (what crossed the plane, what the solver's fills forced across), both of
    one half's material.  Forced: the sum over the steps of |change of the material at y > 0|, the new fill being
    mirror-symmetric only to the solver's tolerance (studies/mixing_axial.py)."""
    forced = 0.0
    for run, field, k, old, new, before, changed in steps(d):
        if k == 1:
            x, y, z = run.grid.centres()
            Y = np.broadcast_to(y, run.initial_fill.shape).ravel()[field.index]
        upper = Y > 0
        forced += abs(float(new.ravel()[field.index][upper].sum() - old.ravel()[field.index][upper].sum()))
    half = field.volume.sum() / 2
    return (field.volume[0][Y > 0].sum() + field.volume[1][Y < 0].sum()) / half, forced / half


@pytest.mark.parametrize("container", [{"kind": "cylinder", "radius": 0.5, "length": 1.0},
                                       {"kind": "sphere", "radius": 0.5}])
def test_no_axial_transport_for_20_revolutions(container):
    """Nothing crosses the mid-plane but what the solver's fills force across: its new fill is mirror-symmetric
    only to its tolerance, and an exact transport must carry each half's change of material over the plane.
    Measured at n = 24 in 5 revolutions: 1.04 (sphere) and 1.10 (drum) times the forced amount, 4.7e-9 and 2.2e-9
    of a half (reports/mixing_axial; the sphere crossed 6.0e-6 in 20 revolutions when its fills were asymmetric to
    2e-2 of a cell volume).  Allowed: twice the forced amount plus 1e-9, and 2e-5 of a half in all (the rocking axis
    and the bi-axial sequence move 0.56-0.99 of each half across in 5 revolutions)."""
    d = drum(fill=0.5, n=24, spr=60, revolutions=20, species={"kind": "halves", "normal": [0, 1, 0]})
    d["container"] = container
    crossed, forced = crossed_and_forced(d)
    assert crossed < 2 * forced + 1e-9 and crossed < 2e-5, (crossed, forced)


def test_the_biaxial_sequence_mixes_across_the_plane():
    d = drum(fill=0.5, n=24, spr=60, revolutions=5, species={"kind": "halves", "normal": [0, 1, 0]},
             rotation={"kind": "sequence", "segments": [{"axis": [1, 0, 0], "angle": 90.0},
                                                        {"axis": [0, 1, 0], "angle": 90.0}],
                       "steps_per_revolution": 60, "revolutions": 5})
    d["container"] = {"kind": "sphere", "radius": 0.5}
    assert crossed_and_forced(d)[0] > 0.1


def test_unmixed_core_for_20_revolutions():
    c = unmixed_core(0.7, 32, 60, 20)
    assert c["kept"] and c["cells"] > 50 and abs(c["unreached"] - c["core"]) <= c["layer"]


def stress_scenes():
    study = load_study(STUDIES / "stress_smoke.toml")
    out = []
    for scene in study.runs:
        d = copy.deepcopy(scene.config)
        d["species"] = {"kind": "octants"}
        d["solver"] = {"kind": "newton"}
        out.append(pytest.param(d, id=scene.name))
    return out


@pytest.mark.parametrize("d", stress_scenes())
def test_stress_scenes_with_species_are_exact(d):
    from granlab.scene import SceneError
    from granlab.simulation import build_run
    from granlab.scene import scene_from_dict

    try:
        build_run(scene_from_dict(d))
    except SceneError as e:  # the reduced form refuses the scene (walls too thin): species need newton
        pytest.skip(str(e))
    check_exact(d)


def test_the_intensity_curve_converges_with_the_grid():
    from granlab.simulation import run_scene

    curves = {}
    for n in (24, 32, 48):
        d = {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5}, "grid": {"n": n},
             "output": {"every": 600}, "species": {"kind": "octants"},
             "rotation": {"kind": "sequence", "segments": [{"axis": [1, 0, 0], "angle": 90.0},
                                                            {"axis": [0, 1, 0], "angle": 90.0}],
                          "steps_per_revolution": 60, "revolutions": 4}}
        curves[n] = run_scene(d).segregation_intensity.values
    assert np.abs(curves[24] - curves[48]).max() > np.abs(curves[32] - curves[48]).max()
