"""Bad input, faults and interrupted recordings: nothing crashes, nothing is lost."""

import math
import re
import time

from conftest import controller_and_states
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from flma_ros.arm.flma import ArmModel
from flma_ros.bag.cdr import decode_joint_states, Status
from flma_ros.control import ConstantReference, make_controller
from flma_ros.params import node_defaults
from flma_ros.ros.messages import command_array, command_message, joint_arrays
from helpers import last_json, pinocchio_arm, pinocchio_fl_torque, stamp, TYPESTORE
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


#: a state that passes every check, joints in an order of their own and a gripper's beside
#: them; sigma is close to y on each joint, so that the torque stays inside the effort limit
SHUFFLED_Q = {'joint1': 0.3, 'joint2': 0.45, 'joint3': 0.6, 'joint4': 0.75}
SHUFFLED_QD = {name: math.pi / 6 - SHUFFLED_Q[name] + offset
               for name, offset in zip(NAMES, (0.004, -0.006, 0.008, -0.002))}
SHUFFLED_ORDER = ['joint3', 'finger', 'joint1', 'joint4', 'joint2']


def _offline_torque(q, qd, t=0.0, limit=None):
    """Return the torque of an offline controller built from the packaged defaults."""
    controller = make_controller(node_defaults('controller').controller, ArmModel.paper(), 1e-3)
    sample = ConstantReference(math.pi / 6, n_joints=4).sample(t)
    tau = controller.torque(t, np.array(q), np.array(qd), sample)
    return tau if limit is None else np.clip(tau, -limit, limit)


def test_controller_rejects_bad_states_and_never_publishes_bad_torque(processes, peer):
    # clipped at the limit (the test of clip; the default scales the virtual input instead)
    controller, pub = controller_and_states(processes, peer, 'effort_limit:=50.0',
                                            'controller.saturation:=clip')
    shuffled = {'name': SHUFFLED_ORDER,
                'position': [SHUFFLED_Q.get(n, 0.02) for n in SHUFFLED_ORDER],
                'velocity': [SHUFFLED_QD.get(n, -5.0) for n in SHUFFLED_ORDER]}
    pub.publish(_state(GOOD))
    for _, fields in BAD_STATES:
        pub.publish(_state(fields))
    pub.publish(_state(shuffled, 1_000_000))
    # the same joints in yet another order (a reader that kept the last order would misread)
    order = SHUFFLED_ORDER[::-1]
    again = {'name': order, 'position': [SHUFFLED_Q.get(n, 0.0) + 0.01 for n in order],
             'velocity': [SHUFFLED_QD.get(n, 0.0) - 0.01 for n in order]}
    pub.publish(_state(again, 2_000_000))
    peer.spin(20, lambda: len(peer.received['/effort_controller/commands']) >= 3
              and _diagnostic(peer, 'flma_ros/controller')[1].get('states_rejected')
              == str(len(BAD_STATES)))
    commands = peer.received['/effort_controller/commands']
    assert len(commands) == 3
    for cmd in commands:
        values = np.array(cmd.data)
        assert values.shape == (4,) and np.isfinite(values).all() and np.abs(values).max() <= 50
    # joints mapped by name: the torques of an offline controller on the same settings,
    # and (independently of flma_ros) of Pinocchio's RNEA on the URDF
    q = [SHUFFLED_Q[n] for n in NAMES]
    qd = [SHUFFLED_QD[n] for n in NAMES]
    np.testing.assert_allclose(commands[0].data, _offline_torque([1.0] * 4, [0.0] * 4, 0.0, 50),
                               rtol=1e-12)
    np.testing.assert_allclose(commands[1].data, _offline_torque(q, qd, 1e-3), rtol=1e-12)
    np.testing.assert_allclose(commands[1].data, pinocchio_fl_torque(pinocchio_arm(), q, qd,
                                                                     math.pi / 6), rtol=1e-8)
    assert np.abs(commands[1].data).max() < 50           # not clipped: every joint counts
    q2, qd2 = [v + 0.01 for v in q], [v - 0.01 for v in qd]
    np.testing.assert_allclose(commands[2].data, _offline_torque(q2, qd2, 2e-3, 50), rtol=1e-12)
    assert np.abs(commands[2].data).max() < 50
    status, values = _diagnostic(peer, 'flma_ros/controller')
    assert values['states_rejected'] == str(len(BAD_STATES))
    assert status.level == status.WARN
    code, _, err = processes.stop(controller)
    assert code == 0
    # the warning is throttled (one a second) and names the problem
    assert 'rejected joint state: missing joint(s): joint4' in err


def _wait_for_ticks(peer, level, ticks, deadline=30.0):
    """Wait for ``ticks`` more controller statuses at ``level``; return the count before."""
    def count():
        return sum(1 for m in peer.received['/diagnostics'] for s in m.status
                   if s.name == 'flma_ros/controller' and s.level == level)
    before = count()
    peer.spin(deadline, lambda: count() >= before + ticks)
    assert count() >= before + ticks, f'fewer than {ticks} watchdog ticks at level {level}'
    return before


def _safe_commands(peer):
    """Return the commands that answer no state (the watchdog's safe torque)."""
    return [m for m in peer.received['/effort_controller/commands'] if not m.layout.dim]


def test_watchdog_stops_commanding_and_recovers(processes, peer):
    controller, pub = controller_and_states(processes, peer, 'watchdog_timeout:=0.3',
                                            'watchdog_action:=stop')
    pub.publish(_state(GOOD))
    peer.spin(10, lambda: _level(peer, 'flma_ros/controller') == DiagnosticStatus.ERROR)
    status, _ = _diagnostic(peer, 'flma_ros/controller')
    assert status.level == status.ERROR and status.message == 'joint states stale'
    assert len(peer.received['/effort_controller/commands']) == 1     # the answer to GOOD
    # four more stale watchdog ticks: with safe_torque, each would have sent a command
    _wait_for_ticks(peer, DiagnosticStatus.ERROR, 4)
    assert len(peer.received['/effort_controller/commands']) == 1     # stopped commanding
    pub.publish(_state(GOOD, 5_000_000))
    peer.spin(10, lambda: _level(peer, 'flma_ros/controller') == DiagnosticStatus.OK)
    status, _ = _diagnostic(peer, 'flma_ros/controller')
    assert status.level == status.OK
    commands = peer.received['/effort_controller/commands']
    assert len(commands) == 2 and commands[1].layout.dim[0].label == 'answers=5000000'
    processes.stop(controller)


SAFE = [1.5, -2.0, 0.5, 3.0]


def test_watchdog_sends_the_safe_torque_each_tick_while_states_are_stale(processes, peer):
    controller, pub = controller_and_states(
        processes, peer, 'watchdog_timeout:=0.5', 'watchdog_action:=safe_torque',
        f'safe_torque:=[{",".join(map(str, SAFE))}]')
    pub.publish(_state(GOOD))
    peer.spin(10, lambda: _level(peer, 'flma_ros/controller') == DiagnosticStatus.ERROR)
    status, _ = _diagnostic(peer, 'flma_ros/controller')
    assert status.level == status.ERROR and status.message == 'joint states stale'
    _wait_for_ticks(peer, DiagnosticStatus.ERROR, 3)
    # the states return, and keep coming (one every 20 ms) for three OK watchdog ticks
    commands = peer.received['/effort_controller/commands']
    returned = len(commands)
    ok = _level_count(peer, DiagnosticStatus.OK)
    k = 1
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and _level_count(peer, DiagnosticStatus.OK) < ok + 3:
        pub.publish(_state(GOOD, k * 1_000_000))
        k += 1
        peer.spin(0.02)
    assert _level_count(peer, DiagnosticStatus.OK) >= ok + 3
    errors = _level_count(peer, DiagnosticStatus.ERROR)
    peer.spin(5, lambda: len(_safe_commands(peer)) >= errors)
    safe = _safe_commands(peer)
    # one safe command per stale tick (the tick that reports ERROR sends it first), each
    # exactly the configured torque
    assert len(safe) == errors >= 4
    assert all(list(m.data) == SAFE for m in safe)
    # none once the states were back: from then on every command answers a state
    assert commands[0].layout.dim[0].label == 'answers=0'
    assert all(not m.layout.dim for m in commands[1:returned])
    answers = [int(m.layout.dim[0].label[len('answers='):]) if m.layout.dim else None
               for m in commands[returned:]]
    assert answers and None not in answers and answers == sorted(set(answers))
    processes.stop(controller)


def _level_count(peer, level):
    return sum(1 for m in peer.received['/diagnostics'] for s in m.status
               if s.name == 'flma_ros/controller' and s.level == level)


VALID = [3.0, 2.0, 1.0, 0.5]


def _plant_status(peer):
    return _diagnostic(peer, 'flma_ros/plant')


def test_plant_rejects_bad_commands_and_times_out_to_zero_torque(processes, peer):
    plant = processes.start('plant', 'wait_for_subscribers:=1', 'start_delay:=0.0',
                            'command_timeout:=0.2', 'timeout_action:=zero')
    peer.listen('/joint_states', JointState, 100_000)
    peer.listen('/diagnostics', DiagnosticArray)
    states = peer.received['/joint_states']
    pub = peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 100)
    peer.spin(30, lambda: len(states) > 10 and pub.get_subscription_count() > 0)
    assert pub.get_subscription_count() > 0
    for bad in ([1.0, 2.0], [1.0, math.nan, 0.0, 0.0], [math.inf] * 4, [0.0] * 5):
        pub.publish(Float64MultiArray(data=bad))
    pub.publish(Float64MultiArray(data=VALID))

    def first(effort, start=0):
        return next((i for i in range(start, len(states))
                     if np.array_equal(states[i].effort, effort)), None)

    peer.spin(30, lambda: first(VALID) is not None)
    held = first(VALID)
    assert held is not None, 'the valid command was never applied'
    # then, without commands, zero torque from the timeout on, for 100 states at least
    peer.spin(30, lambda: first([0.0] * 4, held) is not None
              and len(states) > first([0.0] * 4, held) + 100
              and _plant_status(peer)[1].get('commands_rejected') == '4')
    zero = first([0.0] * 4, held)
    assert zero is not None, 'the plant never timed out to zero torque'
    assert all(np.array_equal(m.effort, VALID) for m in states[held:zero])
    assert all(np.array_equal(m.effort, [0.0] * 4) for m in states[zero:])
    status, values = _plant_status(peer)
    assert values['commands_rejected'] == '4' and int(values['command_timeouts']) >= 1
    assert status.message == 'command timeout'
    for msg in states:
        assert np.isfinite(msg.position).all() and np.isfinite(msg.velocity).all()
    code, out, _ = processes.stop(plant)
    assert code == 0


def test_commands_on_time_after_a_timeout_end_it_at_once(processes, peer):
    # 50 Hz with a 16 ms deadline: the peer answers each state within its period, so that
    # ticks rarely find a period without a command; the first answer itself must end the
    # timeout (the plant says which command did: how many periods that took is the
    # machine's speed, not the plant's promise)
    period = 0.02
    plant = processes.start('plant', 'wait_for_subscribers:=1', 'start_delay:=0.0',
                            f'rate:={1 / period}', 'command_deadline:=0.016',
                            'command_timeout:=0.2', 'timeout_action:=zero')
    peer.listen('/diagnostics', DiagnosticArray)
    pub = peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 100)
    answering, newest, first = [True], [0], []

    def answer(state):
        newest[0] = max(newest[0], stamp(state))
        if answering[0]:
            pub.publish(command_message(VALID, stamp(state)))
            first.append(stamp(state))

    peer.node.create_subscription(JointState, '/joint_states', answer, 100)

    def message():
        return (_plant_status(peer)[0] or DiagnosticStatus()).message

    peer.spin(30, lambda: newest[0] >= 10 * period * 1e9 and message() == 'running')
    assert message() == 'running'
    answering[0] = False
    peer.spin(30, lambda: message() == 'command timeout')
    assert message() == 'command timeout'
    first.clear()
    answering[0] = True
    peer.spin(30, lambda: message() != 'command timeout')
    status, values = _plant_status(peer)
    assert status.message == 'running'
    # the status that ended it came with the first answer after the timeout, no later one
    assert first and float(values['timeout_ended_by']) == pytest.approx(first[0] * 1e-9,
                                                                        abs=1e-12), \
        f'the timeout ended with the answer to {values["timeout_ended_by"]} s, the first ' \
        f'answer after it was to {first[0] * 1e-9} s'
    assert float(values['t']) >= first[0] * 1e-9 - 1e-9         # its state had come
    code, out, err = processes.stop(plant)
    assert code == 0, err
    stats = last_json(out)['plant']
    assert stats['command_timeouts'] == 1 and 'commands are back' in err


@pytest.mark.parametrize('action', ['hold', 'brake'])
def test_plant_timeout_holds_the_last_torque_or_brakes(processes, peer, action):
    plant = processes.start('plant', 'wait_for_subscribers:=1', 'start_delay:=0.0',
                            'command_timeout:=0.2', f'timeout_action:={action}')
    peer.listen('/joint_states', JointState, 100_000)
    peer.listen('/diagnostics', DiagnosticArray)
    states = peer.received['/joint_states']
    pub = peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 100)
    peer.spin(30, lambda: pub.get_subscription_count() > 0)
    pub.publish(Float64MultiArray(data=VALID))
    # no more commands: wait for the plant to report the timeout, then for 50 more states
    peer.spin(30, lambda: (_plant_status(peer)[0] or DiagnosticStatus()).message
              == 'command timeout')
    status, values = _plant_status(peer)
    assert status.message == 'command timeout'
    # the 50 states after the status's time t, the last state before the timeout (the
    # peer may not have received them all yet when it hears the status); half a period
    # past t, clear of rounding
    after = round(float(values['t']) * 1e9) + 500_000
    peer.spin(30, lambda: states and stamp(states[-1]) > after + 50 * 1_000_000)
    last = [m for m in states if stamp(m) > after][:50]
    assert len(last) == 50
    stamps = [stamp(m) for m in last]
    assert np.array_equal(np.diff(stamps), [1_000_000] * 49)            # the loop runs
    if action == 'hold':
        assert all(np.array_equal(m.effort, VALID) for m in last)
    else:
        assert all(np.array_equal(m.position, last[0].position) for m in last)
        assert all(np.array_equal(m.velocity, [0.0] * 4) for m in last)
        assert all(np.array_equal(m.effort, [0.0] * 4) for m in last)
    code, _, err = processes.stop(plant)
    assert code == 0 and 'no valid command for 0.2 s' in err


def test_plant_divergence_stops_cleanly(processes, peer):
    # no controller: the arm falls; past max_speed the plant stops and reports it
    peer.listen('/joint_states', JointState, 100_000)
    peer.listen('/diagnostics', DiagnosticArray)
    plant = processes.start('plant', 'wait_for_subscribers:=1', 'start_delay:=0.0',
                            'max_speed:=2.0', 'command_timeout:=0.0')
    peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 10)
    peer.spin(60, lambda: plant.poll() is not None)
    out, err = plant.communicate(timeout=60)
    assert plant.returncode == 1
    stats = last_json(out)['plant']
    # what it sent before it exited (acknowledged, so delivered) may still wait in the queue
    # (state 0 goes out again every 10 ms while the plant waits for a first command)
    sent = stats['states_published'] + stats['states_resent']
    peer.spin(10, lambda: len(peer.received['/joint_states']) >= sent)
    assert 'Traceback' not in err
    diverged_at = re.search(r'integration diverged at t = (\d+\.\d{3}) s', err)
    assert diverged_at, err
    assert stats['diverged'] is True
    # its last report is the ERROR, and it published nothing after the state whose period
    # diverged: every state it sent is here, none faster than max_speed
    statuses = [s for m in peer.received['/diagnostics'] for s in m.status
                if s.name == 'flma_ros/plant']
    assert statuses[-1].level == DiagnosticStatus.ERROR
    assert statuses[-1].message == 'integration diverged: stopped'
    states = peer.received['/joint_states']
    assert len(states) == sent and stats['states_resent'] > 0
    assert all(stamp(m) == 0 for m in states[:stats['states_resent'] + 1])
    states = states[stats['states_resent']:]
    assert [stamp(m) for m in states] == [k * 1_000_000 for k in range(len(states))]
    assert stamp(states[-1]) == round(float(diverged_at.group(1)) * 1e9)
    assert max(np.abs(m.velocity).max() for m in states) <= 2.0
    assert np.abs(states[-1].velocity).max() > 1.9             # it stopped right at the limit


@pytest.mark.parametrize('arg, message', [
    ('controller.eps:=0.0', 'controller.eps must be > 0, got 0'),
    ('controller.alpha:=-50.0', 'controller.alpha[0] must be > 0, got -50'),
    ('rate:=0.0', 'rate must be > 0, got 0'),
    ('controller.method:=mpc', 'controller.method must be one of feedback_linearization'),
    ('controller.reference.type:=ramp', 'controller.reference.type must be one of constant'),
    ('controller.discretization:=continuous', 'is unstable at T = 0.001 s'),
])
def test_bad_startup_parameter_exits_2_with_one_line(in_process, arg, message):
    code, out, err = in_process.run('controller', arg)
    assert code == 2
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


def test_existing_bag_path_is_never_overwritten(processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'keep.txt').write_text('mine')
    peer.listen('/diagnostics', DiagnosticArray)
    monitor = processes.start('monitor', f'bag_path:={bag}')
    peer.spin(30, lambda: _diagnostic(peer, 'flma_ros/monitor')[0] is not None)   # it runs
    assert _diagnostic(peer, 'flma_ros/monitor')[0] is not None
    code, out, err = processes.stop(monitor)
    assert code == 0, err
    assert last_json(out)['monitor']['bag'] == str(bag) + '_1'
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
        values, answers, acts = command_array(Float64MultiArray(data=data), 4)
    except ValueError:
        return
    assert values.shape == (4,) and np.isfinite(values).all() and answers is None and acts is None


def _joint_state_bytes(k):
    """Return the CDR bytes of state k (distinct values everywhere) and those values."""
    ts = TYPESTORE
    cls = ts.types['sensor_msgs/msg/JointState']
    header = ts.types['std_msgs/msg/Header']
    time_cls = ts.types['builtin_interfaces/msg/Time']
    values = {'stamp': k * 1_000_000_000 + 1000 * k + 7,
              'position': k + np.array([0.1, 0.2, 0.3, 0.4]),
              'velocity': -k - np.array([0.5, 0.25, 0.125, 0.0625]),
              'effort': 10.0 * k + np.array([1.0, -2.0, 3.0, -4.0])}
    msg = cls(header=header(stamp=time_cls(sec=k, nanosec=1000 * k + 7), frame_id=''),
              name=NAMES, position=values['position'], velocity=values['velocity'],
              effort=values['effort'])
    return bytes(ts.serialize_cdr(msg, cls.__msgtype__)), values


ORIGINALS = [_joint_state_bytes(k) for k in range(8)]


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_bag_decoder_survives_corrupted_bytes(data):
    originals = ORIGINALS
    raws, intact = [], []
    for raw, _ in originals:
        raw = bytearray(raw)
        if data.draw(st.booleans()):                     # corrupt this one
            for _ in range(data.draw(st.integers(1, 4))):
                raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
            raw = raw[:data.draw(st.integers(1, len(raw)))]
        raws.append(bytes(raw))
    intact = [raw == original for raw, (original, _) in zip(raws, originals)]
    decoded = decode_joint_states(raws, NAMES)
    assert decoded.stamps.shape == decoded.status.shape == (len(raws),)
    assert decoded.joints == NAMES
    for name in ('position', 'velocity', 'effort'):
        assert getattr(decoded, name).shape == (len(raws), 4)
    # every message that came through intact decodes to its own values, whatever its
    # neighbours became
    for k, ok in enumerate(intact):
        if not ok:
            continue
        values = originals[k][1]
        assert decoded.status[k] == Status.USED
        assert decoded.stamps[k] == values['stamp']
        for name in ('position', 'velocity', 'effort'):
            np.testing.assert_array_equal(getattr(decoded, name)[k], values[name])


class _Recorder:
    """Stands in for a publisher: keeps what is published."""

    def __init__(self):
        self.published = []

    def publish(self, msg):
        self.published.append(msg)


class _StubController:
    """A controller object that returns a given torque, whatever the state."""

    def __init__(self, tau):
        self.tau = np.array(tau, dtype=float)

    def torque(self, t, q, qd, reference):
        return self.tau.copy()


def test_the_controller_node_never_publishes_a_non_finite_torque(ros_env):
    import rclpy
    from rclpy.context import Context
    from flma_ros.ros.nodes.controller import ControllerNode
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        node = ControllerNode(context=context)
        node.command_pub, node.reference_pub = _Recorder(), _Recorder()
        state = _state(GOOD)
        for k, tau in enumerate(([1.0, math.nan, 0.0, 0.0], [0.0, 0.0, -math.inf, 0.0])):
            node.config = node.config._replace(controller=_StubController(tau))
            state.header.stamp.nanosec = k * 1_000_000
            node.on_state(state)
            assert node.command_pub.published == [] and node.reference_pub.published == []
            assert node.last_problem == 'controller produced a non-finite torque'
        assert node.commands_published == 0 and node.states_received == 2
        # the same path with a finite torque publishes it, answering the state
        node.config = node.config._replace(controller=_StubController([1.0, 2.0, 3.0, 4.0]))
        state.header.stamp.nanosec = 2_000_000
        node.on_state(state)
        [command] = node.command_pub.published
        assert list(command.data) == [1.0, 2.0, 3.0, 4.0]
        assert command.layout.dim[0].label == 'answers=2000000'
        assert len(node.reference_pub.published) == 1 and node.commands_published == 1
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
