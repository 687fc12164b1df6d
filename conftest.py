"""The documentation's code blocks run as tests (Sybil): every fenced block of ``docs/``, README.md and the example
plugins' README.md.

A block's fence says what is done with it (``docs/developer.md``, "Examples that run"):

- ``python``: executed, the blocks of one page in order in one namespace, in a sandbox
  folder of that page (below);
- ``python file=PATH``: a file of the repository shown whole (an example plugin's module):
  it must be that file's text, and it runs as a ``python`` block does;
- ``python not-run``: shown only (the fence says so); the page's text says why;
- ``toml scene`` / ``toml study``: a whole scene or study file, checked by granlab's scene
  or study checker (nothing runs), with the example plugins of ``plugins/`` registered (a
  guide's scene names their kinds); ``toml scene-part``: sections of a scene, checked over
  a small base scene; ``toml sweep-part``: keys of a ``[sweep]`` table, checked over a
  small base study; ``toml pyproject``: a plugin package's ``pyproject.toml`` lines,
  parsed, with entry points of the group ``granlab`` naming importable module paths;
- ``sh``: command lines, each a ``granlab`` command, parsed by granlab's own argument
  parser (not run: their runs are the size the text describes); the scene or study file it
  names must be an embedded scene or exist in the repository; a block with any other
  command (``pip``, ``python -m pytest``) is fenced ``sh not-run``; ``sh run``: granlab
  commands small enough to run as written (a coarse grid, seconds), run in the page's
  sandbox by granlab's own ``main`` and required to exit with status 0;
- ``console``: a transcript; its ``$ granlab`` lines are checked as ``sh`` lines are, the
  other commands and the output are shown only;
- ``text``: output, diagrams and formulas: nothing to run.

Any other fence, and any unfenced (indented) code block, fails (tests/test_docs.py checks
the latter).  The sandbox of a page is a fresh copy of one folder prepared once per
session: ``pyramid_diag.nc`` and ``run.nc`` (the embedded scene ``pyramid_diag`` on a tiny
grid), ``studies/`` holding the repository's ``fill_sweep``, ``exact_planes`` and
``pyramid_diag`` studies shrunk to a tiny grid (n = 8, 12 steps a revolution, at most one
revolution), and ``results/``, the store where those have already run: the examples read
the files their text names and take seconds; ``drum.stl`` is a cylinder in millimetres for the
mesh container's example.
"""

from __future__ import annotations

import contextlib
import re
import shlex
import shutil
import tomllib
from pathlib import Path

import pytest
from sybil import Sybil
from sybil.evaluators.python import PythonEvaluator
from sybil.parsers.markdown.lexers import FencedCodeBlockLexer

ROOT = Path(__file__).resolve().parent

#: what shrinks a study file of the repository to the sandbox's tiny grid: (pattern, replacement)
SHRINK = ((r"(?m)^n = \d+", "n = 8"), (r"(?m)^steps_per_revolution = \d+", "steps_per_revolution = 12"),
          (r"(?m)^revolutions = [\d.]+", "revolutions = 1"), (r"(?m)^every = \d+", "every = 3"))
#: the repository's studies the pages read (shrunk in the sandbox, and already run into its store)
SANDBOX_STUDIES = ("fill_sweep", "exact_planes", "pyramid_diag")

#: a small scene that the ``toml scene-part`` blocks are checked over
BASE_SCENE = {"container": {"kind": "cylinder", "radius": 0.5, "length": 0.5}, "material": {"gamma": 0.7, "fill": 0.5},
              "rotation": {"axis": [0, 1, 0], "steps_per_revolution": 12, "revolutions": 0.5}, "grid": {"n": 8}}


def shrunk_study(text: str) -> str:
    """A study file's text on the sandbox's tiny grid; every value SHRINK replaces must be there (else the page's example would run big)."""
    for pattern, replacement in SHRINK[:2]:
        text, count = re.subn(pattern, replacement, text)
        assert count == 1, f"{pattern!r} matched {count} times"
    for pattern, replacement in SHRINK[2:]:
        text = re.sub(pattern, replacement, text)
    return text


@pytest.fixture(scope="session")
def doc_sandbox_base(tmp_path_factory):
    """The folder every page's sandbox is copied from (module doc): tiny datasets, shrunk studies, their store."""
    from granlab.dataset import write_dataset
    from granlab.runner import run_study
    from granlab.scene import load_scene
    from granlab.simulation import run_scene
    from granlab.store import Store
    from granlab.study import load_study

    base = tmp_path_factory.mktemp("doc_sandbox")
    scene = load_scene("pyramid_diag", overrides=["grid.n=8", "rotation.steps_per_revolution=12",
                                                  "rotation.revolutions=1"])
    ds = run_scene(scene)
    write_dataset(ds, base / "pyramid_diag.nc")
    shutil.copy(base / "pyramid_diag.nc", base / "run.nc")
    import trimesh

    trimesh.creation.cylinder(radius=100.0, height=100.0, sections=32).export(base / "drum.stl")
    (base / "studies").mkdir()
    for name in SANDBOX_STUDIES:
        path = base / "studies" / f"{name}.toml"
        path.write_text(shrunk_study((ROOT / "studies" / f"{name}.toml").read_text()))
        study = load_study(path)
        run_study(study, Store(base / "results"))
    return base


@pytest.fixture
def doc_folder(request, doc_sandbox_base, tmp_path_factory, monkeypatch):
    """The sandbox folder of the example's page (a copy of the base, made on the page's first example), as cwd."""
    page = Path(request.node.example.path)
    folders = request.config.stash.setdefault(_FOLDERS, {})
    if page not in folders:
        folder = tmp_path_factory.mktemp("doc_" + page.stem.replace("-", "_"))
        shutil.copytree(doc_sandbox_base, folder, dirs_exist_ok=True)
        folders[page] = folder
    monkeypatch.chdir(folders[page])
    return folders[page]


_FOLDERS = pytest.StashKey[dict]()


# -- what each fence does --------------------------------------------------------------------------


def _run_python(example):
    return PythonEvaluator()(example)


def _file_shown(path: str):
    def run(example):
        shown, actual = example.parsed, (ROOT / path).read_text()
        assert shown == actual, f"the block is not {path} as it is in the repository: copy the file into the page again"
        return _run_python(example)

    return run


def _nothing(example):
    return None


#: the example plugin packages (folder under plugins/, module): the pages' TOML blocks may name their kinds
EXAMPLE_PLUGINS = (("granlab-polygon-drum", "granlab_polygon_drum"), ("granlab-example-kinds", "granlab_example_kinds"))


@contextlib.contextmanager
def example_plugins():
    """The example plugins registered for a ``with`` block, as if installed (unless they are)."""
    import importlib
    import sys

    from granlab import plugins

    with contextlib.ExitStack() as stack:
        for folder, module in EXAMPLE_PLUGINS:
            if module in plugins.plugin_manager().providers or plugins.plugin_manager().get_plugin(module):
                continue
            sys.path.insert(0, str(ROOT / "plugins" / folder))
            try:
                imported = importlib.import_module(module)
            finally:
                sys.path.remove(str(ROOT / "plugins" / folder))
            if plugins.plugin_manager().is_registered(imported):
                continue
            stack.enter_context(plugins.registered(imported, name=module, package=folder))
        yield


def _check_scene(example):
    from granlab.scene import scene_from_dict

    with example_plugins():
        scene_from_dict(tomllib.loads(example.parsed), source=str(Path.cwd() / "example.toml"))


def _check_scene_part(example):
    from granlab.scene import scene_from_dict

    part = tomllib.loads(example.parsed)
    scene = {**{k: dict(v) for k, v in BASE_SCENE.items()}, **part}
    if "rotation" in part:  # a schedule's own keys replace the base's axis
        scene["rotation"] = {"steps_per_revolution": 12, "revolutions": 0.5, **part["rotation"]}
    with example_plugins():
        scene_from_dict(scene, source=str(Path.cwd() / "example.toml"))


def _check_study(example):
    from granlab.study import study_from_dict

    with example_plugins():
        study_from_dict(tomllib.loads(example.parsed), source=str(Path.cwd() / "example.toml"))


def _check_sweep_part(example):
    from granlab.study import study_from_dict

    sweep = tomllib.loads(example.parsed)
    study = {**{k: dict(v) for k, v in BASE_SCENE.items()}, "study": {"name": "example"}, "sweep": sweep}
    with example_plugins():
        study_from_dict(study, source=str(Path.cwd() / "example.toml"))


def _check_pyproject(example):
    entry_points = tomllib.loads(example.parsed)["project"]["entry-points"]["granlab"]
    assert entry_points, "no entry point in the group granlab"
    for name, value in entry_points.items():
        assert re.fullmatch(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*(:[A-Za-z_]\w*)?", value), (name, value)


def _commands(example, prompt: bool):
    lines = example.parsed.splitlines()
    if prompt:
        lines = [line[2:] for line in lines if line.startswith("$ ")]
    for line in lines:
        words = [w for w in shlex.split(line, comments=True) if w != "..."]
        if words:
            yield words


def _check_commands(example, prompt: bool = False):
    """Each granlab command of the block parses and names existing files (a transcript's other commands are shown only)."""
    from granlab.cli import _parser
    from granlab.scene import embedded_scenes

    parser = _parser()
    for words in _commands(example, prompt):
        if prompt and words[0] != "granlab":
            continue
        assert words[0] == "granlab", f"{words[0]!r} is no granlab command: fence the block 'sh not-run'"
        try:
            args = parser.parse_args(words[1:])
        except SystemExit as e:
            raise AssertionError(f"granlab's parser rejects {shlex.join(words)!r}") from e
        named = getattr(args, "scene", None) or getattr(args, "file", None) or getattr(args, "study", None)
        if named and args.command in ("run", "study", "report", "bench", "stress"):
            assert named in embedded_scenes() or (ROOT / named).is_file(), f"{named}: no such file in the repository"


def _run_commands(example):
    """Run each granlab command of the block in the sandbox (cwd) with granlab's main; each must exit with status 0."""
    import contextlib
    import io

    from granlab import cli

    for words in _commands(example, prompt=False):
        assert words[0] == "granlab", f"{words[0]!r} is no granlab command"
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = cli.main(words[1:])
        assert status == 0, f"{shlex.join(words)} exited with {status}:\n{out.getvalue()}\n{err.getvalue()}"


FENCES = {
    "python": _run_python,
    "python not-run": _nothing,
    "toml scene": _check_scene,
    "toml scene-part": _check_scene_part,
    "toml study": _check_study,
    "toml sweep-part": _check_sweep_part,
    "toml pyproject": _check_pyproject,
    "sh": _check_commands,
    "sh run": _run_commands,
    "sh not-run": _nothing,
    "console": lambda example: _check_commands(example, prompt=True),
    "text": _nothing,
}


def fence_parser(document):
    """Every fenced block of a page, evaluated by what its fence says (FENCES); an unknown fence fails."""
    lexer = FencedCodeBlockLexer(language=r"[^\n]*")
    for region in lexer(document):
        info = " ".join(region.lexemes["language"].split())
        if info.startswith("{"):  # a MyST directive (toctree), not a code block
            continue
        region.parsed = region.lexemes["source"]
        if info.startswith("python file="):
            region.evaluator = _file_shown(info.removeprefix("python file="))
        else:
            region.evaluator = FENCES.get(info) or _unknown_fence(info)
        yield region


def _unknown_fence(info: str):
    def fail(example):
        raise AssertionError(f"fence {info!r}: say what the block is, one of {', '.join(map(repr, FENCES))}")

    return fail


def documentation_page(path: Path) -> bool:
    """Whether ``path`` is a page whose examples run: README.md, an example plugin's README.md, or a page of docs/
    other than the generated references."""
    rel = Path(path).resolve().relative_to(ROOT)
    if rel == Path("README.md") or (rel.parts[0] == "plugins" and len(rel.parts) == 3 and rel.name == "README.md"):
        return True
    return rel.suffix == ".md" and rel.parts[0] == "docs" and rel.parts[1] not in ("_build", "_generated")


_collect_examples = Sybil(parsers=[fence_parser], patterns=["*.md"], fixtures=["doc_folder"]).pytest()


def pytest_collect_file(file_path, parent):
    """Sybil's collector, for the documentation pages only."""
    if documentation_page(file_path):
        return _collect_examples(file_path, parent)
    return None
