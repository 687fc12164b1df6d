"""The documentation builds with warnings as errors, and its generated pages describe the installed code."""

import subprocess
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_docs_build_without_warnings(tmp_path):
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS),
                           str(tmp_path / "html")], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (tmp_path / "html" / "physics.html").is_file()
    scene = (tmp_path / "html" / "_generated" / "scene.html").read_text()
    # the scene reference is generated from the registry: a solver option shows up without editing a page
    assert "wall_section" in scene and "tol_mass" in scene


def _generated():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        import generated
    finally:
        sys.path.pop(0)
    return generated


def test_scene_reference_lists_every_registered_parameter():
    generated = _generated()
    from granlab.plugins import Registry, build_plugin_manager

    text = generated.scene_reference()
    reg = Registry(build_plugin_manager(entry_points=False))  # the reference lists granlab's own kinds
    for category in ("container", "schedule", "solver"):
        for name in reg.names(category):
            assert f"### `{name}`" in text, name
    from granlab.solvers.reduced.solver import NewtonOptions
    import dataclasses

    for field in dataclasses.fields(NewtonOptions):
        assert f"| `{field.name}` |" in text, field.name
    from granlab.scene import ROTATION_COMMON

    for key in ROTATION_COMMON:  # the keys every schedule has, until among them
        assert key == "kind" or f"| `{key}` |" in text, key


README = DOCS.parent / "README.md"


def test_readme_links_point_at_files_that_exist():
    """The README is a front door into docs/: a page moved or renamed there must not leave it pointing at nothing."""
    import re

    text = README.read_text()
    targets = {m.split("#")[0] for m in re.findall(r"\]\(([^)\s]+)\)", text) if "://" not in m}
    assert any(t.startswith("docs/") for t in targets)
    missing = sorted(t for t in targets if not (README.parent / t).exists())
    assert missing == [], missing


def test_readme_shows_the_commands_the_suite_and_ci_run():
    """The README's first command is the one tests/test_run.py runs (slow), and its test command is .ci/run's."""
    text = README.read_text()
    first = next(line.strip() for line in text.splitlines() if line.startswith("granlab run "))
    assert first == ("granlab run pyramid_diag --set grid.n=12 --set rotation.steps_per_revolution=24 "
                     "--set rotation.revolutions=3 -o pyramid_diag.nc")
    assert "\n```sh not-run\npython -m pytest\n```\n" in text
    ci = (DOCS.parent / ".ci" / "run").read_text()
    assert '-m pytest "$@"' in ci


def documentation_pages() -> list[Path]:
    """The pages whose examples the suite runs (the rule of the root conftest.py, which collects them)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("granlab_doc_examples", DOCS.parent / "conftest.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    pages = [README, *sorted(DOCS.rglob("*.md")), *sorted((DOCS.parent / "plugins").glob("*/README.md"))]
    return [p for p in pages if module.documentation_page(p)]


def test_every_code_block_of_the_docs_is_fenced():
    """An indented code block has no fence to say what it is, so Sybil would skip it silently: there is none."""
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark")
    pages = documentation_pages()
    assert README in pages and DOCS / "guide" / "plugins.md" in pages and len(pages) > 15
    assert DOCS.parent / "plugins" / "granlab-example-kinds" / "README.md" in pages
    indented = [f"{p.relative_to(DOCS.parent)}:{t.map[0] + 1}" for p in pages for t in md.parse(p.read_text())
                if t.type == "code_block"]
    assert indented == [], indented


def test_an_unknown_fence_and_a_failing_example_fail(tmp_path):
    """The machinery fails what it should: an unknown fence, a python block that raises, a bad scene part, a command
    granlab's parser rejects, a block that is not the file it shows, a command that runs and fails; a ``not-run``
    block and a good one pass."""
    import subprocess

    page = tmp_path / "docs" / "page.md"
    page.parent.mkdir()
    page.write_text("```python\nx = 1\n```\n\n```yaml\na: 1\n```\n\n```python\nassert x == 2\n```\n\n"
                    "```toml scene-part\n[grid]\nn = -1\n```\n\n```sh\ngranlab run --no-such-option\n```\n\n"
                    "```python not-run\nraise SystemExit\n```\n\n```python file=shown.py\ny = 1\n```\n\n"
                    "```sh run\ngranlab run no_such_scene\n```\n")
    (tmp_path / "shown.py").write_text("y = 2\n")  # the block is not the file it says it shows
    (tmp_path / "conftest.py").write_text((DOCS.parent / "conftest.py").read_text().replace(
        "ROOT = Path(__file__).resolve().parent", f"ROOT = Path({str(tmp_path)!r})").replace(
        'fixtures=["doc_folder"]', "fixtures=[]"))
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(tmp_path),
                           str(page)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert "6 failed, 2 passed" in done.stdout, done.stdout[-3000:]
    for line in (":5,", ":9,", ":13,", ":18,", ":26,", ":30,"):
        assert f"FAILED docs/page.md::line{line}" in done.stdout, (line, done.stdout[-3000:])


def test_the_committed_references_are_the_generated_ones():
    """docs/_generated/ is committed so that a clone reads the references without Sphinx; it must match the code."""
    generated = _generated()
    assert generated.stale_pages(DOCS / "_generated") == []
    for name, text in generated.pages().items():
        committed = DOCS / "_generated" / name
        assert committed.is_file(), f"docs/_generated/{name} is not there: run python docs/_ext/generated.py"
        assert committed.read_text(encoding="utf-8") == text, (
            f"docs/_generated/{name} is stale: run python docs/_ext/generated.py and commit it")


def test_every_module_of_the_api_reference_is_said_public_or_internal():
    generated = _generated()
    assert generated.PUBLIC_MODULES <= set(generated.API_MODULES)
    text = (DOCS / "_generated" / "api.md").read_text(encoding="utf-8")
    for name in generated.API_MODULES:
        status = "public" if name in generated.PUBLIC_MODULES else "internal"
        assert f"## `{name}` ({status})" in text, name
    developer = (DOCS / "developer.md").read_text()
    for name in sorted(generated.PUBLIC_MODULES):  # the developer guide's statement names every public module
        assert f"`{name}`" in developer, name


def test_a_stale_reference_fails_the_build_and_is_left_as_it_is(tmp_path):
    """The build warns about a stale generated page (an error with -W) and does not rewrite it."""
    import shutil

    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs, ignore=shutil.ignore_patterns("_build"))
    stale = docs / "_generated" / "api.md"
    stale.write_text(stale.read_text() + "\nan edit by hand\n")
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "-q", "-b", "dummy", str(docs), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode != 0 and "_generated/api.md is stale: run python docs/_ext/generated.py" in done.stderr
    assert stale.read_text().endswith("an edit by hand\n")
