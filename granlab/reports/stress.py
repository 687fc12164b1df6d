"""Stress reports: does every run of a study over extreme parameters stay sound?  From the store alone.

A stress study (``studies/stress.toml``, ``[study] report = "stress"``) runs scenes at the
edges of the parameter space.  :func:`measure_run` reads one run dataset and
:func:`failures` judges it; :func:`write_stress_report` writes ``reports/<study name>/``::

    index.html     counts, every failure with its scene, the table of all runs
    failures.md    the failures and the table, in markdown
    summary.json   every number, machine-readable (generator "granlab stress")

**Per run** (:class:`StressMeasures`):

- ``nonfinite``: NaN or infinite values in the fill snapshots and every per-step series;
- ``mass_drift``: the largest ``|V(t) - V(0)| / V(0)`` of the material volume;
- ``fill_low`` / ``fill_high``: how far a cell's fill goes below 0 or above its open
  fraction (cell volumes; 0 when it never does);
- **the largest slope above gamma**, ``slope_excess_deg``: the free surface's steepest
  local inclination in the lab frame minus the angle of repose ``atan(gamma)``, degrees,
  over every snapshot after the start.  The local inclination is the angle between the
  gradient of the fill ratio ``fill / open_fraction``, smoothed by a Gaussian of
  :data:`SIGMA` = 1.5 cells (normalised by the smoothed open fraction, so the walls do not
  pull it), and the up vector, at the cells where the smoothed ratio is between 0.3 and
  0.7 (the surface) and more than ``SIGMA + WALL_MARGIN`` = 4.25 cells from a wall, so
  that the smoothing's whole stencil (2.5 sigma = 3.75 cells) lies inside the container.
  On exact planes sampled cell by cell (a sphere, a drum, a cube and a cone; gamma 0.05
  to 3, fills 0.02 to 0.5, n = 24 and 40, two azimuths) it reads at most 1.65 degrees
  steeper than the plane: the noise that :data:`SLOPE_LIMIT_DEG` = 3 clears
  (``tests/test_stress.py``); a surface that the solver leaves steeper than gamma reads
  more.  With a margin of 2.5 cells (the stencil crossing the wall) the same planes read
  up to 8.5 degrees too steep at fills 0.1 and 0.9, where most of the surface is near a
  wall: the normalisation by the smoothed open fraction is exact only for a level
  surface.  A thin layer or a container a few cells across therefore has no cell to
  measure and counts as "not measured" (88 of those 320 planes).  ``static_slope_excess_deg`` is the same over the snapshots whose step
  moved no material (``moved_volume`` <= :data:`STATIC_MOVED` of the material): where
  nothing flows, nothing may be steeper than gamma.  NaN when no cell qualifies (a
  container a few cells across);
- ``unconverged_steps`` (the dataset's per-step ``solver_converged``), the steps that
  warned and the first warning, the largest ``solver_residual``, iterations per step;
- wall time: the loop's and the setup's seconds, and solver seconds per revolution.

**A failure** is any of: a run that failed or is missing from the store (with its
error), a NaN or infinity, a mass drift above :data:`DRIFT_LIMIT`, a fill outside
``[0, open_fraction]`` by more than :data:`BOX_LIMIT`, a slope above gamma by more than
:data:`SLOPE_LIMIT_DEG` (anywhere; where nothing flows it is named so), and any step the
solver did not converge in (always reported, never silent).
"""

from __future__ import annotations

import html
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from .html import (default_out_dir, fmt, html_table, markdown_table, page, provenance, summary_head, write_folder,
                   write_summary)

GENERATOR = "granlab stress"

#: Gaussian smoothing of the fill ratio before its gradient is taken, cells
SIGMA = 1.5
#: the smoothed fill ratio that counts as surface
SURFACE_BAND = (0.3, 0.7)
#: cells from a wall, beyond the smoothing's width, that a measured surface cell keeps: SIGMA + WALL_MARGIN exceeds
#: the stencil's reach (2.5 SIGMA, scipy's truncate) by half a cell
WALL_MARGIN = 2.75

#: a step moved nothing when its moved volume is at most this fraction of the material
STATIC_MOVED = 1e-9
#: failure thresholds
DRIFT_LIMIT = 1e-9
BOX_LIMIT = 1e-6
SLOPE_LIMIT_DEG = 3.0


def surface_inclinations(fill, open_frac, up, sigma: float = SIGMA, wall_margin: float = WALL_MARGIN) -> np.ndarray:
    """Local inclinations (degrees, 0 = level) of the free surface at its cells (see the module doc)."""
    fill = np.asarray(fill, dtype=float)
    open_frac = np.asarray(open_frac, dtype=float)
    num = ndimage.gaussian_filter(fill, sigma, mode="constant", truncate=2.5)
    den = ndimage.gaussian_filter(open_frac, sigma, mode="constant", truncate=2.5)
    ratio = np.where(den > 1e-3, num / np.maximum(den, 1e-3), 0.0)
    inside = open_frac >= 0.5
    wall_distance = ndimage.distance_transform_edt(np.pad(inside, 1))[1:-1, 1:-1, 1:-1]
    lo, hi = SURFACE_BAND
    surface = (ratio > lo) & (ratio < hi) & (wall_distance > wall_margin + sigma)
    if not surface.any():
        return np.zeros(0)
    gz, gy, gx = np.gradient(ratio)
    down = -np.stack([gx[surface], gy[surface], gz[surface]], axis=1)  # towards the void: the surface's normal
    norm = np.linalg.norm(down, axis=1)
    ok = norm > 1e-12
    cos = (down[ok] @ np.asarray(up, dtype=float)) / norm[ok]
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@dataclass
class StressMeasures:
    """What :func:`measure_run` finds in one run dataset (see the module doc)."""

    nonfinite: int
    nonfinite_fields: list
    mass_drift: float
    fill_low: float
    fill_high: float
    slope_excess_deg: float
    slope_excess_time_rev: float
    static_slope_excess_deg: float
    static_snapshots: int
    slope_cells: int
    unconverged_steps: int
    warning_steps: int
    first_warning: str
    residual_max: float
    iterations_mean: float
    iterations_max: int
    loop_seconds: float
    setup_seconds: float
    seconds_per_revolution: float
    steps: int


PER_STEP = ("material_volume", "potential_energy", "dissipation", "moved_volume", "solver_residual", "wall_seconds",
            "up", "orientation")


def measure_run(ds) -> StressMeasures:
    """The stress measures of one run dataset."""
    fill = np.asarray(ds.fill.values, dtype=float)
    open_frac = np.asarray(ds.open_fraction.values, dtype=float)
    bad_fields, nonfinite = [], 0
    for name in ("fill", *PER_STEP):
        if name in ds:
            count = int((~np.isfinite(np.asarray(ds[name].values, dtype=float))).sum())
            if count:
                bad_fields.append(name)
                nonfinite += count
    volume = np.asarray(ds.material_volume.values, dtype=float)
    drift = float(np.nanmax(np.abs(volume - volume[0])) / volume[0]) if volume[0] > 0 else 0.0
    finite_fill = np.where(np.isfinite(fill), fill, 0.0)
    low = float(max(0.0, -finite_fill.min()))
    high = float(max(0.0, (finite_fill - open_frac[None]).max()))
    repose = math.degrees(math.atan(float(ds.attrs["gamma"])))
    moved = np.asarray(ds.moved_volume.values, dtype=float)
    steps = np.asarray(ds.frame.values, dtype=int)
    ups = np.asarray(ds.up.values, dtype=float)
    times = np.asarray(ds.time.values, dtype=float)
    worst, worst_t, worst_static, static, cells = -math.inf, math.nan, -math.inf, 0, 0
    material = max(float(volume[0]), 1e-300)
    for i, step in enumerate(steps):
        if step == 0 or not np.isfinite(fill[i]).all():
            continue
        incl = surface_inclinations(fill[i], open_frac, ups[step])
        if not len(incl):
            continue
        cells += len(incl)
        excess = float(incl.max()) - repose
        if excess > worst:
            worst, worst_t = excess, times[step] / (2 * math.pi)
        if moved[step] <= STATIC_MOVED * material:
            static += 1
            worst_static = max(worst_static, excess)
    converged = np.asarray(ds.solver_converged.values, dtype=bool)
    iters = np.asarray(ds.solver_iterations.values)[1:]
    residual = np.asarray(ds.solver_residual.values, dtype=float)[1:]
    wall = np.asarray(ds.wall_seconds.values, dtype=float)[1:]
    spr = int(ds.attrs["steps_per_revolution"])
    return StressMeasures(
        nonfinite=nonfinite, nonfinite_fields=bad_fields, mass_drift=drift, fill_low=low, fill_high=high,
        slope_excess_deg=worst if cells else math.nan, slope_excess_time_rev=worst_t,
        static_slope_excess_deg=worst_static if static else math.nan, static_snapshots=static, slope_cells=cells,
        unconverged_steps=int((~converged).sum()), warning_steps=int(ds.attrs.get("solver_warning_steps", 0)),
        first_warning=str(ds.attrs.get("solver_first_warning", "")),
        residual_max=float(np.nanmax(residual)) if len(residual) else 0.0,
        iterations_mean=float(iters.mean()) if len(iters) else 0.0,
        iterations_max=int(iters.max()) if len(iters) else 0,
        loop_seconds=float(ds.attrs.get("loop_seconds", np.nansum(wall))),
        setup_seconds=float(ds.attrs.get("setup_seconds", math.nan)),
        seconds_per_revolution=float(np.nanmean(wall)) * spr if len(wall) else 0.0,
        steps=int(len(times) - 1),
    )


def failures(m: StressMeasures) -> list[str]:
    """Why the run fails, one line per reason; empty when it passes."""
    out = []
    if m.nonfinite:
        out.append(f"{m.nonfinite} NaN or infinite values (in {', '.join(m.nonfinite_fields)})")
    if not (m.mass_drift <= DRIFT_LIMIT):
        out.append(f"material volume drifts by {m.mass_drift:.2e} (limit {DRIFT_LIMIT:g})")
    if m.fill_low > BOX_LIMIT or m.fill_high > BOX_LIMIT:
        out.append(f"fill outside [0, open fraction]: {m.fill_low:.2e} below, {m.fill_high:.2e} above "
                   f"(limit {BOX_LIMIT:g})")
    if m.static_slope_excess_deg > SLOPE_LIMIT_DEG:
        out.append(f"slope {m.static_slope_excess_deg:.2f} deg above the angle of repose where nothing flows "
                   f"(limit {SLOPE_LIMIT_DEG:g})")
    elif m.slope_excess_deg > SLOPE_LIMIT_DEG:
        out.append(f"slope {m.slope_excess_deg:.2f} deg above the angle of repose at {m.slope_excess_time_rev:.3g} rev "
                   f"(limit {SLOPE_LIMIT_DEG:g})")
    if m.unconverged_steps:
        out.append(f"solver did not converge in {m.unconverged_steps} of {m.steps} steps (largest residual "
                   f"{m.residual_max:.3g} of its tolerance; first warning: {m.first_warning or 'none'})")
    return out


def scene_text(config: dict) -> str:
    """A scene in one line: container and its parameters, gamma, fill, rotation, grid, solver."""
    c = dict(config.get("container", {}))
    kind = c.pop("kind", "?")
    params = ", ".join(f"{k}={_short(v)}" for k, v in c.items() if k not in ("sha256",))
    r = dict(config.get("rotation", {}))
    rkind = r.pop("kind", "?")
    spr, revs = r.pop("steps_per_revolution", "?"), r.pop("revolutions", "?")
    r.pop("origin", None)
    rparams = ", ".join(f"{k}={_short(v)}" for k, v in r.items())
    m = config.get("material", {})
    return (f"{kind}({params}); gamma={_short(m.get('gamma'))}, fill={_short(m.get('fill'))}; {rkind}({rparams}), "
            f"{_short(revs)} rev x {spr} steps; n={config.get('grid', {}).get('n')}; "
            f"solver {config.get('solver', {}).get('kind')}")


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    return str(v)


def stress_rows(study, store, progress=None) -> list[dict]:
    """One row per run: its scene, its measures (when stored complete) and its failures."""
    rows = []
    for index, scene in enumerate(study.runs):
        key = store.key(scene)
        row = {"index": index, "key": key, "name": scene.name, "scene": scene_text(scene.config),
               "swept": dict(scene.swept)}
        if not store.is_complete(key):
            record = store.record(key) or {}
            status = record.get("status", "not in the store")
            row.update(status=status, failures=[f"run {status}" + (f": {record['error']}" if record.get("error") else "")])
            rows.append(row)
            continue
        ds = store.open(key)
        try:
            ds.load()
            m = measure_run(ds)
        finally:
            ds.close()
        row.update(status="complete", measures=asdict(m), failures=failures(m))
        rows.append(row)
        if progress:
            progress(f"measured {row['name']}: {'; '.join(row['failures']) or 'ok'}")
    return rows


def counts(rows: list[dict]) -> dict:
    """How many runs passed and failed, and of what."""
    done = [r for r in rows if r["status"] == "complete"]
    measured = [r["measures"] for r in done]
    return {
        "runs": len(rows), "complete": len(done), "not_complete": len(rows) - len(done),
        "passed": sum(not r["failures"] for r in rows), "failed": sum(bool(r["failures"]) for r in rows),
        "with_nonfinite": sum(m["nonfinite"] > 0 for m in measured),
        "with_mass_drift": sum(not (m["mass_drift"] <= DRIFT_LIMIT) for m in measured),
        "with_fill_out_of_bounds": sum(m["fill_low"] > BOX_LIMIT or m["fill_high"] > BOX_LIMIT for m in measured),
        "with_slope_above_gamma": sum(_gt(m["slope_excess_deg"], SLOPE_LIMIT_DEG)
                                      or _gt(m["static_slope_excess_deg"], SLOPE_LIMIT_DEG) for m in measured),
        "with_slope_above_gamma_where_static": sum(_gt(m["static_slope_excess_deg"], SLOPE_LIMIT_DEG) for m in measured),
        "with_unconverged_steps": sum(m["unconverged_steps"] > 0 for m in measured),
        "unconverged_steps": sum(m["unconverged_steps"] for m in measured),
        "slope_not_measured": sum(m["slope_cells"] == 0 for m in measured),
        "mass_drift_max": max((m["mass_drift"] for m in measured), default=0.0),
        "slope_excess_max_deg": max((m["slope_excess_deg"] for m in measured if _finite(m["slope_excess_deg"])),
                                    default=None),
        "loop_seconds_total": sum(m["loop_seconds"] for m in measured),
    }


def _gt(v, limit) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v) and v > limit


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


TABLE_HEAD = ("run", "scene", "NaN/Inf", "mass drift", "fill out of bounds", "slope excess (deg)",
              "where static (deg)", "unconverged", "iter / step", "loop s", "s / rev", "result")


def _cells(r: dict) -> list[str]:
    m = r.get("measures")
    if m is None:
        return [r["name"], r["scene"], "-", "-", "-", "-", "-", "-", "-", "-", "-", "; ".join(r["failures"])]
    return [r["name"], r["scene"], str(m["nonfinite"]), fmt(m["mass_drift"], 2),
            fmt(max(m["fill_low"], m["fill_high"]), 2), fmt(m["slope_excess_deg"]),
            fmt(m["static_slope_excess_deg"]) + f" ({m['static_snapshots']})", str(m["unconverged_steps"]),
            fmt(m["iterations_mean"]), fmt(m["loop_seconds"]), fmt(m["seconds_per_revolution"]),
            "; ".join(r["failures"]) or "ok"]


def write_stress_report(study, store, out_dir=None, progress=None) -> tuple[Path, dict]:
    """Measure every run of ``study`` in ``store`` and write the stress report; returns (folder, counts)."""
    rows = stress_rows(study, store, progress)
    total = counts(rows)
    limits = {"mass_drift": DRIFT_LIMIT, "fill_out_of_bounds": BOX_LIMIT, "slope_excess_deg": SLOPE_LIMIT_DEG,
              "static_moved_fraction": STATIC_MOVED, "smoothing_cells": SIGMA}
    summary = {**summary_head(GENERATOR, study, store), "limits": limits, "counts": total, "runs": rows}
    summary["study"]["runs"] = len(study.runs)
    failed = [r for r in rows if r["failures"]]

    def build(tmp: Path) -> None:
        write_summary(tmp, summary)
        fail_lines = [f"- **{r['name']}** (`{r['key']}`) {r['scene']}: {'; '.join(r['failures'])}" for r in failed]
        count_lines = [f"- {k.replace('_', ' ')}: {fmt(v) if isinstance(v, float) else v}" for k, v in total.items()]
        (tmp / "failures.md").write_text(
            f"# {study.name}: stress\n\n{study.description}\n\n## Counts\n\n" + "\n".join(count_lines)
            + f"\n\n## Failures ({len(failed)})\n\n" + ("\n".join(fail_lines) or "none") + "\n\n## All runs\n\n"
            + markdown_table(TABLE_HEAD, [_cells(r) for r in rows]), encoding="utf-8")
        e = html.escape
        body = [f"<h1>{e(study.name)}: stress</h1>", f"<p>{e(study.description)}</p>",
                provenance(study.path, store.path, summary["created"]),
                f"<p><b>{total['passed']} of {total['runs']} runs pass; {total['failed']} fail.</b> Limits: "
                f"{e(', '.join(f'{k} {v:g}' for k, v in limits.items()))}. Measures: see "
                "<code>granlab/reports/stress.py</code>.</p>",
                "<ul>" + "".join(f"<li>{e(line[2:])}</li>" for line in count_lines) + "</ul>",
                f"<h2>Failures ({len(failed)})</h2>",
                "<ul>" + "".join(f'<li class="fail"><b>{e(r["name"])}</b> (<code>{e(r["key"])}</code>) '
                                 f'{e(r["scene"])}: {e("; ".join(r["failures"]))}</li>' for r in failed) + "</ul>"
                if failed else "<p>none</p>",
                "<h2>All runs</h2>", html_table(TABLE_HEAD, [_cells(r) for r in rows])]
        (tmp / "index.html").write_text(page(f"granlab stress: {study.name}", body), encoding="utf-8")

    return write_folder(out_dir if out_dir is not None else default_out_dir(study), build), {**total, "failures": [(r["name"], r["scene"], r["failures"]) for r in failed]}


__all__ = ["GENERATOR", "StressMeasures", "measure_run", "failures", "surface_inclinations", "stress_rows", "counts",
           "write_stress_report", "scene_text"]
