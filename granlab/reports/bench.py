"""Work-precision reports: error against cost for the runs of a benchmark study, from the store alone.

A benchmark study (``studies/bench_*.toml``, ``[study] report = "bench"``) sweeps cases
with an exact answer (:mod:`granlab.accuracy`: a cylinder or a sphere spun about an axis
of revolution) over solvers, grids, tolerances and time steps.  :func:`write_bench_report`
measures every stored run against its exact plane and writes ``reports/<study name>/``
(or ``out_dir``)::

    index.html            the study, the plot, the table (Pareto-optimal runs marked)
    work_precision.png    log-log: largest inclination error (deg) against solver seconds
                          per revolution, one panel per case (container, fill, axis) and one
                          for all cases together (per configuration: the worst error over
                          its cases, the mean cost), one colour per solver; the Pareto front
                          (no other run both cheaper and more accurate) drawn and ringed
    table.md              the same table in markdown
    summary.json          every number, machine-readable (generator "granlab bench")

A run that is not complete in the store, or that has no exact answer, is listed with why.
The folder is written under a temporary name and renamed into place; a folder that holds
something other than a granlab report is refused.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from ..accuracy import AccuracyError, measure
from .html import (ReportError, default_out_dir, fmt, html_table, markdown_table, page, provenance, summary_head,
                   write_folder, write_summary)

GENERATOR = "granlab bench"

#: the error plotted and ranked (degrees), and the cost (seconds per revolution)
ERROR, COST = "inclination_error_deg", "seconds_per_revolution"

#: the lowest error drawn on the log axis (a run that measures exactly 0 would vanish)
ERROR_FLOOR = 1e-3

COLUMNS = ("inclination_error_deg", "normal_error_deg", "rms_fit_cells", "rms_exact_cells", "seconds_per_revolution",
           "setup_seconds", "iterations_per_step", "unconverged_steps", "mass_drift")


# -- the table ----------------------------------------------------------------------------


def _get(config: dict, dotted: str):
    node = config
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def case_of(config: dict) -> str:
    """The exact case a run measures: container, fill, axis."""
    axis = _get(config, "rotation.axis")
    axis_text = "[" + ", ".join(f"{float(v):g}" for v in axis) + "]" if axis is not None else "?"
    return f"{_get(config, 'container.kind')}, fill {_get(config, 'material.fill'):g}, axis {axis_text}"


def settings_of(config: dict, swept: dict) -> str:
    """How a run was solved: solver, grid, steps a revolution, and the solver options its sweep set."""
    options = [f"{k.split('.', 1)[1]}={_text(v)}" for k, v in sorted(swept.items())
               if k.startswith("solver.") and k != "solver.kind"]
    if isinstance(swept.get("solver"), dict):  # a whole [solver] table swept
        options = [f"{k}={_text(v)}" for k, v in sorted(swept["solver"].items()) if k != "kind"] + options
    head = f"{_get(config, 'solver.kind')} n={_get(config, 'grid.n')} spr={_get(config, 'rotation.steps_per_revolution')}"
    return " ".join([head, *options])


def _text(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def bench_rows(study, store, progress=None) -> list[dict]:
    """One row per run of ``study``: its case and settings, then the error measures and the cost (or why none)."""
    rows = []
    for index, scene in enumerate(study.runs):
        key = store.key(scene)
        row = {"index": index, "key": key, "label": study.run_label(scene), "case": case_of(scene.config),
               "settings": settings_of(scene.config, scene.swept), "solver": scene.solver_kind, "n": scene.n,
               "steps_per_revolution": scene.steps_per_revolution, "swept": dict(scene.swept)}
        if not store.is_complete(key):
            record = store.record(key) or {}
            row["status"] = record.get("status", "not in the store")
            if record.get("error"):
                row["status"] += f": {record['error']}"
            rows.append(row)
            continue
        ds = store.open(key)
        try:
            ds.load()
            acc = measure(ds)
        except AccuracyError as e:
            row["status"] = f"not measured: {e}"
            rows.append(row)
            continue
        finally:
            ds.close()
        row.update(status="complete", **{c: getattr(acc, c) for c in COLUMNS},
                   window_revolutions=[w / (2 * math.pi) for w in acc.window],
                   snapshots=[{"time_rev": s.time / (2 * math.pi), "inclination_error_deg": s.inclination_error_deg,
                               "rms_exact_cells": s.rms_exact_cells} for s in acc.snapshots])
        rows.append(row)
        if progress:
            progress(f"measured {scene.name} ({row['case']}; {row['settings']}): error {row[ERROR]:.3g} deg, {row[COST]:.3g} s/rev")
    mark_pareto(rows)
    return rows


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points (cost, error) that no other point beats in both (ties kept once), cheapest first."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def _measured(rows):
    return [r for r in rows if r.get("status") == "complete" and _finite(r.get(ERROR)) and _finite(r.get(COST))]


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def mark_pareto(rows: list[dict]) -> None:
    """Set ``row["pareto"]``: whether the run is on its case's Pareto front of (cost, error)."""
    for r in rows:
        r["pareto"] = False
    by_case: dict[str, list[dict]] = {}
    for r in _measured(rows):
        by_case.setdefault(r["case"], []).append(r)
    for group in by_case.values():
        for i in pareto([(r[COST], r[ERROR]) for r in group]):
            group[i]["pareto"] = True


def configurations(rows: list[dict]) -> list[dict]:
    """Per solving configuration (``settings``): the worst error over its cases and the mean cost, Pareto-marked.

    This is the front defaults are chosen from: a default must hold on every case.
    """
    groups: dict[str, list[dict]] = {}
    for r in _measured(rows):
        groups.setdefault(r["settings"], []).append(r)
    out = []
    for settings, group in groups.items():
        out.append({"settings": settings, "solver": group[0]["solver"], "n": group[0]["n"],
                    "steps_per_revolution": group[0]["steps_per_revolution"], "cases": len(group),
                    ERROR: max(r[ERROR] for r in group), "rms_exact_cells": max(r["rms_exact_cells"] for r in group),
                    COST: float(np.mean([r[COST] for r in group])),
                    "unconverged_steps": sum(int(r["unconverged_steps"]) for r in group)})
    front = set(pareto([(c[COST], c[ERROR]) for c in out]))
    for i, c in enumerate(out):
        c["pareto"] = i in front
    out.sort(key=lambda c: (c[COST], c[ERROR]))
    return out


# -- the plot -----------------------------------------------------------------------------


def plot_work_precision(rows: list[dict], configs: list[dict], path: Path) -> str:
    """Error against cost, log-log, per case and for all cases; colour per solver; the Pareto front marked."""
    from matplotlib.figure import Figure

    measured = _measured(rows)
    cases = sorted({r["case"] for r in measured})
    panels = [(c, [r for r in measured if r["case"] == c]) for c in cases] + [("all cases: worst error per setting", configs)]
    ncols = 2 if len(panels) > 1 else 1
    nrows = math.ceil(len(panels) / ncols)
    fig = Figure(figsize=(5.2 * ncols, 3.9 * nrows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols)).ravel()
    solvers = sorted({r["solver"] for r in measured})
    colours = {s: f"C{i}" for i, s in enumerate(solvers)}
    for ax, (title, points) in zip(axes, panels):
        for solver in solvers:
            pts = [p for p in points if p["solver"] == solver]
            if not pts:
                continue
            ax.loglog([p[COST] for p in pts], [max(p[ERROR], ERROR_FLOOR) for p in pts], "o", ms=4,
                      color=colours[solver], label=solver, alpha=0.8)
            for p in pts:
                ax.annotate(f"{p['n']}/{p['steps_per_revolution']}", (p[COST], max(p[ERROR], ERROR_FLOOR)),
                            fontsize=5, xytext=(2, 2), textcoords="offset points", color=colours[solver])
        front = sorted((p for p in points if p.get("pareto")), key=lambda p: p[COST])
        if front:
            xs = [p[COST] for p in front]
            ys = [max(p[ERROR], ERROR_FLOOR) for p in front]
            ax.step(xs, ys, where="post", color="k", lw=0.8, ls="--", label="Pareto front")
            ax.loglog(xs, ys, "o", ms=9, mfc="none", mec="k", mew=0.8)
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("solver seconds per revolution", fontsize=8)
        ax.set_ylabel("largest inclination error (deg)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
        if points:
            ax.legend(fontsize=6)
        else:
            ax.text(0.5, 0.5, "no measured runs", ha="center", va="center", transform=ax.transAxes)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    fig.suptitle("work precision (labels: n / steps per revolution)", fontsize=9)
    fig.savefig(path, dpi=100)
    return path.name


TABLE_HEAD = ("case", "settings", "incl. error (deg)", "normal error (deg)", "RMS fit (cells)", "RMS exact (cells)",
              "s / rev", "setup s", "iter / step", "unconverged", "Pareto", "status")


def table_cells(r: dict) -> list[str]:
    return [r["case"], r["settings"], fmt(r.get(ERROR)), fmt(r.get("normal_error_deg")), fmt(r.get("rms_fit_cells")),
            fmt(r.get("rms_exact_cells")), fmt(r.get(COST)), fmt(r.get("setup_seconds")),
            fmt(r.get("iterations_per_step")), fmt(r.get("unconverged_steps")), "**yes**" if r.get("pareto") else "",
            "" if r.get("status") == "complete" else r.get("status", "")]


CONFIG_HEAD = ("settings", "cases", "worst incl. error (deg)", "worst RMS exact (cells)", "mean s / rev", "unconverged",
               "Pareto")


def config_cells(c: dict) -> list[str]:
    return [c["settings"], str(c["cases"]), fmt(c[ERROR]), fmt(c["rms_exact_cells"]), fmt(c[COST]),
            str(c["unconverged_steps"]), "**yes**" if c["pareto"] else ""]


def write_bench_report(study, store, out_dir=None, progress=None) -> Path:
    """Measure every run of ``study`` in ``store`` and write the work-precision report; returns its folder.

    A folder that holds something other than a granlab report is refused (:class:`ReportError`).
    """
    rows = bench_rows(study, store, progress)
    configs = configurations(rows)
    summary = {
        **summary_head(GENERATOR, study, store),
        "error": "largest |inclination - atan(gamma)| (deg) over the snapshots of the last revolution "
                 "(granlab.accuracy); also the normal's angle to the exact plane's and RMS distances in cells",
        "cost": "mean solver wall seconds per step over the last revolution x steps per revolution",
        "runs": rows, "configurations": configs,
    }

    def build(tmp: Path) -> None:
        plot = plot_work_precision(rows, configs, tmp / "work_precision.png")
        table = markdown_table(TABLE_HEAD, [table_cells(r) for r in rows])
        config_table = markdown_table(CONFIG_HEAD, [config_cells(c) for c in configs])
        (tmp / "table.md").write_text(
            f"# {study.name}: work precision\n\n{study.description}\n\n## Per run\n\n{table}\n"
            f"## Per setting, over all cases (defaults are chosen from this front)\n\n{config_table}", encoding="utf-8")
        write_summary(tmp, summary)
        e = html.escape
        done = sum(r["status"] == "complete" for r in rows)
        body = [f"<h1>{e(study.name)}: work precision</h1>", f"<p>{e(study.description)}</p>",
                provenance(study.path, store.path, summary["created"], extra=f"{done} of {len(rows)} runs measured; "),
                f"<p><b>Error</b>: {e(summary['error'])}. <b>Cost</b>: {e(summary['cost'])}. "
                "<b>Pareto</b>: no other run of the same case is both cheaper and more accurate.</p>",
                f'<p><img src="{plot}" alt="error against seconds per revolution"></p>',
                "<h2>Per setting, over all cases</h2>", html_table(CONFIG_HEAD, [config_cells(c) for c in configs]),
                "<h2>Per run</h2>", html_table(TABLE_HEAD, [table_cells(r) for r in rows])]
        (tmp / "index.html").write_text(page(f"granlab bench: {study.name}", body), encoding="utf-8")

    return write_folder(out_dir if out_dir is not None else default_out_dir(study), build)


__all__ = ["GENERATOR", "ReportError", "bench_rows", "configurations", "pareto", "mark_pareto", "plot_work_precision",
           "write_bench_report", "case_of", "settings_of"]
