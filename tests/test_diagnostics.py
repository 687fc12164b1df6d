"""Diagnostics on synthetic fields with known answers (granlab/diagnostics.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from granlab import diagnostics as D
from granlab.schedules import rotation_matrix

from synthetic import box_grid, fill_below, run_dataset


def _grid_points(k: float, half: float = 0.3, m: int = 21):
    u = np.linspace(-half, half, m)
    X, Y = np.meshgrid(u, u)
    return np.stack([X.ravel(), Y.ravel(), 0.5 * k * (X**2 + Y**2).ravel()], axis=1)


@pytest.mark.parametrize("k", [0.8, -0.8, 2.5])
def test_paraboloid_sign_convention(k):
    """z = (k/2)(x^2 + y^2), exactly: a bowl (k > 0) has kappa = +k and is convex, a hump (k < 0) concave."""
    fit = D.fit_quadric(_grid_points(k))
    assert fit.curvature == pytest.approx(k, rel=1e-9)
    assert fit.principal_curvatures == pytest.approx((k, k), rel=1e-9)
    assert D.curvature_word(fit.curvature, 1.0) == ("convex" if k > 0 else "concave")
    assert fit.quadric_rms < 1e-12


def test_tilted_paraboloid_keeps_its_curvature():
    """Turned by 30 degrees, the paraboloid's plane is inclined 30 degrees and its curvature unchanged."""
    R = rotation_matrix(np.array([1.0, 0.0, 0.0]), math.radians(30))
    fit = D.fit_quadric(_grid_points(-1.2) @ R.T + [0.1, -0.2, 0.3])
    assert fit.inclination_deg == pytest.approx(30.0, abs=1e-9)
    assert fit.curvature == pytest.approx(-1.2, rel=1e-9)


def test_saddle_has_zero_mean_curvature():
    u = np.linspace(-0.3, 0.3, 15)
    X, Y = np.meshgrid(u, u)
    pts = np.stack([X.ravel(), Y.ravel(), 0.5 * (X**2 - Y**2).ravel()], axis=1)
    fit = D.fit_quadric(pts)
    assert abs(fit.curvature) < 1e-9
    assert fit.principal_curvatures == pytest.approx((1.0, -1.0), abs=1e-9)


def test_sphere_cap_is_concave_with_curvature_minus_one_over_radius():
    """The top of a ball is a hump: concave in the paper's words, kappa = -1/R."""
    R = 2.0
    u = np.linspace(-0.4, 0.4, 25)
    X, Y = np.meshgrid(u, u)
    pts = np.stack([X.ravel(), Y.ravel(), np.sqrt(R**2 - X**2 - Y**2).ravel()], axis=1)
    fit = D.fit_quadric(pts)
    assert fit.curvature == pytest.approx(-1 / R, rel=0.02)
    assert D.curvature_word(fit.curvature, 1.0) == "concave"


def test_too_few_points_give_nan():
    fit = D.fit_quadric(np.zeros((4, 3)))
    assert math.isnan(fit.curvature)
    assert D.curvature_word(fit.curvature, 1.0) == "unknown"


def _one_frame(height_fn, **kw):
    f = fill_below(height_fn)
    return run_dataset([f, f], [0, 1], 8, **kw)


def test_plane_fill_inclination_and_flat():
    slope = math.tan(math.radians(20))
    ds = _one_frame(lambda x, y: 0.05 + slope * x)
    fit = D.fit_quadric(D.snapshot_surface(ds, 1))
    assert fit.inclination_deg == pytest.approx(20.0, abs=0.1)
    assert abs(fit.curvature) * 1.0 < 0.02  # container size 1: flat
    assert fit.plane_rms < 0.1 / 16  # the linear interpolation of the level set: ~0.05 cell


@pytest.mark.parametrize("k", [1.5, -1.5])
def test_curved_fill_sign_and_size(k):
    """A bowl (k > 0) and a hump of curvature 1.5/m in a 16-cell box: kappa = +k within 10 %."""
    ds = _one_frame(lambda x, y: 0.5 * k * (x**2 + y**2) - k * 0.04)
    fit = D.fit_quadric(D.snapshot_surface(ds, 1))
    assert fit.curvature == pytest.approx(k, rel=0.1)


def test_lab_frame_uses_the_orientation():
    """A surface tilted 20 degrees in the container, seen through R = Rot(y, 20 deg), is level in the lab."""
    slope = math.tan(math.radians(20))
    f = fill_below(lambda x, y: slope * x)
    R = rotation_matrix(np.array([0.0, 1.0, 0.0]), math.radians(20))  # turns +x up by... check the sign below
    ds = run_dataset([f, f], [0, 1], 8, orientations=np.stack([np.eye(3), R]))
    incl = D.fit_quadric(D.snapshot_surface(ds, 1)).inclination_deg
    R2 = rotation_matrix(np.array([0.0, 1.0, 0.0]), math.radians(-20))
    ds2 = run_dataset([f, f], [0, 1], 8, orientations=np.stack([np.eye(3), R2]))
    incl2 = D.fit_quadric(D.snapshot_surface(ds2, 1)).inclination_deg
    assert sorted([incl, incl2]) == pytest.approx([0.0, 40.0], abs=0.15)


def test_free_surface_area():
    flat = fill_below(lambda x, y: 0.013 + 0 * x)  # a partly filled layer
    assert D.free_surface_area(flat, np.ones_like(flat), 1 / 16) == pytest.approx(1.0, rel=1e-9)
    tilted = fill_below(lambda x, y: 0.3 * x + 0.02 * y)
    exact = math.sqrt(1 + 0.3**2 + 0.02**2)
    assert D.free_surface_area(tilted, np.ones_like(tilted), 1 / 16) == pytest.approx(exact, rel=0.05)


def test_distance_is_moved_volume_over_material_volume():
    a = fill_below(lambda x, y: 0.0 * x)
    b = fill_below(lambda x, y: 0.0625 + 0.0 * x)  # one cell higher: 1/16 m^3 more material
    ds = run_dataset([a, b], [0, 8], 8)
    steps, times, d = D._pair_distance(ds, 8)
    assert list(steps) == [8]
    assert d[0] == pytest.approx(0.0625 / (b.sum() / 16**3), rel=1e-12)


def _base(k, spr):
    """The periodic state of phase k: a plane whose tilt swings with the phase."""
    tilt = math.radians(25 + 5 * math.sin(2 * math.pi * k / spr))
    return lambda x, y: math.tan(tilt) * x


def _transient_run(spr=8, revolutions=4, settle_step=12, offset=0.2, every=1, drift=0.0):
    steps = list(range(0, spr * revolutions + 1, every))
    fills = []
    for k in steps:
        # a surface that rises by `bump` at x > 0, less and less until settle_step, and by `drift` more each step
        bump = offset * max(0.0, 1 - k / settle_step) + drift * k
        base = _base(k, spr)
        fills.append(fill_below(lambda x, y, base=base, bump=bump: base(x, y) + bump * (x > 0)))
    return run_dataset(fills, steps, spr)


def test_periodic_after_known_revolutions():
    """States repeat exactly from step 12 = 1.5 revolutions on: d = 0 from step 20, periodic after 2 revolutions."""
    ds = _transient_run()
    per = D.periodicity(ds)
    assert per.period == pytest.approx(2 * math.pi)
    assert per.period_source == "schedule"
    assert per.lag_steps == 8
    late = per.times >= 2 * math.pi * 20 / 8 - 1e-9
    assert np.all(per.distance[late] < 1e-12)
    assert per.distance[~late].min() > per.tolerance
    assert per.periodic_from == pytest.approx(2 * math.pi * 1.5)
    assert per.periodic_after_revolutions == 2
    assert per.verdict.startswith("periodic after 2 revolutions")


def test_tolerance_is_a_hundredth_of_a_cell_over_the_surface():
    ds = _transient_run()
    per = D.periodicity(ds)
    f = ds.fill[-1].values
    volume = float(ds.material_volume.values[-1])
    expected = 0.01 * (1 / 16) * D.free_surface_area(f, np.ones_like(f), 1 / 16) / volume
    assert per.tolerance == pytest.approx(expected)
    assert per.tolerance_cells == D.TOLERANCE_CELLS


def test_not_periodic_when_still_changing():
    ds = _transient_run(drift=0.002)  # 0.03 cell a step
    per = D.periodicity(ds)
    assert per.periodic_after_revolutions is None
    assert per.verdict.startswith("not periodic within this run")


def test_periodic_only_if_below_for_a_whole_period():
    """Settling one step before the end is not enough: d must stay below the tolerance for a whole period."""
    ds = _transient_run(revolutions=3, settle_step=23)  # repeats from step 23: d = 0 only at step 31 > end 24
    assert D.periodicity(ds).periodic_after_revolutions is None


def _settling_run(spr=8, revolutions=3, settle_step=12):
    """A surface that rises less and less until ``settle_step`` and then stands still (lab = container frame)."""
    steps = list(range(0, spr * revolutions + 1))
    fills = [fill_below(lambda x, y, b=0.2 * max(0.0, 1 - k / settle_step): 0.4 * x + b * (x > 0)) for k in steps]
    return run_dataset(fills, steps, spr)


def test_steady_within_less_than_a_period_below_the_tolerance():
    """Still from step 12 on: d = 0 from step 20, 4 steps (half a period) before the end; steady after 2 revolutions.

    The whole-period rule alone would call it not periodic (``test_periodic_only_if_below_for_a_whole_period``).
    """
    per = D.periodicity(_settling_run())
    assert per.steady
    assert per.periodic_from == pytest.approx(2 * math.pi * 1.5)
    assert per.periodic_after_revolutions == 2
    assert per.verdict.startswith("steady after 2 revolutions")


def test_a_swinging_surface_is_not_steady():
    """Periodic but moving in the lab (the tilt swings with the phase): periodic, not steady."""
    per = D.periodicity(_transient_run())
    assert per.periodic_after_revolutions == 2 and not per.steady
    assert not D.steady_from(_transient_run(), 2 * math.pi * 1.5)


def test_lab_surface_distance_is_the_mean_displacement():
    """Two planes a known height apart: the distance is that height along their normal, whatever the sampling."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.4, 0.4, (300, 2))
    slope = math.tan(math.radians(35))
    a = np.column_stack([xy, slope * xy[:, 0]])
    xy2 = rng.uniform(-0.4, 0.4, (250, 2))
    b = np.column_stack([xy2, slope * xy2[:, 0] + 0.01])
    assert D.lab_surface_distance(a, b) == pytest.approx(0.01 * math.cos(math.radians(35)), rel=1e-9)
    assert D.lab_surface_distance(a, a[::-1]) < 1e-12
    assert D.lab_surface_distance(a[:5], b) == math.inf


def test_a_drum_is_reported_steady():
    """A drum turned about its own axis for two revolutions: its surface stands still in the lab from the onset.

    d one period apart is ~1e-11 from 1.25 revolutions on, less than a whole period before the end: the
    whole-period rule says "not periodic within this run", the steady test "steady after 1 revolution".
    """
    from granlab.scene import scene_from_dict
    from granlab.simulation import run_scene

    ds = run_scene(scene_from_dict({
        "container": {"kind": "cylinder", "radius": 0.5, "length": 0.5}, "material": {"fill": 0.4},
        "rotation": {"axis": [0, 1, 0], "revolutions": 2, "steps_per_revolution": 24}, "grid": {"n": 16},
        "output": {"every": 6}}))
    per = D.periodicity(ds)
    assert per.distance[-1] < 1e-3 * per.tolerance
    assert ds.time.values[-1] - per.times[per.distance < per.tolerance][0] < per.period  # under a whole period
    assert per.steady and per.periodic_after_revolutions == 1
    assert per.verdict.startswith("steady after 1 revolution ")
    assert D.diagnose(ds).scalars["steady"] is True


def test_detected_period_when_the_schedule_is_unknown():
    """A schedule that cannot be rebuilt here: the period is found in the data (half a revolution)."""
    spr = 8
    steps = list(range(0, 4 * spr + 1))
    fills = [fill_below(_base(2 * k, spr)) for k in steps]  # the state repeats every 4 steps
    ds = run_dataset(fills, steps, spr, rotation={"kind": "no_such_schedule"})
    assert D.schedule_period(ds) is None
    per = D.periodicity(ds)
    assert per.period_source == "detected"
    assert per.period == pytest.approx(math.pi)
    assert per.periodic_after_revolutions == 0


def test_schedule_periods_from_the_config():
    ds = _transient_run(revolutions=1)
    cfg = json.loads(ds.attrs["scene_config"])
    cfg["rotation"] = {"kind": "wobbled_axis", "ratio": 0.25, "revolutions": 1, "steps_per_revolution": 8}
    ds.attrs["scene_config"] = json.dumps(cfg)
    assert D.schedule_period(ds) == pytest.approx(8 * math.pi)
    cfg["rotation"] = {"kind": "sequence", "revolutions": 1, "steps_per_revolution": 8}
    ds.attrs["scene_config"] = json.dumps(cfg)
    assert D.schedule_period(ds) == pytest.approx(3 * math.pi)


def test_run_shorter_than_two_periods():
    ds = _transient_run(revolutions=1)
    ds.attrs["scene_config"] = ds.attrs["scene_config"].replace('"fixed_axis"', '"wobbled_axis"')
    per = D.periodicity(ds)  # wobbled with the default ratio 1/4: period 4 revolutions, the run has 1
    assert per.period == pytest.approx(8 * math.pi)
    assert len(per.distance) == 0
    assert per.verdict.startswith("not periodic within this run")


def test_diagnose_over_the_last_period():
    ds = _transient_run()
    diag = D.diagnose(ds)
    ph = diag.phase
    assert ph.start == pytest.approx(2 * math.pi * 3)
    assert len(ph.frame_index) == 8 and ph.frame_phase[-1] == pytest.approx(2 * math.pi)
    expected = [25 + 5 * math.sin(2 * math.pi * k / 8) for k in range(25, 33)]
    # the level set's linear interpolation of volume fractions errs by ~0.1 cell at a wall-clipped edge: ~0.3 deg here
    assert ph.inclination_deg == pytest.approx(expected, abs=0.5)
    assert len(ph.step_time) == 8 and list(ph.solver_iterations) == list(range(25, 33))
    s = diag.scalars
    assert s["periodic_after_revolutions"] == 2 and s["period_revolutions"] == 1.0
    assert s["solver_iterations_total"] == sum(range(1, 33))
    assert s["flat_phases"] == 8
    summary = diag.summary()
    json.dumps(summary, allow_nan=False)  # plain JSON
    assert len(summary["phase_series"]["inclination_deg"]) == 8


def test_sweep_table():
    rows = [{"config": {"material": {"fill": f}, "grid": {"n": 8}}, "diagnostics": {"inclination_mean_deg": f * 10}}
            for f in (0.3, 0.5)]
    table = D.sweep_table(rows, ["material.fill", "grid.n", "no.such"], columns=("inclination_mean_deg",))
    assert table == [{"material.fill": 0.3, "grid.n": 8, "no.such": None, "inclination_mean_deg": 3.0},
                     {"material.fill": 0.5, "grid.n": 8, "no.such": None, "inclination_mean_deg": 5.0}]


def test_downhill_narrowing():
    """A surface shaped like a funnel downhill (flow converges) is > 0; turned the other way < 0; a square ~0."""
    slope = math.tan(math.radians(30))
    rng = np.random.default_rng(0)
    s = rng.uniform(-0.5, 0.5, 4000)  # downhill coordinate along -x (x up the slope)
    half = 0.5 - 0.4 * (s + 0.5) / 1.0  # half-width: 0.5 at the top (s = -0.5) down to 0.1 at the bottom
    w = rng.uniform(-1, 1, 4000) * half
    x = -s
    pts = np.stack([x, w, slope * x], axis=1)
    assert D.downhill_narrowing(pts) > 0.3
    assert D.downhill_narrowing(pts * [-1, 1, 1]) > 0.3  # mirrored: still narrows downhill
    widening = np.stack([s, w, slope * s], axis=1)  # now the narrow end is uphill
    assert D.downhill_narrowing(widening) < -0.3
    square = np.stack([x, rng.uniform(-0.5, 0.5, 4000), slope * x], axis=1)
    assert abs(D.downhill_narrowing(square)) < 0.03
    level = square * [1, 1, 0]
    assert math.isnan(D.downhill_narrowing(level))


def _tilted_surface_in_a_trough(a: float, narrows_downhill: bool, n: int = 20, gamma: float = 0.7, sub: int = 4):
    """One snapshot of ``z = -0.05 + gamma x + a (x^2 + y^2)`` (uphill +x) in a vertical trough.

    The trough (a prism, open where ``|y| < w(x)``) is 0.2 wide at one end of the box and
    0.9 at the other: narrow at the downhill end (x = -0.5) when ``narrows_downhill``.
    Fill and open fraction are sampled ``sub**3`` times a cell, so the surface is exact to
    the sampling.
    """
    h, origin, c = box_grid(n)
    offs = (np.arange(sub) + 0.5) / sub - 0.5
    xs = (c[:, None] + offs[None, :] * h).ravel()
    X, Y = np.meshgrid(xs, xs, indexing="xy")
    along = (X + 0.5) if narrows_downhill else (0.5 - X)  # 0 at the narrow end
    inside = np.abs(Y) < 0.1 + 0.35 * along
    below = xs[:, None, None] < (-0.05 + gamma * X + a * (X**2 + Y**2))[None]
    cells = lambda m: m.reshape(n, sub, n, sub, n, sub).mean(axis=(1, 3, 5))  # noqa: E731
    open_frac = cells(np.broadcast_to(inside, below.shape).astype(float))
    fill = cells((below & inside[None]).astype(float))
    ds = run_dataset([fill, fill], [0, 1], 8, n=n)
    ds["open_fraction"] = (("z", "y", "x"), open_frac)
    return ds


@pytest.mark.parametrize("a", [0.3, -0.3])
def test_tilted_bowl_is_convex_and_hump_concave(a):
    """On a slope gamma = 0.7 a bowl (a > 0) is convex, kappa > 0, a hump concave; kappa as the formula says.

    The quadric fitted over the surface of ``gamma x + a (x^2 + y^2)`` has the mean
    curvature of the graph at its middle, ``kappa = a (2 + gamma^2) / (1 + gamma^2)^(3/2)``
    (0.41 /m), to within 10 % (3 % here): the fit averages a curvature that changes across the
    surface, and the points are 1.5 cells from the trough's walls.
    """
    ds = _tilted_surface_in_a_trough(a, narrows_downhill=True)
    fit = D.fit_quadric(D.snapshot_surface(ds, 1))
    assert fit.inclination_deg == pytest.approx(math.degrees(math.atan(0.7)), abs=3.0)
    expected = a * (2 + 0.49) / 1.49**1.5
    assert fit.curvature == pytest.approx(expected, rel=0.1)
    assert D.curvature_word(fit.curvature, 1.0) == ("convex" if a > 0 else "concave")


@pytest.mark.parametrize("a,narrows,agree", [(0.3, True, 1), (-0.3, True, 0), (-0.3, False, 1), (0.3, False, 0)])
def test_the_rule_check_counts_a_converging_bowl_as_agreement(a, narrows, agree):
    """The paper's rule in diagnose(): a bowl in a trough narrowing downhill (the flow converges) agrees,
    a hump there does not; in a trough widening downhill (the flow diverges) the hump agrees."""
    s = D.diagnose(_tilted_surface_in_a_trough(a, narrows_downhill=narrows)).scalars
    assert (s["convex_phases"], s["concave_phases"]) == ((1, 0) if a > 0 else (0, 1))
    assert (s["curvature_min"] > 0) is (a > 0)
    assert s["paper_rule_phases"] == 1 and s["paper_rule_agree"] == agree


def test_paper_rule_counts():
    words = ["convex", "concave", "convex", "flat", "concave", "unknown", "convex"]
    narrowing = [0.2, -0.3, -0.1, 0.5, 0.01, 0.4, math.nan]
    # judged: the first three (the flat, unknown, NaN and |q| < NARROWING_MIN ones are not); agree: the first two
    assert D.paper_rule(words, narrowing) == (3, 2)
