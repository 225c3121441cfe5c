"""Trajectories as references: splines checked against scipy, validation, tolerances."""

from flma_ros.control import ConstantReference, SinusoidReference
from flma_ros.control.trajectory import (make_trajectory, TrajectoryData, TrajectoryPoint,
                                         TrajectoryReference)
from flma_ros.control.trajectory_goal import GoalWatch, Tolerances
import numpy as np
import pytest
from scipy.interpolate import BPoly, CubicHermiteSpline, CubicSpline

NAMES = ('joint1', 'joint2', 'joint3', 'joint4')
NOW = 1.0
Y0 = 0.2


def three_points(velocities=False, accelerations=False, names=NAMES):
    rows = [(0.5, [0.4, 0.1, -0.3, 0.2], [0.3, 0.0, -0.2, 0.1], [0.0, 1.0, 0.0, -1.0]),
            (1.0, [0.6, 0.0, -0.5, 0.5], [0.1, -0.1, 0.0, 0.4], [-1.0, 0.0, 0.5, 0.0]),
            (1.5, [0.7, 0.3, -0.4, 0.4], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])]
    k = len(names)
    return TrajectoryData(names, [TrajectoryPoint(t, p[:k], v[:k] if velocities else (),
                                                  a[:k] if accelerations else ())
                                  for t, p, v, a in rows])


def knots(data):
    """Return the knots scipy gets: the start (now, the constant's sample) and the points."""
    t = np.array([NOW] + [NOW + p.time_from_start for p in data.points])
    y = np.vstack([[Y0] * 4] + [list(p.positions) for p in data.points])
    return t, y


TIMES = np.linspace(NOW, NOW + 1.5, 37)


def assert_sample(ref, expected_y, expected_v, expected_a):
    out = ref.sample(TIMES)
    np.testing.assert_allclose(out.position, expected_y, atol=1e-12)
    np.testing.assert_allclose(out.velocity, expected_v, atol=1e-10)
    np.testing.assert_allclose(out.acceleration, expected_a, atol=1e-8)
    for i in (0, 11, 36):               # a scalar time gives the same as the array
        single = ref.sample(float(TIMES[i]))
        np.testing.assert_allclose(single.position, expected_y[i], atol=1e-12)
        np.testing.assert_allclose(single.velocity, expected_v[i], atol=1e-10)


def test_positions_and_velocities_are_cubic_hermite_segments():
    data = three_points(velocities=True)
    ref = make_trajectory(data, NAMES, NOW, ConstantReference(Y0, n_joints=4))
    t, y = knots(data)
    v = np.vstack([[0.0] * 4] + [list(p.velocities) for p in data.points])
    spline = CubicHermiteSpline(t, y, v, axis=0)
    assert ref.interpolation == 'cubic'
    assert_sample(ref, spline(TIMES), spline(TIMES, 1), spline(TIMES, 2))


def test_accelerations_make_quintic_segments():
    data = three_points(velocities=True, accelerations=True)
    ref = make_trajectory(data, NAMES, NOW, ConstantReference(Y0, n_joints=4))
    t, y = knots(data)
    v = np.vstack([[0.0] * 4] + [list(p.velocities) for p in data.points])
    a = np.vstack([[0.0] * 4] + [list(p.accelerations) for p in data.points])
    splines = [BPoly.from_derivatives(t, [[y[i, j], v[i, j], a[i, j]] for i in range(t.size)])
               for j in range(4)]
    assert ref.interpolation == 'quintic'
    assert_sample(ref, *(np.stack([s(TIMES, nu) for s in splines], axis=-1) for nu in range(3)))


def test_positions_only_make_the_clamped_c2_cubic_spline():
    data = three_points()
    ref = make_trajectory(data, NAMES, NOW, ConstantReference(Y0, n_joints=4))
    t, y = knots(data)
    spline = CubicSpline(t, y, axis=0, bc_type='clamped')
    assert ref.interpolation == 'cubic_spline'
    assert_sample(ref, spline(TIMES), spline(TIMES, 1), spline(TIMES, 2))


def test_the_last_point_is_held_and_before_the_start_the_current_reference_goes_on():
    data = three_points(velocities=True)
    data = data._replace(start=NOW + 0.25)
    current = SinusoidReference(0.1, 2.0, 0.0, Y0, n_joints=4)
    ref = make_trajectory(data, NAMES, NOW, current)
    late = ref.sample(np.array([NOW + 1.75 + 1e-6, 100.0]))
    np.testing.assert_array_equal(late.position, [data.points[-1].positions] * 2)
    np.testing.assert_array_equal(late.velocity, np.zeros((2, 4)))
    early = np.array([NOW, NOW + 0.2])
    for got, want in zip(ref.sample(early), current.sample(early)):
        np.testing.assert_array_equal(got, want)


def test_a_replacement_starts_at_the_current_sample_continuous_in_y_and_y_dot():
    first = make_trajectory(three_points(velocities=True), NAMES, NOW,
                            ConstantReference(Y0, n_joints=4))
    switch = NOW + 0.7
    second = make_trajectory(TrajectoryData(NAMES, [TrajectoryPoint(0.4, [0.0] * 4)],
                                            start=switch), NAMES, NOW + 0.5, first)
    at = first.sample(switch)
    np.testing.assert_allclose(second.sample(switch).position, at.position, atol=1e-15)
    np.testing.assert_allclose(second.sample(switch).velocity, at.velocity, atol=1e-12)
    h = 1e-6
    assert np.abs(second.sample(switch + h).position - at.position).max() < 1e-5
    assert np.abs(second.sample(switch + h).velocity - at.velocity).max() < 1e-3
    assert np.abs(at.velocity).max() > 0.1           # it was moving: the check means something
    np.testing.assert_array_equal(second.sample(switch - 0.1).position,
                                  first.sample(switch - 0.1).position)


def test_a_subset_of_joints_holds_the_others_at_their_reference():
    data = three_points(velocities=True, names=('joint3', 'joint1'))
    ref = make_trajectory(data, NAMES, NOW, ConstantReference([0.1, 0.2, 0.3, 0.4], n_joints=4))
    end = ref.sample(NOW + 1.5)
    np.testing.assert_allclose(end.position, [0.3, 0.2, 0.7, 0.4])
    np.testing.assert_allclose(ref.sample(TIMES).position[:, [1, 3]],
                               np.tile([0.2, 0.4], (TIMES.size, 1)), atol=1e-15)


class Limited:
    """An arm description with real position limits (the packaged FLMA's are +-1000)."""

    joint_names = NAMES

    def position_limits(self):
        return np.full(4, -1.0), np.full(4, 1.0)

    def joint_types(self):
        return ('revolute',) * 4


def point(t, positions, velocities=(), accelerations=()):
    return TrajectoryPoint(t, positions, velocities, accelerations)


GOOD = [0.1, 0.2, 0.3, 0.4]


@pytest.mark.parametrize('data, words', [
    (TrajectoryData(('joint1', 'joint9'), [point(1.0, [0, 0])]), "unknown joint 'joint9'"),
    (TrajectoryData(('joint1', 'joint1'), [point(1.0, [0, 0])]), "'joint1' twice"),
    (TrajectoryData((), [point(1.0, [])]), 'names no joint'),
    (TrajectoryData(NAMES, []), 'no points'),
    (TrajectoryData(NAMES, [point(1.0, GOOD), point(1.0, GOOD)]), 'times must increase'),
    (TrajectoryData(NAMES, [point(0.0, GOOD)]), 'first point must come after the start'),
    (TrajectoryData(NAMES, [point(1.0, GOOD[:3])]), 'point 0 has 3 positions'),
    (TrajectoryData(NAMES, [point(1.0, GOOD, [0.0] * 4), point(2.0, GOOD)]),
     'point 1 has 0 velocities'),
    (TrajectoryData(NAMES, [point(1.0, GOOD, (), [0.0] * 4)]), 'accelerations without'),
    (TrajectoryData(NAMES, [point(1.0, [0.1, np.nan, 0, 0])]), 'non-finite position'),
    (TrajectoryData(NAMES, [point(1.0, GOOD, [0, np.inf, 0, 0])]), 'non-finite velocit'),
    (TrajectoryData(NAMES, [point(float('nan'), GOOD)]), 'non-finite time_from_start'),
    (TrajectoryData(NAMES, [point(1.0, [0.1, 1.5, 0, 0])]), "joint 'joint2' at 1.5"),
    (TrajectoryData(NAMES, [point(0.2, [0.9] * 4, [5.0] * 4), point(0.4, [0.9] * 4, [0.0] * 4)]),
     'between its points'),
    (TrajectoryData(NAMES, [point(1.0, GOOD)], start=NOW - 0.5), '0.5 s in the past'),
])
def test_a_bad_trajectory_is_refused_with_one_line_naming_the_problem(data, words):
    with pytest.raises(ValueError) as info:
        make_trajectory(data, NAMES, NOW, ConstantReference(Y0, n_joints=4), Limited(), 0.1)
    message = str(info.value)
    assert words in message and '\n' not in message


def test_a_start_slightly_in_the_past_starts_now():
    data = TrajectoryData(NAMES, [point(1.0, GOOD)], start=NOW - 0.05)
    ref = make_trajectory(data, NAMES, NOW, ConstantReference(Y0, n_joints=4), Limited(), 0.1)
    assert ref.start == NOW and ref.end == NOW + 1.0


def test_the_trajectory_is_a_reference_the_laws_take():
    ref = make_trajectory(three_points(), NAMES, NOW, ConstantReference(Y0, n_joints=4))
    assert isinstance(ref, TrajectoryReference)
    low, high = ref.position_range()
    dense = ref.sample(np.linspace(0.0, 5.0, 20001)).position
    np.testing.assert_allclose(low, dense.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(high, dense.max(axis=0), atol=1e-6)
    assert ref.describe()['type'] == 'trajectory'


def watch(path=0.05, goal=0.01, goal_time=0.5):
    ref = make_trajectory(TrajectoryData(NAMES, [point(1.0, GOOD)]), NAMES, NOW,
                          ConstantReference(Y0, n_joints=4))
    return ref, GoalWatch(ref, Tolerances(np.full(4, path), np.full(4, goal), goal_time), NAMES)


def test_the_goal_is_reached_once_every_joint_is_within_its_tolerance_after_the_end():
    ref, w = watch()
    for t in np.arange(NOW, NOW + 1.0, 0.01):
        assert w.check(t, ref.sample(t).position + 0.04) is None       # inside the path
    assert w.check(NOW + 1.01, np.array(GOOD) + 0.02) is None            # not yet at the goal
    outcome = w.check(NOW + 1.02, np.array(GOOD) + 0.005)
    assert outcome.result == 'reached' and outcome.time == NOW + 1.02 and w.state == 'reached'


def test_a_path_error_aborts_and_a_goal_not_reached_in_time_is_late():
    ref, w = watch()
    q = ref.sample(NOW + 0.5).position + np.array([0.0, 0.06, 0.0, 0.0])
    outcome = w.check(NOW + 0.5, q)
    assert outcome.result == 'aborted_path_error' and outcome.joint == 'joint2'
    assert abs(outcome.error - 0.06) < 1e-12
    ref, w = watch()
    assert w.check(NOW + 1.4, np.array(GOOD) + 0.02) is None
    outcome = w.check(NOW + 1.51, np.array(GOOD) + [0.0, 0.0, 0.03, 0.0])
    assert outcome.result == 'late' and outcome.joint == 'joint3'


def test_a_joint_trajectory_message_becomes_the_plain_data_with_seconds():
    from builtin_interfaces.msg import Duration, Time
    from flma_ros.ros.messages import MAX_POINTS, trajectory_data
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory(joint_names=['joint2', 'joint1'])
    msg.header.stamp = Time(sec=3, nanosec=250_000_000)
    msg.points = [JointTrajectoryPoint(positions=[0.1, 0.2], velocities=[0.0, 1.0],
                                       time_from_start=Duration(sec=1, nanosec=500_000_000))]
    data = trajectory_data(msg)
    assert data.joint_names == ['joint2', 'joint1'] and data.start == 3.25
    point = data.points[0]
    assert point.time_from_start == 1.5 and list(point.positions) == [0.1, 0.2]
    assert list(point.velocities) == [0.0, 1.0] and list(point.accelerations) == []
    msg.points = [JointTrajectoryPoint()] * (MAX_POINTS + 1)
    with pytest.raises(ValueError, match='at most'):
        trajectory_data(msg)
