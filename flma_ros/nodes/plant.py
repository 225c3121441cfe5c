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
from types import SimpleNamespace

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from flma_ros.model import ArmModel, ArmParameters
from flma_ros.nodes import params
from flma_ros.nodes.common import (CLOCK, CLOCK_QOS, COMMANDS, ConfigurationError,
                                   DIAGNOSTICS, JOINT_STATES, LOOP_QOS, run, STATUS_QOS)
from flma_ros.nodes.messages import command_array, joint_state, to_stamp
from flma_ros.simulation import Disturbance, integrate_period
from flma_ros.validation import joint_names, non_negative, per_joint, positive
import numpy as np
from rclpy.clock import Clock as SteadyClock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

MODES = ('realtime', 'lockstep')


FROZEN = ('joint_names', 'rate', 'mode', 'initial_position', 'initial_velocity',
          'wait_for_subscribers', 'start_delay', 'diagnostics_period')
TIMEOUT_ACTIONS = ('zero', 'hold')


class LatencyHistogram:
    """Latencies in 10 us bins up to 50 ms, one histogram per minute of wall time."""

    BIN_NS = 10_000
    BINS = 5_000

    def __init__(self, window_s: float = 60.0):
        self.window_ns = int(window_s * 1e9)
        self.windows = []
        self._start = None

    def add(self, latency_ns: int):
        """Count one latency."""
        now = time.monotonic_ns()
        self._start = self._start or now
        index = (now - self._start) // self.window_ns
        while len(self.windows) <= index:
            self.windows.append(np.zeros(self.BINS + 1, dtype=np.int64))
        self.windows[index][min(latency_ns // self.BIN_NS, self.BINS)] += 1

    def percentile(self, q: float, window=None):
        """Return the q-th percentile in ms (upper bin edge), overall or of one window."""
        if not self.windows:
            return None
        counts = self.windows[window] if window is not None else np.sum(self.windows, axis=0)
        if counts.sum() == 0:
            return None
        rank = np.searchsorted(np.cumsum(counts), q / 100.0 * counts.sum())
        return float((rank + 1) * self.BIN_NS / 1e6)


def build(values: dict) -> SimpleNamespace:
    """Return the plant's configuration from its parameters, or raise ValueError."""
    names = joint_names(values['joint_names'])
    period = 1.0 / positive('rate', values['rate'])
    substeps = int(values['substeps'])
    if substeps < 1:
        raise ValueError(f'substeps must be >= 1, got {substeps}')
    if values['mode'] not in MODES:
        raise ValueError(f"unknown mode {values['mode']!r}; use realtime or lockstep")
    duration = non_negative('duration (0 runs until stopped)', values['duration'])
    uncertainty = float(values['uncertainty'])
    if not (-1.0 < uncertainty and np.isfinite(uncertainty)):
        raise ValueError(f'uncertainty must be a fraction > -1, got {uncertainty}')
    nominal = ArmParameters.from_mapping(params.nested(values, 'arm'))
    limit = float(values['effort_limit'])
    if values['timeout_action'] not in TIMEOUT_ACTIONS:
        raise ValueError(f"unknown timeout_action {values['timeout_action']!r}; "
                         "use 'zero' or 'hold'")
    return SimpleNamespace(
        joint_names=names, period=period, period_ns=int(round(period * 1e9)),
        substeps=substeps, mode=values['mode'],
        n_steps=int(round(duration / period)) if duration > 0.0 else None,
        model=ArmModel(nominal.scaled(uncertainty)),
        disturbance=Disturbance.from_mapping(params.nested(values, 'disturbance')),
        effort_limit=positive('effort_limit', limit) if limit != 0.0 else None,
        max_speed=positive('max_speed', values['max_speed']),
        wait_for=int(values['wait_for_subscribers']),
        start_delay=non_negative('start_delay', values['start_delay']),
        command_timeout=non_negative('command_timeout', values['command_timeout']),
        timeout_action=values['timeout_action'],
        initial_position=per_joint('initial_position', values['initial_position']),
        initial_velocity=per_joint('initial_velocity', values['initial_velocity']),
        diagnostics_period=positive('diagnostics_period', values['diagnostics_period']))


class PlantNode(Node):
    """The simulated arm."""

    def __init__(self, default_wait_for: int = 1, **kwargs):
        super().__init__('plant', automatically_declare_parameters_from_overrides=True, **kwargs)
        params.declare_defaults(self, 'plant', {
            'mode': 'realtime', 'duration': 0.0, 'uncertainty': 0.0, 'effort_limit': 0.0,
            'wait_for_subscribers': default_wait_for, 'start_delay': 0.5, 'max_speed': 1000.0,
            'command_timeout': 0.1, 'timeout_action': 'zero', 'diagnostics_period': 0.2})
        try:
            self._apply(build(params.snapshot(self)))
        except ValueError as exc:
            raise ConfigurationError(str(exc)) from None
        params.guard(self, build, self._apply, FROZEN)
        self.q, self.qd = self.initial_position.copy(), self.initial_velocity.copy()
        self.finished = False
        self.diverged = False
        self.command_timeouts = 0
        self._timed_out = False
        self._command_at = None          # monotonic time of the newest valid command
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, STATUS_QOS)
        self.create_timer(self.diagnostics_period, self.publish_diagnostics,
                          clock=SteadyClock(clock_type=ClockType.STEADY_TIME))
        self.state_pub = self.create_publisher(JointState, JOINT_STATES, LOOP_QOS)
        self.clock_pub = self.create_publisher(Clock, CLOCK, CLOCK_QOS)
        self.create_subscription(Float64MultiArray, COMMANDS, self.on_command, LOOP_QOS)
        self.command = np.zeros(4)       # the newest valid command
        self.applied = np.zeros(4)       # torque applied over the last period
        self.k = 0                       # index of the last published state
        self.commands_received = 0
        self.commands_rejected = 0
        # state publish -> command arrival, as 10 us histograms per minute (fixed memory)
        self.latency = LatencyHistogram()
        self.missed_periods = 0
        self._published_at = None
        self._commands_since_tick = 0
        self._awaiting = False
        self._ready_since = None
        self._start_timer = self.create_timer(0.01, self._try_start)

    def _apply(self, config: SimpleNamespace):
        self.__dict__.update(vars(config))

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
            self.diverged = True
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
        tau = self.command
        stale = self.command_timeout > 0.0 and (
            self._command_at is None or time.monotonic() - self._command_at > self.command_timeout)
        if stale:
            if not self._timed_out:
                self.command_timeouts += 1
                action = 'zero torque' if self.timeout_action == 'zero' else 'the last command'
                self.get_logger().warning(f'no valid command for {self.command_timeout:g} s: '
                                          f'applying {action}')
            self._timed_out = True
            if self.timeout_action == 'zero':
                tau = np.zeros(4)
        else:
            self._timed_out = False
        if self.step(tau):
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
        self._command_at = time.monotonic()
        if self._published_at is not None:
            self.latency.add(time.monotonic_ns() - self._published_at)
        self.command = tau
        if self.mode == 'lockstep' and self._awaiting and not self.finished:
            if self.step(tau):
                self.publish_state()

    def stop(self):
        """Stop stepping: no state is published after this."""
        self.finished = True

    def publish_diagnostics(self):
        """Publish the plant's status on /diagnostics."""
        status = DiagnosticStatus(name='flma_ros/plant', hardware_id='flma')
        if self.diverged:
            status.level, status.message = DiagnosticStatus.ERROR, 'integration diverged: stopped'
        elif self._timed_out:
            status.level, status.message = DiagnosticStatus.WARN, 'command timeout'
        elif self.commands_rejected:
            status.level, status.message = DiagnosticStatus.WARN, 'commands rejected'
        else:
            status.level, status.message = DiagnosticStatus.OK, 'running'
        values = dict(self.statistics(), t=self.k * self.period,
                      command_timeouts=self.command_timeouts)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()
                         if not k.startswith('latency')]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(msg)

    def statistics(self) -> dict:
        """Return counts and latencies for the summary and the benchmark."""
        wall = (self._published_at - self._started_at) * 1e-9 if self._published_at else 0.0
        return {'states_published': self.k + 1 if self._published_at is not None else 0,
                'diverged': self.diverged,
                'wall_time_s': wall, 'steps_per_s': self.k / wall if wall > 0 else None,
                'commands_received': self.commands_received,
                'commands_rejected': self.commands_rejected,
                'missed_periods': self.missed_periods,
                'latency_ms_p50': self.latency.percentile(50),
                'latency_ms_p99': self.latency.percentile(99),
                'latency_ms_p99_per_minute': [self.latency.percentile(99, w)
                                              for w in range(len(self.latency.windows))]}


def main() -> int:
    """Run the plant until stopped or until ``duration`` of simulation time has passed."""
    nodes = []

    def report(built):
        nodes.extend(built)
        print(json.dumps({'plant': built[0].statistics()}), flush=True)

    code = run('plant', [PlantNode], until=lambda built: built[0].finished, linger=0.5,
               after=report, description=__doc__)
    return 1 if code == 0 and nodes and nodes[0].diverged else code


if __name__ == '__main__':
    raise SystemExit(main())
