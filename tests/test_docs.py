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
    from granlab.solvers.newton import NewtonOptions
    import dataclasses

    for field in dataclasses.fields(NewtonOptions):
        assert f"| `{field.name}` |" in text, field.name
