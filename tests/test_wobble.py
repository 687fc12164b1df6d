"""A wobbled axis makes a drum's material flow along its axis (studies/wobble_axial_flow.py measures and plots it)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from granlab.scene import scene_from_dict
from granlab.simulation import build_run
from granlab.surface import surface_normal, tilt_to_axis

AXIS = np.array([0.0, 1.0, 0.0])  # the cylinder's own axis, container frame


def axial_tilts(rotation, n=12, steps_per_revolution=24, revolutions=0.5):
    """(axis elevation psi, surface tilt along the axis tau), degrees, after every step."""
    scene = scene_from_dict({
        "container": {"kind": "cylinder", "radius": 0.5, "length": 1.5}, "grid": {"n": n},
        "rotation": {**rotation, "steps_per_revolution": steps_per_revolution, "revolutions": revolutions},
    })
    run = build_run(scene)
    fill, out = run.initial_fill, []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(1, scene.n_steps + 1):
            t = 2 * math.pi * k / steps_per_revolution
            up = scene.schedule.up(t)
            fill = run.solver.step(fill, up).fill
            elevation = math.degrees(math.asin((scene.schedule.orientation(t) @ AXIS)[2]))
            out.append((elevation, tilt_to_axis(surface_normal(fill, run.open_frac, run.grid, up), AXIS)))
    assert abs(fill.sum() / run.initial_fill.sum() - 1) < 1e-12
    return np.array(out)


def test_a_rocking_axis_tilts_the_surface_along_the_axis_and_a_fixed_one_does_not():
    """The +y end rises by psi = 20 sin(t / 2) degrees over half a revolution: material slides back along the axis."""
    wobbled = axial_tilts({"kind": "wobbled_axis", "mode": "rock", "beta": 20.0, "ratio": 0.5, "towards": [0, 0, 1]})
    fixed = axial_tilts({"kind": "fixed_axis", "axis": [0, 1, 0]})
    psi, tau = wobbled[:, 0], wobbled[:, 1]
    assert psi[-1] == pytest.approx(20.0)
    assert np.all(np.abs(fixed[:, 1]) < 0.5), fixed[:, 1]  # a horizontal drum: the surface contains the axis
    # the surface tilts the way the axis does, by a growing share of it once the material flows (from ~35 deg on)
    flowing = slice(4, None)
    assert np.all(tau[flowing] > 0)
    assert tau[-1] > 0.4 * psi[-1], wobbled
    assert np.all(np.diff(tau[flowing]) > -0.5), tau  # follows the rising axis
