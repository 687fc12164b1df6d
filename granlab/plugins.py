"""Plugins: declared parameters, registrations, the plugin manager and the registry.

Containers, schedules and solvers are *registrations*: named values (a
:class:`ContainerKind`, :class:`ScheduleKind` or :class:`SolverKind`) returned by the hooks
of :mod:`granlab.hookspecs`.  Each declares its :class:`Parameter` s (type, default,
allowed range, one-line doc); the scene checker validates ``[container]``, ``[rotation]``
and ``[solver]`` keys from them and ``granlab plugins`` prints them.

The plugin manager registers granlab's own plugin (:mod:`granlab.builtin_plugins`) first,
then every entry point of the group ``granlab`` (deduplicated: editable installs list some
twice).  A plugin whose import fails is skipped with a :class:`PluginLoadWarning`; a hook
implementation that names no hook is a :class:`PluginError`.  :func:`registry` collects the
registrations once per process (:func:`reset` forgets them, e.g. after installing a
plugin); a name registered twice is a :class:`DuplicateKindError` naming both providers,
and an unknown name is an :class:`UnknownKindError` listing the known ones with the
nearest match.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import functools
import importlib.metadata
import math
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import pluggy

from . import __version__, hookspecs
from .hookspecs import PROJECT

CATEGORIES = ("container", "schedule", "solver", "species_pattern")
HOOKS = {"container": "granlab_containers", "schedule": "granlab_schedules", "solver": "granlab_solvers",
         "species_pattern": "granlab_species_patterns"}


class PluginError(RuntimeError):
    """A plugin that cannot be used: it implements an unknown hook, returns bad registrations, or collides."""


class DuplicateKindError(PluginError):
    """One name registered by two providers."""


class UnknownKindError(ValueError, LookupError):
    """A name no plugin registered."""

    def __init__(self, category: str, name, known: Iterable[str]):
        self.category, self.name, self.known = category, name, sorted(known)
        close = difflib.get_close_matches(str(name), self.known, n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else ";"
        super().__init__(f"unknown {category} kind {name!r}{hint} known: {', '.join(self.known)}")


class PluginLoadWarning(UserWarning):
    """A third-party plugin failed to load (or its hook failed) and was left out."""


class ParameterError(ValueError):
    """A value a parameter does not allow; the message reads after the key ('must be ...')."""


# -- small descriptions shared with the scene checker -----------------------------------


def describe(value) -> str:
    """``value`` with its TOML type: ``3 (an integer)``."""
    kind = {bool: "a boolean", str: "a string", int: "an integer", float: "a float", list: "an array",
            dict: "a table", tuple: "an array"}
    return f"{value!r} ({kind.get(type(value), type(value).__name__)})"


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def is_integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def range_text(lo=None, lo_open=False, hi=None, hi_open=False) -> str:
    """`` > 0``, `` in [0, 1]``, `` <= 3``, or ``''`` (leading space included)."""
    if lo is None and hi is None:
        return ""
    if hi is None:
        return f" {'>' if lo_open else '>='} {lo:g}"
    if lo is None:
        return f" {'<' if hi_open else '<='} {hi:g}"
    return f" in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


# -- parameters ------------------------------------------------------------------------


class _Required:
    def __repr__(self):
        return "REQUIRED"


#: the default of a parameter that has none (a scene must give it)
REQUIRED = _Required()

#: parameter types beyond Python's float, int, bool, str: three numbers, a file, an array of tables
VECTOR = "vector"
PATH = "path"
TABLES = "tables"

_TYPE_NAMES = {float: "number", int: "integer", bool: "boolean", str: "string", VECTOR: "vector", PATH: "path",
               TABLES: "array of tables", None: "any"}


@dataclass(frozen=True)
class Parameter:
    """One declared parameter of a container, schedule or solver.

    ``type`` is ``float``, ``int``, ``bool``, ``str``, ``VECTOR`` (three numbers), ``PATH``
    (a file, relative to the scene file's folder), ``TABLES`` (an array of TOML tables,
    checked by the class itself) or None (anything).  ``low``/``high`` bound numbers
    (``low_open``/``high_open`` exclude the bound), ``choices`` lists the allowed strings.
    """

    name: str
    type: Any = float
    default: Any = REQUIRED
    doc: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple | None = None

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    @property
    def type_name(self) -> str:
        return _TYPE_NAMES.get(self.type, getattr(self.type, "__name__", str(self.type)))

    def allowed(self) -> str:
        """What the parameter allows, in words: ``number > 0``, ``one of 'rock', 'precess'``."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.type is VECTOR:
            return "three numbers [x, y, z]"
        return self.type_name + range_text(self.low, self.low_open, self.high, self.high_open)

    def default_text(self) -> str:
        if self.required:
            return "(required)"
        return json_text(to_config(self.default))

    def check(self, value, base_dir: Path | None = None):
        """``value`` checked and normalised for the resolved scene (plain JSON values); raises ParameterError."""
        t = self.type
        if t is float or t is int:
            ok = is_number(value) if t is float else is_integer(value)
            noun = "a number" if t is float else "an integer"
            rng = range_text(self.low, self.low_open, self.high, self.high_open)
            if not ok:
                raise ParameterError(f"must be {noun}{rng}, got {describe(value)}")
            lo, hi = self.low, self.high
            if (lo is not None and (value < lo or (self.low_open and value == lo))) or (
                hi is not None and (value > hi or (self.high_open and value == hi))
            ):
                raise ParameterError(f"must be {noun}{rng}, got {value!r}")
            return float(value) if t is float else int(value)
        if t is bool:
            if not isinstance(value, bool):
                raise ParameterError(f"must be a boolean (true/false), got {describe(value)}")
            return value
        if t is str:
            if not isinstance(value, str):
                raise ParameterError(f"must be a string, got {describe(value)}")
            if self.choices and value not in self.choices:
                close = difflib.get_close_matches(value, [str(c) for c in self.choices], n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise ParameterError(f"must be {self.allowed()}; got {value!r}{hint}")
            return value
        if t is VECTOR:
            if not (isinstance(value, (list, tuple)) and len(value) == 3 and all(is_number(c) for c in value)):
                raise ParameterError(f"must be three numbers [x, y, z], got {describe(value)}")
            return [float(c) for c in value]
        if t is PATH:
            if not isinstance(value, (str, Path)) or not str(value):
                raise ParameterError(f"must be a file name (a string), got {describe(value)}")
            path = Path(value).expanduser()
            if not path.is_absolute():
                path = (base_dir or Path.cwd()) / path
            path = path.resolve()
            if not path.is_file():
                where = f" (relative paths are read from {base_dir or Path.cwd()})" if not Path(value).is_absolute() else ""
                raise ParameterError(f"no such file: {path}{where}")
            return str(path)
        if t is TABLES:
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, dict) for v in value):
                raise ParameterError(f"must be an array of tables, e.g. [{{...}}, {{...}}], got {describe(value)}")
            return [dict(v) for v in value]
        return value

    def value_for(self, config_value):
        """The config value as the factory takes it (three numbers become a tuple)."""
        if self.type is VECTOR:
            return tuple(config_value)
        return config_value


def parameter(default=REQUIRED, doc: str = "", *, type=None, low=None, high=None, low_open=False, high_open=False,
              choices=None):
    """A dataclass field that declares a :class:`Parameter` (its name and type come from the field)."""
    meta = {"granlab": dict(doc=doc, type=type, low=low, high=high, low_open=low_open, high_open=high_open,
                            choices=tuple(choices) if choices else None)}
    if default is REQUIRED:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def _type_of(hint, default):
    if hint in (float, int, bool, str):
        return hint
    origin = typing.get_origin(hint)
    if origin is tuple or isinstance(default, tuple):
        return VECTOR
    if hint is Path:
        return PATH
    return type(default) if default not in (None, REQUIRED) else None


@functools.lru_cache(maxsize=None)
def parameters_of(cls) -> tuple[Parameter, ...]:
    """The parameters a dataclass declares: its init fields, with :func:`parameter` metadata where given."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if not f.init or f.name.startswith("_"):
            continue
        meta = dict(f.metadata.get("granlab", {}))
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = REQUIRED
        declared = meta.pop("type", None)
        ptype = declared if declared is not None else _type_of(hints.get(f.name), default)
        out.append(Parameter(f.name, ptype, default, **meta))
    return tuple(out)


def first_line(text) -> str:
    """The first sentence-line of a docstring."""
    for line in (text or "").strip().splitlines():
        if line.strip():
            return line.strip()
    return ""


def to_config(value):
    """Tuples to lists and dataclass values to tables, recursively: the JSON form of a parameter value."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_config(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [to_config(v) for v in value]
    if isinstance(value, list):
        return [to_config(v) for v in value]
    if isinstance(value, dict):
        return {k: to_config(v) for k, v in value.items()}
    return value


def json_text(value) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(json_text(v) for v in value) + "]"
    if isinstance(value, dict):  # a TOML inline table
        return "{" + ", ".join(f"{k} = {json_text(v)}" for k, v in value.items()) + "}"
    return f"{value!r}" if not isinstance(value, float) else f"{value:g}"


# -- registrations ---------------------------------------------------------------------


@dataclass(frozen=True)
class Provider:
    """Who registered something: the plugin's name, and the package and version it came from."""

    plugin: str
    package: str
    version: str

    def __str__(self):
        return f"{self.package} {self.version}".strip() + (f" ({self.plugin})" if self.plugin != self.package else "")


@dataclass(frozen=True)
class _Kind:
    name: str
    doc: str = ""
    provider: Provider | None = field(default=None, compare=False)
    category = "kind"

    def __post_init__(self):
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise PluginError(f"a {self.category} kind's name must be an identifier, got {self.name!r}")


@dataclass(frozen=True)
class ContainerKind(_Kind):
    """A container shape: ``factory(**parameters)`` builds one."""

    factory: Callable[..., Any] | None = None
    parameters: tuple[Parameter, ...] = ()
    category = "container"

    @classmethod
    def of(cls, container_class, name: str | None = None, doc: str | None = None) -> "ContainerKind":
        """The registration of a container dataclass: name from its ``kind``, parameters from its fields."""
        return cls(name=name or container_class.kind, doc=doc if doc is not None else first_line(container_class.__doc__),
                   factory=container_class, parameters=parameters_of(container_class))


@dataclass(frozen=True)
class ScheduleKind(_Kind):
    """A rotation schedule: ``factory(**parameters)`` builds one."""

    factory: Callable[..., Any] | None = None
    parameters: tuple[Parameter, ...] = ()
    category = "schedule"

    @classmethod
    def of(cls, schedule_class, name: str | None = None, doc: str | None = None) -> "ScheduleKind":
        return cls(name=name or schedule_class.kind, doc=doc if doc is not None else first_line(schedule_class.__doc__),
                   factory=schedule_class, parameters=parameters_of(schedule_class))


@dataclass(frozen=True)
class SpeciesPatternKind(_Kind):
    """An initial pattern of species (``[species]``, :mod:`granlab.species`): ``factory(**parameters)`` builds one."""

    factory: Callable[..., Any] | None = None
    parameters: tuple[Parameter, ...] = ()
    category = "species_pattern"

    @classmethod
    def of(cls, pattern_class, name: str | None = None, doc: str | None = None) -> "SpeciesPatternKind":
        return cls(name=name or pattern_class.kind, doc=doc if doc is not None else first_line(pattern_class.__doc__),
                   factory=pattern_class, parameters=parameters_of(pattern_class))


@dataclass(frozen=True)
class SolverKind(_Kind):
    """A solver: ``loader()`` returns its class (called only when the solver is used).

    ``parameters`` None means: read them from the class's ``Options`` dataclass (or its
    constructor's keywords) when first asked.
    """

    loader: Callable[[], type] | None = None
    parameters: tuple[Parameter, ...] | None = None
    category = "solver"

    def solver_class(self):
        return self.loader()

    def resolved_doc(self) -> str:
        """The declared doc, else the first line of the solver class's docstring."""
        return self.doc or first_line(self.solver_class().__doc__)

    def resolved_parameters(self) -> tuple[Parameter, ...] | None:
        """The declared parameters, or those of the solver class; None when it takes any keyword."""
        if self.parameters is not None:
            return self.parameters
        return solver_parameters(self.solver_class())


_SOLVER_ARGUMENTS = {"self", "grid", "open_frac", "gamma", "container"}


def solver_parameters(cls) -> tuple[Parameter, ...] | None:
    """A solver class's parameters: its ``Options`` dataclass's fields, else its constructor's keywords.

    None when the constructor takes ``**kwargs`` and has no ``Options``: any key is passed on.
    Docs come from :func:`parameter` metadata, else from the comment that ends the field's line.
    """
    import inspect

    options = getattr(cls, "Options", None)
    if options is not None and dataclasses.is_dataclass(options):
        comments = _field_comments(options)
        return tuple(dataclasses.replace(p, doc=p.doc or comments.get(p.name, "")) for p in parameters_of(options))
    out = []
    for p in inspect.signature(cls).parameters.values():  # the call: __init__, or __new__ where that is the constructor
        if p.kind is p.VAR_KEYWORD:
            return None
        if p.name in _SOLVER_ARGUMENTS or p.kind in (p.VAR_POSITIONAL, p.POSITIONAL_ONLY):
            continue
        default = REQUIRED if p.default is p.empty else p.default
        ptype = type(default) if default not in (REQUIRED, None) else None
        out.append(Parameter(p.name, ptype, default))
    return tuple(out)


def _field_comments(cls) -> dict[str, str]:
    """``name: type = default  # comment`` -> {name: comment}, read from the class source (docs of plain dataclasses)."""
    import inspect
    import re

    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    pattern = re.compile(r"^\s+(\w+)\s*:[^=#]+=[^#]*#\s*(.+?)\s*$")
    return {m.group(1): m.group(2) for m in map(pattern.match, source.splitlines()) if m}


# -- the plugin manager ----------------------------------------------------------------


def _distribution_entry_points():
    """(distribution, entry point) for the group ``granlab``, each once (editable installs list some twice)."""
    seen = set()
    for dist in importlib.metadata.distributions():
        for ep in dist.entry_points:
            if ep.group != PROJECT:
                continue
            key = ((dist.metadata["Name"] or "").lower().replace("_", "-"), ep.name, ep.value)
            if key in seen:
                continue
            seen.add(key)
            yield dist, ep


def _hook_impl_names(plugin) -> list[str]:
    out = []
    for name in dir(plugin):
        try:
            attr = getattr(plugin, name)
        except Exception:  # noqa: BLE001 - an attribute that cannot be read is no hook
            continue
        if callable(attr) and hasattr(attr, PROJECT + "_impl"):
            out.append(name)
    return out


class PluginManager(pluggy.PluginManager):
    """pluggy's manager for the ``granlab`` hooks, remembering which package each plugin came from."""

    def __init__(self):
        super().__init__(PROJECT)
        self.add_hookspecs(hookspecs)
        self.providers: dict[str, Provider] = {}
        self.load_failures: list[str] = []

    def register_plugin(self, plugin, name: str, provider: Provider):
        """Register ``plugin`` under ``name``; an implementation of an unknown hook is a PluginError."""
        known = sorted(HOOKS.values())
        for impl in _hook_impl_names(plugin):
            if impl not in known:
                close = difflib.get_close_matches(impl, known, n=1, cutoff=0.6)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise PluginError(
                    f"plugin '{name}' ({provider.package} {provider.version}) implements '{impl}', which is not a "
                    f"granlab hook{hint} hooks: {', '.join(known)}"
                )
        try:
            self.register(plugin, name=name)
        except pluggy.PluginValidationError as e:
            raise PluginError(f"plugin '{name}' ({provider.package} {provider.version}): {e}") from None
        self.providers[name] = provider

    def load_entry_points(self):
        """Register every entry point of the group ``granlab``; a plugin that fails to import is warned about and skipped.

        This is pluggy's ``load_setuptools_entrypoints`` with two changes: an import error
        does not stop the others, and two packages using one entry-point name both load
        (their registrations then collide by name, with both named).
        """
        for dist, ep in _distribution_entry_points():
            package, version = dist.metadata["Name"] or "?", dist.version or "?"
            try:
                plugin = ep.load()
            except Exception as e:  # noqa: BLE001 - any error in a third-party import
                message = (f"granlab plugin '{ep.name}' from {package} {version} failed to load "
                           f"({type(e).__name__}: {e}); carrying on without it")
                self.load_failures.append(message)
                warnings.warn(message, PluginLoadWarning, stacklevel=3)
                continue
            if self.is_registered(plugin):
                continue
            name = ep.name if self.get_plugin(ep.name) is None else f"{ep.name}@{package}"
            self.register_plugin(plugin, name, Provider(ep.name, package, version))

    def builtin_names(self) -> set[str]:
        return {n for n, p in self.providers.items() if p.package == PROJECT}


def build_plugin_manager(entry_points: bool = True) -> PluginManager:
    """A fresh manager: granlab's own plugin, then (unless told not to) the installed ones; ``check_pending`` last."""
    from . import builtin_plugins

    pm = PluginManager()
    pm.register_plugin(builtin_plugins, "granlab", Provider(PROJECT, PROJECT, __version__))
    if entry_points:
        pm.load_entry_points()
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as e:  # pragma: no cover - register_plugin catches these first
        raise PluginError(str(e)) from None
    return pm


# -- the registry ----------------------------------------------------------------------


class Registry:
    """Every registered container, schedule and solver kind, by name, with its provider."""

    def __init__(self, pm: PluginManager):
        self.plugin_manager = pm
        self.kinds: dict[str, dict[str, _Kind]] = {c: {} for c in CATEGORIES}
        expected = {"container": ContainerKind, "schedule": ScheduleKind, "solver": SolverKind,
                    "species_pattern": SpeciesPatternKind}
        for category, hook in HOOKS.items():
            caller = getattr(pm.hook, hook)
            for impl in caller.get_hookimpls():  # in registration order: built-ins first
                provider = pm.providers.get(impl.plugin_name, Provider(impl.plugin_name, impl.plugin_name, ""))
                builtin = provider.package == PROJECT
                try:
                    found = list(impl.function() or ())
                except Exception as e:  # noqa: BLE001
                    if builtin:
                        raise
                    message = (f"granlab plugin '{impl.plugin_name}' from {provider.package} {provider.version}: "
                               f"{hook}() failed ({type(e).__name__}: {e}); carrying on without it")
                    pm.load_failures.append(message)
                    warnings.warn(message, PluginLoadWarning, stacklevel=2)
                    continue
                for kind in found:
                    self._add(category, kind, provider, expected[category], hook)

    def _add(self, category, kind, provider, expected, hook):
        if not isinstance(kind, expected):
            raise PluginError(
                f"plugin '{provider.plugin}' ({provider.package} {provider.version}): {hook}() must return "
                f"{expected.__name__} values, got {kind!r}"
            )
        table = self.kinds[category]
        if kind.name in table:
            first = table[kind.name].provider
            raise DuplicateKindError(
                f"{category} kind '{kind.name}' is registered twice: by {first} and by {provider}; "
                "uninstall one of the two packages"
            )
        table[kind.name] = dataclasses.replace(kind, provider=provider)

    def names(self, category: str) -> list[str]:
        return sorted(self.kinds[category])

    def get(self, category: str, name) -> _Kind:
        """The registration of ``name``; an UnknownKindError lists the known names with the nearest match."""
        try:
            return self.kinds[category][name]
        except (KeyError, TypeError):
            raise UnknownKindError(category, name, self.kinds[category]) from None

    def container(self, name) -> ContainerKind:
        return self.get("container", name)

    def schedule(self, name) -> ScheduleKind:
        return self.get("schedule", name)

    def solver(self, name) -> SolverKind:
        return self.get("solver", name)

    def species_pattern(self, name) -> SpeciesPatternKind:
        return self.get("species_pattern", name)


_state: dict[str, Any] = {}


def _builtin_solvers_snapshot():
    from .solvers import BUILTIN_SOLVERS

    return tuple(BUILTIN_SOLVERS.items())


def plugin_manager() -> PluginManager:
    """The process's plugin manager (built on first use)."""
    if "pm" not in _state:
        _state["pm"] = build_plugin_manager()
    return _state["pm"]


def registry() -> Registry:
    """The process's registry (built on first use; rebuilt when ``solvers.BUILTIN_SOLVERS`` changes)."""
    snapshot = _builtin_solvers_snapshot()
    if _state.get("registry") is None or _state.get("snapshot") != snapshot:
        _state["registry"] = Registry(plugin_manager())
        _state["snapshot"] = snapshot
    return _state["registry"]


def reset() -> None:
    """Forget the plugin manager and the registry: the next use loads the plugins again."""
    _state.clear()


@contextlib.contextmanager
def registered(plugin, name: str | None = None, package: str = "<test>", version: str = ""):
    """Register ``plugin`` (a module or an object with hook implementations) for the duration of a ``with`` block.

    The registry is rebuilt with it, and again without it afterwards, whatever happens.
    """
    pm = plugin_manager()
    name = name or getattr(plugin, "__name__", type(plugin).__name__)
    pm.register_plugin(plugin, name, Provider(name, package, version))
    _state.pop("registry", None)
    try:
        yield registry()
    finally:
        pm.unregister(plugin)
        pm.providers.pop(name, None)
        _state.pop("registry", None)
