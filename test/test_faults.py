"""
Faults that must not take the loop down (issue 11), each reproduced over real DDS.

Dead and stopped readers, lost, restarted and doubled controllers, hostile
messages and parameter calls, full disks, bad command lines: the loop keeps
going, and loses nothing it promised.
"""

from contextlib import suppress
import json
import math
from pathlib import Path
import shutil
import signal
import subprocess
import time

from conftest import (controller_and_states, Peer, wait_until_the_monitor_has_the_end,
                      wait_until_the_monitor_hears_the_controller,
                      wait_until_the_plant_hears_the_monitor)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from flma_ros.arm.flma import ArmModel
from flma_ros.bag.reader import read_run
from flma_ros.bag.writer import BagRecorder, RESERVE_BYTES, RESERVE_NAME
from flma_ros.control import ConstantReference, make_controller
from flma_ros.params import node_defaults
from flma_ros.ros.messages import command_array, command_message
from flma_ros.ros.nodes.monitor import content, Repeats
from flma_ros.ros.qos import LOOP_DEPTH
from helpers import last_json, offline_fig2, read_bag, stamp, TYPESTORE
import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

HERE = Path(__file__).resolve().parent
NAMES = ['joint1', 'joint2', 'joint3', 'joint4']


def _monitor_states(peer) -> int:
    return int(peer.status('flma_ros/monitor')[1].get('states', 0))


def _wait_for_states(peer, n, timeout=120.0):
    peer.spin(timeout, lambda: _monitor_states(peer) >= n)
    assert _monitor_states(peer) >= n, f'the loop did not reach {n} states'


def _plant_time(peer) -> float:
    return float(peer.status('flma_ros/plant')[1].get('t', 0))


def _wait_for_plant_time(peer, t, timeout=120.0):
    peer.spin(timeout, lambda: _plant_time(peer) >= t)
    assert _plant_time(peer) >= t, f'the plant did not reach t = {t} s'


def _unique_states(messages):
    """Return the states of a bag by stamp, once each (a lockstep plant may resend one)."""
    seen = {}
    for _, msg in messages['/joint_states']:
        seen.setdefault(stamp(msg), msg)
    return [seen[s] for s in sorted(seen)]


# -- 1. readers that die or stop ---------------------------------------------------------

# A reader's fault must cost the monitor nothing. In realtime a monitor short of CPU loses
# states by itself (and counts them: see the next test), so the monitor's bag is checked
# in lockstep, where the plant waits for it; the monitor's own death, in realtime.
@pytest.mark.parametrize('victim, sig, mode', [('reader', signal.SIGKILL, 'lockstep'),
                                               ('reader', signal.SIGSTOP, 'lockstep'),
                                               ('monitor', signal.SIGKILL, 'realtime')])
def test_a_reader_that_dies_or_stops_never_takes_the_loop_down(processes, peer, tmp_path,
                                                               victim, sig, mode):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray)
    controller = processes.start('controller', 'controller.eps:=1.0')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    reader = processes.start_raw(str(HERE / 'reader.py'))
    assert reader.stdout.readline().strip() == 'ready'
    plant = processes.start('plant', f'mode:={mode}', 'duration:=5.0',
                            'wait_for_subscribers:=3')
    _wait_for_states(peer, 1500)
    if mode == 'lockstep':
        wait_until_the_plant_hears_the_monitor(peer)
    (reader if victim == 'reader' else monitor).send_signal(sig)
    out, err = plant.communicate(timeout=120)
    assert plant.returncode == 0, err
    stats = last_json(out)['plant']
    assert stats['states_published'] == 5001 and not stats['diverged']
    assert controller.poll() is None                          # the controller runs on
    if victim == 'reader':
        code, monitor_out, err = processes.stop(monitor)
        assert code == 0, err
        # the monitor kept up: every state the plant published is in its bag
        assert stats['monitor_waits_abandoned'] == 0
        recorded = _unique_states(read_bag(bag)[0])
        assert [stamp(m) for m in recorded] == [k * 1_000_000 for k in range(5001)]
        assert last_json(monitor_out)['monitor']['states_lost'] == 0
    reader.send_signal(signal.SIGCONT)
    code, _, err = processes.stop(controller)
    assert code == 0, err


def test_a_monitor_that_falls_behind_counts_what_it_lost(processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    # a monitor working off 3 s of backlog takes a core: the loop keeps its deadlines on
    # real-time priority, as a user would run it
    peer.listen('/diagnostics', DiagnosticArray)
    controller = processes.start('controller', 'controller.eps:=1.0', 'realtime_priority:=50')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    wait_until_the_monitor_hears_the_controller(peer)
    plant = processes.start('plant', 'duration:=9.0', 'wait_for_subscribers:=2',
                            'realtime_priority:=50')
    _wait_for_states(peer, 1000)
    # 2.8 s at 1 kHz, more than its history holds, in stops shorter than 1 s: with localhost
    # discovery rmw_fastrtps always uses shared memory, where Fast DDS breaks for good the
    # port of a reader that waited 1 s without progress (a stop of 3 s at once over UDP:
    # test_network.py)
    for _ in range(4):
        monitor.send_signal(signal.SIGSTOP)
        time.sleep(0.7)
        monitor.send_signal(signal.SIGCONT)
        time.sleep(0.02)
    out, err = plant.communicate(timeout=120)
    assert plant.returncode == 0, err
    published = last_json(out)['plant']['states_published']
    wait_until_the_monitor_has_the_end(peer)          # it works off its backlog first
    code, monitor_out, err = processes.stop(monitor)
    assert code == 0, err
    summary = last_json(monitor_out)['monitor']
    messages, _ = read_bag(bag)
    recorded = len(messages['/joint_states'])
    assert recorded < published
    assert summary['plant_published'] == published              # its final count arrived
    assert summary['states_lost'] == published - recorded       # counted exactly
    assert summary['messages']['/joint_states'] == recorded
    processes.stop(controller)


def _lockstep_loop(processes, peer, bag, duration):
    """Start controller (eps = 1), monitor and a lockstep plant; wait for 500 states."""
    peer.listen('/diagnostics', DiagnosticArray)
    controller = processes.start('controller', 'controller.eps:=1.0')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    wait_until_the_monitor_hears_the_controller(peer)
    # a command timeout longer than Fast DDS's stalls after the kill (2 s at a time): a run
    # stopped while it resent a state would exit 1 ("the run did not finish")
    plant = processes.start('plant', 'mode:=lockstep', f'duration:={duration}',
                            'wait_for_subscribers:=2', 'command_timeout:=10.0')
    _wait_for_states(peer, 500)
    wait_until_the_plant_hears_the_monitor(peer)
    return controller, monitor, plant


def test_lockstep_stops_waiting_for_a_dead_monitor(processes, peer, tmp_path):
    # a run far longer than the test: the plant cannot end before it has to give the monitor
    # up, however fast this machine runs lockstep (stopped once it has gone on without it)
    controller, monitor, plant = _lockstep_loop(processes, peer, tmp_path / 'bag', 600.0)
    monitor.kill()
    monitor.wait(timeout=10)

    def abandoned():
        return int(peer.status('flma_ros/plant')[1].get('monitor_waits_abandoned', 0))

    peer.spin(60, lambda: abandoned() >= 1)
    assert abandoned() == 1, 'the plant did not give up the dead monitor'
    given_up_at = _plant_time(peer)
    # it went on without it: half a monitor's lead past the point where it gave it up (at
    # first slowly: until the dead monitor's DDS lease ends, Fast DDS's writers stall on its
    # shared-memory port; docs/reliability.md, A killed node over shared memory)
    _wait_for_plant_time(peer, given_up_at + 0.25, timeout=60)
    code, out, err = processes.stop(plant)
    assert code == 0, err
    stats = last_json(out)['plant']
    assert not stats['diverged'] and stats['monitor_waits_abandoned'] == 1
    assert 'the monitor made no progress for 5 s' in err
    processes.stop(controller)


# -- 2. lockstep: a lost controller ----------------------------------------------------------

def test_lockstep_resumes_with_a_restarted_controller_and_the_same_result(
        processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray)
    first = processes.start('controller')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    wait_until_the_monitor_hears_the_controller(peer)
    plant = processes.start('plant', 'mode:=lockstep', 'duration:=3.0',
                            'wait_for_subscribers:=2', 'command_timeout:=0.3')
    _wait_for_states(peer, 800)
    first.kill()
    first.wait(timeout=10)

    def plant_level():
        status, _ = peer.status('flma_ros/plant')
        return None if status is None else status.level

    peer.spin(30, lambda: plant_level() == DiagnosticStatus.ERROR)
    status, values = peer.status('flma_ros/plant')
    assert status.level == DiagnosticStatus.ERROR and 'no command for the state' in status.message
    second = processes.restart('controller')
    out, err = plant.communicate(timeout=180)
    assert plant.returncode == 0, err
    assert 'no command answered the state of t =' in err and 'running again' in err
    stats = last_json(out)['plant']
    assert stats['command_timeouts'] >= 1 and stats['states_resent'] >= 1
    for proc in (second, monitor):
        code, _, err = processes.stop(proc)
        assert code == 0, err
    messages, _ = read_bag(bag)
    states = _unique_states(messages)
    offline = offline_fig2(3.0)
    assert [stamp(m) for m in states] == [k * 1_000_000 for k in range(3001)]
    np.testing.assert_allclose([m.position for m in states], offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose([m.velocity for m in states], offline.qd, rtol=0, atol=1e-9)


def test_a_late_answer_makes_the_plant_resend_and_the_bag_holds_every_state_once(
        processes, peer, tmp_path):
    """
    A controller (the peer) that answers one state late makes the plant send it again.

    The peer holds its answer to the state of t = 0.1 s until that state comes again (the
    plant's resend after command_timeout), then answers both, the held one first, as a
    controller that was late and then saw the resend does. The monitor records every state,
    and every command, once, and counts the resend and the repeated answer.
    """
    bag, n, late = tmp_path / 'bag', 301, 100_000_000
    law = make_controller(node_defaults('controller').controller, ArmModel.paper(), 1e-3)
    reference = ConstantReference(math.pi / 6, n_joints=4)
    commands = peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands',
                                          LOOP_DEPTH)
    seen, published = [], [0]

    def answer(msg):
        k = stamp(msg)
        seen.append(k)
        if k == late and seen.count(k) == 1:
            return                                          # late, this once
        tau = law.torque(k * 1e-9, np.array(msg.position), np.array(msg.velocity),
                         reference.sample(k * 1e-9))
        for _ in range(2 if k == late else 1):             # the held answer, then the resend's
            commands.publish(command_message(tau, k))
            published[0] += 1

    peer.node.create_subscription(JointState, '/joint_states', answer, LOOP_DEPTH)
    peer.listen('/diagnostics', DiagnosticArray)
    monitor = processes.start('monitor', f'bag_path:={bag}')
    # the monitor's reader of the commands matched before any is sent (they are volatile)
    peer.spin(60, lambda: commands.get_subscription_count() >= 1)
    assert commands.get_subscription_count() >= 1
    plant = processes.start('plant', 'mode:=lockstep', f'duration:={(n - 1) * 1e-3}',
                            'wait_for_subscribers:=2', 'command_timeout:=0.2')
    peer.spin(180, lambda: plant.poll() is not None)
    out, err = plant.communicate(timeout=60)
    assert plant.returncode == 0, err
    stats = last_json(out)['plant']
    assert stats['states_published'] == n and stats['command_timeouts'] >= 1
    assert stats['states_resent'] >= 1 and seen.count(late) >= 2
    # the monitor says how many resends it heard (all of them: lockstep waits for it)
    resent = stats['states_resent']
    assert len(seen) == n + resent                          # the peer heard every one too
    peer.spin(30, lambda: peer.status('flma_ros/monitor')[1].get('states_resent') == str(resent))
    assert peer.status('flma_ros/monitor')[1].get('states_resent') == str(resent)
    code, monitor_out, err = processes.stop(monitor)
    assert code == 0, err
    summary = last_json(monitor_out)['monitor']
    assert summary['states_resent'] == resent and summary['states_lost'] == 0
    assert summary['answers_repeated']['/effort_controller/commands'] == published[0] - n
    # every stamp in the bag exactly once, states and commands
    messages, _ = read_bag(bag)
    assert [stamp(m) for _, m in messages['/joint_states']] == [k * 10**6 for k in range(n)]
    answered = [command_array(m, 4).answers for _, m in messages['/effort_controller/commands']]
    assert answered == [k * 10**6 for k in range(n)]
    assert summary['messages']['/joint_states'] == n
    run = read_run(bag)
    assert run.stamps.size == n and not run.damage
    assert not any('repeat' in note for note in run.notes)


def test_the_monitor_tells_a_resend_by_its_contents():
    """A resend is the same names and values with the newest stamp; other values are not."""
    def state(position):
        return JointState(name=NAMES, position=position, velocity=[0.0] * 4,
                          effort=[1.0] * 4)

    repeats = Repeats()
    assert not repeats.repeats(100, content(state([0.1] * 4)))
    assert repeats.repeats(100, content(state([0.1] * 4)))          # another object, equal
    assert not repeats.repeats(100, content(state([0.2] * 4)))      # a second plant's: kept
    assert repeats.repeats(100, content(state([0.2] * 4)))
    assert not repeats.repeats(101, content(state([0.1] * 4)))      # a new stamp
    assert not repeats.repeats(100, content(state([0.1] * 4)))      # only the newest counts
    assert not repeats.repeats(None, ()) and not repeats.repeats(None, ())  # unlabelled
    assert repeats.count == 2
    first, again = command_message([1.0, 2.0, 3.0, 4.0], 100), command_message([1.0] * 4, 100)
    assert content(first) == content(command_message([1.0, 2.0, 3.0, 4.0], 100))
    assert content(first) != content(again)
    assert content(first) != content(command_message([1.0, 2.0, 3.0, 4.0], 100, 200))


def test_a_stalled_lockstep_run_exits_non_zero(processes, peer):
    peer.listen('/diagnostics', DiagnosticArray)
    controller = processes.start('controller')
    monitor = processes.start('monitor', 'bag_path:=/tmp/flma_stalled_bag_never_read')
    plant = processes.start('plant', 'mode:=lockstep', 'wait_for_subscribers:=2',
                            'command_timeout:=0.3')
    _wait_for_states(peer, 300)
    killed_ns = time.time_ns()
    controller.kill()

    def stalled_since_the_kill():
        # a status published before the kill may report an earlier stall that a command ended
        for msg in reversed(peer.received['/diagnostics']):
            if stamp(msg) < killed_ns:
                return False
            for status in msg.status:
                if status.name == 'flma_ros/plant':
                    return status.level == DiagnosticStatus.ERROR
        return False

    peer.spin(30, stalled_since_the_kill)
    assert stalled_since_the_kill(), 'the plant did not report the stall'
    code, out, err = processes.stop(plant)
    assert code == 1
    assert 'the run did not finish: stopped at t =' in err
    assert last_json(out)['plant']['finished'] is False
    processes.stop(monitor)


# -- 3. parameter calls of any type -----------------------------------------------------------

@pytest.mark.parametrize('node, name, value, reason', [
    ('controller', 'effort_limit', [1.0, 2.0], 'effort_limit must be a number or a list of 4'),
    ('controller', 'joint_names', [1, 2, 3, 4], 'read-only'),
    ('controller', 'controller.eps', 'abc', 'Wrong parameter type'),
    ('controller', 'controller.alpha', ['50', '60'], 'Wrong parameter type'),
    ('controller', 'controller.reference.value', [0.1, 0.2], 'a list of 4 numbers'),
    ('plant', 'uncertainty', [0.1, 0.2], 'Wrong parameter type'),
    ('plant', 'substeps', 0, 'out of range'),
])
def test_a_parameter_call_of_any_type_is_refused_with_the_reason(
        refusing, module_peer, node, name, value, reason):
    # one controller and one plant (started on first use) receive every call of this table
    proc = refusing.node(node)
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    result = module_peer.call(SetParameters, f'/{node}/set_parameters', request,
                              timeout=30).results[0]
    assert not result.successful and reason in result.reason
    got = module_peer.call(GetParameters, f'/{node}/get_parameters',
                           GetParameters.Request(names=['rate']))
    assert got.values[0].double_value == 1000.0            # alive and answering
    assert proc.poll() is None


@pytest.mark.parametrize('node', ['controller', 'plant'])
def test_a_node_that_refused_parameter_calls_stops_cleanly(refusing, node):
    # after every refusal above (or none, run alone): exit 0, no traceback on its stderr
    code, _, err = refusing.processes.stop(refusing.node(node))
    assert code == 0 and 'Traceback' not in err


class _Refusing:
    """The nodes the parameter calls go to: one per executable, started on first use."""

    def __init__(self, processes):
        self.processes = processes
        self.started = {}

    def node(self, exe):
        if exe not in self.started:
            self.started[exe] = self.processes.start(exe, 'wait_for_subscribers:=5')
        return self.started[exe]


@pytest.fixture(scope='module')
def refusing(module_processes):
    return _Refusing(module_processes)


# -- 4. doubled and restarted controllers -----------------------------------------------------

def test_a_second_controller_and_stray_commands_change_nothing_in_lockstep(
        processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray)
    controllers = [processes.start('controller'), processes.start('controller')]
    monitor = processes.start('monitor', f'bag_path:={bag}')
    stray = peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 10)
    plant = processes.start('plant', 'mode:=lockstep', 'duration:=4.0',
                            'wait_for_subscribers:=3')
    # the plant has seen all three command publishers (two controllers and this one)
    peer.spin(60, lambda: peer.status('flma_ros/plant')[1].get('command_publishers') == '3')
    assert _monitor_states(peer) < 3000               # the run is still going
    for _ in range(5):
        stray.publish(Float64MultiArray(data=[500.0, 0.0, 0.0, 0.0]))   # names no state
        peer.spin(0.05)
    out, err = plant.communicate(timeout=180)
    assert plant.returncode == 0, err
    stats = last_json(out)['plant']
    assert stats['commands_unmatched'] == 5
    # every state was answered twice: one answer acted, the other was dropped as a duplicate
    assert stats['commands_stale'] >= 3500 and stats['command_publishers'] >= 2
    warned = [s for m in peer.received['/diagnostics'] for s in m.status
              if s.name == 'flma_ros/plant' and 'command publishers' in s.message]
    assert warned and warned[0].level == DiagnosticStatus.WARN
    for proc in controllers + [monitor]:
        processes.stop(proc)
    messages, _ = read_bag(bag)
    states = _unique_states(messages)
    offline = offline_fig2(4.0)
    np.testing.assert_allclose([m.position for m in states], offline.q, rtol=0, atol=1e-9)


def test_a_restarted_controller_resumes_tracking_in_realtime(processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray)
    # eps = 1: a loop that tolerates the missed deadlines of a loaded machine, so that what
    # is measured is the restart (eps = 0.01 needs every deadline met: README, Realtime)
    first = processes.start('controller', 'controller.eps:=1.0')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    wait_until_the_monitor_hears_the_controller(peer)
    plant = processes.start('plant', 'wait_for_subscribers:=2')       # until stopped
    # the plant's time, not the monitor's count: a realtime monitor short of CPU loses states
    _wait_for_plant_time(peer, 3.0)
    first.kill()
    first.wait(timeout=10)
    restarted_at = _plant_time(peer)

    def plant_message():
        status, _ = peer.status('flma_ros/plant')
        return None if status is None else status.message

    # the plant brakes; a new controller can take seconds to start on a loaded machine, so
    # the run goes on until 3 s of states after its commands are back
    peer.spin(30, lambda: plant_message() == 'command timeout')
    assert plant_message() == 'command timeout'
    second = processes.restart('controller', 'controller.eps:=1.0')
    peer.spin(60, lambda: plant_message() != 'command timeout')
    assert plant_message() != 'command timeout', 'the restarted controller was never heard'
    _wait_for_plant_time(peer, _plant_time(peer) + 3.0)
    code, out, err = processes.stop(plant)
    assert code == 0, err
    assert not last_json(out)['plant']['diverged']
    for proc in (second, monitor):
        processes.stop(proc)
    messages, _ = read_bag(bag)
    states = {stamp(m): m for _, m in messages['/joint_states']}
    y = math.pi / 6
    e = np.array([np.array(states[k].position) + np.array(states[k].velocity) - y
                  for k in sorted(states)])
    ts = np.array(sorted(states)) * 1e-9
    first_start = np.abs(e[ts < 1.0]).max()
    after = np.abs(e[ts > restarted_at]).max()
    assert after <= first_start                # no transient worse than the first start
    assert np.abs(e[-1]).max() < 1e-3          # and it tracks again


def test_a_restarted_node_is_a_participant_of_an_id_no_node_had(processes, peer):
    """
    processes.restart's Fast DDS profile takes: the node listens on id 31's port.

    Its user-traffic port is the RTPS one (spec 9.6.1.1: 7400 + 250 domain + 11 + 2 id) in
    shared memory, mapped by the node: not id 0 or 1, the lowest free, as a plain start.
    """
    domain = int(processes.env['ROS_DOMAIN_ID'])
    port = f'/dev/shm/fastrtps_port{7400 + 250 * domain + 11 + 2 * 31}'
    controller = processes.restart('controller')
    peer.spin(60, lambda: 'controller' in peer.node.get_node_names())
    assert 'controller' in peer.node.get_node_names()
    assert port in Path(f'/proc/{controller.pid}/maps').read_text()
    code, _, err = processes.stop(controller)
    assert code == 0, err


# -- 5. hostile messages ---------------------------------------------------------------------

def _state(names, position, velocity, stamp_ns=0):
    msg = JointState(name=names, position=position, velocity=velocity)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    return msg


def test_a_huge_joint_state_is_refused_at_once_with_a_short_line(processes, peer):
    controller, pub = controller_and_states(processes, peer)
    pub.publish(_state(['joint1'] * 100_000, [0.1] * 100_000, [0.0] * 100_000))
    sent = time.monotonic()
    pub.publish(_state(NAMES, [1.0] * 4, [0.0] * 4, 1_000_000))
    peer.spin(10, lambda: len(peer.received['/effort_controller/commands']) >= 1)
    assert len(peer.received['/effort_controller/commands']) == 1
    assert time.monotonic() - sent < 5.0       # was 100 s: the check is linear now
    code, _, err = processes.stop(controller)
    assert code == 0
    lines = [line for line in err.splitlines() if 'rejected joint state' in line]
    assert lines and max(map(len, lines)) < 300


def test_absurd_states_get_no_torque(processes, peer):
    controller, pub = controller_and_states(processes, peer)
    pub.publish(_state(NAMES, [1e300, 0.0, 0.0, 0.0], [0.0] * 4))
    peer.spin(10, lambda: peer.status('flma_ros/controller')[1].get('states_rejected') == '1')
    pub.publish(_state(NAMES, [0.0] * 4, [2e3, 0.0, 0.0, 0.0], 1_000_000))
    peer.spin(10, lambda: peer.status('flma_ros/controller')[1].get('states_rejected') == '2')
    status, _ = peer.status('flma_ros/controller')
    assert status.level == DiagnosticStatus.WARN and 'beyond max_speed 1000' in status.message
    pub.publish(_state(NAMES, [1.0] * 4, [0.0] * 4, 2_000_000))
    peer.spin(10, lambda: len(peer.received['/effort_controller/commands']) >= 1)
    commands = peer.received['/effort_controller/commands']
    assert len(commands) == 1 and np.isfinite(commands[0].data).all()
    assert np.abs(commands[0].data).max() < 1e4
    code, _, err = processes.stop(controller)
    assert 'a joint position of 1e+300 is beyond max_position 1000' in err


def test_a_huge_command_stops_the_plant_as_diverged(processes, peer):
    # capped at the FLMA's effort limit (50000 N m), held (no command timeout): the arm
    # spins up past max_speed
    peer.listen('/diagnostics', DiagnosticArray)
    pub = peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 10)
    peer.listen('/joint_states', JointState)
    plant = processes.start('plant', 'wait_for_subscribers:=1', 'start_delay:=0.0',
                            'command_timeout:=0.0')
    peer.spin(30, lambda: len(peer.received['/joint_states']) > 5
              and pub.get_subscription_count() > 0)
    assert pub.get_subscription_count() > 0
    pub.publish(Float64MultiArray(data=[1e300, 0.0, 0.0, 0.0]))
    peer.spin(10, lambda: plant.poll() is not None)
    out, err = plant.communicate(timeout=60)
    assert plant.returncode == 1
    assert 'integration diverged' in err and 'Traceback' not in err
    assert last_json(out)['plant']['diverged'] is True
    levels = [s.level for m in peer.received['/diagnostics'] for s in m.status
              if s.name == 'flma_ros/plant']
    assert DiagnosticStatus.ERROR in levels
    peer.spin(5, lambda: any(m.effort[0] for m in peer.received['/joint_states']))
    assert max(abs(m.effort[0]) for m in peer.received['/joint_states']) == 50000.0


def test_the_monitor_stays_bounded_without_references(processes, peer):
    monitor = processes.start('monitor', 'bag_path:=/tmp/flma_unpaired_bag_never_read')
    peer.listen('/diagnostics', DiagnosticArray)
    pub = peer.node.create_publisher(JointState, '/joint_states', 1000)
    peer.spin(30, lambda: pub.get_subscription_count() > 0)
    n = 3 * LOOP_DEPTH
    # state 0 first, until the monitor counts it: its reader has matched the peer's writer
    pub.publish(_state(NAMES, [1.0] * 4, [0.0] * 4, 0))
    peer.spin(30, lambda: _monitor_states(peer) >= 1)
    for k in range(1, n):
        pub.publish(_state(NAMES, [1.0] * 4, [0.0] * 4, k * 1_000_000))
        if k % 10 == 0:                       # about the loop's 1 kHz, as a plant sends them
            peer.spin(0.01)
    peer.spin(20, lambda: _monitor_states(peer) >= n)
    assert _monitor_states(peer) == n
    _, values = peer.status('flma_ros/monitor')
    assert int(values['pending']) <= LOOP_DEPTH
    assert int(values['unpaired']) == n - LOOP_DEPTH
    processes.stop(monitor)


def test_a_negative_clock_is_refused_and_the_run_goes_on(processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    clock = peer.node.create_publisher(Clock, '/clock', 10)
    # start_delay: the peer's /clock is discovered (over UDP) before the short run ends
    proc = processes.start('bringup', f'bag_path:={bag}', 'mode:=lockstep', 'duration:=2.0',
                           'use_sim_time:=true', 'start_delay:=3.0')
    end = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < end:
        msg = Clock()
        msg.clock.sec = -5
        clock.publish(msg)
        peer.spin(0.05)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert 'rejected a /clock message with time -5 s' in err and 'Traceback' not in err
    summary = json.loads(out[out.index('{'):])
    # every state once, also those a lockstep stall of command_timeout on a loaded machine
    # sent again (the monitor counts the resends, it does not record them)
    assert summary['messages']['/joint_states'] == 2001
    assert summary['states_resent'] <= summary['plant']['states_resent']
    assert summary['plant']['states_published'] == 2001 and summary['states_lost'] == 0


def test_the_plant_starts_only_with_a_command_publisher_of_the_right_type(
        processes, peer, ros_env):
    peer.listen('/joint_states', JointState)
    plant = processes.start('plant', 'wait_for_subscribers:=1', 'start_delay:=0.0')
    other = Peer(ros_env)                 # a participant of its own: a topic has one type there
    try:
        other.node.create_publisher(String, '/effort_controller/commands', 10)

        def the_graph_has_both():        # the plant, and the String publisher
            return peer.node.count_publishers('/joint_states') > 0 and \
                len(peer.node.get_publishers_info_by_topic('/effort_controller/commands')) > 0

        peer.spin(30, the_graph_has_both)
        assert the_graph_has_both()
        peer.spin(2.0)
        assert peer.received['/joint_states'] == []        # a String publisher is no controller
        peer.node.create_publisher(Float64MultiArray, '/effort_controller/commands', 10)
        peer.spin(30, lambda: len(peer.received['/joint_states']) > 0)
        assert peer.received['/joint_states']
    finally:
        other.close()
    processes.stop(plant)


# -- 6. a full disk -----------------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """Return a 2 MB tmpfs, or skip where this machine cannot mount one."""
    where = tmp_path / 'small_disk'
    where.mkdir()
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=2m', 'tmpfs', str(where)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {mounted.stderr.strip()}')
    yield where
    subprocess.run(['umount', '-l', str(where)], capture_output=True)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_full_disk_stops_recording_cleanly_and_the_loop_goes_on(processes, peer, small_disk,
                                                                  storage):
    bag = small_disk / 'bag'
    peer.listen('/diagnostics', DiagnosticArray)
    controller = processes.start('controller')
    monitor = processes.start('monitor', f'bag_path:={bag}', f'storage:={storage}')
    # about 1 MB of bag per second of arm: the 1.5 MB the reserve leaves fill in about 1.5 s
    plant = processes.start('plant', 'mode:=lockstep', 'duration:=4.0',
                            'wait_for_subscribers:=2')
    peer.spin(300, lambda: plant.poll() is not None)
    out, err = plant.communicate(timeout=60)
    assert plant.returncode == 0, err
    published = last_json(out)['plant']['states_published']
    wait_until_the_monitor_has_the_end(peer)          # what it holds is counted by then
    code, monitor_out, err = processes.stop(monitor)
    assert code == 0, err
    assert 'recording stopped: writing the bag failed' in err and 'Traceback' not in err
    summary = last_json(monitor_out)['monitor']
    errors = [s for m in peer.received['/diagnostics'] for s in m.status
              if s.name == 'flma_ros/monitor' and s.level == DiagnosticStatus.ERROR]
    assert errors and errors[-1].message.startswith('recording stopped')
    # the bag opens, and holds exactly what the summary says
    messages, _ = read_bag(bag)
    for topic, count in summary['messages'].items():
        assert len(messages.get(topic, [])) == count, topic
    states = summary['messages']['/joint_states']
    assert 0 < states < published
    # every state is either in the bag or counted as not written, once (a lockstep plant may
    # send a state twice: the monitor counts the resend, and records the state once)
    assert states + summary['not_written']['/joint_states'] == published
    assert not (bag / RESERVE_NAME).exists()          # its room was given back
    processes.stop(controller)


def _recorded_state(k: int) -> bytes:
    """Return the k-th state of a 20-joint arm at 1 kHz, serialized (about 500 bytes)."""
    types = TYPESTORE.types
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=k // 1000, nanosec=k % 1000 * 10**6),
        frame_id='')
    msg = types['sensor_msgs/msg/JointState'](
        header=header, name=[f'joint{i}' for i in range(20)], position=np.arange(20.0) + k,
        velocity=np.zeros(20), effort=np.zeros(20))
    return bytes(TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_full_disk_bag_is_closed_in_the_room_of_the_reserve(small_disk, storage):
    """The recorder gives the reserve back before it closes the bag: closing needs that room."""
    # another file takes the disk but for the reserve and ~120 kB: the bag fills the rest
    free = shutil.disk_usage(small_disk).free
    (small_disk / 'filler').write_bytes(b'\1' * (free - RESERVE_BYTES - 120 * 1024))
    # settings of 32 kB: the bag keeps them twice (metadata.yaml and the storage file)
    custom = {'flma_ros': json.dumps({'method': 'feedback_linearization', 'note': 'x' * 32768})}
    recorder = BagRecorder(small_disk / 'bag', storage, custom, flush_period=0.0)
    recorder.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    k = 0
    while recorder.failure is None and k < 10_000:
        recorder.write('/joint_states', k * 10**6, _recorded_state(k))
        recorder.flush()                    # every state: what fails is one message
        k += 1
    for n in range(5):                      # after the failure: counted, not written
        recorder.write('/joint_states', (k + n) * 10**6, _recorded_state(k + n))
    recorder.close()
    recorder.close()
    assert recorder.failure.startswith('writing the bag failed')
    assert recorder.failure.endswith('closed with what its last flush had written')
    # the reserve is gone, and its room was needed: what closing wrote is more than what
    # the failure left free, so less than the reserve is free now
    assert sorted(p.name for p in recorder.path.iterdir()) == \
        sorted(['metadata.yaml', f'bag.{"mcap" if storage == "mcap" else "db3"}'])
    assert not (recorder.path / RESERVE_NAME).exists()
    assert shutil.disk_usage(small_disk).free < RESERVE_BYTES
    # the bag opens, with its index, and holds exactly what the recorder counted
    written = recorder.counts['/joint_states']
    assert written > 50 and written + recorder.not_written['/joint_states'] == k + 5
    messages, _ = read_bag(recorder.path)
    assert [stamp(m) for _, m in messages['/joint_states']] == \
        [n * 10**6 for n in range(written)]
    run = read_run(recorder.path)
    assert run.messages == {'/joint_states': written} and not run.damage
    assert run.settings.get('method') == 'feedback_linearization'


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_bag_on_a_disk_another_filled_closes_in_the_reserve_s_room(small_disk, storage):
    """Closing gives the reserve back first: with no other room, the bag still closes whole."""
    custom = {'flma_ros': json.dumps({'method': 'feedback_linearization', 'note': 'x' * 32768})}
    recorder = BagRecorder(small_disk / 'bag', storage, custom, flush_period=0.0)
    recorder.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    for k in range(100):
        recorder.write('/joint_states', k * 10**6, _recorded_state(k))
    recorder.flush()
    # another program takes every byte left: only the reserve's room is there for closing
    with open(small_disk / 'filler', 'wb', buffering=0) as filler:
        with suppress(OSError):
            while True:
                filler.write(b'\1' * 4096)
    assert shutil.disk_usage(small_disk).free == 0
    recorder.close()
    assert recorder.failure is None and recorder.counts['/joint_states'] == 100
    assert sorted(p.name for p in recorder.path.iterdir()) == \
        sorted(['metadata.yaml', f'bag.{"mcap" if storage == "mcap" else "db3"}'])
    messages, _ = read_bag(recorder.path)
    assert [stamp(m) for _, m in messages['/joint_states']] == [n * 10**6 for n in range(100)]
    run = read_run(recorder.path)
    assert run.messages == {'/joint_states': 100} and not run.damage
    assert run.settings.get('method') == 'feedback_linearization'


# -- 7. bad command lines ------------------------------------------------------------------

BAD_COMMAND_LINES = [
    ('plant', ['-p', 'foo'], "Couldn't parse parameter override rule: '-p foo'"),
    ('plant', ['-p', ':=1'], "Couldn't parse parameter override rule: '-p :=1'"),
    ('plant', ['--params-file'], "Couldn't parse trailing --params-file flag"),
    ('plant', ['--params-file', '/nonexistent.yaml'], "Couldn't parse params file"),
    ('plant', ['-r'], "Couldn't parse trailing -r flag"),
    ('plant', ['-p', 'substeps:=[1,2]'], 'substeps must be a whole number, got (1, 2)'),
    ('plant', ['-p', 'effort_limit:=[1.0,2.0]'], 'effort_limit must be a number or a list of 4'),
    ('plant', ['-p', 'joint_names:=5'], 'joint_names must be a list of strings, got 5'),
    ('plant', ['-p', 'joint_names:=abcd'], "joint_names must be a list of strings, got 'abcd'"),
    ('plant', ['-p', 'command_deadline:=0.01'], 'command_deadline 0.01 s is longer than the'),
    ('plant', ['-p', 'realtime_priority:=100'], 'realtime_priority must be <= 99, got 100'),
    ('plant', ['-p', 'cpu_affinity:=[999]'], 'cpu_affinity: CPU 999 does not exist'),
    ('monitor', ['-p', 'bag_path:=5'], 'bag_path must be a string, got 5'),
    ('monitor', ['-p', 'storage:=[a,b]'], "storage must be a string, got ('a', 'b')"),
    ('controller', ['-p', 'delay:=-1'], 'delay must be >= 0, got -1'),
    ('controller', ['-p', 'safe_torque:=abc'], 'safe_torque must be a list of numbers'),
    ('controller', ['-p', 'controller.delay:=2'], "unknown parameter 'controller.delay'"),
    ('controller', ['-p', 'delay:=2'], 'exact sigma gain'),
]


@pytest.mark.parametrize('exe, args, message', BAD_COMMAND_LINES)
def test_a_bad_command_line_gets_one_line_and_exit_2(in_process, exe, args, message):
    code, _, err = in_process.run_raw(exe, '--ros-args', *args)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f'{exe}: ') and message in err


@pytest.mark.parametrize('exe, args, message', [
    next(case for case in BAD_COMMAND_LINES if case[0] == exe)
    for exe in ('plant', 'monitor', 'controller')])
def test_the_process_of_a_bad_command_line_exits_2_with_one_line(processes, exe, args, message):
    # the real process, one per executable: its exit code and its stderr
    proc = processes.start_raw(exe, '--ros-args', *args)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f'{exe}: ') and message in err


@pytest.mark.parametrize('exe', ['plant', 'controller'])
def test_a_joint_without_an_effort_limit_is_refused_in_one_line(in_process, tmp_path, exe):
    urdf = tmp_path / 'arm.urdf'
    urdf.write_text((HERE.parent / 'urdf' / 'flma.urdf').read_text().replace(
        'effort="50000"', 'effort="0"', 1))
    code, _, err = in_process.run(exe, f'urdf_path:={urdf}')
    assert code == 2, err
    assert err.strip() == (f'{exe}: joint joint1 of {urdf} has no effort limit (<limit effort> '
                           'absent or 0): give effort_limit for it [N m], or set '
                           'unlimited_effort: true')


def test_a_bad_monitor_parameter_leaves_no_bag(in_process, tmp_path):
    bag = tmp_path / 'bag'
    code, _, err = in_process.run('monitor', f'bag_path:={bag}', 'nice:=abc')
    assert code == 2 and "nice must be a whole number, got 'abc'" in err
    assert not bag.exists()


# -- 8. a killed recorder ----------------------------------------------------------------------

@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_killed_monitor_loses_at_most_about_one_second(processes, peer, tmp_path, storage):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray)
    controller = processes.start('controller')
    monitor = processes.start('monitor', f'bag_path:={bag}', f'storage:={storage}')
    plant = processes.start('plant', 'mode:=lockstep', 'wait_for_subscribers:=2',
                            'duration:=60.0')
    _wait_for_states(peer, 3000)
    before = (time.monotonic(), _monitor_states(peer))
    peer.spin(1.0)
    at_kill = (time.monotonic(), _monitor_states(peer))
    rate = (at_kill[1] - before[1]) / (at_kill[0] - before[0])          # states per second
    monitor.kill()
    monitor.wait(timeout=10)
    processes.stop(plant)
    processes.stop(controller)
    assert not (bag / 'metadata.yaml').exists()
    run = read_run(bag)
    assert any('no metadata.yaml' in note for note in run.damage)
    # the recovered states are the start of the run, without holes
    assert run.t[0] == 0.0
    np.testing.assert_allclose(np.diff(run.t), 1e-3, atol=1e-9)
    # what was lost: at most one flush period (1 s) of states, plus the diagnostics' age
    lost = at_kill[1] - run.t.size
    assert lost <= rate * (1.0 + 0.25), (lost, rate)
