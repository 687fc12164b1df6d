"""The ``granlab`` command: a thin layer over :mod:`granlab.scene`, :mod:`granlab.simulation` and :mod:`granlab.dataset`.

::

    granlab --version
    granlab [--strict-plugins] COMMAND ...
    granlab run SCENE [-o OUT.nc] [--set KEY=VALUE ...] [--quiet] [--progress auto|always|never] [--json]
    granlab plugins [--json]
    granlab study FILE.toml [--store DIR] [--force] [--dry-run] [--jobs N] [--scheduler [ADDRESS]]
                  [--no-report] [--verify] [--set KEY=VALUE ...] [--quiet] [--progress auto|always|never]
    granlab store ls|show|verify|rm STORE [KEY ...] [--yes]
    granlab report FILE.toml [--kind NAME] [--option NAME=VALUE ...] [--store DIR] [--out DIR] [--no-images]
                   [--no-3d-view] [--verify] [--set KEY=VALUE ...]
    granlab export RUN.nc --vtk DIR [--frame lab|container]
    granlab bench FILE.toml [--store DIR] [--out DIR] [--set KEY=VALUE ...]     (granlab report --kind bench)
    granlab stress FILE.toml [--store DIR] [--out DIR] [--set KEY=VALUE ...]    (granlab report --kind stress)

SCENE is a TOML file or the name of an embedded scene (``granlab/scenes/NAME.toml``).
Bad input is one line on stderr, ``granlab: error: FILE: KEY: message``, and exit status 2;
a solver told to raise on failure gives exit status 1; nothing is written in either case.
``granlab plugins`` lists every registered container, schedule, solver, species pattern and
report with the package (and version) that provides it and its parameters.  A study's
report (``[study] report``, ``granlab report --kind``) is written by the registered report
kind of that name.  A plugin that failed to load (its import or its hook raised) is one
``granlab: warning:`` line and the command carries on without it, except where it matters:
``granlab plugins`` then exits with status 1 after the listing, naming it, so that a
plugin's own CI fails; and ``--strict-plugins`` (or the environment variable
``GRANLAB_STRICT_PLUGINS=1``) makes every command stop with that error and status 1.  A
broken plugin set (a name registered twice, an unknown hook) is one error line and exit
status 2.  A closed standard output (``granlab plugins | head``) ends the command quietly
with status 1, not a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import warnings
from pathlib import Path

from . import __version__, compile_ahead, compile_notice, plugins, store_command
from .containers import ContainerError
from .schedules import ScheduleError
from .scene import SceneError, embedded_scenes, load_scene
from .solvers import SolverError

EXIT_FAILURE = 1
EXIT_USAGE = 2
#: set to 1 (or true, yes) to make a plugin that fails to load an error for every command
STRICT_PLUGINS_ENV = "GRANLAB_STRICT_PLUGINS"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="granlab",
        description="Granular flow in slowly rotating containers (Elperin & Vikhansky 2002).",
    )
    parser.add_argument("--version", action="version", version=f"granlab {__version__}")
    parser.add_argument("--strict-plugins", action="store_true",
                        help=f"a plugin that fails to load is an error (exit status 1), not a warning; "
                        f"also {STRICT_PLUGINS_ENV}=1")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run = sub.add_parser(
        "run",
        help="run one scene and write its dataset (netCDF4)",
        description="Run one scene and write its run dataset (netCDF4).",
        epilog=f"embedded scenes: {', '.join(embedded_scenes())}",
    )
    run.add_argument("scene", metavar="SCENE", help="scene file (TOML) or the name of an embedded scene")
    run.add_argument("-o", "--output", metavar="OUT.nc", help="dataset to write (default: SCENE_STEM.nc here)")
    run.add_argument(
        "--set",
        dest="overrides",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override a scene key, e.g. --set grid.n=24 (VALUE is a TOML value); repeatable",
    )
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no summary")
    _progress_option(run)
    run.add_argument("--json", action="store_true",
                     help="print the summary as one line of JSON (the dataset's path, steps, wall time, mass drift, "
                     "solver effort) instead of the text lines")
    listing = sub.add_parser(
        "plugins",
        help="list containers, schedules, solvers, species patterns and reports, who provides each, and their parameters",
        description="List every registered container, schedule, solver, species pattern and report with the package "
        "and version that provides it and its parameters (type and range, default, doc).",
    )
    listing.add_argument("--json", action="store_true", help="print the listing as JSON")
    _study_parser(sub)
    store_command.add_parser(sub)
    _report_parsers(sub)
    _bench_parsers(sub)
    return parser


PROGRESS_CHOICES = ("auto", "always", "never")


def _progress_option(parser) -> None:
    parser.add_argument("--progress", choices=PROGRESS_CHOICES, default="auto",
                        help="progress bars on stderr: auto (the default) draws them only when stderr is a terminal")


def show_progress(args) -> bool:
    """Whether to draw progress bars: ``--progress`` (auto: only on a terminal), and never with ``--quiet``."""
    if getattr(args, "quiet", False) or args.progress == "never":
        return False
    if args.progress == "always":
        return True
    isatty = getattr(sys.stderr, "isatty", None)
    return bool(isatty and isatty())


def main(argv=None) -> int:
    """Entry point of the ``granlab`` console script; returns the exit status."""
    try:
        status = _main(argv)
        sys.stdout.flush()  # a closed pipe shows here, not at interpreter exit
        return status
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_FAILURE


def _silence_stdout() -> None:
    """Point stdout at the null device: the reader has gone, and Python's final flush must not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - a stdout without a file descriptor (tests' StringIO)
        pass


def _main(argv) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    strict = args.strict_plugins or strict_plugins_from_environment()
    try:
        failures = _load_plugins(warn=not strict)
    except plugins.PluginError as e:
        _error(str(e))
        return EXIT_USAGE
    if failures and strict:
        for message in failures:
            _error(_as_error(message) + " (--strict-plugins)")
        return EXIT_FAILURE
    if args.command == "run":
        return _run(args, argv)
    if args.command == "plugins":
        return _plugins(args, failures)
    if args.command == "study":
        return _study(args)
    if args.command == "store":
        return store_command.main(args)
    if args.command in ("report", *ALIASES):
        return _report(args)
    if args.command == "export":
        return _export(args)
    return EXIT_USAGE  # pragma: no cover - argparse rejects unknown commands


def strict_plugins_from_environment() -> bool:
    """Whether ``GRANLAB_STRICT_PLUGINS`` asks for a plugin that fails to load to be an error."""
    return os.environ.get(STRICT_PLUGINS_ENV, "").strip().lower() in ("1", "true", "yes", "on")


def _load_plugins(warn: bool = True) -> list[str]:
    """Build the registry now; return what failed to load, each once (one warning line each when ``warn``).

    The failures are the plugin manager's record, so they are reported however often the
    registry has been built in this process.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", plugins.PluginLoadWarning)
        plugins.registry()
    for w in caught:
        if not issubclass(w.category, plugins.PluginLoadWarning):  # pragma: no cover - passed through unchanged
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    failures = list(dict.fromkeys(plugins.plugin_manager().load_failures))
    if warn:
        for message in failures:
            print(f"granlab: warning: {message}", file=sys.stderr)
    return failures


def _as_error(message: str) -> str:
    return message.removesuffix("; carrying on without it")


def _error(message: str) -> None:
    print(f"granlab: error: {message}", file=sys.stderr)


def _run(args, argv) -> int:
    from .dataset import write_dataset
    from .simulation import SolverWarningSummary, run_scene

    try:
        scene = load_scene(args.scene, overrides=args.overrides)
    except (SceneError, ContainerError, ScheduleError, ValueError) as e:
        _error(str(e) if isinstance(e, SceneError) else f"{args.scene}: {e}")
        return EXIT_USAGE
    out = Path(args.output) if args.output else Path.cwd() / f"{scene.name}.nc"
    problem = output_problem(out) or _memory_problem(scene)
    if problem:
        _error(problem)
        return EXIT_USAGE

    try:
        with warnings.catch_warnings():
            # the run's summary is printed below from the dataset, not as a Python warning
            warnings.simplefilter("ignore", SolverWarningSummary)
            if not args.quiet:
                compile_notice.enable()
            compile_ahead.start(scene)
            ds = run_scene(scene, progress=show_progress(args))
    except SceneError as e:
        _error(str(e))
        return EXIT_USAGE
    except (ContainerError, ScheduleError, ValueError) as e:
        _error(f"{scene.source}: {e}")
        return EXIT_USAGE
    except SolverError as e:
        _error(f"{scene.source}: solver: {e}")
        return EXIT_FAILURE
    except KeyboardInterrupt:
        _error("interrupted; nothing written")
        return 130

    command = "granlab " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    ds.attrs["history"] += f"; {command}"
    try:
        write_dataset(ds, out)
    except OSError as e:
        _error(f"{out}: cannot write: {e}")
        return EXIT_FAILURE

    warned = int(ds.attrs["solver_warning_steps"])
    if warned:
        print(
            f"granlab: warning: {scene.solver_kind} warned in {warned} of {scene.n_steps} steps "
            f"({int((~ds.solver_converged).sum())} did not converge); first at {ds.attrs['solver_first_warning']}",
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps({"output": str(out.resolve()), **summary_fields(ds)}, allow_nan=False))
    elif not args.quiet:
        print(f"wrote {out.resolve()}")
        print(summary(ds))
    return 0


def output_problem(out: Path) -> str | None:
    """Why ``out`` cannot take the run's dataset, found before the run (one line), or None.

    A temporary file is created beside ``out`` and removed: the dataset is written the
    same way (:func:`granlab.dataset.write_dataset`), so a folder that takes it takes the
    dataset.
    """
    import tempfile

    if out.is_dir():
        return f"{out}: -o: is a directory; name the dataset file, e.g. {out / 'run.nc'}"
    parent = out.parent
    if parent.exists() and not parent.is_dir():
        return f"{out}: -o: {parent} is a file, not a folder"
    if not parent.is_dir():
        return f"{out}: -o: output directory {parent} does not exist"
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".probe", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        return f"{out}: -o: cannot write in {parent}: {e.strerror or e}"
    return None


def _memory_problem(scene) -> str | None:
    """The study's memory check for this one run (before its first step), as one line, or None."""
    from .study import Study, StudyError, check_memory

    one = Study(name=scene.name, description="", path=Path(str(scene.source)), sweep={}, mode="product",
                runs=[scene], store_path=Path.cwd())
    try:
        check_memory(one)
    except StudyError as e:
        return str(e)
    return None


# -- granlab study -------------------------------------------------------------------------


def _study_parser(sub) -> None:
    study = sub.add_parser(
        "study",
        help="run every run of a study that is not in the store yet, then write its report",
        description="Run every run of a study (a scene plus a sweep) that is not complete in the result store, "
        "then write the study's report. A rerun of a finished study runs nothing.",
    )
    study.add_argument("study", metavar="FILE.toml", help="study file (a scene plus [study], [sweep], [store])")
    study.add_argument("--store", metavar="DIR", help="result store folder (default: [store] path, else ./results)")
    study.add_argument("--force", action="store_true", help="rerun the runs already in the store")
    study.add_argument("--dry-run", action="store_true", help="list what would run; run and write nothing")
    study.add_argument("-j", "--jobs", type=_positive_int, default=1, metavar="N",
                       help="runs at once, each in its own process (numba threads per run: cores / N)")
    study.add_argument("--scheduler", nargs="?", const="local", default=None, metavar="ADDRESS",
                       help="send the runs to the dask.distributed scheduler at ADDRESS (e.g. tcp://host:8786); "
                       "without ADDRESS, to a local dask cluster of --jobs workers")
    study.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    study.add_argument("--verify", action="store_true",
                       help="check every stored dataset against its recorded SHA-256 (default: its size and netCDF signature)")
    study.add_argument("--set", dest="overrides", metavar="KEY=VALUE", action="append", default=[],
                       help="override a scene key of every run, e.g. --set grid.n=24; repeatable")
    study.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    _progress_option(study)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _study(args) -> int:
    from .store import Store, StoreError
    from .runner import run_study
    from .study import StudyError, check_memory, estimated_bytes, load_study

    try:
        study = load_study(args.study, overrides=args.overrides)
        check_memory(study, jobs=1 if args.dry_run else args.jobs)
    except (SceneError, ContainerError, ScheduleError, ValueError) as e:
        _error(str(e) if isinstance(e, SceneError) else f"{args.study}: {e}")
        return EXIT_USAGE
    store_path = Path(args.store).expanduser().absolute() if args.store else study.store_path
    if store_path.exists() and not store_path.is_dir():
        where = "--store" if args.store else ("store.path" if study.store_from_file else "store")
        _error(f"{args.study}: {where}: the store must be a folder; {store_path} is a file")
        return EXIT_USAGE
    store = Store(store_path, verify=args.verify)
    total = len(study.runs)
    if not study.sweep:
        shape = "no sweep"
    elif study.mode == "zip":
        shape = f"zip of {', '.join(study.sweep)} ({len(next(iter(study.sweep.values())))} values each)"
    else:
        shape = "product of " + " x ".join(f"{k} ({len(v)})" for k, v in study.sweep.items())
    print(f"study {study.name}: {total} run{'s' if total != 1 else ''} ({shape}); store {store.path}")
    keys = [store.key(scene) for scene in study.runs]
    records = {k: store.record(k) or {} for k in keys}
    done = [k for k in keys if records[k].get("status") == "complete"]
    broken = [k for k in keys if records[k].get("status") == "broken"]
    for k in broken:
        print(f"  broken   {k}  {records[k]['error']}")

    if args.dry_run:
        for scene, key in zip(study.runs, keys):
            state = "stored " if key in done and not args.force else "would run"
            if key in broken:
                state = "rerun"
            print(f"  {state:<9}  {key}  {study.run_label(scene)}  (n = {scene.n}, {scene.n_steps} steps, "
                  f"solver {scene.solver_kind}, ~{estimated_bytes(scene) / 2**20:.0f} MB)")
        would = total if args.force else total - len(done)
        print(f"dry run: {would} would run, {total - would} already in the store; nothing run or written")
        return 0
    if len(done) == total and not args.force:
        which = "the run is" if total == 1 else f"all {total} runs are"
        print(f"nothing to run: {which} complete in {store.path} (--force reruns {'it' if total == 1 else 'them'})")
        return _study_report(study, store, args)

    todo = total if args.force else total - len(done)
    how = (f" on dask ({args.scheduler})" if args.scheduler else f", {args.jobs} at once" if args.jobs > 1 else "")
    rerun = f"; {len(broken)} broken (its dataset is damaged; rerun)" if broken and not args.force else ""
    print(f"running {todo} run{'s' if todo != 1 else ''}{how}; {total - todo} already in the store{rerun}", flush=True)
    todo_keys = set(keys) if args.force else set(keys) - set(done)
    first = next((scene for scene, key in zip(study.runs, keys) if key in todo_keys), None)
    if not args.scheduler:
        # runs in worker processes compile there, out of this listener's sight (it sees this process's share)
        if not args.quiet:
            compile_notice.enable()
        if first is not None and compile_ahead.start(first) and args.jobs > 1:
            # each run process would compile the same kernels from an empty cache, all at once: they are compiled
            # into the cache here first, and the runs load them
            compile_ahead.wait("solver")
            compile_ahead.wait("layer")
    try:
        outcome = run_study(study, store, force=args.force, jobs=args.jobs, scheduler=args.scheduler,
                            progress=show_progress(args), echo=lambda line: print("  " + line, flush=True))
    except (StudyError, StoreError) as e:
        _error(str(e))
        return EXIT_USAGE
    except KeyboardInterrupt:
        _error("interrupted; the runs completed so far are in the store, a rerun goes on from there")
        return 130
    failed = len(outcome.failed)
    print(f"ran {len(outcome.ran)} run{'s' if len(outcome.ran) != 1 else ''} in {outcome.seconds:.1f} s; "
          f"{len(outcome.skipped)} already in the store; {failed} failed")
    complete = sum(store.is_complete(k) for k in keys)
    print(f"results: {store.path} ({complete} of {total} runs complete)")
    status = _study_report(study, store, args)
    return EXIT_FAILURE if failed else status


def _study_report(study, store, args) -> int:
    """The report stage: the study's ``[study] report`` kind, unless --no-report."""
    if args.no_report:
        return 0
    return _write_report(study, store, study.report, out_dir=None, options={})


def _write_report(study, store, kind: str, out_dir, options: dict) -> int:
    """Write the report ``kind`` (a registered report kind) of ``study``; its lines, then where it is; the exit status.

    A report that cannot be written is one error line: a bad kind or option and a folder it
    may not replace exit with status 2, any other failure of the writer with status 1
    (the runs stay in the store).
    """
    from .parameters import ParameterError
    from .reports.html import ReportError

    where = f"{study.path}: report"
    try:
        report = plugins.registry().report(kind)
        options = report.options(options)
    except (plugins.UnknownKindError, ParameterError) as e:
        _error(f"{where}: {e}")
        return EXIT_USAGE
    try:
        written = report.write(study, store, out_dir, progress=lambda line: print("  " + line, flush=True), **options)
    except ReportError as e:
        _error(str(e))
        return EXIT_USAGE
    except OSError as e:
        _error(f"{where}: {kind}: {e}")
        return EXIT_FAILURE
    except Exception as e:  # noqa: BLE001 - the runs are stored; say why the report failed, with no traceback
        _error(f"{where}: {kind}: {type(e).__name__}: {e}")
        return EXIT_FAILURE
    for line in written.lines:
        print(line)
    page = written.folder / "index.html"
    print(f"report: {page if page.is_file() else written.folder}")
    return EXIT_FAILURE if written.failed else 0


# -- granlab report, granlab export ---------------------------------------------------------


def _report_parsers(sub) -> None:
    report = sub.add_parser(
        "report",
        help="(re)write a study's report from the result store alone",
        description="Write a study's report (the kind --kind names, else its [study] report; the standard report: "
        "index.html, images, summary.json) into reports/<study name>/ here, from the runs in the result store; "
        "nothing is run. Runs missing from the store are listed as missing.",
    )
    _report_arguments(report)
    report.add_argument("--no-images", action="store_true",
                        help="no 3-D pictures or GIF (the plots are still drawn); the standard report's images=false")
    report.add_argument("--verify", action="store_true",
                        help="check every stored dataset against its recorded SHA-256 (default: its size and netCDF signature)")
    report.add_argument("--no-3d-view", dest="view3d", action="store_false",
                        help="no interactive 3-D view (and no copy of plotly's JavaScript, 4.8 MB, in the folder); "
                        "the standard report's view3d=false")
    report.add_argument("--kind", metavar="NAME",
                        help="the report to write, a registered report kind (granlab plugins lists them; default: the "
                        "study's [study] report, else standard)")
    report.add_argument("--option", dest="options", metavar="NAME=VALUE", action="append", default=[],
                        help="an option of the report kind (VALUE is a TOML value), e.g. --option images=false; "
                        "repeatable")
    export = sub.add_parser(
        "export",
        help="write a run dataset as VTK files that ParaView opens as one time series",
        description="Write every snapshot of a run dataset as VTK files: the cells (fill and open fraction), the "
        "free surface, the container wall, gravity and the rotation axis, in the lab frame (the container turns, "
        "gravity points down) or the container frame, with a .pvd collection whose time is in revolutions: open "
        "it in ParaView and press play.",
    )
    export.add_argument("dataset", metavar="RUN.nc", help="run dataset (from granlab run, or a store's .nc file)")
    export.add_argument("--vtk", metavar="DIR", required=True, help="folder to write the VTK files into")
    export.add_argument("--frame", choices=("lab", "container"), default="lab",
                        help="lab: as the container turns in the lab (default); container: the container's own "
                        "frame, where gravity turns")


def _stored_study(args):
    """The study of ``args.study`` and its existing store, or None after one error line (bad study, no store)."""
    from .store import Store
    from .study import load_study

    try:
        study = load_study(args.study, overrides=args.overrides)
    except (SceneError, ContainerError, ScheduleError, ValueError) as e:
        _error(str(e) if isinstance(e, SceneError) else f"{args.study}: {e}")
        return None
    store_path = Path(args.store).expanduser().absolute() if args.store else study.store_path
    if not store_path.is_dir():
        _error(f"{args.study}: store: {store_path} is not a folder (run `granlab study {args.study}` first, "
               f"or name the store with --store)")
        return None
    return study, Store(store_path, verify=getattr(args, "verify", False))


def _report(args) -> int:
    """``granlab report`` (and ``granlab bench`` / ``granlab stress``, which name their kind)."""
    from .scene import parse_override

    found = _stored_study(args)
    if found is None:
        return EXIT_USAGE
    study, store = found
    kind = args.command if args.command in ALIASES else (args.kind or study.report)
    try:
        options = dict(parse_override(o, "--option") for o in getattr(args, "options", ()))
    except SceneError as e:
        _error(str(e))
        return EXIT_USAGE
    if getattr(args, "no_images", False):
        options["images"] = False
    if not getattr(args, "view3d", True):
        options["view3d"] = False
    status = _write_report(study, store, kind, args.out, options)
    keys = [store.key(scene) for scene in study.runs]
    missing = sum(not store.is_complete(k) for k in keys)
    if missing and args.command == "report" and status != EXIT_USAGE:
        print(f"granlab: warning: {missing} of {len(keys)} runs are not complete in {store.path}; "
              "the report lists each with its status (missing, failed, broken)", file=sys.stderr)
    return status


def _export(args) -> int:
    import xarray as xr

    from .export import ExportError, check_out_dir, export_vtk

    path = Path(args.dataset)
    try:
        check_out_dir(args.vtk)
    except ExportError as e:
        _error(str(e))
        return EXIT_USAGE
    try:
        ds = xr.open_dataset(path, engine="netcdf4")
    except (OSError, ValueError) as e:
        _error(f"{path}: cannot open as a run dataset: {e}")
        return EXIT_USAGE
    missing = [v for v in ("fill", "open_fraction", "orientation") if v not in ds]
    if missing or "grid_h" not in ds.attrs:
        _error(f"{path}: not a granlab run dataset (missing {', '.join(missing or ['grid_h'])})")
        return EXIT_USAGE
    try:
        with ds:
            pvd = export_vtk(ds.load(), args.vtk, stem=path.stem, frame=args.frame)
    except ExportError as e:
        _error(str(e))
        return EXIT_USAGE
    except OSError as e:
        _error(f"{args.vtk}: cannot write: {e}")
        return EXIT_FAILURE
    print(f"wrote {len(ds.frame)} snapshots ({args.frame} frame) to {Path(args.vtk).resolve()}; "
          f"open {pvd.resolve()} in ParaView")
    return 0


# -- granlab bench, granlab stress: granlab report --kind bench|stress ------------------------

#: commands that write one report kind: ``granlab bench FILE`` is ``granlab report FILE --kind bench``
ALIASES = {
    "bench": ("a work-precision report: each run's error against the exact plane and its seconds per revolution",
              "work_precision.png (log-log, Pareto front marked), table.md, index.html, summary.json"),
    "stress": ("a stress report: NaN/Inf, mass drift, slopes above gamma, solver non-convergence, wall time per run; "
               "every failure with its scene", "index.html, failures.md, summary.json; exit status 1 when a run fails"),
}


def _bench_parsers(sub) -> None:
    for name, (what, files) in ALIASES.items():
        cmd = sub.add_parser(name, help=f"write {what.split(':')[0]} from the result store",
                             description=f"Write {what}, from the runs in the result store (run them first with "
                             f"`granlab study FILE.toml`); nothing is run. Writes reports/<study name>/ here: {files}. "
                             f"The same as `granlab report FILE.toml --kind {name}`.")
        _report_arguments(cmd)


def _report_arguments(cmd) -> None:
    """The arguments of every command that writes a report from the store: the study, --store, --out, --set."""
    cmd.add_argument("study", metavar="FILE.toml", help="study file")
    cmd.add_argument("--store", metavar="DIR", help="result store folder (default: [store] path, else ./results)")
    cmd.add_argument("--out", metavar="DIR", help="report folder (default: reports/<study name> here)")
    cmd.add_argument("--set", dest="overrides", metavar="KEY=VALUE", action="append", default=[],
                     help="the same --set overrides the study was run with; repeatable")


def plugin_listing(reg=None) -> dict:
    """Every kind of ``reg`` (default: the process's registry): {category + "s": [{name, provider, package, version,
    doc, parameters | error}]}."""
    reg = reg or plugins.registry()
    out = {}
    for category in plugins.CATEGORIES:
        rows = []
        for name in reg.names(category):
            kind = reg.get(category, name)
            row = {"name": name, "provider": str(kind.provider), "package": kind.provider.package,
                   "version": kind.provider.version, "doc": kind.doc}
            try:
                params = kind.resolved_parameters() if category == "solver" else kind.parameters
                if category == "solver":
                    row["doc"] = kind.resolved_doc()
            except Exception as e:  # noqa: BLE001 - a solver whose module cannot load is listed with why
                row["error"] = f"cannot load: {type(e).__name__}: {e}"
                params = ()
            if params is None:
                row["parameters"] = None  # any keyword is passed on
            else:
                row["parameters"] = [
                    {"name": p.name, "type": p.type_name, "allowed": p.allowed(), "default": p.default_text(),
                     "doc": p.doc}
                    for p in params
                ]
            rows.append(row)
        out[category + "s"] = rows
    return out


def _plugins(args, failures=()) -> int:
    """Print the listing; exit status 1 when a plugin failed to load (after naming each), so a plugin's CI fails."""
    listing = plugin_listing()
    if args.json:
        print(json.dumps(listing, indent=2))
        return _name_failures(failures)
    lines = []
    for section, rows in listing.items():
        lines.append(f"{section}:")
        for row in rows:
            lines.append(f"  {row['name']}  [{row['provider']}]  {row['doc']}".rstrip())
            if "error" in row:
                lines.append(f"      ({row['error']})")
            elif row["parameters"] is None:
                lines.append("      (takes any keyword)")
            for p in row["parameters"] or ():
                lines.append(f"      {p['name']:<20} {p['allowed']:<30} default {p['default']:<12} {p['doc']}".rstrip())
        lines.append("")
    print("\n".join(lines).rstrip())
    return _name_failures(failures)


def _name_failures(failures) -> int:
    """One error line per plugin that failed to load, after the listing; the exit status (1 if any)."""
    if not failures:
        return 0
    sys.stdout.flush()
    for message in failures:
        _error(_as_error(message))
    return EXIT_FAILURE


def summary_fields(ds) -> dict:
    """The run's summary as plain values: steps, revolutions, wall time (s), relative mass drift, solver effort."""
    volume = ds.material_volume.values
    drift = float(abs(volume - volume[0]).max() / volume[0]) if volume[0] > 0 else 0.0
    iterations = ds.solver_iterations.values[1:]
    steps = int(ds.attrs["n_steps"])
    return {
        "steps": steps,
        "revolutions": steps / int(ds.attrs["steps_per_revolution"]),
        "wall_seconds": float(ds.attrs["setup_seconds"]) + float(ds.attrs["loop_seconds"]),
        "setup_seconds": float(ds.attrs["setup_seconds"]),
        "loop_seconds": float(ds.attrs["loop_seconds"]),
        "mass_drift": drift,
        "solver": str(ds.attrs.get("solver", "")),
        "solver_iterations": int(iterations.sum()),
        "solver_iterations_mean": float(iterations.mean()) if len(iterations) else 0.0,
        "solver_iterations_max": int(iterations.max()) if len(iterations) else 0,
        "unconverged_steps": int((~ds.solver_converged.values.astype(bool)).sum()),
        "solver_warning_steps": int(ds.attrs.get("solver_warning_steps", 0)),
        "snapshots": int(ds.sizes["frame"]),
    }


def summary(ds) -> str:
    """One line: steps, wall time, mass drift, solver effort."""
    from .mixing.run import species_note

    f = summary_fields(ds)
    note = species_note(ds)
    return (
        f"{f['steps']} steps ({f['revolutions']:g} rev) in {f['wall_seconds']:.1f} s; mass drift {f['mass_drift']:.1e} "
        f"(relative); solver iterations {f['solver_iterations']} total, {f['solver_iterations_mean']:.0f} mean, "
        f"{f['solver_iterations_max']} max per step; {f['unconverged_steps']} steps unconverged"
        + (f"; {note}" if note else "")
    )


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
