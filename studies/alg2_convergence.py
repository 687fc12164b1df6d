"""Agreement of alg2 with newton on the paper's three scenes, as the grid is refined.

Usage:  python studies/alg2_convergence.py run --scene pyramid_diag --n 24 32 48 [--steps 120] [--revolutions 1.5]
                                               [--alg2 key=value ...] [--out /tmp/conv]
        python studies/alg2_convergence.py report --out /tmp/conv --report reports/alg2_convergence

``run`` marches the half-filled scene (gamma = 0.7) with both solvers at the same steps
and, for each grid, appends a row to ``OUT/results_<scene>.csv``: the worst and the mean over the
snapshots of the fill difference (the sum of |fill_alg2 - fill_newton| over the material
volume), the largest distance between the two free surfaces inside the container
(cells, points more than one cell from a wall; ``granlab.testing.agreement``), alg2's
iterations and unconverged steps, and both wall times; it also keeps both runs' fills
every 30 degrees in ``OUT/<scene>_n<n>.npz`` for the side-by-side report.
``report`` writes ``README.md`` with the table and the observed order of convergence
(the slope of log difference against log n between successive grids, and of a
least-squares fit over all of them).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
import warnings
from pathlib import Path

import numpy as np

from granlab import verification as V
from granlab.containers import Cone, Pyramid
from granlab.testing import agreement

SCENES = {
    "pyramid_diag": (lambda: Pyramid(1.0, 1.0), (1.0, 1.0, 0.0), "pyramid about its base diagonal"),
    "pyramid_edge": (lambda: Pyramid(1.0, 1.0), (1.0, 0.0, 0.0), "pyramid about a base edge"),
    "cone": (lambda: Cone(), (1.0, 0.0, 0.0), "cone about a diameter of its base"),
}
FIELDS = ["scene", "n", "steps", "revolutions", "alg2_options", "worst_fill_difference", "mean_fill_difference",
          "surface_distance_cells", "alg2_unconverged", "alg2_iterations_mean", "alg2_iterations_max", "newton_s",
          "alg2_s"]


def option_value(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def compare(scene: str, n: int, steps: int, revolutions: float, options: dict, out: Path) -> dict:
    """Both solvers on one scene and grid; returns the results row (and saves the snapshots)."""
    make, axis, _ = SCENES[scene]
    runs, seconds = {}, {}
    for solver in ("newton", "alg2"):
        start = time.perf_counter()
        runs[solver] = V.march(make(), n, 0.7, 0.5, V.rotating(axis, steps, revolutions), solver,
                               options if solver == "alg2" else None)
        seconds[solver] = time.perf_counter() - start
    fills = {k: np.array(r.fills) for k, r in runs.items()}
    run = runs["alg2"]
    result = agreement(fills["newton"], fills["alg2"], run.open_frac, run.grid, min_wall_distance=1.0)
    material = float(fills["newton"][0].sum())
    diffs = np.abs(fills["newton"] - fills["alg2"]).reshape(len(run.fills), -1).sum(axis=1) / material
    every = max(1, steps // 12)
    kept = np.arange(0, len(run.fills), every)
    np.savez_compressed(out / f"{scene}_n{n}.npz", newton=fills["newton"][kept], alg2=fills["alg2"][kept],
                        degrees=360.0 * kept / steps, open_frac=run.open_frac, origin=np.asarray(run.grid.origin),
                        h=run.grid.h, orientations=np.array(run.orientations)[kept], difference=diffs[kept])
    return dict(scene=scene, n=n, steps=steps, revolutions=revolutions,
                alg2_options=" ".join(f"{k}={v}" for k, v in options.items()) or "defaults",
                worst_fill_difference=float(diffs.max()), mean_fill_difference=float(diffs.mean()),
                surface_distance_cells=float(result.max_surface_distance),
                alg2_unconverged=int(sum(not c for c in run.converged)),
                alg2_iterations_mean=float(np.mean(run.iterations)), alg2_iterations_max=int(max(run.iterations)),
                newton_s=seconds["newton"], alg2_s=seconds["alg2"])


def append_row(path: Path, row: dict):
    new = not path.exists()
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        if new:
            w.writeheader()
        w.writerow(row)


def orders(ns, values) -> tuple[list, float]:
    """Slopes of -log(value) against log(n) between successive grids, and of the least-squares line."""
    logs_n, logs_v = np.log(np.asarray(ns, float)), np.log(np.asarray(values, float))
    steps = [float(-(logs_v[i + 1] - logs_v[i]) / (logs_n[i + 1] - logs_n[i])) for i in range(len(ns) - 1)]
    fit = float(-np.polyfit(logs_n, logs_v, 1)[0]) if len(ns) > 1 else math.nan
    return steps, fit


def write_report(rows: list[dict], folder: Path, command: str, note: str = ""):
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    lines = ["# alg2 against newton as the grid is refined", "",
             f"Generated by `python studies/alg2_convergence.py {command}` from the runs of `python "
             "studies/alg2_convergence.py run` (the rows of `results.csv`; alg2 with its defaults unless the options "
             "column says otherwise).",
             "The half-filled scenes, gamma = 0.7, both solvers at the same steps (steps a revolution and revolutions "
             "in the table).",
             "Fill difference: the sum of |fill_alg2 - fill_newton| over the material volume at a snapshot (every step), "
             "its worst and mean over the run (bar: worst <= 0.02 at n = 48).",
             "Surfaces apart: the largest distance between the two free surfaces, points more than one cell inside "
             "the container, in cells.",
             "Order: the slope of -log(worst difference) against log(n), between successive grids and fitted over all.",
             "Seconds: wall time of each run on the shared 2-core development machine (noisy; compare within a row).",
             *([note] if note else []),
             *(["Where the revolutions differ between the grids of a scene, worst and mean are over runs of different "
                "lengths: the order compares them only as far as a run's worst phase falls inside the shorter run."]
               if len({r["revolutions"] for r in rows}) > 1 else []),
             "", "| scene | n | steps/rev | revolutions | alg2 options | worst fill difference | mean | surfaces apart "
             "(cells) | alg2 iterations (mean / max a step) | alg2 unconverged | newton s | alg2 s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['n']} | {r['steps']} | {float(r['revolutions']):g} | {r['alg2_options']} | "
                     f"{float(r['worst_fill_difference']):.4f} | "
                     f"{float(r['mean_fill_difference']):.4f} | {float(r['surface_distance_cells']):.2f} | "
                     f"{float(r['alg2_iterations_mean']):.0f} / {r['alg2_iterations_max']} | {r['alg2_unconverged']} | "
                     f"{float(r['newton_s']):.0f} | {float(r['alg2_s']):.0f} |")
    lines += ["", "| scene | grids | order of the worst difference (successive; fit) | order of the mean (successive; fit) "
              "| order of the surface distance (successive; fit) |", "|---|---|---|---|---|"]
    for scene in SCENES:
        mine = sorted((r for r in rows if r["scene"] == scene), key=lambda r: int(r["n"]))
        if len(mine) < 2:
            continue
        ns = [int(r["n"]) for r in mine]
        cells = []
        for key in ("worst_fill_difference", "mean_fill_difference", "surface_distance_cells"):
            steps, fit = orders(ns, [float(r[key]) for r in mine])
            cells.append(", ".join(f"{s:.2f}" for s in steps) + f"; {fit:.2f}")
        lines.append(f"| {scene} | {', '.join(map(str, ns))} | " + " | ".join(cells) + " |")
    (folder / "README.md").write_text("\n".join(lines) + "\n")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("run", "report"))
    parser.add_argument("--scene", nargs="+", default=list(SCENES))
    parser.add_argument("--n", type=int, nargs="+", default=[24, 32, 48])
    parser.add_argument("--steps", type=int, default=120, help="steps per revolution")
    parser.add_argument("--revolutions", type=float, default=1.5)
    parser.add_argument("--alg2", nargs="*", default=[], help="alg2 options as key=value")
    parser.add_argument("--out", default="alg2_convergence_runs", help="folder of the runs")
    parser.add_argument("--report", default="reports/alg2_convergence", help="folder of the report")
    parser.add_argument("--note", default="", help="a line for the report (e.g. the commit that ran the runs)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.action == "report":
        rows = []
        for path in sorted(out.glob("results_*.csv")):
            with open(path) as f:
                rows += list(csv.DictReader(f))
        rows.sort(key=lambda r: (list(SCENES).index(r["scene"]), int(r["n"])))
        write_report(rows, Path(args.report), " ".join(argv or []), args.note)
        return
    warnings.simplefilter("ignore")
    options = {k: option_value(v) for k, v in (kv.split("=", 1) for kv in args.alg2)}
    for scene in args.scene:
        for n in args.n:
            row = compare(scene, n, args.steps, args.revolutions, options, out)
            append_row(out / f"results_{scene}.csv", row)
            print(", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()), flush=True)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
