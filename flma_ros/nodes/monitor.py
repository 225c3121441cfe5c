"""
``monitor``: tracking errors, attractor membership and a rosbag2 recording of the loop.

Subscribes /joint_states, /flma/reference and /effort_controller/commands
(raw, so the bag holds the bytes as received, with receive timestamps).
For each reference it pairs the state with the same stamp and publishes
/flma/tracking_error (std_msgs/Float64MultiArray labelled
e1..e4 = sigma_i - y_i, eta1..eta4 = theta_i - y_i, norm = ||[e; eta]||, radius)
and, periodically, /diagnostics (OK inside the attractor, WARN outside,
ERROR when inputs are stale or invalid). Everything is recorded to a bag
(mcap or sqlite3) that is closed, with a valid metadata.yaml, on shutdown,
SIGINT or SIGTERM. The bag's custom data ``flma_ros`` (JSON) names the
controller settings, the disturbance, the radius and the rate.
"""

from datetime import datetime, timezone
import json
import math
import os
import time
from types import SimpleNamespace

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from flma_ros import metrics
from flma_ros.bag import BagRecorder, STORAGES
from flma_ros.control import reference_from_mapping
from flma_ros.nodes import params
from flma_ros.nodes.common import (COMMANDS, ConfigurationError, DIAGNOSTICS, JOINT_STATES,
                                   LOOP_QOS, REFERENCE, run, STATUS_QOS, TRACKING_ERROR)
from flma_ros.nodes.messages import (command_array, float_array, joint_arrays,
                                     TRACKING_ERROR_LABELS)
from flma_ros.simulation import Disturbance
from flma_ros.theory import attractor_radius, flma_theorem
from flma_ros.validation import non_negative, per_joint, positive
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

TOPICS = {
    JOINT_STATES: ('sensor_msgs/msg/JointState', JointState),
    REFERENCE: ('sensor_msgs/msg/JointState', JointState),
    COMMANDS: ('std_msgs/msg/Float64MultiArray', Float64MultiArray),
    TRACKING_ERROR: ('std_msgs/msg/Float64MultiArray', Float64MultiArray),
    DIAGNOSTICS: ('diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray),
}
RECORDED_INPUTS = (JOINT_STATES, REFERENCE, COMMANDS)


def default_bag_path() -> str:
    """Return ``runs/<UTC time>/bag``."""
    return f'runs/{datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")}/bag'


def build(values: dict) -> SimpleNamespace:
    """Return the monitor's configuration from its parameters, or raise ValueError."""
    settings = params.nested(values, 'controller')
    disturbance = Disturbance.from_mapping(params.nested(values, 'disturbance'))
    eps = positive('controller.eps', settings.get('eps', 0.01))
    alpha = per_joint('controller.alpha', settings.get('alpha', 50.0), True)
    k_gain = positive('controller.k_gain', settings.get('k_gain', 2000.0))
    theorem = flma_theorem(eps, float(alpha.min()), k_gain, disturbance)
    radius, radius_source = attractor_radius(eps, float(alpha.min()), k_gain, disturbance)
    reference = reference_from_mapping(settings.get('reference', {}))
    joint_names = list(values['joint_names'])
    if values['storage'] not in STORAGES:
        raise ValueError(f"unknown bag storage {values['storage']!r}; use mcap or sqlite3")
    custom = {
        'method': settings.get('method'), 'eps': eps, 'alpha': alpha.tolist(),
        'k_gain': k_gain, 'discretization': settings.get('discretization'),
        'target': settings.get('target'), 'reference': reference.describe(),
        'rate': positive('rate', values['rate']), 'joint_names': joint_names,
        'disturbance': None if disturbance is None else disturbance.describe(),
        'radius': radius, 'radius_source': radius_source,
        'theorem_rate': theorem.rate, 'conditions_met': theorem.conditions_met,
    }
    return SimpleNamespace(
        joint_names=joint_names, theorem=theorem, radius=radius, custom=custom,
        # membership: within the radius, or within the tolerance when the radius is
        # (nearly) 0, as it is without disturbance (T1 = 0)
        inside_radius=max(radius, non_negative('attractor_tolerance',
                                               values['attractor_tolerance'])),
        stale_timeout=positive('stale_timeout', values['stale_timeout']),
        diagnostics_period=positive('diagnostics_period', values['diagnostics_period']))


class MonitorNode(Node):
    """Computes and records."""

    def __init__(self, **kwargs):
        super().__init__('monitor', automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        params.declare_defaults(self, 'monitor', {
            'bag_path': '', 'storage': 'mcap', 'stale_timeout': 0.5,
            'diagnostics_period': 0.1, 'nice': 5, 'attractor_tolerance': 1e-3})
        values = params.snapshot(self)
        try:
            config = build(values)
            self._apply(config)
            self.recorder = BagRecorder(values['bag_path'] or default_bag_path(),
                                        values['storage'],
                                        {'flma_ros': json.dumps(config.custom)})
        except (ValueError, OSError) as exc:
            raise ConfigurationError(str(exc)) from None
        params.guard(self, build, self._apply,
                     ('bag_path', 'storage', 'diagnostics_period', 'nice'))
        # recording is less urgent than control: on a busy machine the loop gets the CPU
        # first; nothing is lost, the loop's topics keep every message for the monitor
        if int(values['nice']) > 0:
            os.nice(int(values['nice']))
        for topic, (msgtype, _) in TOPICS.items():
            self.recorder.add_topic(topic, msgtype)
        self.error_pub = self.create_publisher(Float64MultiArray, TRACKING_ERROR, STATUS_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, STATUS_QOS)
        for topic in RECORDED_INPUTS:
            msg_class = TOPICS[topic][1]
            self.create_subscription(msg_class, topic,
                                     lambda data, topic=topic: self.on_raw(topic, data),
                                     LOOP_QOS, raw=True)
        self.create_timer(self.diagnostics_period, self.publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._states = {}               # stamp -> (q, qd), awaiting their reference
        self._references = {}           # stamp -> y, awaiting their state
        self.received = dict.fromkeys(RECORDED_INPUTS, 0)
        self.invalid = 0
        self.last_problem = ''
        self.last_error = None          # (stamp, e, eta, norm)
        self.entry_stamp = None
        self._last_input = None          # monotonic time of the last state

    def _apply(self, config: SimpleNamespace):
        self.__dict__.update({k: v for k, v in vars(config).items() if k != 'custom'})

    # -- inputs -----------------------------------------------------------

    def on_raw(self, topic: str, data: bytes):
        """Record one message as received, then use it."""
        self.recorder.write(topic, self.get_clock().now().nanoseconds, data)
        self.received[topic] += 1
        msg = deserialize_message(data, TOPICS[topic][1])
        try:
            if topic == JOINT_STATES:
                stamp, q, qd = joint_arrays(msg, self.joint_names)
                self._last_input = time.monotonic()
                self._pair(stamp, state=(q, qd))
            elif topic == REFERENCE:
                stamp, y, _ = joint_arrays(msg, self.joint_names, need_velocity=False)
                self._pair(stamp, reference=y)
            else:
                command_array(msg)
        except ValueError as exc:
            self.invalid += 1
            self.last_problem = f'{topic}: {exc}'
            self.get_logger().warning(f'invalid {topic}: {exc}', throttle_duration_sec=1.0)

    def _pair(self, stamp: int, state=None, reference=None):
        """Match a state and the reference with the same stamp, whichever comes first."""
        if state is None:
            state = self._states.pop(stamp, None)
        else:
            reference = self._references.pop(stamp, None)
        if state is None or reference is None:
            (self._states if state is not None else self._references)[stamp] = \
                state if state is not None else reference
            return
        for pending in (self._states, self._references):
            for old in [s for s in pending if s < stamp]:
                del pending[old]
        q, qd = state
        y = reference
        e = metrics.output_error(q, qd, y)
        eta = metrics.position_error(q, y)
        norm = float(metrics.error_norm(e, eta))
        self.last_error = (stamp, e, eta, norm)
        if self.entry_stamp is None and metrics.inside(norm, self.inside_radius):
            self.entry_stamp = stamp
        msg = float_array(np.concatenate([e, eta, [norm, self.radius]]), TRACKING_ERROR_LABELS)
        self._publish(self.error_pub, TRACKING_ERROR, msg)

    def _publish(self, publisher, topic: str, msg):
        publisher.publish(msg)
        self.recorder.write(topic, self.get_clock().now().nanoseconds, serialize_message(msg))

    # -- diagnostics --------------------------------------------------------

    def status(self) -> DiagnosticStatus:
        """Return the current diagnostic status."""
        status = DiagnosticStatus(name='flma_ros/monitor', hardware_id='flma')
        stale = self._last_input is not None and \
            time.monotonic() - self._last_input > self.stale_timeout
        norm = self.last_error[3] if self.last_error else math.nan
        inside = bool(self.last_error and metrics.inside(norm, self.inside_radius))
        if stale or (self.last_error and not math.isfinite(norm)):
            status.level = DiagnosticStatus.ERROR
            status.message = 'inputs stale' if stale else 'non-finite tracking error'
        elif self.last_problem and self.invalid and not self.last_error:
            status.level = DiagnosticStatus.ERROR
            status.message = f'invalid input: {self.last_problem}'
        elif self.last_error is None:
            status.level = DiagnosticStatus.WARN
            status.message = 'waiting for states'
        elif inside:
            status.level = DiagnosticStatus.OK
            status.message = 'inside the attractor'
        else:
            status.level = DiagnosticStatus.WARN
            status.message = 'outside the attractor'
        values = {'norm': norm, 'radius': self.radius, 'inside_radius': self.inside_radius,
                  'rate': self.theorem.rate,
                  'inside': inside, 'theorem_conditions_met': self.theorem.conditions_met,
                  'states': self.received[JOINT_STATES],
                  'references': self.received[REFERENCE],
                  'commands': self.received[COMMANDS], 'invalid_inputs': self.invalid}
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        return status

    def publish_diagnostics(self):
        """Publish and record /diagnostics."""
        msg = DiagnosticArray(status=[self.status()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._publish(self.diagnostics_pub, DIAGNOSTICS, msg)

    def summary(self) -> dict:
        """Return final errors, attractor entry time, message counts and the bag path."""
        out = {'bag': str(self.recorder.path), 'messages': dict(self.recorder.counts),
               'radius': self.radius, 'inside_radius': self.inside_radius,
               'invalid_inputs': self.invalid}
        if self.last_error:
            stamp, e, eta, norm = self.last_error
            out.update({'t_final': stamp * 1e-9,
                        'output_error_final': float(np.max(np.abs(e))),
                        'eta_final': float(np.max(np.abs(eta))), 'norm_final': norm,
                        'attractor_entry_time': None if self.entry_stamp is None
                        else self.entry_stamp * 1e-9})
        return out

    def destroy_node(self):
        """Close the bag before the node goes."""
        self.recorder.close()
        super().destroy_node()


def main() -> int:
    """Run the monitor until stopped; the bag is closed on the way out."""
    return run('monitor', [MonitorNode], description=__doc__,
               after=lambda nodes: print(json.dumps({'monitor': nodes[0].summary()}), flush=True))


if __name__ == '__main__':
    raise SystemExit(main())
