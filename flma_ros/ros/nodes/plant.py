"""
``plant``: integrates the arm and publishes its state, standing in for a ros2_control arm.

Publishes /joint_states (position, velocity, effort = the torque applied over
the period that ended at the stamp; stamp = simulation time) and /clock;
subscribes /effort_controller/commands (std_msgs/Float64MultiArray, one
torque per joint in joint order, as JointGroupEffortController takes them;
the flma_ros controller also names, in the layout's label, the state each
command answers).

``mode: realtime`` runs one cycle per period on absolute wall-clock ticks
(tick k is due at start + k T): state k is published on tick k; period k is
integrated with the command answering state k if it arrives within
``command_deadline`` of that publication, else with the newest earlier
command (a missed deadline, counted), and state k + 1 goes out on tick
k + 1. ``mode: lockstep`` publishes state k, waits for the command that
answers it, then integrates: deterministic, and as fast as the loop allows;
without an answer for ``command_timeout`` it reports ERROR and sends state k
again, so that a restarted controller picks the run up where it stopped.
Lockstep also waits for a monitor that falls behind: while a monitor reports
the states it has received on /flma/monitor_progress, the plant holds the
next state when it is more than ``MONITOR_LEAD`` states ahead (half the
loop's history depth, so that the monitor's reader never loses one) and
goes on when the monitor has caught up half of that, or after
``MONITOR_PATIENCE`` seconds without progress (WARN, counted: a monitor
that died is not waited for). Before the plant has heard a monitor's
progress (discovery), the monitor's reader history is the only buffer.
Commands answering an older state, duplicates and (in lockstep) commands
that name no state are dropped and counted. Both modes start once
/joint_states has ``wait_for_subscribers`` readers and a command publisher
of the right type exists, plus ``start_delay`` seconds.
"""

import json
import threading
import time
from typing import NamedTuple, Optional

from flma_ros.loop.timing import Histogram
from flma_ros.params import PlantNodeSettings
from flma_ros.ros.diagnostics import PLANT_STATUS
from flma_ros.ros.messages import command_array, stamp_ns, to_stamp
from flma_ros.ros.node import FlmaNode
from flma_ros.ros.qos import CLOCK_QOS, CONTROL_INPUT_QOS, LATCHED_QOS, LOOP_DEPTH, LOOP_QOS
from flma_ros.ros.runtime import run
from flma_ros.ros.scheduling import apply_scheduling, CollectorSchedule
from flma_ros.ros.topics import (CLOCK, COMMANDS, CONTROLLER_SETTINGS, FLOAT64_ARRAY_TYPE,
                                 JOINT_STATES, MONITOR_PROGRESS)
from flma_ros.sim.setup import plant_setup, PlantSetup
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, String


#: lockstep: states the plant may run ahead of the newest state the monitor received
MONITOR_LEAD = LOOP_DEPTH // 2
#: lockstep: seconds without the monitor's progress before the plant stops waiting for it;
#: longer than Fast DDS's heartbeat period (3 s), after which a reader that lost a
#: datagram over UDP asks for it again
MONITOR_PATIENCE = 5.0


class PlantConfig(NamedTuple):
    """What the plant integrates (``flma_ros.sim.setup``), and its timing in nanoseconds."""

    run: PlantSetup
    period_ns: int
    deadline_ns: int

    def __getattr__(self, name):
        """Return a field of the run (``config.engine``, ``config.period``, ...)."""
        return getattr(self.run, name)


class Command(NamedTuple):
    """A valid command as received."""

    tau: np.ndarray
    answers: Optional[int]                  # the stamp [ns] of the state it answers
    received_ns: int                        # monotonic arrival time


#: what the timeout actions do, for the log line
TIMEOUT_ACTIONS = {'zero': 'applying zero torque', 'hold': 'holding the last command',
                   'brake': 'braking: the joints stop and hold their position'}
#: the timeout action ``brake`` in place of a command
BRAKE = Command(np.zeros(0), None, 0)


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
    STATUS_NAME = PLANT_STATUS

    def __init__(self, readers: int = 0, **kwargs):
        super().__init__(**kwargs)
        plant = self.settings.plant
        self.scheduling = apply_scheduling(self, self.settings.scheduling)
        self.collector = CollectorSchedule()
        self.wait_for = max(plant.wait_for_subscribers, readers)
        self.q = self.config.initial_position.copy()
        self.qd = self.config.initial_velocity.copy()
        self.config.engine.reset(self.q, self.qd)
        n = len(self.config.joint_names)
        self.applied = np.zeros(n)       # torque applied over the last period
        self.k = 0                       # index of the last published state
        self.finished = False
        self.diverged = False
        self.started = False
        self.counts = dict.fromkeys(('commands_received', 'commands_rejected', 'commands_stale',
                                     'commands_unmatched', 'commands_late', 'missed_deadlines',
                                     'command_timeouts', 'states_resent', 'monitor_waits',
                                     'monitor_waits_abandoned'), 0)
        self.delays = {}                 # periods between a state and when its command acts
        self.controller_delay = None     # periods the controller's stability check assumes
        self.command_publishers = 0
        self.last_problem = ''
        self.first_missed_at = None      # stamp [ns] of the first period integrated late
        self.latency = Histogram(60.0)   # state publication -> its command's arrival
        self.lateness = Histogram()      # tick due time -> tick callback
        self._command = None             # newest valid command received before the deadline
        self._late = None                # newest one received after it (for the next period)
        self._answered = -1              # newest state stamp a command has answered
        self._integrated = False         # period k has been integrated
        self._timed_out = False
        self._stalled_since = None       # lockstep: monotonic time of the unanswered state
        self._monitor_stamp = None       # lockstep: newest stamp [ns] the monitor has received
        self._monitor_seen = None        # monotonic time of the monitor's last progress
        self._held_since = None          # lockstep: the next state waits for the monitor
        self._published_ns = None
        self._sent = {}                   # stamp -> monotonic publication time, the latest ones
        self._started_ns = None
        self._ready_since = None
        self._lock = threading.RLock()           # the cycle thread and the executor's callbacks
        self._first_answer = threading.Event()
        self._clock_start_ns = None
        self._loop = None
        self.msg = JointState(name=list(self.config.joint_names)
                              + list(self.config.locked_joint_names))
        self._locked = self.config.locked_positions.tolist()
        self.start_diagnostics(self.settings.status.diagnostics_period)
        self.state_pub = self.create_publisher(JointState, JOINT_STATES, LOOP_QOS)
        self.clock_pub = self.create_publisher(Clock, CLOCK, CLOCK_QOS)
        self.create_subscription(Float64MultiArray, COMMANDS, self.on_command, LOOP_QOS)
        self.create_subscription(String, CONTROLLER_SETTINGS, self.on_controller_settings,
                                 LATCHED_QOS)
        self._start_timer = self.create_timer(0.01, self._try_start, clock=self.steady_clock)

    def build(self, settings: PlantNodeSettings) -> PlantConfig:
        """Return the plant engine and the run's constants the settings describe."""
        period = 1.0 / settings.loop.rate
        if settings.plant.command_deadline > period:
            raise ValueError(f'command_deadline {settings.plant.command_deadline:g} s is longer '
                             f'than the period {period:g} s (rate {settings.loop.rate:g} Hz)')
        run = plant_setup(settings)
        return PlantConfig(run, int(round(run.period * 1e9)),
                           int(round(settings.plant.command_deadline * 1e9)))

    def apply(self, config: PlantConfig) -> None:
        """Take a new engine over from the current state (after an accepted change)."""
        if hasattr(self, 'q'):
            config.engine.reset(self.q, self.qd)

    @property
    def stamp(self) -> int:
        """Return the stamp [ns] of state k, the last one published."""
        return self.k * self.config.period_ns

    # -- state output ---------------------------------------------------

    def publish_state(self):
        """Publish state k on /joint_states and the simulation time on /clock."""
        msg = self.msg
        msg.header.stamp = to_stamp(self.stamp)
        locked, zeros = self._locked, [0.0] * len(self._locked)
        msg.position = self.q.tolist() + locked
        msg.velocity = self.qd.tolist() + zeros
        msg.effort = self.applied.tolist() + zeros
        self.state_pub.publish(msg)
        if self.clock_pub.get_subscription_count():
            self.clock_pub.publish(Clock(clock=msg.header.stamp))
        self._published_ns = time.monotonic_ns()
        self._sent[self.stamp] = self._published_ns      # for the latency of its answer
        if len(self._sent) > 64:
            del self._sent[next(iter(self._sent))]
        self._integrated = False
        n_steps = self.config.n_steps
        if n_steps is not None and self.k >= n_steps:
            self.finished = True
            self.publish_diagnostics()           # announce the end: readers go quiet, not alarmed

    def integrate(self, command: Optional[Command]) -> bool:
        """Integrate period k with ``command`` (or the timeout action); False if it diverged."""
        cfg, settings = self.config, self.settings
        if command is BRAKE:                     # the joints stop and hold where they are
            self.qd = np.zeros_like(self.qd)
            self.applied = np.zeros_like(self.q)
            cfg.engine.reset(self.q, self.qd)
            self.k += 1
            self._integrated = True
            return True
        if command is None:
            tau = np.zeros_like(self.q)
        else:
            tau = command.tau
            if command.answers is not None:
                delay = self.k - command.answers // cfg.period_ns
                self.delays[delay] = self.delays.get(delay, 0) + 1
                # later than the mode's own delay (0 with a deadline, 1 without): time ran out
                if delay > (0 if cfg.deadline_ns > 0 else 1) and self.first_missed_at is None:
                    self.first_missed_at = self.stamp
        try:
            with np.errstate(all='ignore'):
                q, qd, tau = cfg.engine.step(self.k * cfg.period, tau, cfg.period)
        except ValueError:                       # the model refuses non-finite intermediates
            q = qd = np.full_like(self.q, np.nan)
        loop = settings.loop
        if not (np.isfinite(q).all() and np.isfinite(qd).all()
                and np.abs(qd).max() <= loop.max_speed and np.abs(q).max() <= loop.max_position):
            self.get_logger().error(f'integration diverged at t = {self.k * cfg.period:.3f} s '
                                    f'(torque {np.abs(tau).max():.3g} N m); stopping')
            self.finished = self.diverged = True
            return False
        self.q, self.qd, self.applied = q, qd, np.asarray(tau, dtype=float)
        self.k += 1
        self._integrated = True
        return True

    # -- start --------------------------------------------------------------

    def _command_publishers(self) -> int:
        return sum(1 for info in self.get_publishers_info_by_topic(COMMANDS)
                   if info.topic_type == FLOAT64_ARRAY_TYPE)

    def _try_start(self):
        ready = self.state_pub.get_subscription_count() >= self.wait_for \
            and self._command_publishers() >= 1
        if not ready:
            self._ready_since = None
            return
        # let the rest of the graph (controller -> monitor) match before state 0
        now = time.monotonic()
        self._ready_since = self._ready_since or now
        if now - self._ready_since < self.settings.plant.start_delay:
            return
        self._start_timer.cancel()
        self.started = True
        with self._lock:
            self.publish_state()
        self._started_ns = self._published_ns
        if self.settings.plant.mode == 'realtime':
            with self._lock:
                early = self._command                # a controller that commanded before state 0
                if early is not None and early.answers in (0, None):
                    self._start_clock(early, time.monotonic_ns())
            self._loop = threading.Thread(target=self._run_realtime, name='plant_cycle',
                                          daemon=True)
            self._loop.start()
        else:
            self.create_subscription(Header, MONITOR_PROGRESS, self.on_monitor_progress,
                                     CONTROL_INPUT_QOS)
            self.create_timer(MONITOR_PATIENCE / 10.0, self.on_monitor_check,
                              clock=self.steady_clock)
            if self.settings.plant.command_timeout > 0.0:
                self._stalled_since = time.monotonic()
                self.create_timer(self.settings.plant.command_timeout / 2.0,
                                  self.on_stall_check, clock=self.steady_clock)

    # -- realtime -----------------------------------------------------------

    def _run_realtime(self):
        """
        Realtime: one cycle per period on this thread, ticks due at absolute times.

        The clock starts when the controller answers state 0 (a handshake:
        state 0 goes out again every command_timeout / 2 until an answer
        comes, since the first commands of a controller can leave before DDS
        has matched it with the plant), or after max(1 s, 2 command_timeout)
        without one. Tick k is due at start + k T: a late tick runs at once,
        and the next is still due on time (no drift).
        """
        period = self.config.period_ns
        resend = max(self.settings.plant.command_timeout / 2.0, 0.01)
        give_up = time.monotonic() + max(1.0, 2.0 * self.settings.plant.command_timeout)
        while not self._first_answer.wait(resend):
            with self._lock:
                if self.finished:
                    return
                if time.monotonic() > give_up:        # no controller: run on the timeout action
                    self._clock_start_ns = time.monotonic_ns()
                    break
                self.counts['states_resent'] += 1
                self.publish_state()
        start = self._clock_start_ns
        tick = 1
        while not self.finished:
            due = start + tick * period
            wait = due - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait * 1e-9)
            with self._lock:
                if self.finished:
                    return
                self.lateness.add(time.monotonic_ns() - due)
                self._tick()
            tick += 1

    def _start_clock(self, command: Command, now_ns: int):
        """
        Start the realtime clock on the first command.

        It acts in period 0, or in period 1 with command_deadline 0 (one period
        late throughout).
        """
        if self.config.deadline_ns > 0:
            self.integrate(command)
        else:
            self._command, self._late = None, command
        self._clock_start_ns = now_ns
        self._first_answer.set()

    def _tick(self):
        """Finish period k (late: with the newest earlier command), publish state k + 1."""
        now = time.monotonic_ns()
        if not self._integrated:
            command = self._command_for_timeout(now)
            if self.config.deadline_ns > 0:
                self.counts['missed_deadlines'] += 1
                if self.first_missed_at is None:
                    self.first_missed_at = self.stamp
            if not self.integrate(command):
                return
        if self._late is not None:
            self._command, self._late = self._late, None
        self.publish_state()
        self.collector.tick()

    def _command_for_timeout(self, now_ns: int) -> Optional[Command]:
        """Return the command to hold over period k, or None (zero torque) after a timeout."""
        plant = self.settings.plant
        command = self._command
        timeout_ns = plant.command_timeout * 1e9
        # counted from the start of the run at the earliest: a start-up grace
        since = max(self._started_ns, command.received_ns if command else 0)
        stale = timeout_ns > 0 and now_ns - since > timeout_ns
        if stale != self._timed_out:
            self._timeout_changed(stale, command)
        if not stale or plant.timeout_action == 'hold':
            return command
        return BRAKE if plant.timeout_action == 'brake' else None

    def _timeout_changed(self, stale: bool, command: Optional[Command] = None):
        """Realtime: log a command timeout that starts (``stale``) or ends, and publish it."""
        plant = self.settings.plant
        if stale:
            self.counts['command_timeouts'] += 1
            action = TIMEOUT_ACTIONS['zero' if command is None and plant.timeout_action == 'hold'
                                     else plant.timeout_action]
            self.get_logger().warning(f'no valid command for {plant.command_timeout:g} s: '
                                      f'{action}')
        else:
            self.get_logger().info('commands are back')
        self._timed_out = stale
        self.publish_diagnostics()               # at once, not at the next period

    # -- lockstep ------------------------------------------------------------

    def on_stall_check(self):
        """Lockstep: without an answer for command_timeout, report it and send the state again."""
        if self.finished or self._stalled_since is None:
            return
        timeout = self.settings.plant.command_timeout
        if time.monotonic() - self._stalled_since < timeout:
            return
        if not self._timed_out:
            self.counts['command_timeouts'] += 1
            self.get_logger().error(f'no command answered the state of t = '
                                    f'{self.stamp * 1e-9:.3f} s for {timeout:g} s: sending it '
                                    'again until one does')
            self._timed_out = True
            self.publish_diagnostics()
        self.counts['states_resent'] += 1
        self._stalled_since = time.monotonic()
        self.publish_state()

    # -- commands ---------------------------------------------------------------

    def on_command(self, msg: Float64MultiArray):
        """Take a command: match it to the state it answers, then use it as the mode says."""
        with self._lock:
            self._take_command(msg)

    def _take_command(self, msg: Float64MultiArray):
        now = time.monotonic_ns()
        try:
            tau, answers = command_array(msg, len(self.config.joint_names))
        except ValueError as exc:
            self._refuse('commands_rejected', f'rejected command: {exc}')
            return
        self.counts['commands_received'] += 1
        lockstep = self.settings.plant.mode == 'lockstep'
        if answers is None:
            if lockstep:
                self._refuse('commands_unmatched', 'dropped a command that names no state '
                             '(lockstep needs the stamp it answers)')
                return
        elif answers > self.stamp or answers % self.config.period_ns:
            self._refuse('commands_unmatched', f'dropped a command answering t = '
                         f'{answers * 1e-9:.6f} s, not a state this plant published')
            return
        elif answers <= self._answered:
            self._refuse('commands_stale', 'dropped a command answering an older state '
                         '(a duplicate or a late answer)', warn=False)
            return
        else:
            self._answered = answers
        command = Command(tau, answers, now)
        if answers in self._sent:
            self.latency.add(now - self._sent[answers])
        if lockstep:
            if self.started and not self.finished and answers == self.stamp:
                self._command = command
                self._step_lockstep(command)
            return
        if self.started and answers in (0, None) and not self._first_answer.is_set():
            # the handshake: the answer to state 0 (or a command that names no state, from a
            # controller that does not) starts the clock, and acts in period 0
            self._command = command
            self._start_clock(command, now)
            return
        on_time = self._published_ns is not None and \
            now - self._published_ns <= self.config.deadline_ns
        if on_time or self._published_ns is None:
            self._command = command
            if self._timed_out:                  # it may act in its period: no tick asks
                self._timeout_changed(False)
            if self.config.deadline_ns > 0 and answers == self.stamp and not self._integrated \
                    and self.started and not self.finished:
                self.integrate(command)
        else:
            self.counts['commands_late'] += 1
            self._late = command

    def _step_lockstep(self, command: Command):
        if self._timed_out:
            self._timed_out = False
            self.get_logger().info(f'a command answered t = {self.stamp * 1e-9:.3f} s: '
                                   'running again')
            self.publish_diagnostics()           # the ERROR of the stall ends now, not later
        if not self.integrate(command):
            return
        if self._monitor_behind(MONITOR_LEAD):
            self.counts['monitor_waits'] += 1
            self._held_since = time.monotonic()
            self._stalled_since = None           # nobody is to answer a state not yet sent
            return
        self._stalled_since = time.monotonic()
        self.publish_state()
        self.collector.tick()

    def _monitor_behind(self, lead: int) -> bool:
        """Return whether a monitor that reports progress is more than ``lead`` states behind."""
        if self._monitor_stamp is None or \
                time.monotonic() - self._monitor_seen > MONITOR_PATIENCE:
            return False
        return self.stamp - self._monitor_stamp > lead * self.config.period_ns

    def on_monitor_progress(self, msg: Header):
        """Note the newest state the monitor has received; send a held state once it caught up."""
        stamp = stamp_ns(msg.stamp)
        with self._lock:
            if self._monitor_stamp is None or stamp > self._monitor_stamp:
                self._monitor_stamp, self._monitor_seen = stamp, time.monotonic()
            if self._held_since is not None and not self._monitor_behind(MONITOR_LEAD // 2):
                self._release()

    def on_monitor_check(self):
        """Stop waiting for a monitor that has made no progress for MONITOR_PATIENCE."""
        with self._lock:
            if self._held_since is None or self.finished:
                return
            if time.monotonic() - max(self._held_since, self._monitor_seen) > MONITOR_PATIENCE:
                behind = self.k - self._monitor_stamp // self.config.period_ns
                self._refuse('monitor_waits_abandoned', f'the monitor made no progress for '
                             f'{MONITOR_PATIENCE:g} s, {behind} states behind: not waiting '
                             'for it')
                self._monitor_stamp = None
                self._release()

    def _release(self):
        self._held_since = None
        self._stalled_since = time.monotonic()
        self.publish_state()
        self.collector.tick()

    def _refuse(self, counter: str, problem: str, warn: bool = True):
        self.counts[counter] += 1
        self.last_problem = problem
        if warn:
            self.get_logger().warning(problem, throttle_duration_sec=1.0)

    def on_controller_settings(self, msg: String):
        """Note the delay the controller's stability check assumes."""
        try:
            self.controller_delay = int(json.loads(msg.data)['settings']['delay'])
        except (ValueError, KeyError, TypeError, AttributeError):
            self.controller_delay = None

    def stop(self):
        """Stop stepping: no state is published after this; announce it."""
        with self._lock:
            announce = not self.finished
            self.finished = True
        if self._loop is not None:
            self._loop.join(timeout=1.0)
        if announce:
            self.publish_diagnostics()

    # -- status ---------------------------------------------------------------

    @property
    def stalled(self) -> bool:
        """Return whether lockstep waits, past command_timeout, for an answer."""
        return self.settings.plant.mode == 'lockstep' and self._timed_out and not self.diverged

    @property
    def delay_beyond_assumed(self) -> Optional[bool]:
        """Return whether commands acted later than the controller's stability check assumes."""
        if self.controller_delay is None or not self.delays:
            return None
        return max(self.delays) > self.controller_delay

    def status(self):
        """Return the plant's level, message and counts."""
        max_delay = max(self.delays, default=None)
        if self.diverged:
            level, message = 'ERROR', 'integration diverged: stopped'
        elif self.stalled:
            level, message = 'ERROR', f'no command for the state of t = {self.stamp * 1e-9:.3f} s'
        elif self._timed_out:
            level, message = 'WARN', 'command timeout'
        elif self.finished:
            level, message = 'OK', 'finished' if self.statistics()['finished'] else 'stopped'
        elif self.command_publishers > 1:
            level, message = 'WARN', f'{self.command_publishers} command publishers'
        elif self.delay_beyond_assumed:
            level, message = 'WARN', (f'commands acted up to {max_delay} period(s) late; the '
                                      f'controller assumes {self.controller_delay}')
        elif self.last_problem:
            level, message = 'WARN', self.last_problem
        else:
            level, message = 'OK', 'running' if self.started else 'waiting for readers'
        values = dict(self.statistics(), t=self.k * self.config.period)
        return level, message, {k: v for k, v in values.items()
                                if k != 'latency_ms_p99_per_minute'}

    def publish_diagnostics(self):
        """Count the command publishers, then publish the status."""
        self.command_publishers = self._command_publishers()
        return super().publish_diagnostics()

    def statistics(self) -> dict:
        """Return counts and timings for the summary and the benchmark."""
        wall = (self._published_ns - self._started_ns) * 1e-9 if self._started_ns else 0.0
        n_steps = self.config.n_steps
        out = {'states_published': self.k + 1 if self._started_ns is not None else 0,
               'diverged': self.diverged,
               'finished': n_steps is not None and self.k >= n_steps,   # the whole duration
               'wall_time_s': wall, 'steps_per_s': self.k / wall if wall > 0 else None}
        out.update(self.counts)
        out.update({'delay_periods': {str(k): v for k, v in sorted(self.delays.items())},
                    'controller_delay': self.controller_delay,
                    'delay_beyond_assumed': self.delay_beyond_assumed,
                    'first_missed_at': None if self.first_missed_at is None
                    else self.first_missed_at * 1e-9,
                    'command_publishers': self.command_publishers,
                    'monitor_progress': None if self._monitor_stamp is None
                    else self._monitor_stamp * 1e-9})
        out.update(self.latency.summary('latency'))
        out.update(self.lateness.summary('tick_lateness'))
        out['latency_ms_p99_per_minute'] = [self.latency.percentile(99, w)
                                            for w in range(len(self.latency.windows))]
        out.update(self.scheduling)
        return out


def main(args=None) -> int:
    """Run the plant until stopped or until ``duration`` of simulation time has passed."""
    nodes = []

    def report(built):
        nodes.extend(built)
        plant = built[0]
        if plant.stalled:
            plant.get_logger().error(f'the run did not finish: stopped at t = '
                                     f'{plant.stamp * 1e-9:.3f} s, waiting for a command')
        print(json.dumps({'plant': plant.statistics()}), flush=True)

    code = run('plant', [PlantNode], args, until=lambda built: built[0].finished, linger=0.5,
               after=report, description=__doc__, nodes=['plant'])
    if code == 0 and nodes and (nodes[0].diverged or nodes[0].stalled):
        return 1
    return code


if __name__ == '__main__':
    raise SystemExit(main())
