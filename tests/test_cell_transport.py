"""The species carried by alg2's steps (granlab.mixing.cell_transport): exact by construction, checked every step.

The tolerances are those of tests/test_mixing_transport.py (``check_exact``): a species'
volume drifts by round-off (below 1e-11 of the material), a cell's species sum to its fill
to a few ulp, what goes through the pool is round-off or the box repair's exchange
between parts of the band the faces do not connect (below 1e-12 of the material).
"""

from __future__ import annotations

import warnings
from collections import defaultdict

import numpy as np
import pytest
from types import SimpleNamespace

from granlab.mixing.cell_transport import CellTransport, carry_cells, face_flows, face_flows_numpy
from granlab.scene import scene_from_dict
from granlab.simulation import build_run
from granlab.mixing.column_transport import ColumnTransport, balanced_flows, downhill_order
from granlab.mixing.field import SpeciesError, SpeciesField, transport_for
from test_mixing_transport import check_exact, drum, steps


def alg2(d):
    return {**d, "solver": {"kind": "alg2"}}


def flowing_step(d, skip=1):
    """The ``skip``-th step of scene ``d`` that moved material: (run, field, old fill, new fill, volumes before)."""
    for run, field, k, old, new, before, changed in steps(d):
        if changed:
            skip -= 1
            if skip == 0:
                return run, field, old, new, before
    raise AssertionError("no step moved material")


def alg2_scene(kind, n, revolutions):
    """The alg2 scenes of the exactness checks: a drum (halves), a sphere about a tilted axis (octants), a pyramid
    about a diagonal of its base (3 layers)."""
    if kind == "drum":
        return alg2(drum(fill=0.5, n=n, spr=40, revolutions=revolutions))
    container = {"sphere": {"kind": "sphere", "radius": 0.5}, "pyramid": {"kind": "pyramid", "base": 1.0, "height": 1.0}}
    species = {"sphere": {"kind": "octants"}, "pyramid": {"kind": "layers", "layers": 3}}
    axis = {"sphere": [1, 2, 1], "pyramid": [1, 1, 0]}
    return {"container": container[kind], "material": {"fill": {"sphere": 0.5, "pyramid": 0.3}[kind]}, "grid": {"n": n},
            "solver": {"kind": "alg2"}, "species": species[kind],
            "rotation": {"axis": axis[kind], "steps_per_revolution": 24, "revolutions": revolutions}}


@pytest.mark.parametrize("kind, flowing", [("drum", 10), ("sphere", 5), ("pyramid", 3)])
def test_alg2_species_are_exact_every_step(kind, flowing):
    seen, field, run = check_exact(alg2_scene(kind, 12, 0.5))
    assert seen >= flowing  # the check saw the flow
    assert isinstance(field.transport, CellTransport)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["drum", "sphere", "pyramid"])
def test_alg2_species_are_exact_every_step_for_a_revolution(kind):
    seen, field, run = check_exact(alg2_scene(kind, 16, 1.0))
    assert seen > 10


def test_a_rigid_alg2_step_reports_nothing_and_costs_nothing():
    rigid = 0
    for run, field, k, old, new, before, changed in steps(alg2(drum(fill=0.5, n=12, spr=40, revolutions=0.1))):
        if run.solver.last_transport is None:
            rigid += 1
            assert not changed and np.array_equal(field.volume, before) and np.array_equal(old, new)
    assert rigid >= 2  # the first steps turn the settled material rigidly


def test_face_flows_match_the_numpy_version_and_the_solvers_divergence():
    run, field, old, new, before = flowing_step(alg2(drum(fill=0.5, n=12, spr=40, revolutions=0.3)), skip=2)
    cells, forward, F, signs, c, height = run.solver.last_transport
    fast = face_flows(F, forward, signs)
    slow = face_flows_numpy(F, forward, signs)
    assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1])
    scale = float(np.abs(F).max())
    assert np.abs(fast[2] - slow[2]).max() <= 1e-14 * scale and np.abs(fast[3] - slow[3]).max() <= 1e-14 * scale
    # flow > 0 runs from a to b: each band cell's change is minus its net outflow, up to the box repair (10 tol_primal)
    a, b, flow, size = fast
    S = cells.size
    outflow = np.bincount(a, flow, minlength=S) - np.bincount(b, flow, minlength=S)
    change = new.ravel()[cells] - c
    assert np.abs(change + outflow).max() <= 10 * run.solver.options.tol_primal
    assert np.abs(change).max() > 0.3  # material did move


def reference_carry(local, old, new_open, a, b, flow, order, volume):
    """The module's rule cell by cell in plain Python: erosion at the start composition, transit mixed, laid, passed on."""
    count = volume.shape[0]
    out = defaultdict(list)
    for e in range(a.size):
        if flow[e] != 0.0:
            u, v = (a[e], b[e]) if flow[e] > 0 else (b[e], a[e])
            out[u].append((v, abs(flow[e])))
    transit = defaultdict(lambda: np.zeros(count))
    result = volume.copy()
    for s in order:
        j, f = local[s], old[s]
        g = new_open[j]
        mix = transit[s] + (volume[:, j] * (f - g) / f if g < f else 0.0)
        total = mix.sum()
        lay = max(g - f, 0.0)
        laid = mix * min(lay / total, 1.0) if total > 0 else np.zeros(count)
        rest = mix - laid
        weights = sum(w for _, w in out[s])
        for v, w in out[s]:
            transit[v] = transit[v] + rest * (w / weights)
        if g < f:
            result[:, j] = volume[:, j] * (g / f)
        elif g > f:
            result[:, j] = volume[:, j] + laid
    return result


def test_the_mixed_layer_matches_a_plain_python_reference():
    d = alg2(drum(fill=0.5, n=12, spr=40, revolutions=0.3, species={"kind": "halves", "normal": [1, 0, 0],
                                                                   "layer": "mixed"}))
    run, field, old, new, before = flowing_step(d, skip=3)
    cells, forward, F, signs, c, height = run.solver.last_transport
    local = np.searchsorted(field.index, cells)
    new_open = new.ravel()[field.index]
    a, b, flow, size = face_flows(F, forward, signs)
    balanced = balanced_flows(a, b, flow, size, new_open[local] - c, cells.size)
    order = downhill_order(np.lexsort((np.arange(cells.size), -height)), a, b, balanced, cells.size)
    pos = np.empty(cells.size, np.int64)
    pos[order] = np.arange(cells.size)
    downstream = np.where(balanced > 0, pos[b] > pos[a], pos[a] > pos[b])
    assert downstream[balanced != 0].all()  # every flow runs down the order
    expected = reference_carry(local, c, new_open, a, b, balanced, order, before)
    volume = before.copy()
    unreached = before.sum(axis=0)
    pooled = carry_cells(local, c, new_open, a, b, flow, size, height,
                         SimpleNamespace(layer="mixed", volume=volume, unreached=unreached))
    assert pooled <= 1e-12 * new_open.sum()
    assert np.abs(volume - expected).max() <= 1e-12
    assert np.array_equal(volume, field.volume)  # the field's own step did the same


def test_the_one_pass_donor_cell_would_leave_the_bounds():
    """Why the sweep: with start-of-step compositions for all of a cell's outflow, through-flow drives species
    negative (an avalanche step carries more through a surface cell than it holds; the flux even crosses empty cells,
    which have no composition to give)."""
    run, field, old, new, before = flowing_step(alg2(drum(fill=0.5, n=12, spr=40, revolutions=0.3)), skip=3)
    cells, forward, F, signs, c, height = run.solver.last_transport
    local = np.searchsorted(field.index, cells)
    new_open = new.ravel()[field.index]
    a, b, flow, size = face_flows(F, forward, signs)
    flow = balanced_flows(a, b, flow, size, new_open[local] - c, cells.size)
    comp = np.where(c > 0, before[:, local] / np.where(c > 0, c, 1.0), 0.0)
    donor = np.where(flow > 0, a, b)
    taker = np.where(flow > 0, b, a)
    moved = comp[:, donor] * np.abs(flow)
    one_pass = before[:, local].copy()
    for i in range(one_pass.shape[0]):
        one_pass[i] += np.bincount(taker, moved[i], minlength=cells.size) - np.bincount(donor, moved[i], minlength=cells.size)
    assert one_pass.min() < -0.05
    assert field.volume.min() >= 0.0


def test_the_transport_follows_the_solver():
    newton = build_run(scene_from_dict(drum(n=8)))
    assert isinstance(transport_for(newton.solver), ColumnTransport)
    assert isinstance(transport_for(build_run(scene_from_dict(alg2(drum(n=8)))).solver), CellTransport)

    class Lazy:
        name = "lazy"

    with pytest.raises(SpeciesError, match="species need solver newton or alg2"):
        SpeciesField(Lazy(), np.zeros((2, 3)))


def test_auto_running_alg2_carries_the_species(monkeypatch):
    """Where the reduced form refuses the scene, ``auto`` builds alg2, and the species go with it."""
    from granlab.simulation import run_scene
    from granlab.solvers import auto
    from granlab.solvers.reduced.solver import ReducedFormLimit

    def refuse(*args, **kwargs):
        raise ReducedFormLimit("walls thinner than 3 cells (a test's refusal)")

    monkeypatch.setattr(auto, "NewtonSolver", refuse)
    d = {**drum(fill=0.5, n=10, spr=24, revolutions=0.5), "solver": {"kind": "auto"}, "output": {"every": 100}}
    with pytest.warns(RuntimeWarning, match="running alg2 instead"):
        ds = run_scene(d)
    volume = ds.species_volume.values
    assert np.abs(volume - volume[0]).max() <= 1e-11 * volume[0].sum()
    assert ds.segregation_intensity.values[-1] < 1.0  # the flow mixed something


def test_alg2_and_newton_mix_the_drum_alike():
    """The drum (fill 0.5, halves, n = 12, 40 steps a revolution) over half a revolution, with either solver.

    The flow's reach agrees: the unreached volume depends only on which cells lose material, and both solvers move
    the same material (measured unreached fractions, newton and alg2: 0.6942 and 0.6948 after a quarter revolution,
    0.1942 and 0.1947 after half); allowed: 0.01 of the material, about a third of a cell layer of the surface at
    n = 12.  The intensity of segregation differs by the transports' numerical diffusion, both laying the layer down
    column by column (measured after half a revolution: newton 0.975, alg2 0.989, where the exact answer is 1: the
    halves reflect onto themselves; reports/mixing_alg2 for n = 16 and 24); allowed: 0.1."""
    from granlab.simulation import run_scene

    runs = {}
    for solver in ("newton", "alg2"):
        d = {**drum(fill=0.5, n=12, spr=40, revolutions=0.5), "solver": {"kind": solver}, "output": {"every": 100}}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # alg2 stopping short of a tolerance on a step
            runs[solver] = run_scene(d)
    material = {k: float(ds.species_volume.values[0].sum()) for k, ds in runs.items()}
    for step in (10, 20):
        reach = {k: float(ds.unreached_volume.values[step]) / material[k] for k, ds in runs.items()}
        assert 0.05 < reach["newton"] < 0.95 and abs(reach["alg2"] - reach["newton"]) <= 0.01, (step, reach)
    newton, cells = (float(runs[k].segregation_intensity.values[-1]) for k in ("newton", "alg2"))
    assert newton < 0.99 and cells < 0.99  # both mixed something
    assert abs(cells - newton) <= 0.1, (newton, cells)


def test_band_columns_stack_the_cells_along_gravity():
    """Cells over one point across gravity form one column from the lowest up; a gap of more than GAP cells in height
    starts another column in the same bin."""
    from granlab.mixing.cell_transport import band_columns

    # up along +z: columns are the (x, y) pairs; (0, 0) holds z = 0, 1, 2 and, after a gap, z = 6
    pos = np.array([[0, 0, 2], [1, 0, 0], [0, 0, 0], [0, 0, 6], [0, 0, 1], [1, 0, 1]], float).T
    column, ptr, member = band_columns(pos, np.array([0.0, 0.0, 1.0]))
    groups = sorted(tuple(int(m) for m in member[ptr[c]:ptr[c + 1]]) for c in range(ptr.size - 1))
    assert groups == [(1, 5), (2, 4, 0), (3,)]
    assert all((column[member[ptr[c]:ptr[c + 1]]] == c).all() for c in range(ptr.size - 1))
    # up along the diagonal of the x-z plane: (0, 0, 0) and (1, 0, 1) lie over one point, (1, 0, 0) does not
    pos = np.array([[0, 0, 0], [1, 0, 1], [1, 0, 0]], float).T
    column, ptr, member = band_columns(pos, np.array([1.0, 0.0, 1.0]) / np.sqrt(2))
    assert column[0] == column[1] != column[2]


def test_alg2_keeps_a_drums_coaxial_core_the_better_the_finer_the_grid():
    """The stratified layer on alg2's columns keeps every particle's distance from the axis in the limit, as on
    newton's segments: after one revolution 1 - I falls with the cell size (alg2 0.78 / 0.59 / 0.36 at n = 12 / 16 /
    24, newton 0.65 / 0.57 / 0.30).  A plan read off the 3-D flux's streamlines, every band cell a node, mixed the
    core into its shell at every n (I = 0.08 / 0.08 / 0.06)."""
    from test_stratified_layer import intensity_after_a_revolution

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # alg2 stopping short of a tolerance on a step
        coarse, fine = (intensity_after_a_revolution(n, "stratified", "alg2", steps=40) for n in (12, 24))
    assert fine > 0.5 and (1 - fine) < 0.6 * (1 - coarse), (coarse, fine)
