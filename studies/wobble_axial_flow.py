"""Wobble study: a drum whose spin axis rocks (or precesses) makes the material flow along the axis.

Usage:  python studies/wobble_axial_flow.py [--solver alg2] [--n 24] [--steps-per-revolution 48]
                                            [--revolutions 8] [--beta 10] [--ratio 0.25] [--out reports/wobble]

A cylinder (radius 0.5, length 1.5, half full, gamma = 0.7) spins about its own axis y
while that axis moves (``wobbled_axis``): it rocks up and down in the vertical plane,
``psi(t) = beta sin(ratio t)``, or precesses on a cone of half-angle beta about a
horizontal mean axis (its elevation then goes as ``-beta sin(ratio t)`` too, for small
beta).  A fixed horizontal axis is the control.

Measured at every snapshot: the elevation of the spin axis ``psi`` and the tilt ``tau`` of
the free surface along the cylinder's axis, the angle between the plane fitted to the
surface (points more than 1.5 cells from the walls) and the axis: 0 while the surface
contains the axis, as at rest and in the control.  Material that rode up with a rising
end slides down along the axis in the flowing layer, so the surface tilts towards the
lab horizontal: tau follows psi, smaller and later.  A fit ``tau = A sin(ratio t - lag) +
c`` over the last wobble period gives the amplitude A (reported with A / beta) and the lag.

**Quasi-static tilt.**  Material stops drifting along the axis when the surface's line of
steepest descent is perpendicular to the axis: ``sin tau = sin psi / cos(mu)`` (with
``tan mu = gamma``), so a drum held at elevation psi ends with its surface tilted by
``asin(sin psi / cos mu)``, more than psi itself (12.2 degrees for psi = 10, gamma = 0.7).
The plot shows it as a dotted line; a slow wobble approaches it, a fast one lags and falls
short.

Writes ``OUT/wobble_axial_flow.png`` (the plot) and ``OUT/summary.json`` (the numbers).
Runs for minutes (alg2 at n = 24: under a second a step on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from granlab.scene import scene_from_dict
from granlab.simulation import build_run
from granlab.surface import surface_normal, tilt_to_axis

DRUM = {"kind": "cylinder", "radius": 0.5, "length": 1.5}


def wobble_run(rotation: dict, n: int, steps_per_revolution: int, revolutions: float, solver: str, every: int = 2):
    """(times in revolutions, axis elevation psi in degrees, surface tilt tau in degrees, mass drift, seconds)."""
    scene = scene_from_dict({
        "container": DRUM, "material": {"gamma": 0.7, "fill": 0.5}, "grid": {"n": n}, "solver": {"kind": solver},
        "rotation": {**rotation, "steps_per_revolution": steps_per_revolution, "revolutions": revolutions},
    })
    run = build_run(scene)
    schedule, fill = scene.schedule, run.initial_fill
    axis_body = np.array([0.0, 1.0, 0.0])  # the cylinder's own axis
    times, psi, tau = [0.0], [0.0], [0.0]
    start = time.perf_counter()
    for k in range(1, scene.n_steps + 1):
        t = 2 * math.pi * k / steps_per_revolution
        up = schedule.up(t)
        fill = run.solver.step(fill, up).fill
        if k % every == 0 or k == scene.n_steps:
            a_lab = schedule.orientation(t) @ axis_body
            times.append(k / steps_per_revolution)
            psi.append(math.degrees(math.asin(float(np.clip(a_lab[2], -1, 1)))))
            tau.append(tilt_to_axis(surface_normal(fill, run.open_frac, run.grid, up), axis_body))
    drift = abs(float(fill.sum()) / float(run.initial_fill.sum()) - 1)
    return np.array(times), np.array(psi), np.array(tau), drift, time.perf_counter() - start


def fit_wobble(times_rev, values, ratio: float, window_rev: float):
    """Least-squares ``A sin(ratio t - lag) + c`` over the last ``window_rev`` revolutions: (A, lag in degrees, c)."""
    t = 2 * math.pi * np.asarray(times_rev)
    keep = np.asarray(times_rev) >= times_rev[-1] - window_rev - 1e-9
    basis = np.column_stack([np.sin(ratio * t[keep]), np.cos(ratio * t[keep]), np.ones(keep.sum())])
    (s, c, offset), *_ = np.linalg.lstsq(basis, np.asarray(values)[keep], rcond=None)
    amplitude = math.hypot(s, c)
    lag = math.degrees(math.atan2(-c, s))  # A sin(x - lag) = A cos(lag) sin x - A sin(lag) cos x
    return amplitude, lag, offset


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", default="alg2")
    parser.add_argument("--n", type=int, default=24)
    parser.add_argument("--steps-per-revolution", type=int, default=48)
    parser.add_argument("--revolutions", type=float, default=8.0)
    parser.add_argument("--beta", type=float, default=10.0)
    parser.add_argument("--ratio", type=float, default=0.25)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent.parent / "reports" / "wobble"))
    parser.add_argument("--replot", action="store_true", help="redraw the plot from OUT/summary.json only")
    args = parser.parse_args(argv)
    if args.replot:
        out = Path(args.out)
        summary = json.loads((out / "summary.json").read_text())
        add_quasi_static(summary)
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        plot(summary, out / "wobble_axial_flow.png")
        print(f"wrote {out / 'wobble_axial_flow.png'}")
        return
    warnings.simplefilter("ignore")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    common = (args.n, args.steps_per_revolution)
    period_rev = 1.0 / abs(args.ratio)
    cases = {
        "rock": {"kind": "wobbled_axis", "mode": "rock", "beta": args.beta, "ratio": args.ratio,
                 "towards": [0, 0, 1]},
        "precess": {"kind": "wobbled_axis", "mode": "precess", "beta": args.beta, "ratio": args.ratio,
                    "towards": [1, 0, 0]},
        "fixed": {"kind": "fixed_axis", "axis": [0, 1, 0]},
    }
    results = {}
    for name, rotation in cases.items():
        revolutions = args.revolutions if name != "fixed" else min(args.revolutions, 2.0)
        times, psi, tau, drift, seconds = wobble_run(rotation, *common, revolutions, args.solver)
        entry = {"rotation": rotation, "revolutions": revolutions, "mass_drift": drift, "seconds": round(seconds, 1),
                 "max_abs_tau_deg": float(np.abs(tau).max()), "times_rev": times.tolist(), "psi_deg": psi.tolist(),
                 "tau_deg": tau.tolist()}
        if name != "fixed":
            window = min(period_rev, revolutions)
            a_psi, lag_psi, _ = fit_wobble(times, psi, args.ratio, window)
            a_tau, lag_tau, c_tau = fit_wobble(times, tau, args.ratio, window)
            entry.update(psi_amplitude_deg=a_psi, tau_amplitude_deg=a_tau, tau_over_beta=a_tau / args.beta,
                         tau_lag_deg=(lag_tau - lag_psi + 180) % 360 - 180, tau_offset_deg=c_tau)
        results[name] = entry
        print(f"{name}: {seconds:.0f} s, mass drift {drift:.1e}, max |tau| {entry['max_abs_tau_deg']:.2f} deg"
              + (f", psi amplitude {entry['psi_amplitude_deg']:.2f}, tau amplitude {entry['tau_amplitude_deg']:.2f} "
                 f"deg (tau/beta {entry['tau_over_beta']:.2f}), lag {entry['tau_lag_deg']:.0f} deg of wobble phase"
                 if name != "fixed" else ""), flush=True)
    summary = {"drum": DRUM, "gamma": 0.7, "fill": 0.5, "solver": args.solver, "n": args.n,
               "steps_per_revolution": args.steps_per_revolution, "beta_deg": args.beta, "ratio": args.ratio,
               "cases": results}
    add_quasi_static(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot(summary, out / "wobble_axial_flow.png")
    print(f"wrote {out / 'wobble_axial_flow.png'} and {out / 'summary.json'}")


def quasi_static_tilt(psi_deg, gamma: float):
    """asin(sin psi / cos mu): the surface tilt at which nothing drifts along an axis held at elevation psi."""
    mu = math.atan(gamma)
    return np.degrees(np.arcsin(np.clip(np.sin(np.radians(psi_deg)) / math.cos(mu), -1, 1)))


def add_quasi_static(summary: dict) -> None:
    summary["quasi_static_tau_amplitude_deg"] = float(quasi_static_tilt(summary["beta_deg"], summary["gamma"]))
    for name in ("rock", "precess"):
        case = summary["cases"][name]
        case["tau_over_quasi_static"] = case["tau_amplitude_deg"] / summary["quasi_static_tau_amplitude_deg"]


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, constrained_layout=True)
    colours = {"rock": "tab:blue", "precess": "tab:orange", "fixed": "tab:gray"}
    for ax, name in zip(axes, ("rock", "precess")):
        case = summary["cases"][name]
        t = case["times_rev"]
        ax.plot(t, case["psi_deg"], "--", color="k", lw=1, label=r"spin axis elevation $\psi$")
        ax.plot(t, quasi_static_tilt(np.array(case["psi_deg"]), summary["gamma"]), ":", color="k", lw=1,
                label=r"quasi-static tilt $\arcsin(\sin\psi / \cos\mu)$")
        ax.plot(t, case["tau_deg"], color=colours[name], lw=1.8,
                label=rf"surface tilt along the axis $\tau$ (amplitude {case['tau_amplitude_deg']:.1f}$^\circ$, "
                      rf"lag {case['tau_lag_deg']:.0f}$^\circ$)")
        fixed = summary["cases"]["fixed"]
        ax.plot(fixed["times_rev"], fixed["tau_deg"], color=colours["fixed"], lw=1.2,
                label=r"$\tau$ with a fixed horizontal axis")
        ax.axhline(0, color="k", lw=0.5)
        top = 1.9 * max(summary["quasi_static_tau_amplitude_deg"], float(np.nanmax(np.abs(case["tau_deg"]))))
        ax.set_ylim(-top / 1.9 * 1.15, top)
        ax.set_ylabel("degrees")
        ax.set_title(f"{name}: beta = {summary['beta_deg']:g} deg, ratio = {summary['ratio']:g} "
                     f"(wobble period {1 / abs(summary['ratio']):g} rev)", fontsize=10)
        ax.legend(fontsize=8, loc="upper left", ncol=2)
    axes[-1].set_xlabel("revolutions of the drum")
    drum = summary["drum"]
    fig.suptitle(f"Axial flow in a wobbled drum (r = {drum['radius']}, L = {drum['length']}, half full, "
                 f"gamma = {summary['gamma']}; {summary['solver']}, n = {summary['n']}, "
                 f"{summary['steps_per_revolution']} steps/rev)", fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
