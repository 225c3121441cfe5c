"""
``control_node``: the arm and its controller in one read-update-write cycle (ros2_control's way).

The plant's engine (``engine: model | mujoco``, behind the hardware interface
of ``flma_ros.loop.hardware``) and the controller (``controller.*``) run in
one cycle per period (``flma_ros.loop.cycle``) on the main thread of a
process of its own (``flma_ros.loop.runner``: no other thread of Python
competes for its interpreter), at SCHED_FIFO ``realtime_priority``: cycle k
reads state k, computes its command and writes it, so that the command acts
over period k, with no message in between. This node takes each period's
record from a fixed ring in the memory it shares with that process and
publishes /joint_states (as the plant), /effort_controller/commands
(as the controller, labelled with the state answered), /flma/reference and,
while someone listens, /clock; a publisher that falls behind drops the oldest
records (counted) and never holds the cycle. /flma/controller_settings is
latched as the controller publishes it; /diagnostics carries the status of
both parts (``flma_ros/plant``: cycles, slips, cycles over budget, cycle
time, states published and dropped; ``flma_ros/controller``).

``mode: realtime`` runs one cycle per tick of the wall clock (late ticks
slip, never catch up); ``mode: lockstep`` runs the cycles back to back,
waiting for the publisher when the ring is full and, as the lockstep plant
does, for a monitor more than 500 states behind. Both start once
/joint_states has ``wait_for_subscribers`` readers, plus ``start_delay``,
and end after ``duration`` (0: at SIGINT or SIGTERM), announcing the end on
/diagnostics as the plant does. A run that diverges stops, reports ERROR and
exits with code 1. The command_* and watchdog_* parameters have nothing to act on here.
"""

import json
import os
import time

from flma_ros.arm import arm_description
from flma_ros.loop.runner import CycleProcess, ENDED, FAILED, READY, Setup
from flma_ros.loop.setup import control_setup, ControlSetup
from flma_ros.params import ControlNodeSettings
from flma_ros.ros.diagnostics import PLANT_STATUS
from flma_ros.ros.lockstep import MONITOR_LEAD, MONITOR_PATIENCE
from flma_ros.ros.messages import stamp_ns
from flma_ros.ros.node import ConfigurationError, FlmaNode
from flma_ros.ros.qos import CONTROL_INPUT_QOS, LATCHED_QOS
from flma_ros.ros.record_publisher import RecordPublisher
from flma_ros.ros.runtime import run
from flma_ros.ros.scheduling import apply_scheduling
from flma_ros.ros.topics import CONTROLLER_SETTINGS, JOINT_STATES, MONITOR_PROGRESS
from std_msgs.msg import Header, String

#: records the ring holds: 4 s at 1 kHz
RECORDS = 4096
#: a counter that grew less than this long ago [s] keeps its WARN on /diagnostics
RECENT = 1.0
CONTROLLER_STATUS = 'flma_ros/controller'


class ControlNode(FlmaNode):
    """The plant and the controller in one cycle, in a process of its own."""

    NODE = 'control_node'
    STATUS_NAME = PLANT_STATUS

    def __init__(self, **kwargs):
        self.process = None
        self.settings_pub = None
        self._published_description = None
        super().__init__(**kwargs)
        plant = self.config.plant
        self.wait_for = self.settings.plant.wait_for_subscribers
        self.period = plant.period
        try:
            self.process = CycleProcess(Setup(self.settings, RECORDS, len(plant.joint_names),
                                              MONITOR_LEAD, MONITOR_PATIENCE))
        except OSError as err:
            raise ConfigurationError(f'cannot start the cycle: {err}') from err
        self.output = RecordPublisher(self, self.process.records, self.process.wait,
                                      lambda: self.process.ended, plant.joint_names,
                                      plant.locked_joint_names, plant.locked_positions)
        self.settings_pub = self.create_publisher(String, CONTROLLER_SETTINGS, LATCHED_QOS)
        self.publish_settings()
        self.create_subscription(Header, MONITOR_PROGRESS, self.on_monitor_progress,
                                 CONTROL_INPUT_QOS)
        # the cycle's process takes the priority; this one, the CPUs only
        self.scheduling = apply_scheduling(self, self.settings.scheduling.replace(
            realtime_priority=0))
        self.started = False
        self.failed = False
        self._announced = False
        self._changes = {}                  # counter -> (value, monotonic time it last grew)
        self.start_diagnostics(self.settings.status.diagnostics_period)
        self._start_timer = self.create_timer(0.01, self._try_start, clock=self.steady_clock)
        self.get_logger().info(f'{self._describe()}; waiting for {self.wait_for} reader(s) of '
                               f'{JOINT_STATES}')
        law = self.settings.controller
        if self.config.plant.warning and (law.model_damping or law.model_friction):
            self.get_logger().warning(self.config.plant.warning)

    def build(self, settings: ControlNodeSettings) -> ControlSetup:
        """
        Return the plant's and the controller's parts (rebuilding only what changed).

        The node builds them to check the settings and to publish what the
        controller runs; the cycle's process builds its own from the same settings.
        """
        return control_setup(settings, getattr(self, 'config', None))

    def apply(self, config: ControlSetup) -> None:
        """Run the new settings from a coming cycle on, and publish what the controller runs."""
        if self.process is not None:
            self.process.switch(config.settings)
        if self.settings_pub is not None:
            self.publish_settings()

    def publish_settings(self) -> None:
        """Publish what the controller runs on /flma/controller_settings (latched), if new."""
        description = json.dumps(self.config.control.description)
        if description != self._published_description:
            self.settings_pub.publish(String(data=description))
            self._published_description = description

    def _describe(self) -> str:
        settings, law = self.settings, self.settings.controller
        arm = arm_description(settings.robot)
        return (f'{settings.plant.mode} at {settings.loop.rate:g} Hz, arm {arm.name or "?"} '
                f'({arm.n_joints} joints), {law.method} eps {law.eps:g}, engine '
                f'{settings.plant.engine}')

    # -- start and stop ------------------------------------------------------------------

    def _try_start(self):
        state = self.process.state
        if state in (ENDED, FAILED):            # before the start: it failed
            self._start_timer.cancel()
            self.failed = True
            self.get_logger().error(self.process.problem or 'the cycle ended before its start')
            return
        ready = state == READY and \
            self.output.state_pub.get_subscription_count() >= self.wait_for
        if not self.ready_for(ready, self.settings.plant.start_delay):
            return
        self._start_timer.cancel()
        self.started = True
        self.output.start()
        self.process.start()
        self.get_logger().info(f'running: {self._describe()}')

    @property
    def ended(self) -> bool:
        """Return whether the cycle has ended and its records are published (or it failed)."""
        return self.failed or (self.started and self.process.ended and not self.output.running)

    @property
    def diverged(self) -> bool:
        """Return whether the run stopped because it diverged."""
        return self.process.counters.diverged

    def stop(self):
        """End the cycle after its current period, publish what it recorded, announce the end."""
        self.process.stop()
        self.output.close()
        if not self._announced:
            self._announced = True
            self.publish_diagnostics()

    def on_monitor_progress(self, msg: Header):
        """Note the newest state the monitor has received (lockstep waits for it)."""
        self.process.progress(stamp_ns(msg.stamp))

    def destroy_node(self):
        """Release the cycle's process and memory before the node goes."""
        if self.process is not None:
            self.process.close()
        super().destroy_node()

    # -- status ------------------------------------------------------------------------

    def publish_diagnostics(self):
        """Warn about cycles over budget and dropped records (here, never in the cycle)."""
        process, now = self.process, time.monotonic()
        priority, errno = process.priority
        for counter, value, what in (
                ('over_budget', process.counters.over_budget, 'cycles ended more than a period '
                 'after they were due'),
                ('dropped', process.records.dropped, 'records dropped: the publisher fell '
                 'behind'),
                ('abandoned', process.monitor_waits_abandoned, f'the monitor made no progress '
                 f'for {MONITOR_PATIENCE:g} s: not waiting for it'),
                ('refused', int(errno != 0), f'realtime_priority '
                 f'{self.settings.scheduling.realtime_priority} refused by the operating system '
                 f'({os.strerror(errno) if errno > 0 else "?"}); the cycle runs with the '
                 'default scheduler')):
            old, _ = self._changes.get(counter, (0, None))
            if value > old:
                self._changes[counter] = (value, now)
                self.get_logger().warning(f'{what} ({value} in all)' if counter != 'refused'
                                          else what, throttle_duration_sec=1.0)
        return super().publish_diagnostics()

    def _recent(self, counter: str) -> bool:
        when = self._changes.get(counter, (0, None))[1]
        return when is not None and time.monotonic() - when < RECENT

    def statuses(self):
        """Return the plant part's status, then the controller part's."""
        return [(PLANT_STATUS, *self.status()), (CONTROLLER_STATUS, *self.controller_status())]

    def status(self):
        """Return the plant part's level, message and values (the cycle, the outputs)."""
        counters = self.process.counters
        if counters.diverged or self.failed:
            level, message = 'ERROR', 'integration diverged: stopped' if counters.diverged \
                else f'the cycle failed: {self.process.problem}'
        elif self.ended or self._announced:
            level, message = 'OK', 'finished' if counters.finished else 'stopped'
        elif self._recent('dropped'):
            level, message = 'WARN', f'{self.process.records.dropped} records dropped'
        elif self._recent('over_budget'):
            level, message = 'WARN', f'{counters.over_budget} cycles over budget'
        elif self._recent('abandoned'):
            level, message = 'WARN', 'the monitor made no progress: not waiting for it'
        else:
            level, message = 'OK', 'running' if self.started else 'waiting for readers'
        return level, message, self.statistics()

    def controller_status(self):
        """Return the controller part's level, message and values."""
        law = self.settings.controller
        if self.diverged and 'controller' in self.process.problem:
            level, message = 'ERROR', 'controller produced a non-finite torque'
        elif self.ended or self._announced:
            level, message = 'OK', 'the plant finished its run'
        else:
            level, message = 'OK', 'commanding' if self.started else 'waiting for states'
        return level, message, {'method': law.method, 'eps': law.eps,
                                'commands_published': self.output.published}

    def statistics(self) -> dict:
        """Return the counts and timings of the run, for /diagnostics and the summary."""
        process = self.process
        counters, stamp = process.counters, process.monitor_stamp
        out = {'t': max(counters.cycles - 1, 0) * self.period, 'cycles': counters.cycles,
               'states_published': self.output.published,
               'states_dropped': process.records.dropped, 'finished': counters.finished,
               'diverged': counters.diverged, 'problem': process.problem,
               'slips': counters.slips, 'slipped_ms': counters.slipped_ns / 1e6,
               'over_budget': counters.over_budget}
        out.update(process.cycle_time.summary('cycle_time'))
        out.update(process.lateness.summary('tick_lateness'))
        out.update({'monitor_progress': None if stamp is None else stamp * 1e-9,
                    'monitor_waits': process.monitor_waits,
                    'monitor_waits_abandoned': process.monitor_waits_abandoned,
                    'realtime_priority': process.priority[0],
                    'cpu_affinity': self.scheduling['cpu_affinity']})
        return out


def main(args=None) -> int:
    """Run control_node until ``duration`` has passed or until stopped; 1 if it diverged."""
    nodes = []

    def report(built):
        nodes.extend(built)
        if built[0].diverged:
            built[0].get_logger().error(f'{built[0].process.problem}; stopped')
        print(json.dumps({'control_node': built[0].statistics()}), flush=True)

    code = run('control_node', [ControlNode], args, until=lambda built: built[0].ended,
               linger=0.5, after=report, description=__doc__, nodes=['control_node'])
    return 1 if code == 0 and nodes and (nodes[0].diverged or nodes[0].failed) else code


if __name__ == '__main__':
    raise SystemExit(main())
