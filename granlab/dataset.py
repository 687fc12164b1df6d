"""The run dataset: one xarray.Dataset per run, one netCDF4 file (``docs/guide/running.md``, "The run dataset").

Coordinates: ``time`` (rotation angle of each step, rad; step 0 is the initial state),
``x``, ``y``, ``z`` (cell centres, container frame), ``frame`` (the step number of each
fill snapshot) with ``frame_time(frame)`` (its angle), ``component`` (x, y, z).

Variables: ``fill(frame, z, y, x)`` and ``open_fraction(z, y, x)`` (fractions of the cell
volume), ``orientation(time, row, col)`` (container frame to lab frame, lab z up),
``up(time, component)`` (the upward unit vector in the container frame), and per step
``material_volume``, ``potential_energy``, ``dissipation``, ``moved_volume``,
``solver_iterations``, ``solver_residual``, ``solver_converged``, ``wall_seconds``.
Step 0 holds zeros for the solver's quantities.

CF-1.10 metadata: ``time`` is the rotation angle (``rad``, no ``axis = "T"``: it is an
angle; with omega = 1 it equals the time in units of 1/omega), ``solver_converged`` is a
flag variable (``flag_values`` 0, 1; ``flag_meanings``), coordinates have no
``_FillValue``.  No variable has a CF standard name: none of the CF table's names
describes a container-frame coordinate, a fill fraction or a solver's effort.

Lengths are in the scene's length unit, written ``m``; energies take rho g = 1, so they
are volumes times heights (``m4``).  The potential energy is ``sum fill h^3 (r . up)``,
heights measured from the container-frame origin (``rotation.origin`` only places the
container in pictures and does not enter it); the dissipation is the work of dry friction
in the step.

``fill`` is stored as float64: the material volume of every stored snapshot then equals
the solver's to round-off (float32 would round each cell by ~1e-8 relative).

A run with species (a scene's ``[species]``, ``docs/mixing.md``) adds the coordinate
``species`` (the species' names), ``concentration(frame, species, z, y, x)`` (float32,
compressed: each species' share of the cell's material, 0 in empty cells; xarray lets no
variable but the coordinate carry the name of its dimension), and per step
``species_volume(time, species)``, ``segregation_intensity``, ``lacey_index``,
``unreached_volume`` and ``pooled_volume`` (:func:`species_variables`), with the
attributes ``species_config``, ``lacey_sample_cells``, ``mixing_tau`` (revolutions) and
``mixing_bias``.

A run with tracers (a scene's ``[tracers]``, :mod:`granlab.mixing.tracers`) adds the
coordinates ``tracer`` (their numbers) and ``surface_return`` (one entry per return
interval), ``tracer_position(time, tracer, component)`` (container frame, m),
``tracer_at_surface`` and ``tracer_in_layer`` (time, tracer; flag variables),
``surface_fraction``, ``layer_fraction``, ``surface_visits`` (tracer) and the return
intervals ``surface_return_interval(surface_return)`` (revolutions), a contiguous ragged
array (CF 9.3.3) whose ``surface_return_count(tracer)`` gives each tracer's number of
intervals in order (:func:`tracer_variables`), with the attribute ``tracers_config``.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import xarray as xr

from . import __version__

CONVENTIONS = "CF-1.10"
REFERENCE = (
    "T. Elperin, A. Vikhansky, Variational model of granular flow in a three-dimensional "
    "rotating container, Physica A 303 (2002) 48-56"
)


@dataclass
class StepRecords:
    """Per-step arrays, index 0 = the initial state."""

    time: np.ndarray
    orientation: np.ndarray
    up: np.ndarray
    material_volume: np.ndarray
    potential_energy: np.ndarray
    dissipation: np.ndarray
    moved_volume: np.ndarray
    solver_iterations: np.ndarray
    solver_residual: np.ndarray
    solver_converged: np.ndarray
    wall_seconds: np.ndarray

    @classmethod
    def empty(cls, n_steps: int) -> "StepRecords":
        m = n_steps + 1
        return cls(
            time=np.zeros(m),
            orientation=np.zeros((m, 3, 3)),
            up=np.zeros((m, 3)),
            material_volume=np.zeros(m),
            potential_energy=np.zeros(m),
            dissipation=np.zeros(m),
            moved_volume=np.zeros(m),
            solver_iterations=np.zeros(m, dtype=np.int32),
            solver_residual=np.zeros(m),
            solver_converged=np.ones(m, dtype=bool),
            wall_seconds=np.zeros(m),
        )

    def until(self, k: int) -> "StepRecords":
        """The records of steps ``0..k`` (a run that stopped at step ``k``)."""
        return StepRecords(**{f.name: getattr(self, f.name)[:k + 1] for f in fields(self)})


#: per-step variable -> (units, long_name)
STEP_VARIABLES = {
    "material_volume": ("m3", "volume of material (sum of fill times cell volume)"),
    "potential_energy": ("m4", "potential energy of the material, rho g = 1 (integral of the height r.up)"),
    "dissipation": ("m4", "work of dry friction in the step, rho g = 1"),
    "moved_volume": ("m3", "volume of material that changed cell in the step"),
    "solver_iterations": ("1", "solver iterations of the step"),
    "solver_residual": ("1", "solver residual: largest optimality violation relative to its tolerance"),
    "solver_converged": (None, "whether the solver met its tolerances in the step"),
    "wall_seconds": ("s", "wall-clock time of the solver step"),
}


#: the ``time`` coordinate's long name: an angle, so its units are ``rad`` and it carries no time axis
ROTATION_ANGLE = "rotation angle of the container since the start (the time in units of 1/omega)"

#: flag variables (CF 3.5): values as stored (a bool is written as a byte) and their meanings
FLAGS = {
    "solver_converged": {"flag_values": np.array([0, 1], dtype=np.int8), "flag_meanings": "not_converged converged"},
}


def versions() -> dict[str, str]:
    """Versions of the software that changes a run's numbers or its file."""
    import netCDF4
    import numba
    import scipy

    return {
        "granlab_version": __version__,
        "python_version": platform.python_version(),
        "numpy_version": np.__version__,
        "numba_version": numba.__version__,
        "scipy_version": scipy.__version__,
        "xarray_version": xr.__version__,
        "netcdf4_version": netCDF4.__version__,
    }


def git_state() -> dict[str, str]:
    """Commit and dirty flag of the granlab checkout, when granlab runs from one."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return {}
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {}
    return {"granlab_git_commit": commit, "granlab_git_dirty": "yes" if dirty else "no"}


#: per-step mixing variable -> (units, long_name); lengths scaled by the cell volume where the unit is m3
MIXING_VARIABLES = {
    "segregation_intensity": ("1", "intensity of segregation: concentration variance at the cell scale over its initial value"),
    "lacey_index": ("1", "Lacey index at the sample scale lacey_sample_cells (random-mixture variance 0)"),
    "unreached_volume": ("m3", "volume of material no step has yet moved"),
    "pooled_volume": ("m3", "volume the step's species routing put through its pools (round-off)"),
}


def species_variables(names, mixing, snapshots, sample: int, config: dict, cell: float, tau_bias) -> dict:
    """The species part of a run dataset: {"coords", "data", "attrs"} for :func:`build_dataset`.

    ``mixing`` is the run's :class:`granlab.mixing.measures.MixingRecords`, ``snapshots`` the
    species' concentrations (frame, species, z, y, x), ``cell`` the cell volume.
    """
    data = {
        "concentration": (("frame", "species", "z", "y", "x"), np.asarray(snapshots, dtype=np.float32),
                    {"units": "1", "long_name": "share of the cell's material that is each species (0 in empty cells)"}),
        "species_volume": (("time", "species"), mixing.species_volume * cell,
                           {"units": "m3", "long_name": "volume of each species"}),
    }
    for name, (units, long_name) in MIXING_VARIABLES.items():
        values = getattr(mixing, name) * (cell if units == "m3" else 1.0)
        data[name] = ("time", values, {"units": units, "long_name": long_name})
    coords = {"species": ("species", np.asarray(names, dtype=str), {"long_name": "species name"})}
    attrs = {"species_config": json.dumps(config, sort_keys=True), "lacey_sample_cells": int(sample),
             "mixing_tau": float(tau_bias[0]), "mixing_bias": float(tau_bias[1])}
    return {"coords": coords, "data": data, "attrs": attrs}


#: tracer flag variables (CF 3.5): stored as bytes, with their meanings
TRACER_FLAGS = {
    "tracer_at_surface": ("whether the tracer's cell is within one cell of the free surface after the step",
                          "below_surface at_surface"),
    "tracer_in_layer": ("whether the step's flowing layer carried the tracer", "at_rest in_layer"),
}


def tracer_variables(position, surface, layer, steps_per_revolution: int, config: dict) -> dict:
    """The tracer part of a run dataset: {"coords", "data", "attrs"} for :func:`build_dataset`.

    ``position`` (time, tracer, 3): container-frame positions (m); ``surface``, ``layer``
    (time, tracer): the tracers at the surface and carried by the flowing layer after each
    step (definitions: :mod:`granlab.mixing.tracers`).
    """
    from .mixing.tracers import return_intervals, time_fraction, visit_starts

    position = np.asarray(position, dtype=float)
    count = position.shape[1]
    intervals, per_tracer = return_intervals(surface, steps_per_revolution)
    flag_values = np.array([0, 1], dtype=np.int8)
    data = {
        "tracer_position": (("time", "tracer", "component"), position,
                            {"units": "m", "long_name": "tracer position after the step, container frame"}),
        "surface_fraction": ("tracer", time_fraction(surface),
                             {"units": "1",
                              "long_name": "fraction of the steps after which the tracer is at the surface"}),
        "layer_fraction": ("tracer", time_fraction(layer),
                           {"units": "1", "long_name": "fraction of the steps whose flowing layer carried the tracer"}),
        "surface_visits": ("tracer", np.array([len(k) for k in visit_starts(surface)], dtype=np.int32),
                           {"units": "1", "long_name": "number of visits to the surface that start after step 0"}),
        "surface_return_interval": ("surface_return", intervals,
                                    {"units": "revolution", "long_name": "time from the start of one visit of a tracer "
                                     "to the surface to the start of its next"}),
        "surface_return_count": ("tracer", per_tracer,
                                 {"long_name": "number of return intervals of each tracer, in order",
                                  "sample_dimension": "surface_return"}),
    }
    for name, (long_name, meanings) in TRACER_FLAGS.items():
        values = surface if name == "tracer_at_surface" else layer
        data[name] = (("time", "tracer"), np.asarray(values, dtype=bool),
                      {"long_name": long_name, "flag_values": flag_values, "flag_meanings": meanings})
    coords = {"tracer": ("tracer", np.arange(count, dtype=np.int32), {"units": "1", "long_name": "tracer number"})}
    attrs = {"tracers_config": json.dumps(config, sort_keys=True)}
    return {"coords": coords, "data": data, "attrs": attrs}


def build_dataset(scene, grid, open_frac, records: StepRecords, snapshot_steps, snapshots, extra_attrs=None,
                  species=None, tracers=None) -> xr.Dataset:
    """Assemble the run dataset from a finished loop's records and snapshots.

    ``species``: :func:`species_variables`; ``tracers``: :func:`tracer_variables`.
    """
    frame_steps = np.asarray(snapshot_steps, dtype=np.int32)
    coords = {
        "time": ("time", records.time, {"units": "rad", "long_name": ROTATION_ANGLE}),
        "x": ("x", grid.axis("x"), {"units": "m", "long_name": "cell centre x, container frame"}),
        "y": ("y", grid.axis("y"), {"units": "m", "long_name": "cell centre y, container frame"}),
        "z": ("z", grid.axis("z"), {"units": "m", "long_name": "cell centre z, container frame"}),
        "frame": ("frame", frame_steps, {"units": "1", "long_name": "step number of the fill snapshot"}),
        "frame_time": ("frame", records.time[frame_steps], {"units": "rad", "long_name": "rotation angle of the fill snapshot"}),
        "component": ("component", np.array(["x", "y", "z"]), {"long_name": "vector component, container frame"}),
    }
    data = {
        "fill": (
            ("frame", "z", "y", "x"),
            np.asarray(snapshots, dtype=np.float64),
            {"units": "1", "long_name": "material volume fraction of the cell (0..open_fraction)"},
        ),
        "open_fraction": (
            ("z", "y", "x"),
            np.asarray(open_frac, dtype=np.float64),
            {"units": "1", "long_name": "fraction of the cell inside the container"},
        ),
        "orientation": (
            ("time", "row", "col"),
            records.orientation,
            {"units": "1", "long_name": "rotation matrix from the container frame to the lab frame (lab z up)"},
        ),
        "up": (
            ("time", "component"),
            records.up,
            {"units": "1", "long_name": "upward unit vector in the container frame"},
        ),
    }
    for name, (units, long_name) in STEP_VARIABLES.items():
        attrs = {"units": units, "long_name": long_name} if units is not None else {"long_name": long_name}
        data[name] = ("time", getattr(records, name), {**attrs, **FLAGS.get(name, {})})

    created = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    attrs = {
        "Conventions": CONVENTIONS,
        "title": f"granlab run of scene {scene.name}",
        "source": f"granlab {__version__}",
        "history": f"{created} created by granlab {__version__}",
        "references": REFERENCE,
        "created": created,
        "scene_source": str(scene.source),
        "scene_config": scene.config_json(),
        "scene_sha256": scene.sha256,
        "container": scene.container.kind,
        "solver": scene.solver_kind,
        "gamma": scene.gamma,
        "n_steps": len(records.time) - 1,
        "steps_per_revolution": scene.steps_per_revolution,
        "grid_h": grid.h,
        "grid_origin": np.asarray(grid.origin, dtype=float),
        "container_volume": float(scene.container.volume),
        "host": platform.node(),
        "length_unit": "lengths are in the scene's length unit, written m; energies take rho g = 1",
        **versions(),
        **git_state(),
    }
    attrs.update(extra_attrs or {})
    for part in (species, tracers):
        if part is not None:
            coords.update(part["coords"])
            data.update(part["data"])
            attrs.update(part["attrs"])
    return xr.Dataset(data_vars=data, coords=coords, attrs=attrs)


def write_dataset(ds: xr.Dataset, path) -> Path:
    """Write ``ds`` as netCDF4 to ``path`` atomically: a temporary file in the same directory, then ``os.replace``.

    An interrupted write leaves no file at ``path`` (and an existing one untouched).
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    encoding = {name: {"_FillValue": None} for name in ds.coords}  # CF 2.5.1: no fill value on coordinates
    for name in ("fill", "open_fraction", "concentration", "tracer_position"):
        if name in ds:
            var = ds[name]
            encoding[name] = {"zlib": True, "complevel": 4, "shuffle": True}
            if name == "fill":
                encoding[name]["chunksizes"] = (1,) + tuple(var.shape[1:])
            if name == "concentration":
                encoding[name]["chunksizes"] = (1, 1) + tuple(var.shape[2:])
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    os.close(fd)
    try:
        ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


__all__ = ["StepRecords", "build_dataset", "species_variables", "tracer_variables", "write_dataset", "versions",
           "git_state"]
