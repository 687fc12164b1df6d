"""Report kinds are plugins: a third-party report registered through the ``granlab_reports`` hook is what a study
that names it gets from ``granlab study`` and ``granlab report``; an unknown name is one line; ``granlab plugins``
lists the kinds.  Also the shared helpers of ``granlab.reports.html`` and the study/runner split."""

from __future__ import annotations

import json
import types

import pytest

import granlab
from granlab import plugins
from granlab.plugins import PluginError, ReportKind, ReportOutcome, registered, registry
from granlab.parameters import Parameter, ParameterError
from granlab.reports import html as H

from conftest import TINY_SCENE_TOML, run_cli

#: the tiny drum of conftest as a one-run study that asks for the plugin's report
STUDY = '[study]\nname = "tally_study"\nreport = "tally"\n\n' + TINY_SCENE_TOML


def _tally(study, store, out_dir, progress, title="tally", strict=False):
    """A third-party report: how many runs are complete, written with granlab's own folder helper."""
    keys = [store.key(scene) for scene in study.runs]
    complete = sum(store.is_complete(k) for k in keys)

    def build(folder):
        H.write_summary(folder, {**H.summary_head("granlab tally", study, store), "complete": complete,
                                 "title": title})
        (folder / "index.html").write_text(H.page(title, [f"<p>{complete} of {len(keys)}</p>"]), encoding="utf-8")

    if progress:
        progress(f"tallied {complete} of {len(keys)}")
    out = H.write_folder(out_dir if out_dir is not None else H.default_out_dir(study), build)
    missing = len(keys) - complete
    return ReportOutcome(out, (f"tally: {missing} missing",), failed=strict and missing > 0)


def _broken(study, store, out_dir, progress):
    raise KeyError("no such column")


def _plugin():
    plugin = types.SimpleNamespace()

    @granlab.hookimpl
    def granlab_reports():
        return [ReportKind(name="tally", writer=_tally, doc="how many runs are complete",
                           parameters=(Parameter("title", str, "tally", "the page's title"),
                                       Parameter("strict", bool, False, "fail when a run is missing"))),
                ReportKind(name="broken", writer=_broken, doc="a report whose writer raises")]

    plugin.granlab_reports = granlab_reports
    return plugin


@pytest.fixture
def tally(tmp_path, monkeypatch):
    """The plugin registered, the study written, the working directory a fresh folder."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "tally_study.toml"
    path.write_text(STUDY)
    with registered(_plugin(), name="tally_reports", package="granlab-tally", version="1.2"):
        yield path


def test_builtin_reports_register_through_the_hook():
    reg = registry()
    assert {"standard", "bench", "stress"} <= set(reg.names("report"))
    for name in ("standard", "bench", "stress"):
        assert reg.report(name).provider.package == "granlab"
    assert [p.name for p in reg.report("standard").parameters] == ["images", "view3d"]
    assert reg.report("standard").options({"images": False}) == {"images": False, "view3d": True}


def test_granlab_study_runs_the_report_the_study_names(tally, tmp_path):
    status, out, err = run_cli(["study", str(tally), "--store", str(tmp_path / "store"), "-q"])
    assert status == 0, (out, err)
    folder = tmp_path / "reports" / "tally_study"
    summary = json.loads((folder / "summary.json").read_text())
    assert (summary["generator"], summary["complete"], summary["title"]) == ("granlab tally", 1, "tally")
    lines = out.splitlines()
    assert "  tallied 1 of 1" in lines and "tally: 0 missing" in lines
    assert lines[-1] == f"report: {folder / 'index.html'}"


def test_granlab_report_rewrites_it_from_the_store_with_options(tally, tmp_path):
    store = tmp_path / "store"
    assert run_cli(["study", str(tally), "--store", str(store), "-q", "--no-report"])[0] == 0
    out_dir = tmp_path / "r"
    status, out, err = run_cli(["report", str(tally), "--store", str(store), "--out", str(out_dir),
                                "--option", 'title="runs done"'])
    assert status == 0, (out, err)
    assert json.loads((out_dir / "summary.json").read_text())["title"] == "runs done"
    # the standard report may replace a folder another kind wrote: both are granlab reports
    assert H.replaceable(out_dir)


def test_a_report_that_fails_its_checks_exits_with_status_1(tally, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    status, out, err = run_cli(["report", str(tally), "--store", str(empty), "--option", "strict=true"])
    assert status == 1 and "tally: 1 missing" in out and err.startswith("granlab: warning: 1 of 1 runs")


def test_report_kind_and_option_errors_are_one_line(tally, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    status, _, err = run_cli(["report", str(tally), "--store", str(empty), "--kind", "talley"])
    assert status == 2 and err.count("\n") == 1
    assert "study.toml: report: unknown report kind 'talley'; did you mean 'tally'? known: " in err
    status, _, err = run_cli(["report", str(tally), "--store", str(empty), "--option", "titel=x"])
    assert status == 2 and err.count("\n") == 1 and "no option 'titel'; did you mean 'title'?" in err
    status, _, err = run_cli(["report", str(tally), "--store", str(empty), "--option", "strict=3"])
    assert status == 2 and "option strict: must be a boolean (true/false), got 3 (an integer)" in err
    # --no-images is the standard report's option: another kind refuses it
    status, _, err = run_cli(["report", str(tally), "--store", str(empty), "--no-images"])
    assert status == 2 and "report 'tally' has no option 'images'" in err


def test_a_writer_that_raises_is_one_line_and_status_1(tally, tmp_path):
    tally.write_text(STUDY.replace('report = "tally"', 'report = "broken"'))
    status, out, err = run_cli(["study", str(tally), "--store", str(tmp_path / "store"), "-q"])
    assert status == 1 and err == f"granlab: error: {tally}: report: broken: KeyError: 'no such column'\n"
    assert "1 of 1 runs complete" in out  # the runs are stored all the same


def test_an_unknown_report_name_is_one_line_naming_the_known_ones(tally, tmp_path):
    tally.write_text(STUDY.replace('report = "tally"', 'report = "taly"'))
    status, out, err = run_cli(["study", str(tally), "--store", str(tmp_path / "store")])
    assert status == 2 and out == "" and err.count("\n") == 1
    assert err == (f"granlab: error: {tally}: study.report: unknown report kind 'taly'; did you mean 'tally'? known: "
                   "bench, broken, standard, stress, tally\n")
    assert not (tmp_path / "store").exists()  # checked before anything runs


def test_the_report_name_is_checked_against_the_registry_without_the_plugin(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(STUDY)
    status, _, err = run_cli(["study", str(path), "--store", str(tmp_path / "store"), "--dry-run"])
    assert status == 2 and "study.report: unknown report kind 'tally'; known: bench, standard, stress" in err


def test_granlab_plugins_lists_report_kinds(tally):
    status, out, _ = run_cli(["plugins"])
    assert status == 0 and "reports:\n" in out
    assert "  tally  [granlab-tally 1.2 (tally_reports)]  how many runs are complete" in out
    assert "      strict               boolean" in out
    assert "  standard  [granlab 0.1.0]  periodic-regime diagnostics" in out
    status, out, _ = run_cli(["plugins", "--json"])
    rows = {row["name"]: row for row in json.loads(out)["reports"]}
    assert {"standard", "bench", "stress", "tally", "broken"} <= set(rows)
    assert [p["name"] for p in rows["tally"]["parameters"]] == ["title", "strict"]


def test_a_report_kind_needs_a_writer():
    with pytest.raises(PluginError, match="needs a writer"):
        ReportKind(name="nothing")


def test_options_are_checked_and_defaulted():
    kind = ReportKind(name="k", writer=_tally, parameters=(Parameter("title", str, "t"),
                                                          Parameter("strict", bool, False)))
    assert kind.options({}) == {"title": "t", "strict": False}
    with pytest.raises(ParameterError, match="must be a string"):
        kind.options({"title": 1})


# -- granlab.reports.html --------------------------------------------------------------------


def test_write_folder_replaces_a_report_and_refuses_anything_else(tmp_path):
    out = tmp_path / "r"

    def build(name):
        return lambda folder: H.write_summary(folder, {"generator": name, "x": float("nan")})

    H.write_folder(out, build("granlab bench"))
    assert json.loads((out / "summary.json").read_text()) == {"generator": "granlab bench", "x": None}
    H.write_folder(out, build("granlab report"))  # another granlab kind: replaced
    assert H.generator(out) == "granlab report"
    (out / "summary.json").write_text('{"generator": "someone else"}')
    with pytest.raises(H.ReportError, match="not a granlab report folder"):
        H.write_folder(out, build("granlab report"))
    assert H.generator(out) == "someone else"  # untouched

    def fails(folder):
        (folder / "half").write_text("x")
        raise RuntimeError("stop")

    with pytest.raises(RuntimeError):
        H.write_folder(tmp_path / "new", fails)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no temporary folder left


def test_formatting():
    assert [H.fmt(v) for v in (None, True, 0.0, 1234.5678, 1e-5, float("nan"), 7, "a|b")] == \
        ["-", "yes", "0", "1.23e+03", "1.00e-05", "-", "7", "a|b"]
    assert H.cell(None) == H.cell(float("inf")) == "&ndash;" and H.cell("<b>") == "&lt;b&gt;"
    assert H.cell(0.123456) == "0.1235"
    assert H.markdown_table(["a", "b"], [["1", "x|y"]]) == "| a | b |\n|---|---|\n| 1 | x\\|y |\n"
    assert "<td><b>yes</b></td>" in H.html_table(["p"], [["**yes**"]])


# -- the study file and the ways of running it -----------------------------------------------


def test_runner_names_are_still_found_in_granlab_study():
    import granlab.runner
    import granlab.study

    assert granlab.study.run_study is granlab.runner.run_study
    assert granlab.study.StudyOutcome is granlab.runner.StudyOutcome
    assert callable(granlab.open_study) and callable(granlab.records)
    with pytest.raises(AttributeError):
        granlab.study.no_such_name  # noqa: B018
    assert "report" in plugins.CATEGORIES


def test_the_generated_references_show_report_kinds_and_the_moved_modules():
    import importlib
    import sys
    from pathlib import Path

    docs_ext = str(Path(__file__).resolve().parents[1] / "docs" / "_ext")
    sys.path.insert(0, docs_ext)
    try:
        import generated
    finally:
        sys.path.remove(docs_ext)
    text = generated.scene_reference()
    assert "## Reports (`[study] report`)" in text
    assert "### `bench`" in text and "### `stress`" in text and "| `view3d` | boolean | `true` |" in text
    for name in generated.API_MODULES:  # every module of the API reference imports (a stale name would be skipped)
        importlib.import_module(name)
    assert "granlab.reports.html" in generated.API_MODULES and "granlab.runner" in generated.API_MODULES
