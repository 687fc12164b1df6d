"""A whole study as one dataset: :func:`open_study` and :func:`records`.

``open_study(source)`` gathers the runs of a study from its result store into one
``xarray.Dataset`` whose dimensions are the swept keys: a product sweep of
``material.fill`` (3 values) and ``container.kind`` (2) gives dimensions
``material.fill`` and ``container.kind`` of sizes 3 and 2, with the swept values as their
coordinates; a zip sweep, or runs that do not fill a product, share one ``run``
dimension with each key as a coordinate along it.  A linked key (``"grid.n,
rotation.steps_per_revolution"``) is one dimension named after its first key, the others
coordinates along it; a swept section (``container = [{...}, {...}]``) is a dimension whose
values are the tables as canonical JSON.

It holds, per run, the per-step series of the run dataset along ``step`` (``time``, the
rotation angle in rad, is a coordinate when every run has the same steps, else a
variable; shorter runs are padded with NaN), the scalar diagnostics of
:func:`granlab.diagnostics.diagnose` (``inclination_mean_deg``, ``curvature_mean``,
``periodic_after_revolutions``, ... and ``verdict``), and the run's ``key``, ``status``
and wall time; a run that is not complete in the store (missing, failed, broken) is
NaN there and says so in ``status``.  ``fills=True`` adds ``fill(..., frame, z, y, x)``
read lazily with dask (one chunk per snapshot; nothing is read until it is computed),
when every run has the same grid.

``source`` is a study file (its runs and store as ``granlab study`` resolves them, with
the same ``overrides``) or a store folder (every run recorded there, or those of one
``study`` name).  :func:`records` is the store's index as a ``pandas.DataFrame``, one row
per run, without opening any dataset.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .dataset import STEP_VARIABLES
from .scene import canonical_json
from .store import Store, StoreError
from .study import linked_keys

#: scalar diagnostics kept per run (granlab.diagnostics.diagnose's ``scalars``)
DIAGNOSTICS = (
    "period_revolutions", "periodic_after_revolutions", "distance_last", "distance_tolerance",
    "inclination_mean_deg", "inclination_min_deg", "inclination_max_deg",
    "curvature_mean", "curvature_min", "curvature_max",
    "dissipation_per_period", "potential_energy_mean", "mass_drift",
    "solver_iterations_mean", "solver_unconverged_steps", "wall_seconds_per_step",
)

#: units of the diagnostics above (CF strings; "deg" for degrees)
DIAGNOSTIC_UNITS = {
    "period_revolutions": "1", "periodic_after_revolutions": "1", "distance_last": "1", "distance_tolerance": "1",
    "inclination_mean_deg": "degree", "inclination_min_deg": "degree", "inclination_max_deg": "degree",
    "curvature_mean": "m-1", "curvature_min": "m-1", "curvature_max": "m-1",
    "dissipation_per_period": "m4", "potential_energy_mean": "m4", "mass_drift": "1",
    "solver_iterations_mean": "1", "solver_unconverged_steps": "1", "wall_seconds_per_step": "s",
}

#: what a diagnostic's sign means, where it has one (the variable's ``comment``)
DIAGNOSTIC_COMMENTS = {
    name: ("curvature kappa of the free surface over the last period, in the paper's sign: kappa = -(1/2) div n "
           "with n the normal out of the material; kappa > 0 convex (a bowl, the flow converges), kappa < 0 "
           "concave (a hump, the flow diverges)")
    for name in ("curvature_mean", "curvature_min", "curvature_max")
}


class ResultsError(ValueError):
    """A source that cannot be read as a study: names it and what is allowed."""


@dataclass
class Axis:
    """One dimension of the study: its name, the keys it carries, and their values in order."""

    name: str
    keys: list[str]
    values: list[tuple]  # one tuple (a value per key) per position


@dataclass
class Runs:
    """The runs of a study in their store: keys, swept values, records, and the layout."""

    name: str
    store: Store
    keys: list[str]
    swept: list[dict]
    records: list[dict | None]
    axes: list[Axis] | None  # None: one ``run`` dimension
    sweep_keys: list[str] = field(default_factory=list)
    mode: str = "product"


# -- sources -------------------------------------------------------------------------------


def _coord_value(value):
    """A swept value as a coordinate value: numbers and strings as they are, tables and lists as JSON."""
    if isinstance(value, (bool, int, float, str)):
        return value
    return canonical_json(value)


def _from_study(path: Path, overrides, store, verify: bool) -> Runs:
    from .study import load_study

    study = load_study(path, overrides=overrides)
    store = store if isinstance(store, Store) else Store(store or study.store_path, verify=verify)
    keys = [store.key(scene) for scene in study.runs]
    swept = [dict(scene.swept) for scene in study.runs]
    axes = None
    if study.sweep and study.mode == "product":
        axes = []
        for key, values in study.sweep.items():
            parts = linked_keys(key)
            rows = [tuple(_coord_value(v) for v in (value if len(parts) > 1 else [value])) for value in values]
            axes.append(Axis(parts[0], parts, rows))
    return Runs(study.name, store, keys, swept, [store.record(k) for k in keys], axes,
                sweep_keys=[p for k in study.sweep for p in linked_keys(k)], mode=study.mode)


def _from_store(path: Path, study: str | None, verify: bool) -> Runs:
    store = Store(path, verify=verify)
    records = store.records()
    if not records:
        raise ResultsError(f"{path}: no runs recorded in this store (run `granlab study FILE.toml` first)")
    names = sorted({r.get("study", "") for r in records})
    if study is None and len(names) > 1:
        raise ResultsError(f"{path}: holds runs of several studies ({', '.join(repr(n) for n in names)}); "
                           "name one with study=...")
    if study is not None:
        records = [r for r in records if r.get("study", "") == study]
        if not records:
            raise ResultsError(f"{path}: no runs of study {study!r}; studies here: {', '.join(map(repr, names))}")
    swept = [dict(r.get("swept") or {}) for r in records]
    sweep_keys = sorted({k for s in swept for k in s})
    order, axes = _product_layout(swept, sweep_keys)
    records = [records[i] for i in order]
    return Runs(study if study is not None else names[0], store, [r["key"] for r in records],
                [swept[i] for i in order], records, axes, sweep_keys=sweep_keys,
                mode="product" if axes is not None else "zip")


def _product_layout(swept: list[dict], sweep_keys: list[str]) -> tuple[list[int], list[Axis] | None]:
    """Runs in product order and the axes, when their swept values fill a product exactly; else (order, None)."""
    index = list(range(len(swept)))
    if not sweep_keys or any(set(s) != set(sweep_keys) for s in swept):
        return index, None
    values = {k: sorted({_coord_value(s[k]) for s in swept}, key=_sort_key) for k in sweep_keys}
    positions = {tuple(values[k].index(_coord_value(s[k])) for k in sweep_keys): i for i, s in enumerate(swept)}
    shape = [len(values[k]) for k in sweep_keys]
    if len(positions) != len(swept) or len(swept) != int(np.prod(shape)):
        return index, None
    order = [positions[p] for p in np.ndindex(*shape)]
    return order, [Axis(k, [k], [(v,) for v in values[k]]) for k in sweep_keys]


def _sort_key(value):
    return (isinstance(value, str), value if not isinstance(value, str) else str(value))


def _runs(source, study, overrides, store, verify) -> Runs:
    if isinstance(source, Store):
        return _from_store(source.path, study, verify or source.verify)
    path = Path(source).expanduser()
    if path.is_dir():
        return _from_store(path, study, verify)
    if path.is_file():
        return _from_study(path, overrides, store, verify)
    raise ResultsError(f"{source}: no such study file or store folder")


# -- records --------------------------------------------------------------------------------


def records(source, study: str | None = None, overrides=(), store=None, verify: bool = False):
    """The runs of ``source`` (a study file or a store folder) as a ``pandas.DataFrame``, one row per run.

    Columns: ``key``, ``status`` (complete, failed, broken, interrupted, running, or
    "not in the store"), ``name``, ``study``, one column per swept key, ``container``,
    ``n``, ``steps_per_revolution``, ``revolutions``, ``solver``, ``wall_seconds``,
    ``file_size`` (bytes), ``error``.  No dataset is opened (a damaged one is found by its
    size and header, or its checksum with ``verify``).
    """
    import pandas as pd

    found = _runs(source, study, overrides, store, verify)
    rows = []
    for key, swept, record in zip(found.keys, found.swept, found.records):
        record = record or {}
        config = record.get("config") or {}
        rows.append({
            "key": key,
            "status": record.get("status", "not in the store"),
            "name": record.get("name"),
            "study": record.get("study", found.name),
            **{k: _coord_value(swept.get(k)) if k in swept else None for k in found.sweep_keys},
            "container": (config.get("container") or {}).get("kind"),
            "n": (config.get("grid") or {}).get("n"),
            "steps_per_revolution": (config.get("rotation") or {}).get("steps_per_revolution"),
            "revolutions": (config.get("rotation") or {}).get("revolutions"),
            "solver": (config.get("solver") or {}).get("kind"),
            "wall_seconds": record.get("wall_seconds"),
            "file_size": record.get("file_size"),
            "error": record.get("error"),
        })
    return pd.DataFrame(rows)


# -- open_study -------------------------------------------------------------------------------


def open_study(source, study: str | None = None, overrides=(), store=None, fills: bool = False,
               diagnostics: bool = True, verify: bool = False):
    """The runs of ``source`` (a study file or a store folder) as one ``xarray.Dataset`` (module doc).

    ``study`` picks one study's runs in a store that holds several; ``overrides`` are the
    ``--set`` strings the study ran with; ``store`` replaces the study file's store
    folder; ``fills`` adds the fill snapshots lazily (dask); ``diagnostics`` (default)
    computes each run's scalar diagnostics, which reads its snapshots once; ``verify``
    checks every dataset against its recorded SHA-256.
    """
    import xarray as xr

    found = _runs(source, study, overrides, store, verify)
    per_run = [_run_data(found.store, key, record, diagnostics) for key, record in zip(found.keys, found.records)]
    steps = max((len(d["time"]) for d in per_run if d), default=0)
    variables = _stack_series(per_run, steps)
    if diagnostics:
        variables.update(_stack_diagnostics(per_run))
    variables["status"] = ("run", np.array([(r or {}).get("status", "not in the store") for r in found.records]),
                           {"long_name": "the run's status in the store"})
    variables["run_wall_seconds"] = ("run", np.array([float((r or {}).get("wall_seconds", np.nan) or np.nan)
                                                      for r in found.records]),
                                     {"units": "s", "long_name": "wall-clock time of the whole run"})
    coords = {"key": ("run", np.array(found.keys), {"long_name": "the run's key in the result store"}),
              "step": ("step", np.arange(steps), {"long_name": "step number (0: the initial state)"})}
    times = [d["time"] for d in per_run if d]
    if times and all(len(t) == steps and np.array_equal(t, times[0]) for t in times):
        coords["time"] = ("step", times[0], {"units": "rad", "long_name": "rotation angle of the container"})
        variables.pop("time")
    ds = xr.Dataset(variables, coords=coords)
    if fills:
        ds = ds.merge(_fills(found, per_run))
    ds = _layout(ds, found)
    ds.attrs.update(study=found.name, store=str(found.store.path), sweep_mode=found.mode,
                    sweep_keys=json.dumps(found.sweep_keys),
                    runs_complete=int(sum((r or {}).get("status") == "complete" for r in found.records)),
                    runs=len(found.keys))
    return ds


def _run_data(store: Store, key: str, record: dict | None, diagnostics: bool) -> dict | None:
    """One complete run's series (and diagnostics) as numpy arrays; None for a run that is not complete."""
    if not record or record.get("status") != "complete":
        return None
    try:
        ds = store.open(key)
    except StoreError:
        return None
    with ds:
        out = {"time": np.asarray(ds.time.values, dtype=float),
               **{name: np.asarray(ds[name].values, dtype=float) for name in STEP_VARIABLES if name in ds},
               "grid": (tuple(ds.fill.shape[1:]), ds.x.values, ds.y.values, ds.z.values),
               "path": store.path_for(key)}
        if diagnostics:
            from .diagnostics import diagnose

            out["diagnostics"] = diagnose(ds.load()).scalars
    return out


def _pad(values: np.ndarray, length: int) -> np.ndarray:
    out = np.full(length, np.nan)
    out[: len(values)] = values
    return out


def _stack_series(per_run: list, steps: int) -> dict:
    from .dataset import ROTATION_ANGLE

    variables = {}
    series = {"time": ("rad", ROTATION_ANGLE),
              **{name: (units or "1", long_name) for name, (units, long_name) in STEP_VARIABLES.items()}}
    for name, (units, long_name) in series.items():
        rows = [_pad(d[name], steps) if d and name in d else np.full(steps, np.nan) for d in per_run]
        attrs = {"units": units, "long_name": long_name}
        if name == "solver_converged":
            attrs = {"long_name": long_name + " (1 yes, 0 no, NaN no such step)"}
        variables[name] = (("run", "step"), np.array(rows).reshape(len(per_run), steps), attrs)
    return variables


def _stack_diagnostics(per_run: list) -> dict:
    variables = {}
    for name in DIAGNOSTICS:
        values = [(d["diagnostics"].get(name) if d else None) for d in per_run]
        variables[name] = ("run", np.array([np.nan if v is None else float(v) for v in values]),
                           {"units": DIAGNOSTIC_UNITS[name], "long_name": f"diagnostic {name} (granlab.diagnostics)",
                            **({"comment": DIAGNOSTIC_COMMENTS[name]} if name in DIAGNOSTIC_COMMENTS else {})})
    variables["verdict"] = ("run", np.array([d["diagnostics"]["verdict"] if d else "" for d in per_run]),
                            {"long_name": "periodicity verdict"})
    return variables


def _fills(found: Runs, per_run: list):
    """``fill(run, frame, z, y, x)`` and ``frame_step(run, frame)``, lazily (dask), padded with NaN."""
    import dask.array as da
    import xarray as xr

    present = [d for d in per_run if d]
    if not present:
        raise ResultsError(f"{found.store.path}: no complete run to read fills from")
    shape, x, y, z = present[0]["grid"]
    if any(d["grid"][0] != shape or not np.allclose(d["grid"][1], x) for d in present):
        raise ResultsError(f"{found.store.path}: fills=True needs one grid for every run; these runs have "
                           f"{len({d['grid'][0] for d in present})} grids (open each with Store.open instead)")
    opened = [xr.open_dataset(d["path"], engine="netcdf4", chunks={"frame": 1}) if d else None for d in per_run]
    frames = max(len(o.frame) for o in opened if o is not None)
    blocks, steps = [], []
    for o in opened:
        if o is None:
            blocks.append(da.full((frames, *shape), np.nan, chunks=(1, *shape)))
            steps.append(np.full(frames, np.nan))
            continue
        fill = o.fill.data
        if fill.shape[0] < frames:
            pad = da.full((frames - fill.shape[0], *shape), np.nan, chunks=(1, *shape))
            fill = da.concatenate([fill, pad])
        blocks.append(fill)
        steps.append(_pad(o.frame.values.astype(float), frames))
    return xr.Dataset(
        {"fill": (("run", "frame", "z", "y", "x"), da.stack(blocks),
                  {"units": "1", "long_name": "material volume fraction of the cell (NaN: no such snapshot)"}),
         "frame_step": (("run", "frame"), np.array(steps), {"long_name": "step number of the fill snapshot"})},
        coords={"x": ("x", x, {"units": "m"}), "y": ("y", y, {"units": "m"}), "z": ("z", z, {"units": "m"})},
    )


def _layout(ds, found: Runs):
    """Put the ``run`` dimension into the sweep's dimensions (product), or label it with the swept keys (zip)."""
    import xarray as xr

    if found.axes is None:
        for k in found.sweep_keys:
            ds = ds.assign_coords({k: ("run", [_coord_value(s.get(k)) for s in found.swept])})
        return ds
    shape = tuple(len(a.values) for a in found.axes)
    dims = tuple(a.name for a in found.axes)
    out = {}
    for name, var in ds.variables.items():
        if "run" not in var.dims:
            continue
        rest = var.dims[1:]
        out[name] = (dims + rest, var.data.reshape(shape + var.shape[1:]), var.attrs)
    coords = {name: ds[name] for name in ds.coords if "run" not in ds[name].dims}
    for axis in found.axes:
        for j, key in enumerate(axis.keys):
            coords[key] = (axis.name, [row[j] for row in axis.values], {"long_name": f"swept scene key {key}"})
    data = {k: v for k, v in out.items() if k not in ("key",)}
    result = xr.Dataset(data, coords=coords)
    return result.assign_coords(key=(dims, out["key"][1], out["key"][2]))


__all__ = ["open_study", "records", "ResultsError", "DIAGNOSTICS"]
