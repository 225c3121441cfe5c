"""
``controller``: answers every /joint_states message with an effort command.

Subscribes /joint_states (joints mapped by name); publishes
/effort_controller/commands (std_msgs/Float64MultiArray, 4 torques in the
order of ``joint_names``, the ros2_control JointGroupEffortController
convention) once per state received, and /flma/reference (sensor_msgs/JointState:
position = y_track, velocity = y_track', stamped like the state it answers).
A malformed or non-finite state is rejected with a throttled warning and
counted in /diagnostics; no non-finite or over-limit torque is ever published.
When states stop for ``watchdog_timeout`` seconds the controller stops
commanding (``watchdog_action: stop``) or sends ``safe_torque`` each
watchdog tick (``watchdog_action: safe_torque``), and reports ERROR until they
return.
Parameters changed at run time are validated; a bad value is refused with the
reason and the controller keeps its old settings.
"""

import json
import time
from types import SimpleNamespace

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from flma_ros.control import make_controller, reference_from_mapping
from flma_ros.model import ArmModel, ArmParameters
from flma_ros.nodes import params
from flma_ros.nodes.common import (COMMANDS, ConfigurationError, DIAGNOSTICS, JOINT_STATES,
                                   LOOP_QOS, REFERENCE, run, STATUS_QOS)
from flma_ros.nodes.messages import float_array, joint_arrays, joint_state
from flma_ros.validation import joint_names, per_joint, positive
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray


def build(values: dict) -> SimpleNamespace:
    """Return the controller's configuration from its parameters, or raise ValueError."""
    names = joint_names(values['joint_names'])
    settings = params.nested(values, 'controller')
    model = ArmModel(ArmParameters.from_mapping(params.nested(values, 'arm')))
    period = 1.0 / positive('rate', values['rate'])
    controller = make_controller(settings, model, period, values['delay'])
    limit = float(values['effort_limit'])
    action = values['watchdog_action']
    if action not in ('stop', 'safe_torque'):
        raise ValueError(f"unknown watchdog_action {action!r}; use 'stop' or 'safe_torque'")
    return SimpleNamespace(
        joint_names=names, controller=controller,
        reference=reference_from_mapping(settings.get('reference', {})),
        effort_limit=positive('effort_limit', limit) if limit != 0.0 else None,
        watchdog_timeout=positive('watchdog_timeout', values['watchdog_timeout']),
        safe_torque=per_joint('safe_torque', values['safe_torque'])
        if action == 'safe_torque' else None)


class ControllerNode(Node):
    """The feedback controller (any of the core's methods)."""

    def __init__(self, **kwargs):
        super().__init__('controller', automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        params.declare_defaults(self, 'controller', {
            'effort_limit': 0.0, 'delay': 0, 'watchdog_timeout': 0.5, 'watchdog_action': 'stop',
            'safe_torque': [0.0, 0.0, 0.0, 0.0], 'diagnostics_period': 0.2})
        try:
            self.config = build(params.snapshot(self))
            period = positive('diagnostics_period', params.snapshot(self)['diagnostics_period'])
        except ValueError as exc:
            raise ConfigurationError(str(exc)) from None
        params.guard(self, build, self._apply, frozen=('diagnostics_period',))
        self.command_pub = self.create_publisher(Float64MultiArray, COMMANDS, LOOP_QOS)
        self.reference_pub = self.create_publisher(JointState, REFERENCE, LOOP_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, STATUS_QOS)
        self.create_subscription(JointState, JOINT_STATES, self.on_state, LOOP_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(period, self.on_watchdog, clock=steady)
        self.states_received = 0
        self.states_rejected = 0
        self.commands_published = 0
        self.last_problem = ''
        self._last_state = None             # monotonic time of the last valid state
        self.stale = False

    def _apply(self, config):
        self.config = config

    def on_state(self, msg: JointState):
        """Compute and publish the torque answering one state."""
        cfg = self.config
        try:
            stamp, q, qd = joint_arrays(msg, cfg.joint_names)
        except ValueError as exc:
            self.states_rejected += 1
            self.last_problem = str(exc)
            self.get_logger().warning(f'rejected joint state: {exc}', throttle_duration_sec=1.0)
            return
        self.states_received += 1
        self._last_state = time.monotonic()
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
        self._command(tau)
        self.reference_pub.publish(joint_state(stamp, cfg.joint_names, reference.position,
                                               reference.velocity))

    def _command(self, tau):
        limit = self.config.effort_limit
        if limit is not None:
            tau = np.clip(tau, -limit, limit)
        self.command_pub.publish(float_array(tau))
        self.commands_published += 1

    def on_watchdog(self):
        """Stop commanding or send the safe torque while states are stale; publish diagnostics."""
        cfg = self.config
        if self._last_state is not None and \
                time.monotonic() - self._last_state > cfg.watchdog_timeout:
            if not self.stale:
                self.stale = True
                self.get_logger().error(f'no joint state for {cfg.watchdog_timeout:g} s: '
                                        + ('sending the safe torque' if cfg.safe_torque
                                           is not None else 'stopped commanding'))
            if cfg.safe_torque is not None:
                self._command(cfg.safe_torque)
        status = DiagnosticStatus(name='flma_ros/controller', hardware_id='flma')
        if self.stale:
            status.level, status.message = DiagnosticStatus.ERROR, 'joint states stale'
        elif self.states_rejected and self.last_problem:
            status.level = DiagnosticStatus.WARN
            status.message = f'rejected joint states: {self.last_problem}'
        else:
            status.level, status.message = DiagnosticStatus.OK, 'commanding'
        status.values = [KeyValue(key=k, value=str(v)) for k, v in self.statistics().items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(msg)

    def statistics(self) -> dict:
        """Return the message counts."""
        return {'states_received': self.states_received, 'states_rejected': self.states_rejected,
                'commands_published': self.commands_published, 'stale': self.stale}


def main() -> int:
    """Run the controller until stopped."""
    return run('controller', [ControllerNode], description=__doc__,
               after=lambda nodes: print(json.dumps({'controller': nodes[0].statistics()}),
                                         flush=True))


if __name__ == '__main__':
    raise SystemExit(main())
