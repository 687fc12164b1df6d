"""granlab's own plugin: the built-in containers, schedules, solvers, species patterns and reports, registered through the public hooks.

The plugin manager registers this module first, exactly as it then registers the entry
points of installed packages (``granlab.plugins.build_plugin_manager``).  The report
writers import their modules (matplotlib, pyvista) only when a report is written.
"""

from __future__ import annotations

from .hookspecs import hookimpl
from .parameters import Parameter
from .plugins import ContainerKind, ReportKind, ReportOutcome, ScheduleKind, SolverKind, SpeciesPatternKind


@hookimpl
def granlab_containers():
    from .containers import BUILTIN_CONTAINERS
    from .mesh import MeshContainer

    return [ContainerKind.of(cls) for cls in BUILTIN_CONTAINERS.values()] + [ContainerKind.of(MeshContainer)]


@hookimpl
def granlab_schedules():
    from .schedules import BUILTIN_SCHEDULES

    return [ScheduleKind.of(cls) for cls in BUILTIN_SCHEDULES.values()]


@hookimpl
def granlab_solvers():
    # the lazy loaders of granlab.solvers.BUILTIN_SOLVERS stay the list of built-in solvers
    from .solvers import BUILTIN_SOLVERS

    return [SolverKind(name=name, loader=loader) for name, loader in BUILTIN_SOLVERS.items()]


@hookimpl
def granlab_species_patterns():
    from .mixing.patterns import BUILTIN_PATTERNS

    return [SpeciesPatternKind.of(cls) for cls in BUILTIN_PATTERNS.values()]


@hookimpl
def granlab_reports():
    return [
        ReportKind(name="standard", writer=_write_standard, parameters=STANDARD_OPTIONS,
                   doc="periodic-regime diagnostics, pictures, a 3-D view and plots per run, a sweep's table; "
                       "the mixing of runs with species"),
        ReportKind(name="bench", writer=_write_bench,
                   doc="work precision: each run's error against its exact plane and its seconds per revolution, "
                       "the Pareto front"),
        ReportKind(name="stress", writer=_write_stress,
                   doc="stress: NaN/Inf, mass drift, slopes above gamma, non-convergence per run; exit status 1 when "
                       "a run fails"),
    ]


#: the standard report's options (``granlab report --no-images``, ``--no-3d-view``)
STANDARD_OPTIONS = (
    Parameter("images", bool, True, "3-D pictures of the free surface and the GIF of each run (offscreen rendering)"),
    Parameter("view3d", bool, True, "the interactive 3-D view (and a copy of plotly's JavaScript, 4.8 MB)"),
)


def _write_standard(study, store, out_dir, progress, images=True, view3d=True):
    from .reports.standard import write_report

    return write_report(study, store, out_dir, images=images, progress=progress, view3d=view3d)


def _write_bench(study, store, out_dir, progress):
    from .reports.bench import write_bench_report

    return write_bench_report(study, store, out_dir, progress=progress)


def _write_stress(study, store, out_dir, progress):
    from .reports.stress import write_stress_report

    out, counts = write_stress_report(study, store, out_dir, progress=progress)
    lines = [f"FAILED {name}: {scene}: {'; '.join(why)}" for name, scene, why in counts["failures"]]
    lines.append(f"stress: {counts['passed']} of {counts['runs']} runs pass, {counts['failed']} fail "
                 f"({counts['not_complete']} not complete in the store)")
    return ReportOutcome(out, tuple(lines), failed=bool(counts["failed"]))
