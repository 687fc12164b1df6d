"""The one real installation: the example plugin, pip-installed into a throwaway virtual environment.

Every other plugin test fakes the installed distributions (test_plugins.py).  Here
plugins/granlab-polygon-drum is built and installed by pip, as a user would, into a virtual
environment made in a temporary directory, and a fresh interpreter of that environment
finds it through its entry point, lists it in ``granlab plugins``, runs a scene with it and
passes the plugin's own tests.

Nothing is downloaded and the environment running the suite is left as it was:

- the new environment sees the running environment's packages (granlab's dependencies,
  pip, setuptools, wheel, pytest) through a ``.pth`` file that lists its site-packages
  directories.  ``venv --system-site-packages`` would not do: from inside a virtual
  environment it exposes the base interpreter's packages, not the environment's;
- pip runs with ``--isolated --no-index --no-deps --no-build-isolation``: no configuration
  or environment variables are read, no index is asked, no dependency or build requirement
  is fetched (the build uses the setuptools and wheel of the test extra);
- it builds a copy of the plugin's source, so no ``build/`` or ``*.egg-info`` appears in
  the repository;
- the granlab under test is the tree this suite imports: its root goes first on the
  subprocesses' PYTHONPATH, and they run with ``python -P`` (no working directory on
  sys.path), so the plugin module can only come from the new environment;
- the fixture asserts that the running environment's site-packages directories list the
  same files after the installation as before.
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import venv
from dataclasses import dataclass
from pathlib import Path

import pytest

import granlab

from example_plugin import EXAMPLE, HEXAGON_SCENE, check_hexagon_run

#: the root of the granlab tree under test (the directory holding the package ``granlab``)
ROOT_UNDER_TEST = Path(granlab.__file__).resolve().parent.parent

PIP_OFFLINE = ["--isolated", "--no-index", "--no-deps", "--no-build-isolation", "--disable-pip-version-check",
               "--no-input", "--quiet"]


@dataclass(frozen=True)
class Environment:
    python: Path  # the environment's interpreter
    site_packages: Path  # where pip installed the plugin
    source: Path  # the copy of the plugin's source it was built from
    env: dict  # environment variables for its subprocesses

    def run(self, *args, cwd, timeout=300) -> subprocess.CompletedProcess:
        """``python -P args...`` of this environment; a failure shows its output."""
        done = subprocess.run([str(self.python), "-P", *map(str, args)], cwd=cwd, env=self.env,
                              capture_output=True, text=True, timeout=timeout)
        assert done.returncode == 0, f"{args} exited with {done.returncode}:\n{done.stdout}\n{done.stderr}"
        return done


def _running_site_dirs() -> list[str]:
    """The running interpreter's site-packages directories, in the order it searches them."""
    dirs = list(site.getsitepackages())
    if site.ENABLE_USER_SITE and os.path.isdir(site.getusersitepackages()):
        dirs.append(site.getusersitepackages())
    return [d for d in dirs if os.path.isdir(d)]


def _listing(dirs) -> dict[str, list[str]]:
    return {d: sorted(os.listdir(d)) for d in dirs}


def _subprocess_env() -> dict:
    """The current environment without Python's, pip's and virtualenv's variables; the tree under test first."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "PIP_", "VIRTUAL_ENV"))}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT_UNDER_TEST), *filter(None, [os.environ.get("PYTHONPATH")])])
    env["PYTHONNOUSERSITE"] = "1"  # the user site, if the suite uses one, is listed in the .pth file instead
    return env


class _Builder(venv.EnvBuilder):
    def post_setup(self, context):
        self.context = context


@pytest.fixture(scope="module")
def example_installed(tmp_path_factory) -> Environment:
    """A virtual environment in a temporary directory with plugins/granlab-polygon-drum pip-installed in it."""
    root = tmp_path_factory.mktemp("plugin_install")
    running_dirs = _running_site_dirs()
    before = _listing(running_dirs)

    builder = _Builder(with_pip=False)  # pip comes from the running environment, through the .pth file
    builder.create(root / "venv")
    python = Path(builder.context.env_exe)
    env = _subprocess_env()
    purelib = subprocess.run([str(python), "-P", "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                             env=env, capture_output=True, text=True, check=True).stdout.strip()
    site_packages = Path(purelib)
    (site_packages / "running-environment.pth").write_text("".join(d + "\n" for d in running_dirs))

    source = Path(shutil.copytree(EXAMPLE, root / "granlab-polygon-drum",
                                  ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__")))
    environment = Environment(python, site_packages, source, env)
    environment.run("-m", "pip", "install", *PIP_OFFLINE, source, cwd=root)

    assert _listing(running_dirs) == before, "installing into the throwaway environment changed the running one"
    yield environment
    assert _listing(running_dirs) == before, "a test changed the running environment's site-packages"


#: run in the new environment: where granlab, the plugin's module and its distribution(s) come from
WHERE_FROM = """
import importlib.metadata as m, json, granlab, granlab_polygon_drum
dists = [d for d in m.distributions() if d.metadata["Name"] == "granlab-polygon-drum"
         and any(ep.group == "granlab" for ep in d.entry_points)]
print(json.dumps({"granlab": granlab.__file__, "plugin": granlab_polygon_drum.__file__,
                  "versions": [d.version for d in dists], "installed_at": [str(d.locate_file("")) for d in dists]}))
"""


def test_the_installed_example_is_found_listed_and_runs_a_scene(example_installed, tmp_path):
    environment = example_installed
    found = json.loads(environment.run("-c", WHERE_FROM, cwd=tmp_path).stdout)
    assert Path(found["granlab"]).resolve() == ROOT_UNDER_TEST / "granlab" / "__init__.py"
    assert Path(found["plugin"]).resolve().parent.parent == environment.site_packages.resolve()
    # the first distribution declaring the entry point (the one granlab loads) is the new environment's
    assert found["versions"][0] == "0.1.0"
    assert Path(found["installed_at"][0]).resolve() == environment.site_packages.resolve()

    out = environment.run("-m", "granlab.cli", "plugins", cwd=tmp_path).stdout
    assert "  polygon_drum  [granlab-polygon-drum 0.1.0 (polygon_drum)]  Drum of regular-polygon section" in out
    assert "      sides                integer >= 3                   default 6" in out

    scene = tmp_path / "hexagon.toml"
    scene.write_text(HEXAGON_SCENE)
    environment.run("-m", "granlab.cli", "run", scene, "-o", tmp_path / "hexagon.nc", "-q", cwd=tmp_path)
    check_hexagon_run(tmp_path / "hexagon.nc")


def test_the_installed_examples_own_tests_pass(example_installed):
    done = example_installed.run("-m", "pytest", "-q", "-p", "no:cacheprovider", "tests",
                                 cwd=example_installed.source)
    assert " passed" in done.stdout and "skipped" not in done.stdout and "failed" not in done.stdout, done.stdout
