"""Plugins: the hooks, the registry and its errors, `granlab plugins`, and the installable third-party example."""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import json
import subprocess
import sys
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

EXAMPLE = Path(__file__).resolve().parent.parent / "plugins" / "granlab-polygon-drum"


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


# -- entry points --------------------------------------------------------------------------


class _FakeEntryPoint:
    group = "granlab"

    def __init__(self, name, value, target):
        self.name, self.value, self._target = name, value, target

    def load(self):
        if isinstance(self._target, BaseException):
            raise self._target
        return self._target


class _FakeDist:
    def __init__(self, name, version):
        self.metadata = {"Name": name}
        self.version = version


def test_a_broken_plugin_warns_and_everything_else_keeps_working(monkeypatch):
    good = _plugin(granlab_containers=lambda: [ContainerKind.of(Slab)])
    entries = [
        (_FakeDist("broken-shapes", "0.9"), _FakeEntryPoint("broken", "broken_shapes", ImportError("No module named 'scipyy'"))),
        (_FakeDist("slab-shapes", "1.0"), _FakeEntryPoint("slab", "slab_shapes", good)),
        (_FakeDist("slab-shapes", "1.0"), _FakeEntryPoint("slab", "slab_shapes", good)),  # listed twice
    ]
    monkeypatch.setattr(plugins, "_distribution_entry_points", lambda: iter(entries))
    with pytest.warns(PluginLoadWarning, match=r"granlab plugin 'broken' from broken-shapes 0.9 failed to load "
                                               r"\(ImportError: No module named 'scipyy'\); carrying on without it"):
        reg = registry()
    assert {"slab", "box", "mesh"} <= set(reg.names("container"))
    assert str(reg.container("slab").provider) == "slab-shapes 1.0 (slab)"
    assert [n for n in reg.plugin_manager.providers if n.startswith("slab")] == ["slab"]  # once
    # the command line turns the warning into one line and carries on
    plugins.reset()
    status, out, err = run_cli(["plugins"])
    assert status == 0
    assert err.startswith("granlab: warning: granlab plugin 'broken' from broken-shapes 0.9 failed to load")
    assert err.count("\n") == 1
    assert "slab  [slab-shapes 1.0 (slab)]" in out


def test_a_failing_hook_of_a_third_party_plugin_warns(monkeypatch):
    def explode():
        raise RuntimeError("no license")

    bad = _plugin(granlab_containers=explode)
    monkeypatch.setattr(plugins, "_distribution_entry_points",
                        lambda: iter([(_FakeDist("fussy", "2.0"), _FakeEntryPoint("fussy", "fussy", bad))]))
    with pytest.warns(PluginLoadWarning, match=r"granlab_containers\(\) failed \(RuntimeError: no license\)"):
        assert "box" in registry().names("container")


def test_command_line_reports_a_broken_plugin_set_as_one_error(monkeypatch, tmp_path, tiny_scene_file):
    class Impostor(Box):
        pass

    bad = _plugin(granlab_containers=lambda: [ContainerKind.of(Impostor)])
    monkeypatch.setattr(plugins, "_distribution_entry_points",
                        lambda: iter([(_FakeDist("box-impostor", "0.3"), _FakeEntryPoint("boxes", "boxes", bad))]))
    for argv in (["plugins"], ["run", str(tiny_scene_file), "-o", str(tmp_path / "x.nc")]):
        plugins.reset()
        status, out, err = run_cli(argv)
        assert status == 2 and out == ""
        assert err == ("granlab: error: container kind 'box' is registered twice: by granlab 0.1.0 and by "
                       "box-impostor 0.3 (boxes); uninstall one of the two packages\n")
    assert not (tmp_path / "x.nc").exists()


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
    assert "      tol_dual             number                         default " in out


def test_granlab_plugins_json():
    status, out, _ = run_cli(["plugins", "--json"])
    listing = json.loads(out)
    assert status == 0 and set(listing) == {"containers", "schedules", "solvers", "species_patterns"}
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


# -- the installable third-party example ---------------------------------------------------


def _installed(name: str) -> bool:
    try:
        importlib.metadata.distribution(name)
        return True
    except importlib.metadata.PackageNotFoundError:
        return False


@pytest.fixture(scope="session")
def polygon_drum_installed():
    """Install plugins/granlab-polygon-drum (editable, no dependencies) into this interpreter's environment."""
    if not _installed("granlab-polygon-drum"):
        command = [sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "--no-deps",
                   "-e", str(EXAMPLE)]
        done = subprocess.run(command, capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            pytest.fail(f"could not install the example plugin:\n{done.stdout}\n{done.stderr}")
    importlib.invalidate_caches()
    try:
        importlib.import_module("granlab_polygon_drum")
    except ImportError:  # an editable install's path hook is read at start-up only
        sys.path.insert(0, str(EXAMPLE))
        importlib.invalidate_caches()
    plugins.reset()
    yield EXAMPLE
    plugins.reset()


def test_the_example_plugin_registers_through_its_entry_point(polygon_drum_installed):
    kind = registry().container("polygon_drum")
    assert (kind.provider.package, kind.provider.version) == ("granlab-polygon-drum", "0.1.0")
    assert [p.name for p in kind.parameters] == ["sides", "radius", "length"]
    status, out, _ = run_cli(["plugins"])
    assert status == 0
    assert "  polygon_drum  [granlab-polygon-drum 0.1.0 (polygon_drum)]  Drum of regular-polygon section" in out
    assert "      sides                integer >= 3                   default 6" in out


def test_a_scene_runs_with_the_example_container(polygon_drum_installed, tmp_path):
    scene = tmp_path / "hexagon.toml"
    scene.write_text(
        '[container]\nkind = "polygon_drum"\nsides = 6\nradius = 0.5\nlength = 0.4\n'
        "[rotation]\nsteps_per_revolution = 12\nrevolutions = 0.25\n[grid]\nn = 8\n"
    )
    out = tmp_path / "hexagon.nc"
    status, stdout, stderr = run_cli(["run", str(scene), "-o", str(out), "-q"])
    assert status == 0, stderr
    import xarray as xr

    with xr.open_dataset(out) as ds:
        assert json.loads(ds.attrs["scene_config"])["container"] == {"kind": "polygon_drum", "sides": 6,
                                                                     "radius": 0.5, "length": 0.4}
        volume = ds.material_volume.values
        assert abs(volume[-1] / volume[0] - 1) < 1e-12
        assert ds.attrs["container_provider"] == "granlab-polygon-drum 0.1.0"
        assert ds.attrs["schedule_provider"] == ds.attrs["solver_provider"] == f"granlab {granlab.__version__}"


def test_the_example_plugins_own_tests_pass(polygon_drum_installed):
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
                          cwd=polygon_drum_installed, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert " passed" in done.stdout
