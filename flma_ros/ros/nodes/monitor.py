"""
``monitor``: tracking errors, attractor membership and a rosbag2 recording of the loop.

Subscribes /joint_states, /flma/reference, /effort_controller/commands,
/flma/controller_settings, /flma/trajectory_status (the controller's
trajectory events, recorded), every node's /diagnostics and, with
``record_clock``, /clock (raw: the bag holds the bytes as received). For each
reference it pairs the state with the same stamp and publishes
/flma/tracking_error (std_msgs/Float64MultiArray labelled e_i = sigma_i -
y_i, eta_i = theta_i - y_i, norm, radius) and /flma/joint_tracking_error
(std_msgs/Float64MultiArray, 3 x joints, its layout naming the rows e, eta,
norm_share = sqrt(e_i^2 + eta_i^2) and the joints: ``messages.joint_errors``),
and periodically /diagnostics. The attractor's radius and
Theorem 1's verdict are those the controller publishes for what it runs, so
a parameter change on the controller reaches them.

/diagnostics: OK while the error converges, once inside the attractor, and
after the plant announced the end of its run; WARN when the error grows
before it entered or leaves after entering, and when states were lost;
ERROR when inputs stop while the plant runs, are invalid, or the recording
failed. A joint faster than the URDF's ``<limit velocity>`` is counted and
reported (WARN, ``flma_ros.arm.limits.VelocityWatch``). The bag (mcap or
sqlite3) is closed, with a valid metadata.yaml, on shutdown, SIGINT or
SIGTERM (``bag_path`` empty: no bag, the rest as ever); its log time is the
messages' stamp (simulation time; ``bag_time:
receive`` for the arrival time), and its
custom data ``flma_ros`` (JSON) holds the controller's settings as last
published.

A resend is recorded once: a lockstep plant that waited ``command_timeout``
for an answer sends the pending state again, the same message with the same
stamp, and the controller answers it again. A state equal (names and
values; not the bytes, whose CDR padding is not set) to one received with
the newest state's stamp, a reference equal to one with the
newest reference's stamp, and a labelled command equal to one received for
the newest state answered, are counted (``states_resent``,
``answers_repeated``) and neither judged nor written to the bag: the bag
holds every state once. A message with a repeated stamp and other bytes (a
second plant, a controller with other settings) is recorded.
"""

from datetime import datetime, timezone
import json
import math
import time
from typing import NamedTuple

from diagnostic_msgs.msg import DiagnosticArray
from flma_ros import metrics
from flma_ros.arm import arm_description
from flma_ros.arm.limits import VelocityWatch
from flma_ros.bag.writer import BagRecorder, NoRecording
from flma_ros.params import MonitorNodeSettings
from flma_ros.ros.diagnostics import plant_ended, plant_published
from flma_ros.ros.messages import (command_array, float_array, joint_arrays, joint_errors,
                                   stamp_ns, tracking_error_labels)
from flma_ros.ros.node import ConfigurationError, FlmaNode
from flma_ros.ros.qos import (CLOCK_QOS, CONTROL_INPUT_QOS, EVENTS_QOS, LATCHED_QOS, LOOP_DEPTH,
                              LOOP_QOS, STATUS_QOS)
from flma_ros.ros.runtime import run
from flma_ros.ros.scheduling import lower_priority
from flma_ros.ros.topics import (CLOCK, COMMANDS, CONTROLLER_SETTINGS, DIAGNOSTICS, JOINT_STATES,
                                 JOINT_TRACKING_ERROR, MONITOR_PROGRESS, PROGRESS_EVERY, REFERENCE,
                                 TRACKING_ERROR, TRAJECTORY_STATUS, TYPES)
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, String

#: what the monitor subscribes to (and records as received): message class and QoS
INPUTS = {JOINT_STATES: (JointState, LOOP_QOS), REFERENCE: (JointState, LOOP_QOS),
          COMMANDS: (Float64MultiArray, LOOP_QOS),
          CONTROLLER_SETTINGS: (String, LATCHED_QOS), TRAJECTORY_STATUS: (String, EVENTS_QOS),
          DIAGNOSTICS: (DiagnosticArray, STATUS_QOS), CLOCK: (Clock, CLOCK_QOS)}
#: the loop's own topics, at its rate
LOOP_TOPICS = (JOINT_STATES, REFERENCE, COMMANDS)
#: what the monitor logs when it reads the plant's announcement of the end of its run
PLANT_ENDED_LOG = 'the plant ended its run'
#: the topics the monitor publishes (and records as published)
PUBLISHED = (TRACKING_ERROR, JOINT_TRACKING_ERROR)


def bag_path(setting: str) -> str:
    """Return the ``bag_path`` setting, ``{utc}`` replaced by the UTC time (20261217T233046Z)."""
    return setting.replace('{utc}', datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ'))


class MonitorConfig(NamedTuple):
    """How the monitor judges the errors, built from its settings."""

    joint_names: tuple
    tolerance: float
    velocity_limits: tuple                  # the URDF's <limit velocity> (inf: none)


class Repeats:
    """Tell a message equal to one of the newest stamp (a resend, or an answer to one)."""

    def __init__(self):
        self.stamp = None           # the newest stamp
        self._keys = set()          # the contents (``content``) that came with it
        self.count = 0              # repeats seen

    def repeats(self, stamp, key: tuple) -> bool:
        """Return whether ``key`` came already with the newest stamp; count it if so."""
        if stamp is None:
            return False
        if stamp != self.stamp:
            self.stamp, self._keys = stamp, {key}
            return False
        if key in self._keys:
            self.count += 1
            return True
        self._keys.add(key)
        return False


def content(msg) -> tuple:
    """Return what a JointState or Float64MultiArray says (its names or label, its values)."""
    if isinstance(msg, JointState):
        return (tuple(msg.name), tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))
    return (tuple(d.label for d in msg.layout.dim), tuple(msg.data))


class TrackingError(NamedTuple):
    """The tracking error of one state."""

    stamp: int                  # [ns]
    e: np.ndarray               # sigma - y
    eta: np.ndarray             # theta - y
    norm: float                 # ||[e; eta]||, or ||eta|| when the controller tracks position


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
            self.recorder = BagRecorder(bag_path(monitor.bag_path), monitor.storage) \
                if monitor.bag_path else NoRecording()
        except (ValueError, OSError) as err:
            raise ConfigurationError(f'cannot create the bag: {err}') from err
        # recording is less urgent than control: on a busy machine the loop gets the CPU
        # first; nothing is lost while the monitor keeps within the loop's history depth
        lower_priority(self, monitor.nice)
        inputs = {topic: spec for topic, spec in INPUTS.items()
                  if topic != CLOCK or monitor.record_clock}
        for topic in list(inputs) + list(PUBLISHED):
            self.recorder.add_topic(topic, TYPES[topic])
        self.error_pub = self.create_publisher(Float64MultiArray, TRACKING_ERROR, LOOP_QOS)
        self.joint_error_pub = self.create_publisher(Float64MultiArray, JOINT_TRACKING_ERROR,
                                                     LOOP_QOS)
        # before the subscriptions: a plant that sees this monitor's reader sees it too
        self.progress_pub = self.create_publisher(Header, MONITOR_PROGRESS, CONTROL_INPUT_QOS)
        self._progress = Header()
        for topic, (msg_class, qos) in inputs.items():
            self.create_subscription(msg_class, topic,
                                     lambda data, topic=topic: self.on_raw(topic, data),
                                     qos, raw=True)
        self.start_diagnostics(self.settings.status.diagnostics_period)
        self._states = {}               # stamp -> (q, qd), awaiting their reference
        self._references = {}           # stamp -> y, awaiting their state
        self.received = dict.fromkeys(inputs, 0)
        self.invalid = 0
        self.unpaired = 0               # states or references dropped without their partner
        self.states_lost = 0            # states the monitor never received (stamp gaps seen)
        self.states_received = 0        # distinct states received
        self.states_out_of_order = 0    # older than the newest (a restarted or second plant)
        # resends and the answers to them: counted, not recorded
        self.repeats = {JOINT_STATES: Repeats(), REFERENCE: Repeats(), COMMANDS: Repeats()}
        self._last_stamp = None         # newest state stamp: "now" in simulation time
        self.last_problem = ''
        self.last_error = None          # TrackingError of the newest pair
        self.smallest_norm = math.inf
        self.entry_stamp = None
        self.growing = False            # the error grew before it entered the attractor
        self.plant_ended = False        # the plant announced the end of its run
        self.plant_published = None     # states that plant published in all
        self._last_input = None          # monotonic time of the last state
        self._received_at = time.monotonic()
        recording = f'recording to {self.recorder.path} ({monitor.storage}, log time ' \
            f'{monitor.bag_time})' if monitor.bag_path else 'recording nothing (bag_path empty)'
        self.get_logger().info(f'{recording}; it judges by what the controller publishes')

    def build(self, settings: MonitorNodeSettings) -> MonitorConfig:
        """Return the joints and the membership tolerance."""
        description = arm_description(settings.robot)
        return MonitorConfig(description.joint_names, settings.monitor.attractor_tolerance,
                             tuple(description.velocity_limits()))

    def apply(self, config: MonitorConfig) -> None:
        """Watch the joints' speeds against their velocity limits (counts start anew)."""
        self.velocity = VelocityWatch(config.joint_names, config.velocity_limits)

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

    @property
    def tracks_sigma(self) -> bool:
        """Return whether the controller tracks sigma (the paper) rather than the position."""
        return (self.controller_settings or {}).get('target', 'sigma') == 'sigma'

    # -- inputs -----------------------------------------------------------

    def quiet_for(self) -> float:
        """Return the seconds since the last loop message (winding down: nothing left behind)."""
        return time.monotonic() - self._received_at

    def on_raw(self, topic: str, data: bytes):
        """Use one message, then record it with its log time."""
        if topic in LOOP_TOPICS:
            self._received_at = time.monotonic()
        self.received[topic] += 1
        msg = deserialize_message(data, INPUTS[topic][0])
        log_stamp = None
        names = self.config.joint_names
        try:
            if topic == JOINT_STATES:
                stamp, q, qd = joint_arrays(msg, names)
                log_stamp = stamp
                if self._last_input is None:
                    self.get_logger().info(f'recording: the first state is t = '
                                           f'{stamp * 1e-9:.3f} s')
                self._last_input = time.monotonic()
                self.plant_ended = False
                if self.repeats[topic].repeats(stamp, content(msg)):
                    return                          # a resend: the bag has it already
                self._count_gap(stamp)
                self._report_progress(msg)
                self.velocity.check(qd)
                self._pair(stamp, state=(q, qd))
            elif topic == REFERENCE:
                stamp, y, _ = joint_arrays(msg, names, need_velocity=False)
                log_stamp = stamp
                if self.repeats[topic].repeats(stamp, content(msg)):
                    return                          # the answer to a resend
                self._pair(stamp, reference=y)
            elif topic == COMMANDS:
                log_stamp = command_array(msg, len(names))[1]
                if self.repeats[topic].repeats(log_stamp, content(msg)):
                    return                          # the answer to a resend
            elif topic == CONTROLLER_SETTINGS:
                self._take_settings(msg.data)
            elif topic == DIAGNOSTICS:
                self._take_diagnostics(msg)
            elif topic == TRAJECTORY_STATUS:
                pass                        # recorded as it is: the trajectories' events
            else:
                log_stamp = stamp_ns(msg.clock)
        except ValueError as exc:
            self.invalid += 1
            self.last_problem = f'{topic}: {exc}'
            if topic == JOINT_STATES:
                self._count_invalid_state(msg)
            self.get_logger().warning(f'invalid {topic}: {exc}', throttle_duration_sec=1.0)
        self._record(topic, data, log_stamp)

    def _report_progress(self, state: JointState):
        """Publish the stamp of every PROGRESS_EVERY-th state received (paired or not)."""
        if (self.received[JOINT_STATES] - 1) % PROGRESS_EVERY == 0:
            self._progress.stamp = state.header.stamp
            self.progress_pub.publish(self._progress)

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
                      output='sigma' if self.tracks_sigma else 'position',
                      settings_versions=self.settings_received)
        self.recorder.set_custom_data('flma_ros', json.dumps(custom))

    def _take_diagnostics(self, msg: DiagnosticArray):
        self.plant_ended = plant_ended(msg, self.plant_ended)
        known = self.plant_published
        self.plant_published = plant_published(msg, self.plant_published)
        if self.plant_published is not None and self.plant_published != known:
            self.get_logger().info(f'{PLANT_ENDED_LOG}: {self.plant_published} states published, '
                                   f'{self.lost} of them not received so far')

    def _count_gap(self, stamp: int):
        """Count a new state (or one received again); warn of those missing before it."""
        last = self._last_stamp
        if last is not None and stamp <= last:
            self.states_out_of_order += 1
            return
        self._last_stamp = stamp
        self.states_received += 1
        rate = (self.controller_settings or {}).get('rate')
        if not rate:
            return
        missing = round((stamp - last) * rate * 1e-9) - 1 if last is not None \
            else round(stamp * rate * 1e-9)
        if missing > 0:
            self.states_lost += missing
            self.get_logger().warning(f'{missing} states never arrived before t = '
                                      f'{stamp * 1e-9:.3f} s ({self.lost} in all): the '
                                      'monitor fell behind the loop', throttle_duration_sec=1.0)

    def _count_invalid_state(self, msg):
        """Count an invalid state as arrived (it was not lost) when its stamp is valid."""
        stamp = stamp_ns(msg.header.stamp)
        if stamp >= 0:
            self._count_gap(stamp)

    @property
    def lost(self) -> int:
        """
        Return the states never received: before the newest one, and the end that never came.

        Counted from the states received once each (in order, keep-last), so that
        states lost before the controller's settings told the rate count too; the
        end is known from the plant's final count.
        """
        rate = (self.controller_settings or {}).get('rate')
        if not rate or self._last_stamp is None:
            return self.states_lost
        newest = round(self._last_stamp * rate * 1e-9)
        return max(newest + 1, self.plant_published or 0) - self.states_received

    def _pair(self, stamp: int, state=None, reference=None):
        """Match a state and the reference with the same stamp, whichever comes first."""
        if state is None:
            state = self._states.pop(stamp, None)
        else:
            reference = self._references.pop(stamp, None)
        if state is None or reference is None:
            pending = self._states if state is not None else self._references
            pending[stamp] = state if state is not None else reference
            if len(pending) > LOOP_DEPTH:             # bounded: drop the oldest
                del pending[next(iter(pending))]
                self.unpaired += 1
            return
        for pending in (self._states, self._references):
            for old in [s for s in pending if s < stamp]:
                del pending[old]
        q, qd = state
        e = metrics.output_error(q, qd, reference)
        eta = metrics.position_error(q, reference)
        norm = float(metrics.error_norm(e, eta) if self.tracks_sigma
                     else metrics.position_norm(eta))
        self._judge(stamp, norm)
        self.last_error = TrackingError(stamp, e, eta, norm)
        self._publish(self.error_pub, TRACKING_ERROR, stamp,
                      float_array(np.concatenate([e, eta, [norm, self.radius]]),
                                  tracking_error_labels(len(e))))
        self._publish(self.joint_error_pub, JOINT_TRACKING_ERROR, stamp,
                      joint_errors(self.config.joint_names, e, eta))

    def _judge(self, stamp: int, norm: float):
        """Note the entry into the attractor, and whether the error grows before it."""
        inside = metrics.inside(norm, self.inside_radius)
        if self.entry_stamp is None:
            if inside:
                self.entry_stamp = stamp
            self.growing = norm > self.smallest_norm + self.config.tolerance
        self.smallest_norm = min(self.smallest_norm, norm)

    def _publish(self, publisher, topic: str, stamp: int, msg):
        publisher.publish(msg)
        self._record(topic, serialize_message(msg), stamp)

    def _record(self, topic: str, data: bytes, stamp=None):
        """Write one message to the bag; say once, loudly, if recording stops."""
        if self.settings.monitor.bag_time == 'receive':
            log_time = self.get_clock().now().nanoseconds
        else:   # stamp: the message's own, else the simulation time of the newest state
            log_time = stamp if stamp is not None else (self._last_stamp or 0)
        failed = self.recorder.failure
        self.recorder.write(topic, log_time, data)
        if self.recorder.failure and not failed:
            self.get_logger().error(f'recording stopped: {self.recorder.failure}; the loop goes '
                                    'on, messages from now on are counted, not written')

    # -- diagnostics --------------------------------------------------------

    def status(self):
        """Return the monitor's level, message and values."""
        stale = self._last_input is not None and not self.plant_ended and \
            time.monotonic() - self._last_input > self.settings.monitor.stale_timeout
        norm = self.last_error.norm if self.last_error else math.nan
        inside = bool(self.last_error and metrics.inside(norm, self.inside_radius))
        attractor = not math.isnan(self.radius)
        if self.recorder.failure:
            level, message = 'ERROR', f'recording stopped: {self.recorder.failure}'
        elif stale or (self.last_error and not math.isfinite(norm)):
            level, message = 'ERROR', 'inputs stale' if stale else 'non-finite tracking error'
        elif self.last_problem and self.invalid and not self.last_error:
            level, message = 'ERROR', f'invalid input: {self.last_problem}'
        elif self.lost:
            level, message = 'WARN', (f'{self.lost} states never arrived (the monitor '
                                      'fell behind the loop)')
        elif self.velocity.exceeded:
            level, message = 'WARN', self.velocity.message()
        elif self.last_error is None:
            level, message = 'OK', 'waiting for states'
        elif attractor and self.entry_stamp is not None and not inside:
            level, message = 'WARN', 'left the attractor'
        elif attractor and self.entry_stamp is None and self.growing:
            level, message = 'WARN', 'the error grows outside the attractor'
        elif self.plant_ended:
            level, message = 'OK', 'the plant finished its run'
        elif inside:
            level, message = 'OK', 'inside the attractor'
        else:
            level, message = 'OK', 'converging' if attractor else 'tracking'
        settings = self.controller_settings or {}
        values = {'norm': norm, 'radius': self.radius, 'inside_radius': self.inside_radius,
                  'rate': settings.get('theorem_rate'), 'eps': settings.get('eps'),
                  'method': settings.get('method'), 'inside': inside,
                  'theorem_conditions_met': settings.get('conditions_met'),
                  'states': self.received[JOINT_STATES],
                  'references': self.received[REFERENCE],
                  'commands': self.received[COMMANDS], 'invalid_inputs': self.invalid,
                  'states_lost': self.lost, 'plant_published': self.plant_published,
                  'states_resent': self.repeats[JOINT_STATES].count,
                  'unpaired': self.unpaired,
                  'pending': len(self._states) + len(self._references),
                  'written': sum(self.recorder.counts.values()),
                  'not_written': sum(self.recorder.not_written.values()),
                  **self.velocity.report()}
        return level, message, values

    def summary(self) -> dict:
        """Return final errors, attractor entry time, message counts and the bag path."""
        radius = self.radius
        path = self.recorder.path
        out = {'bag': None if path is None else str(path),
               'recording': 'on' if path is not None else 'off (bag_path empty)',
               'messages': dict(self.recorder.counts),
               'not_written': dict(self.recorder.not_written),
               'recording_failure': self.recorder.failure,
               'radius': None if math.isnan(radius) else radius,
               'attractor_tolerance': self.config.tolerance,
               'inside_radius': self.inside_radius, 'invalid_inputs': self.invalid,
               'states_lost': self.lost, 'states_resent': self.repeats[JOINT_STATES].count,
               'answers_repeated': {topic: self.repeats[topic].count
                                    for topic in (REFERENCE, COMMANDS)},
               'states_out_of_order': self.states_out_of_order,
               'plant_published': self.plant_published, 'unpaired': self.unpaired,
               **self.velocity.report()}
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
