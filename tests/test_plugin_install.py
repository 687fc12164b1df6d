"""The one real installation: the example plugins, pip-installed into a throwaway virtual environment.

Every other plugin test fakes the installed distributions (test_plugins.py).  Here
plugins/granlab-polygon-drum (a container) and plugins/granlab-example-kinds (a schedule,
a solver, a species pattern and a report) are built and installed by pip, as a user
would, into a virtual environment made in a temporary directory, and a fresh interpreter
of that environment finds them through their entry points, lists them in ``granlab
plugins`` (exit status 0: nothing failed to load), runs a scene with them and passes each
plugin's own tests, which call granlab's checker for each kind (``granlab.testing``).

Nothing is downloaded and the environment running the suite is left as it was:

- the new environment sees the running environment's packages (granlab's dependencies,
  pip, setuptools, wheel, pytest) through a ``.pth`` file that lists its site-packages
  directories.  ``venv --system-site-packages`` would not do: from inside a virtual
  environment it exposes the base interpreter's packages, not the environment's;
- pip runs with ``--isolated --no-index --no-deps --no-build-isolation``: no configuration
  or environment variables are read, no index is asked, no dependency or build requirement
  is fetched (the build uses the setuptools and wheel of the test extra);
- it builds a copy of each plugin's source, so no ``build/`` or ``*.egg-info`` appears in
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

#: every example plugin package: (folder under plugins/, its module)
EXAMPLES = {EXAMPLE.name: "granlab_polygon_drum", "granlab-example-kinds": "granlab_example_kinds"}

#: the root of the granlab tree under test (the directory holding the package ``granlab``)
ROOT_UNDER_TEST = Path(granlab.__file__).resolve().parent.parent

PIP_OFFLINE = ["--isolated", "--no-index", "--no-deps", "--no-build-isolation", "--disable-pip-version-check",
               "--no-input", "--quiet"]


@dataclass(frozen=True)
class Environment:
    python: Path  # the environment's interpreter
    site_packages: Path  # where pip installed the plugin
    sources: dict  # the copies of the plugins' sources they were built from, by folder name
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
    """A virtual environment in a temporary directory with the example plugins (EXAMPLES) pip-installed in it."""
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

    sources = {name: Path(shutil.copytree(EXAMPLE.parent / name, root / name,
                                          ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__")))
               for name in EXAMPLES}
    environment = Environment(python, site_packages, sources, env)
    environment.run("-m", "pip", "install", *PIP_OFFLINE, *sources.values(), cwd=root)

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

    out = environment.run("-m", "granlab.cli", "--strict-plugins", "plugins", cwd=tmp_path).stdout  # exit status 0
    assert "  polygon_drum  [granlab-polygon-drum 0.1.0 (polygon_drum)]  Drum of regular-polygon section" in out
    assert "      sides                integer >= 3                   default 6" in out
    for kind in ("rocking", "pour", "stripes", "inclinations"):
        assert f"  {kind}  [granlab-example-kinds 0.1.0 (example_kinds)]  " in out, kind

    scene = tmp_path / "hexagon.toml"
    scene.write_text(HEXAGON_SCENE)
    environment.run("-m", "granlab.cli", "run", scene, "-o", tmp_path / "hexagon.nc", "-q", cwd=tmp_path)
    check_hexagon_run(tmp_path / "hexagon.nc")


@pytest.mark.parametrize("example", sorted(EXAMPLES))
def test_the_installed_examples_own_tests_pass(example_installed, example):
    done = example_installed.run("-m", "pytest", "-q", "-p", "no:cacheprovider", "tests",
                                 cwd=example_installed.sources[example])
    assert " passed" in done.stdout and "skipped" not in done.stdout and "failed" not in done.stdout, done.stdout


def test_a_plugin_that_fails_to_load_fails_granlab_plugins(example_installed, tmp_path):
    """The issue's case, installed for real: a plugin whose import fails makes ``granlab plugins`` exit 1 naming it."""
    broken = tmp_path / "granlab-broken"
    (broken / "granlab_broken").mkdir(parents=True)
    (broken / "granlab_broken" / "__init__.py").write_text("from granlab.plugins import ContainerKind, parameter\n")
    (broken / "pyproject.toml").write_text(
        '[build-system]\nrequires = ["setuptools>=64"]\nbuild-backend = "setuptools.build_meta"\n'
        '[project]\nname = "granlab-broken"\nversion = "0.1.0"\n'
        '[project.entry-points.granlab]\nbroken = "granlab_broken"\n[tool.setuptools]\npackages = ["granlab_broken"]\n')
    environment = example_installed
    environment.run("-m", "pip", "install", *PIP_OFFLINE, broken, cwd=tmp_path)
    try:
        command = [str(environment.python), "-P", "-m", "granlab.cli", "plugins"]
        done = subprocess.run(command, cwd=tmp_path, env=environment.env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 1 and "  polygon_drum  [granlab-polygon-drum" in done.stdout, done.stderr
        assert done.stderr.splitlines()[-1].startswith(
            "granlab: error: granlab plugin 'broken' from granlab-broken 0.1.0 failed to load (ImportError: cannot "
            "import name 'parameter' from 'granlab.plugins'"), done.stderr
        strict = subprocess.run([*command[:-1], "--strict-plugins", "store", "ls", str(tmp_path)], cwd=tmp_path,
                                env=environment.env, capture_output=True, text=True, timeout=300)
        assert strict.returncode == 1 and "granlab plugin 'broken'" in strict.stderr, strict.stderr
    finally:
        environment.run("-m", "pip", "uninstall", "--yes", "--quiet", "granlab-broken", cwd=tmp_path)
