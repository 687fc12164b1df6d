"""Industrial blenders: V (twin shell), double cone, bin (tote); volumes, shapes, both solvers, newton against alg2."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from granlab.containers import BinBlender, Cone, ContainerError, DoubleCone, VBlender
from granlab.scene import SceneError, scene_from_dict
from granlab.simulation import build_run, run_scene
from granlab.testing import agreement, check_container, mirror, rotation_symmetry

BLENDERS = {
    "v_blender": (VBlender(), [mirror("x"), mirror("y")]),
    "v_blender_wide": (VBlender(radius=0.3, length=0.8, angle=100.0), [mirror("x"), mirror("y")]),
    "double_cone": (DoubleCone(), [mirror("x"), mirror("y"), mirror("z"), rotation_symmetry((0, 0, 1), 37.0)]),
    "double_cone_pointed": (DoubleCone(radius=0.5, cylinder_length=0.0, cone_height=0.5, end_radius=0.0),
                            [mirror("z"), rotation_symmetry((0, 0, 1), 90.0)]),
    "bin_blender": (BinBlender(), [mirror("x"), mirror("y"), rotation_symmetry((0, 0, 1), 90.0)]),
    "bin_blender_oblong": (BinBlender(lx=1.2, ly=0.8, box_height=0.5, hopper_height=0.4, outlet=0.3),
                           [mirror("x"), mirror("y")]),
}


@pytest.mark.parametrize("name", sorted(BLENDERS))
def test_volume_within_half_a_percent_at_n60_and_the_container_checks(name):
    container, symmetries = BLENDERS[name]
    result = check_container(container, symmetries=symmetries, n=60, rtol=0.005)
    assert abs(result.grid_error) < 0.005


def test_exact_volumes_against_simpler_shapes():
    # two cones base to base; a frustum is a cone less its tip
    assert DoubleCone(0.5, 0.0, 0.5, 0.0).volume == pytest.approx(2 * Cone(0.5, 0.5).volume)
    tip = Cone(0.1, 0.1).volume  # the tip of a cone of radius 0.5 and height 0.5, cut at radius 0.1
    assert DoubleCone(0.5, 0.2, 0.4, 0.1).volume == pytest.approx(
        math.pi * 0.25 * 0.2 + 2 * (Cone(0.5, 0.5).volume - tip))
    assert BinBlender(1.0, 1.0, 0.6, 0.5, 1.0).volume == pytest.approx(1.1)  # no taper: a box
    assert BinBlender(1.0, 1.0, 1e-9, 0.5, 1e-9).volume == pytest.approx(1 / 6, rel=1e-6)  # a pyramid upside down
    v = VBlender(0.25, 1.0, 80.0)
    assert v.volume == pytest.approx(2 * math.pi * 0.25**2 * 1.0)


def test_the_v_is_not_convex_and_the_others_are():
    v = VBlender()
    assert not v.convex and DoubleCone().convex and BinBlender().convex
    # each arm is convex, but a line across the notch meets the V twice (a vertical one, once the V lies on its side)
    s = np.linspace(-1.0, 1.0, 4001)
    for height, crossings in ((0.2, 2), (0.7, 4)):
        inside = v.inside(s, np.zeros_like(s), np.full_like(s, height)).astype(int)
        assert np.count_nonzero(np.diff(inside)) == crossings, height
    lo, hi = v.bounds
    assert lo[2] == pytest.approx(-0.25 / math.sin(math.radians(40.0)))  # the bottom of the mitre
    assert v.inside(np.array([0.0]), np.array([0.0]), np.array([lo[2] + 1e-9]))[0]


@pytest.mark.parametrize("container, key, message", [
    ({"kind": "v_blender", "radius": 0.5, "length": 0.4}, "container.length", "must exceed radius / tan(angle / 2)"),
    ({"kind": "v_blender", "angle": 180}, "container.angle", "must be a number in (0, 180), got 180"),
    ({"kind": "double_cone", "end_radius": 0.6}, "container.end_radius", "must be below radius (0.5)"),
    ({"kind": "double_cone", "cylinder_length": -0.1}, "container.cylinder_length", "must be a number >= 0"),
    ({"kind": "bin_blender", "outlet": 1.5}, "container.outlet", "must be at most min(lx, ly) = 1"),
    ({"kind": "bin_blender", "hoper_height": 0.3}, "container.hoper_height", "did you mean 'hopper_height'?"),
])
def test_bad_blender_parameters_name_the_key(container, key, message):
    with pytest.raises(SceneError) as info:
        scene_from_dict({"container": container})
    assert info.value.key == key and message in str(info.value), str(info.value)
    if container["kind"] == "double_cone" and "end_radius" in container:
        with pytest.raises(ContainerError, match="end_radius must be below radius"):
            DoubleCone(end_radius=0.6)


def blender_scene(kind, solver, n=12, steps_per_revolution=12, revolutions=0.25, axis=(0, 1, 0), every=1):
    return scene_from_dict({
        "container": {"kind": kind}, "grid": {"n": n}, "solver": {"kind": solver}, "output": {"every": every},
        "rotation": {"axis": list(axis), "steps_per_revolution": steps_per_revolution, "revolutions": revolutions},
    })


@pytest.mark.parametrize("solver", ["alg2", "newton"])
@pytest.mark.parametrize("kind, axis", [("v_blender", (0, 1, 0)), ("double_cone", (1, 0, 0)),
                                        ("bin_blender", (1, 1, 0))])
def test_every_blender_runs_with_both_solvers(kind, axis, solver):
    n = 16 if kind == "v_blender" else 12
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a step that stops short is counted in the dataset, not failed here
        ds = run_scene(blender_scene(kind, solver, n=n, steps_per_revolution=24, revolutions=0.25, axis=axis))
    volume = ds.material_volume.values
    assert abs(volume[-1] / volume[0] - 1) < 1e-12
    assert np.all(ds.fill.values >= -1e-15) and np.all(ds.fill.values <= ds.open_fraction.values + 1e-12)
    assert float(ds.moved_volume.sum()) > 0  # a quarter revolution makes it flow


def test_newton_and_alg2_agree_on_a_v_blender():
    """At every snapshot: sum |fill_newton - fill_alg2| <= 2 % of the material, surfaces within 1 cell inside the V.

    n = 24, 48 steps a revolution, half a revolution: the flow starts, and most of the
    material slides from one arm into the other and back.
    """
    fills = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for solver in ("newton", "alg2"):
            fills[solver] = run_scene(blender_scene("v_blender", solver, n=24, steps_per_revolution=48,
                                                    revolutions=0.5)).fill.values
    run = build_run(blender_scene("v_blender", "alg2", n=24))
    result = agreement(fills["newton"], fills["alg2"], run.open_frac, run.grid, min_wall_distance=1.0)
    assert result.max_fill_difference <= 0.02, result
    assert result.max_surface_distance <= 1.0, result
