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


def test_scene_reference_lists_every_registered_parameter():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        import generated
    finally:
        sys.path.pop(0)
    from granlab.plugins import registry

    text = generated.scene_reference()
    reg = registry()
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
    first = next(line.strip() for line in text.splitlines() if line.startswith("    granlab run "))
    assert first == ("granlab run pyramid_diag --set grid.n=12 --set rotation.steps_per_revolution=24 "
                     "--set rotation.revolutions=3 -o pyramid_diag.nc")
    assert "\n    python -m pytest\n" in text
    ci = (DOCS.parent / ".ci" / "run").read_text()
    assert '-m pytest "$@"' in ci
