"""Pages generated from the code at build time: the scene reference (plugin registry) and the API reference.

Both are written into ``docs/_generated/`` when the build starts, so the published pages
always describe the installed code: a parameter added to a container or a solver's options
appears in the scene reference without anyone editing a page.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

#: the modules of the API reference, in the order of the pipeline (scene -> run -> store -> study -> report)
API_MODULES = [
    "granlab.scene", "granlab.geometry", "granlab.containers", "granlab.mesh", "granlab.schedules",
    "granlab.simulation", "granlab.mixing", "granlab.mixing.patterns", "granlab.mixing.column_transport", "granlab.mixing.cell_transport", "granlab.mixing.measures", "granlab.mixing.run", "granlab.dataset", "granlab.store",
    "granlab.study", "granlab.runner", "granlab.results",
    "granlab.diagnostics", "granlab.surface", "granlab.reports.standard", "granlab.reports.mixing",
    "granlab.reports.plots", "granlab.render", "granlab.reports.webview", "granlab.export",
    "granlab.verification", "granlab.accuracy", "granlab.reports.bench", "granlab.reports.stress",
    "granlab.reports.html", "granlab.parameters",
    "granlab.plugins", "granlab.hookspecs", "granlab.testing", "granlab.solvers", "granlab.solvers.reduced.solver",
    "granlab.solvers.reduced.columns", "granlab.solvers.reduced.interior_point", "granlab.solvers.reduced.band_cholesky",
    "granlab.solvers.alg2.solver", "granlab.solvers.alg2.friction_set", "granlab.solvers.alg2.narrow_band",
]


def scene_reference() -> str:
    from granlab.cli import plugin_listing

    out = ["# Scene reference: containers, schedules, solvers, species patterns, reports", "",
           "Generated from the plugin registry at build time (the same listing as `granlab plugins`): every",
           "registered kind with the package that provides it and each parameter's type, allowed range,",
           "default and meaning. A scene selects one with `kind = \"...\"` in `[container]`, `[rotation]`,",
           "`[species]` or `[solver]` and sets its parameters as keys of the same table; a study names its",
           "report with `[study] report = \"...\"`, whose options `granlab report --option NAME=VALUE` sets.", ""]
    titles = {"containers": "Containers (`[container]`)", "schedules": "Rotation schedules (`[rotation]`)",
              "solvers": "Solvers (`[solver]`)", "species_patterns": "Species patterns (`[species]`)",
              "reports": "Reports (`[study] report`)"}
    from granlab.scene import ROTATION_PARAMETERS

    out += ["## Keys of every `[rotation]`", "", "Besides its `kind` and its own parameters below, every schedule's "
            "table takes these.", "", "| parameter | allowed | default | meaning |", "| --- | --- | --- | --- |"]
    out += [f"| `{p.name}` | {_md(p.allowed())} | `{p.default_text()}` | {_md(p.doc)} |" for p in ROTATION_PARAMETERS]
    out.append("")
    for section, rows in plugin_listing().items():
        out += [f"## {titles.get(section, section)}", ""]
        for row in rows:
            out += [f"### `{row['name']}`", "", f"{_md(row['doc'])} *({row['provider']})*", ""]
            params = row.get("parameters") or []
            if params:
                out += ["| parameter | allowed | default | meaning |", "| --- | --- | --- | --- |"]
                out += [f"| `{p['name']}` | {_md(p['allowed'])} | `{p['default']}` | {_md(p['doc'])} |" for p in params]
                out.append("")
    return "\n".join(out) + "\n"


def api_reference() -> str:
    out = ["# API reference", "",
           "Generated from the docstrings at build time: each module's contract, then its public classes and",
           "functions with their signatures. The docstrings are shown as written (plain text).", ""]
    for name in API_MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        out += [f"## `{name}`", "", _text(inspect.getdoc(module) or "")]
        for attr, value in vars(module).items():
            if attr.startswith("_") or getattr(value, "__module__", None) != name:
                continue
            if not (inspect.isclass(value) or inspect.isfunction(value)):
                continue
            try:
                signature = str(inspect.signature(value))
            except (TypeError, ValueError):
                signature = "(...)"
            doc = inspect.getdoc(value) or ""
            out += [f"### `{attr}{_short(signature)}`", "", _text(doc)]
    return "\n".join(out) + "\n"


def _short(signature: str, limit: int = 160) -> str:
    return signature if len(signature) <= limit else signature[: limit - 5] + " ...)"


def _text(doc: str) -> str:
    if not doc.strip():
        return ""
    return "```text\n" + doc.replace("```", "'''") + "\n```\n"


def _md(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def write_pages(app) -> None:
    folder = Path(app.srcdir) / "_generated"
    folder.mkdir(exist_ok=True)
    for name, text in (("scene.md", scene_reference()), ("api.md", api_reference())):
        path = folder / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


def setup(app):
    app.connect("builder-inited", write_pages)
    return {"parallel_read_safe": True, "version": "1"}
