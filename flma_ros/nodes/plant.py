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
from typing import NamedTuple, Optional

from flma_ros.disturbance import Disturbance
from flma_ros.model import ArmModel, JOINT_NAMES
from flma_ros.nodes.base import FlmaNode
from flma_ros.nodes.common import CLOCK_QOS, LOOP_QOS, run
from flma_ros.nodes.messages import command_array, joint_state, to_stamp
from flma_ros.settings import PlantNodeSettings
from flma_ros.simulation import integrate_period
from flma_ros.topics import CLOCK, COMMANDS, JOINT_STATES
from flma_ros.validation import limits, per_joint
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray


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


class PlantConfig(NamedTuple):
    """What the plant integrates, built from its settings."""

    joint_names: tuple
    period: float
    period_ns: int
    n_steps: Optional[int]                  # None: run until stopped
    model: ArmModel
    disturbance: Optional[Disturbance]
    effort_limit: Optional[np.ndarray]      # per joint, inf where unlimited; None: no limit
    initial_position: np.ndarray
    initial_velocity: np.ndarray


class PlantNode(FlmaNode):
    """
    The simulated arm.

    Parameters
    ----------
    readers : int
        Readers of /joint_states that start together with the plant (``bringup``
        starts 2: the controller and the monitor); it waits for at least these.

    """

    NODE = 'plant'
    STATUS_NAME = 'flma_ros/plant'

    def __init__(self, readers: int = 0, **kwargs):
        super().__init__(**kwargs)
        plant = self.settings.plant
        self.wait_for = max(plant.wait_for_subscribers, readers)
        self.q = self.config.initial_position.copy()
        self.qd = self.config.initial_velocity.copy()
        self.finished = False
        self.diverged = False
        self.command_timeouts = 0
        self._timed_out = False
        self._command_at = None          # monotonic time of the newest valid command
        self.start_diagnostics(self.settings.status.diagnostics_period)
        self.state_pub = self.create_publisher(JointState, JOINT_STATES, LOOP_QOS)
        self.clock_pub = self.create_publisher(Clock, CLOCK, CLOCK_QOS)
        self.create_subscription(Float64MultiArray, COMMANDS, self.on_command, LOOP_QOS)
        n = len(self.config.joint_names)
        self.command = np.zeros(n)       # the newest valid command
        self.applied = np.zeros(n)       # torque applied over the last period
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

    def build(self, settings: PlantNodeSettings) -> PlantConfig:
        """Return the integrated model and the run's constants the settings describe."""
        names = settings.robot.joint_names or JOINT_NAMES
        plant = settings.plant
        period = 1.0 / settings.loop.rate
        return PlantConfig(
            names, period, int(round(period * 1e9)),
            int(round(plant.duration / period)) if plant.duration > 0.0 else None,
            ArmModel(settings.arm.scaled(plant.uncertainty)),
            Disturbance.from_settings(settings.disturbance),
            limits('effort_limit', settings.loop.effort_limit),
            per_joint('initial_position', plant.initial_position),
            per_joint('initial_velocity', plant.initial_velocity))

    # -- state output ---------------------------------------------------

    def publish_state(self):
        """Publish state k on /joint_states and the simulation time on /clock."""
        cfg = self.config
        stamp = self.k * cfg.period_ns
        self.state_pub.publish(joint_state(stamp, cfg.joint_names, self.q, self.qd,
                                           self.applied))
        if self.clock_pub.get_subscription_count():
            self.clock_pub.publish(Clock(clock=to_stamp(stamp)))
        self._published_at = time.monotonic_ns()
        if self.k == 0:
            self._started_at = self._published_at
        if cfg.n_steps is not None and self.k >= cfg.n_steps:
            self.finished = True

    def step(self, tau):
        """Integrate one period with the torque held at ``tau``; return False if it diverged."""
        cfg, plant = self.config, self.settings.plant
        if cfg.effort_limit is not None:
            tau = np.clip(tau, -cfg.effort_limit, cfg.effort_limit)
        q, qd = integrate_period(cfg.model, self.k * cfg.period, self.q, self.qd, tau,
                                 cfg.period, plant.substeps, cfg.disturbance)
        if not (np.isfinite(q).all() and np.isfinite(qd).all()
                and np.abs(qd).max() <= self.settings.loop.max_speed):
            self.get_logger().error(f'integration diverged at t = {self.k * cfg.period:.3f} s; '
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
        if now - self._ready_since >= self.settings.plant.start_delay:
            self._start_timer.cancel()
            self._awaiting = True
            self.publish_state()
            if self.settings.plant.mode == 'realtime':
                self.create_timer(self.config.period, self.on_tick)

    def on_tick(self):
        """Realtime: integrate with the newest command, then publish the next state."""
        if self.finished:
            return
        if self._commands_since_tick == 0:
            self.missed_periods += 1
        self._commands_since_tick = 0
        tau = self.command
        plant = self.settings.plant
        timeout = plant.command_timeout
        stale = timeout > 0.0 and (
            self._command_at is None or time.monotonic() - self._command_at > timeout)
        if stale:
            if not self._timed_out:
                self.command_timeouts += 1
                action = 'zero torque' if plant.timeout_action == 'zero' else 'the last command'
                self.get_logger().warning(f'no valid command for {timeout:g} s: '
                                          f'applying {action}')
            self._timed_out = True
            if plant.timeout_action == 'zero':
                tau = np.zeros_like(tau)
        else:
            self._timed_out = False
        if self.step(tau):
            self.publish_state()

    def on_command(self, msg: Float64MultiArray):
        """Take a command; in lockstep it answers the published state and advances the plant."""
        try:
            tau = command_array(msg, len(self.config.joint_names))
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
        if self.settings.plant.mode == 'lockstep' and self._awaiting and not self.finished:
            if self.step(tau):
                self.publish_state()

    def stop(self):
        """Stop stepping: no state is published after this."""
        self.finished = True

    def status(self):
        """Return the plant's level, message and counts."""
        if self.diverged:
            level, message = 'ERROR', 'integration diverged: stopped'
        elif self._timed_out:
            level, message = 'WARN', 'command timeout'
        elif self.commands_rejected:
            level, message = 'WARN', 'commands rejected'
        else:
            level, message = 'OK', 'running'
        values = dict(self.statistics(), t=self.k * self.config.period,
                      command_timeouts=self.command_timeouts)
        return level, message, {k: v for k, v in values.items() if not k.startswith('latency')}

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


def main(args=None) -> int:
    """Run the plant until stopped or until ``duration`` of simulation time has passed."""
    nodes = []

    def report(built):
        nodes.extend(built)
        print(json.dumps({'plant': built[0].statistics()}), flush=True)

    code = run('plant', [PlantNode], args, until=lambda built: built[0].finished, linger=0.5,
               after=report, description=__doc__, nodes=['plant'])
    return 1 if code == 0 and nodes and nodes[0].diverged else code


if __name__ == '__main__':
    raise SystemExit(main())
