"""The report stage: a study's diagnostics, figures and pages, written from the result store alone.

:func:`write_report` writes ``reports/<study name>/`` (in the working directory, or
``out_dir``)::

    index.html          the page: the study, the settings the runs used (read from their
                        datasets), a table of runs, per run its verdict, diagnostics, 3-D
                        pictures, GIF, interactive 3-D view and plots; for a sweep a table
                        and plots of the diagnostics against the swept values
    plotly.min.js       plotly's JavaScript, copied from the installed package (the 3-D
                        view works offline, from the folder alone)
    summary.json        the same numbers, machine-readable (and the series behind the plots)
    sweep_<key>.png     diagnostics against each swept key (sweeps only)
    run-NN/             per run (NN in sweep order): surface_00..05.png (phases of the last
                        period), surface_period.gif, view3d.js (the 3-D view's figure),
                        distance.png, phase.png, energy.png, solver.png

The folder is built under a temporary name beside it and renamed into place, so a report
is never half written and no stale picture survives a rewrite; a folder that exists but
holds no granlab report is refused rather than replaced.  Runs that are not complete in
the store are listed as missing.  Pictures need offscreen rendering
(:func:`granlab.render.rendering_available`); when it fails, or with ``images=False``,
the report says so and has everything else.  The interactive view (:mod:`granlab.reports.webview`)
needs no rendering here: the browser draws it.  A step's wall time is reported as the
median over the run's steps (:func:`step_seconds`), so numba's compilation in the first
steps does not count as step time.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from .. import diagnostics as D
from ..store import StoreError
from . import mixing as mixing_report, plots
from .html import (ReportError, cell, default_out_dir, json_value, page, provenance, row, summary_head, write_folder,
                   write_summary)

GENERATOR = "granlab report"

#: the scalar diagnostics a sweep is tabulated and plotted by: the diagnostics' own, the
#: wall time a step as the median (:func:`step_seconds`) rather than the mean
SWEEP_COLUMNS = tuple("step_seconds" if c == "wall_seconds_per_step" else c for c in D.SWEEP_COLUMNS)

#: run attributes (the dataset's provenance) shown in the report's settings
PROVENANCE_ATTRS = ("granlab_version", "granlab_git_commit", "granlab_git_dirty", "solver_provider",
                    "container_provider", "schedule_provider")


def _run_entry(index: int, scene, key: str, study) -> dict:
    label = study.run_label(scene) if hasattr(study, "run_label") else scene.name
    return {"index": index, "key": key, "label": label, "swept": dict(getattr(scene, "swept", {}) or {}),
            "config": scene.config, "dir": f"run-{index:02d}"}


def step_seconds(ds) -> float:
    """Wall time a solver step takes, seconds: the median over the run's steps.

    The first steps of a process also compile numba code on first use (seconds each,
    against milliseconds for a step); the median leaves those few steps out where a mean
    would spread them over the run.
    """
    wall = np.asarray(ds.wall_seconds.values, dtype=float)[1:]
    return float(np.median(wall)) if len(wall) else 0.0


def report_run(ds, run_dir: Path, images: bool, phases: int = 6, view3d: bool = False) -> dict:
    """Diagnose one run dataset and write its figures into ``run_dir``: {"diagnostics", "files", "attrs"}.

    ``images``: the phase pictures and the GIF (need offscreen rendering); ``view3d``:
    the interactive 3-D view's figure script (:mod:`granlab.reports.webview`; no rendering here).
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    diag = D.diagnose(ds)
    summary = diag.summary()
    summary["step_seconds"] = step_seconds(ds)
    files = {
        "distance": plots.plot_distance(diag, run_dir / "distance.png"),
        "phase": plots.plot_phase(diag, run_dir / "phase.png"),
        "energy": plots.plot_energy(diag, run_dir / "energy.png"),
        "solver": plots.plot_solver(ds, run_dir / "solver.png"),
    }
    pics = None
    if images or view3d:
        from ..render import RunPictures

        pics = RunPictures(ds)
    if images:
        from ..render import render_run

        pictures = render_run(ds, run_dir, diag.phase, count=phases, pictures=pics)
        files["surfaces"] = [{"file": f, "phase_deg": p, "time_rev": t} for f, p, t in pictures["phases"]]
        files["gif"] = pictures["gif"]
    if view3d:
        from ..render import report_phases
        from .webview import write_run_view

        chosen = report_phases(diag.phase, phases)
        if chosen:
            limit = pics.height_limit([int(i) for i in diag.phase.frame_index])
            files["view3d"] = write_run_view(pics, chosen, diag.phase.start, run_dir, key=run_dir.name, limit=limit)
    attrs = {k: ds.attrs.get(k) for k in ("solver", "created", "granlab_version", "granlab_git_commit",
                                          "granlab_git_dirty", "scene_sha256", "container_provider",
                                          "schedule_provider", "solver_provider", "solver_warning_steps")
             if k in ds.attrs}
    out = {"diagnostics": summary, "files": files, "attrs": json_value(attrs),
           "settings": D.scene_config(ds)}
    mixing = mixing_report.report_run_mixing(ds, run_dir, images)  # {} without species
    if mixing:
        out["mixing"] = mixing
    tracers = mixing_report.report_run_tracers(ds, run_dir)  # {} without tracers
    if tracers:
        out["tracers"] = tracers
    return out


def _flatten(config: dict, prefix: str = "") -> dict:
    """{"a.b": value} of a nested dict (lists are values)."""
    out = {}
    for k, v in config.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def run_settings(runs: list[dict]) -> dict:
    """The settings the reported runs used, from their datasets: those all share, and those that differ.

    ``runs``: report entries with ``settings`` (the dataset's resolved ``scene_config``,
    defaults included) and ``attrs`` (its provenance).  Returns ``{"common": {dotted key:
    value}, "differing": {dotted key: [value of each run]}, "runs": [labels]}``, the
    provenance attributes (:data:`PROVENANCE_ATTRS`) under the key ``granlab``.
    """
    flat = []
    for r in runs:
        f = _flatten(r.get("settings") or {})
        attrs = r.get("attrs") or {}
        f.update({f"granlab.{k.removeprefix('granlab_')}": attrs[k] for k in PROVENANCE_ATTRS if k in attrs})
        flat.append(f)
    keys = sorted(set().union(*flat)) if flat else []
    common, differing = {}, {}
    for key in keys:
        values = [f.get(key) for f in flat]
        texts = {json.dumps(json_value(v), sort_keys=True) for v in values}
        if len(texts) == 1:
            common[key] = values[0]
        else:
            differing[key] = values
    return {"common": common, "differing": differing, "runs": [r["label"] for r in runs]}


def write_report(study, store, out_dir=None, images: bool = True, progress=None, view3d: bool = True) -> Path:
    """Write the report of ``study`` from the runs in ``store``; returns the report folder.

    ``images=False`` skips the 3-D pictures and the GIF (the plots are still drawn);
    ``view3d=False`` the interactive 3-D view (and the copy of plotly's JavaScript).
    ``progress``: a callable given one line per run as it is reported.
    """
    def build(folder: Path) -> None:
        if images:
            from ..render import rendering_available

            ok, why = rendering_available()
            images_note = "" if ok else f"no 3-D pictures: {why}"
        else:
            ok, images_note = False, "no 3-D pictures: switched off (--no-images)"
        summary = _build(study, store, folder, ok, images_note, progress, view3d)
        write_summary(folder, summary)
        (folder / "index.html").write_text(render_html(summary), encoding="utf-8")

    return write_folder(out_dir if out_dir is not None else default_out_dir(study), build)


def _build(study, store, folder: Path, images: bool, images_note: str, progress, view3d: bool = False) -> dict:
    runs = []
    for index, scene in enumerate(study.runs):
        key = store.key(scene)
        entry = _run_entry(index, scene, key, study)
        if not store.is_complete(key):
            record = store.record(key) if hasattr(store, "record") else None
            entry["status"] = (record or {}).get("status", "not in the store")
            if entry["status"] == "broken":
                entry["status"] += f" ({record.get('error', 'damaged dataset')})"
            runs.append(entry)
            continue
        try:
            ds = store.open(key)
        except (OSError, StoreError) as e:  # damaged after the check: report the others
            entry["status"] = f"broken ({e})"
            runs.append(entry)
            continue
        try:
            ds.load()
            entry.update(report_run(ds, folder / entry["dir"], images, view3d=view3d))
        except (OSError, RuntimeError) as e:  # netCDF4's HDF errors
            entry["status"] = f"broken ({store.path_for(key).name} cannot be read: {e})"
            runs.append(entry)
            continue
        finally:
            ds.close()
        entry["status"] = "complete"
        if progress:
            progress(f"reported {entry['label']}: {entry['diagnostics']['verdict']}")
        runs.append(entry)
    sweep_keys = list(getattr(study, "sweep", {}) or {})
    table = D.sweep_table([r for r in runs if r["status"] == "complete"], sweep_keys, SWEEP_COLUMNS)
    sweep_plots = {}
    if sweep_keys and table:
        for key in sweep_keys:
            name = "sweep_" + "".join(c if c.isalnum() else "_" for c in key) + ".png"
            sweep_plots[key] = plots.plot_sweep(table, key, SWEEP_COLUMNS, folder / name)
    plotly_js = None
    if view3d and any(r.get("files", {}).get("view3d") for r in runs):
        from .webview import copy_plotly_js

        plotly_js = copy_plotly_js(folder)
    return {
        **summary_head(GENERATOR, study, store),
        "images": images,
        "images_note": images_note,
        "tolerance_rule": (f"d(t) = sum|fill(t) - fill(t - T)| h^3 / V below d_tol = {D.TOLERANCE_CELLS} h A / V "
                           "(the material of a free surface of area A displaced a hundredth of a cell) "
                           "for at least a whole period to the end of the run; steady when d is below it to the "
                           "end and the lab-frame surface stood still (to a hundredth of a cell) over the period "
                           "before"),
        "curvature_convention": ("the paper's sign: curvature κ = −(1/2) div n, n the unit normal out of the "
                                 "material (up), which is Δh / (2 √(1 + γ²)) on a surface z = h(x, y) of slope γ; "
                                 "κ > 0 convex (a bowl: the lines of steepest descent converge), "
                                 "κ < 0 concave (a hump: they diverge); 'flat' when |κ| L < 0.05, "
                                 "L the container's longest side"),
        "settings": run_settings([r for r in runs if r["status"] == "complete"]),
        "runs": runs,
        "sweep_table": table,
        "sweep_plots": sweep_plots,
        "plotly_js": plotly_js,
        "mixing": mixing_report.study_mixing(runs, folder),
    }


# -- the page -----------------------------------------------------------------------------

def _wall_text(d: dict) -> str:
    """A run's wall time: a step's median, and the whole loop (which includes numba's compilation)."""
    step = d.get("step_seconds", d["wall_seconds_per_step"])
    return (f"{cell(step * 1e3)} ms a step (median over the steps); {cell(d['wall_seconds_total'])} s for all "
            f"steps, with any compilation of numba code in the first ones")


def _setting_text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(json_value(v), separators=(", ", " = ") if isinstance(v, dict) else (", ", ": "))
    return cell(v, 6)


def _settings_html(settings: dict) -> list[str]:
    """The header's table of the settings the runs used: one row a section, differing values marked."""
    e = html.escape
    if not settings or not (settings["common"] or settings["differing"]):
        return []
    sections: dict[str, list[str]] = {}
    for key, value in settings["common"].items():
        section, _, name = key.partition(".")
        sections.setdefault(section, []).append(f"{e(name)} = {e(_setting_text(value))}")
    for key, values in settings["differing"].items():
        section, _, name = key.partition(".")
        shown = " | ".join(e(_setting_text(v)) if v is not None else "&ndash;" for v in values)
        sections.setdefault(section, []).append(f"<b>{e(name)} = {shown}</b>")
    n = len(settings["runs"])
    out = [f"<h2>Settings</h2><p>What the {n} reported run{'s' if n != 1 else ''} used, read from "
           f"{'their datasets' if n != 1 else 'its dataset'} (defaults and <code>--set</code> overrides "
           "included)" + ("; <b>bold</b>: differs between runs, one value a run in the order of the table "
                          "below" if settings["differing"] else "") + ".</p>", "<table>"]
    order = ["container", "material", "rotation", "grid", "solver", "output", "granlab"]
    for section in sorted(sections, key=lambda x: (order.index(x) if x in order else len(order), x)):
        out.append(row([e(section), "; ".join(sorted(sections[section], key=lambda t: t.removeprefix("<b>")))]))
    out.append("</table>")
    return out


def _run_html(run: dict) -> list[str]:
    e = html.escape
    out = [f'<h2 id="{run["dir"]}">{e(run["label"])}</h2>', f"<p>key <code>{e(run['key'])}</code>"]
    if run["status"] != "complete":
        out.append(f' &mdash; <span class="note">{e(run["status"])}: not reported</span></p>')
        return out
    d = run["diagnostics"]
    out.append(f" &mdash; <b>{e(d['verdict'])}</b></p>")
    period = "none" if d["period_revolutions"] is None else f"{d['period_revolutions']:.4g} rev ({d['period_source']})"
    rows = [
        ("period", period),
        ("distance one period apart at the end, d", cell(d["distance_last"])),
        ("tolerance d_tol", cell(d["distance_tolerance"])),
        ("run", f"{cell(d['revolutions'])} rev, {d['steps']} steps ({d['steps_per_revolution']} a revolution), "
                f"n = {d['grid_n']}, solver {e(d['solver'])}"),
        ("inclination over the last period (deg)",
         f"mean {cell(d['inclination_mean_deg'])}, {cell(d['inclination_min_deg'])} to {cell(d['inclination_max_deg'])}"),
        ("curvature κ (1/m; κ > 0: convex, a bowl; κ < 0: concave, a hump)",
         f"{cell(d['curvature_min'])} to {cell(d['curvature_max'])}; convex at {d['convex_phases']}, "
         f"concave at {d['concave_phases']}, flat at {d['flat_phases']} of {d['phase_snapshots']} phases"),
        ("paper's rule (convex where the flow converges, concave where it diverges)",
         f"{d['paper_rule_agree']} of {d['paper_rule_phases']} curved phases with a clear downhill narrowing "
         f"or widening agree" if d["paper_rule_phases"] else "no curved phase with a clear narrowing or widening"),
        ("material volume; largest relative drift", f"{cell(d['material_volume'])} m^3; {cell(d['mass_drift'])}"),
        ("potential energy, mean over the last period", f"{cell(d['potential_energy_mean'])} m^4"),
        ("dissipation over the last period", f"{cell(d['dissipation_per_period'])} m^4"),
        ("solver iterations per step", f"mean {cell(d['solver_iterations_mean'])}, max {d['solver_iterations_max']}, "
                                       f"{d['solver_unconverged_steps']} steps unconverged"),
        ("wall time", _wall_text(d)),
    ]
    out.append("<table>" + "".join(row([e(a), b]) for a, b in rows) + "</table>")
    files = run["files"]
    if files.get("surfaces"):
        out.append('<div class="pics">')
        for s in files["surfaces"]:
            src = f"{run['dir']}/{s['file']}"
            out.append(f'<a href="{src}"><img src="{src}" alt="free surface at phase {s["phase_deg"]:.0f} deg" '
                       f'title="phase {s["phase_deg"]:.0f} deg, t = {s["time_rev"]:.3g} rev"></a>')
        out.append("</div>")
    if files.get("gif"):
        src = f"{run['dir']}/{files['gif']}"
        out.append(f'<p>One period: <a href="{src}"><img src="{src}" alt="one period, animated" width="400"></a></p>')
    if files.get("view3d"):
        from .webview import view_html

        out.append(view_html(run["dir"], f"{run['dir']}/{files['view3d']}"))
    out.append('<div class="plots">')
    for name in ("distance", "phase", "energy", "solver"):
        src = f"{run['dir']}/{files[name]}"
        out.append(f'<a href="{src}"><img src="{src}" alt="{name}"></a>')
    out.append("</div>")
    out.extend(mixing_report.run_html(run))
    out.extend(mixing_report.tracers_html(run))
    return out


def _column_label(column: str) -> str:
    """A sweep table's column: a diagnostic (what and unit) or a swept key (with its unit)."""
    return plots.SWEEP_LABELS[column][0] if column in plots.SWEEP_LABELS else plots.key_label(column)


def _scaled(column: str, value):
    """``value`` in the unit of :func:`_column_label` (seconds to ms)."""
    factor = plots.SWEEP_LABELS.get(column, ("", 1.0))[1]
    return value * factor if factor != 1.0 and isinstance(value, (int, float)) and not isinstance(value, bool) \
        else value


def _view_scripts(plotly_js: str) -> list[str]:
    from .webview import PAGE_SCRIPT

    return [f'<script src="{html.escape(plotly_js)}"></script>', f"<script>{PAGE_SCRIPT}</script>"]


def render_html(summary: dict) -> str:
    """The report page from a summary (:func:`write_report`'s ``summary.json``)."""
    e = html.escape
    st = summary["study"]
    out = [f"<h1>{e(st['name'])}</h1>", f"<p>{e(st['description'])}</p>",
           provenance(st["path"], summary["store"], summary["created"], summary["granlab_version"])]
    out.extend(_settings_html(summary.get("settings")))
    if summary["images_note"]:
        out.append(f'<p class="note">{e(summary["images_note"])}</p>')
    out.append(f"<p><b>Periodic</b> when {e(summary['tolerance_rule'])}. <b>Curvature</b>: "
               f"{e(summary['curvature_convention'])}. The paper's rule is checked against the downhill narrowing "
               "of the surface (its width across the slope in the uphill third against the downhill third), "
               "a geometric proxy for converging flow.</p>")
    runs = summary["runs"]
    head = [e(h) for h in ("run", "status", "verdict", "period (rev)", "inclination (deg)",
                           "κ (1/m; κ > 0 convex: a bowl, < 0 concave: a hump)",
                           "paper's rule (agree / curved phases)", "iterations/step", "ms/step (median)")]
    rows = []
    for r in runs:
        d = r.get("diagnostics", {})
        rows.append(row([f'<a href="#{r["dir"]}">{e(r["label"])}</a>', e(r["status"]), e(d.get("verdict", "")),
                          cell(d.get("period_revolutions")), cell(d.get("inclination_mean_deg")),
                          f"{cell(d.get('curvature_min'))} to {cell(d.get('curvature_max'))}" if d else "",
                          f"{d.get('paper_rule_agree')} / {d.get('paper_rule_phases')}" if d else "",
                          cell(d.get("solver_iterations_mean")),
                          cell(d.get("step_seconds", d.get("wall_seconds_per_step", 0)) * 1e3) if d else ""]))
    out.append("<table>" + row(head, "th") + "".join(rows) + "</table>")
    if st["sweep"]:
        out.append(f"<h2>Sweep ({e(st['mode'])})</h2>")
        table = summary["sweep_table"]
        if table:
            cols = list(table[0])
            out.append("<table>" + row([e(_column_label(c)) for c in cols], "th")
                       + "".join(row([cell(_scaled(c, r[c])) for c in cols]) for r in table) + "</table>")
        out.append('<div class="plots">')
        for key, name in summary["sweep_plots"].items():
            out.append(f'<a href="{name}"><img src="{name}" alt="diagnostics against {e(key)}"></a>')
        out.append("</div>")
    out.extend(mixing_report.study_html(summary, cell))
    for r in runs:
        out.extend(_run_html(r))
    scripts = _view_scripts(summary["plotly_js"]) if summary.get("plotly_js") else []
    return page(f"granlab report: {st['name']}", out, head=scripts)


__all__ = ["write_report", "report_run", "render_html", "default_out_dir", "ReportError", "GENERATOR"]
