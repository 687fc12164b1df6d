"""Studies: one scene plus a sweep, checked in full, run into a result store.

A study file is a scene file (:mod:`granlab.scene`) with up to three more tables::

    [study]
    name = "exact_planes"                 # default: the file's stem
    description = "what the study is for"

    [sweep]                               # optional: dotted scene keys -> lists of values
    "material.fill" = [0.3, 0.5]
    "container.kind" = ["cylinder", "sphere"]
    mode = "product"                      # the default; "zip" pairs the i-th values instead

    [store]
    path = "../results"                   # optional; relative to the study file (default:
                                          # results/ in the working directory)

``material.fill = [...]`` (a TOML dotted key, a nested table) means the same as
``"material.fill" = [...]``.  Two more forms of sweep key::

    "grid.n, rotation.steps_per_revolution" = [[16, 96], [32, 192]]   # linked: swept together,
                                          # one axis of the product (each value lists one
                                          # entry per key)
    container = [{kind = "sphere"}, {kind = "box", lx = 2.0}]          # a whole section: each
                                          # table replaces [container] for its runs

A section's tables are applied first, dotted keys on top of them.  ``[study] report``
names the report a study gets at the end of ``granlab study``, one of the registered
report kinds (``granlab plugins`` lists them): ``"standard"`` (the default,
:mod:`granlab.reports.standard`), ``"bench"`` (:mod:`granlab.reports.bench`, work
precision), ``"stress"`` (:mod:`granlab.reports.stress`) or one a plugin registers
(:func:`granlab.hookspecs.granlab_reports`).  :func:`load_study` checks everything before anything runs:
the TOML, the study's own keys, every run's scene (through the scene checker, so an error
about a swept value says which sweep it came from), duplicate runs, and whether the
largest run fits this machine's memory.  Every problem is a :class:`StudyError` (a
:class:`~granlab.scene.SceneError`) naming the file, the key and what is allowed.

The ways of running a study (in this process, in processes, on dask) are in
:mod:`granlab.runner`; :func:`run_study` and :class:`StudyOutcome` are also found here.
"""

from __future__ import annotations

import itertools
import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .parameters import Parameter, ParameterError, describe
from .plugins import UnknownKindError, registry
from .scene import SECTIONS, Scene, SceneError, _suggest, apply_overrides, canonical_json, parse_override, scene_from_dict

#: the study's own tables, besides the scene's sections
STUDY_SECTIONS = ("study", "sweep", "store")
STUDY_KEYS = {"name": str, "description": str, "report": str}
#: the report a study gets when ``[study] report`` does not name one
DEFAULT_REPORT = "standard"
STORE_KEYS = {"path": str}
SWEEP_MODES = ("product", "zip")

#: default store folder, in the working directory
DEFAULT_STORE = "results"

# Memory a run needs, measured with alg2 (peak RSS over a run, n = 32..96, box and sphere):
# about 550 bytes a cell for the grid, the open fractions and the solver, plus 16 bytes a
# cell per kept snapshot (the snapshot list and the stacked dataset array), on top of the
# ~160 MB an interpreter with numba, xarray and the kernels loaded takes.
BYTES_PER_CELL = 600
BYTES_PER_CELL_SNAPSHOT = 16
BYTES_PROCESS = 200 * 2**20
#: a tracer's record of one step ([tracers]): its position (3 float64) and two flags (surface, layer), computed
#: from the arrays the run keeps, not measured
BYTES_PER_TRACER_STEP = 26


class StudyError(SceneError):
    """A study that cannot run: names the file, the dotted key and what is allowed."""


@dataclass
class Study:
    """A checked study: its runs as resolved scenes, in sweep order.

    ``sweep`` maps each swept dotted key to its list of values; each run's ``swept``
    holds the values it got.  ``store_path`` is ``[store] path`` resolved against the
    study file, else ``results/`` in the working directory.
    """

    name: str
    description: str
    path: Path
    sweep: dict[str, list]
    mode: str
    runs: list[Scene]
    store_path: Path
    store_from_file: bool = False
    overrides: tuple = ()
    report: str = DEFAULT_REPORT

    def run_label(self, scene: Scene) -> str:
        """``name`` plus the swept values, for listings: ``exact_planes_2 [material.fill=0.5]``."""
        if not scene.swept:
            return scene.name
        values = ", ".join(f"{k}={_value_text(v)}" for k, v in scene.swept.items())
        return f"{scene.name} [{values}]"


def _value_text(value) -> str:
    return canonical_json(value) if not isinstance(value, str) else value


# -- loading -----------------------------------------------------------------------------


def load_study(path, overrides=(), memory_available: int | None = None) -> Study:
    """Read and check the study file at ``path``; ``overrides`` are ``--set`` strings (or a mapping).

    Raises :class:`StudyError` (or :class:`~granlab.scene.SceneError`) for any problem;
    nothing is run or written.  ``memory_available`` (bytes) replaces this machine's
    available memory in the memory check.
    """
    path = Path(path)
    source = str(path)
    if path.is_dir():
        raise StudyError(source, None, "is a directory, not a study file")
    if not path.is_file():
        raise StudyError(source, None, "no such study file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError(source, None, f"cannot read: {e}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise StudyError(source, None, f"not valid TOML: {e}") from None
    study = study_from_dict(raw, source, overrides)
    check_memory(study, jobs=1, available=memory_available)
    return study


def study_from_dict(raw: dict, source: str, overrides=()) -> Study:
    """Check a parsed study file; ``source`` is its path (relative paths are read from its folder)."""
    base = Path(source).resolve().parent if Path(source).is_file() else Path.cwd()
    meta = _table(raw, "study", source)
    _check_keys(meta, "study", STUDY_KEYS, source)
    name = meta.get("name", Path(source).stem)
    if not name.strip() or any(c in name for c in "/\\\0"):
        raise StudyError(source, "study.name", f"must be a non-empty name without slashes, got {name!r}")
    description = meta.get("description", "")
    report = meta.get("report", DEFAULT_REPORT)
    try:
        registry().report(report)
    except UnknownKindError as e:
        raise StudyError(source, "study.report", str(e)) from None
    store_table = _table(raw, "store", source)
    _check_keys(store_table, "store", STORE_KEYS, source)
    if "path" in store_table:
        if not store_table["path"].strip():
            raise StudyError(source, "store.path", "must name a folder, got an empty string")
        store_path = (base / Path(store_table["path"]).expanduser()).resolve()
    else:
        store_path = (Path.cwd() / DEFAULT_STORE).resolve()
    mode, sweep = _sweep(_table(raw, "sweep", source), source)

    scene_raw = {k: v for k, v in raw.items() if k not in STUDY_SECTIONS}
    scene_raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in scene_raw.items()}
    overridden = _apply_study_overrides(scene_raw, overrides, sweep, source)
    points = _points(sweep, mode, source)
    runs = []
    width = len(str(len(points)))
    for i, point in enumerate(points):
        run_raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in scene_raw.items()}
        _apply_point(run_raw, point, source)
        notes = {k: f"set by --set {k}={v!r}" for k, v in overridden.items()}
        notes.update(_sweep_notes(point, sweep, f"run {i + 1} of {len(points)}"))
        run_name = name if len(points) == 1 and not sweep else f"{name}_{i + 1:0{width}d}"
        scene = scene_from_dict(run_raw, source=source, overrides=None, name=run_name, notes=notes,
                                extra_sections=STUDY_SECTIONS)
        scene.overridden = tuple(overridden)
        scene.swept = dict(point)
        runs.append(scene)
    _check_duplicates(runs, source)
    return Study(name=name, description=description, path=Path(source), sweep=sweep, mode=mode, runs=runs,
                 store_path=store_path, store_from_file="path" in store_table, overrides=tuple(overridden),
                 report=report)


def _table(raw: dict, section: str, source: str) -> dict:
    value = raw.get(section, {})
    if not isinstance(value, dict):
        raise StudyError(source, section, f"must be a table ([{section}]), got {describe(value)}")
    return dict(value)


def _check_keys(table: dict, section: str, allowed: dict, source: str) -> None:
    for key, value in table.items():
        if key not in allowed:
            raise StudyError(source, f"{section}.{key}", f"unknown key{_suggest(key, allowed)}")
        try:
            Parameter(key, allowed[key]).check(value)
        except ParameterError as e:
            raise StudyError(source, f"{section}.{key}", str(e)) from None


def _sweep(table: dict, source: str) -> tuple[str, dict[str, list]]:
    """``[sweep]`` -> (mode, {dotted key: values}); nested tables (TOML dotted keys) are flattened."""
    mode = table.pop("mode", "product")
    if not isinstance(mode, str):
        raise StudyError(source, "sweep.mode", f"must be 'product' or 'zip', got {describe(mode)}")
    if mode not in SWEEP_MODES:
        raise StudyError(source, "sweep.mode", f"unknown sweep mode {mode!r}{_suggest(mode, SWEEP_MODES)}")
    sweep: dict[str, list] = {}
    for key, value in table.items():
        if isinstance(value, dict) and "." not in key:
            for sub, subvalue in value.items():
                sweep[f"{key}.{sub}"] = subvalue
        else:
            sweep[key] = value
    for key, values in sweep.items():
        where = f"sweep.{key}"
        parts = linked_keys(key)
        for part in parts:
            _check_sweep_key(part, where, source)
        if isinstance(values, dict):
            raise StudyError(source, where, f"must be a list of values, got a table {describe(values)}")
        if not isinstance(values, list):
            raise StudyError(source, where, f"must be a list of values, e.g. [0.3, 0.5], got {describe(values)}")
        if not values:
            raise StudyError(source, where, "must list at least one value, got []")
        for i, value in enumerate(values):
            entries = value if len(parts) > 1 else [value]
            if len(parts) > 1 and (not isinstance(value, list) or len(value) != len(parts)):
                raise StudyError(source, where, f"value {i + 1}: a linked key of {len(parts)} keys takes lists of "
                                                f"{len(parts)} values, one per key; got {describe(value)}")
            for part, entry in zip(parts, entries):
                if "." not in part and not isinstance(entry, dict):
                    raise StudyError(source, where, f"value {i + 1}: sweeping the whole section [{part}] takes "
                                                    f"tables, e.g. {{kind = \"sphere\"}}; got {describe(entry)}")
    return mode, sweep


def linked_keys(key: str) -> list[str]:
    """The scene keys a sweep key names: ``"grid.n, rotation.steps_per_revolution"`` -> both; one for a plain key."""
    return [part.strip() for part in key.split(",")]


def _check_sweep_key(part: str, where: str, source: str) -> None:
    parts = part.split(".")
    if not all(parts) or len(parts) > 2 or (len(parts) == 1 and parts[0] not in SECTIONS):
        raise StudyError(source, where, "a sweep key names one scene key as section.key, e.g. \"material.fill\", "
                                        "a whole section (\"container\"), or several of them joined by commas "
                                        f"(sections: {', '.join(SECTIONS)})")
    if parts[0] not in SECTIONS:
        raise StudyError(source, where, f"unknown section '{parts[0]}'{_suggest(parts[0], SECTIONS)}")


def _points(sweep: dict[str, list], mode: str, source: str) -> list[dict[str, Any]]:
    """The sweep's runs as {scene key: value}: the product of the lists, or their zip; linked keys move together."""
    if not sweep:
        return [{}]
    if mode == "zip":
        lengths = {k: len(v) for k, v in sweep.items()}
        if len(set(lengths.values())) > 1:
            listed = ", ".join(f"{k}: {n}" for k, n in lengths.items())
            raise StudyError(source, "sweep", f"in zip mode every list has the same length; got {listed} values "
                                              "(or use mode = \"product\")")
        combos = zip(*sweep.values())
    else:
        combos = itertools.product(*sweep.values())
    points = []
    for combo in combos:
        point: dict[str, Any] = {}
        for key, value in zip(sweep, combo):
            parts = linked_keys(key)
            point.update(zip(parts, value if len(parts) > 1 else [value]))
        points.append(point)
    return points


def _apply_point(run_raw: dict, point: dict, source: str) -> None:
    """Put one run's swept values into its scene dict: whole sections first, then dotted keys."""
    for key, value in point.items():
        if "." not in key:
            run_raw[key] = dict(value)
    apply_overrides(run_raw, {k: v for k, v in point.items() if "." in k}, source)


def _sweep_notes(point: dict, sweep: dict, run: str) -> dict[str, str]:
    """{dotted key: where its value came from}, for the scene checker's messages."""
    origin = {part: key for key in sweep for part in linked_keys(key)}
    notes = {}
    for key, value in point.items():
        note = f"{run}, from [sweep] {origin[key]} = {_value_text(sweep[origin[key]])}"
        notes[key] = note
        if "." not in key:
            notes.update({f"{key}.{sub}": note for sub in value})
    return notes


def _apply_study_overrides(scene_raw: dict, overrides, sweep: dict, source: str) -> dict:
    if not overrides:
        return {}
    items = list(overrides.items()) if isinstance(overrides, dict) else [parse_override(o, "--set") for o in overrides]
    origin = {part: key for key in sweep for part in linked_keys(key)}
    for key, _ in items:
        swept = origin.get(key) or origin.get(key.split(".")[0])
        if swept is not None:
            raise StudyError(source, key, f"is swept in [sweep] ({swept} = {_value_text(sweep[swept])}); --set cannot "
                                          "also set it (change the sweep instead)")
        if key.split(".")[0] in STUDY_SECTIONS:
            raise StudyError(source, key, "--set sets scene keys only (use --store DIR for the store)")
    return apply_overrides(scene_raw, dict(items), "--set")


def _check_duplicates(runs: list[Scene], source: str) -> None:
    seen: dict[str, int] = {}
    for i, scene in enumerate(runs):
        digest = canonical_json(scene.content_config())
        if digest in seen:
            j = seen[digest]
            raise StudyError(
                source, "sweep",
                f"runs {j + 1} and {i + 1} resolve to the same configuration ({_point_text(runs[j])} and "
                f"{_point_text(scene)}); remove the duplicate value",
            )
        seen[digest] = i


def _point_text(scene: Scene) -> str:
    return ", ".join(f"{k}={_value_text(v)}" for k, v in scene.swept.items()) or "no swept values"


# -- memory ------------------------------------------------------------------------------


def grid_cells(scene: Scene) -> int:
    """Cells of the run's grid (as :meth:`granlab.geometry.Grid.around` builds it), without building it."""
    lo, hi = scene.container.bounds
    size = [float(b - a) for a, b in zip(lo, hi)]
    h = max(size) / scene.n
    return math.prod(max(1, math.ceil(s / h - 1e-9)) for s in size)


def snapshot_count(scene: Scene) -> int:
    steps = scene.n_steps
    return steps // scene.output_every + 1 + (1 if steps % scene.output_every else 0)


def estimated_bytes(scene: Scene) -> int:
    """Peak memory of one run, estimated from its grid, snapshot count and tracers (see ``BYTES_PER_CELL``)."""
    cells = grid_cells(scene)
    tracers = scene.tracers.count if getattr(scene, "tracers", None) is not None else 0
    return (BYTES_PROCESS + cells * (BYTES_PER_CELL + BYTES_PER_CELL_SNAPSHOT * snapshot_count(scene))
            + tracers * (scene.n_steps + 1) * BYTES_PER_TRACER_STEP)


def available_memory() -> int:
    """Bytes of memory available to new work: /proc/meminfo's MemAvailable, else free physical pages."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not a POSIX system
        return 1 << 62


def _gb(n: float) -> str:
    return f"{n / 2**30:.3g} GB" if n >= 2**28 else f"{n / 2**20:.0f} MB"


def check_memory(study: Study, jobs: int = 1, available: int | None = None) -> None:
    """Refuse a study whose ``jobs`` largest runs at once would not fit the available memory."""
    if not study.runs:
        return
    available = available_memory() if available is None else available
    sizes = sorted(((estimated_bytes(s), i) for i, s in enumerate(study.runs)), reverse=True)
    concurrent = max(1, min(jobs, len(sizes)))
    need = sum(b for b, _ in sizes[:concurrent])
    if need <= available:
        return
    big, i = sizes[0]
    scene = study.runs[i]
    cells, frames = grid_cells(scene), snapshot_count(scene)
    # the largest n at which this run (times the concurrency) would fit: cells grow as n^3
    budget = available / concurrent - BYTES_PROCESS
    per_cell = BYTES_PER_CELL + BYTES_PER_CELL_SNAPSHOT * frames
    fit = int(scene.n * (max(budget, 0) / (cells * per_cell)) ** (1 / 3)) if budget > 0 else 0
    at_once = f" x {concurrent} runs at once (--jobs)" if concurrent > 1 else ""
    key = "grid.n"
    message = (
        f"too large for this machine's memory: run {i + 1} ({study.run_label(scene)}) needs about {_gb(big)}{at_once} "
        f"({cells} cells, {frames} fill snapshots kept) but {_gb(available)} is available; allowed here: "
        f"grid.n <= {max(fit, 0)} with these snapshots, or fewer snapshots (a larger output.every)"
    )
    if "grid.n" in scene.swept:
        message += f" (run {i + 1}, from [sweep] grid.n)"
    raise StudyError(study.path.as_posix() if study.path else "<study>", key, message)


#: the ways of running a study, found here as well as in granlab.runner (imported on first use: the runner imports
#: this module)
_RUNNER_NAMES = ("run_study", "execute", "StudyOutcome")


def __getattr__(name):
    if name in _RUNNER_NAMES:
        from . import runner

        return getattr(runner, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Study", "StudyError", "DEFAULT_REPORT", "linked_keys", "load_study", "study_from_dict", "check_memory",
    "estimated_bytes", "grid_cells", "snapshot_count", "available_memory", *_RUNNER_NAMES,
]
