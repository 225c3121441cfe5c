"""Bad input, faults and interrupted recordings: nothing crashes, nothing is lost."""

import json
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from flma_ros.bag_reader import decode_joint_states
from flma_ros.nodes.messages import command_array, joint_arrays
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

NAMES = ['joint1', 'joint2', 'joint3', 'joint4']
#: (name, message fields) of malformed joint states; every one must be rejected.
BAD_STATES = [
    ('missing joint', {'name': NAMES[:3], 'position': [0.1] * 3, 'velocity': [0.0] * 3}),
    ('repeated joint', {'name': NAMES[:3] + ['joint1'], 'position': [0.1] * 4,
                        'velocity': [0.0] * 4}),
    ('short position', {'name': NAMES, 'position': [0.1] * 3, 'velocity': [0.0] * 4}),
    ('missing velocity', {'name': NAMES, 'position': [0.1] * 4, 'velocity': []}),
    ('nan position', {'name': NAMES, 'position': [0.1, math.nan, 0.1, 0.1],
                      'velocity': [0.0] * 4}),
    ('inf velocity', {'name': NAMES, 'position': [0.1] * 4,
                      'velocity': [0.0, 0.0, math.inf, 0.0]}),
]


def _state(fields, stamp_ns=0):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    for key, value in fields.items():
        setattr(msg, key, value)
    return msg


def _diagnostic(peer, name):
    for msg in reversed(peer.received.get('/diagnostics', [])):
        for status in msg.status:
            if status.name == name:
                return status, {kv.key: kv.value for kv in status.values}
    return None, {}


def _level(peer, name):
    status, _ = _diagnostic(peer, name)
    return None if status is None else status.level


GOOD = {'name': NAMES, 'position': [1.0] * 4, 'velocity': [0.0] * 4}


def _controller_and_states(processes, peer, *params):
    """Start a controller; return it and a /joint_states publisher that it hears."""
    controller = processes.start('controller', *params)
    peer.listen('/effort_controller/commands', Float64MultiArray)
    peer.listen('/diagnostics', DiagnosticArray)
    pub = peer.node.create_publisher(JointState, '/joint_states', 100)
    peer.spin(20, lambda: pub.get_subscription_count() > 0)
    peer.spin(1.0)
    return controller, pub


def test_controller_rejects_bad_states_and_never_publishes_bad_torque(processes, peer):
    controller, pub = _controller_and_states(processes, peer, 'effort_limit:=50.0')
    shuffled = {'name': NAMES[::-1], 'position': [1.0] * 4, 'velocity': [0.0] * 4}
    pub.publish(_state(GOOD))
    for _, fields in BAD_STATES:
        pub.publish(_state(fields))
    pub.publish(_state(shuffled, 1_000_000))
    peer.spin(5, lambda: len(peer.received['/effort_controller/commands']) >= 2
              and _diagnostic(peer, 'flma_ros/controller')[1].get('states_rejected')
              == str(len(BAD_STATES)))
    commands = peer.received['/effort_controller/commands']
    assert len(commands) == 2
    for cmd in commands:
        values = np.array(cmd.data)
        assert values.shape == (4,) and np.isfinite(values).all() and np.abs(values).max() <= 50
    np.testing.assert_allclose(commands[0].data, commands[1].data, rtol=1e-12)
    status, values = _diagnostic(peer, 'flma_ros/controller')
    assert values['states_rejected'] == str(len(BAD_STATES))
    assert status.level == status.WARN
    code, _, err = processes.stop(controller)
    assert code == 0
    # the warning is throttled (one a second) and names the problem
    assert 'rejected joint state: missing joint(s): joint4' in err


def test_watchdog_stops_commanding_and_recovers(processes, peer):
    controller, pub = _controller_and_states(processes, peer, 'watchdog_timeout:=0.3')
    pub.publish(_state(GOOD))
    peer.spin(3, lambda: _level(peer, 'flma_ros/controller') == DiagnosticStatus.ERROR)
    status, _ = _diagnostic(peer, 'flma_ros/controller')
    assert status.level == status.ERROR and status.message == 'joint states stale'
    before = len(peer.received['/effort_controller/commands'])
    peer.spin(0.5)
    assert len(peer.received['/effort_controller/commands']) == before   # stopped commanding
    pub.publish(_state(GOOD, 5_000_000))
    peer.spin(3, lambda: _level(peer, 'flma_ros/controller') == DiagnosticStatus.OK)
    status, _ = _diagnostic(peer, 'flma_ros/controller')
    assert status.level == status.OK
    assert len(peer.received['/effort_controller/commands']) == before + 1
    processes.stop(controller)


def test_plant_rejects_bad_commands_and_times_out_to_zero_torque(processes, peer):
    plant = processes.start('plant', 'wait_for_subscribers:=1', 'start_delay:=0.0',
                            'command_timeout:=0.2', 'timeout_action:=zero')
    peer.listen('/joint_states', JointState)
    peer.listen('/diagnostics', DiagnosticArray)
    pub = peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 100)
    peer.spin(20, lambda: len(peer.received['/joint_states']) > 10)
    for bad in ([1.0, 2.0], [1.0, math.nan, 0.0, 0.0], [math.inf] * 4, [0.0] * 5):
        pub.publish(Float64MultiArray(data=bad))
    pub.publish(Float64MultiArray(data=[3.0, 2.0, 1.0, 0.5]))
    peer.spin(0.1)
    applied = [np.array(m.effort) for m in peer.received['/joint_states'][-20:]]
    assert any(np.allclose(e, [3.0, 2.0, 1.0, 0.5]) for e in applied)    # the valid one held
    peer.spin(1.0)                                                        # no more commands
    assert np.allclose(peer.received['/joint_states'][-1].effort, 0.0)   # zero after timeout
    peer.spin(1, lambda: _diagnostic(peer, 'flma_ros/plant')[1].get('commands_rejected') == '4')
    status, values = _diagnostic(peer, 'flma_ros/plant')
    assert values['commands_rejected'] == '4' and int(values['command_timeouts']) >= 1
    assert status.message == 'command timeout'
    for msg in peer.received['/joint_states']:
        assert np.isfinite(msg.position).all() and np.isfinite(msg.velocity).all()
    code, out, _ = processes.stop(plant)
    assert code == 0


@pytest.mark.parametrize('action', ['hold', 'brake'])
def test_plant_timeout_holds_the_last_torque_or_brakes(processes, peer, action):
    plant = processes.start('plant', 'wait_for_subscribers:=1', 'start_delay:=0.0',
                            'command_timeout:=0.2', f'timeout_action:={action}')
    peer.listen('/joint_states', JointState)
    pub = peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 100)
    peer.spin(30, lambda: pub.get_subscription_count() > 0)
    pub.publish(Float64MultiArray(data=[3.0, 2.0, 1.0, 0.5]))
    peer.spin(30, lambda: len(peer.received['/joint_states']) > 10)
    peer.spin(1.0)                                          # no more commands: timed out
    last = peer.received['/joint_states'][-50:]
    stamps = [m.header.stamp.nanosec + m.header.stamp.sec * 10**9 for m in last]
    assert stamps == sorted(set(stamps)) and stamps[0] >= 500_000_000    # the loop runs
    if action == 'hold':
        assert all(np.allclose(m.effort, [3.0, 2.0, 1.0, 0.5]) for m in last)
    else:
        assert all(np.array_equal(m.position, last[0].position) for m in last)
        assert all(np.array_equal(m.velocity, [0.0] * 4) for m in last)
        assert all(np.array_equal(m.effort, [0.0] * 4) for m in last)
    code, _, err = processes.stop(plant)
    assert code == 0 and 'no valid command for 0.2 s' in err


def test_plant_divergence_stops_cleanly(processes, peer):
    # no controller: the arm falls; past max_speed the plant stops and reports it
    plant = processes.start('plant', 'wait_for_subscribers:=0', 'start_delay:=0.0',
                            'max_speed:=2.0', 'command_timeout:=0.0')
    peer.listen('/joint_states', JointState)
    pub = peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 10)
    assert pub is not None
    out, err = plant.communicate(timeout=60)
    assert plant.returncode == 1
    assert 'integration diverged' in err and 'Traceback' not in err
    assert json.loads(out.splitlines()[-1])['plant']['diverged'] is True


@pytest.mark.parametrize('arg, message', [
    ('controller.eps:=0.0', 'controller.eps must be > 0, got 0'),
    ('controller.alpha:=-50.0', 'controller.alpha[0] must be > 0, got -50'),
    ('rate:=0.0', 'rate must be > 0, got 0'),
    ('controller.method:=mpc', 'controller.method must be one of feedback_linearization'),
    ('controller.reference.type:=ramp', 'controller.reference.type must be one of constant'),
    ('controller.discretization:=continuous', 'is unstable at T = 0.001 s'),
])
def test_bad_startup_parameter_exits_2_with_one_line(processes, arg, message):
    proc = processes.start('controller', arg)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert message in err and 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1


def test_run_time_parameter_change_is_validated(processes, peer):
    controller = processes.start('controller')
    for value, reason in ((-1.0, 'Parameter controller.eps out of range Min: 0.0'),
                          (0.0, 'controller.eps must be > 0, got 0')):
        request = SetParameters.Request(parameters=[
            Parameter('controller.eps', value=value).to_parameter_msg()])
        result = peer.call(SetParameters, '/controller/set_parameters', request, timeout=20)
        assert result.results[0].successful is False
        assert reason in result.results[0].reason
    got = peer.call(GetParameters, '/controller/get_parameters',
                    GetParameters.Request(names=['controller.eps']))
    assert got.values[0].double_value == 0.01          # still running on the old value
    request = SetParameters.Request(parameters=[
        Parameter('controller.eps', value=1.0).to_parameter_msg()])
    assert peer.call(SetParameters, '/controller/set_parameters',
                     request).results[0].successful is True
    assert controller.poll() is None
    processes.stop(controller)


def test_existing_bag_path_is_never_overwritten(processes, tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'keep.txt').write_text('mine')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    time.sleep(3.0)
    code, out, err = processes.stop(monitor)
    assert code == 0, err
    assert json.loads(out.splitlines()[-1])['monitor']['bag'] == str(bag) + '_1'
    assert (bag / 'keep.txt').read_text() == 'mine'
    assert (tmp_path / 'bag_1' / 'metadata.yaml').is_file()


names = st.lists(st.sampled_from(NAMES + ['elbow', '']), max_size=6)
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def joint_states(draw):
    """
    Return (message, valid): a well-formed state, or anything at all.

    Well-formed: the arm's joints in any order, maybe with a gripper's, finite values.
    """
    if draw(st.booleans()):
        extra = draw(st.lists(st.sampled_from(['finger_left', 'finger_right', 'elbow']),
                              unique=True, max_size=3))
        msg_names = draw(st.permutations(NAMES + extra))
        n = len(msg_names)
        position = draw(st.lists(finite, min_size=n, max_size=n))
        velocity = draw(st.lists(finite, min_size=n, max_size=n))
        return JointState(name=msg_names, position=position, velocity=velocity), True
    msg = JointState(name=draw(names), position=draw(st.lists(floats, max_size=6)),
                     velocity=draw(st.lists(floats, max_size=6)))
    return msg, False


@settings(max_examples=300, deadline=None)
@given(joint_states())
def test_joint_state_handler_maps_by_name_and_never_lets_bad_values_through(drawn):
    msg, valid = drawn
    try:
        _, q, qd = joint_arrays(msg, NAMES)
    except ValueError:
        assert not valid, 'a well-formed state was refused'
        return
    assert q.shape == qd.shape == (4,)
    assert np.isfinite(q).all() and np.isfinite(qd).all()
    for j, name in enumerate(NAMES):
        i = list(msg.name).index(name)
        assert q[j] == msg.position[i] and qd[j] == msg.velocity[i]


@settings(max_examples=300, deadline=None)
@given(st.lists(floats, max_size=6))
def test_command_handler_never_lets_bad_values_through(data):
    try:
        values, answers = command_array(Float64MultiArray(data=data), 4)
    except ValueError:
        return
    assert values.shape == (4,) and np.isfinite(values).all() and answers is None


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_bag_decoder_survives_corrupted_bytes(data):
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    cls = ts.types['sensor_msgs/msg/JointState']
    header = ts.types['std_msgs/msg/Header']
    stamp = ts.types['builtin_interfaces/msg/Time']
    raws = []
    for k in range(5):
        msg = cls(header=header(stamp=stamp(sec=k, nanosec=0), frame_id=''), name=NAMES,
                  position=np.full(4, float(k)), velocity=np.zeros(4), effort=np.zeros(4))
        raw = bytearray(ts.serialize_cdr(msg, cls.__msgtype__))
        for _ in range(data.draw(st.integers(0, 4))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
        cut = data.draw(st.integers(1, len(raw)))
        raws.append(bytes(raw[:cut]))
    stamps, decoded_names, arrays = decode_joint_states(raws)
    assert stamps.shape == (5,)
    for values in arrays.values():
        assert values.shape[0] == 5
