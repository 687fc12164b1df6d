"""Scene files: every bad input is one SceneError naming the file, the key and what is allowed."""

from __future__ import annotations

import dataclasses
import json
import textwrap

import pytest

from granlab.solvers.reduced.solver import NewtonOptions
from granlab.scene import (
    DEFAULT_SOLVER,
    SceneError,
    embedded_scenes,
    load_scene,
    scene_from_dict,
)
from granlab.solvers.alg2.solver import Alg2Options

from conftest import TINY_SCENE_TOML, run_cli

KINDS = "{KINDS}"  # the registered container kinds, filled in when a test runs (plugins may add some)


def known_kinds() -> str:
    from granlab.plugins import registry

    return ", ".join(registry().names("container"))

# (name, TOML text, dotted key or None, fragments the message must hold)
BAD_SCENES = [
    ("malformed toml", "[container\nkind = 'box'\n", None, ["not valid TOML", "line 1"]),
    ("unknown section", "[container]\nkind = 'box'\n[materail]\ngamma = 1\n", "materail",
     ["unknown section", "did you mean 'material'?", "allowed: container, grid, material, output, rotation, solver"]),
    ("unknown container key", "[container]\nkind = 'cone'\nradus = 1\n", "container.radus",
     ["unknown key", "did you mean 'radius'?", "allowed: height, kind, radius"]),
    ("unknown container kind", "[container]\nkind = 'cube'\n", "container.kind",
     ["unknown kind 'cube'", f"known: {KINDS}"]),
    ("missing container kind", "[container]\nradius = 1\n", "container.kind", ["required", f"known kinds: {KINDS}"]),
    ("container not a table", "container = 3\n", "container", ["must be a table", "3 (an integer)"]),
    ("non-positive container size", "[container]\nkind = 'sphere'\nradius = -1\n", "container.radius",
     ["must be a number > 0", "-1"]),
    ("container size a string", "[container]\nkind = 'box'\nlx = 'wide'\n", "container.lx",
     ["must be a number", "'wide' (a string)"]),
    ("gamma zero", "[container]\nkind = 'box'\n[material]\ngamma = 0\n", "material.gamma", ["must be a number > 0", "got 0"]),
    ("gamma a string", "[container]\nkind = 'box'\n[material]\ngamma = 'steep'\n", "material.gamma",
     ["must be a number > 0", "(a string)"]),
    ("fill above one", "[container]\nkind = 'box'\n[material]\nfill = 1.5\n", "material.fill", ["in [0, 1]", "1.5"]),
    ("unknown material key", "[container]\nkind = 'box'\n[material]\nangle = 30\n", "material.angle",
     ["unknown key", "allowed: fill, gamma"]),
    ("negative revolutions", "[container]\nkind = 'box'\n[rotation]\nrevolutions = -1\n", "rotation.revolutions",
     ["must be a number > 0", "-1"]),
    ("fractional steps", "[container]\nkind = 'box'\n[rotation]\nsteps_per_revolution = 12.5\n",
     "rotation.steps_per_revolution", ["must be an integer >= 1", "12.5 (a float)"]),
    ("zero steps", "[container]\nkind = 'box'\n[rotation]\nsteps_per_revolution = 0\n",
     "rotation.steps_per_revolution", ["must be an integer >= 1"]),
    ("partial step", "[container]\nkind = 'box'\n[rotation]\nrevolutions = 0.33\nsteps_per_revolution = 10\n",
     "rotation.revolutions", ["whole number of steps", "0.33 * 10 = 3.3", "revolutions = 0.3"]),
    ("until not a choice", "[container]\nkind = 'box'\n[rotation]\nuntil = 'steady'\n", "rotation.until",
     ["must be one of 'revolutions', 'periodic'", "'steady'"]),
    ("until periodic, no period", "[container]\nkind = 'box'\n[rotation]\nkind = 'wobbled_axis'\nratio = 0.7071067811865476\n"
     "until = 'periodic'\n", "rotation.until", ["needs a schedule with a period"]),
    ("until periodic, part steps", "[container]\nkind = 'box'\n[rotation]\nkind = 'sequence'\nsteps_per_revolution = 7\n"
     "revolutions = 3\nuntil = 'periodic'\n", "rotation.until", ["whole number of steps", "10.5 steps"]),
    ("until periodic, species", "[container]\nkind = 'box'\n[rotation]\nuntil = 'periodic'\n[species]\nkind = 'halves'\n",
     "rotation.until", ["without [species] or [tracers]"]),
    ("until periodic, tracers", "[container]\nkind = 'box'\n[rotation]\nuntil = 'periodic'\n[tracers]\ncount = 10\n",
     "rotation.until", ["without [species] or [tracers]"]),
    ("unknown schedule kind", "[container]\nkind = 'box'\n[rotation]\nkind = 'wobble'\n", "rotation.kind",
     ["unknown kind 'wobble'", "known: fixed_axis"]),
    ("axis of two numbers", "[container]\nkind = 'box'\n[rotation]\naxis = [1, 0]\n", "rotation.axis",
     ["three numbers [x, y, z]", "[1, 0]"]),
    ("zero axis", "[container]\nkind = 'box'\n[rotation]\naxis = [0, 0, 0]\n", "rotation.axis", ["zero vector"]),
    ("origin not a vector", "[container]\nkind = 'box'\n[rotation]\norigin = 'centre'\n", "rotation.origin",
     ["three numbers"]),
    ("grid too coarse", "[container]\nkind = 'box'\n[grid]\nn = 3\n", "grid.n", ["must be an integer >= 4", "3"]),
    ("grid a boolean", "[container]\nkind = 'box'\n[grid]\nn = true\n", "grid.n", ["integer >= 4", "(a boolean)"]),
    ("grid a float", "[container]\nkind = 'box'\n[grid]\nn = 60.0\n", "grid.n", ["integer >= 4", "(a float)"]),
    ("every zero", "[container]\nkind = 'box'\n[output]\nevery = 0\n", "output.every", ["must be an integer >= 1"]),
    ("unknown output key", "[container]\nkind = 'box'\n[output]\nevry = 3\n", "output.evry",
     ["did you mean 'every'?"]),
    ("unknown solver kind", "[container]\nkind = 'box'\n[solver]\nkind = 'alg3'\n", "solver.kind",
     ["unknown kind 'alg3'", "did you mean 'alg2'?", "known:", "alg2"]),
    ("unknown solver option", "[container]\nkind = 'box'\n[solver]\nkind = 'alg2'\ntol_dul = 1e-3\n", "solver.tol_dul",
     ["unknown key", "did you mean 'tol_dual'?", "allowed: ", "kind, max_iterations", "tol_dual"]),
    ("solver option of the wrong type", "[container]\nkind = 'box'\n[solver]\nmax_iterations = 'many'\n",
     "solver.max_iterations", ["must be an integer", "'many' (a string)"]),
    ("solver string option a number", "[container]\nkind = 'box'\n[solver]\non_failure = 3\n", "solver.on_failure",
     ["must be a string"]),
]


@pytest.mark.parametrize("text, key, fragments", [c[1:] for c in BAD_SCENES], ids=[c[0] for c in BAD_SCENES])
def test_bad_scene_is_one_clear_error(tmp_path, text, key, fragments):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    prefix = f"{path}: {key}: " if key else f"{path}: "
    assert message.startswith(prefix), message
    assert info.value.key == key
    for fragment in fragments:
        fragment = fragment.replace(KINDS, known_kinds())
        assert fragment in message, (fragment, message)


def test_missing_file_lists_the_embedded_scenes(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value) == (
        f"{path}: no such file, and no embedded scene of that name (embedded: cone, pyramid_diag, pyramid_edge)"
    )


def test_unknown_embedded_name():
    with pytest.raises(SceneError, match=r"^pyramid_diagonal: no such file.*embedded: cone, pyramid_diag"):
        load_scene("pyramid_diagonal")


@pytest.mark.parametrize(
    "override, key, fragment",
    [
        ("grid.n", "grid.n", "section.key=value"),
        ("n=24", "n", "section.key"),
        ("grids.n=24", "grids.n", "did you mean 'grid'?"),
        ("grid.n=2", "grid.n", "integer >= 4, got 2 (set by --set grid.n=2)"),
        ("material.gamma=steep", "material.gamma", "'steep' (a string)"),
    ],
)
def test_bad_override(tiny_scene_file, override, key, fragment):
    with pytest.raises(SceneError) as info:
        load_scene(tiny_scene_file, overrides=[override])
    assert info.value.key == key
    assert str(info.value).startswith(f"{tiny_scene_file}: {key}: ")
    assert fragment in str(info.value)


def test_defaults_of_a_minimal_scene():
    scene = scene_from_dict({"container": {"kind": "sphere"}})
    auto_defaults = dataclasses.asdict(NewtonOptions())
    assert DEFAULT_SOLVER == "auto"
    assert scene.config == {
        "container": {"kind": "sphere", "radius": 1.0},
        "material": {"gamma": 0.7, "fill": 0.5},
        "rotation": {
            "kind": "fixed_axis",
            "axis": [0.0, 1.0, 0.0],
            "origin": [0.0, 0.0, 0.0],
            "revolutions": 1.0,
            "steps_per_revolution": 1200,
        },
        "grid": {"n": 60},
        "solver": {"kind": DEFAULT_SOLVER, **auto_defaults},
        "output": {"every": 100},  # 12 snapshots a revolution
    }
    assert scene.n_steps == 1200
    assert scene.solver_options == auto_defaults
    assert scene.source == "<dict>"
    json.loads(scene.config_json())  # plain JSON


def test_overrides_are_toml_values_or_bare_strings(tiny_scene_file):
    scene = load_scene(
        tiny_scene_file,
        overrides=["grid.n=24", "rotation.axis=[1, 0, 0]", "solver.kind=alg2", "solver.tol_dual=5e-3",
                   "material.gamma=1", "output.every = 3"],
    )
    assert scene.n == 24
    assert scene.config["rotation"]["axis"] == [1.0, 0.0, 0.0]
    assert scene.solver_kind == "alg2"
    assert scene.solver_options["tol_dual"] == 5e-3
    assert scene.gamma == 1.0 and isinstance(scene.config["material"]["gamma"], float)
    assert scene.output_every == 3
    # a mapping of dotted keys works too, and the same scene gives the same hash
    same = load_scene(tiny_scene_file, overrides={"grid.n": 24, "rotation.axis": [1, 0, 0], "solver.tol_dual": 5e-3,
                                                   "material.gamma": 1.0, "output.every": 3})
    assert same.sha256 == scene.sha256


def test_hash_follows_the_resolved_configuration(tiny_scene_file, tiny_scene_dict):
    from_file = load_scene(tiny_scene_file)
    from_dict = scene_from_dict(tiny_scene_dict)
    assert from_file.config == from_dict.config
    assert from_file.sha256 == from_dict.sha256
    tiny_scene_dict["solver"]["tol_dual"] = Alg2Options().tol_dual  # a default made explicit: same run
    assert scene_from_dict(tiny_scene_dict).sha256 == from_file.sha256
    tiny_scene_dict["grid"]["n"] = 10
    assert scene_from_dict(tiny_scene_dict).sha256 != from_file.sha256


def test_toml_text_and_scene_name(tiny_scene_file):
    scene = load_scene(TINY_SCENE_TOML)
    assert scene.source == "<string>"
    assert load_scene(tiny_scene_file).name == "tiny"
    assert scene.config == load_scene(tiny_scene_file).config


def test_embedded_scenes_are_the_papers():
    assert embedded_scenes() == ["cone", "pyramid_diag", "pyramid_edge"]
    diag, edge, cone = (load_scene(name) for name in ("pyramid_diag", "pyramid_edge", "cone"))
    for name in ("pyramid_diag", "pyramid_edge", "cone"):  # no solver named: the default, whatever it is
        assert load_scene(name).config["solver"] == load_scene(name, overrides=["solver.kind=auto"]).config["solver"]
    for scene in (diag, edge, cone):
        assert (scene.gamma, scene.fill, scene.n) == (0.7, 0.5, 60)
        assert (scene.steps_per_revolution, scene.revolutions) == (1200, 4.0)
    assert diag.config["container"] == {"kind": "pyramid", "base": 1.0, "height": 1.0}
    assert diag.config["rotation"]["axis"] == [1.0, 1.0, 0.0]
    assert edge.config["rotation"]["axis"] == [1.0, 0.0, 0.0]
    assert edge.config["rotation"]["origin"] == [0.0, -0.5, 0.0]
    assert cone.config["container"] == {"kind": "cone", "radius": 0.5, "height": 1.0}
    assert cone.config["rotation"]["origin"] == [0.0, 0.0, 0.25]  # the centroid of the solid cone
    assert cone.schedule.up(0.5) @ [1.0, 0.0, 0.0] == pytest.approx(0.0)  # the axis stays horizontal


def test_cli_bad_scene_is_one_line_and_exit_2(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[container]\nkind = 'cube'\n")
    out = tmp_path / "out.nc"
    status, stdout, stderr = run_cli(["run", str(path), "-o", str(out)])
    assert status == 2
    assert stdout == ""
    assert stderr == f"granlab: error: {path}: container.kind: unknown kind 'cube'; known: {known_kinds()}\n"
    assert not out.exists()


def test_cli_missing_file_and_bad_override(tmp_path, tiny_scene_file):
    status, _, stderr = run_cli(["run", str(tmp_path / "none.toml")])
    assert status == 2
    assert stderr.startswith(f"granlab: error: {tmp_path / 'none.toml'}: no such file")
    assert stderr.count("\n") == 1
    status, _, stderr = run_cli(["run", str(tiny_scene_file), "--set", "rotation.revolutions=0"])
    assert status == 2
    assert stderr == (
        f"granlab: error: {tiny_scene_file}: rotation.revolutions: must be a number > 0, got 0 "
        "(set by --set rotation.revolutions=0)\n"
    )


def test_cli_solver_rejecting_its_options_is_one_line(tmp_path, tiny_scene_file, monkeypatch):
    """An option the scene cannot check (its range is the solver's to judge) still gives one line."""
    from granlab.solvers import BUILTIN_SOLVERS

    class Picky:
        def __init__(self, grid, open_frac, gamma, tolerance: float = 1e-3):
            if tolerance <= 0:
                raise ValueError(f"tolerance must be positive, got {tolerance}")

    monkeypatch.setitem(BUILTIN_SOLVERS, "picky", lambda: Picky)
    status, _, stderr = run_cli(
        ["run", str(tiny_scene_file), "--set", "solver.kind=picky", "--set", "solver.tolerance=-1", "-q",
         "-o", str(tmp_path / "x.nc")]
    )
    assert status == 2
    assert stderr == f"granlab: error: {tiny_scene_file}: solver: picky: tolerance must be positive, got -1.0\n"
    with pytest.raises(SceneError, match="solver.tolerence: unknown key; did you mean 'tolerance'"):
        load_scene(tiny_scene_file, overrides=["solver.kind=picky", "solver.tolerence=1"])


def test_no_subcommand_prints_help():
    status, _, stderr = run_cli([])
    assert status == 2
    assert "run" in stderr


@pytest.mark.parametrize("steps, every", [(1200, 100), (120, 10), (24, 2), (100, 5), (97, 1), (12, 1), (7, 1)])
def test_default_snapshot_spacing_divides_the_revolution(steps, every):
    from granlab.scene import default_snapshot_spacing

    assert default_snapshot_spacing(steps) == every
    assert steps % every == 0 and steps // every >= min(12, steps)


def test_until_is_in_the_config_only_when_the_run_may_stop_early():
    """``rotation.until = "revolutions"`` is the default and hashes as before; "periodic" is recorded."""
    plain = load_scene("pyramid_diag")
    explicit = load_scene("pyramid_diag", overrides=['rotation.until="revolutions"'])
    periodic = load_scene("pyramid_diag", overrides=['rotation.until="periodic"'])
    assert "until" not in plain.config["rotation"] and plain.until == "revolutions"
    assert explicit.sha256 == plain.sha256
    assert periodic.config["rotation"]["until"] == "periodic" and periodic.until == "periodic"
    assert periodic.sha256 != plain.sha256


def test_embedded_scenes_keep_12_snapshots_a_revolution_at_any_step():
    scene = load_scene("pyramid_diag", overrides=["rotation.steps_per_revolution=120", "rotation.revolutions=1"])
    assert scene.output_every == 10
    assert load_scene("pyramid_diag").output_every == 100
    assert load_scene("cone", overrides=["rotation.steps_per_revolution=24"]).output_every == 2
    assert load_scene("pyramid_diag", overrides=["output.every=7"]).output_every == 7


@pytest.mark.parametrize("key, value, words", [
    ("solver.tol_mass", 0.0, "must be a number > 0, got 0"),
    ("solver.wall_section", 1.5, "must be a number in [0, 1], got 1.5"),
    ("solver.on_failure", "ignore", "must be one of 'warn', 'raise'"),
])
def test_solver_option_ranges_are_checked_with_the_scene(tiny_scene_dict, key, value, words):
    """The options' declared ranges are the scene checker's: refused before anything runs, naming the key."""
    tiny_scene_dict["solver"] = {"kind": "newton", key.split(".")[1]: value}
    with pytest.raises(SceneError) as info:
        scene_from_dict(tiny_scene_dict)
    assert info.value.key == key and words in info.value.message


def test_alg2_option_ranges_are_checked_with_the_scene(tiny_scene_dict):
    tiny_scene_dict["solver"] = {"kind": "alg2", "relax": 2.0}
    with pytest.raises(SceneError, match=r"solver\.relax: must be a number in \(0, 2\), got 2"):
        scene_from_dict(tiny_scene_dict)
