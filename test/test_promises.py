"""
Promises of the README that had no test (issue 16), each over real DDS.

The monitor's /diagnostics levels, read from the topic and from its bag.
"""

import json
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from helpers import bag_statuses, ERROR, level, OK, read_bag, WARN
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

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

        def reported():
            return any(level(s) == want_level and s.message.startswith(want_message)
                       for s in self.heard()[start:])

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
