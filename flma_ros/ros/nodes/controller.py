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
accepted parameter change, with the largest delay the sampled law tolerates
(``max_delay_periods``, beyond which the plant refuses a command). In
realtime it predicts over the delay (``controller.prediction``,
``flma_ros.control.prediction``): it answers state k with the torque for
period k + h, evaluated at the state its model predicts for that period, and
says so in the command's label (``acts=``); ``auto`` chooses h from the lag
the plant reports on /diagnostics and from the torques the states say were
applied. A malformed or non-finite state is rejected
with a throttled warning and counted in /diagnostics; no non-finite or
over-limit torque is ever published. When states stop for
``watchdog_timeout`` seconds the controller stops commanding
(``watchdog_action: stop``) or sends ``safe_torque`` each watchdog tick
(``watchdog_action: safe_torque``), and reports ERROR until they return.

Trajectories (trajectory_msgs/JointTrajectory on ~/joint_trajectory,
``flma_ros.control.trajectory``) replace the tracked reference from their
start, continuous in y and y'; ``header.stamp`` is on the states' clock (0:
the newest state's time). A bad one gets one WARN line and is dropped, the
current one going on. Each trajectory's path and goal tolerances
(``trajectory.*``) are judged state by state; aborted (path error) or late,
the controller holds the position of that state. Every event (accepted,
refused, reached, aborted_path_error, late) is published latched on
/flma/trajectory_status (std_msgs/String, JSON) and the counts on
/diagnostics. A parameter change (``controller.method`` too) acts from the
next state on, at the trajectory's current sample; the settings published
say after which state (``applied_after_stamp``).

A managed node (rclpy.lifecycle): ``start_state: active`` configures and
activates it at start; ``unconfigured`` waits for ``~/change_state``. Only
while active does it answer states (and take trajectories); deactivated, the
plant's timeout action takes over.
"""

import json
import time

from diagnostic_msgs.msg import DiagnosticArray
from flma_ros.control.prediction import Horizon, Predictor
from flma_ros.control.setup import controller_setup, ControllerSetup
from flma_ros.control.trajectory import hold, make_trajectory
from flma_ros.control.trajectory_goal import EXECUTING, GoalWatch, REACHED, Tolerances
from flma_ros.params import ControllerNodeSettings
from flma_ros.params.checks import per_joint
from flma_ros.ros.diagnostics import plant_ended, plant_value
from flma_ros.ros.messages import (CommandWriter, float_array, JointStateReader, positions_of,
                                   trajectory_data)
from flma_ros.ros.node import FlmaNode
from flma_ros.ros.qos import CONTROL_INPUT_QOS, EVENTS_QOS, LATCHED_QOS, LOOP_QOS, STATUS_QOS
from flma_ros.ros.runtime import run
from flma_ros.ros.scheduling import apply_scheduling, CollectorSchedule
from flma_ros.ros.topics import (COMMANDS, CONTROLLER_SETTINGS, DIAGNOSTICS, JOINT_STATES,
                                 JOINT_TRAJECTORY, REFERENCE, TRAJECTORY_STATUS)
import numpy as np
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory


class ControllerNode(FlmaNode, LifecycleNode):
    """The feedback controller (any of the core's methods), a managed node."""

    NODE = 'controller'
    STATUS_NAME = 'flma_ros/controller'

    def __init__(self, **kwargs):
        self.states_received = 0
        self.states_rejected = 0
        self.commands_published = 0
        self.last_problem = ''
        self._last_state = None             # monotonic time of the last valid state
        self.plant_lag = None               # the plant's answer_lag_p99, as last reported
        self.horizon = None
        self.predictor = None
        self.stale = False
        self.plant_ended = False            # the plant announced the end of its run
        self.settings_pub = None
        self.trajectory = None              # the reference of the last trajectory (or its hold)
        self.goal = None                    # its GoalWatch
        self.trajectories = {'accepted': 0, 'refused': 0}
        self.last_trajectory_problem = ''
        self._last_stamp = None             # ns of the newest valid state
        self._reference_settings = None
        self.active = False                 # lifecycle state active: commanding
        super().__init__(**kwargs)
        self.scheduling = apply_scheduling(self, self.settings.scheduling)
        self.collector = CollectorSchedule()
        self.command_pub = self.create_publisher(Float64MultiArray, COMMANDS, LOOP_QOS)
        self.reference_pub = self.create_publisher(JointState, REFERENCE, LOOP_QOS)
        self.settings_pub = self.create_publisher(String, CONTROLLER_SETTINGS, LATCHED_QOS)
        self.create_subscription(JointState, JOINT_STATES, self.on_state, CONTROL_INPUT_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS, self.on_diagnostics, STATUS_QOS)
        self.trajectory_pub = self.create_publisher(String, TRAJECTORY_STATUS, EVENTS_QOS)
        self.create_subscription(JointTrajectory, JOINT_TRAJECTORY, self.on_trajectory, 10)
        self.create_timer(self.settings.status.diagnostics_period, self.on_watchdog,
                          clock=self.steady_clock)
        self.publish_settings()
        self.get_logger().info(self._start_line())
        if self.settings.lifecycle.start_state == 'active':
            self.trigger_configure()
            self.trigger_activate()
        else:
            self.get_logger().info('unconfigured: waiting for configure and activate')

    def build(self, settings: ControllerNodeSettings) -> ControllerSetup:
        """Return the controller, reference and limits the settings describe."""
        config = controller_setup(settings)
        tolerances(settings, len(config.joint_names))         # refused here when malformed
        return config

    @property
    def reference(self):
        """Return what is tracked: the trajectory's reference, else ``controller.reference``."""
        return self.trajectory if self.trajectory is not None else self.config.reference

    def apply(self, config: ControllerSetup) -> None:
        """Run the new configuration from the next state on, and say so."""
        self._reader = JointStateReader(config.joint_names)
        self._writer = CommandWriter(len(config.joint_names))
        self._reference_msg = JointState(name=list(config.joint_names))
        self.period_ns = int(round(1e9 / self.settings.loop.rate))
        prediction = self.settings.controller.prediction
        previous = self.horizon
        self.horizon = Horizon(prediction.mode, prediction.max_horizon)
        if previous is not None and self.plant_lag is not None:
            self.horizon.update(self.plant_lag, time.monotonic())
        self.predictor = Predictor(self._law, config.model, self.period_ns * 1e-9)
        self.tolerances = tolerances(self.settings, len(config.joint_names))
        if self.trajectory is not None and self.settings.controller.reference != \
                self._reference_settings:
            self.trajectory = self.goal = None          # the reference set is tracked again
            self.get_logger().info('controller.reference changed: the trajectory is dropped')
        self._reference_settings = self.settings.controller.reference
        self._built_from = self.settings
        if self.goal is not None:
            self.goal.tolerances = self.tolerances
        if self.settings_pub is not None:
            self.publish_settings()

    def _start_line(self) -> str:
        law, prediction = self.settings.controller, self.settings.controller.prediction
        limit = self.config.description.get('max_delay_periods')
        horizon = {'auto': f' (at most {prediction.max_horizon} periods)',
                   'fixed': f' ({prediction.max_horizon} periods)'}.get(prediction.mode, '')
        tolerates = 'has no delay criterion' if limit is None else \
            f'tolerates {limit} period(s) of delay'
        return (f'{law.method}, eps {law.eps:g}, at {self.settings.loop.rate:g} Hz for '
                f'{len(self.config.joint_names)} joints; prediction {prediction.mode}{horizon}; '
                f'the law {tolerates}')

    def _law(self, period: int, q, qd):
        """Return the torque for the start of ``period`` (the reference of that time), capped."""
        cfg = self.config
        t = period * self.period_ns * 1e-9
        tau = cfg.controller.torque(t, q, qd, self.reference.sample(t))
        limit = cfg.effort_limit
        if limit is None or not np.isfinite(tau).all():      # never published (on_state)
            return tau
        return np.clip(tau, -limit, limit)

    def publish_settings(self) -> None:
        """Publish what the controller runs on /flma/controller_settings (latched)."""
        description = dict(self.config.description, applied_after_stamp=self._last_stamp)
        self.settings_pub.publish(String(data=json.dumps(description)))

    # -- lifecycle ------------------------------------------------------------------------

    def on_configure(self, state) -> TransitionCallbackReturn:
        """Build the model and the law from the current parameters."""
        if self.settings is not self._built_from:       # else built at start from these
            try:
                config = self.build(self.settings)
            except ValueError as exc:
                self.get_logger().error(f'cannot configure: {exc}')
                return TransitionCallbackReturn.FAILURE
            self.config = config
            self.apply(config)
        self._built_from = None                          # the next configure builds again
        return super().on_configure(state)

    def on_activate(self, state) -> TransitionCallbackReturn:
        """Command from the next state on."""
        self.active, self._last_state, self.stale = True, None, False
        self.predictor.reset()
        self.get_logger().info('active: commanding from the next state')
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        """Stop commanding (the plant's timeout action takes over); drop the trajectory."""
        self._stop('inactive')
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        """Drop the trajectory (the parameters stay declared)."""
        self._stop('unconfigured')
        return super().on_cleanup(state)

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        """Stop commanding for good."""
        self._stop('finalized')
        return super().on_shutdown(state)

    def _stop(self, state: str):
        if self.active:
            self.get_logger().info(f'{state}: stopped commanding')
        self.active = False
        self.trajectory = self.goal = None

    def on_state(self, msg: JointState):
        """Compute and publish the torques answering one state (one, or several predicted)."""
        if not self.active:
            return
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
        self._last_stamp = stamp
        self._judge(stamp * 1e-9, q)
        self._last_state = time.monotonic()
        self.plant_ended = False
        if self.stale:
            self.stale = False
            self.get_logger().info('joint states are back: commanding again')
        elif self.states_received == 1:
            self.get_logger().info(f'commanding: the first state is t = {stamp * 1e-9:.3f} s')
        commands = self._answer(stamp, q, qd, msg)
        if not all(np.isfinite(tau).all() for _, tau in commands):
            self.predictor.reset()
            self.last_problem = 'controller produced a non-finite torque'
            self.get_logger().error('controller produced a non-finite torque; not published',
                                    throttle_duration_sec=1.0)
            return
        for acts, tau in commands:
            self._command(tau, stamp, acts)
        reference = self.reference.sample(stamp * 1e-9)
        ref = self._reference_msg
        ref.header.stamp = msg.header.stamp
        ref.position, ref.velocity = reference.position.tolist(), reference.velocity.tolist()
        self.reference_pub.publish(ref)
        self.collector.tick()

    def _answer(self, stamp: int, q, qd, msg: JointState):
        """Return [(stamp of the period meant, tau)]: the predictor's, on the loop's periods."""
        k, off_grid = divmod(stamp, self.period_ns)
        if off_grid:                      # not a plant of this loop's rate: no periods to name
            self.predictor.reset()
            return [(stamp, self._law(stamp / self.period_ns, q, qd))]
        effort = self._reader.effort(msg)
        before = self.horizon.value
        if effort is not None and k > 0:
            self.horizon.raise_for(self.predictor.late_delay(k - 1, effort))
        if self.horizon.value != before:
            self._horizon_changed(before, 'a command acted late')
        return [(period * self.period_ns, tau)
                for period, tau in self.predictor.answer(k, q, qd, self.horizon.value)]

    def _horizon_changed(self, before: int, why: str):
        self.get_logger().info(f'prediction horizon {before} -> {self.horizon.value} periods '
                               f'({why})', throttle_duration_sec=1.0)

    def _check_physical(self, q, qd):
        loop = self.settings.loop
        speed, position = float(np.abs(qd).max()), float(np.abs(q).max())
        if speed > loop.max_speed:
            raise ValueError(f'a joint speed of {speed:.3g} rad/s is beyond max_speed '
                             f'{loop.max_speed:g}')
        if position > loop.max_position:
            raise ValueError(f'a joint position of {position:.3g} is beyond max_position '
                             f'{loop.max_position:g}')

    def _command(self, tau, stamp=None, acts=None):
        """Publish a torque; ``stamp``: the state it answers (none for the safe torque)."""
        limit = self.config.effort_limit
        if limit is not None:
            tau = np.clip(tau, -limit, limit)
        self.command_pub.publish(float_array(tau) if stamp is None
                                 else self._writer.write(tau, stamp, acts))
        self.commands_published += 1

    # -- trajectories -------------------------------------------------------------------

    def on_trajectory(self, msg: JointTrajectory):
        """Track a new trajectory from its start, or refuse it with one line."""
        now = 0.0 if self._last_stamp is None else self._last_stamp * 1e-9
        cfg = self.config
        try:
            if not self.active:
                raise ValueError('the controller is not active')
            reference = make_trajectory(trajectory_data(msg), cfg.joint_names, now,
                                        self.reference, cfg.arm,
                                        self.settings.trajectory.start_tolerance)
        except ValueError as exc:
            self.trajectories['refused'] += 1
            self.last_trajectory_problem = str(exc)
            self.get_logger().warning(f'refused a trajectory: {exc}')
            self._event('refused', now, reason=str(exc))
            return
        self.trajectory = reference
        self.goal = GoalWatch(reference, self.tolerances, cfg.joint_names)
        self.trajectories['accepted'] += 1
        self.get_logger().info(f'trajectory of {reference.times.size} point(s) '
                               f'({reference.interpolation}) from t = {reference.start:.3f} s '
                               f'to {reference.end:.3f} s')
        self._event('accepted', now, start=reference.start, end=reference.end,
                    interpolation=reference.interpolation,
                    joint_names=list(msg.joint_names))

    def _judge(self, t: float, q):
        """Judge the state against the trajectory's tolerances; hold the position on a fault."""
        outcome = self.goal.check(t, q) if self.goal is not None else None
        if outcome is None:
            return
        if outcome.result == REACHED:
            self.get_logger().info(outcome.message())
        else:
            self.get_logger().warning(outcome.message())
            self.trajectory = hold(q)
        self._event(outcome.result, t, joint=outcome.joint, error=outcome.error,
                    largest_path_error=self.goal.largest_path_error)

    def _event(self, event: str, t: float, **values):
        """Publish one trajectory event on /flma/trajectory_status (latched)."""
        data = {'event': event, 'time': t, **values,
                'accepted': self.trajectories['accepted'],
                'refused': self.trajectories['refused']}
        self.trajectory_pub.publish(String(data=json.dumps(data)))

    def on_diagnostics(self, msg: DiagnosticArray):
        """Note the plant's end of run (then silence is not a fault) and its reported lag."""
        self.plant_ended = plant_ended(msg, self.plant_ended)
        lag = plant_value(msg, 'answer_lag_p99')
        if lag is None:
            return
        self.plant_lag = int(lag) if lag.isdigit() else None
        before = self.horizon.value
        self.horizon.update(self.plant_lag, time.monotonic())
        if self.horizon.value != before:
            self._horizon_changed(before, f"the plant's lag p99 {self.plant_lag}")

    def on_watchdog(self):
        """Stop commanding or send the safe torque while states are stale; publish diagnostics."""
        timeout = self.settings.commanding.watchdog_timeout
        if self.active and self._last_state is not None \
                and time.monotonic() - self._last_state > timeout and not self.plant_ended:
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
        if not self.active:
            level, message = 'OK', 'not active: not commanding'
        elif self.stale:
            level, message = 'ERROR', 'joint states stale'
        elif self.goal is not None and self.goal.state not in (EXECUTING, REACHED):
            level, message = 'WARN', self.goal.outcome.message()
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
                'horizon': self.horizon.value, 'plant_lag_p99': self.plant_lag,
                'prediction_rebuilds': self.predictor.rebuilds,
                'active': self.active,
                'trajectory': 'none' if self.goal is None else self.goal.state,
                'trajectories_accepted': self.trajectories['accepted'],
                'trajectories_refused': self.trajectories['refused'],
                'last_trajectory_problem': self.last_trajectory_problem,
                **self.config.controller.report()}     # effort limits: counts since built


def tolerances(settings, n_joints: int) -> Tolerances:
    """Return the ``trajectory.*`` tolerances per joint (ValueError: a wrong length)."""
    trajectory = settings.trajectory
    return Tolerances(per_joint('trajectory.path_tolerance', trajectory.path_tolerance,
                                n_joints=n_joints),
                      per_joint('trajectory.goal_tolerance', trajectory.goal_tolerance,
                                n_joints=n_joints), trajectory.goal_time)


def main(args=None) -> int:
    """Run the controller until stopped."""
    return run('controller', [ControllerNode], args, description=__doc__, nodes=['controller'],
               after=lambda nodes: print(json.dumps({'controller': nodes[0].statistics()}),
                                         flush=True))


if __name__ == '__main__':
    raise SystemExit(main())
