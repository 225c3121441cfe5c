"""Trajectories and a law switch on the controller node, over DDS in lockstep."""

import json
import math

from builtin_interfaces.msg import Duration, Time
from conftest import controller_and_states, wait_until_the_monitor_hears_the_controller
from diagnostic_msgs.msg import DiagnosticArray
from flma_ros.control.setup import controller_setup
from flma_ros.control.trajectory import make_trajectory, TrajectoryData, TrajectoryPoint
from flma_ros.params import node_defaults
from flma_ros.ros.messages import command_array
from flma_ros.ros.qos import EVENTS_QOS
from flma_ros.sim.simulate import simulate
from helpers import level, pinocchio_arm, read_bag, stamp, WARN
import numpy as np
import pinocchio as pin
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from scipy.interpolate import CubicHermiteSpline, CubicSpline
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

NAMES = ['joint1', 'joint2', 'joint3', 'joint4']
Y0 = math.pi / 6
#: the controller's parameters in these tests (theta tracks y: tolerances on theta mean it)
CONTROLLER = ('controller.target:=position', 'trajectory.path_tolerance:=[0.01]',
              'trajectory.goal_tolerance:=[0.005]', 'trajectory.goal_time:=0.2')
PLANT = ('mode:=lockstep', 'wait_for_subscribers:=2', f'initial_position:=[{Y0!r}]')
#: trajectory A: three points with velocities (cubic Hermite), from t = 0.2 s
START_A = 0.2
POINTS_A = [(0.3, [0.8, 0.3, 0.6, 0.2], [0.5, -0.5, 0.0, -0.4]),
            (0.6, [1.0, 0.1, 0.9, 0.0], [0.3, 0.0, 0.5, 0.0]),
            (0.9, [1.1, 0.2, 1.0, -0.1], [0.0, 0.0, 0.0, 0.0])]


def message(points, start=0.0, names=NAMES):
    msg = JointTrajectory(joint_names=list(names))
    sec, nanosec = divmod(int(round(start * 1e9)), 1_000_000_000)
    msg.header.stamp = Time(sec=sec, nanosec=nanosec)
    for t, positions, *velocities in points:
        s, ns = divmod(int(round(t * 1e9)), 1_000_000_000)
        msg.points.append(JointTrajectoryPoint(
            positions=positions, velocities=velocities[0] if velocities else [],
            time_from_start=Duration(sec=s, nanosec=ns)))
    return msg


def spline_a():
    """Return A as scipy's cubic Hermite spline from the held pi/6 (written from the points)."""
    t = [START_A] + [START_A + p[0] for p in POINTS_A]
    y = [[Y0] * 4] + [p[1] for p in POINTS_A]
    v = [[0.0] * 4] + [p[2] for p in POINTS_A]
    return CubicHermiteSpline(t, y, v, axis=0)


def expected_a(t):
    t = np.asarray(t)
    spline, end = spline_a(), START_A + POINTS_A[-1][0]
    y = np.where((t < START_A)[:, None], Y0, spline(np.clip(t, START_A, end)))
    return np.where((t > end)[:, None], POINTS_A[-1][1], y)


class Driver:
    """The test's trajectory publisher and the controller's events."""

    def __init__(self, peer):
        self.peer = peer
        self.pub = peer.node.create_publisher(JointTrajectory, '/controller/joint_trajectory', 10)
        self.events = []
        peer.node.create_subscription(String, '/flma/trajectory_status',
                                      lambda m: self.events.append(json.loads(m.data)),
                                      EVENTS_QOS)
        peer.spin(30, lambda: self.pub.get_subscription_count() > 0)
        assert self.pub.get_subscription_count() > 0, 'the controller never matched'

    def send(self, msg, expect):
        """Publish a trajectory; return the controller's answer (accepted or refused)."""
        before = len(self.events)
        self.pub.publish(msg)

        def answers():
            return [e for e in self.events[before:] if e['event'] in ('accepted', 'refused')]
        self.peer.spin(20, answers)
        assert answers(), 'the controller never answered the trajectory'
        assert answers()[0]['event'] == expect, answers()[0]
        return answers()[0]


def run(processes, peer, bag, duration, during=None):
    """Run the lockstep plant for ``duration`` s; return the bag's messages."""
    wait_until_the_monitor_hears_the_controller(peer)
    plant = processes.start('plant', *PLANT, f'duration:={duration}')
    if during is not None:
        during()
    _, err = plant.communicate(timeout=180)
    assert plant.returncode == 0, err
    return plant


def stop(processes, *procs):
    for proc, sig in procs:
        code, _, err = processes.stop(proc, sig)
        assert code == 0, err


def by_stamp(messages, topic):
    """Return (t, position, velocity) of a JointState topic, one per stamp, in order."""
    # a lockstep plant that waited command_timeout sends a state again (and the
    # controller answers it again): the same message, counted once here
    unique = {stamp(m): m for _, m in reversed(messages[topic])}
    stamps = sorted(unique)
    return (np.array(stamps) * 1e-9, np.array([unique[s].position for s in stamps]),
            np.array([unique[s].velocity for s in stamps]))


def states_of(messages):
    return by_stamp(messages, '/joint_states')


def reference_of(messages):
    return by_stamp(messages, '/flma/reference')


def test_a_three_point_trajectory_is_followed_reached_and_equal_to_the_offline_run(
        processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    controller = processes.start('controller', *CONTROLLER)
    monitor = processes.start('monitor', f'bag_path:={bag}', 'storage:=sqlite3')
    wait_until_the_monitor_hears_the_controller(peer)       # it records the events too
    driver = Driver(peer)
    accepted = driver.send(message(POINTS_A, START_A), 'accepted')
    assert accepted['interpolation'] == 'cubic' and accepted['start'] == START_A
    duration = 1.3
    run(processes, peer, bag, duration)
    peer.spin(20, lambda: driver.events[-1]['event'] == 'reached')
    stop(processes, (controller, 2), (monitor, 15))
    messages, _ = read_bag(bag)

    # /flma/reference is the spline, evaluated independently by scipy
    tr, y, _ = reference_of(messages)
    assert tr.size == int(round(duration * 1e3)) + 1
    np.testing.assert_allclose(y, expected_a(tr), atol=1e-12)
    # followed within the path tolerance, reached within the goal tolerance at the goal time
    t, q, qd = states_of(messages)
    end = START_A + POINTS_A[-1][0]
    moving = (t >= START_A) & (t <= end)
    assert np.abs(q[moving] - expected_a(t[moving])).max() <= 0.01
    after = np.flatnonzero(t > end)[0]
    assert np.abs(q[after] - POINTS_A[-1][1]).max() <= 0.005
    events = [json.loads(m.data) for _, m in messages['/flma/trajectory_status']]
    assert [e['event'] for e in events] == ['accepted', 'reached']
    assert events[1]['time'] == t[after]
    statuses = [s for _, m in messages['/diagnostics'] for s in m.status
                if s.name == 'flma_ros/controller']
    assert {kv.key: kv.value for kv in statuses[-1].values}['trajectory'] == 'reached'

    # the same trajectory offline: the same states to 1e-9
    settings = node_defaults('controller').with_values({'controller.target': 'position'})
    setup = controller_setup(settings)
    data = TrajectoryData(NAMES, [TrajectoryPoint(*p) for p in POINTS_A], START_A)
    reference = make_trajectory(data, NAMES, 0.0, setup.reference)
    offline = simulate(setup.controller, reference, np.full(4, Y0), np.zeros(4), duration,
                       1e-3)
    np.testing.assert_allclose(q, offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qd, offline.qd, rtol=0, atol=1e-9)


BAD = [
    (message(POINTS_A[:1], 0.0, ['joint1', 'joint2', 'joint3', 'elbow']), "unknown joint 'elbow'"),
    (message(POINTS_A[:1], 0.0, ['joint1', 'joint2', 'joint3', 'joint1']), "'joint1' twice"),
    (message([POINTS_A[1], POINTS_A[0]]), 'times must increase'),
    (message([(0.5, [0.1, 0.2, 0.3])]), 'point 0 has 3 positions'),
    (message([(0.5, [0.1, float('nan'), 0.3, 0.4])]), 'non-finite position'),
    (message([(0.5, [0.1, 2000.0, 0.3, 0.4])]), "joint 'joint2' at 2000"),
]


def test_a_replacement_is_continuous_bad_ones_are_refused_and_the_law_switches_mid_run(
        processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    controller = processes.start('controller', *CONTROLLER)
    monitor = processes.start('monitor', f'bag_path:={bag}', 'storage:=sqlite3')
    wait_until_the_monitor_hears_the_controller(peer)       # it records the events too
    driver = Driver(peer)
    driver.send(message(POINTS_A, START_A), 'accepted')
    switch_b = 0.65                                       # A is moving fast here
    points_b = [(0.4, [0.6, 0.6, 0.6, 0.6]), (0.8, [0.5, 0.4, 0.3, 0.2])]
    driver.send(message(points_b, switch_b), 'accepted')
    for msg, words in BAD:
        assert words in driver.send(msg, 'refused')['reason']
    peer.listen('/diagnostics', DiagnosticArray, 10_000)

    def switch_the_law():
        peer.spin(120, lambda: int(peer.status('flma_ros/controller')[1].get(
            'states_received', 0)) > 100)
        request = SetParameters.Request(parameters=[Parameter(
            name='controller.method', value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                           string_value='pd'))])
        response = peer.call(SetParameters, '/controller/set_parameters', request)
        assert response is not None and response.results[0].successful

    duration = 2.5
    run(processes, peer, bag, duration, switch_the_law)
    past = message([(0.5, [0.1] * 4)], 1.0)               # 1.5 s before the newest state
    assert 'in the past' in driver.send(past, 'refused')['reason']
    stop(processes, (controller, 2), (monitor, 15))
    messages, _ = read_bag(bag)

    # the reference: A until the switch, then B from A's sample there (scipy, independently)
    a = spline_a()
    b = CubicSpline([switch_b, switch_b + 0.4, switch_b + 0.8],
                    [a(switch_b), points_b[0][1], points_b[1][1]], axis=0,
                    bc_type=((1, a(switch_b, 1)), (1, np.zeros(4))))
    tr, y, yd = reference_of(messages)
    first, second = tr < switch_b, (tr >= switch_b) & (tr <= switch_b + 0.8)
    np.testing.assert_allclose(y[first], expected_a(tr[first]), atol=1e-12)
    np.testing.assert_allclose(y[second], b(tr[second]), atol=1e-12)
    np.testing.assert_allclose(yd[second], b(tr[second], 1), atol=1e-10)
    k = np.flatnonzero(tr >= switch_b)[0]
    assert np.abs(a(switch_b, 1)).max() > 0.3           # moving: continuity means something
    assert np.abs(yd[k] - yd[k - 1]).max() < 0.01       # y' continuous (|y''| T bounds it)
    # y continuous: its step over the period is the velocity's, to |y''| T^2 / 2
    assert np.abs(y[k] - y[k - 1] - yd[k - 1] * 1e-3).max() < 2e-5

    # every bad trajectory was refused and counted; the current one went on (above)
    events = [json.loads(m.data) for _, m in messages['/flma/trajectory_status']]
    assert [e['event'] for e in events].count('refused') == len(BAD) + 1

    # the switch: recorded with its time; the first torque after it is PD's at that state
    settings = [json.loads(m.data) for _, m in messages['/flma/controller_settings']]
    assert [s['method'] for s in settings] == ['feedback_linearization', 'pd']
    after = settings[1]['applied_after_stamp']
    assert after is not None and after < duration * 1e9, 'the switch came after the run'
    states = {stamp(m): m for _, m in messages['/joint_states']}
    commands = {command_array(m, 4).answers: np.asarray(m.data)
                for _, m in messages['/effort_controller/commands']}
    arm = pinocchio_arm()

    def tracked(t, nu):
        """Return the nu-th derivative of what is tracked at t: A, then B, then B's end held."""
        if t < switch_b:
            return a(t, nu) if t >= START_A else (np.full(4, Y0) if nu == 0 else np.zeros(4))
        return b(min(t, switch_b + 0.8), nu) if nu == 0 or t <= switch_b + 0.8 else np.zeros(4)

    for s in sorted(c for c in commands if c > after)[:3]:
        state, t = states[s], s * 1e-9
        q, qd = np.asarray(state.position), np.asarray(state.velocity)
        acc = (tracked(t, 2) - 100.0 * (q - tracked(t, 0))            # kp, kd of flma.yaml
               - 20.0 * (qd - tracked(t, 1)))
        np.testing.assert_allclose(commands[s], pin.rnea(*arm, q, qd, acc), rtol=1e-9,
                                   atol=1e-7)


def test_a_path_error_aborts_the_trajectory_and_the_controller_holds_the_position(
        processes, peer):
    from sensor_msgs.msg import JointState
    controller, states = controller_and_states(processes, peer, *CONTROLLER)
    references = peer.listen('/flma/reference', JointState)
    received = peer.received['/flma/reference']
    driver = Driver(peer)
    assert references.get_publisher_count() > 0

    def send_states(ks):
        for k in ks:                      # an arm stuck at pi/6: it cannot follow
            states.publish(JointState(header=message([], k * 1e-3).header, name=NAMES,
                                      position=[Y0] * 4, velocity=[0.0] * 4))
            peer.spin(0.003)

    send_states(range(10))
    peer.spin(10, lambda: len(received) >= 10)
    driver.send(message([(0.5, [1.0, Y0, Y0, Y0])]), 'accepted')    # from now: t = 9 ms
    send_states(range(10, 200))
    peer.spin(10, lambda: any(e['event'] == 'aborted_path_error' for e in driver.events))
    outcome = [e for e in driver.events if e['event'] == 'aborted_path_error']
    assert outcome and outcome[0]['joint'] == 'joint1' and outcome[0]['error'] > 0.01
    aborted = outcome[0]['time']
    y = {stamp(m): np.asarray(m.position) for m in received}
    moved = [y[s][0] for s in y if 0.009 < s * 1e-9 < aborted]
    assert moved and max(moved) > Y0 + 0.009                 # it was moving away
    held = [y[s] for s in y if s * 1e-9 >= aborted]
    assert len(held) > 100
    np.testing.assert_array_equal(held, np.full((len(held), 4), Y0))  # the state's position
    peer.spin(5, lambda: peer.status('flma_ros/controller')[1].get('trajectory') ==
              'aborted_path_error')
    status, values = peer.status('flma_ros/controller')
    assert values['trajectory'] == 'aborted_path_error' and level(status) == WARN
    processes.stop(controller)


def test_the_controller_is_a_managed_node_commanding_only_while_active(processes, peer):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from sensor_msgs.msg import JointState
    controller, states = controller_and_states(processes, peer, 'start_state:=unconfigured')
    commands = peer.received['/effort_controller/commands']
    k = iter(range(100_000))

    def answered(n=20):
        """Send n states; return how many commands came back."""
        before = len(commands)
        for _ in range(n):
            states.publish(JointState(header=message([], next(k) * 1e-3).header, name=NAMES,
                                      position=[Y0] * 4, velocity=[0.0] * 4))
            peer.spin(0.003)
        peer.spin(1.0, lambda: len(commands) - before >= n)
        return len(commands) - before

    def state():
        return peer.call(GetState, '/controller/get_state', GetState.Request()).current_state.label

    def change(transition):
        response = peer.call(ChangeState, '/controller/change_state',
                             ChangeState.Request(transition=Transition(id=transition)))
        assert response is not None and response.success, transition

    assert state() == 'unconfigured' and answered() == 0
    change(Transition.TRANSITION_CONFIGURE)
    assert state() == 'inactive' and answered() == 0
    change(Transition.TRANSITION_ACTIVATE)
    assert state() == 'active' and answered() == 20
    change(Transition.TRANSITION_DEACTIVATE)
    assert state() == 'inactive' and answered() == 0
    peer.spin(5, lambda: peer.status('flma_ros/controller')[1].get('active') == 'False')
    assert peer.status('flma_ros/controller')[1]['active'] == 'False'
    change(Transition.TRANSITION_ACTIVATE)
    assert answered() == 20
    change(Transition.TRANSITION_DEACTIVATE)
    change(Transition.TRANSITION_CLEANUP)
    assert state() == 'unconfigured' and answered() == 0
    processes.stop(controller)
