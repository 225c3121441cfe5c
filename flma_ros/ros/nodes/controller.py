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
from typing import NamedTuple, Optional

from diagnostic_msgs.msg import DiagnosticArray
from flma_ros.arm import arm_description, arm_model
from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.control import Controller, make_controller, make_reference
from flma_ros.params import ControllerNodeSettings
from flma_ros.params.checks import per_joint
from flma_ros.ros.diagnostics import plant_ended
from flma_ros.ros.messages import CommandWriter, float_array, JointStateReader, positions_of
from flma_ros.ros.node import FlmaNode
from flma_ros.ros.qos import CONTROL_INPUT_QOS, LATCHED_QOS, LOOP_QOS, STATUS_QOS
from flma_ros.ros.runtime import run
from flma_ros.ros.scheduling import apply_scheduling, CollectorSchedule
from flma_ros.ros.topics import COMMANDS, CONTROLLER_SETTINGS, DIAGNOSTICS, JOINT_STATES, REFERENCE
from flma_ros.sim import effort_limits
from flma_ros.sim.disturbance import Disturbance
from flma_ros.theory.theorem1 import attractor_radius, flma_theorem
import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String


class ControllerConfig(NamedTuple):
    """What the controller runs, built from its settings."""

    joint_names: tuple
    locked_joint_names: tuple               # followed in the model from /joint_states
    model: ArmDynamics
    controller: Controller
    reference: object
    effort_limit: Optional[np.ndarray]      # per joint, inf where unlimited; None: no limit
    safe_torque: Optional[np.ndarray]       # None: watchdog_action stop
    description: dict                       # published on /flma/controller_settings


def describe(settings: ControllerNodeSettings, controller: Controller, reference,
             joint_names) -> dict:
    """Return what the controller runs, with Theorem 1's verdict for it, as plain data."""
    law = settings.controller
    n = len(joint_names)
    disturbance = Disturbance.from_settings(settings.disturbance, n)
    alpha = per_joint('alpha', law.alpha, n_joints=n)
    out = {'eps': law.eps, 'alpha': alpha.tolist(),
           'k_gain': law.k_gain, 'discretization': law.discretization, 'target': law.target}
    out.update(controller.describe())
    out.update({'reference': reference.describe(), 'rate': settings.loop.rate,
                'joint_names': list(joint_names),
                'disturbance': None if disturbance is None else disturbance.describe(),
                'radius': None, 'radius_source': f'not applicable to method {law.method}',
                'theorem_rate': None, 'conditions_met': None, 'verdict': None,
                'settings': settings.as_dict()})
    if law.method == 'feedback_linearization':
        theorem = flma_theorem(law.eps, alpha, law.k_gain, disturbance, n_joints=n)
        radius, source = attractor_radius(law.eps, alpha, law.k_gain, disturbance, n_joints=n)
        out.update(radius=radius, radius_source=source, theorem_rate=theorem.rate,
                   conditions_met=theorem.conditions_met, verdict=theorem.verdict)
    return out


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

    def build(self, settings: ControllerNodeSettings) -> ControllerConfig:
        """Return the controller, reference and limits the settings describe."""
        description = arm_description(settings.robot)
        names, n = description.joint_names, description.n_joints
        model = arm_model(settings.robot, settings.arm, description)
        period = 1.0 / settings.loop.rate
        commanding = settings.commanding
        controller = make_controller(settings.controller, model, period, commanding.delay)
        reference = make_reference(settings.controller.reference, n)
        safe = per_joint('safe_torque', commanding.safe_torque, n_joints=n) \
            if commanding.watchdog_action == 'safe_torque' else None
        caps = effort_limits(n, per_joint('effort_limit', settings.loop.effort_limit,
                                          n_joints=n), description.effort_limits())
        return ControllerConfig(names, description.locked_joint_names, model, controller,
                                reference, caps if np.isfinite(caps).any() else None, safe,
                                describe(settings, controller, reference, names))

    def apply(self, config: ControllerConfig) -> None:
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
                'commands_published': self.commands_published, 'stale': self.stale}


def main(args=None) -> int:
    """Run the controller until stopped."""
    return run('controller', [ControllerNode], args, description=__doc__, nodes=['controller'],
               after=lambda nodes: print(json.dumps({'controller': nodes[0].statistics()}),
                                         flush=True))


if __name__ == '__main__':
    raise SystemExit(main())
