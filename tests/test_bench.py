"""Work-precision reports (granlab.reports.bench, granlab bench) and the sweep forms the bench and stress studies use."""

from __future__ import annotations

import json
import math
import os
import textwrap

import pytest

from conftest import run_cli
from granlab.reports.bench import configurations, mark_pareto, pareto
from granlab.study import StudyError, load_study

TINY_BENCH = textwrap.dedent("""\
    [study]
    name = "bench_tiny"
    description = "tiny work precision"
    report = "bench"

    [container]
    kind = "cylinder"
    radius = 1.0

    [material]
    gamma = 0.7
    fill = 0.5

    [rotation]
    kind = "fixed_axis"
    axis = [0.0, 1.0, 0.0]
    revolutions = 1.25
    steps_per_revolution = 16

    [grid]
    n = 8

    [solver]
    kind = "alg2"

    [output]
    every = 2

    [sweep]
    "container, rotation.axis" = [
      [{kind = "cylinder", radius = 1.0, length = 1.0}, [0.0, 1.0, 0.0]],
      [{kind = "sphere", radius = 1.0}, [1.0, 2.0, 1.0]],
    ]
    "grid.n, output.every" = [[8, 2], [10, 4]]
    """)


def test_pareto_front_keeps_what_nothing_beats():
    points = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (4.0, 1.0), (0.5, 9.0), (2.0, 3.0)]
    assert pareto(points) == [4, 0, 1, 3]
    rows = [{"status": "complete", "case": c, "settings": s, "solver": "alg2", "n": 8, "steps_per_revolution": 16,
             "seconds_per_revolution": t, "inclination_error_deg": e, "rms_exact_cells": 0.1, "unconverged_steps": 0}
            for c, s, t, e in [("a", "x", 1.0, 2.0), ("a", "y", 2.0, 1.0), ("a", "z", 3.0, 3.0),
                               ("b", "x", 1.0, 4.0), ("b", "y", 2.0, 0.5), ("b", "z", 3.0, 0.1)]]
    mark_pareto(rows)
    assert [r["pareto"] for r in rows] == [True, True, False, True, True, True]
    configs = {c["settings"]: c for c in configurations(rows)}
    assert configs["x"]["inclination_error_deg"] == 4.0 and configs["y"]["inclination_error_deg"] == 1.0
    assert configs["z"]["seconds_per_revolution"] == 3.0
    assert configs["x"]["pareto"] and configs["y"]["pareto"] and not configs["z"]["pareto"]


def test_linked_keys_and_whole_sections_sweep(tmp_path):
    path = tmp_path / "bench_tiny.toml"
    path.write_text(TINY_BENCH + 'solver = [{kind = "alg2"}, {kind = "alg2", tol_dual = 2e-2}]\n')
    study = load_study(path)
    assert study.report == "bench" and len(study.runs) == 8
    first, last = study.runs[0], study.runs[-1]
    assert first.container.kind == "cylinder" and first.config["rotation"]["axis"] == [0.0, 1.0, 0.0]
    assert last.container.kind == "sphere" and last.config["rotation"]["axis"] == [1.0, 2.0, 1.0]
    assert "length" not in last.config["container"]  # the section is replaced, not merged
    assert (last.n, last.output_every, last.solver_options.get("tol_dual")) == (10, 4, 2e-2)
    assert last.swept["grid.n"] == 10 and last.swept["solver"] == {"kind": "alg2", "tol_dual": 2e-2}


@pytest.mark.parametrize("sweep, key, fragment", [
    ('"grid.n, output.every" = [[8, 2], [10]]', "sweep.grid.n, output.every", "lists of 2 values"),
    ('container = ["sphere"]', "sweep.container", "takes tables"),
    ('"grid.n, materal.fill" = [[8, 0.3]]', "sweep.grid.n, materal.fill", "unknown section 'materal'"),
    ('container = [{kind = "sphere", radius = -1.0}]', "container.radius", "from [sweep] container"),
])
def test_bad_sweep_forms_are_one_clear_error(tmp_path, sweep, key, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(TINY_BENCH.split("[sweep]")[0] + "[sweep]\n" + sweep + "\n")
    with pytest.raises(StudyError if "sweep." in key else Exception) as err:
        load_study(path)
    assert key in str(err.value) and fragment in str(err.value)


def test_set_refuses_a_key_a_whole_section_sweep_sets(tmp_path):
    path = tmp_path / "bench_tiny.toml"
    path.write_text(TINY_BENCH)
    with pytest.raises(StudyError, match="is swept"):
        load_study(path, overrides=["container.radius=2.0"])
    with pytest.raises(StudyError, match="is swept"):
        load_study(path, overrides=["output.every=3"])


def test_unknown_report_kind_is_refused(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text(TINY_BENCH.replace('report = "bench"', 'report = "benc"'))
    with pytest.raises(StudyError, match="did you mean 'bench'"):
        load_study(path)


@pytest.fixture(scope="module")
def bench_study(tmp_path_factory):
    """The tiny bench study run through granlab study: it writes the bench report at the end."""
    folder = tmp_path_factory.mktemp("bench")
    path = folder / "bench_tiny.toml"
    path.write_text(TINY_BENCH)
    here = os.getcwd()
    os.chdir(folder)  # the report goes to reports/<study name> in the working directory
    try:
        status, out, err = run_cli(["study", str(path), "--store", str(folder / "store"), "-q"])
    finally:
        os.chdir(here)
    return folder, path, status, out, err


def test_granlab_study_writes_the_bench_report(bench_study):
    folder, path, status, out, err = bench_study
    assert status == 0, err
    assert f"report: {folder / 'reports' / 'bench_tiny' / 'index.html'}" in out
    _check_report(folder / "reports" / "bench_tiny")


def _check_report(report):
    for name in ("index.html", "table.md", "summary.json", "work_precision.png"):
        assert (report / name).is_file(), name
    summary = json.loads((report / "summary.json").read_text())
    assert summary["generator"] == "granlab bench"
    runs = summary["runs"]
    assert len(runs) == 4 and all(r["status"] == "complete" for r in runs)
    for r in runs:
        assert 0 <= r["inclination_error_deg"] < 5.0
        assert r["rms_exact_cells"] < 0.5 and r["mass_drift"] < 1e-12
        assert r["seconds_per_revolution"] > 0 and r["unconverged_steps"] == 0
        assert [round(w, 6) for w in r["window_revolutions"]] == [0.375, 1.25] if r["n"] == 8 else True
    assert any(r["pareto"] for r in runs)
    assert {c["settings"] for c in summary["configurations"]} == {"alg2 n=8 spr=16", "alg2 n=10 spr=16"}
    table = (report / "table.md").read_text()
    assert "sphere, fill 0.5, axis [1, 2, 1]" in table and "**yes**" in table


def test_granlab_bench_rewrites_from_the_store_and_refuses_a_foreign_folder(bench_study, tmp_path):
    folder, path, status, _, _ = bench_study
    out = tmp_path / "again"
    status, stdout, err = run_cli(["bench", str(path), "--store", str(folder / "store"), "--out", str(out)])
    assert status == 0, err
    assert "measured bench_tiny_1" in stdout
    _check_report(out)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    status, _, err = run_cli(["bench", str(path), "--store", str(folder / "store"), "--out", str(foreign)])
    assert status == 2 and "not a granlab report folder" in err
    assert (foreign / "notes.txt").read_text() == "mine"


def test_granlab_bench_lists_missing_runs(bench_study, tmp_path):
    _, path, _, _, _ = bench_study
    (tmp_path / "empty").mkdir()
    status, _, err = run_cli(["bench", str(path), "--store", str(tmp_path / "empty"), "--out", str(tmp_path / "r")])
    assert status == 0, err
    runs = json.loads((tmp_path / "r" / "summary.json").read_text())["runs"]
    assert [r["status"] for r in runs] == ["not in the store"] * 4
    assert all(math.isfinite(r["n"]) for r in runs)


def test_the_committed_bench_studies_load():
    from pathlib import Path

    studies = Path(__file__).resolve().parent.parent / "studies"
    sizes = {}
    for name in ("bench_newton", "bench_alg2", "bench_tolerance"):
        try:
            study = load_study(studies / f"{name}.toml")
        except StudyError as e:  # pragma: no cover - a solver's options renamed
            pytest.fail(str(e))
        assert study.report == "bench"
        sizes[name] = len(study.runs)
        assert max(s.n for s in study.runs if s.solver_kind == "alg2") <= 48 if name != "bench_newton" else True
    assert sizes == {"bench_newton": 108, "bench_alg2": 48, "bench_tolerance": 36}
