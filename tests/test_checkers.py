"""granlab.testing's checkers for each plugin kind pass granlab's own kinds and fail broken ones; surface_series.

Each checker is run on the built-in kinds (which keep the contract) and on a small
variant that breaks one clause, which it must reject with an AssertionError naming it.
"""

from __future__ import annotations

import types
from dataclasses import dataclass

import numpy as np
import pytest

import granlab
from granlab import testing
from granlab.mixing.patterns import BUILTIN_PATTERNS, Halves
from granlab.plugins import ReportKind, ReportOutcome, registered
from granlab.schedules import FixedAxis, Sequence, WobbledAxis
from granlab.solvers import StepResult, solver_class


@pytest.mark.parametrize("schedule", [FixedAxis(axis=(1.0, 1.0, 0.0)), WobbledAxis(), Sequence()],
                         ids=lambda s: s.kind)
def test_the_builtin_schedules_pass(schedule):
    testing.check_schedule(schedule)


@dataclass(frozen=True)
class _Shifted(FixedAxis):
    """Starts a quarter turn on: orientation(0) is not the identity."""

    kind = "shifted"

    def orientation(self, t):
        return super().orientation(t + 1.0)


@dataclass(frozen=True)
class _WrongUp(FixedAxis):
    kind = "wrong_up"

    def up(self, t):
        return self.orientation(t) @ np.array([0.0, 0.0, 1.0])  # R, not R^T


@dataclass(frozen=True)
class _WrongPeriod(FixedAxis):
    kind = "wrong_period"

    @property
    def period(self):
        return np.pi


@dataclass(frozen=True)
class _Jumping(FixedAxis):
    """A quarter turn away at the instant t = 3 pi, as a piecewise schedule's round-off at a segment's end can be."""

    kind = "jumping"

    def orientation(self, t):
        return super().orientation(t + (np.pi / 2 if abs(t - 3 * np.pi) < 1e-9 else 0.0))


@pytest.mark.parametrize("schedule, message", [(_Shifted(), "orientation\\(0\\) must be the identity"),
                                               (_WrongUp(axis=(1.0, 0.0, 0.0)), "up\\("),
                                               (_WrongPeriod(), "orientation\\(t \\+ period\\) differs"),
                                               (_Jumping(), "a jump")])
def test_a_broken_schedule_fails(schedule, message):
    with pytest.raises(AssertionError, match=message):
        testing.check_schedule(schedule)


@pytest.mark.parametrize("kind", ["newton", "alg2"])
def test_the_builtin_solvers_pass(kind):
    measured = testing.check_solver(solver_class(kind))
    assert measured.mass_error <= 1e-12 and measured.moved_at_rest <= 1e-6 and measured.moved > 0.1


class _Leaky:
    """Loses a thousandth of the material each step the drum is turned."""

    def __init__(self, grid, open_frac, gamma):
        pass

    def step(self, fill, up):
        return StepResult(fill if up[2] > 0.999 else fill * 0.999, 1, 0.0, 0.0, 0.0)


class _Still:
    """Moves nothing, whatever the drum does."""

    def __init__(self, grid, open_frac, gamma):
        pass

    def step(self, fill, up):
        return StepResult(fill.copy(), 1, 0.0, 0.0, 0.0)


class _Overfull(_Still):
    def step(self, fill, up):
        return StepResult(fill * 2.0, 1, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("cls, message", [(_Leaky, "changed the material"), (_Still, "moved only"),
                                          (_Overfull, "leaves 0..open_frac")])
def test_a_broken_solver_fails(cls, message):
    with pytest.raises(AssertionError, match=message):
        testing.check_solver(cls)


@pytest.mark.parametrize("kind", sorted(BUILTIN_PATTERNS))
def test_the_builtin_patterns_pass(kind):
    volumes = testing.check_species_pattern(BUILTIN_PATTERNS[kind]())
    assert volumes.shape[0] == BUILTIN_PATTERNS[kind]().count


def test_every_species_is_asked_for_only_when_wanted():
    octants = BUILTIN_PATTERNS["octants"]()
    with pytest.raises(AssertionError, match=r"species \['\+--', '\+-\+', '\+\+-', '\+\+\+'\] get no material"):
        testing.check_species_pattern(octants, every_species=True)
    testing.check_species_pattern(octants, fill=0.9, every_species=True)


@dataclass(frozen=True)
class _Miscounted(Halves):
    kind = "miscounted"
    names = ("only",)


@dataclass(frozen=True)
class _OutOfRange(Halves):
    kind = "out_of_range"

    def labels(self, points, fill):
        return super().labels(points, fill) + 1


@dataclass(frozen=True)
class _Random(Halves):
    kind = "random"

    def labels(self, points, fill):
        return np.random.default_rng().integers(0, 2, fill.shape)


@dataclass(frozen=True)
class _Floats(Halves):
    kind = "floats"

    def labels(self, points, fill):
        return super().labels(points, fill).astype(float)


@pytest.mark.parametrize("pattern, message", [(_Miscounted(), "count is 2 but names has 1"),
                                              (_OutOfRange(), "labels must be in 0..1"),
                                              (_Random(), "not deterministic"),
                                              (_Floats(), "labels must be integers")])
def test_a_broken_pattern_fails(pattern, message):
    with pytest.raises(AssertionError, match=message):
        testing.check_species_pattern(pattern)


def _report_plugin(writer):
    hook = granlab.hookimpl(lambda: [ReportKind(name="probe", writer=writer, doc="a test")])
    return types.SimpleNamespace(granlab_reports=hook)


def test_a_report_that_keeps_the_contract_passes_and_one_that_writes_into_the_store_fails(tmp_path):
    from granlab.reports import html as H

    def honest(study, store, out_dir, progress):
        def build(folder):
            H.write_summary(folder, H.summary_head("granlab probe", study, store))

        return ReportOutcome(H.write_folder(out_dir, build))

    def meddling(study, store, out_dir, progress):
        (store.path / "note.txt").write_text("a report must not write here")
        return honest(study, store, out_dir, progress)

    with registered(_report_plugin(honest)):
        outcome = testing.check_report("probe", tmp_path / "honest")
    assert (outcome.folder / "summary.json").is_file()
    with registered(_report_plugin(meddling)):
        with pytest.raises(AssertionError, match="writing the report changed the store"):
            testing.check_report("probe", tmp_path / "meddling")


def test_surface_series_is_diagnoses_fit_at_every_snapshot(tmp_path):
    """surface_series repeats diagnose's per-snapshot fit (same function) at every frame, the first included."""
    from granlab.diagnostics import diagnose, surface_series
    from granlab.scene import load_scene
    from granlab.simulation import run_scene

    ds = run_scene(load_scene("pyramid_diag", overrides=["grid.n=8", "rotation.steps_per_revolution=12",
                                                         "rotation.revolutions=1"]))
    series = surface_series(ds)
    assert series.sizes["frame"] == ds.sizes["frame"] == 13
    phase = diagnose(ds).phase
    np.testing.assert_array_equal(series.inclination_deg.values[phase.frame_index], phase.inclination_deg)
    np.testing.assert_array_equal(series.curvature.values[phase.frame_index], phase.curvature)
    np.testing.assert_array_equal(series.frame_time.values, ds.frame_time.values)
    assert series.inclination_deg.values[0] == pytest.approx(0.0, abs=1e-9)  # settled: the surface is level
