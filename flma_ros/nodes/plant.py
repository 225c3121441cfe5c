"""
``plant``: integrates the FLMA and publishes its state, standing in for a ros2_control arm.

Publishes /joint_states (position, velocity, effort = the torque applied over
the period that ended at the stamp; stamp = simulation time) and /clock;
subscribes /effort_controller/commands (std_msgs/Float64MultiArray, 4 torques
in joint order, as JointGroupEffortController takes them).

``mode: realtime`` steps on a wall-clock timer, applying the newest command
(one period late: the command answering state k acts from t_(k+1)).
``mode: lockstep`` publishes state k, waits for the one command that answers
it, then integrates one period with it: deterministic, and as fast as the
loop allows. Both modes start once /joint_states has ``wait_for_subscribers``
readers and a command publisher exists, plus ``start_delay`` seconds.
"""

import json
import time

from flma_ros.model import ArmModel, ArmParameters
from flma_ros.nodes import params
from flma_ros.nodes.common import (CLOCK, CLOCK_QOS, COMMANDS, ConfigurationError,
                                   JOINT_STATES, LOOP_QOS, run)
from flma_ros.nodes.messages import command_array, joint_state, to_stamp
from flma_ros.simulation import Disturbance, integrate_period
from flma_ros.validation import per_joint, positive
import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

MODES = ('realtime', 'lockstep')


class PlantNode(Node):
    """The simulated arm."""

    def __init__(self, default_wait_for: int = 1, **kwargs):
        super().__init__('plant', automatically_declare_parameters_from_overrides=True, **kwargs)
        params.declare_defaults(self, 'plant', {
            'mode': 'realtime', 'duration': 0.0, 'uncertainty': 0.0, 'effort_limit': 0.0,
            'wait_for_subscribers': default_wait_for, 'start_delay': 0.5, 'max_speed': 1000.0})
        try:
            self._configure()
        except ValueError as exc:
            raise ConfigurationError(str(exc)) from None
        self.finished = False
        self.state_pub = self.create_publisher(JointState, JOINT_STATES, LOOP_QOS)
        self.clock_pub = self.create_publisher(Clock, CLOCK, CLOCK_QOS)
        self.create_subscription(Float64MultiArray, COMMANDS, self.on_command, LOOP_QOS)
        self.command = np.zeros(4)       # the newest valid command
        self.applied = np.zeros(4)       # torque applied over the last period
        self.k = 0                       # index of the last published state
        self.commands_received = 0
        self.commands_rejected = 0
        self.latencies_ns = []           # state publish -> command arrival (realtime)
        self.missed_periods = 0
        self._published_at = None
        self._commands_since_tick = 0
        self._awaiting = False
        self._ready_since = None
        self._start_timer = self.create_timer(0.01, self._try_start)

    def _configure(self):
        get = lambda name: params.value(self, name)  # noqa: E731
        self.joint_names = list(get('joint_names'))
        if len(self.joint_names) != 4 or len(set(self.joint_names)) != 4:
            raise ValueError(f'joint_names must be 4 distinct names, got {self.joint_names}')
        self.period = 1.0 / positive('rate', get('rate'))
        self.period_ns = int(round(self.period * 1e9))
        self.substeps = int(get('substeps'))
        if self.substeps < 1:
            raise ValueError(f'substeps must be >= 1, got {self.substeps}')
        self.mode = get('mode')
        if self.mode not in MODES:
            raise ValueError(f'unknown mode {self.mode!r}; use realtime or lockstep')
        duration = float(get('duration'))
        if not (duration >= 0.0 and np.isfinite(duration)):
            raise ValueError(f'duration must be >= 0 seconds (0 runs until stopped), '
                             f'got {duration}')
        self.n_steps = int(round(duration / self.period)) if duration > 0.0 else None
        uncertainty = float(get('uncertainty'))
        if not (-1.0 < uncertainty and np.isfinite(uncertainty)):
            raise ValueError(f'uncertainty must be a fraction > -1, got {uncertainty}')
        nominal = ArmParameters.from_mapping(params.group(self, 'arm'))
        self.model = ArmModel(nominal.scaled(uncertainty))
        self.disturbance = Disturbance.from_mapping(params.group(self, 'disturbance'))
        limit = float(get('effort_limit'))
        self.effort_limit = positive('effort_limit', limit) if limit != 0.0 else None
        self.max_speed = positive('max_speed', get('max_speed'))
        self.wait_for = int(get('wait_for_subscribers'))
        self.start_delay = float(get('start_delay'))
        if not (self.start_delay >= 0.0 and np.isfinite(self.start_delay)):
            raise ValueError(f'start_delay must be >= 0 seconds, got {self.start_delay}')
        self.q = per_joint('initial_position', get('initial_position'))
        self.qd = per_joint('initial_velocity', get('initial_velocity'))

    # -- state output ---------------------------------------------------

    def publish_state(self):
        """Publish state k on /joint_states and the simulation time on /clock."""
        stamp = self.k * self.period_ns
        self.state_pub.publish(joint_state(stamp, self.joint_names, self.q, self.qd,
                                           self.applied))
        if self.clock_pub.get_subscription_count():
            self.clock_pub.publish(Clock(clock=to_stamp(stamp)))
        self._published_at = time.monotonic_ns()
        if self.k == 0:
            self._started_at = self._published_at
        if self.n_steps is not None and self.k >= self.n_steps:
            self.finished = True

    def step(self, tau):
        """Integrate one period with the torque held at ``tau``; return False if it diverged."""
        if self.effort_limit is not None:
            tau = np.clip(tau, -self.effort_limit, self.effort_limit)
        q, qd = integrate_period(self.model, self.k * self.period, self.q, self.qd, tau,
                                 self.period, self.substeps, self.disturbance)
        if not (np.isfinite(q).all() and np.isfinite(qd).all()
                and np.abs(qd).max() <= self.max_speed):
            self.get_logger().error(f'integration diverged at t = {self.k * self.period:.3f} s; '
                                    'stopping')
            self.finished = True
            return False
        self.q, self.qd, self.applied = q, qd, np.asarray(tau, dtype=float)
        self.k += 1
        return True

    # -- modes ----------------------------------------------------------

    def _try_start(self):
        ready = self.state_pub.get_subscription_count() >= self.wait_for \
            and self.count_publishers(COMMANDS) >= 1
        if not ready:
            self._ready_since = None
            return
        # let the rest of the graph (controller -> monitor) match before state 0
        now = time.monotonic()
        self._ready_since = self._ready_since or now
        if now - self._ready_since >= self.start_delay:
            self._start_timer.cancel()
            self._awaiting = True
            self.publish_state()
            if self.mode == 'realtime':
                self.create_timer(self.period, self.on_tick)

    def on_tick(self):
        """Realtime: integrate with the newest command, then publish the next state."""
        if self.finished:
            return
        if self._commands_since_tick == 0:
            self.missed_periods += 1
        self._commands_since_tick = 0
        if self.step(self.command):
            self.publish_state()

    def on_command(self, msg: Float64MultiArray):
        """Take a command; in lockstep it answers the published state and advances the plant."""
        try:
            tau = command_array(msg)
        except ValueError as exc:
            self.commands_rejected += 1
            self.get_logger().warning(f'rejected command: {exc}', throttle_duration_sec=1.0)
            return
        self.commands_received += 1
        self._commands_since_tick += 1
        if self._published_at is not None:
            self.latencies_ns.append(time.monotonic_ns() - self._published_at)
        self.command = tau
        if self.mode == 'lockstep' and self._awaiting and not self.finished:
            if self.step(tau):
                self.publish_state()

    def statistics(self) -> dict:
        """Return counts and latencies for the summary and the benchmark."""
        latencies = np.asarray(self.latencies_ns, dtype=float) / 1e6
        wall = (self._published_at - self._started_at) * 1e-9 if self._published_at else 0.0
        return {'states_published': self.k + 1 if self._published_at is not None else 0,
                'wall_time_s': wall, 'steps_per_s': self.k / wall if wall > 0 else None,
                'commands_received': self.commands_received,
                'commands_rejected': self.commands_rejected,
                'missed_periods': self.missed_periods,
                'latency_ms_p50': float(np.percentile(latencies, 50)) if latencies.size else None,
                'latency_ms_p99': float(np.percentile(latencies, 99)) if latencies.size else None}


def main() -> int:
    """Run the plant until stopped or until ``duration`` of simulation time has passed."""
    return run('plant', [PlantNode], until=lambda nodes: nodes[0].finished, linger=0.5,
               after=lambda nodes: print(json.dumps({'plant': nodes[0].statistics()}),
                                         flush=True),
               description=__doc__)


if __name__ == '__main__':
    raise SystemExit(main())
