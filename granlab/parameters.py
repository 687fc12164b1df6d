"""Declared parameters: what a container, schedule, species pattern or solver option allows.

A :class:`Parameter` is a name, a type, a default and an allowed range or set of choices,
with a one-line doc.  Plugins declare them as dataclass fields (:func:`parameter`,
read back by :func:`parameters_of`); the scene and study checkers, the plugin registry,
``granlab plugins`` and the generated scene reference all read the same declarations, and
:meth:`Parameter.check` is the one validator: a value it refuses raises
:class:`ParameterError` with a message that reads after the key ("must be a number > 0,
got -1").

A leaf module: it imports nothing from granlab, so any module may import it.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import inspect
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class ParameterError(ValueError):
    """A value a parameter does not allow; the message reads after the key ('must be ...')."""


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


def check_fields(instance) -> None:
    """Check every declared parameter of a dataclass instance against its declaration (for ``__post_init__``).

    Raises :class:`ParameterError` ``"<name> must be ..."``: the same check, and the same
    words, as the scene checker applies to the scene's keys.
    """
    for p in parameters_of(type(instance)):
        try:
            p.check(getattr(instance, p.name))
        except ParameterError as e:
            raise ParameterError(f"{p.name} {e}") from None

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


# -- solver options ---------------------------------------------------------------------


_SOLVER_ARGUMENTS = {"self", "grid", "open_frac", "gamma", "container"}


def solver_parameters(cls) -> tuple[Parameter, ...] | None:
    """A solver class's parameters: its ``Options`` dataclass's fields, else its constructor's keywords.

    None when the constructor takes ``**kwargs`` and has no ``Options``: any key is passed on.
    Docs come from :func:`parameter` metadata, else from the comment that ends the field's line.
    """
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
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    pattern = re.compile(r"^\s+(\w+)\s*:[^=#]+=[^#]*#\s*(.+?)\s*$")
    return {m.group(1): m.group(2) for m in map(pattern.match, source.splitlines()) if m}
