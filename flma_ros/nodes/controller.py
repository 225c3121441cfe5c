"""
``controller``: answers every /joint_states message with an effort command.

Subscribes /joint_states (joints mapped by name); publishes
/effort_controller/commands (std_msgs/Float64MultiArray, 4 torques in the
order of ``joint_names``, the ros2_control JointGroupEffortController
convention) once per state received, and /flma/reference (sensor_msgs/JointState:
position = y_track, velocity = y_track', stamped like the state it answers).
A malformed or non-finite state is rejected with a throttled warning; no
non-finite or over-limit torque is ever published.
"""

import json

from flma_ros.control import make_controller, reference_from_mapping
from flma_ros.model import ArmModel, ArmParameters
from flma_ros.nodes import params
from flma_ros.nodes.common import (COMMANDS, ConfigurationError, JOINT_STATES, LOOP_QOS,
                                   REFERENCE, run)
from flma_ros.nodes.messages import float_array, joint_arrays, joint_state
from flma_ros.validation import positive
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray


class ControllerNode(Node):
    """The feedback controller (any of the core's methods)."""

    def __init__(self, **kwargs):
        super().__init__('controller', automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        params.declare_defaults(self, 'controller', {'effort_limit': 0.0, 'delay': 0})
        try:
            self._configure()
        except ValueError as exc:
            raise ConfigurationError(str(exc)) from None
        self.command_pub = self.create_publisher(Float64MultiArray, COMMANDS, LOOP_QOS)
        self.reference_pub = self.create_publisher(JointState, REFERENCE, LOOP_QOS)
        self.create_subscription(JointState, JOINT_STATES, self.on_state, LOOP_QOS)
        self.states_received = 0
        self.states_rejected = 0
        self.commands_published = 0

    def _configure(self):
        self.joint_names = list(params.value(self, 'joint_names'))
        settings = params.group(self, 'controller')
        model = ArmModel(ArmParameters.from_mapping(params.group(self, 'arm')))
        period = 1.0 / positive('rate', params.value(self, 'rate'))
        delay = params.value(self, 'delay')
        self.controller = make_controller(settings, model, period, delay)
        self.reference = reference_from_mapping(settings.get('reference', {}))
        limit = float(params.value(self, 'effort_limit'))
        self.effort_limit = positive('effort_limit', limit) if limit != 0.0 else None

    def on_state(self, msg: JointState):
        """Compute and publish the torque answering one state."""
        try:
            stamp, q, qd = joint_arrays(msg, self.joint_names)
        except ValueError as exc:
            self.states_rejected += 1
            self.get_logger().warning(f'rejected joint state: {exc}', throttle_duration_sec=1.0)
            return
        self.states_received += 1
        reference = self.reference.sample(stamp * 1e-9)
        tau = self.controller.torque(stamp * 1e-9, q, qd, reference)
        if not np.isfinite(tau).all():
            self.get_logger().error('controller produced a non-finite torque; not published',
                                    throttle_duration_sec=1.0)
            return
        if self.effort_limit is not None:
            tau = np.clip(tau, -self.effort_limit, self.effort_limit)
        self.command_pub.publish(float_array(tau))
        self.commands_published += 1
        self.reference_pub.publish(joint_state(stamp, self.joint_names, reference.position,
                                               reference.velocity))

    def statistics(self) -> dict:
        """Return the message counts."""
        return {'states_received': self.states_received, 'states_rejected': self.states_rejected,
                'commands_published': self.commands_published}


def main() -> int:
    """Run the controller until stopped."""
    return run('controller', [ControllerNode], description=__doc__,
               after=lambda nodes: print(json.dumps({'controller': nodes[0].statistics()}),
                                         flush=True))


if __name__ == '__main__':
    raise SystemExit(main())
