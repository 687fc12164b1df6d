"""The time loop: one scene in, one run dataset out (the Python API of ``granlab run``).

::

    from granlab.scene import scene_from_dict
    from granlab.simulation import run_scene

    scene = scene_from_dict({"container": {"kind": "cylinder"}, "grid": {"n": 12},
                             "rotation": {"steps_per_revolution": 24, "revolutions": 0.5}})
    ds = run_scene(scene)          # an xarray.Dataset; nothing is written

Step ``k = 1..N`` turns gravity to ``up(t_k)``, ``t_k = 2 pi k / steps_per_revolution``,
and lets the solver relax the fill.  Per step the loop records the material volume, the
potential energy, the solver's dissipation and effort and the wall time; it keeps the fill
every ``output.every`` steps and always at the first and the last step.

With ``rotation.until = "periodic"`` the loop also keeps the fill at the end of every
period and stops at the first such end at which the run so far is periodic or steady by the
diagnostics' own test (:func:`granlab.diagnostics.periodicity`), ``rotation.revolutions``
being the most it turns: the run's last period is then a whole period of its periodic regime,
at the same phases as in a run that turns all the revolutions, so the diagnostics of the
last period (:func:`granlab.diagnostics.diagnose`) are those of the full run.  The dataset's
``until`` attribute says why it stopped.

Warnings a solver issues during a step (alg2 warns when it stops short of its
tolerances) are counted per step, not shown one by one: the dataset records the count and
the first message, and ``run_scene`` issues one summary warning at the end.
"""

from __future__ import annotations

import datetime
import inspect
import math
import sys
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import xarray as xr

from .dataset import StepRecords, build_dataset
from .geometry import Grid, open_fraction, require_resolved, settled_fill
from .scene import Scene, SceneError, scene_from_dict
from .solvers import solver_class
from .mixing.run import species_run
from .mixing.tracers import tracer_run


class SolverWarningSummary(RuntimeWarning):
    """Issued once at the end of a run whose solver warned during some steps."""


@dataclass
class Run:
    """Everything a scene builds before its first step."""

    scene: Scene
    grid: Grid
    open_frac: np.ndarray
    initial_fill: np.ndarray
    initial_level: float
    solver: object


def build_run(scene: Scene) -> Run:
    """Grid, open fractions, the settled initial fill and the solver of ``scene``.

    Problems that only show once the grid or the solver exist (a grid too coarse to hold
    the container, options the solver rejects) are raised as :class:`SceneError`.
    """
    grid = Grid.around(scene.container, scene.n)
    open_frac = open_fraction(scene.container, grid)
    try:
        require_resolved(grid, open_frac)
    except ValueError as e:
        raise SceneError(scene.source, "grid.n", str(e)) from None
    fill, level = settled_fill(open_frac, grid, scene.fill)
    cls = solver_class(scene.solver_kind)
    kwargs = dict(scene.solver_options)
    if "container" in inspect.signature(cls).parameters:  # the call: __init__ or, as for auto, __new__
        kwargs["container"] = scene.container
    try:
        solver = cls(grid, open_frac, scene.gamma, **kwargs)
    except (TypeError, ValueError) as e:
        raise SceneError(scene.source, "solver", f"{scene.solver_kind}: {e}") from None
    return Run(scene, grid, open_frac, fill, level, solver)


def _progress_bar(scene: Scene, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(
        total=scene.n_steps,
        unit="step",
        file=sys.stderr,
        desc=scene.name,
        dynamic_ncols=True,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} steps "
        "[{elapsed}<{remaining}, {rate_fmt}{postfix}]",
    )


def plugin_provenance(scene: Scene) -> dict[str, str]:
    """The package and version that provided the scene's container, schedule and solver (dataset attributes)."""
    from .plugins import registry

    reg = registry()
    out = {}
    for category, name in (("container", scene.config["container"]["kind"]), ("schedule", scene.config["rotation"]["kind"]),
                           ("solver", scene.solver_kind)):
        provider = reg.get(category, name).provider
        out[f"{category}_provider"] = f"{provider.package} {provider.version}".strip()
    return out


def _period_steps(scene: Scene) -> int:
    """The schedule's period in steps when the run stops once periodic (``rotation.until``), else 0."""
    if scene.until != "periodic":
        return 0
    return int(round(scene.schedule.period / scene.dt))  # a whole number: the scene checker made sure


def _periodic_so_far(scene: Scene, run: Run, records: StepRecords, k: int, snapshot_steps, snapshots) -> str:
    """The verdict of :func:`granlab.diagnostics.periodicity` on the run up to step ``k`` if periodic or steady,
    else ``""``."""
    from . import diagnostics

    kept = [s for s in snapshot_steps if s <= k]
    partial = build_dataset(scene, run.grid, run.open_frac, records.until(k), kept, np.stack(snapshots[:len(kept)]))
    verdict = diagnostics.periodicity(partial)
    if verdict.periodic_after_revolutions is None:
        return ""
    return f"stopped after {k / scene.steps_per_revolution:g} revolutions: {verdict.verdict}"


def _volume_and_moment(fill: np.ndarray, axes) -> tuple[float, np.ndarray]:
    """The material of ``fill`` and its first moment ``(sum fill x, sum fill y, sum fill z)``, in cell volumes (and
    metres): the potential energy of a step is the moment along ``up``, so that the height ``r . up`` of every cell need
    not be formed (two passes over the grid where that takes four and a grid-sized temporary)."""
    x, y, z = axes
    plane = fill.sum(axis=0)  # (y, x)
    return float(plane.sum()), np.array([plane.sum(axis=0) @ x, plane.sum(axis=1) @ y, fill.sum(axis=(1, 2)) @ z])


def _now() -> str:
    """The time now, UTC, ISO 8601 to the millisecond."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


def run_scene(scene: Scene | Mapping, progress=None) -> xr.Dataset:
    """Run ``scene`` (a :class:`Scene` or a scene dict) and return its run dataset.

    ``progress``: true shows a progress bar on stderr (steps, revolutions, time left);
    the default shows nothing.
    """
    if isinstance(scene, Mapping):
        scene = scene_from_dict(scene)
    start_time = _now()
    setup_start = time.perf_counter()
    run = build_run(scene)
    setup_seconds = time.perf_counter() - setup_start

    grid, n_steps, spr = run.grid, scene.n_steps, scene.steps_per_revolution
    cell = grid.h**3
    axes = tuple(a.ravel() for a in grid.centres())  # x, y, z of the cell centres along each grid axis
    records = StepRecords.empty(n_steps)
    snapshot_steps = sorted(set(range(0, n_steps + 1, scene.output_every)) | {n_steps})
    period_steps = _period_steps(scene)
    if period_steps:
        snapshot_steps = sorted(set(snapshot_steps) | set(range(0, n_steps + 1, period_steps)))
    snapshot_set = set(snapshot_steps)
    stop_reason = ""
    snapshots = []
    warning_count = 0
    first_warning = ""

    def record(k, t, up, fill, result, seconds):
        records.time[k] = t
        records.orientation[k] = scene.schedule.orientation(t)
        records.up[k] = up
        volume, moment = _volume_and_moment(fill, axes)
        records.material_volume[k] = volume * cell
        records.potential_energy[k] = float(moment @ up) * cell
        if result is not None:
            records.dissipation[k] = result.dissipation * grid.h**4
            records.solver_iterations[k] = result.iterations
            records.solver_residual[k] = result.residual
            records.solver_converged[k] = bool(result.converged)
            records.moved_volume[k] = result.moved * cell
        records.wall_seconds[k] = seconds
        if k in snapshot_set:
            snapshots.append(fill.copy())

    fill = run.initial_fill.copy()
    species = species_run(scene, run)  # None without [species]
    tracers = tracer_run(scene, run, species)  # None without [tracers]; riding the species' layer with them
    record(0, 0.0, np.asarray(scene.schedule.up(0.0), dtype=float), fill, None, 0.0)
    if species is not None:
        species.keep(fill.ravel()[species.index])
    bar = _progress_bar(scene, bool(progress))
    loop_start = time.perf_counter()
    try:
        for k in range(1, n_steps + 1):
            t = 2.0 * math.pi * k / spr
            up = np.asarray(scene.schedule.up(t), dtype=float)
            start = time.perf_counter()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                result = run.solver.step(fill, up)
            seconds = time.perf_counter() - start
            if caught:
                warning_count += 1
                if not first_warning:
                    first_warning = f"step {k}: {caught[0].message}"
            fill = result.fill
            record(k, t, up, fill, result, seconds)
            if species is not None:
                species.after_step(k, fill, k in snapshot_set)
            if tracers is not None:
                tracers.after_step(k, fill, up)
            if bar is not None:
                bar.update(1)
                if k % 10 == 0 or k == n_steps:
                    text = f"rev {k / spr:.2f}/{scene.revolutions:g}"
                    if warning_count:
                        text += f", {warning_count} steps warned"
                    bar.set_postfix_str(text, refresh=False)
            if period_steps and k % period_steps == 0 and k < n_steps:
                stop_reason = _periodic_so_far(scene, run, records, k, snapshot_steps, snapshots)
                if stop_reason:
                    records = records.until(k)
                    snapshot_steps = [s for s in snapshot_steps if s <= k]
                    break
    finally:
        if bar is not None:
            bar.close()
    loop_seconds = time.perf_counter() - loop_start
    end_time = _now()

    ds = build_dataset(
        scene,
        grid,
        run.open_frac,
        records,
        snapshot_steps,
        np.stack(snapshots),
        extra_attrs={
            "initial_level": run.initial_level,
            "start_time": start_time,
            "end_time": end_time,
            "wall_time_seconds": time.perf_counter() - setup_start,
            "setup_seconds": setup_seconds,
            "loop_seconds": loop_seconds,
            "solver_warning_steps": warning_count,
            "solver_first_warning": first_warning,
            "until": stop_reason or f"turned all {scene.revolutions:g} revolutions",
            **plugin_provenance(scene),
        },
        species=None if species is None else species.dataset_part(records, cell),
        tracers=None if tracers is None else tracers.dataset_part(),
    )
    if warning_count:
        warnings.warn(
            f"{scene.solver_kind}: {warning_count} of {len(records.time) - 1} steps warned; first at {first_warning}",
            SolverWarningSummary,
            stacklevel=2,
        )
    return ds
