"""Rotation schedules: fixed, wobbled and sequenced axes, their kinematics and periods, in scenes and runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granlab import testing
from granlab.scene import SceneError, scene_from_dict
from granlab.schedules import FixedAxis, ScheduleError, Segment, Sequence, WobbledAxis, rotation_matrix
from granlab.simulation import run_scene

E_Z = np.array([0.0, 0.0, 1.0])

SCHEDULES = [
    FixedAxis((0.0, 1.0, 0.0)),
    FixedAxis((1.0, 1.0, 0.3)),
    WobbledAxis(beta=12.0, ratio=0.25, mode="rock"),
    WobbledAxis(beta=12.0, ratio=0.25, mode="precess", towards=(1.0, 0.0, 0.0)),
    WobbledAxis(axis=(1.0, 0.0, 0.0), beta=30.0, ratio=-1.5, mode="precess", towards=(0.0, 1.0, 1.0)),
    Sequence(),
    Sequence(({"axis": (0, 0, 1), "angle": 45}, {"axis": (1, 0, 0), "angle": 30}, {"axis": (0, 1, 0), "angle": 60})),
]
IDS = ["fixed", "fixed-tilted", "rock", "precess", "precess-retro", "sequence", "sequence3"]


def angular_velocity_from(schedule, t, dt=1e-6):
    """omega with dR/dt = [omega]x R, lab frame, by central differences."""
    dR = (schedule.orientation(t + dt) - schedule.orientation(t - dt)) / (2 * dt)
    W = dR @ schedule.orientation(t).T
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2


@pytest.mark.parametrize("schedule", SCHEDULES, ids=IDS)
def test_orientations_are_rotations_from_the_identity_and_up_follows(schedule):
    assert np.allclose(schedule.orientation(0.0), np.eye(3))
    for t in np.linspace(0, 13, 29):
        R = schedule.orientation(t)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
        assert np.allclose(schedule.up(t), R.T @ E_Z)


@pytest.mark.parametrize("schedule", SCHEDULES, ids=IDS)
def test_the_stated_period_repeats_the_orientation(schedule):
    T = schedule.period
    if schedule is SCHEDULES[-1]:  # 45 degrees about z, 30 about x, 60 about y: a net turn of no finite order
        assert T is None
        assert not np.allclose(schedule.orientation(1000 * schedule.cycle), np.eye(3), atol=1e-6)
        return
    assert T is not None and T > 0
    for t in (0.3, 1.7, 4.1):
        assert np.allclose(schedule.orientation(t + T), schedule.orientation(t), atol=1e-9), t


def test_fixed_axis_is_unchanged():
    s = FixedAxis((0.0, 1.0, 1.0))
    assert s.period == 2 * math.pi
    assert np.allclose(s.orientation(0.7), rotation_matrix((0, 1, 1), 0.7))


@pytest.mark.parametrize("schedule", SCHEDULES[2:5], ids=IDS[2:5])
def test_wobble_kinematics_spin_about_the_current_axis_plus_the_axis_motion(schedule):
    for t in (0.2, 1.0, 2.5, 7.0):
        np.testing.assert_allclose(angular_velocity_from(schedule, t), schedule.angular_velocity(t), atol=1e-7)
        # the container's own axis is the spin axis, wherever it has moved
        np.testing.assert_allclose(schedule.orientation(t) @ schedule._unit, schedule.spin_axis(t), atol=1e-12)


def test_precession_keeps_the_axis_on_its_cone_and_rocking_in_its_plane():
    pre = WobbledAxis(beta=12.0, ratio=0.25, mode="precess", towards=(1.0, 0.0, 0.0))
    m = pre.mean_axis
    assert abs(m[2]) < 1e-15  # leaning sideways: the mean axis stays horizontal
    rock = WobbledAxis(beta=12.0, ratio=0.25, mode="rock")
    for t in np.linspace(0, 8 * math.pi, 17):
        assert math.degrees(math.acos(np.clip(pre.spin_axis(t) @ m, -1, 1))) == pytest.approx(12.0)
        a = rock.spin_axis(t)
        assert a[0] == pytest.approx(0.0, abs=1e-15)  # in the y-z plane
        assert math.degrees(math.asin(a[2])) == pytest.approx(12.0 * math.sin(0.25 * t))


def test_periods():
    assert WobbledAxis(ratio=0.25).period == pytest.approx(8 * math.pi)
    assert WobbledAxis(ratio=1.5).period == pytest.approx(4 * math.pi)
    assert WobbledAxis(ratio=math.sqrt(2)).period is None
    assert WobbledAxis(ratio=math.sqrt(2), beta=0.0).period == pytest.approx(2 * math.pi)
    default = Sequence()
    assert default.cycle == pytest.approx(math.pi)
    assert math.degrees(math.acos((np.trace(default.cycle_rotation) - 1) / 2)) == pytest.approx(120.0)
    assert default.period == pytest.approx(3 * math.pi)
    assert Sequence(({"axis": [0, 1, 0], "angle": 90}, {"axis": [0, 1, 0], "angle": 90})).period == pytest.approx(
        2 * math.pi)
    assert Sequence(({"axis": [0, 1, 0], "angle": 57.3}, {"axis": [1, 0, 0], "angle": 57.3})).period is None


def test_sequence_rotates_about_lab_fixed_axes_in_turn():
    s = Sequence(({"axis": [0, 0, 1], "angle": 90}, {"axis": [1, 0, 0], "angle": 90}))
    half = math.pi / 2
    assert np.allclose(s.orientation(half / 2), rotation_matrix((0, 0, 1), half / 2))
    assert np.allclose(s.orientation(half + 0.3), rotation_matrix((1, 0, 0), 0.3) @ rotation_matrix((0, 0, 1), half))
    assert np.allclose(s.angular_velocity(0.1), [0, 0, 1]) and np.allclose(s.angular_velocity(half + 0.1), [1, 0, 0])
    C = s.cycle
    assert np.allclose(s.orientation(2 * C + 0.4), s.orientation(0.4) @ np.linalg.matrix_power(s.cycle_rotation, 2))
    assert s.segments == (Segment((0.0, 0.0, 1.0), 90.0), Segment((1.0, 0.0, 0.0), 90.0))
    assert hash(s) == hash(Sequence(({"axis": [0, 0, 2], "angle": 90.0}, {"axis": [1, 0, 0], "angle": 90})))



@pytest.mark.parametrize("angles", [(90.0, 90.0), (45.0, 45.0), (180.0, 90.0), (30.0, 60.0)])
@pytest.mark.parametrize("steps", [24, 60, 360])
def test_a_sequence_turns_by_one_step_angle_at_every_step_across_its_segments_ends(angles, steps):
    """Each segment turns at unit rate about its axis, so a run's step (t = 2 pi k / steps) turns the container by the
    step's angle, also where a step ends on a segment's or a cycle's end: there ``t / cycle`` can round up to a whole
    number while ``t - cycles * cycle`` is just below zero (90/90 at 360 steps: step 3060; 45/45 at 60 steps: 1065),
    which once took the segment index -1 and turned the container a segment's angle away for one step."""
    s = Sequence(({"axis": [1, 0, 0], "angle": angles[0]}, {"axis": [0, 1, 0], "angle": angles[1]}))
    testing.check_schedule(s, max_rate=1 + 1e-6, steps_per_revolution=(steps,), revolutions=20)
    assert s.segment_at(2.0 * math.pi * 3060 / 360) in (0, 1)


def test_scenes_with_the_new_schedules_resolve_and_run():
    base = {"container": {"kind": "sphere", "radius": 0.5}, "grid": {"n": 8}}
    scene = scene_from_dict({**base, "rotation": {"kind": "wobbled_axis", "mode": "precess", "beta": 5,
                                                  "towards": [1, 0, 0], "steps_per_revolution": 12,
                                                  "revolutions": 0.25}})
    assert scene.config["rotation"] == {"kind": "wobbled_axis", "axis": [0.0, 1.0, 0.0], "beta": 5.0, "ratio": 0.25,
                                        "mode": "precess", "towards": [1.0, 0.0, 0.0], "origin": [0.0, 0.0, 0.0],
                                        "revolutions": 0.25, "steps_per_revolution": 12}
    ds = run_scene(scene)
    for k in (1, 3):
        np.testing.assert_allclose(ds.orientation.values[k], scene.schedule.orientation(ds.time.values[k]))
    seq = scene_from_dict({**base, "rotation": {"kind": "sequence", "segments": [{"axis": [0, 1, 0], "angle": 45},
                                                                                {"axis": [1, 0, 0], "angle": 45}],
                                                "steps_per_revolution": 16, "revolutions": 0.25}})
    assert seq.config["rotation"]["segments"] == [{"axis": [0, 1, 0], "angle": 45}, {"axis": [1, 0, 0], "angle": 45}]
    ds = run_scene(seq)
    np.testing.assert_allclose(ds.up.values[-1], seq.schedule.up(math.pi / 2))
    volume = ds.material_volume.values
    assert abs(volume[-1] / volume[0] - 1) < 1e-12


@pytest.mark.parametrize("rotation, key, fragment", [
    ({"kind": "wobbled_axis", "mode": "rok"}, "rotation.mode", "must be one of 'rock', 'precess'; got 'rok' "
                                                               "(did you mean 'rock'?)"),
    ({"kind": "wobbled_axis", "beta": 90}, "rotation.beta", "must be a number in [0, 90), got 90"),
    ({"kind": "wobbled_axis", "ratio": "slow"}, "rotation.ratio", "must be a number, got 'slow' (a string)"),
    ({"kind": "wobbled_axis", "towards": [0, 2, 0]}, "rotation.towards", "must not be parallel to rotation.axis"),
    ({"kind": "wobbled_axis", "axis": [0, 0, 0]}, "rotation.axis", "must not be the zero vector"),
    ({"kind": "wobbled_axis", "wobble": 3}, "rotation.wobble", "unknown key"),
    ({"kind": "sequence", "segments": 3}, "rotation.segments", "must be an array of tables"),
    ({"kind": "sequence", "segments": []}, "rotation.segments", "must be a non-empty array"),
    ({"kind": "sequence", "segments": [{"axis": [0, 1, 0], "angle": 90}, {"axis": [1, 0, 0]}]}, "rotation.segments",
     "entry 2: needs both 'axis' and 'angle'"),
    ({"kind": "sequence", "segments": [{"axis": [0, 1, 0], "angle": -90}]}, "rotation.segments",
     "entry 1: angle must be a number > 0 (degrees), got -90"),
    ({"kind": "sequence", "segments": [{"axis": [0, 0, 0], "angle": 90}]}, "rotation.segments",
     "entry 1: axis must not be the zero vector"),
    ({"kind": "sequence", "segments": [{"axes": [0, 1, 0], "angle": 90}]}, "rotation.segments",
     "entry 1: unknown key 'axes'; allowed: angle, axis"),
])
def test_bad_schedule_parameters_name_the_key(rotation, key, fragment):
    with pytest.raises(SceneError) as info:
        scene_from_dict({"container": {"kind": "box"}, "rotation": rotation})
    assert info.value.key == key, str(info.value)
    assert fragment in str(info.value), str(info.value)


def test_schedules_built_in_python_check_their_parameters():
    with pytest.raises(ScheduleError, match="rotation.beta must be a number in"):
        WobbledAxis(beta=-1.0)
    with pytest.raises(ScheduleError, match="rotation.mode must be one of"):
        WobbledAxis(mode="spin")
