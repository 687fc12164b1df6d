"""The result store: content keys, atomic writes, records (the index), locks, and the run dataset's provenance."""

from __future__ import annotations

import hashlib
import json
import shutil

import netCDF4
import pytest
import trimesh
import xarray as xr

import granlab.store
from granlab.scene import scene_from_dict
from granlab.store import KEY_LENGTH, Store, StoreError


@pytest.fixture
def scene(tiny_scene_dict):
    return scene_from_dict(tiny_scene_dict, name="tiny")


def mesh_scene(folder, **extra):
    return scene_from_dict({"container": {"kind": "mesh", "path": str(folder / "box.stl"), **extra},
                            "grid": {"n": 8}, "rotation": {"steps_per_revolution": 12, "revolutions": 0.5}})


# -- keys ------------------------------------------------------------------------------


def test_key_follows_the_configuration_and_the_versions(tmp_path, scene, tiny_scene_dict, monkeypatch):
    store = Store(tmp_path / "store")
    key = store.key(scene)
    assert len(key) == KEY_LENGTH and int(key, 16) >= 0
    assert Store(tmp_path / "elsewhere").key(scene) == key  # the store's location is no part of it
    assert store.key(scene_from_dict(tiny_scene_dict, source="other.toml", name="other")) == key
    tiny_scene_dict["material"]["fill"] = 0.4
    assert store.key(scene_from_dict(tiny_scene_dict)) != key
    monkeypatch.setattr(granlab.store, "__version__", "99.0")
    assert store.key(scene) != key  # another granlab: other numbers, another run


def test_key_follows_the_plugin_providers_versions(tmp_path, scene, monkeypatch):
    store = Store(tmp_path)
    key = store.key(scene)
    original = granlab.store.code_versions

    def bumped(s):
        return {**original(s), "container_provider": "granlab 0.2.0"}

    monkeypatch.setattr(granlab.store, "code_versions", bumped)
    assert store.key(scene) != key


def test_mesh_key_depends_on_the_file_content_not_its_location(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    one.mkdir()
    two.mkdir()
    trimesh.creation.box(extents=(1.0, 0.6, 0.4)).export(one / "box.stl")
    shutil.copy(one / "box.stl", two / "box.stl")
    a, b = mesh_scene(one), mesh_scene(two)
    assert a.config["container"]["path"] != b.config["container"]["path"]  # provenance keeps where it was read
    assert a.content_config() == b.content_config()
    assert a.content_config()["container"]["path"] == "sha256:" + a.config["container"]["sha256"]
    store = Store(tmp_path / "store")
    assert store.key(a) == store.key(b)
    trimesh.creation.box(extents=(1.0, 0.6, 0.5)).export(two / "box.stl")
    assert store.key(mesh_scene(two)) != store.key(a)
    assert store.key(mesh_scene(one, scale=2.0)) != store.key(a)


# -- writing and reading ---------------------------------------------------------------


def test_nothing_is_created_until_a_run_is_written(tmp_path, scene):
    store = Store(tmp_path / "store")
    key = store.key(scene)
    assert not store.is_complete(key) and store.records() == [] and store.record(key) is None
    assert not (tmp_path / "store").exists()
    with pytest.raises(StoreError, match="is not complete \\(not in the store\\)"):
        store.open(key)


def test_run_writes_dataset_then_record(tmp_path, scene):
    store = Store(tmp_path / "store")
    scene.swept = {"material.fill": 0.5}
    record = store.run(scene, study="tiny")
    key = store.key(scene)
    assert record["status"] == "complete" and record["key"] == key
    assert store.is_complete(key)
    assert store.path_for(key) == tmp_path / "store" / f"{key}.nc"
    assert sorted(p.name for p in (tmp_path / "store").iterdir()) == [".locks", f"{key}.json", f"{key}.nc"]
    (on_disk,) = store.records()
    assert on_disk == json.loads(store.record_path(key).read_text())
    assert on_disk["config"] == scene.config and on_disk["swept"] == {"material.fill": 0.5}
    assert on_disk["study"] == "tiny" and on_disk["n_steps"] == 6
    for field in ("started", "finished", "wall_seconds", "setup_seconds", "loop_seconds", "host", "pid", "versions"):
        assert field in on_disk, field
    with store.open(key) as ds:
        assert ds.attrs["store_key"] == key and json.loads(ds.attrs["swept"]) == {"material.fill": 0.5}
        assert ds.attrs["scene_sha256"] == scene.sha256
    # a complete run is not run again unless forced
    assert store.run(scene)["status"] == "skipped"
    assert store.run(scene, force=True)["status"] == "complete"


def test_run_dataset_provenance(tmp_path, scene):
    """Every item of a record's provenance: versions of granlab and the plugins, git commit, Python/numpy/numba, host, times."""
    store = Store(tmp_path)
    store.run(scene)
    with store.open(store.key(scene)) as ds:
        attrs = ds.attrs
    for name in ("granlab_version", "container_provider", "schedule_provider", "solver_provider", "python_version",
                 "numpy_version", "numba_version", "host", "start_time", "end_time", "wall_time_seconds", "created"):
        assert attrs.get(name) not in (None, ""), name
    if (granlab.store.Path(granlab.__file__).resolve().parent.parent / ".git").exists():
        assert len(attrs["granlab_git_commit"]) == 40 and attrs["granlab_git_dirty"] in ("yes", "no")
    assert attrs["start_time"] <= attrs["end_time"]
    assert attrs["wall_time_seconds"] >= attrs["loop_seconds"]


def test_a_dataset_without_its_complete_mark_is_not_complete(tmp_path, scene):
    store = Store(tmp_path)
    key = store.key(scene)
    store.run(scene)
    record = store.record(key)
    store.write_record(key, {**record, "status": "running"})  # killed between the rename and the mark
    assert not store.is_complete(key)
    assert store.records()[0]["status"] == "interrupted"  # nobody holds its lock
    assert store.run(scene)["status"] == "complete"
    store.path_for(key).unlink()  # a lost dataset is not complete either, whatever its record says
    assert not store.is_complete(key)


def test_leftover_temporaries_are_removed_when_the_run_is_taken(tmp_path, scene):
    store = Store(tmp_path)
    key = store.key(scene)
    (tmp_path / f".{key}.nc.x1y2.tmp").write_bytes(b"half a netCDF file")
    (tmp_path / f".{key}.json.x1y2.tmp").write_text("{")
    store.run(scene)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".locks", f"{key}.json", f"{key}.nc"]
    xr.open_dataset(store.path_for(key)).close()


def test_a_run_held_by_another_is_busy_or_waited_for(tmp_path, scene):
    store = Store(tmp_path)
    key = store.key(scene)
    with store.lock(key) as held:
        assert held
        store.write_record(key, {"key": key, "status": "running"})
        assert store.records()[0]["status"] == "running"  # its lock is held: really running
        assert store.run(scene, wait=False)["status"] == "busy"
    assert store.run(scene, wait=False)["status"] == "complete"


def test_failed_run_is_recorded(tmp_path, tiny_scene_dict):
    tiny_scene_dict["solver"].update(max_iterations=1, on_failure="raise")
    scene = scene_from_dict(tiny_scene_dict)
    store = Store(tmp_path)
    record = store.run(scene)
    assert record["status"] == "failed" and record["error"].startswith("SolverError")
    assert store.record(store.key(scene))["status"] == "failed"
    assert not store.path_for(store.key(scene)).exists()


def test_a_store_that_is_a_file_is_refused(tmp_path, scene):
    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match="must be a folder"):
        Store(tmp_path / "file").run(scene)


# -- damaged datasets --------------------------------------------------------------------


def _truncate(path, keep=0.5):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def test_the_record_holds_the_datasets_size_and_checksum(tmp_path, scene):
    store = Store(tmp_path)
    record = store.run(scene)
    path = store.path_for(record["key"])
    assert record["file_size"] == path.stat().st_size
    assert record["file_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert store.damage(record["key"]) is None and store.damage(record["key"], verify=True) is None


def test_a_truncated_dataset_is_broken_and_is_rerun(tmp_path, scene):
    store = Store(tmp_path)
    key = store.run(scene)["key"]
    _truncate(store.path_for(key))
    assert not store.is_complete(key)
    record = store.record(key)
    assert record["status"] == "broken" and "truncated or replaced" in record["error"]
    assert [r["status"] for r in store.records()] == ["broken"]
    with pytest.raises(StoreError, match="is not complete \\(broken: dataset .* bytes, its record says"):
        store.open(key)
    assert store.run(scene)["status"] == "complete"  # rerun, not skipped
    assert store.is_complete(key)


def test_a_missing_or_unreadable_dataset_is_broken(tmp_path, scene):
    store = Store(tmp_path)
    key = store.run(scene)["key"]
    path = store.path_for(key)
    size = path.stat().st_size
    path.write_bytes(b"\0" * size)  # the recorded size, but not netCDF
    assert store.record(key)["status"] == "broken" and "not readable as netCDF" in store.record(key)["error"]
    path.unlink()
    assert store.record(key)["status"] == "broken" and "is missing" in store.record(key)["error"]


def test_verify_compares_the_checksum(tmp_path, scene):
    store = Store(tmp_path)
    key = store.run(scene)["key"]
    path = store.path_for(key)
    size = path.stat().st_size
    with netCDF4.Dataset(path, "a") as nc:  # edited in place: same size, still opens; only the checksum sees it
        nc["material_volume"][0] = 123.0
    assert path.stat().st_size == size
    assert Store(tmp_path).is_complete(key)
    verified = Store(tmp_path, verify=True)
    assert not verified.is_complete(key)
    assert "SHA-256" in verified.record(key)["error"]


def test_study_reruns_a_broken_run_and_report_lists_it(tmp_path, tiny_scene_file):
    from conftest import run_cli

    study = tmp_path / "tiny.toml"
    study.write_text(tiny_scene_file.read_text() + '\n[sweep]\n"material.fill" = [0.3, 0.5]\n[store]\npath = "store"\n')
    status, out, err = run_cli(["study", str(study), "--quiet", "--no-report"])
    assert status == 0, err
    store = Store(tmp_path / "store")
    first = sorted(store.path.glob("*.nc"))[0]
    _truncate(first)
    status, out, err = run_cli(["report", str(study), "--no-images", "--out", str(tmp_path / "report")])
    assert status == 0, err
    assert "1 of 2 runs are not complete" in err
    page = (tmp_path / "report" / "index.html").read_text()
    assert "broken" in page and "truncated or replaced" in page
    status, out, err = run_cli(["study", str(study), "--quiet", "--no-report"])
    assert status == 0, err
    assert "1 broken (its dataset is damaged; rerun)" in out and "ran 1 run" in out
    assert all(store.is_complete(store.key(s)) for s in __import__("granlab.study").study.load_study(study).runs)


# -- granlab store ----------------------------------------------------------------------------


@pytest.fixture
def two_runs(tmp_path, tiny_scene_file):
    from conftest import run_cli

    study = tmp_path / "pair.toml"
    study.write_text(tiny_scene_file.read_text() + '\n[sweep]\n"material.fill" = [0.3, 0.5]\n[store]\npath = "store"\n')
    status, _, err = run_cli(["study", str(study), "--quiet", "--no-report"])
    assert status == 0, err
    store = Store(tmp_path / "store")
    return store, sorted(store.records(), key=lambda r: r["name"])


def test_store_ls_lists_runs_with_keys_status_size_and_scene(two_runs):
    from conftest import run_cli

    store, records = two_runs
    status, out, err = run_cli(["store", "ls", str(store.path)])
    assert status == 0, err
    lines = out.splitlines()
    assert lines[0].startswith(f"{records[0]['key']}  complete") and "pair_1 [material.fill=0.3]" in lines[0]
    assert "cylinder n=8 0.5 rev x 12 steps alg2 fill=0.3" in lines[0]
    assert lines[-1].startswith(f"2 runs in {store.path}: 2 complete; ")
    status, out, _ = run_cli(["store", "ls", str(store.path), "--json"])
    assert [r["key"] for r in json.loads(out)] == [r["key"] for r in records]  # by study and name, like the lines


def test_store_show_takes_a_key_prefix(two_runs):
    from conftest import run_cli

    store, records = two_runs
    key = records[1]["key"]
    status, out, err = run_cli(["store", "show", str(store.path), key[:6]])
    assert status == 0, err
    assert f"key                {key}" in out and "status             complete" in out
    assert f"file_sha256        {records[1]['file_sha256']}" in out and "dataset" in out
    status, _, err = run_cli(["store", "show", str(store.path), "ffffffff"])
    assert status == 2 and err == f"granlab: error: {store.path}: no run with a key starting ffffffff\n"


def test_store_verify_finds_a_changed_dataset(two_runs):
    from conftest import run_cli

    store, records = two_runs
    status, out, _ = run_cli(["store", "verify", str(store.path)])
    assert status == 0 and out.splitlines()[-1] == f"verified 2 datasets in {store.path}: 2 ok, 0 broken"
    with netCDF4.Dataset(store.path_for(records[0]["key"]), "a") as nc:
        nc["material_volume"][0] = 1.0  # same size: only the checksum tells
    status, out, _ = run_cli(["store", "verify", str(store.path)])
    assert status == 1
    assert f"BROKEN  {records[0]['key']}  pair_1: dataset" in out and "SHA-256" in out
    assert "1 ok, 1 broken" in out


def test_store_rm_asks_or_takes_yes(two_runs, monkeypatch):
    import io

    from conftest import run_cli

    store, records = two_runs
    key = records[0]["key"]
    status, _, err = run_cli(["store", "rm", str(store.path), key[:8]])  # stdin is no terminal: refuse
    assert status == 2 and "give --yes to confirm" in err and store.is_complete(key)

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr("sys.stdin", Terminal("n\n"))
    status, out, _ = run_cli(["store", "rm", str(store.path), key])
    assert status == 0 and "nothing removed" in out and store.is_complete(key)
    monkeypatch.setattr("sys.stdin", Terminal("y\n"))
    status, out, _ = run_cli(["store", "rm", str(store.path), key])
    assert status == 0 and f"removed 1 run from {store.path}" in out
    assert store.record(key) is None and not store.path_for(key).exists()
    assert store.is_complete(records[1]["key"])  # the other run is untouched


def test_store_rm_by_status(two_runs):
    from conftest import run_cli

    store, records = two_runs
    path = store.path_for(records[1]["key"])
    path.write_bytes(path.read_bytes()[:100])
    status, out, err = run_cli(["store", "rm", str(store.path), "--status", "broken", "--yes"])
    assert status == 0, err
    assert [r["key"] for r in store.records()] == [records[0]["key"]]


def test_store_command_on_a_missing_folder_is_one_line(tmp_path):
    from conftest import run_cli

    status, _, err = run_cli(["store", "ls", str(tmp_path / "none")])
    assert status == 2 and err == f"granlab: error: {tmp_path / 'none'}: not a result store folder (no such folder)\n"


def test_report_lists_a_run_damaged_inside_and_reports_the_others(tmp_path, tiny_scene_file):
    from conftest import run_cli

    study = tmp_path / "tiny.toml"
    study.write_text(tiny_scene_file.read_text() + '\n[sweep]\n"material.fill" = [0.3, 0.5]\n[store]\npath = "store"\n')
    assert run_cli(["study", str(study), "--quiet", "--no-report"])[0] == 0
    store = Store(tmp_path / "store")
    path = sorted(store.path.glob("*.nc"))[0]
    data = bytearray(path.read_bytes())
    a, b = len(data) // 3, 2 * len(data) // 3
    data[a:b] = bytes(b - a)  # the middle third zeroed
    path.write_bytes(bytes(data))  # the recorded size and signature: only opening it, or --verify, tells
    assert store.is_complete(path.stem) and not Store(store.path, verify=True).is_complete(path.stem)
    status, out, err = run_cli(["report", str(study), "--no-images", "--out", str(tmp_path / "report")])
    assert status == 0, err
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    statuses = sorted(r["status"].split(" ")[0] for r in summary["runs"])
    assert statuses == ["broken", "complete"]


def test_a_record_from_before_sizes_were_recorded_is_still_complete(tmp_path, scene):
    store = Store(tmp_path)
    record = store.run(scene)
    key = record["key"]
    old = {k: v for k, v in store.record(key).items() if k not in ("file_size", "file_sha256")}
    store.write_record(key, old)
    assert store.is_complete(key) and Store(tmp_path, verify=True).is_complete(key)
    store.path_for(key).write_bytes(b"not netCDF at all")  # the signature is still checked
    assert store.record(key)["status"] == "broken"
