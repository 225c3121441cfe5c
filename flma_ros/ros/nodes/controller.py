"""
``controller``: answers every /joint_states message with an effort command.

Subscribes /joint_states (joints mapped by name); publishes
/effort_controller/commands (std_msgs/Float64MultiArray, one torque per
controlled joint in the order of ``joint_names``, the ros2_control
JointGroupEffortController convention) once per state received, and
/flma/reference (sensor_msgs/JointState: position = y_track, velocity =
y_track', stamped like the state it answers). What it runs (the method,
every setting, Theorem 1's verdict for it) is published latched on
/flma/controller_settings (std_msgs/String, JSON) at start and after every
accepted parameter change. A malformed or non-finite state is rejected
with a throttled warning and counted in /diagnostics; no non-finite or
over-limit torque is ever published. When states stop for
``watchdog_timeout`` seconds the controller stops commanding
(``watchdog_action: stop``) or sends ``safe_torque`` each watchdog tick
(``watchdog_action: safe_torque``), and reports ERROR until they return.
"""

import json
import time

from diagnostic_msgs.msg import DiagnosticArray
from flma_ros.control.setup import controller_setup, ControllerSetup
from flma_ros.params import ControllerNodeSettings
from flma_ros.ros.diagnostics import plant_ended
from flma_ros.ros.messages import CommandWriter, float_array, JointStateReader, positions_of
from flma_ros.ros.node import FlmaNode
from flma_ros.ros.qos import CONTROL_INPUT_QOS, LATCHED_QOS, LOOP_QOS, STATUS_QOS
from flma_ros.ros.runtime import run
from flma_ros.ros.scheduling import apply_scheduling, CollectorSchedule
from flma_ros.ros.topics import COMMANDS, CONTROLLER_SETTINGS, DIAGNOSTICS, JOINT_STATES, REFERENCE
import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String


class ControllerNode(FlmaNode):
    """The feedback controller (any of the core's methods)."""

    NODE = 'controller'
    STATUS_NAME = 'flma_ros/controller'

    def __init__(self, **kwargs):
        self.states_received = 0
        self.states_rejected = 0
        self.commands_published = 0
        self.last_problem = ''
        self._last_state = None             # monotonic time of the last valid state
        self.stale = False
        self.plant_ended = False            # the plant announced the end of its run
        self.settings_pub = None
        super().__init__(**kwargs)
        self.scheduling = apply_scheduling(self, self.settings.scheduling)
        self.collector = CollectorSchedule()
        self.command_pub = self.create_publisher(Float64MultiArray, COMMANDS, LOOP_QOS)
        self.reference_pub = self.create_publisher(JointState, REFERENCE, LOOP_QOS)
        self.settings_pub = self.create_publisher(String, CONTROLLER_SETTINGS, LATCHED_QOS)
        self.create_subscription(JointState, JOINT_STATES, self.on_state, CONTROL_INPUT_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS, self.on_diagnostics, STATUS_QOS)
        self.create_timer(self.settings.status.diagnostics_period, self.on_watchdog,
                          clock=self.steady_clock)
        self.publish_settings()

    def build(self, settings: ControllerNodeSettings) -> ControllerSetup:
        """Return the controller, reference and limits the settings describe."""
        return controller_setup(settings)

    def apply(self, config: ControllerSetup) -> None:
        """Run the new configuration from the next state on, and say so."""
        self._reader = JointStateReader(config.joint_names)
        self._writer = CommandWriter(len(config.joint_names))
        self._reference_msg = JointState(name=list(config.joint_names))
        if self.settings_pub is not None:
            self.publish_settings()

    def publish_settings(self) -> None:
        """Publish what the controller runs on /flma/controller_settings (latched)."""
        self.settings_pub.publish(String(data=json.dumps(self.config.description)))

    def on_state(self, msg: JointState):
        """Compute and publish the torque answering one state."""
        cfg = self.config
        try:
            stamp, q, qd = self._reader.read(msg)
            self._check_physical(q, qd)
            if cfg.locked_joint_names:
                cfg.model.set_locked_positions(positions_of(msg, cfg.locked_joint_names))
        except ValueError as exc:
            self.states_rejected += 1
            self.last_problem = str(exc)
            self.get_logger().warning(f'rejected joint state: {exc}', throttle_duration_sec=1.0)
            return
        self.states_received += 1
        self._last_state = time.monotonic()
        self.plant_ended = False
        if self.stale:
            self.stale = False
            self.get_logger().info('joint states are back: commanding again')
        reference = cfg.reference.sample(stamp * 1e-9)
        tau = cfg.controller.torque(stamp * 1e-9, q, qd, reference)
        if not np.isfinite(tau).all():
            self.last_problem = 'controller produced a non-finite torque'
            self.get_logger().error('controller produced a non-finite torque; not published',
                                    throttle_duration_sec=1.0)
            return
        self._command(tau, stamp)
        ref = self._reference_msg
        ref.header.stamp = msg.header.stamp
        ref.position, ref.velocity = reference.position.tolist(), reference.velocity.tolist()
        self.reference_pub.publish(ref)
        self.collector.tick()

    def _check_physical(self, q, qd):
        loop = self.settings.loop
        speed, position = float(np.abs(qd).max()), float(np.abs(q).max())
        if speed > loop.max_speed:
            raise ValueError(f'a joint speed of {speed:.3g} rad/s is beyond max_speed '
                             f'{loop.max_speed:g}')
        if position > loop.max_position:
            raise ValueError(f'a joint position of {position:.3g} is beyond max_position '
                             f'{loop.max_position:g}')

    def _command(self, tau, stamp=None):
        """Publish a torque; ``stamp``: the state it answers (none for the safe torque)."""
        limit = self.config.effort_limit
        if limit is not None:
            tau = np.clip(tau, -limit, limit)
        self.command_pub.publish(float_array(tau) if stamp is None
                                 else self._writer.write(tau, stamp))
        self.commands_published += 1

    def on_diagnostics(self, msg: DiagnosticArray):
        """Note when the plant announces the end of its run (then silence is not a fault)."""
        self.plant_ended = plant_ended(msg, self.plant_ended)

    def on_watchdog(self):
        """Stop commanding or send the safe torque while states are stale; publish diagnostics."""
        timeout = self.settings.commanding.watchdog_timeout
        if self._last_state is not None and time.monotonic() - self._last_state > timeout \
                and not self.plant_ended:
            if not self.stale:
                self.stale = True
                self.get_logger().error(f'no joint state for {timeout:g} s: '
                                        + ('sending the safe torque' if self.config.safe_torque
                                           is not None else 'stopped commanding'))
            if self.config.safe_torque is not None:
                self._command(self.config.safe_torque)
        self.publish_diagnostics()

    def status(self):
        """Return the controller's level, message and counts."""
        if self.stale:
            level, message = 'ERROR', 'joint states stale'
        elif self.states_rejected and self.last_problem:
            level, message = 'WARN', f'rejected joint states: {self.last_problem}'
        elif self.config.controller.report().get('torque_clipped_periods'):
            clipped = self.config.controller.report()['torque_clipped_periods']
            level, message = 'WARN', (f'the effort limits cannot hold the arm: torques clipped '
                                      f'in {clipped} period(s)')
        elif self.plant_ended:
            level, message = 'OK', 'the plant finished its run'
        elif self._last_state is None:
            level, message = 'OK', 'waiting for states'
        else:
            level, message = 'OK', 'commanding'
        return level, message, self.statistics()

    def statistics(self) -> dict:
        """Return the message counts."""
        return {'states_received': self.states_received, 'states_rejected': self.states_rejected,
                'commands_published': self.commands_published, 'stale': self.stale,
                **self.config.controller.report()}     # effort limits: counts since built


def main(args=None) -> int:
    """Run the controller until stopped."""
    return run('controller', [ControllerNode], args, description=__doc__, nodes=['controller'],
               after=lambda nodes: print(json.dumps({'controller': nodes[0].statistics()}),
                                         flush=True))


if __name__ == '__main__':
    raise SystemExit(main())
