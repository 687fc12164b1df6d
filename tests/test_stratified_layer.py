"""The stratified flowing layer (granlab.mixing.layer): what entered the layer last leaves it first.

The exact consequences of the thin-layer picture (docs/mixing.md, "The stratified
layer"), checked at growing n where they hold only in the limit, against the ``mixed``
layer that homogenises each step's eroded material (which fails every one of them), and
the kernel itself on hand-made flows where the last-in-first-out plan is known exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from granlab.mixing.layer import _erode_cell, stratified_carry
from granlab.mixing.markers import Markers
from granlab.mixing.measures import MixingMeter, reflected_through_y_axis, share_off
from granlab.schedules import rotation_matrix
from granlab.scene import scene_from_dict
from granlab.simulation import build_run
from granlab.mixing.field import SpeciesField


# -- the kernel on hand-made flows ---------------------------------------------------------


def chain(old, new, flows, edges=None, position=None):
    """One step on nodes of one cell each, cell i pure species i: the species volumes (count, cells) after it.

    ``position`` (3, cells): the nodes' centres, for the layer that keeps its material's place
    across the stream (off without).
    """
    old = np.asarray(old, dtype=float)
    new = np.asarray(new, dtype=float)
    S = old.size
    if edges is None:
        edges = [(i, i + 1) for i in range(S - 1)]
    ea = np.array([e[0] for e in edges], np.int64)
    eb = np.array([e[1] for e in edges], np.int64)
    volume = np.diag(old)
    markers = Markers.initial(volume)
    unreached = old.copy()
    pooled = stratified_carry(np.arange(S + 1), np.arange(S), np.ones(S), np.ones(S), old, new, ea, eb,
                              np.asarray(flows, dtype=float), np.arange(S), np.zeros(S, np.int64), 1,
                              0.7, np.array([0.0, 0.0, 1.0]), markers.parcel, markers.offset,
                              markers.used, 0.05, 0.0, volume, unreached, np.zeros(0, np.int64), np.zeros((0, 3)),
                              np.zeros(0), np.zeros(0, np.bool_),
                              np.zeros((3, S)) if position is None else np.asarray(position, dtype=float),
                              position is not None)
    return volume, pooled, markers


def test_one_path_is_last_in_first_out():
    """Cells 0-2 erode 0.2, 0.3, 0.4 (in the flow's order) and cells 3-5 gain 0.5, 0.25, 0.15: the first deposit takes
    what eroded last (cell 2's 0.4, then 0.1 of cell 1's), the last deposit what eroded first (cell 0's)."""
    old = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    new = [0.8, 0.7, 0.6, 0.5, 0.25, 0.15]
    volume, pooled, _ = chain(old, new, [0.2, 0.5, 0.9, 0.4, 0.15])
    expected = np.zeros((6, 6))
    expected[[0, 1, 2], [0, 1, 2]] = [0.8, 0.7, 0.6]
    expected[2, 3], expected[1, 3] = 0.4, 0.1
    expected[1, 4], expected[0, 4] = 0.2, 0.05
    expected[0, 5] = 0.15
    assert np.abs(volume - expected).max() <= 1e-15
    assert pooled <= 1e-16  # round-off left at the last node


def test_merging_flows_lay_down_the_later_entry_first():
    """Nodes 0 and 1 both flow into node 2, which lays down 0.3 and passes 0.3 to node 3: node 1 entered after node
    0 in the sweep, so node 2 keeps node 1's material and passes node 0's on."""
    old = [1.0, 1.0, 0.0, 0.0]
    new = [0.7, 0.7, 0.3, 0.3]
    volume, pooled, _ = chain(old, new, [0.3, 0.3, 0.3], edges=[(0, 2), (1, 2), (2, 3)])
    assert volume[1, 2] == pytest.approx(0.3, abs=1e-15) and volume[0, 2] <= 1e-15
    assert volume[0, 3] == pytest.approx(0.3, abs=1e-15) and volume[1, 3] <= 1e-15  # round-off of 1.0 - 0.7


def test_a_split_divides_every_stratum_in_proportion():
    """Node 1 passes what it does not keep to nodes 2 and 3 in proportion 3:1 of their flows: each gets the same
    stratification (the same shares of node 0's and node 1's material)."""
    old = [1.0, 1.0, 0.0, 0.0]
    new = [0.6, 0.6, 0.6, 0.2]
    volume, pooled, _ = chain(old, new, [0.4, 0.6, 0.2], edges=[(0, 1), (1, 2), (1, 3)])
    assert np.abs(volume[:2, 2] / 0.6 - volume[:2, 3] / 0.2).max() <= 1e-14
    assert volume[:, 2].sum() == pytest.approx(0.6, abs=1e-15)


def test_a_split_sends_each_side_of_the_stream_to_its_own_branch():
    """Nodes 0 and 1 feed node 2 from either side of its stream (up z, the flow along x), which passes all of it to
    nodes 3 (on node 0's side) and 4 (node 1's), 0.2 and 0.4: keeping the place across the stream, node 3 takes node 0's
    material only, node 4 the rest of it and all of node 1's; in proportion, both would get the same mixture."""
    old = [1.0, 1.0, 0.0, 0.0, 0.0]
    new = [0.7, 0.7, 0.0, 0.2, 0.4]
    edges = [(0, 2), (1, 2), (2, 3), (2, 4)]
    flows = [0.3, 0.3, 0.2, 0.4]
    position = np.array([[0.0, 0.0, 1.0, 2.0, 2.0], [-1.0, 1.0, 0.0, -1.0, 1.0], [0.0] * 5])
    volume, pooled, _ = chain(old, new, flows, edges, position)
    assert volume[0, 3] == pytest.approx(0.2, abs=1e-15) and volume[1, 3] <= 1e-15
    assert volume[0, 4] == pytest.approx(0.1, abs=1e-15) and volume[1, 4] == pytest.approx(0.3, abs=1e-15)
    assert np.abs(volume.sum(axis=1) - [1.0, 1.0, 0, 0, 0]).max() <= 1e-15  # each species kept
    proportional, _, _ = chain(old, new, flows, edges)
    assert np.abs(proportional[:2, 3] / 0.2 - proportional[:2, 4] / 0.4).max() <= 1e-14


def random_step(seed, count, lateral, tracers):
    """The kernel's arguments for one step on a random flow graph: 40 nodes of 1-3 cells in a shuffled sweep order,
    flows between random pairs (some too small to be more than trickles, some against the order, none balanced: the
    pools take the rest), cells holding 1-6 markers of random sparse compositions, some cells unchanged."""
    rng = np.random.default_rng(seed)
    S = 40
    sizes = rng.integers(1, 4, S)
    ptr = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    n_open = int(ptr[-1]) + 5  # a few open cells outside every window
    cell = rng.permutation(n_open)[: ptr[-1]].astype(np.int64)
    order = rng.permutation(S).astype(np.int64)
    pos = np.empty(S, np.int64)
    pos[order] = np.arange(S)
    pairs = rng.integers(0, S, (120, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    ea, eb = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
    ef = rng.random(ea.shape[0]) * np.where(rng.random(ea.shape[0]) < 0.1, 1e-3, 1.0)
    ef *= np.where(pos[ea] < pos[eb], 1.0, -1.0) * np.where(rng.random(ea.shape[0]) < 0.1, -1.0, 1.0)
    old = rng.random(ptr[-1]) * (rng.random(ptr[-1]) < 0.9)
    new = np.zeros(n_open)
    new[cell] = np.where(rng.random(ptr[-1]) < 0.3, old, rng.random(ptr[-1]) * (rng.random(ptr[-1]) < 0.9))
    up = np.array([0.1, -0.2, -0.97])
    up /= np.linalg.norm(up)
    node_xy = rng.random((S, 2)) * 10
    position = rng.random((3, n_open))
    for s in range(S):
        for k in range(ptr[s], ptr[s + 1]):
            position[:2, cell[k]] = node_xy[s] + 0.1 * rng.random(2)
            position[2, cell[k]] = rng.random() * 5 + (k - ptr[s])  # a node's cells stacked in height
    markers = Markers.initial(np.zeros((count, n_open)))
    parcel, offset, used = markers.parcel, markers.offset, markers.used
    for k in range(ptr[-1]):
        j, f = cell[k], old[k]
        if f <= 0.0:
            continue
        nm = rng.integers(1, 7)
        share = rng.dirichlet(np.ones(nm)) * f
        for m in range(nm):
            comp = rng.random(count) * (rng.random(count) < 0.4)
            comp[rng.integers(count)] += 0.1
            parcel[j, m, :count] = share[m] * comp / comp.sum()
            parcel[j, m, count] = share[m] * rng.random()
            offset[j, m] = rng.random(3) - 0.5
        used[j] = nm
    volume = np.ascontiguousarray(parcel[:, :, :count].sum(axis=1).T)
    unreached = parcel[:, :, count].sum(axis=1)
    nt = 12 if tracers else 0
    tr_cell = cell[rng.integers(0, ptr[-1], nt)].astype(np.int64)
    tr_off = (rng.random((nt, 3)) - 0.5) * 0.5
    return (ptr, cell, np.ones(ptr[-1]), np.ones(ptr[-1]), old, new, ea, eb, ef, order,
            rng.integers(0, 3, S).astype(np.int64), 3, 0.7, up, parcel, offset, used, 0.05, 0.0, volume, unreached,
            tr_cell, tr_off, rng.random(nt), np.zeros(nt, np.bool_), position, lateral)


@pytest.mark.parametrize("lateral", [True, False])
@pytest.mark.parametrize("count, tracers", [(2, False), (8, False), (3, True)])
def test_the_kernel_gives_its_reference_bit_for_bit(count, lateral, tracers):
    """The layer's kernel against the reference it was made faster from (``stratified_reference``, the sweep before
    pieces shared compositions and kept their room between steps): the same markers, species volumes, pooled volume
    and tracers bit for bit on random flow graphs (merges, splits, trickles, flows against the sweep, pockets), the
    second and third steps with room the first one left (as in a run)."""
    import stratified_reference
    from granlab.mixing.layer import LayerWork

    work = LayerWork()
    for seed in range(3):
        args = random_step(100 * count + seed, count, lateral, tracers)
        mutable = (14, 15, 16, 19, 20, 21, 22, 23, 24)
        mine = [a.copy() if i in mutable else a for i, a in enumerate(args)]
        theirs = [a.copy() if i in mutable else a for i, a in enumerate(args)]
        pooled = stratified_carry(*mine, work=work)
        assert pooled == stratified_reference.stratified_carry(*theirs)
        for i in mutable:
            assert np.array_equal(mine[i], theirs[i]), i
        moved = np.flatnonzero(args[5][args[1]] != args[4])
        assert moved.size and np.abs(mine[19] - args[19]).max() > 0.01  # the step moved material


def slabs_across_an_oblique_axis(n, lateral, revolutions=0.5, lattice="carried", steps=60):
    """1 - I of four slabs across the axis of a half-full sphere turned about the horizontal axis [1, 1, 0] (oblique to
    the grid, and to the lattice where it is carried): the model keeps every point's distance along the axis, so I
    stays 1 exactly."""
    axis = [1.0, 1.0, 0.0]
    d = {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5}, "grid": {"n": n},
         "solver": {"kind": "newton", "lattice": lattice},
         "rotation": {"axis": axis, "steps_per_revolution": steps, "revolutions": revolutions},
         "species": {"kind": "layers", "axis": axis, "layers": 4}}
    scene = scene_from_dict(d)
    run = build_run(scene)
    field = SpeciesField.initial(run.solver, scene.species.pattern, 4, run.initial_fill, run.grid, lateral=lateral)
    meter = MixingMeter(run.initial_fill.shape, field.index, 2, field.volume)
    fill = run.initial_fill.copy()
    for k in range(1, scene.n_steps + 1):
        up = np.asarray(scene.schedule.up(2 * math.pi * k / scene.steps_per_revolution), dtype=float)
        fill = run.solver.step(fill, up).fill
        field.advance(fill)
    return 1.0 - meter.intensity(field.volume, fill.ravel()[field.index])


def test_the_layer_does_not_mix_across_an_oblique_stream():
    """Splitting every stratum in proportion to the flows mixes across the stream by about a node at every split (the
    crosswind diffusion of an upwind scheme) wherever the flow is oblique to the lattice; keeping each piece's place
    across the stream, as a place in the container, much less (what is left is mostly a node's own erosion spanning its
    width).  Measured after half a revolution at n = 16: 1 - I = 0.43 in proportion, 0.12 across the stream (0.19 with
    the place kept as a share of each node's stream)."""
    across, proportional = (slabs_across_an_oblique_axis(16, lateral) for lateral in (True, False))
    assert across < 0.15 and proportional > 0.35 and across < 0.6 * proportional, (across, proportional)


def test_a_lattice_along_the_flow_mixes_less_across_an_oblique_stream():
    """Where the lattice's axes lie along and across the flow (``lattice = "flow"``, the default for runs with species),
    the layer no longer zigzags through the links of an oblique stream.  Measured after 2 revolutions, 1 - I = 0.107 /
    0.070 / 0.087 / 0.033 at n = 16 / 24 / 32 / 48 with it, 0.318 / 0.238 / 0.188 / 0.143 with the lattice carried at
    45 degrees to the flow."""
    flow, carried = (slabs_across_an_oblique_axis(16, True, 2.0, lattice) for lattice in ("flow", "carried"))
    assert flow < 0.15 and flow < 0.5 * carried, (flow, carried)


def test_markers_keep_the_order_inside_a_cell():
    """A cell laid down in two strata gives them back in reverse: what was laid on top leaves first."""
    old = [1.0, 1.0, 0.0]
    new = [0.5, 0.5, 1.0]
    volume, _, markers = chain(old, new, [0.5, 1.0])
    assert markers.used[2] == 2
    heights = markers.offset[2, :2, 2]  # up = z
    top = int(np.argmax(heights))
    assert markers.parcel[2, top, 0] == pytest.approx(0.5)  # node 0's material, laid last, is on top
    out_h, out_c = np.empty(8), np.empty((8, 3))
    got = _erode_cell(markers.parcel, markers.offset, markers.used, 2, 0.5, False, np.array([0.0, 0.0, 1.0]), 0.0,
                      np.empty(8), np.empty(8, np.int64), out_h, out_c, 0, np.zeros(8, np.bool_),
                      np.array([0.0, 0.0, 1.0]))
    assert got == 1 and out_c[0, 0] == pytest.approx(0.5) and out_c[0, 1] == 0.0  # eroding takes the top stratum


# -- exact consequences in real scenes -----------------------------------------------------


def run_species(d, layer, every=None, at=None):
    """Run scene ``d`` with its species under ``layer``: yields (k, run, field, fill) after every step."""
    d = {**d, "species": {**d["species"], "layer": layer}}
    scene = scene_from_dict(d)
    run = build_run(scene)
    fill = run.initial_fill.copy()
    field = SpeciesField.initial(run.solver, scene.species.pattern, scene.species.count, fill, run.grid, layer=layer)
    for k in range(1, scene.n_steps + 1):
        up = np.asarray(scene.schedule.up(2 * math.pi * k / scene.steps_per_revolution), dtype=float)
        fill = run.solver.step(fill, up).fill
        field.advance(fill)
        yield k, scene, run, field, fill


def intensity_after_a_revolution(n, layer, solver="newton", steps=60):
    """The intensity of segregation of a drum's coaxial core (drum a third full, core radius 0.35) after one revolution
    of ``steps`` steps with ``solver``."""
    d = {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": 0.3}, "grid": {"n": n},
         "solver": {"kind": solver},
         "rotation": {"axis": [0, 1, 0], "steps_per_revolution": steps, "revolutions": 1},
         "species": {"kind": "core_shell", "radius": 0.35, "axis": [0, 1, 0]}}
    scene = scene_from_dict({**d, "species": {**d["species"], "layer": layer}})
    run = build_run(scene)
    first = SpeciesField.initial(run.solver, scene.species.pattern, 2, run.initial_fill, run.grid, layer=layer)
    meter = MixingMeter(run.initial_fill.shape, first.index, 2, first.volume)
    for k, scene, run, field, fill in run_species(d, layer):
        pass
    return meter.intensity(field.volume, fill.ravel()[field.index])


def test_a_coaxial_core_does_not_mix_with_its_shell():
    """The layer keeps every particle's distance from a drum's axis, so the intensity of segregation of a coaxial
    core stays 1 in the limit.  Measured after one revolution (two passes through the layer): 1 - I = 0.35 / 0.20 /
    0.15 / 0.11 at n = 16 / 24 / 32 / 48 (about first order in the cell size: the interface smears by about a third
    of a cell a pass); the mixed layer's I is 0.006-0.009 at every n.  With the former order within a node (by height,
    strata of a cell) 0.64 / 0.41 / 0.31 / 0.25: the bound at n = 24 tells the two apart."""
    coarse, fine = (intensity_after_a_revolution(n, "stratified") for n in (16, 24))
    assert fine > 0.75 and (1 - fine) < 0.8 * (1 - coarse)
    assert intensity_after_a_revolution(16, "mixed") < 0.05


def reflection_mismatch(n, layer, spr=240, t0=0.25):
    """A half-full drum about its axis: the share of the material whose species differs between the container-frame
    field half a revolution after ``t0`` (revolutions) and the field at ``t0`` reflected through the axis."""
    d = {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": 0.5}, "grid": {"n": n},
         "rotation": {"axis": [0, 1, 0], "steps_per_revolution": spr, "revolutions": t0 + 0.5},
         "species": {"kind": "layers", "axis": [1, 0, 0.3], "layers": 4}}
    k0 = round(t0 * spr)
    for k, scene, run, field, fill in run_species(d, layer):
        if k == k0:
            v0 = field.volume.copy()
    reflected = reflected_through_y_axis(v0, field.index, fill.shape)
    return float(share_off(field.volume, reflected).sum() / field.volume.sum())


def test_the_reflection_through_the_y_axis_takes_each_cell_to_its_image():
    """On a drum's grid (symmetric about its axis) the reflected field of a cell at (x, y, z) is the field of the cell at
    (-x, y, -z); reflecting twice gives the field back, and a field off its reflection by one species swap counts it."""
    run = build_run(scene_from_dict({"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0},
                                     "grid": {"n": 10}}))
    shape = run.initial_fill.shape
    index = np.arange(run.initial_fill.size)
    x, y, z = (np.broadcast_to(c, shape).ravel() for c in run.grid.centres())
    volume = np.stack([x + 2 * y + 3 * z, x * z + y])
    image = reflected_through_y_axis(volume, index, shape)
    np.testing.assert_allclose(image, np.stack([-x + 2 * y - 3 * z, x * z + y]), atol=1e-12)
    np.testing.assert_array_equal(reflected_through_y_axis(image, index, shape), volume)
    some = index[x > 0]  # a cell whose image is not among the given ones gets none
    assert not reflected_through_y_axis(volume[:, x > 0], some, shape).any()
    a, b = np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([[0.0, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(share_off(a, b), [1.0, 0.0])


def test_a_half_full_drum_reflects_its_species_through_the_axis_in_half_a_revolution():
    """What enters the layer at s from the middle of the surface leaves it at -s: over half a revolution every
    particle passes the layer once, so the container-frame field is the earlier one reflected through the axis (the
    lab-frame picture has period half a revolution).  Measured at 240 steps a revolution: 0.020 / 0.012 / 0.0079 /
    0.0046 of the material differs at n = 16 / 24 / 32 / 48 (with the former order within a node, by height, 0.046
    / 0.023 / 0.022 / 0.013); the mixed layer 0.18."""
    coarse, fine = (reflection_mismatch(n, "stratified") for n in (16, 32))
    assert fine < 0.012 and fine < 0.7 * coarse
    assert reflection_mismatch(16, "mixed") > 0.15


# -- against the peer: the thin-layer map of a half-full sphere (bst-fractal's) ------------------


def _crossed(q, axis, theta, samples=91):
    """Whether turning the lab points ``q`` (N, 3) by ``theta`` about the horizontal ``axis`` lifts them above z = 0."""
    t = np.linspace(0.0, theta, samples)[:, None]
    z = np.cos(t) * q[None, :, 2] + np.sin(t) * np.cross(axis, q)[None, :, 2]
    return (z > 1e-12).any(axis=0)


def thin_layer_preimage(q, axis, theta):
    """Where the lab points ``q`` were before a turn of ``theta`` about ``axis``, under the half-full sphere's map.

    The map of the infinitely thin flowing layer (Lynn, Christov, Lueptow, Ottino and
    co-workers; public code ``lynntf/bst-fractal``): a point below the horizontal surface
    through the centre turns with the container; one that the turn carries above the
    surface re-enters rotated by a further 180 degrees about the axis.
    """
    stay = q @ rotation_matrix(axis, -theta).T
    cross = q @ rotation_matrix(axis, -theta - math.pi).T
    ok = (stay[:, 2] <= 0) & ~_crossed(stay, axis, theta)
    return np.where(ok[:, None], stay, cross)


def sphere_mismatch(n, segments, cycles, layer, gamma=0.02, spr=120):
    """The share of a half-full sphere's material whose species differs from the thin-layer map's, after ``cycles``."""
    cycle = sum(s["angle"] for s in segments) / 360.0
    d = {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5, "gamma": gamma}, "grid": {"n": n},
         "rotation": {"kind": "sequence", "segments": segments, "steps_per_revolution": spr,
                      "revolutions": cycle * cycles},
         "species": {"kind": "core_shell", "radius": 0.2, "centre": [0.1, 0.12, -0.22]}}
    for k, scene, run, field, fill in run_species(d, layer):
        pass
    T = 2 * math.pi * scene.n_steps / spr
    x, y, z = run.grid.centres()
    P = np.stack([np.broadcast_to(c, fill.shape).ravel()[field.index] for c in (x, y, z)], axis=1)
    q = P @ scene.schedule.orientation(T).T
    for _ in range(cycles):
        for s in reversed(segments):
            q = thin_layer_preimage(q, np.asarray(s["axis"], float) / np.linalg.norm(s["axis"]), math.radians(s["angle"]))
    f = fill.ravel()[field.index]
    label = scene.species.pattern.labels(q.T, f)  # the orientation at t = 0 is the identity
    kept = field.volume[label, np.arange(f.size)]
    return float(1.0 - kept.sum() / f.sum())


@pytest.mark.parametrize("segments", [[{"axis": [1, 0, 0], "angle": 90.0}, {"axis": [0, 1, 0], "angle": 90.0}],
                                      [{"axis": [1, 0, 0], "angle": 90.0}, {"axis": [0, 1, 0], "angle": 57.0}]],
                         ids=["90-90", "90-57"])
def test_a_half_full_sphere_follows_the_thin_layer_map(segments):
    """An off-centre ball of species (13 % of the material) under a bi-axial protocol, gamma 0.02 (the map assumes a
    horizontal surface): measured after one cycle of (90, 90) at 120 steps a revolution, 0.0047 / 0.0054 / 0.0052 /
    0.0057 of the material differs from the map at n = 16 / 24 / 32 / 48 (what remains is the map's idealisation, not
    the grid's: 0.0033 at gamma 0.01, 0.0048 at 240 steps, n = 24); the mixed layer 0.093; (90, 57): 0.0042 against
    0.086.  With the former order within a node (by height) 0.014 / 0.012 / 0.011 and 0.012."""
    stratified = sphere_mismatch(16, segments, 1, "stratified")
    mixed = sphere_mismatch(16, segments, 1, "mixed")
    assert stratified < 0.008 and stratified < 0.3 * mixed, (stratified, mixed)


# -- diffusion, explicit and optional ------------------------------------------------------


def core_shell_with_diffusion(diffusivity, n=16):
    """The coaxial core-shell drum of ``test_a_coaxial_core_does_not_mix_with_its_shell`` with a layer diffusivity."""
    d = {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": 0.3}, "grid": {"n": n},
         "rotation": {"axis": [0, 1, 0], "steps_per_revolution": 60, "revolutions": 1},
         "species": {"kind": "core_shell", "radius": 0.35, "axis": [0, 1, 0], "diffusivity": diffusivity}}
    from granlab.mixing.run import SpeciesRun

    scene = scene_from_dict(d)
    run = build_run(scene)
    species = SpeciesRun(scene, run)  # the run hook derives the layer's spread from species.diffusivity
    fill = run.initial_fill.copy()
    for k in range(1, scene.n_steps + 1):
        fill = run.solver.step(fill, np.asarray(scene.schedule.up(2 * math.pi * k / 60), dtype=float)).fill
        species.after_step(k, fill, False)
    return species.records.segregation_intensity[-1]


def test_diffusion_across_the_layer_mixes_faster_the_larger_it_is():
    """With diffusivity 0 the flow alone sets the mixing; a diffusivity mixes the strata of the layer, so the core and
    the shell that pass it together mix, the faster the larger it is (m^2 per radian of rotation).  Measured at
    n = 16 after a revolution: I = 0.65 / 0.66 / 0.30 / 0.023 / 0.008 for D = 0 / 1e-4 / 1e-3 / 3e-3 / 1e-2.  The
    diffusion acts between the layer's strata (half a cell along the stream): D = 1e-3 spreads 0.23 cells a step
    here; the run summary calls a spread below the grid's own mixing (``GRID_MIXING``, a third of a cell a pass)
    swamped by it."""
    none, some, more = (core_shell_with_diffusion(D) for D in (0.0, 1e-3, 1e-2))
    assert none > 0.3 and some < 0.8 * none and more < 0.1 * some


# -- tracers ride the layer ------------------------------------------------------------------


def drum_with_tracers(n, fill, revolutions):
    """A drum (radius 0.5, length 1) filled ``fill`` turned about its axis at 60 steps a revolution: (scene, run, the
    tracers' motion, the open cells' starting fill)."""
    from granlab.mixing.motion import tracer_motion

    d = {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": fill}, "grid": {"n": n},
         "rotation": {"axis": [0, 1, 0], "steps_per_revolution": 60, "revolutions": revolutions}}
    scene = scene_from_dict(d)
    run = build_run(scene)
    motion = tracer_motion(run)
    return scene, run, motion, run.initial_fill.ravel()[motion.index]


def seeded_tracers(run, motion, count, seed=0):
    """``count`` tracers at random places in full cells of ``run``: their open cells, offsets (cells) and the open
    cells' centres (metres)."""
    f0 = run.initial_fill.ravel()[motion.index]
    rng = np.random.default_rng(seed)
    cell = rng.choice(np.flatnonzero(f0 > 0.99), count).astype(np.int64)
    offset = rng.uniform(-0.5, 0.5, (cell.size, 3))  # anywhere in the cell: off the place of its one marker
    x, y, z = run.grid.centres()
    centres = np.stack([np.broadcast_to(c, run.initial_fill.shape).ravel()[motion.index]
                        for c in (x, y, z)], axis=1)
    return cell, offset, centres


def carry_tracers(scene, run, motion, cell, offset):
    """Turn the scene through its steps, the tracers carried along (in place); returns which the layer carried and
    the open cells' fill at the end."""
    carried = np.zeros(cell.size, bool)
    fill = run.initial_fill.copy()
    steps = scene.steps_per_revolution
    for k in range(1, scene.n_steps + 1):
        fill = run.solver.step(fill, np.asarray(scene.schedule.up(2 * math.pi * k / steps), dtype=float)).fill
        carried |= motion.move(cell, offset, fill)
        assert (fill.ravel()[motion.index][cell] > 0).all()  # every tracer sits in material
    return carried, fill.ravel()[motion.index]


def tracers_like_the_material(run, motion, count, seed=1):
    """``count`` tracers drawn in proportion to the material at the start, at random places in their cells (the
    scene's own ``[tracers]`` seeding, ``tracers.seed_random``): their open cells and offsets (cells)."""
    from granlab.mixing.tracers import TracerSpec, seed_random

    f0 = run.initial_fill.ravel()[motion.index]
    return seed_random(TracerSpec(count=count, seed=seed), f0, None, run.grid.h)


def tracer_radius_change(n, revolutions=0.5):
    """Tracers in a drum filled 0.3 turned about its axis: (share carried by the layer, rms and mean change of their
    distance from the axis in metres), 1000 tracers seeded at random in full cells, each followed with its place in
    its cell."""
    scene, run, motion, f0 = drum_with_tracers(n, 0.3, revolutions)
    cell, offset, centres = seeded_tracers(run, motion, 1000)

    def radius():
        p = centres[cell] + offset * run.grid.h
        return np.hypot(p[:, 0], p[:, 2])

    start = radius()
    carried, _ = carry_tracers(scene, run, motion, cell, offset)
    change = (radius() - start)[carried]
    return carried.mean(), float(np.sqrt((change**2).mean())), float(change.mean())


def test_tracers_keep_their_distance_from_a_drums_axis():
    """The mirror map moves a tracer along the surface to its own distance from the axis: over half a revolution every
    tracer passes the layer, and its distance from the axis changes by about half a cell, falling with the cell size,
    with no drift.  Measured (1000 tracers at random places in full cells): rms 0.032 / 0.021 / 0.016 m at n = 16 /
    24 / 32 (0.50-0.53 cells, of which about 0.3 is the place in its cell that the cell's one marker does not keep and
    the place drawn in the band a tracer is laid down in; 0.46-0.49 with every tracer laid at its band's centre),
    mean +0.004 / -0.006 / +0.005 cells.  Tracers that entered the layer at their own place along the stream, which
    can lie upstream of every piece their cell gives, drifted outward by +0.29 / +0.25 / +0.24 cells; a tracer laid
    down anywhere on the deposit would move by about 0.14 m."""
    share, coarse, drift_coarse = tracer_radius_change(16)
    assert share > 0.95 and abs(drift_coarse) < 0.06 / 16
    share, fine, drift_fine = tracer_radius_change(32)
    assert share > 0.95 and fine < 0.75 * coarse and fine < 0.6 / 32
    assert abs(drift_fine) < 0.06 / 32  # four standard errors of the mean

def tracer_share_near_the_axis(n, count=100000, revolutions=1.0, within=2.0):
    """A half-full drum turned about its axis: the tracers' share within ``within`` cells of the axis after
    ``revolutions``, over the material's share there (1: distributed as the material is); ``count`` tracers seeded in
    proportion to the material, at random places in their cells."""
    scene, run, motion, f0 = drum_with_tracers(n, 0.5, revolutions)
    cell, offset = tracers_like_the_material(run, motion, count)
    x, y, z = run.grid.centres()
    centres = np.stack([np.broadcast_to(c, run.initial_fill.shape).ravel()[motion.index] for c in (x, z)], axis=1)
    near = np.hypot(centres[:, 0], centres[:, 1]) < within * run.grid.h
    _, material = carry_tracers(scene, run, motion, cell, offset)
    return float(near[cell].mean() / (material[near].sum() / material.sum()))


def test_tracers_stay_distributed_as_the_material_is():
    """A tracer is a sample of the material: seeded in proportion to it, the tracers stay so.  Near a drum's axis the
    surface's pieces are thin, and a tracer that entered the layer at its own place along the stream (upstream of
    every piece its cell gave) joined an earlier stratum and was laid down farther out: within two cells of the axis
    the tracers' share fell to 0.66 of the material's in one revolution at n = 32 (0.59 after two).  Entering with the
    piece it sits in, 1.02-1.06 at n = 32 over two revolutions (the start's sampling: 1.03).  Measured here at n = 24:
    0.996 (before: 0.68)."""
    assert abs(tracer_share_near_the_axis(24) - 1.0) < 0.1


def tracer_count_dispersion(n, revolutions, count=20000):
    """Tracers in a half-full sphere (gamma 0.7) under the bi-axial sequence 90/90: the mean over cells (those expecting
    more than 5) of ``(tracers - expected)**2 / expected``, the tracers expected in proportion to the material, after
    ``revolutions``.  Tracers that sample the material independently give 1 (Poisson counts)."""
    from granlab.mixing.motion import tracer_motion

    d = {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5, "gamma": 0.7}, "grid": {"n": n},
         "rotation": {"kind": "sequence", "steps_per_revolution": 60, "revolutions": revolutions,
                      "segments": [{"axis": [1, 0, 0], "angle": 90.0}, {"axis": [0, 1, 0], "angle": 90.0}]}}
    scene = scene_from_dict(d)
    run = build_run(scene)
    motion = tracer_motion(run)
    cell, offset = tracers_like_the_material(run, motion, count)
    _, material = carry_tracers(scene, run, motion, cell, offset)
    expected = material / material.sum() * count
    counts = np.bincount(cell, minlength=material.size)
    big = expected > 5
    return float(((counts[big] - expected[big]) ** 2 / expected[big]).mean())


def test_tracers_laid_down_sample_the_band_they_fill_not_its_centre():
    """A tracer laid down takes a random place in the band its part of the layer fills.  Laid at the band's centre,
    every tracer of one part sat at one point; once the container turned about another axis they shared one height
    and left their cell all together or not at all while the material left from the top in proportion, so the tracers
    clumped: at n = 16 the count dispersion over cells rose to 2.45 / 3.98 after 1 / 2 revolutions (20,000 tracers;
    1 is independent sampling), and 1.31 / 1.43 with the place drawn in the band."""
    assert tracer_count_dispersion(16, 2.0) < 2.0


def test_the_tracers_hash_gives_independent_uniform_numbers():
    """The place a tracer draws in its band comes from ``_unit_hash`` of its draw, one stream a coordinate: each
    stream uniform on [0, 1) (Kolmogorov-Smirnov against scipy's uniform) and the streams uncorrelated, over the
    draws the layer's own sequence makes."""
    from scipy import stats

    from granlab.mixing.layer import _draw, _unit_hash

    u, draws = 0.5, []
    for _ in range(20000):
        u = _draw(u)
        draws.append([_unit_hash(u, k) for k in range(4)])
    draws = np.array(draws)
    assert ((draws >= 0.0) & (draws < 1.0)).all()
    for k in range(4):
        assert stats.kstest(draws[:, k], "uniform").pvalue > 1e-3
    assert np.abs(np.corrcoef(draws.T) - np.eye(4)).max() < 0.03


def tracer_axial_change(n, revolutions=0.5, count=3000):
    """Tracers in a half-full sphere turned about the horizontal axis [1, 1, 0], with the solver's lattice carried (at
    45 degrees to the flow, so the flow splits at almost every node): the rms change of the carried tracers' place
    along the axis, in cells.  The model keeps every point's place along the axis."""
    from granlab.mixing.motion import tracer_motion

    d = {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5}, "grid": {"n": n},
         "solver": {"kind": "newton", "lattice": "carried"},
         "rotation": {"axis": [1.0, 1.0, 0.0], "steps_per_revolution": 60, "revolutions": revolutions}}
    scene = scene_from_dict(d)
    run = build_run(scene)
    motion = tracer_motion(run)
    cell, offset, centres = seeded_tracers(run, motion, count)
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)

    def along():
        return (centres[cell] + offset * run.grid.h) @ axis / run.grid.h

    start = along()
    carried, _ = carry_tracers(scene, run, motion, cell, offset)
    change = (along() - start)[carried]
    return float(np.sqrt((change**2).mean()))


def test_tracers_take_their_side_of_the_stream_where_the_flow_splits():
    """Where the flow splits, each branch takes the material on its side of the stream, and so must the tracers in it:
    a tracer goes to the branch whose cut of its stratum holds its own place across the stream.  Drawn into a branch
    in proportion to the flows instead, a tracer crossed the stream at every split of a flow oblique to the lattice.
    Measured over half a revolution at n = 16 / 24: 0.51 / 0.51 cells along the axis (rms; the place across the cell
    that a tracer laid down draws is 0.29 of it), against 1.97 / 2.50 cells with the draw (which grew with the splits a
    path crosses)."""
    assert tracer_axial_change(16) < 0.8
