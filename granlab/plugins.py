"""Plugins: registrations, the plugin manager and the registry.

Containers, schedules, species patterns, solvers and reports are *registrations*: named
values (a :class:`ContainerKind`, :class:`ScheduleKind`, :class:`SpeciesPatternKind`,
:class:`SolverKind` or :class:`ReportKind`) returned by the hooks of
:mod:`granlab.hookspecs`.  Each declares its parameters
(:class:`granlab.parameters.Parameter`: type, default, allowed range, one-line doc); the
scene checker validates ``[container]``, ``[rotation]``, ``[species]`` and ``[solver]``
keys from them, a report's options are checked against them, and ``granlab plugins``
prints them.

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
import importlib.metadata
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import pluggy

from . import __version__, hookspecs
from .hookspecs import PROJECT
from .parameters import Parameter, ParameterError, first_line, parameters_of, solver_parameters

CATEGORIES = ("container", "schedule", "solver", "species_pattern", "report")
HOOKS = {"container": "granlab_containers", "schedule": "granlab_schedules", "solver": "granlab_solvers",
         "species_pattern": "granlab_species_patterns", "report": "granlab_reports"}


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
class _FactoryKind(_Kind):
    """A kind built by ``factory(**parameters)``; :meth:`of` reads a dataclass's ``kind``, doc and fields."""

    factory: Callable[..., Any] | None = None
    parameters: tuple[Parameter, ...] = ()

    @classmethod
    def of(cls, kind_class, name: str | None = None, doc: str | None = None):
        """The registration of a dataclass: name from its ``kind``, doc from its docstring, parameters from its fields."""
        return cls(name=name or kind_class.kind, doc=doc if doc is not None else first_line(kind_class.__doc__),
                   factory=kind_class, parameters=parameters_of(kind_class))


@dataclass(frozen=True)
class ContainerKind(_FactoryKind):
    """A container shape: ``factory(**parameters)`` builds one."""

    category = "container"


@dataclass(frozen=True)
class ScheduleKind(_FactoryKind):
    """A rotation schedule: ``factory(**parameters)`` builds one."""

    category = "schedule"


@dataclass(frozen=True)
class SpeciesPatternKind(_FactoryKind):
    """An initial pattern of species (``[species]``, :mod:`granlab.mixing.patterns`): ``factory(**parameters)`` builds one."""

    category = "species_pattern"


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


@dataclass(frozen=True)
class ReportOutcome:
    """What a report writer wrote: its ``folder``, ``lines`` for the terminal (one per failure, say), and whether
    the runs ``failed`` the report's checks (``granlab`` then exits with status 1)."""

    folder: Path
    lines: tuple[str, ...] = ()
    failed: bool = False


@dataclass(frozen=True)
class ReportKind(_Kind):
    """A report a study can ask for (``[study] report = NAME``): ``writer`` writes it from the result store.

    ``writer(study, store, out_dir, progress, **options)`` returns the report's folder or a
    :class:`ReportOutcome` (:func:`granlab.hookspecs.granlab_reports` has the contract);
    ``parameters`` declares the options it takes.  :meth:`write` checks the options,
    fills in their defaults and calls it.
    """

    writer: Callable[..., Any] | None = None
    parameters: tuple[Parameter, ...] = ()
    category = "report"

    def __post_init__(self):
        super().__post_init__()
        if not callable(self.writer):
            raise PluginError(f"report kind '{self.name}' needs a writer: a callable "
                              f"writer(study, store, out_dir, progress, **options), got {self.writer!r}")

    def options(self, given: dict | None = None) -> dict:
        """``given`` checked against the declared parameters, defaults filled in; a bad one is a ParameterError."""
        given = dict(given or {})
        declared = {p.name: p for p in self.parameters}
        out = {}
        for name, value in given.items():
            if name not in declared:
                known = ", ".join(declared) or "none"
                close = difflib.get_close_matches(name, list(declared), n=1, cutoff=0.6)
                hint = f"; did you mean '{close[0]}'?" if close else ";"
                raise ParameterError(f"report '{self.name}' has no option {name!r}{hint} its options: {known}")
            try:
                out[name] = declared[name].check(value)
            except ParameterError as e:
                raise ParameterError(f"report '{self.name}' option {name}: {e}") from None
        for p in self.parameters:
            if p.name not in out:
                if p.required:
                    raise ParameterError(f"report '{self.name}' needs the option {p.name} ({p.allowed()})")
                out[p.name] = p.default
        return out

    def write(self, study, store, out_dir=None, progress=None, **options) -> ReportOutcome:
        """Write the report of ``study`` from ``store``, the options checked first; returns what was written."""
        checked = self.options(options)
        written = self.writer(study, store, out_dir, progress, **checked)
        return written if isinstance(written, ReportOutcome) else ReportOutcome(Path(written))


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
    """Every registered container, schedule, solver, species pattern and report kind, by name, with its provider."""

    def __init__(self, pm: PluginManager):
        self.plugin_manager = pm
        self.kinds: dict[str, dict[str, _Kind]] = {c: {} for c in CATEGORIES}
        expected = {"container": ContainerKind, "schedule": ScheduleKind, "solver": SolverKind,
                    "species_pattern": SpeciesPatternKind, "report": ReportKind}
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

    def report(self, name) -> ReportKind:
        return self.get("report", name)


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
