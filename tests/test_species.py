"""Species patterns, the [species] scene section and the pattern hook (granlab.mixing.patterns)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

import granlab
from granlab.plugins import SpeciesPatternKind, registered, registry
from granlab.parameters import parameter
from granlab.scene import SceneError, scene_from_dict
from granlab.mixing.patterns import CoreShell, Halves, Layers, Octants, initial_volumes

DRUM = {"container": {"kind": "cylinder", "radius": 0.5, "length": 1.0}, "grid": {"n": 8},
        "rotation": {"axis": [0, 1, 0], "steps_per_revolution": 12, "revolutions": 0.5}}


def cloud(n=2000, seed=1):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (3, n)), rng.uniform(0.1, 1.0, n)


def test_halves_split_by_the_plane():
    p, f = cloud()
    lab = Halves(normal=(0, 0, 2.0), offset=0.25).labels(p, f)
    assert np.array_equal(lab, (p[2] >= 0.25).astype(int))


def test_layers_hold_equal_material_in_order_along_the_axis():
    p, f = cloud(20000)
    lab = Layers(axis=(1, 0, 0), layers=4).labels(p, f)
    volumes = np.bincount(lab, f, minlength=4)
    assert np.allclose(volumes / f.sum(), 0.25, atol=2e-3)  # one cell's material at most off each boundary
    for i in range(3):  # every cell of layer i lies below every cell of layer i + 1
        assert p[0][lab == i].max() <= p[0][lab == i + 1].min()
    grid = np.stack(np.meshgrid(np.arange(6.0), np.arange(5.0), np.arange(7.0), indexing="ij")).reshape(3, -1)
    lab = Layers(axis=(0, 0, 1), layers=2).labels(grid, np.ones(grid.shape[1]))
    for level in range(7):  # a level of cells is never split
        assert np.unique(lab[grid[2] == level]).size == 1
    assert np.bincount(lab).tolist() == [90, 120]  # levels 0-2 | 3-6: the middle level's middle is at half


def test_octants_and_core_shell():
    p, f = cloud()
    lab = Octants(centre=(0.1, -0.2, 0.3)).labels(p, f)
    assert np.array_equal(lab, (p[0] >= 0.1) + 2 * (p[1] >= -0.2) + 4 * (p[2] >= 0.3))
    ball = CoreShell(radius=0.5).labels(p, f)
    assert np.array_equal(ball, (np.sqrt((p**2).sum(axis=0)) >= 0.5).astype(int))
    rod = CoreShell(radius=0.5, axis=(0, 1, 0)).labels(p, f)
    assert np.array_equal(rod, (np.hypot(p[0], p[2]) >= 0.5).astype(int))


def test_initial_volumes_put_each_cell_in_one_species():
    p, f = cloud()
    v = initial_volumes(Octants(), p, f, 8)
    assert v.shape == (8, f.size) and np.array_equal(v.sum(axis=0), f)
    assert ((v > 0).sum(axis=0) == 1).all()


def test_a_scene_without_species_is_unchanged():
    scene = scene_from_dict(DRUM)
    assert scene.species is None and "species" not in scene.config


def test_species_section_resolves_defaults_and_names():
    scene = scene_from_dict({**DRUM, "species": {"kind": "layers", "layers": 3, "names": ["a", "b", "c"]}})
    assert scene.config["species"] == {"kind": "layers", "axis": [0.0, 0.0, 1.0], "layers": 3,
                                       "names": ["a", "b", "c"], "sample": 2, "layer": "stratified",
                                       "diffusivity": 0.0}
    assert scene.species.names == ("a", "b", "c") and scene.species.count == 3
    assert scene_from_dict({**DRUM, "species": {}}).species.names == ("below", "above")


@pytest.mark.parametrize("section, key, words", [
    ({"kind": "halfs"}, "species.kind", "did you mean 'halves'"),
    ({"normal": [0, 0, 0]}, "species.normal", "zero vector"),
    ({"names": ["a"]}, "species.names", "2 distinct"),
    ({"names": ["a", "a"]}, "species.names", "2 distinct"),
    ({"colour": 1}, "species.colour", "unknown key"),
    ({"kind": "layers", "layers": 9}, "species.layers", "[2, 8]"),
    ({"sample": 0}, "species.sample", ">= 1"),
    ({"layer": "mixd"}, "species.layer", "did you mean 'mixed'"),
    ({"diffusivity": -1e-3}, "species.diffusivity", ">= 0"),
])
def test_species_errors_name_the_key(section, key, words):
    with pytest.raises(SceneError) as e:
        scene_from_dict({**DRUM, "species": section})
    assert e.value.key == key and words in str(e.value) and "\n" not in str(e.value)


def test_species_override_from_the_command_line_form():
    scene = scene_from_dict({**DRUM, "species": {}}, overrides=["species.kind=octants"])
    assert scene.species.count == 8


@dataclass(frozen=True)
class Stripes:
    """Stripes along x, a third party's pattern."""

    width: float = parameter(0.25, "stripe width", low=0.0, low_open=True)
    kind = "stripes"
    count = 2
    names = ("odd", "even")

    def labels(self, points, fill):
        return (np.floor(points[0] / self.width).astype(int) % 2).astype(np.int64)


class StripesPlugin:
    @granlab.hookimpl
    def granlab_species_patterns(self):
        return [SpeciesPatternKind.of(Stripes)]


def test_a_plugin_adds_a_pattern():
    assert {"halves", "layers", "octants", "core_shell"} <= set(registry().names("species_pattern"))
    with registered(StripesPlugin(), "stripes_plugin"):
        scene = scene_from_dict({**DRUM, "species": {"kind": "stripes", "width": 0.5}})
        assert scene.species.pattern == Stripes(width=0.5) and scene.species.names == ("odd", "even")
        with pytest.raises(SceneError, match="width"):
            scene_from_dict({**DRUM, "species": {"kind": "stripes", "width": -1}})
    with pytest.raises(SceneError, match="unknown kind 'stripes'"):
        scene_from_dict({**DRUM, "species": {"kind": "stripes"}})


def test_species_need_a_solver_that_reports_its_transport():
    """newton and alg2 (and auto, which builds one of them) carry species; a plugin's solver is refused in one line."""
    from granlab.plugins import SolverKind, registered
    from granlab.simulation import run_scene

    ds = run_scene({**DRUM, "solver": {"kind": "alg2"}, "species": {}})
    volume = ds.species_volume.values
    assert np.abs(volume - volume[0]).max() <= 1e-11 * volume[0].sum()

    class Lazy:
        """Moves nothing (a test solver)."""

        name = "lazy"

        def __init__(self, grid, open_frac, gamma, *, container=None):
            pass

    class LazyPlugin:
        @granlab.hookimpl
        def granlab_solvers(self):
            return [SolverKind(name="lazy", loader=lambda: Lazy)]

    with registered(LazyPlugin(), "lazy_plugin"):
        with pytest.raises(SceneError, match="species need solver newton or alg2"):
            run_scene({**DRUM, "solver": {"kind": "lazy"}, "species": {}})
