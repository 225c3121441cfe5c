"""
``plant``: integrates the arm and publishes its state, standing in for a ros2_control arm.

Publishes /joint_states (position, velocity, effort = the torque applied over
the period that ended at the stamp; stamp = simulation time) and /clock;
subscribes /effort_controller/commands (std_msgs/Float64MultiArray, one
torque per joint in joint order, as JointGroupEffortController takes them;
the flma_ros controller also names, in the layout's label, the state each
command answers and, when it predicted, the period it is meant for).

``mode: realtime`` runs one cycle per period on its own thread, on a
``flma_ros.loop.timing.Ticker``: tick k is due at start + k T, and a tick
more than a period late slips the schedule (counted) instead of running the
overdue periods back to back, so that the simulated arm never runs faster
than the clock. State k is published on tick k. The commands received go
into a schedule by the period they are meant for (``flma_ros.loop.plant_cycle``):
period k is integrated with the command meant for k that came in time (within
``command_deadline`` of state k's publication, or before it), else with the
newest one meant for an earlier period, but only while that one's residual
delay is within the controller's stability limit (``max_delay_periods`` on
/flma/controller_settings): beyond it the plant brakes for the period,
counted and reported. ``mode: lockstep`` publishes state k, waits for the
command that answers it, then integrates period k with the one meant for k:
deterministic, and as fast as the loop allows; without an answer for
``command_timeout`` it warns and sends state k again, so that a restarted
controller picks the run up where it stopped (ERROR once that lasts
``STALL_ERROR`` timeouts). Lockstep also waits for a monitor that falls
behind: while a monitor reports the states it has received on
/flma/monitor_progress, the plant holds the next state when it is more than
``MONITOR_LEAD`` states ahead and goes on when the monitor has caught up half
of that, or after ``MONITOR_PATIENCE`` seconds without progress (WARN,
counted). Commands answering an older state, duplicates and (in lockstep)
commands that name no state are dropped and counted. Both modes start once
/joint_states has ``wait_for_subscribers`` readers and a command publisher
of the right type exists, plus ``start_delay`` seconds.
"""

import json
import threading
import time
from typing import NamedTuple, Optional

from flma_ros.loop.cycle import MonitorGate
from flma_ros.loop.plant_cycle import PlantCycle
from flma_ros.loop.schedule import BRAKE, COMMAND
from flma_ros.loop.timing import Histogram, Ticker
from flma_ros.params import PlantNodeSettings
from flma_ros.ros.diagnostics import PLANT_STATUS
from flma_ros.ros.lockstep import LockstepPlant, MONITOR_LEAD, MONITOR_PATIENCE
from flma_ros.ros.messages import command_array, to_stamp
from flma_ros.ros.node import FlmaNode
from flma_ros.ros.qos import CLOCK_QOS, LATCHED_QOS, LOOP_DEPTH, LOOP_QOS
from flma_ros.ros.runtime import run
from flma_ros.ros.scheduling import apply_scheduling, CollectorSchedule
from flma_ros.ros.topics import (CLOCK, COMMANDS, CONTROLLER_SETTINGS, FLOAT64_ARRAY_TYPE,
                                 JOINT_STATES)
from flma_ros.sim.setup import plant_setup, PlantSetup
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String


#: seconds a refusal of a too old command keeps the plant's status at WARN
REFUSAL_SHOWN = 1.0
#: a lag p99 that grew is published at once, but not within this many seconds of the last
LAG_REPORT_GAP = 0.02

#: what the timeout actions do, for the log line
TIMEOUT_ACTIONS = {'zero': 'applying zero torque', 'hold': 'holding the last command',
                   'brake': 'braking: the joints stop and hold their position'}


class PlantConfig(NamedTuple):
    """What the plant integrates (``flma_ros.sim.setup``), and its timing in nanoseconds."""

    run: PlantSetup
    period_ns: int
    deadline_ns: int

    def __getattr__(self, name):
        """Return a field of the run (``config.engine``, ``config.period``, ...)."""
        return getattr(self.run, name)


class PlantNode(LockstepPlant, FlmaNode):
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
        self.applied = np.zeros(len(self.config.joint_names))   # torque over the last period
        self.k = 0                       # next period to integrate (= last state published,
        self.finished = False            # until period k is integrated)
        self.diverged = False
        self.started = False
        self.counts = dict.fromkeys(('commands_received', 'commands_rejected', 'commands_stale',
                                     'commands_unmatched', 'commands_late', 'command_timeouts',
                                     'states_resent', 'monitor_waits',
                                     'monitor_waits_abandoned'), 0)
        self.cycle = PlantCycle(self.settings.loop.rate, 0 if self.config.deadline_ns else 1,
                                lead=LOOP_DEPTH)
        self.controller_delay = None     # periods the controller's stability check assumes
        self.command_publishers = 0
        self.last_problem = ''
        self.timeout_ended_by = None     # stamp [ns] answered by the command that ended one
        self.latency = Histogram(60.0)   # state publication -> its command's arrival
        self.lateness = Histogram()      # tick due time -> tick callback
        self.ticker = Ticker(self.config.period_ns)
        self._sim_time = self.get_parameter('use_sim_time').value
        self._last_valid_ns = None       # monotonic arrival of the newest valid command
        self._refused_at = None          # monotonic time of the newest refusal
        self._diagnostics_ns = 0         # monotonic time of the newest /diagnostics
        self._integrated = False         # period k - 1 has been integrated, state k not sent
        self._timed_out = False
        self._stalled_since = None       # lockstep: monotonic time of the unanswered state
        self._stall_reported = None      # lockstep: the stall is an ERROR since then
        # lockstep: the monitor's progress and the rule of its lead, shared with control_node's
        # cycle; holding, releasing and giving up are event-driven here (ros.lockstep)
        self.monitor_gate = MonitorGate(MONITOR_LEAD, MONITOR_PATIENCE, self.config.period_ns)
        self._held_since = None          # lockstep: the next state waits for the monitor
        self._published_ns = None
        self._sent = {}                   # stamp -> monotonic publication time, the latest ones
        self._started_ns = None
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
        self.get_logger().info(self._start_line())
        if self.config.warning:
            self.get_logger().warning(self.config.warning)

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

    def _start_line(self) -> str:
        plant, cfg = self.settings.plant, self.config
        names = cfg.joint_names
        length = f'{plant.duration:g} s' if plant.duration > 0 else 'until stopped'
        return (f'{plant.mode} at {self.settings.loop.rate:g} Hz, {len(names)} joints '
                f'({names[0]}..{names[-1]}), engine {plant.engine}, {length}; starts once '
                f'/joint_states has {self.wait_for} reader(s) and a command publisher exists')

    @property
    def published(self) -> int:
        """Return the index of the newest state published."""
        return self.k - 1 if self._integrated else self.k

    @property
    def stamp(self) -> int:
        """Return the stamp [ns] of the newest state published."""
        return self.published * self.config.period_ns

    # -- state output ---------------------------------------------------

    def publish_state(self):
        """Publish state k on /joint_states and the simulation time on /clock."""
        msg = self.msg
        self._integrated = False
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
        n_steps = self.config.n_steps
        if n_steps is not None and self.k >= n_steps:
            self.finished = True
            self.publish_diagnostics()           # announce the end: readers go quiet, not alarmed

    def integrate(self, now_ns: Optional[int] = None) -> bool:
        """
        Integrate period k with what the cycle decides; False if it diverged.

        ``now_ns`` (realtime): the command timeout is checked at that time.
        """
        cfg, settings = self.config, self.settings
        timeout = self._timeout_action(now_ns) if now_ns is not None else None
        decision = self.cycle.choose(self.k, timeout)
        if decision.refused:
            self._refused(decision.residual)
        if decision.action == BRAKE:              # the joints stop and hold where they are
            self.qd = np.zeros_like(self.qd)
            self.applied = np.zeros_like(self.q)
            cfg.engine.reset(self.q, self.qd)
            self.k += 1
            self._integrated = True
            return True
        tau = decision.tau if decision.action == COMMAND else np.zeros_like(self.q)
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

    def _refused(self, residual: int):
        self._refused_at = time.monotonic()
        self.get_logger().warning(
            f'braking at t = {self.k * self.config.period:.3f} s: the newest command is '
            f'{residual} periods old, the controller tolerates {self.cycle.limit}',
            throttle_duration_sec=1.0)

    # -- start --------------------------------------------------------------

    def _command_publishers(self) -> int:
        return sum(1 for info in self.get_publishers_info_by_topic(COMMANDS)
                   if info.topic_type == FLOAT64_ARRAY_TYPE)

    def _try_start(self):
        ready = self.state_pub.get_subscription_count() >= self.wait_for \
            and self._command_publishers() >= 1
        # let the rest of the graph (controller -> monitor) match before state 0
        if not self.ready_for(ready, self.settings.plant.start_delay):
            return
        self._start_timer.cancel()
        self.started = True
        with self._lock:
            self.publish_state()
        self._started_ns = self._published_ns
        if self.settings.plant.mode == 'realtime':
            with self._lock:
                if self.cycle.schedule.newest_answered is not None or len(self.cycle.schedule):
                    self._start_clock(time.monotonic_ns())    # a controller that commanded first
            self._loop = threading.Thread(target=self._run_realtime, name='plant_cycle',
                                          daemon=True)
            self._loop.start()
        else:
            self.start_lockstep()

    # -- realtime -----------------------------------------------------------

    def _run_realtime(self):
        """
        Realtime: one cycle per period on this thread, on the ticker.

        The clock starts when the controller answers state 0 (a handshake:
        state 0 goes out again every command_timeout / 2 until an answer
        comes, since the first commands of a controller can leave before DDS
        has matched it with the plant), or after max(1 s, 2 command_timeout)
        without one.
        """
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
        self.get_logger().info('running: the controller answered state 0, the clock started'
                               if self._first_answer.is_set() else
                               'running without a controller (no answer to state 0)')
        self.ticker.start(self._clock_start_ns)
        while not self.finished:
            late = self.ticker.wait()
            with self._lock:
                if self.finished:
                    return
                self.lateness.add(late)
                self._tick()

    def _start_clock(self, now_ns: int):
        """
        Start the realtime clock on the first command.

        It acts in period 0, or in period 1 with command_deadline 0 (one period
        late throughout).
        """
        if self.config.deadline_ns > 0 and self.cycle.has_own(0):
            self.integrate()
        self._clock_start_ns = now_ns
        self._first_answer.set()

    def _tick(self):
        """Finish period k (late: as the cycle decides), publish state k + 1."""
        now = time.monotonic_ns()
        if not self._integrated and not self.integrate(now):
            return
        self.publish_state()
        if self.cycle.has_own(self.k) and not self.finished:
            self.integrate(now)                  # its command is here already (predicted)
        self.collector.tick()

    def _timeout_action(self, now_ns: int) -> Optional[str]:
        """Return the timeout action while no valid command came for command_timeout."""
        plant = self.settings.plant
        timeout_ns = plant.command_timeout * 1e9
        # counted from the start of the run at the earliest: a start-up grace
        since = max(self._started_ns, self._last_valid_ns or 0)
        stale = timeout_ns > 0 and now_ns - since > timeout_ns
        if stale != self._timed_out:
            self._timeout_changed(stale)
        return plant.timeout_action if stale else None

    def _timeout_changed(self, stale: bool, answers: Optional[int] = None):
        """Realtime: log a command timeout that starts (``stale``) or ends, and publish it."""
        plant = self.settings.plant
        if stale:
            self.counts['command_timeouts'] += 1
            self.get_logger().warning(f'no valid command for {plant.command_timeout:g} s: '
                                      f'{TIMEOUT_ACTIONS[plant.timeout_action]}')
        else:
            self.timeout_ended_by = answers
            self.get_logger().info('commands are back')
        self._timed_out = stale
        self.publish_diagnostics()               # at once, not at the next period

    # -- commands ---------------------------------------------------------------

    def on_command(self, msg: Float64MultiArray):
        """Take a command: schedule it by the period it is meant for, then act as the mode says."""
        with self._lock:
            self._take_command(msg)

    def _take_command(self, msg: Float64MultiArray):
        now = time.monotonic_ns()
        try:
            tau, answers, acts = command_array(msg, len(self.config.joint_names))
        except ValueError as exc:
            self._refuse('commands_rejected', f'rejected command: {exc}')
            return
        self.counts['commands_received'] += 1
        lockstep = self.settings.plant.mode == 'lockstep'
        period = self.config.period_ns
        if answers is None and lockstep:
            self._refuse('commands_unmatched', 'dropped a command that names no state '
                         '(lockstep needs the stamp it answers)')
            return
        if answers is not None and (answers > self.stamp or answers % period) \
                or acts is not None and (acts % period or answers is not None and acts < answers):
            self._refuse('commands_unmatched', f'dropped a command answering t = '
                         f'{(answers or 0) * 1e-9:.6f} s for t = {(acts or 0) * 1e-9:.6f} s, '
                         'not a state this plant published and a period after it')
            return
        handshake = not lockstep and self.started and not self._first_answer.is_set()
        first = self._first_period(now, lockstep, handshake)
        problem = self.cycle.receive(tau, None if answers is None else answers // period,
                                     None if acts is None else acts // period, first)
        if problem:
            self._refuse('commands_stale' if problem == 'stale' else 'commands_unmatched',
                         f'dropped a command ({problem}: answering an older state, a duplicate '
                         'or a late answer)' if problem == 'stale' else
                         'dropped a command meant for a period too far ahead', warn=False)
            return
        self._last_valid_ns = now
        if self.cycle.lag_grew() and now - self._diagnostics_ns > LAG_REPORT_GAP * 1e9:
            self.publish_diagnostics()           # the controller predicts over the new lag
        if answers in self._sent:
            self.latency.add(now - self._sent[answers])
        if acts is not None and acts // period < first:
            self.counts['commands_late'] += 1
        if lockstep:
            if self.started and not self.finished and answers == self.stamp \
                    and not self._integrated:
                self._step_lockstep()
            return
        if self._timed_out:                      # it may act in its period: no tick asks
            self._timeout_changed(False, answers)
        if handshake and answers in (0, None):
            # the handshake: the answer to state 0 (or a command that names no state, from a
            # controller that does not) starts the clock, and acts in period 0
            self._start_clock(now)
        elif self.started and not self.finished and not self._integrated \
                and self._first_answer.is_set() and self.cycle.has_own(self.k) \
                and first == self.k:
            self.integrate()                     # in time: its period ends on the next tick

    def _first_period(self, now_ns: int, lockstep: bool, handshake: bool) -> int:
        """Return the first period a command arriving now can act in."""
        if lockstep or not self.started:
            return self.k
        if handshake:                            # state 0's publication counts from the answer
            return 0 if self.config.deadline_ns > 0 else 1
        if self._integrated:                     # period k is next and has not begun
            return self.k
        return self.k if now_ns - self._published_ns <= self.config.deadline_ns else self.k + 1

    def _refuse(self, counter: str, problem: str, warn: bool = True):
        self.counts[counter] += 1
        self.last_problem = problem
        if warn:
            self.get_logger().warning(problem, throttle_duration_sec=1.0)

    def on_controller_settings(self, msg: String):
        """Note the delay the controller assumes and the largest it tolerates."""
        try:
            settings = json.loads(msg.data)
            self.controller_delay = int(settings['settings']['delay'])
            limit = settings.get('max_delay_periods')
            limit = None if limit is None else int(limit)
        except (ValueError, KeyError, TypeError, AttributeError):
            self.controller_delay, limit = None, None
        with self._lock:
            self.cycle.limit = limit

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
        residuals = self.cycle.periods.residual_delays
        if self.controller_delay is None or not residuals:
            return None
        return max(residuals) > self.controller_delay

    def status(self):
        """Return the plant's level, message and counts."""
        refusing = self._refused_at is not None and \
            time.monotonic() - self._refused_at < REFUSAL_SHOWN
        if self.diverged:
            level, message = 'ERROR', 'integration diverged: stopped'
        elif self.stalled:
            message = f'no command for the state of t = {self.stamp * 1e-9:.3f} s'
            level = 'ERROR' if self.stall_is_error else 'WARN'
            message += '' if self.stall_is_error else ': sent again'
        elif self._timed_out:
            level, message = 'WARN', 'command timeout'
        elif self.finished:
            level, message = 'OK', 'finished' if self.statistics()['finished'] else 'stopped'
        elif refusing:
            level, message = 'WARN', (f'braking: commands {self.cycle.last_refused[1]} periods '
                                      f'old, the controller tolerates {self.cycle.limit}')
        elif self.command_publishers > 1:
            level, message = 'WARN', f'{self.command_publishers} command publishers'
        elif self.delay_beyond_assumed:
            level, message = 'WARN', (f'commands acted up to '
                                      f'{max(self.cycle.periods.residual_delays)} period(s) '
                                      f'late; the controller assumes {self.controller_delay}')
        elif self.last_problem:
            level, message = 'WARN', self.last_problem
        else:
            level, message = 'OK', 'running' if self.started else 'waiting for readers'
        values = dict(self.statistics(), t=self.published * self.config.period)
        return level, message, {k: v for k, v in values.items()
                                if k != 'latency_ms_p99_per_minute'}

    def diagnostics_stamp(self):
        """Return the simulation time of the newest state with use_sim_time, else now."""
        if self._sim_time:
            return to_stamp(self.stamp)
        return super().diagnostics_stamp()

    def publish_diagnostics(self):
        """Count the command publishers, then publish the status."""
        self.command_publishers = self._command_publishers()
        self._diagnostics_ns = time.monotonic_ns()
        return super().publish_diagnostics()

    def statistics(self) -> dict:
        """Return counts and timings for the summary and the benchmark."""
        wall = (self._published_ns - self._started_ns) * 1e-9 if self._started_ns else 0.0
        n_steps = self.config.n_steps
        steps = self.published
        first_late = self.cycle.first_late
        out = {'states_published': steps + 1 if self._started_ns is not None else 0,
               'diverged': self.diverged,
               'finished': n_steps is not None and steps >= n_steps,   # the whole duration
               'wall_time_s': wall, 'steps_per_s': steps / wall if wall > 0 else None}
        out.update(self.counts)
        out.update(self.cycle.statistics())
        out.update({'missed_deadlines': self.cycle.late_periods,
                    'controller_delay': self.controller_delay,
                    'delay_beyond_assumed': self.delay_beyond_assumed,
                    'first_missed_at': None if first_late is None
                    else first_late * self.config.period,
                    'ticks_slipped': self.ticker.slips, 'slipped_s': self.ticker.slipped_ns * 1e-9,
                    'timeout_ended_by': None if self.timeout_ended_by is None
                    else self.timeout_ended_by * 1e-9,
                    'command_publishers': self.command_publishers,
                    'monitor_progress': None if self.monitor_gate.stamp is None
                    else self.monitor_gate.stamp * 1e-9})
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
