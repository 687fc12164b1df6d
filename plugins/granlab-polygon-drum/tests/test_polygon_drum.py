"""The plugin's own tests: granlab's checks for a new shape, the registration, and a scene that runs."""

import math

import pytest

from granlab.scene import scene_from_dict
from granlab.testing import check_container, check_registered, mirror, rotation_symmetry

from granlab_polygon_drum import PolygonDrum


@pytest.mark.parametrize("sides", [3, 4, 6, 7])
def test_the_shape_passes_granlabs_checks(sides):
    drum = PolygonDrum(sides=sides, radius=0.5, length=0.4)
    symmetries = [mirror("y"), mirror("z"), rotation_symmetry((0, 1, 0), 360 / sides)]
    check_container(drum, symmetries=symmetries)


def test_many_sides_approach_a_cylinder():
    assert PolygonDrum(sides=720, radius=1.0, length=1.0).volume == pytest.approx(math.pi, rel=1e-4)


def test_registered_through_the_entry_point():
    check_registered("polygon_drum", package="granlab-polygon-drum")


def test_scene_keys_are_checked_from_the_declared_parameters():
    from granlab.scene import SceneError

    scene = scene_from_dict({"container": {"kind": "polygon_drum", "sides": 5}})
    assert scene.config["container"] == {"kind": "polygon_drum", "sides": 5, "radius": 0.5, "length": 0.5}
    with pytest.raises(SceneError, match=r"container.sides: must be an integer >= 3, got 2"):
        scene_from_dict({"container": {"kind": "polygon_drum", "sides": 2}})
    with pytest.raises(SceneError, match=r"container.side: unknown key; did you mean 'sides'"):
        scene_from_dict({"container": {"kind": "polygon_drum", "side": 4}})
