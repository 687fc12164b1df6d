"""granlab plugin: the report ``inclinations``, a CSV of the free surface's inclination at every snapshot of every run."""

import granlab
from granlab.parameters import Parameter
from granlab.plugins import ReportKind, ReportOutcome


def write_inclinations(study, store, out_dir, progress, wall_margin=1.5):
    """``inclinations.csv``: run, key, frame, time (revolutions) and inclination (degrees) of each snapshot."""
    import csv
    import math

    from granlab.diagnostics import surface_series
    from granlab.reports import html as H  # heavy libraries are imported here, when the report is written

    rows, missing = [], []
    for scene in study.runs:
        key = store.key(scene)
        if not store.is_complete(key):
            missing.append(study.run_label(scene))
            continue
        with store.open(key) as ds:
            series = surface_series(ds.load(), wall_margin=wall_margin)
        for frame, t, angle in zip(series.frame.values, series.frame_time.values, series.inclination_deg.values):
            rows.append([scene.name, key, int(frame), f"{t / (2 * math.pi):.6g}", f"{angle:.4f}"])
        if progress:
            progress(f"  inclinations of {scene.name}: {series.sizes['frame']} snapshots")

    def build(folder):  # a temporary folder, renamed into place when complete
        with open(folder / "inclinations.csv", "w", newline="", encoding="utf-8") as f:
            csv.writer(f).writerows([["run", "key", "frame", "time_rev", "inclination_deg"], *rows])
        H.write_summary(folder, {**H.summary_head("granlab inclinations", study, store),
                                 "snapshots": len(rows), "missing": missing})

    out = H.write_folder(out_dir or H.default_out_dir(study), build)
    return ReportOutcome(out, lines=tuple(f"inclinations: {name} is not complete" for name in missing))


@granlab.hookimpl
def granlab_reports():
    return [ReportKind(name="inclinations", writer=write_inclinations,
                       doc="a CSV of the free surface's inclination at every snapshot of every run",
                       parameters=(Parameter("wall_margin", float, 1.5,
                                             "surface points kept at least this many cells from a wall", low=0.0),))]
