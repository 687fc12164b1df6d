"""Pages generated from the code: the scene reference (plugin registry) and the API reference.

Both live in ``docs/_generated/`` and are committed, so that a clone reads them without
building Sphinx; ``python docs/_ext/generated.py`` writes them again.  They cannot drift
from the code: ``tests/test_docs.py`` fails when they differ from what the code generates,
and the Sphinx build warns (an error with ``-W``), naming the stale page, rather than
rewriting it, so that neither a build nor a test refreshes the committed pages behind
anyone's back.  A parameter added to a container or a solver's options thus reaches the
scene reference by regenerating it, not by editing a page.  The scene reference lists
granlab's own kinds only (no installed plugin), so that it is the same on every machine.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

#: the modules of the API reference, in the order of the pipeline (scene -> run -> store -> study -> report)
API_MODULES = [
    "granlab.scene", "granlab.geometry", "granlab.containers", "granlab.mesh", "granlab.schedules",
    "granlab.simulation", "granlab.mixing", "granlab.mixing.patterns", "granlab.mixing.column_transport", "granlab.mixing.cell_transport", "granlab.mixing.measures", "granlab.mixing.run", "granlab.mixing.tracers", "granlab.dataset", "granlab.store",
    "granlab.study", "granlab.runner", "granlab.results",
    "granlab.diagnostics", "granlab.surface", "granlab.reports.standard", "granlab.reports.mixing",
    "granlab.reports.plots", "granlab.render", "granlab.reports.webview", "granlab.export",
    "granlab.verification", "granlab.accuracy", "granlab.reports.bench", "granlab.reports.stress",
    "granlab.reports.html", "granlab.parameters",
    "granlab.plugins", "granlab.hookspecs", "granlab.testing", "granlab.solvers", "granlab.solvers.reduced.solver",
    "granlab.solvers.reduced.columns", "granlab.solvers.reduced.interior_point", "granlab.solvers.reduced.band_cholesky",
    "granlab.solvers.alg2.solver", "granlab.solvers.alg2.friction_set", "granlab.solvers.alg2.narrow_band",
]


#: the modules whose documented names are granlab's public API (what a user or plugin author may import and rely
#: on); the other API_MODULES are internal: documented for granlab's developers, free to change
PUBLIC_MODULES = {
    "granlab.scene", "granlab.geometry", "granlab.containers", "granlab.schedules", "granlab.simulation",
    "granlab.mixing", "granlab.mixing.patterns", "granlab.mixing.measures", "granlab.dataset", "granlab.store",
    "granlab.study", "granlab.runner", "granlab.results", "granlab.diagnostics", "granlab.export",
    "granlab.reports.html", "granlab.parameters", "granlab.plugins", "granlab.hookspecs", "granlab.testing",
    "granlab.solvers",
}


def scene_reference() -> str:
    from granlab.cli import plugin_listing
    from granlab.plugins import Registry, build_plugin_manager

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
    for section, rows in plugin_listing(Registry(build_plugin_manager(entry_points=False))).items():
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
           "Generated from the docstrings (`docs/_ext/generated.py`): each module's contract, then its public classes",
           "and functions with their signatures. The docstrings are shown as written (plain text).", "",
           "**Public** modules are granlab's API: what a user's script or a plugin imports and relies on (the",
           "top-level `granlab.open_study`, `granlab.records` and `granlab.hookimpl` too). **Internal** modules are",
           "documented for granlab's developers and may change without notice; reach what they do through the",
           "public modules (a solver through `granlab.solvers.solver_class`, a report through",
           "`granlab.plugins.registry().report(name)`) or the `granlab` command.", ""]
    for name in API_MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        status = "public" if name in PUBLIC_MODULES else "internal"
        out += [f"## `{name}` ({status})", "", _text(inspect.getdoc(module) or "")]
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


def pages() -> dict[str, str]:
    """The generated pages: file name in ``docs/_generated/`` -> text."""
    return {"scene.md": scene_reference(), "api.md": api_reference()}


def write_into(folder: Path) -> list[str]:
    """Write the pages into ``folder`` where they differ; the names written."""
    folder.mkdir(exist_ok=True)
    written = []
    for name, text in pages().items():
        path = folder / name
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
            written.append(name)
    return written


def stale_pages(folder: Path) -> list[str]:
    """The generated pages missing from ``folder`` or differing from what the code generates."""
    return [name for name, text in pages().items()
            if not (folder / name).is_file() or (folder / name).read_text(encoding="utf-8") != text]


def check_pages(app) -> None:
    """Warn about each stale generated page (the build does not rewrite committed files)."""
    from sphinx.util import logging

    for name in stale_pages(Path(app.srcdir) / "_generated"):
        logging.getLogger(__name__).warning(
            f"_generated/{name} is stale: run python docs/_ext/generated.py and commit it")


def setup(app):
    app.connect("builder-inited", check_pages)
    return {"parallel_read_safe": True, "version": "1"}


if __name__ == "__main__":
    written = write_into(Path(__file__).resolve().parents[1] / "_generated")
    print("wrote " + ", ".join(written) if written else "docs/_generated/ is up to date")
