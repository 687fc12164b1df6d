"""Shared fixtures: a tiny scene that runs in well under a second once numba has compiled."""

from __future__ import annotations

import contextlib
import io
import textwrap

import pytest

#: a drum spun about its own axis: 8 cells across, 12 steps a revolution, half a revolution
TINY_SCENE_TOML = textwrap.dedent(
    """\
    [container]
    kind = "cylinder"
    radius = 0.5
    length = 0.5

    [material]
    gamma = 0.7
    fill = 0.5

    [rotation]
    kind = "fixed_axis"
    axis = [0.0, 1.0, 0.0]
    revolutions = 0.5
    steps_per_revolution = 12

    [grid]
    n = 8

    [solver]
    kind = "alg2"

    [output]
    every = 4
    """
)

TINY_SCENE = {
    "container": {"kind": "cylinder", "radius": 0.5, "length": 0.5},
    "material": {"gamma": 0.7, "fill": 0.5},
    "rotation": {"kind": "fixed_axis", "axis": [0.0, 1.0, 0.0], "revolutions": 0.5, "steps_per_revolution": 12},
    "grid": {"n": 8},
    "solver": {"kind": "alg2"},
    "output": {"every": 4},
}


@pytest.fixture
def tiny_scene_dict():
    """A fresh copy of the tiny scene as a dict."""
    return {k: dict(v) for k, v in TINY_SCENE.items()}


@pytest.fixture
def tiny_scene_file(tmp_path):
    """The tiny scene written to ``tmp_path/tiny.toml``."""
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_SCENE_TOML)
    return path


def run_cli(argv):
    """``granlab.cli.main(argv)`` with its stdout and stderr captured: (status, stdout, stderr)."""
    from granlab import cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(argv)
    return status, out.getvalue(), err.getvalue()


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """The tiny scene run once through ``granlab run`` (progress bar on): (dataset path, scene path, status, stdout, stderr)."""
    folder = tmp_path_factory.mktemp("tiny_run")
    scene_path = folder / "tiny.toml"
    scene_path.write_text(TINY_SCENE_TOML)
    out = folder / "tiny_out.nc"
    status, stdout, stderr = run_cli(["run", str(scene_path), "--progress", "always", "-o", str(out)])
    return out, scene_path, status, stdout, stderr
