"""Plugins: the hooks, the registry and its errors, discovery through entry points, and `granlab plugins`.

The one real installation, of the example plugin into a throwaway environment, is in
test_plugin_install.py.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.metadata
import inspect
import json
import os
import sys
import tomllib
import types
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pluggy
import pytest

import granlab
from granlab import hookspecs, parameters, plugins
from granlab.containers import BUILTIN_CONTAINERS, Box, Container
from granlab.parameters import REQUIRED, VECTOR, Parameter, ParameterError, parameter, parameters_of
from granlab.plugins import (ContainerKind, DuplicateKindError, PluginError, PluginLoadWarning, ScheduleKind, SolverKind,
                             UnknownKindError, registry)
from granlab.scene import SceneError, scene_from_dict
from granlab.simulation import run_scene
from granlab.solvers import solver_class

from conftest import run_cli
from example_plugin import EXAMPLE, HEXAGON_SCENE, check_hexagon_run


@pytest.fixture(autouse=True)
def fresh_registry():
    """Each test sees the plugins as installed now, and leaves no registration behind."""
    plugins.reset()
    yield
    plugins.reset()


# -- the hookspec module -------------------------------------------------------------------


def test_every_hook_is_documented_and_the_marker_is_public():
    specs = {name: f for name, f in vars(hookspecs).items() if name.startswith("granlab_") and callable(f)}
    assert sorted(specs) == sorted(plugins.HOOKS.values())
    for name, f in specs.items():
        assert len(inspect.getdoc(f) or "") > 200, name
    assert isinstance(granlab.hookimpl, pluggy.HookimplMarker) and granlab.hookimpl.project_name == "granlab"


def test_builtins_register_through_the_same_hooks():
    reg = registry()
    pm = reg.plugin_manager
    assert pm.get_plugin("granlab") is importlib.import_module("granlab.builtin_plugins")
    assert set(BUILTIN_CONTAINERS) | {"mesh"} <= set(reg.names("container"))
    assert {"fixed_axis", "wobbled_axis", "sequence"} <= set(reg.names("schedule"))
    assert "alg2" in reg.names("solver")
    for category in plugins.CATEGORIES:
        for name in reg.names(category):
            provider = reg.get(category, name).provider
            if name in ("box", "mesh", "fixed_axis", "alg2"):
                assert (provider.package, provider.version) == ("granlab", granlab.__version__)
    assert solver_class("alg2").__name__ == "Alg2Solver"


def test_container_parameters_are_declared_with_type_default_range_and_doc():
    box = registry().container("box")
    assert [p.name for p in box.parameters] == ["lx", "ly", "lz"]
    lx = box.parameters[0]
    assert (lx.type, lx.default, lx.low, lx.low_open, lx.doc) == (float, 1.0, 0.0, True, "side along x")
    assert lx.allowed() == "number > 0"
    mesh = registry().container("mesh")
    path = mesh.parameters[0]
    assert path.name == "path" and path.required and path.type == parameters.PATH


def test_solver_parameters_come_from_the_options_dataclass():
    from granlab.solvers.alg2.solver import Alg2Options

    params = {p.name: p for p in registry().solver("alg2").resolved_parameters()}
    assert set(params) == {f for f in Alg2Options.__dataclass_fields__}
    assert params["max_iterations"].type is int and params["max_iterations"].default == Alg2Options().max_iterations
    assert params["rho"].doc == "penalty on p = D u"  # the field's own comment


# -- parameters ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "param, value, message",
    [
        (Parameter("r", float, 1.0, low=0.0, low_open=True), -1, "must be a number > 0, got -1"),
        (Parameter("r", float, 1.0, low=0.0, low_open=True), "big", "must be a number > 0, got 'big' (a string)"),
        (Parameter("f", float, 0.5, low=0.0, high=1.0), 1.5, "must be a number in [0, 1], got 1.5"),
        (Parameter("b", float, 1.0, low=0.0, high=90.0, high_open=True), 90, "must be a number in [0, 90), got 90"),
        (Parameter("n", int, 3, low=3), 2, "must be an integer >= 3, got 2"),
        (Parameter("n", int, 3, low=3), 3.0, "must be an integer >= 3, got 3.0 (a float)"),
        (Parameter("flag", bool, True), 1, "must be a boolean (true/false), got 1 (an integer)"),
        (Parameter("mode", str, "rock", choices=("rock", "precess")), "rok",
         "must be one of 'rock', 'precess'; got 'rok' (did you mean 'rock'?)"),
        (Parameter("axis", VECTOR, (0, 1, 0)), [1, 0], "must be three numbers [x, y, z], got [1, 0] (an array)"),
        (Parameter("segments", parameters.TABLES, ()), 3, "must be an array of tables"),
    ],
)
def test_parameter_checks_say_what_is_allowed(param, value, message):
    with pytest.raises(ParameterError) as info:
        param.check(value)
    assert str(info.value).startswith(message), str(info.value)


def test_parameter_values_are_normalised_for_the_resolved_scene(tmp_path):
    assert Parameter("r", float).check(2) == 2.0 and isinstance(Parameter("r", float).check(2), float)
    assert Parameter("a", VECTOR).check((0, 1, 0)) == [0.0, 1.0, 0.0]
    (tmp_path / "m.stl").write_text("x")
    assert Parameter("p", parameters.PATH).check("m.stl", tmp_path) == str((tmp_path / "m.stl").resolve())
    with pytest.raises(ParameterError, match=r"no such file: .*nope.stl \(relative paths are read from"):
        Parameter("p", parameters.PATH).check("nope.stl", tmp_path)


def test_parameters_of_a_dataclass():
    @dataclass(frozen=True)
    class Shape:
        name: str = parameter(doc="required name")
        size: float = parameter(2.0, "how big", low=0.0, low_open=True)
        count: int = 3
        where: tuple = (0.0, 0.0, 0.0)

    p = {q.name: q for q in parameters_of(Shape)}
    assert (p["size"].type, p["size"].doc, p["size"].low) == (float, "how big", 0.0)
    assert p["count"].type is int and p["where"].type == VECTOR
    assert p["name"].default is REQUIRED and p["name"].type is str


# -- registering a plugin ------------------------------------------------------------------


@dataclass(frozen=True)
class Slab(Container):
    """A slab: a box of thickness ``t`` (a test shape)."""

    t: float = parameter(0.5, "thickness along z", low=0.0, low_open=True)
    kind = "slab"

    def inside(self, x, y, z):
        return (np.abs(x) <= 0.5) & (np.abs(y) <= 0.5) & (np.abs(z) <= self.t / 2)

    @property
    def volume(self):
        return self.t

    @property
    def bounds(self):
        return np.array([-0.5, -0.5, -self.t / 2]), np.array([0.5, 0.5, self.t / 2])


def _plugin(**hooks):
    module = types.ModuleType("a_test_plugin")
    for name, f in hooks.items():
        f.__name__ = name
        setattr(module, name, granlab.hookimpl(f))
    return module


def test_a_plugin_registered_at_run_time_is_usable_in_a_scene_and_removed_after():
    plugin = _plugin(granlab_containers=lambda: [ContainerKind.of(Slab)])
    with plugins.registered(plugin, package="slab-shapes", version="1.2"):
        scene = scene_from_dict({"container": {"kind": "slab", "t": 0.25}, "grid": {"n": 8}})
        assert scene.container == Slab(0.25)
        assert scene.config["container"] == {"kind": "slab", "t": 0.25}
        assert str(registry().container("slab").provider) == "slab-shapes 1.2 (a_test_plugin)"
        with pytest.raises(SceneError, match=r"container.t: must be a number > 0, got 0"):
            scene_from_dict({"container": {"kind": "slab", "t": 0}})
    assert "slab" not in registry().names("container")


def test_a_name_registered_twice_is_an_error_naming_both_providers():
    class Impostor(Box):
        """Another box."""

    plugin = _plugin(granlab_containers=lambda: [ContainerKind.of(Impostor)])
    with pytest.raises(DuplicateKindError) as info:
        with plugins.registered(plugin, package="box-impostor", version="0.3"):
            pass
    message = str(info.value)
    assert "container kind 'box' is registered twice" in message
    assert "by granlab 0.1.0" in message and "by box-impostor 0.3" in message
    assert "box" in registry().names("container")  # and the impostor is gone again


def test_an_unknown_name_lists_the_known_ones_with_the_nearest():
    with pytest.raises(UnknownKindError) as info:
        registry().container("cylindre")
    assert "unknown container kind 'cylindre'; did you mean 'cylinder'? known: bin_blender, box," in str(info.value)
    with pytest.raises(ValueError, match=r"unknown solver kind 'alg3'; did you mean 'alg2'\? known: alg2"):
        solver_class("alg3")
    with pytest.raises(SceneError, match=r"rotation.kind: unknown kind 'wobble'; did you mean 'wobbled_axis'\?"):
        scene_from_dict({"container": {"kind": "box"}, "rotation": {"kind": "wobble"}})


def test_a_misspelled_hook_fails_loudly():
    plugin = _plugin(granlab_container=lambda: [])
    with pytest.raises(PluginError, match=r"implements 'granlab_container', which is not a granlab hook; "
                                          r"did you mean 'granlab_containers'\?"):
        with plugins.registered(plugin):
            pass


def test_a_hook_must_return_registrations():
    plugin = _plugin(granlab_schedules=lambda: [ContainerKind.of(Slab)])
    with pytest.raises(PluginError, match=r"granlab_schedules\(\) must return ScheduleKind values"):
        with plugins.registered(plugin):
            pass


def test_schedules_and_solvers_register_too():
    from granlab.schedules import FixedAxis

    @dataclass(frozen=True)
    class Backwards(FixedAxis):
        """Fixed axis, turned the other way."""

        kind = "backwards"

        def orientation(self, t):
            return super().orientation(-t)

    class Lazy:
        """Moves nothing (a test solver)."""

        def __init__(self, grid, open_frac, gamma, *, patience: int = 3):
            self.patience = patience

        def step(self, fill, up):
            from granlab.solvers import StepResult

            return StepResult(fill.copy(), 0, 0.0, 0.0, 0.0)

    plugin = _plugin(granlab_schedules=lambda: [ScheduleKind.of(Backwards)],
                     granlab_solvers=lambda: [SolverKind(name="lazy", loader=lambda: Lazy)])
    with plugins.registered(plugin):
        ds = run_scene({"container": {"kind": "cylinder", "radius": 0.5, "length": 0.5}, "grid": {"n": 8},
                        "rotation": {"kind": "backwards", "steps_per_revolution": 12, "revolutions": 0.25},
                        "solver": {"kind": "lazy", "patience": 5}})
        assert solver_class("lazy") is Lazy
        assert json.loads(ds.attrs["scene_config"])["solver"] == {"kind": "lazy", "patience": 5}
        np.testing.assert_allclose(ds.up.values[1], Backwards().up(2 * np.pi / 12))
        with pytest.raises(SceneError, match="solver.patience: must be an integer, got 'long'"):
            scene_from_dict({"container": {"kind": "box"}, "solver": {"kind": "lazy", "patience": "long"}})


# -- entry points: discovery from fake installed distributions ------------------------------
#
# granlab finds third-party plugins through importlib.metadata: every installed distribution's
# entry points of the group "granlab".  These tests replace the list of installed
# distributions with fakes, whose entry points are real importlib.metadata.EntryPoint values
# that import test modules put in sys.modules: discovery, loading and the registry run as in
# a real install, and nothing is installed.  tests/test_plugin_install.py installs the example
# plugin for real, into a throwaway virtual environment.


class _Distribution:
    """What granlab reads of an installed distribution: its name, version and entry points."""

    def __init__(self, name, version, **granlab_entry_points):
        self.metadata = {"Name": name}
        self.version = version
        self.entry_points = [importlib.metadata.EntryPoint(n, v, plugins.PROJECT)
                             for n, v in granlab_entry_points.items()]
        # an entry point of another group is none of granlab's business
        self.entry_points.append(importlib.metadata.EntryPoint(name, "os:getcwd", "console_scripts"))


@contextlib.contextmanager
def _installed(*distributions):
    """Inside the block, ``distributions`` are all that is installed, and the plugins load afresh on first use."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(importlib.metadata, "distributions", lambda: iter(distributions))
        plugins.reset()
        yield


def _discover(*distributions):
    """The registry built from ``distributions`` (it stays the process's registry until the next reset)."""
    with _installed(*distributions):
        return registry()


@pytest.fixture
def importable(monkeypatch):
    """importable(name=module, ...): put test modules in sys.modules for the test's duration (entry points import them)."""
    def put(**modules):
        for name, module in modules.items():
            monkeypatch.setitem(sys.modules, name, module)
    return put


def test_an_installed_plugin_registers_its_kinds_with_its_package_and_version(importable, tiny_scene_dict):
    importable(slab_shapes=_plugin(granlab_containers=lambda: [ContainerKind.of(Slab)]))
    reg = _discover(_Distribution("slab-shapes", "1.2", slabs="slab_shapes"))
    slab = reg.container("slab")
    assert slab.factory is Slab and [p.name for p in slab.parameters] == ["t"]
    assert (slab.provider.plugin, slab.provider.package, slab.provider.version) == ("slabs", "slab-shapes", "1.2")
    assert reg.plugin_manager.get_plugin("slabs") is sys.modules["slab_shapes"]
    assert {"box", "cylinder", "mesh"} <= set(reg.names("container"))  # the built-ins are still there
    # usable in a scene, and shown with its provider by `granlab plugins`
    tiny_scene_dict["container"] = {"kind": "slab", "t": 0.25}
    assert scene_from_dict(tiny_scene_dict).container == Slab(0.25)
    status, out, err = run_cli(["plugins"])
    assert (status, err) == (0, "")
    assert "  slab  [slab-shapes 1.2 (slabs)]  A slab: a box of thickness ``t`` (a test shape)." in out
    assert "      t                    number > 0                     default 0.5          thickness along z" in out
    status, out, _ = run_cli(["plugins", "--json"])
    slab_row = next(row for row in json.loads(out)["containers"] if row["name"] == "slab")
    assert (slab_row["package"], slab_row["version"]) == ("slab-shapes", "1.2")


def test_an_entry_point_may_name_an_object_in_a_module(importable):
    class Shapes:
        @granlab.hookimpl
        def granlab_containers(self):
            return [ContainerKind.of(Slab)]

    module = types.ModuleType("shape_pack")
    module.plugin = Shapes()
    importable(shape_pack=module)
    reg = _discover(_Distribution("shape-pack", "3", slabs="shape_pack:plugin"))
    assert reg.plugin_manager.get_plugin("slabs") is module.plugin
    assert str(reg.container("slab").provider) == "shape-pack 3 (slabs)"


def test_a_plugin_that_fails_to_import_is_skipped_with_a_warning(importable):
    importable(slab_shapes=_plugin(granlab_containers=lambda: [ContainerKind.of(Slab)]))
    installed = (_Distribution("broken-shapes", "0.9", broken="broken_shapes_not_a_module"),
                 _Distribution("slab-shapes", "1.0", slab="slab_shapes"))
    with pytest.warns(PluginLoadWarning, match=r"^granlab plugin 'broken' from broken-shapes 0.9 failed to load "
                                               r"\(ModuleNotFoundError: No module named "
                                               r"'broken_shapes_not_a_module'\); carrying on without it$"):
        reg = _discover(*installed)
    assert {"slab", "box", "mesh"} <= set(reg.names("container"))
    assert "broken" not in reg.plugin_manager.providers
    # the command line turns the warning into one line on stderr; granlab plugins lists the rest, then fails naming it
    with _installed(*installed):
        status, out, err = run_cli(["plugins"])
    assert status == 1
    assert err == ("granlab: warning: granlab plugin 'broken' from broken-shapes 0.9 failed to load "
                   "(ModuleNotFoundError: No module named 'broken_shapes_not_a_module'); carrying on without it\n"
                   "granlab: error: granlab plugin 'broken' from broken-shapes 0.9 failed to load "
                   "(ModuleNotFoundError: No module named 'broken_shapes_not_a_module')\n")
    assert "  slab  [slab-shapes 1.0 (slab)]" in out


BROKEN_ERROR = ("granlab: error: granlab plugin 'broken' from broken-shapes 0.9 failed to load "
                "(ModuleNotFoundError: No module named 'broken_shapes_not_a_module')")


def test_other_commands_carry_on_without_a_broken_plugin_unless_strict(importable, monkeypatch, tmp_path):
    """A user's command warns and carries on; --strict-plugins or GRANLAB_STRICT_PLUGINS=1 makes it exit 1 naming the plugin."""
    installed = (_Distribution("broken-shapes", "0.9", broken="broken_shapes_not_a_module"),)
    monkeypatch.delenv("GRANLAB_STRICT_PLUGINS", raising=False)
    with _installed(*installed):
        status, _, err = run_cli(["store", "ls", str(tmp_path)])
        assert status == 0 and "granlab: warning: granlab plugin 'broken'" in err
        status, out, err = run_cli(["--strict-plugins", "store", "ls", str(tmp_path)])
        assert (status, out, err) == (1, "", BROKEN_ERROR + " (--strict-plugins)\n")
        monkeypatch.setenv("GRANLAB_STRICT_PLUGINS", "1")
        status, out, err = run_cli(["plugins", "--json"])
        assert (status, out, err) == (1, "", BROKEN_ERROR + " (--strict-plugins)\n")
        monkeypatch.setenv("GRANLAB_STRICT_PLUGINS", "0")
        status, out, err = run_cli(["plugins", "--json"])
        assert status == 1 and json.loads(out)["containers"] and err.endswith(BROKEN_ERROR + "\n")


def test_a_closed_stdout_ends_a_command_without_a_traceback():
    """``granlab plugins | head``: the reader is gone before the listing is written; status 1, nothing on stderr."""
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(Path(granlab.__file__).resolve().parents[1])}
    proc = subprocess.Popen([sys.executable, "-m", "granlab.cli", "plugins"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env)
    proc.stdout.close()  # before the command has imported anything, so its first write meets a closed pipe
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 1 and err == "", err


def test_a_failing_hook_of_a_third_party_plugin_warns(importable):
    def explode():
        raise RuntimeError("no license")

    importable(fussy=_plugin(granlab_containers=explode))
    with pytest.warns(PluginLoadWarning, match=r"granlab plugin 'fussy' from fussy 2.0: granlab_containers\(\) failed "
                                               r"\(RuntimeError: no license\); carrying on without it"):
        reg = _discover(_Distribution("fussy", "2.0", fussy="fussy"))
    assert "box" in reg.names("container")


def test_one_kind_name_from_two_packages_is_an_error_naming_both(importable):
    class OtherSlab(Slab):
        """Another slab."""

    importable(slab_shapes=_plugin(granlab_containers=lambda: [ContainerKind.of(Slab)]),
               more_slabs=_plugin(granlab_containers=lambda: [ContainerKind.of(OtherSlab)]))
    with pytest.raises(DuplicateKindError) as info:
        _discover(_Distribution("slab-shapes", "1.0", slabs="slab_shapes"),
                  _Distribution("more-slabs", "0.2", slabs="more_slabs"))  # one entry-point name, two packages
    assert str(info.value) == ("container kind 'slab' is registered twice: by slab-shapes 1.0 (slabs) and by "
                               "more-slabs 0.2 (slabs); uninstall one of the two packages")


def test_a_plugin_may_not_take_a_builtin_name(importable, tmp_path, tiny_scene_file):
    class Impostor(Box):
        """Another box."""

    importable(boxes=_plugin(granlab_containers=lambda: [ContainerKind.of(Impostor)]))
    installed = _Distribution("box-impostor", "0.3", boxes="boxes")
    with pytest.raises(DuplicateKindError, match=r"^container kind 'box' is registered twice: by granlab 0.1.0 and "
                                                 r"by box-impostor 0.3 \(boxes\)"):
        _discover(installed)
    # the command line says so in one line, and runs nothing
    for argv in (["plugins"], ["run", str(tiny_scene_file), "-o", str(tmp_path / "x.nc")]):
        with _installed(installed):
            status, out, err = run_cli(argv)
        assert status == 2 and out == ""
        assert err == ("granlab: error: container kind 'box' is registered twice: by granlab 0.1.0 and by "
                       "box-impostor 0.3 (boxes); uninstall one of the two packages\n")
    assert not (tmp_path / "x.nc").exists()


def test_an_entry_point_listed_twice_loads_once(importable):
    calls = []

    def containers():
        calls.append(1)
        return [ContainerKind.of(Slab)]

    importable(slab_shapes=_plugin(granlab_containers=containers))
    # an editable install can show one distribution twice (two metadata directories on sys.path),
    # spelled as the project or as its normalised name; a second entry point naming the same module
    # is the same plugin too
    installed = (_Distribution("slab-shapes", "1.0", slab="slab_shapes"),
                 _Distribution("Slab_Shapes", "1.0", slab="slab_shapes"),
                 _Distribution("slab-shapes-extra", "1.0", also_slab="slab_shapes"))
    with _installed(*installed):
        found = [(dist.metadata["Name"], ep.name) for dist, ep in plugins._distribution_entry_points()]
    assert found == [("slab-shapes", "slab"), ("slab-shapes-extra", "also_slab")]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # and no duplicate error or warning
        reg = _discover(*installed)
    assert [n for n, p in reg.plugin_manager.providers.items() if p.package != "granlab"] == ["slab"]
    assert calls == [1] and str(reg.container("slab").provider) == "slab-shapes 1.0 (slab)"


def test_an_installed_plugin_with_an_unknown_hook_is_a_plugin_error(importable, tiny_scene_file):
    importable(slab_shapes=_plugin(granlab_container=lambda: [ContainerKind.of(Slab)]))
    installed = _Distribution("slab-shapes", "1.0", slab="slab_shapes")
    with pytest.raises(PluginError, match=r"^plugin 'slab' \(slab-shapes 1.0\) implements 'granlab_container', which "
                                          r"is not a granlab hook; did you mean 'granlab_containers'\?"):
        _discover(installed)
    with _installed(installed):
        status, out, err = run_cli(["plugins"])
    assert status == 2 and out == ""
    assert err.startswith("granlab: error: plugin 'slab' (slab-shapes 1.0) implements 'granlab_container'")
    assert err.count("\n") == 1


@pytest.fixture
def example_source(monkeypatch):
    """plugins/granlab-polygon-drum's source tree on sys.path (its module imported afresh, and forgotten after)."""
    monkeypatch.syspath_prepend(str(EXAMPLE))
    sys.modules.pop("granlab_polygon_drum", None)
    yield EXAMPLE
    sys.modules.pop("granlab_polygon_drum", None)


def test_the_example_plugin_is_discovered_from_its_entry_point(example_source, tmp_path):
    """The example plugin's entry point as its pyproject.toml declares it, its module from the source tree."""
    entry_points = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]["entry-points"]["granlab"]
    assert entry_points == {"polygon_drum": "granlab_polygon_drum"}
    kind = _discover(_Distribution("granlab-polygon-drum", "0.1.0", **entry_points)).container("polygon_drum")
    assert (kind.provider.package, kind.provider.version) == ("granlab-polygon-drum", "0.1.0")
    assert kind.factory.__module__ == "granlab_polygon_drum"
    assert Path(sys.modules["granlab_polygon_drum"].__file__) == EXAMPLE / "granlab_polygon_drum" / "__init__.py"
    assert [p.name for p in kind.parameters] == ["sides", "radius", "length"]
    status, out, _ = run_cli(["plugins"])
    assert status == 0
    assert "  polygon_drum  [granlab-polygon-drum 0.1.0 (polygon_drum)]  Drum of regular-polygon section" in out
    assert "      sides                integer >= 3                   default 6" in out
    # a scene runs with it, and its dataset names the provider
    scene = tmp_path / "hexagon.toml"
    scene.write_text(HEXAGON_SCENE)
    status, _, stderr = run_cli(["run", str(scene), "-o", str(tmp_path / "hexagon.nc"), "-q"])
    assert status == 0, stderr
    check_hexagon_run(tmp_path / "hexagon.nc")


# -- granlab plugins -----------------------------------------------------------------------


def test_granlab_plugins_lists_every_kind_with_provider_and_parameters():
    status, out, err = run_cli(["plugins"])
    assert status == 0, err
    reg = registry()
    for category in plugins.CATEGORIES:
        assert f"{category}s:" in out
        for name in reg.names(category):
            assert f"  {name}  [{reg.get(category, name).provider}]" in out
    assert "  box  [granlab 0.1.0]  Rectangular box" in out
    assert "      lx                   number > 0                     default 1            side along x" in out
    assert "      path                 path                           default (required)" in out
    assert "      mode                 one of 'rock', 'precess'" in out
    assert "      tol_dual             number > 0                     default " in out


def test_granlab_plugins_json():
    status, out, _ = run_cli(["plugins", "--json"])
    listing = json.loads(out)
    assert status == 0 and set(listing) == {"containers", "schedules", "solvers", "species_patterns", "reports"}
    box = next(row for row in listing["containers"] if row["name"] == "box")
    assert (box["package"], box["version"]) == ("granlab", granlab.__version__)
    assert box["parameters"][0] == {"name": "lx", "type": "number", "allowed": "number > 0", "default": "1",
                                    "doc": "side along x"}


def test_a_solver_that_cannot_load_is_listed_with_why(monkeypatch):
    from granlab.solvers import BUILTIN_SOLVERS

    def missing():
        raise ModuleNotFoundError("No module named 'granlab.solvers.ghost'")

    monkeypatch.setitem(BUILTIN_SOLVERS, "ghost", missing)
    status, out, _ = run_cli(["plugins"])
    assert status == 0
    assert "  ghost  [granlab 0.1.0]" in out
    assert "      (cannot load: ModuleNotFoundError: No module named 'granlab.solvers.ghost')" in out
