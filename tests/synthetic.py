"""Synthetic run datasets with known answers, for the diagnostics and report tests.

A box container (every cell open) with a plane or curved free surface whose fill is
computed by sub-sampling each cell, so the true surface is known exactly.
"""

from __future__ import annotations

import json
import math

import numpy as np
import xarray as xr


def box_grid(n: int = 16, size: float = 1.0):
    h = size / n
    origin = np.array([-size / 2, -size / 2, -size / 2])
    c = origin[0] + (np.arange(n) + 0.5) * h
    return h, origin, c


def fill_below(height_fn, n: int = 16, size: float = 1.0, sub: int = 6) -> np.ndarray:
    """(z, y, x) fill of a box cell by cell: the fraction of ``sub**3`` sample points below ``z = height_fn(x, y)``."""
    h, origin, c = box_grid(n, size)
    offs = (np.arange(sub) + 0.5) / sub - 0.5
    xs = (c[:, None] + offs[None, :] * h).ravel()  # n*sub samples along each axis
    X, Y = np.meshgrid(xs, xs, indexing="xy")  # (y, x)
    H = height_fn(X, Y)
    zs = (c[:, None] + offs[None, :] * h).ravel()
    below = zs[:, None, None] < H[None, :, :]  # (z, y, x) samples
    return below.reshape(n, sub, n, sub, n, sub).mean(axis=(1, 3, 5))


def run_dataset(fills, times, steps_per_revolution: int, n: int = 16, size: float = 1.0, rotation=None,
                orientations=None, dissipation=None) -> xr.Dataset:
    """A run dataset (the fields the diagnostics read) from snapshot ``fills`` at step numbers ``times`` (ints)."""
    h, origin, c = box_grid(n, size)
    steps = np.asarray(times, dtype=int)
    n_steps = int(steps[-1])
    t = 2 * math.pi * np.arange(n_steps + 1) / steps_per_revolution
    fills = np.asarray(fills, dtype=float)
    volume_per_frame = fills.sum(axis=(1, 2, 3)) * h**3
    volume = np.interp(np.arange(n_steps + 1), steps, volume_per_frame)
    if orientations is None:
        orientations = np.broadcast_to(np.eye(3), (n_steps + 1, 3, 3)).copy()
    up = orientations[:, 2, :]
    rotation = rotation or {"kind": "fixed_axis", "axis": [0.0, 1.0, 0.0], "origin": [0.0, 0.0, 0.0]}
    config = {"container": {"kind": "box", "lx": size, "ly": size, "lz": size}, "grid": {"n": n},
              "material": {"gamma": 0.7, "fill": 0.5}, "output": {"every": 1},
              "rotation": {**rotation, "revolutions": n_steps / steps_per_revolution,
                           "steps_per_revolution": steps_per_revolution},
              "solver": {"kind": "alg2"}}
    m = n_steps + 1
    ds = xr.Dataset(
        data_vars={
            "fill": (("frame", "z", "y", "x"), fills),
            "open_fraction": (("z", "y", "x"), np.ones((n, n, n))),
            "orientation": (("time", "row", "col"), orientations),
            "up": (("time", "component"), up),
            "material_volume": ("time", volume),
            "potential_energy": ("time", np.linspace(0.0, -1.0, m)),
            "dissipation": ("time", np.zeros(m) if dissipation is None else np.asarray(dissipation)),
            "moved_volume": ("time", np.zeros(m)),
            "solver_iterations": ("time", np.arange(m, dtype=np.int32)),
            "solver_residual": ("time", np.zeros(m)),
            "solver_converged": ("time", np.ones(m, dtype=bool)),
            "wall_seconds": ("time", np.full(m, 0.01)),
        },
        coords={"time": ("time", t), "frame": ("frame", steps), "frame_time": ("frame", t[steps]),
                "x": ("x", c), "y": ("y", c), "z": ("z", c), "component": ("component", ["x", "y", "z"])},
        attrs={"scene_config": json.dumps(config, sort_keys=True), "grid_h": h, "grid_origin": origin,
               "steps_per_revolution": steps_per_revolution, "n_steps": n_steps, "solver": "alg2",
               "gamma": 0.7},
    )
    return ds
