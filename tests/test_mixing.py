"""Mixing measures (granlab.mixing) and the dataset contract of a run with species."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr

from granlab.dataset import write_dataset
from granlab.mixing import MixingMeter, block_sums, fit_tau_bias, segregated_variance, variance
from granlab.simulation import run_scene


def field(shape=(6, 7, 5), count=3, seed=0):
    rng = np.random.default_rng(seed)
    n = int(np.prod(shape))
    index = np.sort(rng.choice(n, size=n * 2 // 3, replace=False))
    fill = rng.uniform(0.0, 1.0, index.size)
    fill[::7] = 0.0
    share = rng.dirichlet(np.ones(count), size=index.size).T
    return shape, index, share * fill


def test_pure_cells_have_the_segregated_variance_and_intensity_one():
    shape, index, v = field()
    labels = np.argmax(v, axis=0)
    pure = np.zeros_like(v)
    pure[labels, np.arange(v.shape[1])] = v.sum(axis=0)
    meter = MixingMeter(shape, index, 2, pure)
    assert variance(pure, pure.sum(axis=0)) == pytest.approx(segregated_variance(pure.sum(axis=1)), rel=1e-12)
    assert meter.intensity(pure, pure.sum(axis=0)) == pytest.approx(1.0, rel=1e-12)
    assert meter.lacey(pure, pure.sum(axis=0)) >= 0.0


def test_a_uniform_mixture_has_intensity_zero_and_lacey_one():
    shape, index, v = field()
    fill = v.sum(axis=0)
    p = np.array([0.2, 0.3, 0.5])
    mixed = p[:, None] * fill
    start = np.zeros_like(v)
    start[np.arange(fill.size) % 3, np.arange(fill.size)] = fill
    meter = MixingMeter(shape, index, 2, start)
    assert meter.intensity(mixed, fill) == pytest.approx(0.0, abs=1e-15)
    assert meter.lacey(mixed, fill) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("sample", [1, 2, 3])
def test_lacey_samples_are_blocks_of_the_grid(sample):
    shape, index, v = field()
    fill = v.sum(axis=0)
    meter = MixingMeter(shape, index, sample, v)
    grid_v = block_sums(meter.grid(v), sample).reshape(v.shape[0], -1)
    grid_f = block_sums(meter.grid(fill), sample).ravel()
    expected = 1.0 - variance(grid_v, grid_f) / segregated_variance(v.sum(axis=1))
    assert meter.lacey(v, fill) == pytest.approx(expected, rel=1e-12)
    if sample == 1:  # one-cell samples: the cell-scale variance
        assert meter.lacey(v, fill) == pytest.approx(1 - variance(v, fill) / segregated_variance(v.sum(axis=1)))


def test_measures_of_the_changed_cells_are_the_full_passes_to_round_off():
    """A run's measures (``measure_changed``: partial sums recomputed only where the fill changed) against the full
    passes after every one of a series of steps that each change a few cells' fill and species (some emptied, some
    filled from empty), in groups of cells and samples apart from each other."""
    rng = np.random.default_rng(7)
    shape = (9, 10, 140)  # 6000 open cells: trees of partial sums five levels deep
    index = np.sort(rng.choice(int(np.prod(shape)), 6000, replace=False))
    v = rng.random((3, index.size)) * (rng.random((3, index.size)) < 0.6)
    v[0] += 0.01
    meter = MixingMeter(shape, index, 2, v)
    listed = MixingMeter(shape, index, 2, v)  # told which cells changed, as a run's transport tells it
    cells = None
    for step in range(12):
        fill = v.sum(axis=0)
        got = meter.measure_changed(v, fill)
        full = meter.intensity_and_lacey(v, fill)
        assert got == pytest.approx(full, rel=1e-12, abs=1e-14), step
        assert listed.measure_changed(v, fill, cells) == got, step
        np.testing.assert_allclose(meter.totals, v.sum(axis=1), rtol=1e-13)  # the species' volumes, summed alike
        cells = rng.choice(index.size, 40, replace=False)
        v = v.copy()
        v[:, cells] = rng.random((3, 40)) * (rng.random(40) < 0.8)
    assert abs(got[0] - meter.intensity_and_lacey(v, v.sum(axis=0))[0]) > 1e-6  # the last change was not measured


def test_fit_recovers_tau_and_bias():
    t = np.linspace(0, 20, 401)
    moved = np.r_[np.zeros(40), np.ones(361)]
    y = np.where(t < t[40], 1.0, 0.15 + 0.85 * np.exp(-(t - t[39]) / 3.5))
    tau, bias = fit_tau_bias(t, y, moved)
    assert tau == pytest.approx(3.5, rel=1e-6) and bias == pytest.approx(0.15, abs=1e-6)
    assert all(math.isnan(x) for x in fit_tau_bias(t, np.ones_like(t), moved))
    assert all(math.isnan(x) for x in fit_tau_bias(t, y, np.zeros_like(t)))


SCENE = {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "material": {"fill": 0.6},
         "grid": {"n": 12}, "solver": {"kind": "newton"}, "output": {"every": 8},
         "rotation": {"axis": [0, 1, 0], "steps_per_revolution": 24, "revolutions": 1},
         "species": {"kind": "halves", "normal": [1, 0, 0], "names": ["red", "blue"], "sample": 3}}


@pytest.fixture(scope="module")
def mixing_run():
    return run_scene(SCENE)


def test_dataset_has_the_species_contract(mixing_run, tmp_path):
    ds = mixing_run
    assert list(ds["species"].values) == ["red", "blue"]
    c = ds["concentration"]
    assert c.dims == ("frame", "species", "z", "y", "x") and c.dtype == np.float32
    filled = ds["fill"] > 0
    total = c.sum("species")
    assert float(abs(total.where(filled) - 1).max()) < 1e-6 and float(total.where(~filled, 0).max()) == 0.0
    assert float(c.min()) >= 0 and float(c.max()) <= 1
    for name in ("species_volume", "segregation_intensity", "lacey_index", "unreached_volume", "pooled_volume"):
        assert ds[name].dims[0] == "time"
    v = ds["species_volume"].values
    assert np.abs(v - v[0]).max() <= 1e-12 * v[0].sum()
    assert np.allclose(v.sum(axis=1), ds["material_volume"].values, rtol=1e-12)
    assert ds["segregation_intensity"].values[0] == 1.0 and ds["lacey_index"].values[0] == pytest.approx(0, abs=0.05)
    assert ds["segregation_intensity"].values[-1] < 0.9  # a revolution of a drum mixes
    assert ds.attrs["lacey_sample_cells"] == 3
    assert json.loads(ds.attrs["species_config"])["names"] == ["red", "blue"]
    path = write_dataset(ds, tmp_path / "run.nc")
    with xr.open_dataset(path) as back:
        assert back["concentration"].encoding["zlib"] and back["concentration"].dtype == np.float32
        assert np.array_equal(back["concentration"].values, c.values)


def test_a_run_without_species_has_no_species_variables():
    d = {k: v for k, v in SCENE.items() if k != "species"}
    ds = run_scene({**d, "rotation": {**SCENE["rotation"], "revolutions": 0.25}})
    assert "concentration" not in ds and "species" not in ds.coords and "mixing_tau" not in ds.attrs


TINY_STUDY = """
[study]
name = "tiny_mixing"
description = "a drum with red/blue halves, two fills"

[container]
kind = "cylinder"
radius = 0.5
length = 1.0

[rotation]
axis = [0.0, 1.0, 0.0]
revolutions = 1
steps_per_revolution = 16

[grid]
n = 10

[solver]
kind = "newton"

[output]
every = 4

[species]
kind = "halves"
normal = [1.0, 0.0, 0.0]

[sweep]
"material.fill" = [0.4, 0.6]
"""


@pytest.mark.parametrize("pictures", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_report_draws_the_mixing_of_every_run(tmp_path, pictures):
    from granlab.render import rendering_available
    from granlab.reports.standard import write_report
    from granlab.store import Store
    from granlab.runner import run_study
    from granlab.study import load_study

    path = tmp_path / "tiny_mixing.toml"
    path.write_text(TINY_STUDY)
    study = load_study(path)
    store = Store(tmp_path / "store")
    assert not run_study(study, store).failed
    images = pictures and rendering_available()[0]
    out = write_report(study, store, out_dir=tmp_path / "report", images=images)
    summary = json.loads((out / "summary.json").read_text())
    assert [row["run"] for row in summary["mixing"]["table"]] == [r["label"] for r in summary["runs"]]
    for name in ("mixing_curves.png", "tau_bias.png"):
        assert (out / name).stat().st_size > 1000
    page = (out / "index.html").read_text()
    assert "<h2>Mixing</h2>" in page and "tau_bias.png" in page
    for run in summary["runs"]:
        m = run["mixing"]
        assert m["species_drift"] < 1e-12 and 0 < m["final_intensity"] < 1
        assert len(m["series"]["revolutions"]) == len(m["series"]["intensity"]) > 10
        files = ["mixing", "sections"] + (["gif"] if images else [])
        for key in files:
            assert (out / run["dir"] / m["files"][key]).stat().st_size > 1000
        if images:
            assert len(m["files"]["surfaces"]) == 4


def _species_summary(cells: int, steps: int, layer: str = "stratified") -> str:
    """The run summary's species note of a run on ``cells`` cells a side turned ``steps`` steps a revolution."""
    from granlab.mixing.run import species_note

    axis = np.arange(cells) * 0.1
    ds = xr.Dataset(coords={"x": axis, "y": axis, "z": axis},
                    attrs={"species_config": json.dumps({"kind": "halves", "layer": layer}),
                           "steps_per_revolution": steps, "cell_size": 0.1})
    return species_note(ds)


def test_the_run_summary_says_when_a_step_turns_the_rim_by_more_than_the_layer_orders():
    """A step of 2 pi / steps turns the rim, half the grid's widest extent from the axis, by that many cells; the layer
    orders material within a step only to about half a cell (``WEDGE_MAX``), so the summary names a thicker wedge and
    the steps a revolution that keep it below: 32 cells and 60 steps turn the rim by 1.7 cells; 240 steps by 0.42."""
    from granlab.mixing.run import WEDGE_MAX, step_wedge

    assert step_wedge(32, 60) == pytest.approx(16 * 2 * math.pi / 60)
    coarse = _species_summary(32, 60)
    assert "turns the rim by 1.7 cells" in coarse and "steps_per_revolution >= 202" in coarse
    assert step_wedge(32, 202) <= WEDGE_MAX < step_wedge(32, 201)
    assert "rim" not in _species_summary(32, 240)
    assert _species_summary(32, 60, layer="mixed").startswith("species: mixed layer")
