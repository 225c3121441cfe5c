"""
Promises of the README that had no test (issue 16), each over real DDS.

The monitor's /diagnostics levels, read from the topic and from its bag; the plant's
parameters, /clock and use_sim_time; read-only parameters; signals to bringup; the
demo's summary against the README and analyze.
"""

import json
import math
import signal
import subprocess
import sys
import time

from conftest import CONFIG, REPO, wait_until_the_monitor_hears_the_controller
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from flma_ros.arm.flma import ArmModel
from flma_ros.control import ConstantReference, make_controller
from flma_ros.params import ArmSettings, node_defaults
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.simulate import simulate
from helpers import (bag_statuses, ERROR, last_json, level, OK, pinocchio_arm, pinocchio_period,
                     read_bag, stamp, WARN)
import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
import yaml

NAMES = ['joint1', 'joint2', 'joint3', 'joint4']
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _joint_state(k, position, velocity=()):
    msg = JointState(name=NAMES, position=list(position), velocity=list(velocity))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
    return msg


# -- the monitor's levels -------------------------------------------------------------------

class _FakeLoop:
    """The test plays plant and controller for a monitor: states and references it chooses."""

    Y = 0.5                   # the reference, every joint
    RADIUS = 0.1              # the attractor radius "the controller" announces

    def __init__(self, peer):
        self.peer = peer
        node = peer.node
        self.states = node.create_publisher(JointState, '/joint_states', 1000)
        self.references = node.create_publisher(JointState, '/flma/reference', 1000)
        self.settings = node.create_publisher(String, '/flma/controller_settings', LATCHED)
        self.diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', 100)
        self.k = 0

    def connect(self):
        """Wait until the monitor reads every topic, and announce the controller's settings."""
        publishers = (self.states, self.references, self.settings)
        self.peer.spin(60, lambda: all(p.get_subscription_count() > 0 for p in publishers))
        assert all(p.get_subscription_count() > 0 for p in publishers)
        self.settings.publish(String(data=json.dumps({
            'method': 'feedback_linearization', 'radius': self.RADIUS, 'target': 'sigma',
            'rate': 1000.0, 'theorem_rate': 1.0, 'conditions_met': True, 'eps': 0.01})))
        self.peer.spin(30, lambda: self.monitor()[1].get('radius') == str(self.RADIUS))
        assert self.monitor()[1].get('radius') == str(self.RADIUS)

    def monitor(self):
        return self.peer.status('flma_ros/monitor')

    def pair(self, norm):
        """
        Publish the next state and its reference, joint1 off by d = norm / sqrt(2).

        theta' = 0, so e1 = sigma1 - y = d and eta1 = theta1 - y = d: ||[e; eta]|| = norm.
        """
        d = norm / math.sqrt(2.0)
        self.states.publish(_joint_state(self.k, [self.Y + d] + [self.Y] * 3, [0.0] * 4))
        self.references.publish(_joint_state(self.k, [self.Y] * 4))
        self.k += 1

    def heard(self):
        return [s for m in self.peer.received['/diagnostics'] for s in m.status
                if s.name == 'flma_ros/monitor']

    def hold(self, norm, want_level, want_message, publish=True, deadline=30.0):
        """Keep the error at ``norm`` (a pair every 20 ms) until the monitor reports it."""
        start = len(self.heard())

        def judged(s):
            # a phase with the message of the one before ends only on a status that judged
            # its own norm, not on one sent before the monitor handled its first pair
            if norm is None:
                return True
            value = next((kv.value for kv in s.values if kv.key == 'norm'), 'None')
            return value != 'None' and float(value) == pytest.approx(norm, rel=1e-12)

        def reported():
            return any(level(s) == want_level and s.message.startswith(want_message)
                       and judged(s) for s in self.heard()[start:])

        end = time.monotonic() + deadline
        while time.monotonic() < end and not reported():
            if publish and norm is not None:
                self.pair(norm)
            self.peer.spin(0.02)
        assert reported(), (want_level, want_message,
                            [(level(s), s.message) for s in self.heard()[start:]][-5:])

    def announce_plant(self, message):
        self.diagnostics.publish(DiagnosticArray(status=[DiagnosticStatus(
            name='flma_ros/plant', level=DiagnosticStatus.OK, message=message)]))


#: the phases of the run and what the monitor must say in each (radius 0.1, tolerance 1e-3)
PHASES = [
    ('invalid', None, ERROR, 'invalid input: /joint_states: position contains non-finite'),
    ('converging', 0.8, OK, 'converging'),
    ('converging', 0.5, OK, 'converging'),
    ('grows before entering', 0.51, WARN, 'the error grows outside the attractor'),
    ('inside', 0.05, OK, 'inside the attractor'),
    ('leaves after entering', 0.2, WARN, 'left the attractor'),
    ('back inside', 0.05, OK, 'inside the attractor'),
    ('stale while the plant runs', None, ERROR, 'inputs stale'),
    ('the plant finished', None, OK, 'the plant finished its run'),
]


def test_the_monitor_levels_on_the_topic_and_in_its_bag(processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray, 10_000)
    peer.listen('/flma/tracking_error', Float64MultiArray, 10_000)
    monitor = processes.start('monitor', f'bag_path:={bag}', 'stale_timeout:=1.0',
                              'diagnostics_period:=0.1')
    loop = _FakeLoop(peer)
    loop.connect()
    for phase, norm, want_level, want_message in PHASES:
        if phase == 'invalid':          # before any valid state: one with a nan position
            loop.states.publish(_joint_state(0, [math.nan] + [loop.Y] * 3, [0.0] * 4))
            loop.hold(None, want_level, want_message)
            loop.k = 1
        elif phase.startswith('stale'):
            loop.hold(None, want_level, want_message, publish=False)
        elif phase == 'the plant finished':
            loop.announce_plant('finished')
            loop.hold(None, want_level, want_message, publish=False)
        else:
            loop.hold(norm, want_level, want_message)
            error = peer.received['/flma/tracking_error'][-1]
            assert error.data[8] == pytest.approx(norm, rel=1e-12) and error.data[9] == loop.RADIUS
    code, out, err = processes.stop(monitor)
    assert code == 0, err
    expected = [(lvl, message) for _, _, lvl, message in PHASES]

    def phases_in(statuses):
        """Return the distinct (level, message) runs of ``statuses`` that match a phase."""
        runs = []
        for s in statuses:
            for lvl, message in expected:
                if level(s) == lvl and s.message.startswith(message):
                    if not runs or runs[-1] != (lvl, message):
                        runs.append((lvl, message))
                    break
        return runs

    def without_repeats(items):
        return [x for i, x in enumerate(items) if i == 0 or items[i - 1] != x]

    # on the topic: the phases in order, each reported (the two converging phases are one)
    assert phases_in(loop.heard()) == without_repeats(expected)
    # in the bag: the monitor's own reports, the same phases in the same order, and the
    # fake plant's announcement
    messages, _ = read_bag(bag)
    recorded = [s for _, _, s in bag_statuses(messages, 'flma_ros/monitor')]
    assert phases_in(recorded) == without_repeats(expected)
    assert [s.message for _, _, s in bag_statuses(messages, 'flma_ros/plant')] == ['finished']
    # nothing but these levels was ever reported, besides waiting for the first state
    others = {(level(s), s.message) for s in loop.heard() + recorded
              if not any(level(s) == lvl and s.message.startswith(m) for lvl, m in expected)}
    assert others <= {(OK, 'waiting for states')}


# -- plant parameters over DDS, /clock and use_sim_time ---------------------------------------

Q0 = [0.9, 1.1, 0.8, 1.2]
QD0 = [0.1, -0.2, 0.3, 0.0]
UNCERTAINTY, SUBSTEPS, LIMIT = 0.2, 3, 40.0
#: a 20 Hz loop: RK4 with 3 substeps differs from 1 substep by about 1e-7 rad per period
#: there (by 1e-12 at 1 kHz, below what the comparison resolves)
RATE, PERIOD = 20.0, 0.05


def _paper_noise(t):
    """theta_noise of eqs. (111)-(112) with config/flma.yaml's values: sin t on x1' and x3'."""
    rate = np.zeros(8)
    rate[[0, 2]] = math.sin(t)
    return rate


def test_plant_parameters_reach_the_plant_and_the_controller_runs_on_sim_time(
        processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    duration = 1.0
    peer.listen('/clock', Clock, 100_000)
    peer.listen('/joint_states', JointState, 100_000)   # the plant waits for the peer too
    controller = processes.start('controller', 'use_sim_time:=true', f'rate:={RATE}')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    wait_until_the_monitor_hears_the_controller(peer)
    plant = processes.start(
        'plant', 'mode:=lockstep', f'duration:={duration}', 'wait_for_subscribers:=3',
        f'rate:={RATE}', 'disturbance.type:=paper', f'uncertainty:={UNCERTAINTY}',
        f'substeps:={SUBSTEPS}', f'effort_limit:={LIMIT}', f'initial_position:={Q0}',
        f'initial_velocity:={QD0}')
    peer.spin(180, lambda: plant.poll() is not None)
    out, err = plant.communicate(timeout=60)
    assert plant.returncode == 0, err
    n = last_json(out)['plant']['states_published']
    assert n == 21
    # the controller's diagnostics after the end carry the last simulation time
    peer.spin(10, lambda: any(stamp(m) == 1_000_000_000 for m in peer.received['/diagnostics']
                              for s in m.status if s.name == 'flma_ros/controller'))
    for proc in (controller, monitor):
        code, _, err = processes.stop(proc)
        assert code == 0, err
    messages, _ = read_bag(bag)
    # once each (a lockstep plant sends a state again when its answer is late, and the
    # controller answers it again: the plant uses the first answer)
    states = list({stamp(m): m for _, m in reversed(messages['/joint_states'])}.values())[::-1]
    answers = {}
    for _, m in messages['/effort_controller/commands']:
        answers.setdefault(int(m.layout.dim[0].label[len('answers='):]), m.data)
    stamps = [k * 50_000_000 for k in range(n)]
    assert [stamp(m) for m in states] == sorted(answers) == stamps
    commands = np.array([answers[s] for s in stamps])
    q = np.array([m.position for m in states])
    qd = np.array([m.velocity for m in states])
    effort = np.array([m.effort for m in states])
    # initial_position, initial_velocity: state 0
    assert q[0].tolist() == Q0 and qd[0].tolist() == QD0
    # effort_limit: the torque applied over each period is the command clipped, never beyond
    assert np.abs(commands).max() > 2 * LIMIT                # the limit is reached
    assert np.abs(effort).max() <= LIMIT
    np.testing.assert_array_equal(effort[1:], np.clip(commands[:-1], -LIMIT, LIMIT))
    # every period, independently of flma_ros: Pinocchio's ABA on the URDF with masses and
    # inertias x (1 + uncertainty), SUBSTEPS RK4 steps, the paper's noise, the applied torque
    arm = pinocchio_arm(UNCERTAINTY)
    for k in range(n - 1):
        q1, qd1 = pinocchio_period(arm, q[k], qd[k], effort[k + 1], k * PERIOD, PERIOD, SUBSTEPS,
                                   _paper_noise)
        np.testing.assert_allclose(q[k + 1], q1, rtol=0, atol=1e-9, err_msg=f'period {k}')
        np.testing.assert_allclose(qd[k + 1], qd1, rtol=0, atol=1e-9, err_msg=f'period {k}')
    # (which resolves the substeps: one RK4 step per period is off by far more)
    one_step = [pinocchio_period(arm, q[k], qd[k], effort[k + 1], k * PERIOD, PERIOD, 1,
                                 _paper_noise)[0] for k in range(n - 1)]
    assert np.abs(np.array(one_step) - q[1:]).max() > 1e-7
    # the whole run: the offline simulation of the same loop
    controller_law = make_controller(node_defaults('controller').controller, ArmModel.paper(),
                                     PERIOD)
    offline = simulate(controller_law, ConstantReference(math.pi / 6, n_joints=4), Q0, QD0,
                       duration, PERIOD,
                       plant=ArmModel(ArmSettings.default().scaled(UNCERTAINTY)),
                       disturbance=Disturbance.paper(), substeps=SUBSTEPS, effort_limit=LIMIT)
    np.testing.assert_allclose(q, offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qd, offline.qd, rtol=0, atol=1e-9)
    # /clock: the states' stamps, in order
    clock = [m.clock.sec * 10**9 + m.clock.nanosec for m in peer.received['/clock']]
    assert clock and clock == sorted(set(clock)) and clock[-1] == 1_000_000_000
    assert set(clock) <= {stamp(m) for m in states}
    # use_sim_time: the controller stamps its /diagnostics in simulation time (0 before the
    # first /clock), the plant and the monitor in wall-clock time
    recorded = bag_statuses(messages)
    controller_stamps = [t for _, t, s in recorded if s.name == 'flma_ros/controller']
    assert controller_stamps and max(controller_stamps) == 1_000_000_000
    assert all(t in {0} | set(clock) for t in controller_stamps)
    wall = time.time_ns()
    for name in ('flma_ros/plant', 'flma_ros/monitor'):
        stamps = [t for _, t, s in recorded if s.name == name]
        assert stamps and all(abs(t - wall) < 3600 * 10**9 for t in stamps), name


# -- parameters that cannot change at run time ------------------------------------------------

def test_read_only_parameters_are_refused_at_run_time_and_keep_their_value(
        processes, peer, tmp_path):
    bag, other = tmp_path / 'bag', tmp_path / 'other_bag'
    plant = processes.start('plant', 'wait_for_subscribers:=5')     # declared, never running
    monitor = processes.start('monitor', f'bag_path:={bag}')
    for node, name, new, old in (('plant', 'rate', 500.0, 1000.0),
                                 ('monitor', 'bag_path', str(other), str(bag))):
        request = SetParameters.Request(parameters=[Parameter(name, value=new).to_parameter_msg()])
        result = peer.call(SetParameters, f'/{node}/set_parameters', request, timeout=30)
        assert result.results[0].successful is False, (node, name)
        assert 'read-only' in result.results[0].reason and name in result.results[0].reason
        got = peer.call(GetParameters, f'/{node}/get_parameters',
                        GetParameters.Request(names=[name])).values[0]
        assert (got.double_value if node == 'plant' else got.string_value) == old
    for proc in (plant, monitor):
        code, out, err = processes.stop(proc)
        assert code == 0, err
    # the monitor recorded where it was told at start, and nowhere else
    assert last_json(out)['monitor']['bag'] == str(bag)
    assert (bag / 'metadata.yaml').is_file() and not other.exists()


# -- bringup: signals, its summary against analyze, the README's demo line -------------------

def _summary(out):
    """Return bringup's summary: the first line, and the JSON object after 'bag: ...'."""
    return out.splitlines()[0], json.loads(out[out.index('{'):])


def _bag_counts(bag):
    """Return {topic: message count} as the bag's metadata.yaml says and as rosbags reads it."""
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    listed = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    messages, _ = read_bag(bag)
    return listed, {topic: len(m) for topic, m in messages.items()}


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_bringup_mid_run_leaves_a_closed_bag(processes, peer, tmp_path, sig):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray, 10_000)
    proc = processes.start('bringup', f'bag_path:={bag}', 'mode:=lockstep', 'duration:=0.0')
    # mid-run: the monitor has recorded 500 states (duration 0: the plant never ends itself)
    peer.spin(120, lambda: int(peer.status('flma_ros/monitor')[1].get('states', 0)) >= 500)
    assert int(peer.status('flma_ros/monitor')[1].get('states', 0)) >= 500
    code, out, err = processes.stop(proc, sig)
    assert code == 0, err
    assert 'Traceback' not in err
    _, summary = _summary(out)
    assert summary['bag'] == str(bag) and summary['plant']['finished'] is False
    assert (bag / 'metadata.yaml').is_file()
    listed, read = _bag_counts(bag)
    assert listed == summary['messages']
    assert read == {topic: count for topic, count in listed.items() if count}
    # and nothing the plant published is missing
    assert read['/joint_states'] == summary['plant']['states_published'] >= 500


def test_the_demo_prints_the_readme_line_and_analyze_agrees_on_the_entry_time(
        processes, tmp_path):
    bag = tmp_path / 'bag'
    proc = processes.start_raw('bringup', '--ros-args', '--params-file', str(CONFIG),
                               '--params-file', str(REPO / 'config' / 'demo.yaml'),
                               '-p', f'bag_path:={bag}')
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    line, summary = _summary(out)
    # lockstep is deterministic: the README's line is exactly what the demo prints
    readme = [text for text in (REPO / 'README.md').read_text().splitlines()
              if text.startswith('t = 10.000 s: max |sigma - y| = ')]
    assert readme == [line]
    # the entry time: the closed form, bringup's summary and analyze on the same bag.
    # theta - y = eta0 exp(-t) per joint (theta' = sigma - theta; sigma - y dies within
    # milliseconds), eta0 = 1 - pi/6, so ||[e; eta]|| = 2 eta0 exp(-t) reaches 1e-3 at
    # t = ln(2 eta0 / 1e-3)
    entry = summary['attractor_entry_time']
    assert entry == pytest.approx(math.log(2 * (1 - math.pi / 6) / 1e-3), abs=2e-3)
    assert f'entered at t = {entry:.3f} s' in line
    analysis = subprocess.run([sys.executable, '-m', 'flma_ros', 'analyze', str(bag), '--json'],
                              capture_output=True, text=True, timeout=300)
    assert analysis.returncode == 0, analysis.stderr
    [analyzed] = json.loads(analysis.stdout)['bags']
    assert analyzed['attractor']['entry_time'] == pytest.approx(entry, abs=1e-9)
    assert analyzed['states'] == summary['messages']['/joint_states'] == 10001
