"""The example third-party plugin, plugins/granlab-polygon-drum: where it is, and a small scene run with it."""

from __future__ import annotations

import json
from pathlib import Path

import xarray as xr

import granlab

EXAMPLE = Path(__file__).resolve().parent.parent / "plugins" / "granlab-polygon-drum"

#: a hexagonal drum, 8 cells across, a quarter revolution in 3 steps
HEXAGON_SCENE = (
    '[container]\nkind = "polygon_drum"\nsides = 6\nradius = 0.5\nlength = 0.4\n'
    "[rotation]\nsteps_per_revolution = 12\nrevolutions = 0.25\n[grid]\nn = 8\n"
)


def check_hexagon_run(path) -> None:
    """The dataset ``granlab run`` wrote for HEXAGON_SCENE: its configuration, its mass, its providers.

    Mass is conserved to round-off (1e-12 relative): every solver step moves material, it
    creates none.
    """
    with xr.open_dataset(path) as ds:
        assert json.loads(ds.attrs["scene_config"])["container"] == {"kind": "polygon_drum", "sides": 6,
                                                                     "radius": 0.5, "length": 0.4}
        volume = ds.material_volume.values
        assert len(volume) >= 2 and abs(volume[-1] / volume[0] - 1) < 1e-12
        assert ds.attrs["container_provider"] == "granlab-polygon-drum 0.1.0"
        assert ds.attrs["schedule_provider"] == ds.attrs["solver_provider"] == f"granlab {granlab.__version__}"
