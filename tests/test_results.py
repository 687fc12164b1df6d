"""granlab.open_study and granlab.records: a study's runs as one dataset and as a table."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import granlab
from granlab.diagnostics import diagnose
from granlab.results import DIAGNOSTICS, ResultsError
from granlab.store import Store
from granlab.study import load_study

from conftest import TINY_SCENE_TOML, run_cli

FILLS = [0.3, 0.5]
GAMMAS = [0.6, 0.8]


def _study(folder, sweep: str, name: str):
    path = folder / f"{name}.toml"
    path.write_text(f'[study]\nname = "{name}"\n' + TINY_SCENE_TOML.replace("[material]\ngamma = 0.7\nfill = 0.5\n", "")
                    + sweep + '\n[store]\npath = "store"\n')
    return path


@pytest.fixture(scope="module")
def product(tmp_path_factory):
    folder = tmp_path_factory.mktemp("results")
    path = _study(folder, f'[sweep]\n"material.fill" = {FILLS}\n"material.gamma" = {GAMMAS}\n', "grid")
    status, out, err = run_cli(["study", str(path), "-q", "--no-report"])
    assert status == 0, err
    return path


def _direct(path):
    """{(fill, gamma): the run dataset, loaded} straight from the store."""
    study = load_study(path)
    store = Store(study.store_path)
    out = {}
    for scene in study.runs:
        with store.open(store.key(scene)) as ds:
            out[(scene.fill, scene.gamma)] = ds.load()
    return out


def test_a_product_sweep_has_one_dimension_per_key(product):
    ds = granlab.open_study(product)
    assert ds["material_volume"].dims == ("material.fill", "material.gamma", "step")
    assert list(ds["material.fill"].values) == FILLS and list(ds["material.gamma"].values) == GAMMAS
    direct = _direct(product)
    store = Store(product.parent / "store")
    for (fill, gamma), run in direct.items():
        cell = ds.sel({"material.fill": fill, "material.gamma": gamma})
        assert cell.key.item() == run.attrs["store_key"] and cell.status.item() == "complete"
        np.testing.assert_array_equal(cell.material_volume.values, run.material_volume.values)
        np.testing.assert_array_equal(cell.solver_iterations.values, run.solver_iterations.values)
        scalars = diagnose(run).scalars
        for name in DIAGNOSTICS:
            expected = np.nan if scalars[name] is None else scalars[name]
            np.testing.assert_equal(float(cell[name]), expected, err_msg=name)
        assert cell.verdict.item() == scalars["verdict"]
        assert store.is_complete(cell.key.item())
    np.testing.assert_allclose(ds.time.values, next(iter(direct.values())).time.values)
    assert ds.attrs["runs_complete"] == 4 and ds.attrs["sweep_mode"] == "product"


def test_a_store_folder_gives_the_same_dataset(product):
    from_file = granlab.open_study(product)
    from_store = granlab.open_study(product.parent / "store")
    xr.testing.assert_identical(from_file.drop_attrs(), from_store.drop_attrs())


def test_fills_are_lazy_and_exact(product):
    ds = granlab.open_study(product, fills=True, diagnostics=False)
    assert ds.fill.dims == ("material.fill", "material.gamma", "frame", "z", "y", "x")
    assert hasattr(ds.fill.data, "dask")  # not read yet
    for (fill, gamma), run in _direct(product).items():
        lazy = ds.fill.sel({"material.fill": fill, "material.gamma": gamma})
        np.testing.assert_array_equal(lazy.values, run.fill.values)
        np.testing.assert_array_equal(ds.frame_step.sel({"material.fill": fill, "material.gamma": gamma}).values,
                                      run.frame.values)


def test_a_zip_sweep_is_one_run_dimension(product):
    path = _study(product.parent, f'[sweep]\nmode = "zip"\n"material.fill" = {FILLS}\n"material.gamma" = {GAMMAS}\n',
                  "paired")  # the same configurations as two of the grid's runs: nothing new to run
    ds = granlab.open_study(path, diagnostics=False)
    assert ds.material_volume.dims == ("run", "step")
    assert list(ds["material.fill"].values) == FILLS and list(ds["material.gamma"].values) == GAMMAS
    grid = granlab.open_study(product, diagnostics=False)
    for i, (fill, gamma) in enumerate(zip(FILLS, GAMMAS)):
        expected = grid.sel({"material.fill": fill, "material.gamma": gamma})
        np.testing.assert_array_equal(ds.material_volume.isel(run=i), expected.material_volume)


def test_a_run_missing_from_the_store_is_nan_and_says_so(product, tmp_path):
    import shutil

    copy = tmp_path / "study"
    shutil.copytree(product.parent, copy)
    ds = granlab.open_study(copy / product.name, diagnostics=False)
    key = ds.key.sel({"material.fill": 0.5, "material.gamma": 0.8}).item()
    store = Store(copy / "store")
    data = store.path_for(key).read_bytes()
    store.path_for(key).write_bytes(data[: len(data) // 2])
    ds = granlab.open_study(copy / product.name)
    cell = ds.sel({"material.fill": 0.5, "material.gamma": 0.8})
    assert cell.status.item() == "broken" and np.isnan(cell.material_volume).all()
    assert np.isnan(float(cell.inclination_mean_deg)) and cell.verdict.item() == ""
    assert ds.attrs["runs_complete"] == 3
    table = granlab.records(copy / "store")
    assert table.set_index("key").loc[key, "status"] == "broken"


def test_records_is_a_table_of_the_runs(product):
    table = granlab.records(product)
    assert len(table) == 4 and list(table["status"]) == ["complete"] * 4
    assert sorted(zip(table["material.fill"], table["material.gamma"])) == [(f, g) for f in FILLS for g in GAMMAS]
    store = Store(product.parent / "store")
    for row in table.itertuples():
        assert row.file_size == store.path_for(row.key).stat().st_size
        assert row.container == "cylinder" and row.n == 8 and row.solver == "alg2"


def test_bad_sources_are_one_clear_error(product, tmp_path):
    with pytest.raises(ResultsError, match="no such study file or store folder"):
        granlab.open_study(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsError, match="no runs recorded in this store"):
        granlab.records(tmp_path / "empty")
    with pytest.raises(ResultsError, match="no runs of study 'other'"):
        granlab.open_study(product.parent / "store", study="other")


def test_a_linked_key_is_one_dimension_and_unequal_steps_keep_time_per_run(tmp_path):
    path = _study(tmp_path, '[sweep]\n"rotation.steps_per_revolution, output.every" = [[12, 3], [24, 6]]\n'
                            '"material.fill" = [0.3, 0.5]\n', "linked")
    status, _, err = run_cli(["study", str(path), "-q", "--no-report"])
    assert status == 0, err
    ds = granlab.open_study(path, diagnostics=False)
    assert ds.material_volume.dims == ("rotation.steps_per_revolution", "material.fill", "step")
    assert list(ds["output.every"].values) == [3, 6] and ds["output.every"].dims == ("rotation.steps_per_revolution",)
    assert ds.sizes["step"] == 13  # half a revolution of 24 steps; the 12-step runs are padded
    assert ds.time.dims == ("rotation.steps_per_revolution", "material.fill", "step")
    short = ds.sel({"rotation.steps_per_revolution": 12, "material.fill": 0.3})
    assert np.isfinite(short.material_volume[:7]).all() and np.isnan(short.material_volume[7:]).all()
    np.testing.assert_allclose(short.time[:7], np.pi * np.arange(7) / 6)
