"""Scene files: one simulation described in TOML, checked in full before anything runs.

A scene has six sections; every key has a default except ``container.kind``::

    [container]   kind = "pyramid", then the shape's parameters (base, height, ...)
    [material]    gamma = 0.7 (tan of the angle of repose), fill = 0.5 (of the container volume)
    [rotation]    kind = "fixed_axis", axis = [0, 1, 0], origin = [0, 0, 0],
                  revolutions = 1, steps_per_revolution = 1200, until = "revolutions"
                  (or "periodic": stop once periodic or steady, revolutions the most)
    [grid]        n = 60 (cells along the container's longest side)
    [solver]      kind = DEFAULT_SOLVER, then the solver's options (tolerances, ...)
    [output]      every = about a twelfth of steps_per_revolution (keep a fill snapshot every
                  that many steps, plus first and last; see default_snapshot_spacing)
    [species]     optional: kind = "halves", then the pattern's parameters, names, sample
                  (granlab.mixing.patterns); a scene without it carries no species
    [tracers]     optional: count = 100, seed = 0, within = "material" or a box, species,
                  or explicit points (granlab.mixing.tracers); a scene without it has none

Containers, schedules and solvers are looked up by ``kind`` in the plugin registry
(:mod:`granlab.plugins`), and their keys are checked against the parameters each one
declares (type, default, range): a solver's default to the fields of its class's
``Options`` dataclass.  New containers, schedules and solvers, built in or from a plugin
package, need no change here.  A ``path`` parameter (a mesh file) is read relative to the
scene file's folder.  A scene is resolved into a plain dict with every default filled in
(``Scene.config``): that dict is the run's provenance, and its SHA-256 hash
(``Scene.sha256``) identifies the configuration.

Every problem is a :class:`SceneError` whose message names the file, the dotted key and
what is allowed.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from .containers import Container, ContainerError
from .plugins import registry
from .parameters import PATH, Parameter, ParameterError, solver_parameters, to_config
from .parameters import describe as _describe
from .schedules import ScheduleError

#: the solver a scene gets when it names none: the reduced form where it applies (granlab/solvers/auto.py)
DEFAULT_SOLVER = "auto"

#: keys of [rotation] that every schedule has, besides its own parameters
ROTATION_COMMON = {"kind": "fixed_axis", "revolutions": 1, "steps_per_revolution": 1200, "until": "revolutions"}

#: ``rotation.until``: turn all the revolutions, or stop at the end of the first whole period at which the run is
#: periodic or steady by the diagnostics' own test (``granlab.diagnostics.periodicity``), ``revolutions`` the most
UNTIL = ("revolutions", "periodic")

#: the keys of [rotation] that every schedule has, declared as a schedule's own are (the scene reference lists them)
ROTATION_PARAMETERS = (
    Parameter("revolutions", float, ROTATION_COMMON["revolutions"],
              "revolutions to turn (with until = 'periodic' the most); times steps_per_revolution a whole number",
              low=0.0, low_open=True),
    Parameter("steps_per_revolution", int, ROTATION_COMMON["steps_per_revolution"],
              "time steps a revolution (the paper: 1200, dt = pi/600)", low=1),
    Parameter("until", str, ROTATION_COMMON["until"],
              "'revolutions': turn them all; 'periodic': stop at the end of the first whole period at which the run "
              "is periodic or steady by the report's test (a schedule with a period of whole steps; no [species], "
              "no [tracers])",
              choices=UNTIL),
)

SECTIONS = ("container", "material", "rotation", "grid", "solver", "output", "species", "tracers")

#: the defaults of the sections that do not depend on a kind
DEFAULTS = {
    "material": {"gamma": 0.7, "fill": 0.5},
    "grid": {"n": 60},
}

#: fill snapshots a revolution when ``output.every`` is not given (one every 30 degrees)
SNAPSHOTS_PER_REVOLUTION = 12


def default_snapshot_spacing(steps_per_revolution: int, per_revolution: int = SNAPSHOTS_PER_REVOLUTION) -> int:
    """``output.every`` when the scene gives none: at least ``per_revolution`` snapshots a revolution.

    The largest divisor of ``steps_per_revolution`` that is at most
    ``steps_per_revolution / per_revolution``: a divisor, so that snapshots fall at the
    same phases every revolution and a snapshot one period earlier exists for each one
    (the periodicity diagnostic compares such pairs); 1200 steps give 100, 120 give 10,
    24 give 2, fewer than 24 give 1.
    """
    target = max(1, steps_per_revolution // per_revolution)
    return next(d for d in range(target, 0, -1) if steps_per_revolution % d == 0)



class SceneError(ValueError):
    """A scene that cannot run: names the file (``source``), the dotted ``key`` and the problem."""

    def __init__(self, source: str, key: str | None, message: str):
        self.source = source
        self.key = key
        self.message = message
        where = f"{source}: {key}: " if key else f"{source}: "
        super().__init__(where + message)


@dataclass
class Scene:
    """A checked scene: the built objects plus the resolved configuration.

    ``config`` holds every key with its default filled in (plain Python values, JSON
    serialisable); ``source`` names where the scene came from (a path, an embedded scene's
    name, or ``<dict>``).
    """

    source: str
    name: str
    config: dict
    container: Container
    gamma: float
    fill: float
    schedule: Any
    revolutions: float
    steps_per_revolution: int
    n: int
    solver_kind: str
    solver_options: dict
    output_every: int
    overridden: tuple = field(default=(), repr=False)
    #: the values a study's sweep gave this run ({dotted key: value}); empty outside a sweep
    swept: dict = field(default_factory=dict)
    #: the checked [species] section (granlab.mixing.patterns.SpeciesSpec), None when the scene has none
    species: Any = None
    #: the checked [tracers] section (granlab.mixing.tracers.TracerSpec), None when the scene has none
    tracers: Any = None
    #: ``rotation.until``: "revolutions" (turn them all) or "periodic" (stop once periodic or steady)
    until: str = "revolutions"

    @property
    def n_steps(self) -> int:
        """Number of time steps of the run."""
        return round(self.revolutions * self.steps_per_revolution)

    @property
    def dt(self) -> float:
        """The angle step, rad."""
        return 2.0 * math.pi / self.steps_per_revolution

    def config_json(self) -> str:
        """The resolved configuration as canonical JSON (sorted keys, no spaces): what is hashed."""
        return canonical_json(self.config)

    @property
    def sha256(self) -> str:
        """SHA-256 hex digest of :meth:`config_json`."""
        return hashlib.sha256(self.config_json().encode()).hexdigest()

    def content_config(self) -> dict:
        """:attr:`config` with every file named by its content, not its location.

        ``config`` records a mesh (any parameter of type ``path``) by its absolute path,
        which is provenance; two copies of one file in two folders are the same run, so
        this form replaces each such value by ``"sha256:<digest of the file's bytes>"``.
        The result store keys runs on it (:meth:`granlab.store.Store.key`).
        """
        config = json.loads(self.config_json())
        reg = registry()
        for section, category in (("container", "container"), ("rotation", "schedule"), ("solver", "solver")):
            table = config[section]
            kind = reg.get(category, table["kind"])
            params = kind.resolved_parameters() if category == "solver" else kind.parameters
            for p in params or ():
                if p.type is PATH and isinstance(table.get(p.name), str):
                    table[p.name] = "sha256:" + _file_sha256(table[p.name])
        return config


def _file_sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def canonical_json(config: Mapping) -> str:
    return json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=False)


# -- entry points ------------------------------------------------------------------------


def embedded_scenes() -> list[str]:
    """Names of the scenes shipped with granlab (``granlab/scenes/NAME.toml``)."""
    folder = resources.files("granlab") / "scenes"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def _embedded_text(name: str) -> str | None:
    path = resources.files("granlab") / "scenes" / f"{name}.toml"
    return path.read_text(encoding="utf-8") if path.is_file() else None


def load_scene(path_or_str, overrides=None) -> Scene:
    """Read and check a scene.

    ``path_or_str`` is a path to a TOML file (``str`` or ``Path``), the name of an embedded
    scene (``"pyramid_diag"``; see :func:`embedded_scenes`), or TOML text itself (a string
    with a newline in it).  ``overrides`` is a sequence of ``"section.key=value"`` strings
    (the command line's ``--set``), the value parsed as a TOML value, or a bare string when
    it does not parse as one; or a mapping of dotted keys to values.
    """
    if isinstance(path_or_str, Path) or "\n" not in str(path_or_str):
        text, source, name = _read_source(path_or_str)
    else:
        text, source, name = str(path_or_str), "<string>", "scene"
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(source, None, f"not valid TOML: {e}") from None
    return scene_from_dict(raw, source=source, overrides=overrides, name=name)


def _read_source(path_or_str) -> tuple[str, str, str]:
    path = Path(path_or_str)
    if path.is_file():
        try:
            return path.read_text(encoding="utf-8"), str(path_or_str), path.stem
        except (OSError, UnicodeDecodeError) as e:
            raise SceneError(str(path_or_str), None, f"cannot read: {e}") from None
    if isinstance(path_or_str, str) and "/" not in path_or_str and "\\" not in path_or_str:
        text = _embedded_text(path_or_str)
        if text is not None:
            return text, path_or_str, path_or_str
    if path.is_dir():
        raise SceneError(str(path_or_str), None, "is a directory, not a scene file")
    known = ", ".join(embedded_scenes())
    raise SceneError(
        str(path_or_str), None, f"no such file, and no embedded scene of that name (embedded: {known})"
    )


def scene_from_dict(d: Mapping, source: str = "<dict>", overrides=None, name: str | None = None,
                    notes: Mapping[str, str] | None = None, extra_sections=()) -> Scene:
    """Check a scene given as a dict (the parsed TOML) and resolve its defaults.

    ``notes`` maps dotted keys to where their value came from (a study's sweep): an error
    about such a key says so, as it says ``set by --set`` for an override.
    ``extra_sections`` are top-level tables the caller reads itself (a study's ``[study]``,
    ``[sweep]``, ``[store]``): they are left alone, and offered in suggestions.
    """
    if not isinstance(d, Mapping):
        raise SceneError(source, None, f"a scene must be a table (dict), got {type(d).__name__}")
    raw = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in d.items() if k not in extra_sections}
    overridden = apply_overrides(raw, overrides, source)
    checker = _Checker(source, overridden, _base_dir(source), notes, extra_sections)
    return checker.scene(raw, name or Path(source).stem.strip("<>") or "scene")


def _base_dir(source: str) -> Path:
    """The folder relative paths in a scene are read from: the scene file's, else the working directory."""
    path = Path(source)
    return path.resolve().parent if path.is_file() else Path.cwd()


# -- overrides ---------------------------------------------------------------------------


def parse_override(text: str, source: str = "--set") -> tuple[str, Any]:
    """``"grid.n=24"`` -> ``("grid.n", 24)``: the value as a TOML value, else as a bare string."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SceneError(source, text, "an override must look like section.key=value, e.g. grid.n=24")
    value = value.strip()
    try:
        parsed = tomllib.loads(f"value = {value}")["value"]
    except tomllib.TOMLDecodeError:
        parsed = value  # e.g. solver.kind=alg2 without TOML's quotes
    return key, parsed


def apply_overrides(raw: dict, overrides, source: str) -> dict[str, Any]:
    """Apply dotted-key overrides to ``raw`` in place; returns {dotted key: value} applied."""
    if not overrides:
        return {}
    items = overrides.items() if isinstance(overrides, Mapping) else (parse_override(o, source) for o in overrides)
    applied = {}
    for key, value in items:
        parts = key.split(".")
        if len(parts) != 2 or not all(parts):
            raise SceneError(source, key, "an override names section.key, e.g. grid.n=24")
        section, name = parts
        if section not in SECTIONS:
            raise SceneError(source, key, f"unknown section '{section}'{_suggest(section, SECTIONS)}")
        table = raw.setdefault(section, {})
        if not isinstance(table, dict):
            raise SceneError(source, section, f"must be a table, got {_describe(table)}")
        table[name] = value
        applied[key] = value
    return applied


# -- checking ----------------------------------------------------------------------------


def _suggest(word: str, allowed) -> str:
    allowed = sorted(allowed)
    close = difflib.get_close_matches(word, allowed, n=1, cutoff=0.6)
    hint = f"; did you mean '{close[0]}'?" if close else ";"
    return f"{hint} allowed: {', '.join(allowed)}" if allowed else f"{hint} none allowed"


class _Checker:
    """Checks one scene dict; every error carries the source and the dotted key."""

    def __init__(self, source: str, overridden: dict, base_dir: Path | None = None, notes=None, extra_sections=()):
        self.source = source
        self.overridden = overridden
        self.base_dir = base_dir or Path.cwd()
        self.notes = dict(notes or {})
        self.extra_sections = tuple(extra_sections)

    def error(self, key: str | None, message: str) -> SceneError:
        if key in self.overridden:
            message += f" (set by --set {key}={self.overridden[key]!r})"
        elif key in self.notes:
            message += f" ({self.notes[key]})"
        return SceneError(self.source, key, message)

    def table(self, raw: dict, section: str) -> dict:
        value = raw.get(section, {})
        if not isinstance(value, dict):
            raise self.error(section, f"must be a table ([{section}]), got {_describe(value)}")
        return dict(value)

    def unknown(self, section: str, table: dict, allowed) -> None:
        for key in table:
            if key not in allowed:
                raise self.error(f"{section}.{key}", f"unknown key{_suggest(key, allowed)}")

    def checked(self, key: str, declared: Parameter, value):
        """``value`` through the declared parameter's check (the one validator); its refusal names ``key``."""
        try:
            return declared.check(value, self.base_dir)
        except ParameterError as e:
            raise self.error(key, str(e)) from None

    def number(self, key: str, value, lo=None, lo_open=False, hi=None) -> float:
        return self.checked(key, Parameter(key, float, low=lo, low_open=lo_open, high=hi), value)

    def integer(self, key: str, value, lo: int) -> int:
        return self.checked(key, Parameter(key, int, low=lo), value)

    def kind(self, key: str, value, known) -> str:
        if not isinstance(value, str):
            raise self.error(key, f"must be a string naming one of: {', '.join(sorted(known))}; got {_describe(value)}")
        if value not in known:
            close = difflib.get_close_matches(value, sorted(known), n=1, cutoff=0.6)
            hint = f"; did you mean '{close[0]}'?" if close else ";"
            raise self.error(key, f"unknown kind '{value}'{hint} known: {', '.join(sorted(known))}")
        return value

    # -- sections ------------------------------------------------------------------------

    def scene(self, raw: dict, name: str) -> Scene:
        for section in raw:
            if section not in SECTIONS:
                raise self.error(section, f"unknown section{_suggest(section, SECTIONS + self.extra_sections)}")
        container, container_cfg = self.container(self.table(raw, "container"))
        material = self.material(self.table(raw, "material"))
        schedule, rotation = self.rotation(self.table(raw, "rotation"))
        grid = self.grid(self.table(raw, "grid"))
        solver = self.solver(self.table(raw, "solver"))
        output = self.output(self.table(raw, "output"), rotation["steps_per_revolution"])
        config = {
            "container": container_cfg,
            "material": material,
            "rotation": rotation,
            "grid": grid,
            "solver": solver,
            "output": output,
        }
        species = None
        if "species" in raw:  # only a scene that declares species has the key: others hash as before
            species, config["species"] = self.species(self.table(raw, "species"))
        tracers = None
        if "tracers" in raw:  # as for species: a scene without tracers hashes as before
            tracers, config["tracers"] = self.tracers(self.table(raw, "tracers"), species)
        if (species is not None or tracers is not None) and rotation.get("until") == "periodic":
            raise self.error("rotation.until", "'periodic' is for scenes without [species] or [tracers]: a mixing "
                                               "run is measured over the revolutions it is given")
        options = {k: v for k, v in solver.items() if k != "kind"}
        return Scene(
            source=self.source,
            name=name,
            config=config,
            container=container,
            gamma=material["gamma"],
            fill=material["fill"],
            schedule=schedule,
            revolutions=rotation["revolutions"],
            steps_per_revolution=rotation["steps_per_revolution"],
            n=grid["n"],
            solver_kind=solver["kind"],
            solver_options=options,
            output_every=output["every"],
            overridden=tuple(self.overridden),
            species=species,
            tracers=tracers,
            until=rotation.get("until", ROTATION_COMMON["until"]),
        )

    def parameters(self, section: str, kind: str, params, table: dict) -> dict:
        """Check ``table`` against declared parameters: {name: resolved value}, defaults filled in."""
        values = {}
        for p in params:
            key = f"{section}.{p.name}"
            if p.name not in table and p.required:
                raise self.error(key, f"required for a {kind} {section}")
            value = table[p.name] if p.name in table else to_config(p.default)
            values[p.name] = self.checked(key, p, value)
        return values

    def built(self, section: str, kind: str, factory, params, values: dict, errors):
        """``factory(**values)``; an error it raises names the parameter its message starts with."""
        try:
            return factory(**{p.name: p.value_for(values[p.name]) for p in params})
        except errors as e:
            message = str(e)
            for prefix in (f"container '{kind}': ", f"{section}."):
                message = message.removeprefix(prefix)
            name = next((n for n in values if message.startswith(f"{n} ")), None)
            if name is None:
                raise self.error(section, message) from None
            raise self.error(f"{section}.{name}", message.removeprefix(name).strip()) from None

    def container(self, table: dict):
        reg = registry()
        known = reg.names("container")
        if "kind" not in table:
            raise self.error("container.kind", f"required; known kinds: {', '.join(known)}")
        kind = self.kind("container.kind", table.pop("kind"), known)
        spec = reg.container(kind)
        self.unknown("container", table, ["kind"] + [p.name for p in spec.parameters])
        values = self.parameters("container", kind, spec.parameters, table)
        container = self.built("container", kind, spec.factory, spec.parameters, values,
                               (ContainerError, ValueError, TypeError))
        # what the container resolved (a mesh's absolute path and file hash) is the provenance
        resolved = container.params() if callable(getattr(container, "params", None)) else {}
        config = {"kind": kind, **{n: to_config(resolved.get(n, v)) for n, v in values.items()}}
        return container, config

    def material(self, table: dict) -> dict:
        defaults = DEFAULTS["material"]
        self.unknown("material", table, defaults)
        gamma = self.number("material.gamma", table.get("gamma", defaults["gamma"]), lo=0.0, lo_open=True)
        fill = self.number("material.fill", table.get("fill", defaults["fill"]), lo=0.0, hi=1.0)
        return {"gamma": gamma, "fill": fill}

    def rotation(self, table: dict):
        reg = registry()
        kind = self.kind("rotation.kind", table.pop("kind", ROTATION_COMMON["kind"]), reg.names("schedule"))
        spec = reg.schedule(kind)
        self.unknown("rotation", table, [k for k in ROTATION_COMMON] + [p.name for p in spec.parameters])
        declared = {p.name: p for p in ROTATION_PARAMETERS}
        revolutions = self.checked("rotation.revolutions", declared["revolutions"],
                                   table.get("revolutions", ROTATION_COMMON["revolutions"]))
        spr = self.checked("rotation.steps_per_revolution", declared["steps_per_revolution"],
                           table.get("steps_per_revolution", ROTATION_COMMON["steps_per_revolution"]))
        steps = revolutions * spr
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
            whole = max(1, round(steps))
            raise self.error(
                "rotation.revolutions",
                f"revolutions * steps_per_revolution must be a whole number of steps (>= 1), got "
                f"{revolutions!r} * {spr} = {steps:g}; e.g. revolutions = {whole / spr:.12g}",
            )
        values = self.parameters("rotation", kind, spec.parameters, table)
        schedule = self.built("rotation", kind, spec.factory, spec.parameters, values, (ScheduleError, ValueError))
        config = {"kind": kind, **values, "revolutions": revolutions, "steps_per_revolution": spr}
        until = self.until(table.get("until", ROTATION_COMMON["until"]), schedule, spr)
        if until != ROTATION_COMMON["until"]:  # only a scene that stops early has the key: others hash as before
            config["until"] = until
        return schedule, config

    def until(self, value, schedule, steps_per_revolution: int) -> str:
        """``rotation.until``; "periodic" needs a schedule whose period is a whole number of steps."""
        until = self.checked("rotation.until", ROTATION_PARAMETERS[2], value)
        if until == "periodic":
            period = getattr(schedule, "period", None)
            if period is None:
                raise self.error("rotation.until", "'periodic' needs a schedule with a period; this one never repeats")
            lag = period / (2.0 * math.pi) * steps_per_revolution
            if abs(lag - round(lag)) > 1e-6 * max(1.0, lag):
                raise self.error("rotation.until", f"'periodic' needs a period of a whole number of steps; the "
                                                   f"schedule's is {lag:.6g} steps")
        return until

    def grid(self, table: dict) -> dict:
        self.unknown("grid", table, DEFAULTS["grid"])
        return {"n": self.integer("grid.n", table.get("n", DEFAULTS["grid"]["n"]), 4)}

    def output(self, table: dict, steps_per_revolution: int) -> dict:
        self.unknown("output", table, ["every"])
        every = table.get("every", default_snapshot_spacing(steps_per_revolution))
        return {"every": self.integer("output.every", every, 1)}

    def species(self, table: dict):
        """The [species] section: (SpeciesSpec, its resolved config)."""
        from .mixing.field import LAYERS
        from .mixing.patterns import COMMON_KEYS, MAX_SPECIES, PatternError, SpeciesSpec

        reg = registry()
        kind = self.kind("species.kind", table.pop("kind", COMMON_KEYS["kind"]), reg.names("species_pattern"))
        spec = reg.species_pattern(kind)
        names = table.pop("names", None)
        sample = self.integer("species.sample", table.pop("sample", COMMON_KEYS["sample"]), 1)
        layer = self.kind("species.layer", table.pop("layer", COMMON_KEYS["layer"]), list(LAYERS))
        diffusivity = self.number("species.diffusivity", table.pop("diffusivity", COMMON_KEYS["diffusivity"]), 0.0)
        self.unknown("species", table, list(COMMON_KEYS) + [p.name for p in spec.parameters])
        values = self.parameters("species", kind, spec.parameters, table)
        pattern = self.built("species", kind, spec.factory, spec.parameters, values, (PatternError, ValueError))
        count = int(pattern.count)
        if not 1 <= count <= MAX_SPECIES:
            raise self.error("species.kind", f"pattern {kind!r} makes {count} species; 1 to {MAX_SPECIES} allowed")
        if names is None:
            names = [str(n) for n in pattern.names]
        elif not (isinstance(names, list) and all(isinstance(n, str) and n for n in names)
                  and len(set(names)) == len(names) == count):
            raise self.error("species.names", f"must be {count} distinct non-empty strings (one per species of "
                                              f"pattern {kind!r}), got {_describe(names)}")
        config = {"kind": kind, **values, "names": list(names), "sample": sample, "layer": layer,
                  "diffusivity": diffusivity}
        return SpeciesSpec(pattern, tuple(names), sample, layer, diffusivity), config

    def tracers(self, table: dict, species):
        """The [tracers] section: (TracerSpec, its resolved config); ``species``: the scene's SpeciesSpec or None."""
        from .mixing.tracers import MAX_TRACERS, TracerSpec

        self.unknown("tracers", table, ["count", "seed", "within", "species", "points"])
        if "points" in table:
            others = [k for k in ("count", "seed", "within", "species") if k in table]
            if others:
                raise self.error(f"tracers.{others[0]}", "not with tracers.points: give explicit points, or "
                                                         "count/seed/within/species to draw them")
            points = self.points("tracers.points", table["points"], MAX_TRACERS)
            return TracerSpec(count=len(points), points=points), {"points": [list(p) for p in points]}
        count = self.checked("tracers.count", Parameter("count", int, low=1, high=MAX_TRACERS), table.get("count", 100))
        seed = self.integer("tracers.seed", table.get("seed", 0), 0)
        within = table.get("within", "material")
        box = None if within == "material" else self.box("tracers.within", within)
        number, name = None, table.get("species")
        if name is not None:
            if species is None:
                raise self.error("tracers.species", "the scene has no [species] section to take the species from")
            if name not in species.names:
                raise self.error("tracers.species", f"unknown species {_describe(name)}{_suggest(str(name), species.names)}")
            number = species.names.index(name)
        config = {"count": count, "seed": seed, "within": "material" if box is None else [list(b) for b in box]}
        if name is not None:
            config["species"] = name
        return TracerSpec(count=count, seed=seed, box=box, species=number), config

    def points(self, key: str, value, most: int) -> tuple:
        """A list of [x, y, z] of finite numbers (1 to ``most`` of them) as a tuple of float triples."""
        ok = isinstance(value, list) and 1 <= len(value) <= most and all(
            isinstance(p, list) and len(p) == 3 and all(isinstance(c, (int, float)) and not isinstance(c, bool)
                                                        and math.isfinite(c) for c in p) for p in value)
        if not ok:
            shown = _describe(value)
            shown = shown if len(shown) <= 120 else shown[:100] + " ... (an array)"
            raise self.error(key, f"must be a list of 1 to {most} points [x, y, z] of finite numbers (container "
                                  f"frame, m), got {shown}")
        return tuple(tuple(float(c) for c in p) for p in value)

    def box(self, key: str, value) -> tuple:
        """``"material"``'s alternative: a box [[x0, y0, z0], [x1, y1, z1]] with x0 < x1, y0 < y1, z0 < z1."""
        try:
            lo, hi = self.points(key, value, 2) if isinstance(value, list) and len(value) == 2 else (None, None)
        except SceneError:
            lo = hi = None
        if lo is None or not all(a < b for a, b in zip(lo, hi)):
            raise self.error(key, f'must be "material" or a box [[x0, y0, z0], [x1, y1, z1]] with x0 < x1, y0 < y1, '
                                  f"z0 < z1 (container frame, m), got {_describe(value)}")
        return lo, hi

    def solver(self, table: dict) -> dict:
        reg = registry()
        kind = self.kind("solver.kind", table.pop("kind", DEFAULT_SOLVER), reg.names("solver"))
        params = reg.solver(kind).resolved_parameters()
        if params is None:  # the solver takes any keyword: pass them on unchecked
            return {"kind": kind, **table}
        self.unknown("solver", table, ["kind"] + [p.name for p in params])
        return {"kind": kind, **self.parameters("solver", kind, params, table)}


def solver_options_spec(cls) -> dict[str, tuple[type | None, Any]] | None:
    """A solver class's options as ``{name: (type, default)}``, or None when it accepts any keyword.

    Kept for callers of the first scene API; :func:`granlab.plugins.solver_parameters` is
    the declaration itself.
    """
    params = solver_parameters(cls)
    if params is None:
        return None
    return {p.name: (p.type, None if p.required else p.default) for p in params}

