"""What every report shares: the page skeleton and its CSS, tables, number formatting, JSON values, the folder.

A report is a folder with an ``index.html`` and a ``summary.json`` whose ``"generator"``
names the report (``"granlab report"``, ``"granlab bench"``, ``"granlab stress"``, or
``"granlab NAME"`` for a report kind a plugin registers).  :func:`write_folder` builds it
under a temporary name beside its place and renames it into place, so a report is never
half written and no stale file survives a rewrite; it refuses to replace a folder that is
neither empty nor a report (:func:`replaceable`), so a mistyped ``--out`` cannot delete
someone's files.  A report plugin uses these helpers to look and behave like granlab's own.
"""

from __future__ import annotations

import datetime
import html
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__
from ..dataset import _umask

#: the prefix of every granlab report's ``summary.json`` generator: a folder whose generator starts with it may be
#: replaced by another report
GENERATOR_PREFIX = "granlab "

CSS = """
body { font-family: sans-serif; max-width: 1200px; margin: 1em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; }
th { background: #f0f0f0; }
img { max-width: 100%; }
.pics img { width: 32%; margin: 0.3%; border: 1px solid #ddd; }
.plots img { width: 49%; }
.note, .fail { color: #a33; }
.view3d { width: 100%; height: 560px; border: 1px solid #ddd; }
code { background: #f4f4f4; padding: 0 0.2em; }
"""


class ReportError(RuntimeError):
    """A report that cannot be written: its folder holds something that is not a granlab report."""


# -- values -------------------------------------------------------------------------------


def fmt(v, digits: int = 3) -> str:
    """A value as plain text: numbers to ``digits`` significant digits (exponent form outside 1e-3..1e5), None and
    non-finite numbers as ``-``, booleans as yes/no."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.{digits}g}" if v == 0 or 1e-3 <= abs(v) < 1e5 else f"{v:.2e}"
    return str(v)


def cell(v, digits: int = 4) -> str:
    """A value for an HTML page: :func:`fmt`, escaped; a missing value as an en dash."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;"
    return html.escape(fmt(v, digits))


def json_value(v):
    """Plain JSON: NaN and infinities as None, numpy scalars as Python ones, tuples as lists, keys as strings."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): json_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_value(x) for x in v]
    return v


def now() -> str:
    """The time a report is written: UTC, ISO 8601, to the second."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def study_summary(study) -> dict:
    """The study as a report's ``summary.json`` gives it: name, description, file, sweep and its mode."""
    return {"name": study.name, "description": getattr(study, "description", ""),
            "path": str(getattr(study, "path", "")), "sweep": getattr(study, "sweep", {}) or {},
            "mode": getattr(study, "mode", "product")}


def summary_head(generator: str, study, store) -> dict:
    """The fields every report's ``summary.json`` starts with: generator, granlab version, time, study, store."""
    return {"generator": generator, "granlab_version": __version__, "created": now(), "study": study_summary(study),
            "store": str(getattr(store, "path", ""))}


def write_summary(folder: Path, summary: dict) -> None:
    """``folder/summary.json``: :func:`json_value` of ``summary``, strict JSON (no NaN)."""
    (folder / "summary.json").write_text(json.dumps(json_value(summary), indent=1, allow_nan=False) + "\n",
                                         encoding="utf-8")


# -- tables and the page ------------------------------------------------------------------


def row(cells, tag: str = "td") -> str:
    """One HTML table row of ready-made (escaped) cells."""
    return "<tr>" + "".join(f"<{tag}>{c}</{tag}>" for c in cells) + "</tr>"


def html_table(head, rows) -> str:
    """An HTML table of plain-text cells (escaped here); a cell written ``**x**`` is bold."""
    def text(c):
        c = html.escape(c)
        return f"<b>{c[2:-2]}</b>" if c.startswith("**") and c.endswith("**") else c

    return "\n".join(["<table>", row([html.escape(h) for h in head], "th"),
                      *(row([text(c) for c in r]) for r in rows), "</table>"])


def markdown_table(head, rows) -> str:
    """A markdown table of plain-text cells (``|`` escaped)."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def provenance(study_path, store_path, created: str, version: str = __version__, extra: str = "") -> str:
    """The paragraph under a report's title: study file, store, ``extra`` (HTML), when and by which granlab."""
    e = html.escape
    return (f"<p>Study file <code>{e(str(study_path))}</code>, store <code>{e(str(store_path))}</code>; {extra}"
            f"written {e(created)} by granlab {e(version)}.</p>")


def page(title: str, body: list[str], head: list[str] = ()) -> str:
    """A whole HTML page: ``title``, the shared :data:`CSS`, ``head`` (e.g. scripts) and the ``body`` lines."""
    return "\n".join(["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
                      f"<title>{html.escape(title)}</title><style>{CSS}</style>", *head, "</head><body>", *body,
                      "</body></html>"]) + "\n"


# -- the folder ---------------------------------------------------------------------------


def default_out_dir(study) -> Path:
    """``reports/<study name>`` in the working directory."""
    return Path.cwd() / "reports" / study.name


def generator(folder: Path) -> str | None:
    """The ``generator`` of ``folder/summary.json``, or None when there is none."""
    try:
        found = json.loads((folder / "summary.json").read_text(encoding="utf-8")).get("generator")
    except (OSError, ValueError, AttributeError):
        return None
    return found if isinstance(found, str) else None


def replaceable(folder: Path) -> bool:
    """Whether a report may be written at ``folder``: it does not exist, or is an empty folder or a granlab report."""
    if not folder.exists():
        return True
    if not folder.is_dir():
        return False
    return not any(folder.iterdir()) or (generator(folder) or "").startswith(GENERATOR_PREFIX)


def write_folder(out, build: Callable[[Path], object]) -> Path:
    """Write a report folder atomically: ``build(tmp)`` fills a temporary folder beside ``out``, which then replaces it.

    An ``out`` that is not :func:`replaceable` is refused with :class:`ReportError`
    before ``build`` runs; if ``build`` raises, nothing is left behind.  Returns ``out``
    (absolute).
    """
    out = Path(out).absolute()
    if not replaceable(out):
        raise ReportError(f"{out}: exists and is not a granlab report folder; not replacing it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        build(tmp)
        os.chmod(tmp, 0o777 & ~_umask())
        _replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _replace_dir(new: Path, out: Path) -> None:
    """Put ``new`` at ``out``: the old folder is renamed aside first and removed after."""
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.replace(out, old)
    os.replace(new, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


__all__ = ["CSS", "ReportError", "fmt", "cell", "json_value", "now", "study_summary", "summary_head", "write_summary",
           "row", "html_table", "markdown_table", "provenance", "page", "default_out_dir", "generator", "replaceable",
           "write_folder"]
