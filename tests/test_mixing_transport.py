"""The species carried by the reduced form's steps (granlab.mixing.column_transport): exact by construction, checked every step.

Tolerances: each species' volume is a sum of ~1e4 cell volumes changed by products and
quotients each exact to half an ulp, so it drifts by round-off, far below 1e-11 of the
material; a cell's species sum to its fill to a few ulp (2e-15 for fills up to 1).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from granlab.scene import scene_from_dict
from granlab.simulation import build_run
from granlab.solvers.reduced.interior_point import QUADRANTS
from granlab.mixing.field import SpeciesField

SUM_TOL = 2e-15  # cell volumes: a cell's species against its fill
DRIFT_TOL = 1e-11  # of the material: a species' volume over the run


def drum(fill=0.6, n=16, spr=40, revolutions=1.0, species=None, rotation=None):
    return {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": fill},
            "grid": {"n": n}, "solver": {"kind": "newton"},
            "rotation": rotation or {"axis": [0, 1, 0], "steps_per_revolution": spr, "revolutions": revolutions},
            "species": species or {"kind": "halves", "normal": [1, 0, 0]}}


def steps(d):
    """Run scene ``d`` by hand: yields (run, field, k, fill before, fill after, volumes before, changed)."""
    scene = scene_from_dict(d)
    run = build_run(scene)
    field = SpeciesField.initial(run.solver, scene.species.pattern, scene.species.count, run.initial_fill, run.grid,
                                 layer=scene.species.layer)
    fill = run.initial_fill.copy()
    for k in range(1, scene.n_steps + 1):
        up = np.asarray(scene.schedule.up(2 * math.pi * k / scene.steps_per_revolution), dtype=float)
        result = run.solver.step(fill, up)
        before = field.volume.copy()
        changed = field.advance(result.fill)
        yield run, field, k, fill, result.fill, before, changed
        fill = result.fill


def check_exact(d):
    """Every step: conservation, bounds, sums, untouched cells bit for bit. Returns (flowing steps, field, run)."""
    flowing = 0
    start = None
    for run, field, k, old, new, before, changed in steps(d):
        idx = field.index
        if start is None:
            start = before.sum(axis=1)
            material = float(start.sum())
        v = field.volume
        f_new = new.ravel()[idx]
        same = old.ravel()[idx] == f_new
        assert np.array_equal(v[:, same], before[:, same]), f"step {k}: a cell whose fill kept changed its species"
        assert v.min() >= 0.0
        assert np.abs(v.sum(axis=0) - f_new).max() <= SUM_TOL, f"step {k}"
        assert np.abs(v.sum(axis=1) - start).max() <= DRIFT_TOL * material, f"step {k}"
        assert (field.unreached >= 0).all() and (field.unreached <= f_new + SUM_TOL).all()
        if changed:
            flowing += 1
            assert field.pooled <= 1e-12 * material
            # the measures recompute only the cells the transport lists: exactly those whose fill changed
            assert np.array_equal(np.unique(field.changed_cells), np.flatnonzero(~same)), f"step {k}"
        else:
            assert np.array_equal(v, before)
    return flowing, field, run


def test_drum_species_are_exact_every_step():
    flowing, field, run = check_exact(drum())
    assert flowing > 20  # the check saw the flow
    c = field.concentration(run.solver.cells.volume * 0 + field.volume.sum(axis=0))
    full = field.volume.sum(axis=0) > 0
    assert np.abs(c[:, full].sum(axis=0) - 1).max() <= 1e-15 and c.min() >= 0 and c.max() <= 1


def test_wobbled_sphere_octants_are_exact_every_step():
    d = {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5}, "grid": {"n": 14},
         "solver": {"kind": "newton"}, "species": {"kind": "octants"},
         "rotation": {"kind": "wobbled_axis", "axis": [0, 1, 0], "beta": 20.0, "ratio": 0.5, "mode": "precess",
                      "steps_per_revolution": 24, "revolutions": 1}}
    flowing, field, run = check_exact(d)
    assert flowing > 10


def test_v_blender_segments_are_exact_every_step():
    d = {"container": {"kind": "v_blender"}, "material": {"fill": 0.4}, "grid": {"n": 20},
         "solver": {"kind": "newton"}, "species": {"kind": "layers", "layers": 3},
         "rotation": {"axis": [1, 0, 0], "steps_per_revolution": 24, "revolutions": 1}}
    flowing, field, run = check_exact(d)
    assert flowing > 5 and run.solver.multi_segment


def test_flux_sign_material_runs_from_a_segment_to_the_neighbour_its_positive_flux_names():
    """``flux[s, q, c] > 0`` moves material from ``s`` to ``nbr[s, QUADRANTS[q][c]]``: each refilled segment's change is
    minus its net outflow, to the solver's mass tolerance (1e-3 cell volumes, and its pocket repair)."""
    seen = 0
    for run, field, k, old, new, before, changed in steps(drum(n=16, spr=24, revolutions=0.5)):
        last = run.solver.last_transport
        if last is None:
            continue
        model, nbr, flux, touched, h = last
        idx = run.solver.cells.index[model.cell]
        change = np.add.reduceat(new.ravel()[idx] - model.fill, model.ptr[:-1])
        out = np.zeros(model.size)
        for q, pair in enumerate(QUADRANTS):
            for c, slot in enumerate(pair):
                t = nbr[:, slot]
                ok = t >= 0
                out[ok] += flux[ok, q, c]
                np.add.at(out, t[ok], -flux[ok, q, c])
        assert np.abs(change[touched] + out[touched]).max() < 2e-2
        assert np.abs(change[touched]).max() > 0.2  # material did move
        seen += 1
    assert seen > 3


def test_a_step_that_moves_nothing_costs_nothing():
    gen = steps(drum(spr=120, revolutions=0.05))
    for run, field, k, old, new, before, changed in gen:  # the first steps turn the material rigidly
        assert run.solver.last_transport is None and not changed
        assert np.array_equal(field.volume, before)


def core_distance(fill: float) -> float:
    """Distance from the axis of the free surface of a circle of radius 1 filled to ``fill`` (> 1/2)."""
    from scipy.optimize import brentq

    # the empty circular segment beyond the chord at distance d has area acos(d) - d sqrt(1 - d^2)
    return brentq(lambda d: (math.acos(d) - d * math.sqrt(1 - d * d)) / math.pi - (1 - fill), 0.0, 1.0)


def unmixed_core(fill, n, spr, revolutions):
    """A drum run's core: {"cells" more than two cells inside the core radius, "kept" (their species unchanged),
    "unreached" volume, "core" = pi d^2 L, "layer" = one cell layer around the core, 2 pi d h L}."""
    d = drum(fill=fill, n=n, spr=spr, revolutions=revolutions, species={"kind": "halves", "normal": [1, 0, 0]})
    first = None
    for run, field, k, old, new, before, changed in steps(d):
        if first is None:
            first = before.copy()
    grid = run.grid
    x, y, z = grid.centres()
    r = np.hypot(np.broadcast_to(x, run.initial_fill.shape), np.broadcast_to(z, run.initial_fill.shape))
    radius = 0.5 * core_distance(fill)
    inside = (r.ravel()[field.index] < radius - 2 * grid.h) & (run.open_frac.ravel()[field.index] == 1)
    length = 1.0
    return {"cells": int(inside.sum()), "kept": bool(np.array_equal(field.volume[:, inside], first[:, inside])),
            "unreached": float(field.unreached.sum()) * grid.h**3, "core": math.pi * radius**2 * length,
            "layer": 2 * math.pi * radius * grid.h * length}


def test_unmixed_core_of_a_drum_filled_more_than_half():
    c = unmixed_core(0.75, 20, 40, 1.5)
    assert c["kept"] and c["cells"] > 20
    assert abs(c["unreached"] - c["core"]) <= c["layer"], c


def test_no_axial_transport_in_a_drum_about_its_axis():
    """Species split by the mid-plane across the axis stay split: what crosses is the solver's own round-off of the
    flux across the plane (its mirror symmetry holds to ~1e-9 cell volumes a pair), below 1e-8 of each half."""
    d = drum(fill=0.5, n=16, spr=40, revolutions=1.5, species={"kind": "halves", "normal": [0, 1, 0]})
    for run, field, k, old, new, before, changed in steps(d):
        pass
    x, y, z = run.grid.centres()
    Y = np.broadcast_to(y, run.initial_fill.shape).ravel()[field.index]
    half = field.volume.sum() / 2
    crossed = field.volume[0][Y > 0].sum() + field.volume[1][Y < 0].sum()
    assert crossed < 1e-8 * half, crossed / half
    assert field.unreached.sum() < 0.5 * half  # the flow did reach the material


def test_the_wobbled_axis_moves_material_along_the_axis():
    d = drum(fill=0.5, n=16, spr=40, revolutions=1.5, species={"kind": "halves", "normal": [0, 1, 0]},
             rotation={"kind": "wobbled_axis", "axis": [0, 1, 0], "beta": 20.0, "ratio": 0.5, "mode": "rock",
                       "steps_per_revolution": 40, "revolutions": 1.5})
    for run, field, k, old, new, before, changed in steps(d):
        pass
    x, y, z = run.grid.centres()
    Y = np.broadcast_to(y, run.initial_fill.shape).ravel()[field.index]
    half = field.volume.sum() / 2
    crossed = field.volume[0][Y > 0].sum() + field.volume[1][Y < 0].sum()
    assert crossed > 1e-2 * half


@pytest.mark.parametrize("index", [0, 6])
def test_stress_smoke_scenes_with_species_are_exact(index):
    """Two of the stress smoke scenes (a sphere about a tilted axis at gamma 0.05; the wobbled pyramid at fill 0.9),
    octants added; all ten in tests/test_mixing_slow.py."""
    import copy
    from pathlib import Path

    from granlab.study import load_study

    study = load_study(Path(__file__).resolve().parent.parent / "studies" / "stress_smoke.toml")
    d = copy.deepcopy(study.runs[index].config)
    d["species"] = {"kind": "octants"}
    d["solver"] = {"kind": "newton"}
    flowing, field, run = check_exact(d)
    assert flowing > 0
