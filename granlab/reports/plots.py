"""matplotlib figures of a run's diagnostics and of a sweep (PNG, Agg: no display needed).

Figures are built with :class:`matplotlib.figure.Figure` directly, never through pyplot,
so nothing depends on a GUI backend or a global figure state.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..diagnostics import TWO_PI, RunDiagnostics

DPI = 100


def _save(fig: Figure, path: Path) -> str:
    fig.savefig(path, dpi=DPI)
    return path.name


def plot_distance(diag: RunDiagnostics, path: Path) -> str:
    """d(t) (log scale) against revolutions, with the tolerance and the onset of the periodic regime."""
    p = diag.periodicity
    fig = Figure(figsize=(6.4, 3.6), layout="constrained")
    ax = fig.add_subplot()
    if len(p.distance):
        d = np.maximum(p.distance, 1e-16)
        ax.semilogy(p.times / TWO_PI, d, "o-", ms=3, lw=1, label="d(t)")
        ax.axhline(p.tolerance, color="tab:red", lw=1, ls="--", label=f"tolerance {p.tolerance:.2g}")
        if p.periodic_from is not None:
            ax.axvline(p.periodic_from / TWO_PI, color="tab:green", lw=1, ls=":",
                       label=f"periodic from {p.periodic_from / TWO_PI:.3g} rev")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no two snapshots one period apart", ha="center", va="center", transform=ax.transAxes)
    period = "none" if p.period is None else f"{p.period / TWO_PI:.4g} rev ({p.period_source})"
    ax.set(xlabel="t (revolutions)", ylabel="d(t)", title=f"distance to one period earlier; period {period}")
    ax.title.set_fontsize(10)
    return _save(fig, path)


def plot_phase(diag: RunDiagnostics, path: Path) -> str:
    """Inclination and curvature kappa of the free surface over the phase of the last period.

    kappa in the paper's sign: > 0 convex (a bowl, the flow converges), < 0 concave (a hump).
    """
    ph = diag.phase
    fig = Figure(figsize=(6.4, 5.0), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    deg = np.degrees(ph.frame_phase)
    ax1.plot(deg, ph.inclination_deg, "o-", ms=3)
    ax1.set(ylabel="inclination (deg)", title="free surface over the last period (lab frame)")
    ax1.title.set_fontsize(10)
    ax2.axhline(0.0, color="0.6", lw=0.8)
    ax2.plot(deg, ph.curvature, "o-", ms=3, color="tab:purple", label="curvature κ (mean)")
    ax2.fill_between(deg, ph.principal_curvature_2, ph.principal_curvature_1, color="tab:purple", alpha=0.15,
                     label="principal curvatures")
    ax2.set(xlabel="phase (deg)", ylabel="curvature κ (1/m)",
            title="κ > 0: convex (a bowl, the flow converges); κ < 0: concave (a hump)")
    ax2.title.set_fontsize(9)
    ax2.legend(fontsize=8)
    return _save(fig, path)


def plot_energy(diag: RunDiagnostics, path: Path) -> str:
    """Material volume (relative change), potential energy and dissipation per step over the last period."""
    ph = diag.phase
    fig = Figure(figsize=(6.4, 6.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    deg = np.degrees(ph.step_phase)
    v = ph.material_volume
    axes[0].plot(deg, (v - v[0]) / v[0] if len(v) and v[0] else v, lw=1)
    axes[0].set(ylabel="volume change (rel.)", title="material, energy, dissipation over the last period")
    axes[0].title.set_fontsize(10)
    axes[1].plot(deg, ph.potential_energy, lw=1, color="tab:orange")
    axes[1].set(ylabel="potential energy (m^4)")
    axes[2].plot(deg, ph.dissipation, lw=1, color="tab:red")
    axes[2].set(xlabel="phase (deg)", ylabel="dissipation / step (m^4)")
    return _save(fig, path)


def plot_solver(ds, path: Path) -> str:
    """Solver iterations and wall time per step over the whole run (log scale, with the median step's time)."""
    t = np.asarray(ds.time.values)[1:] / TWO_PI
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, np.asarray(ds.solver_iterations.values)[1:], lw=0.8)
    bad = ~np.asarray(ds.solver_converged.values, dtype=bool)[1:]
    if bad.any():
        ax1.plot(t[bad], np.asarray(ds.solver_iterations.values)[1:][bad], "rx", ms=4, label="not converged")
        ax1.legend(fontsize=8)
    ax1.set(ylabel="iterations / step", title=f"solver effort ({ds.attrs.get('solver', '')})")
    ax1.title.set_fontsize(10)
    wall_ms = 1e3 * np.asarray(ds.wall_seconds.values, dtype=float)[1:]
    ax2.plot(t, wall_ms, lw=0.8, color="tab:green")
    if len(wall_ms) and np.all(wall_ms > 0):
        # log scale: the first steps of a process also compile numba code (seconds, against ms a step)
        ax2.set_yscale("log")
        median = float(np.median(wall_ms))
        ax2.axhline(median, color="0.4", lw=0.8, ls="--", label=f"median {median:.3g} ms")
        ax2.legend(fontsize=8)
    ax2.set(xlabel="t (revolutions)", ylabel="wall time / step (ms)")
    return _save(fig, path)


#: what each sweep column is, with its unit, and the factor from the summary's unit to the plotted one
SWEEP_LABELS = {
    "periodic_after_revolutions": ("periodic after (rev)", 1.0),
    "distance_last": ("d one period apart at the end (fraction of V)", 1.0),
    "inclination_mean_deg": ("inclination, mean over last period (deg)", 1.0),
    "curvature_mean": ("curvature κ, mean (1/m; > 0 convex: a bowl)", 1.0),
    "dissipation_per_period": ("dissipation over last period (m^4)", 1.0),
    "potential_energy_mean": ("potential energy, mean (m^4)", 1.0),
    "mass_drift": ("largest relative mass drift (1)", 1.0),
    "solver_iterations_mean": ("solver iterations a step, mean", 1.0),
    "step_seconds": ("wall time a step, median (ms)", 1e3),
    "wall_seconds_per_step": ("wall time a step, mean (ms)", 1e3),
}

#: units of swept scene keys that are not lengths (lengths are in the scene's unit, written m)
KEY_UNITS = {
    "material.fill": "fraction of the container",
    "material.gamma": "tan of the friction angle",
    "grid.n": "cells across",
    "rotation.steps_per_revolution": "steps a revolution",
    "rotation.revolutions": "rev",
    "rotation.beta": "deg",
    "rotation.ratio": "of the spin frequency",
    "container.angle": "deg",
    "solver.tol_complementarity": "cells",
}

#: container keys that are no lengths
_NOT_LENGTHS = ("container.kind", "container.path", "container.sha256", "container.rotate", "container.angle",
                "container.scale")


def key_label(key: str) -> str:
    """Axis label of a swept scene key, with its unit where it has one."""
    if key in KEY_UNITS:
        return f"{key} ({KEY_UNITS[key]})"
    if key.startswith("container.") and key not in _NOT_LENGTHS:
        return f"{key} (m)"
    return key


def plot_sweep(table: list[dict], key: str, columns, path: Path) -> str:
    """Each of ``columns`` against the swept ``key``; runs that differ in other swept keys are separate lines.

    Panels are titled by :data:`SWEEP_LABELS` (what and unit) and the x axis by
    :func:`key_label`.
    """
    others = [k for k in (table[0] if table else {}) if k not in columns and k != key]
    groups: dict[tuple, list[dict]] = {}
    for row in table:
        groups.setdefault(tuple(str(row.get(k)) for k in others), []).append(row)
    cols = [c for c in columns if any(isinstance(r.get(c), (int, float)) for r in table)]
    n = max(1, len(cols))
    ncols = 3 if n > 4 else 2 if n > 1 else 1
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(3.4 * ncols, 2.6 * nrows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols)).ravel()
    for ax, col in zip(axes, cols):
        for label, rows in groups.items():
            title, factor = SWEEP_LABELS.get(col, (col, 1.0))
            pts = [(r[key], r[col] * factor) for r in rows
                   if isinstance(r.get(col), (int, float)) and _numeric(r[key])]
            pts.sort()
            if pts:
                x, y = zip(*pts)
                name = ", ".join(f"{k}={v}" for k, v in zip(others, label)) or None
                ax.plot(x, y, "o-", ms=4, label=name)
        ax.set_xlabel(key_label(key), fontsize=8)
        ax.set_title(SWEEP_LABELS.get(col, (col, 1.0))[0], fontsize=8)
        ax.tick_params(labelsize=7)
        if len(groups) > 1:
            ax.legend(fontsize=6)
    for ax in axes[len(cols):]:
        ax.set_visible(False)
    return _save(fig, path)


def _numeric(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


__all__ = ["plot_distance", "plot_phase", "plot_energy", "plot_solver", "plot_sweep", "key_label", "SWEEP_LABELS"]
