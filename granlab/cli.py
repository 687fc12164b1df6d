"""The ``granlab`` command: a thin layer over :mod:`granlab.scene`, :mod:`granlab.simulation` and :mod:`granlab.dataset`.

::

    granlab run SCENE [-o OUT.nc] [--set KEY=VALUE ...] [--quiet]
    granlab plugins [--json]

SCENE is a TOML file or the name of an embedded scene (``granlab/scenes/NAME.toml``).
Bad input is one line on stderr, ``granlab: error: FILE: KEY: message``, and exit status 2;
a solver told to raise on failure gives exit status 1; nothing is written in either case.
``granlab plugins`` lists every registered container, schedule and solver with the
package (and version) that provides it and its parameters.  A plugin that failed to load
is one ``granlab: warning:`` line; a broken plugin set (a name registered twice, an
unknown hook) is one error line and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import warnings
from pathlib import Path

from . import plugins
from .containers import ContainerError
from .schedules import ScheduleError
from .scene import SceneError, embedded_scenes, load_scene
from .solvers import SolverError

EXIT_FAILURE = 1
EXIT_USAGE = 2


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="granlab",
        description="Granular flow in slowly rotating containers (Elperin & Vikhansky 2002).",
    )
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
    listing = sub.add_parser(
        "plugins",
        help="list containers, schedules and solvers, who provides each, and their parameters",
        description="List every registered container, schedule and solver with the package and version that "
        "provides it and its parameters (type and range, default, doc).",
    )
    listing.add_argument("--json", action="store_true", help="print the listing as JSON")
    return parser


def main(argv=None) -> int:
    """Entry point of the ``granlab`` console script; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        _load_plugins()
    except plugins.PluginError as e:
        _error(str(e))
        return EXIT_USAGE
    if args.command == "run":
        return _run(args, argv)
    if args.command == "plugins":
        return _plugins(args)
    return EXIT_USAGE  # pragma: no cover - argparse rejects unknown commands


def _load_plugins() -> None:
    """Build the registry now, so that a plugin that failed to load is one warning line, not a Python warning."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", plugins.PluginLoadWarning)
        plugins.registry()
    for w in caught:
        if issubclass(w.category, plugins.PluginLoadWarning):
            print(f"granlab: warning: {w.message}", file=sys.stderr)
        else:  # pragma: no cover - other warnings pass through unchanged
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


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
    if not out.parent.is_dir():
        _error(f"{out}: output directory {out.parent} does not exist")
        return EXIT_USAGE

    try:
        with warnings.catch_warnings():
            # the run's summary is printed below from the dataset, not as a Python warning
            warnings.simplefilter("ignore", SolverWarningSummary)
            ds = run_scene(scene, progress=not args.quiet)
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
    if not args.quiet:
        print(f"wrote {out.resolve()}")
        print(summary(ds))
    return 0


def plugin_listing() -> dict:
    """Every registered kind: {category: [{name, provider, package, version, doc, parameters | error}]}."""
    reg = plugins.registry()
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


def _plugins(args) -> int:
    listing = plugin_listing()
    if args.json:
        print(json.dumps(listing, indent=2))
        return 0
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
    return 0


def summary(ds) -> str:
    """One line: steps, wall time, mass drift, solver effort."""
    volume = ds.material_volume.values
    drift = float(abs(volume - volume[0]).max() / volume[0]) if volume[0] > 0 else 0.0
    iterations = ds.solver_iterations.values[1:]
    steps = int(ds.attrs["n_steps"])
    revolutions = steps / int(ds.attrs["steps_per_revolution"])
    wall = float(ds.attrs["setup_seconds"]) + float(ds.attrs["loop_seconds"])
    unconverged = int((~ds.solver_converged.values).sum())
    return (
        f"{steps} steps ({revolutions:g} rev) in {wall:.1f} s; mass drift {drift:.1e} (relative); "
        f"solver iterations {int(iterations.sum())} total, {iterations.mean():.0f} mean, "
        f"{int(iterations.max()) if len(iterations) else 0} max per step; {unconverged} steps unconverged"
    )


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
