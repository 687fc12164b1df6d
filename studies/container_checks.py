"""Container study: open-volume errors at n = 60 for the blenders and meshes, and the mesh inside test's speed.

Usage:  python studies/container_checks.py [--n 60]

For each container: the sum of open fractions times h^3 against the exact volume (the
bar granlab holds its containers to: 0.5 % at n = 60, ``granlab.testing``).  For the meshes (a 64-sided drum exported as STL by
trimesh: convex, half-space test; a ring (annulus, PLY) and a torus (OBJ): ray parity):
the time of one inside test on n^3 points spanning the bounding box and of the whole open-fraction
computation (coarse pass plus sub-sampled cut cells: ~20 million points at n = 60), after
the numba kernels are compiled.  Timings are wall-clock on whatever machine runs it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from granlab import geometry
from granlab.containers import BinBlender, DoubleCone, VBlender
from granlab.geometry import Grid, open_fraction
from granlab.mesh import MeshContainer


def volume_error(container, n):
    grid = Grid.around(container, n)
    v = open_fraction(container, grid)
    return float(v.sum()) * grid.cell_volume / container.volume - 1.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=60)
    args = parser.parse_args(argv)
    n = args.n
    folder = Path(tempfile.mkdtemp(prefix="granlab-meshes-"))
    trimesh.creation.cylinder(radius=1.0, height=1.0, sections=64).export(folder / "drum.stl")
    trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=0.6, sections=48).export(folder / "ring.ply")
    trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=64, minor_sections=32).export(
        folder / "torus.obj")
    shapes = {
        "v_blender": VBlender(),
        "double_cone": DoubleCone(),
        "bin_blender": BinBlender(),
        "mesh drum.stl (convex, 256 faces)": MeshContainer(str(folder / "drum.stl"), rotate=(90, 0, 0)),
        "mesh ring.ply (annulus, 192 faces)": MeshContainer(str(folder / "ring.ply")),
        "mesh torus.obj (4096 faces, turned)": MeshContainer(str(folder / "torus.obj"), rotate=(30, 20, 0)),
    }
    for name, container in shapes.items():
        line = f"{name}: open volume error at n = {n}: {volume_error(container, n):+.2e}"
        if isinstance(container, MeshContainer):
            grid = Grid.around(container, n)
            x, y, z = grid.centres()
            container.inside(x[:1], y[:1], z[:1])  # compile
            lo, hi = container.bounds
            axes = [np.linspace(lo[a], hi[a], n) for a in range(3)]
            cube = np.meshgrid(*axes, indexing="ij")  # n^3 points over the bounding box, faces included
            start = time.perf_counter()
            container.inside(*cube)
            inside_s = time.perf_counter() - start
            geometry._cached_open_fraction.cache_clear()
            start = time.perf_counter()
            open_fraction(container, grid)
            open_s = time.perf_counter() - start
            line += (f"; inside test on {n}^3 points {inside_s * 1e3:.0f} ms; whole open fraction "
                     f"{open_s:.2f} s ({'half-spaces' if container.convex else 'ray parity'})")
        print(line, flush=True)


if __name__ == "__main__":
    main()
