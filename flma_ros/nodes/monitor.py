"""
``monitor``: tracking errors, attractor membership and a rosbag2 recording of the loop.

Subscribes /joint_states, /flma/reference, /effort_controller/commands and
/flma/controller_settings (raw, so the bag holds the bytes as received,
with receive timestamps). For each reference it pairs the state with the
same stamp and publishes /flma/tracking_error (std_msgs/Float64MultiArray
labelled e_i = sigma_i - y_i, eta_i = theta_i - y_i, norm = ||[e; eta]||,
radius) and, periodically, /diagnostics (OK inside the attractor, WARN
outside, ERROR when inputs are stale or invalid). The attractor's radius
and Theorem 1's verdict are those the controller publishes for what it
runs, so a parameter change on the controller reaches them. Everything is
recorded to a bag (mcap or sqlite3) that is closed, with a valid
metadata.yaml, on shutdown, SIGINT or SIGTERM. The bag's custom data
``flma_ros`` (JSON) holds the controller's settings as last published.
"""

from datetime import datetime, timezone
import json
import math
import os
import time
from typing import NamedTuple

from diagnostic_msgs.msg import DiagnosticArray
from flma_ros import metrics
from flma_ros.bag import BagRecorder
from flma_ros.model import JOINT_NAMES
from flma_ros.nodes.base import ConfigurationError, FlmaNode
from flma_ros.nodes.common import LATCHED_QOS, LOOP_QOS, run
from flma_ros.nodes.messages import (command_array, float_array, joint_arrays,
                                     tracking_error_labels)
from flma_ros.settings import MonitorNodeSettings
from flma_ros.topics import (COMMANDS, CONTROLLER_SETTINGS, DIAGNOSTICS, JOINT_STATES,
                             REFERENCE, TRACKING_ERROR, TYPES)
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

#: what the monitor subscribes to, and records as received
INPUTS = {JOINT_STATES: JointState, REFERENCE: JointState, COMMANDS: Float64MultiArray,
          CONTROLLER_SETTINGS: String}
#: what the monitor publishes, and records as published
OUTPUTS = (TRACKING_ERROR, DIAGNOSTICS)


def default_bag_path() -> str:
    """Return ``runs/<UTC time>/bag``."""
    return f'runs/{datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")}/bag'


class MonitorConfig(NamedTuple):
    """How the monitor judges the errors, built from its settings."""

    joint_names: tuple
    tolerance: float


class MonitorNode(FlmaNode):
    """Computes and records."""

    NODE = 'monitor'
    STATUS_NAME = 'flma_ros/monitor'

    def __init__(self, **kwargs):
        self.controller_settings = None     # what the controller last published
        self.settings_received = 0
        super().__init__(**kwargs)
        monitor = self.settings.monitor
        try:
            self.recorder = BagRecorder(monitor.bag_path or default_bag_path(), monitor.storage)
        except (ValueError, OSError) as err:
            raise ConfigurationError(f'cannot create the bag: {err}') from err
        # recording is less urgent than control: on a busy machine the loop gets the CPU
        # first; nothing is lost while the monitor keeps within the loop's history depth
        if monitor.nice > 0:
            os.nice(monitor.nice)
        for topic in list(INPUTS) + list(OUTPUTS):
            self.recorder.add_topic(topic, TYPES[topic])
        self.error_pub = self.create_publisher(Float64MultiArray, TRACKING_ERROR, LOOP_QOS)
        for topic, msg_class in INPUTS.items():
            self.create_subscription(msg_class, topic,
                                     lambda data, topic=topic: self.on_raw(topic, data),
                                     LATCHED_QOS if topic == CONTROLLER_SETTINGS else LOOP_QOS,
                                     raw=True)
        self.start_diagnostics(self.settings.status.diagnostics_period)
        self._states = {}               # stamp -> (q, qd), awaiting their reference
        self._references = {}           # stamp -> y, awaiting their state
        self.received = dict.fromkeys(INPUTS, 0)
        self.invalid = 0
        self.last_problem = ''
        self.last_error = None          # (stamp, e, eta, norm)
        self.entry_stamp = None
        self._last_input = None          # monotonic time of the last state

    def build(self, settings: MonitorNodeSettings) -> MonitorConfig:
        """Return the joints and the membership tolerance."""
        return MonitorConfig(settings.robot.joint_names or JOINT_NAMES,
                             settings.monitor.attractor_tolerance)

    @property
    def radius(self) -> float:
        """Return the attractor radius of what the controller runs (nan before it says)."""
        radius = (self.controller_settings or {}).get('radius')
        return math.nan if radius is None else float(radius)

    @property
    def inside_radius(self) -> float:
        """Return the radius within which the error counts as inside the attractor."""
        radius = self.radius
        return metrics.membership_radius(0.0 if math.isnan(radius) else radius,
                                         self.config.tolerance)

    # -- inputs -----------------------------------------------------------

    def on_raw(self, topic: str, data: bytes):
        """Record one message as received, then use it."""
        self.recorder.write(topic, self.get_clock().now().nanoseconds, data)
        self.received[topic] += 1
        msg = deserialize_message(data, INPUTS[topic])
        names = self.config.joint_names
        try:
            if topic == JOINT_STATES:
                stamp, q, qd = joint_arrays(msg, names)
                self._last_input = time.monotonic()
                self._pair(stamp, state=(q, qd))
            elif topic == REFERENCE:
                stamp, y, _ = joint_arrays(msg, names, need_velocity=False)
                self._pair(stamp, reference=y)
            elif topic == COMMANDS:
                command_array(msg, len(names))
            else:
                self._take_settings(msg.data)
        except ValueError as exc:
            self.invalid += 1
            self.last_problem = f'{topic}: {exc}'
            self.get_logger().warning(f'invalid {topic}: {exc}', throttle_duration_sec=1.0)

    def _take_settings(self, text: str):
        try:
            settings = json.loads(text)
        except ValueError as err:
            raise ValueError(f'not JSON: {err}') from err
        if not isinstance(settings, dict):
            raise ValueError('not a JSON object')
        self.controller_settings = settings
        self.settings_received += 1
        custom = dict(settings, attractor_tolerance=self.config.tolerance,
                      output='sigma' if settings.get('target') == 'sigma' else 'position',
                      settings_versions=self.settings_received)
        self.recorder.set_custom_data('flma_ros', json.dumps(custom))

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
        msg = float_array(np.concatenate([e, eta, [norm, self.radius]]),
                          tracking_error_labels(len(e)))
        self._publish(self.error_pub, TRACKING_ERROR, msg)

    def _publish(self, publisher, topic: str, msg):
        publisher.publish(msg)
        self.recorder.write(topic, self.get_clock().now().nanoseconds, serialize_message(msg))

    # -- diagnostics --------------------------------------------------------

    def status(self):
        """Return the monitor's level, message and values."""
        stale = self._last_input is not None and \
            time.monotonic() - self._last_input > self.settings.monitor.stale_timeout
        norm = self.last_error[3] if self.last_error else math.nan
        inside = bool(self.last_error and metrics.inside(norm, self.inside_radius))
        if stale or (self.last_error and not math.isfinite(norm)):
            level, message = 'ERROR', 'inputs stale' if stale else 'non-finite tracking error'
        elif self.last_problem and self.invalid and not self.last_error:
            level, message = 'ERROR', f'invalid input: {self.last_problem}'
        elif self.last_error is None:
            level, message = 'WARN', 'waiting for states'
        elif inside:
            level, message = 'OK', 'inside the attractor'
        else:
            level, message = 'WARN', 'outside the attractor'
        settings = self.controller_settings or {}
        values = {'norm': norm, 'radius': self.radius, 'inside_radius': self.inside_radius,
                  'rate': settings.get('theorem_rate'), 'eps': settings.get('eps'),
                  'method': settings.get('method'), 'inside': inside,
                  'theorem_conditions_met': settings.get('conditions_met'),
                  'states': self.received[JOINT_STATES],
                  'references': self.received[REFERENCE],
                  'commands': self.received[COMMANDS], 'invalid_inputs': self.invalid}
        return level, message, values

    def publish_diagnostics(self) -> DiagnosticArray:
        """Publish and record /diagnostics."""
        msg = self.diagnostic_array()
        self._publish(self.diagnostics_pub, DIAGNOSTICS, msg)
        return msg

    def summary(self) -> dict:
        """Return final errors, attractor entry time, message counts and the bag path."""
        radius = self.radius
        out = {'bag': str(self.recorder.path), 'messages': dict(self.recorder.counts),
               'radius': None if math.isnan(radius) else radius,
               'inside_radius': self.inside_radius,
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
        if hasattr(self, 'recorder'):
            self.recorder.close()
        super().destroy_node()


def main(args=None) -> int:
    """Run the monitor until stopped; the bag is closed on the way out."""
    return run('monitor', [MonitorNode], args, description=__doc__, nodes=['monitor'],
               after=lambda nodes: print(json.dumps({'monitor': nodes[0].summary()}), flush=True))


if __name__ == '__main__':
    raise SystemExit(main())
