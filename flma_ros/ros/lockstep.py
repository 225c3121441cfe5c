"""
The lockstep side of the plant: answers awaited, states resent, a monitor that falls behind.

``LockstepPlant`` is a mixin of ``flma_ros.ros.nodes.plant.PlantNode`` (it
uses the node's state: ``k``, ``stamp``, ``settings``, ``integrate``,
``publish_state``, ``counts``, and ``monitor_gate``: the monitor's progress
and the rule of its lead, ``flma_ros.loop.cycle.MonitorGate``, as in
control_node). Lockstep publishes state k, waits for the command that answers
it, integrates period k, publishes state k + 1. Without
an answer for ``command_timeout`` it warns and sends state k again until one
comes (an ERROR once that lasts ``STALL_ERROR`` timeouts). While a monitor
reports the states it has received on /flma/monitor_progress, the plant
holds the next state when it is more than ``MONITOR_LEAD`` states ahead (half
the loop's history depth, so that the monitor's reader never loses one) and
goes on when the monitor has caught up half of that, or after
``MONITOR_PATIENCE`` seconds without progress (WARN, counted: a monitor that
died is not waited for). Before the plant has heard a monitor's progress
(discovery), the monitor's reader history is the only buffer.
"""

import time

from flma_ros.ros.messages import stamp_ns
from flma_ros.ros.qos import CONTROL_INPUT_QOS, LOOP_DEPTH
from flma_ros.ros.topics import MONITOR_PROGRESS
from std_msgs.msg import Header

#: lockstep: states the plant may run ahead of the newest state the monitor received
MONITOR_LEAD = LOOP_DEPTH // 2
#: lockstep: seconds without the monitor's progress before the plant stops waiting for it;
#: longer than Fast DDS's heartbeat period (3 s), after which a reader that lost a
#: datagram over UDP asks for it again
MONITOR_PATIENCE = 5.0
#: lockstep: a stall is an ERROR once it lasts this many command timeouts (a resend that
#: the loop recovers from, a lost datagram repaired late, is a WARN)
STALL_ERROR = 10


class LockstepPlant:
    """The plant's lockstep behaviour (a mixin of the plant node)."""

    def start_lockstep(self):
        """Start lockstep after state 0: the monitor's progress, the stall checks."""
        self.get_logger().info('running: lockstep from state 0')
        self.create_subscription(Header, MONITOR_PROGRESS, self.on_monitor_progress,
                                 CONTROL_INPUT_QOS)
        self.create_timer(MONITOR_PATIENCE / 10.0, self.on_monitor_check,
                          clock=self.steady_clock)
        if self.settings.plant.command_timeout > 0.0:
            self._stalled_since = time.monotonic()
            self.create_timer(self.settings.plant.command_timeout / 2.0,
                              self.on_stall_check, clock=self.steady_clock)

    def on_stall_check(self):
        """Lockstep: without an answer for command_timeout, say so and send the state again."""
        if self.finished or self._stalled_since is None:
            return
        timeout = self.settings.plant.command_timeout
        now = time.monotonic()
        if now - self._stalled_since < timeout:
            return
        if not self._timed_out:
            self.counts['command_timeouts'] += 1
            self.get_logger().warning(f'no command answered the state of t = '
                                      f'{self.stamp * 1e-9:.3f} s for {timeout:g} s: sending it '
                                      'again until one does')
            self._timed_out, self._stall_reported = True, now + (STALL_ERROR - 1) * timeout
            self.publish_diagnostics()
        elif self._stall_reported is not None and now >= self._stall_reported:
            self.get_logger().error(f'no command for the state of t = {self.stamp * 1e-9:.3f} s '
                                    f'for {STALL_ERROR * timeout:g} s: is the controller running?')
            self._stall_reported = None
            self.publish_diagnostics()
        self.counts['states_resent'] += 1
        self._stalled_since = now
        self.publish_state()

    @property
    def stall_is_error(self) -> bool:
        """Return whether lockstep has waited STALL_ERROR command timeouts for an answer."""
        return self._timed_out and self._stall_reported is None

    def _step_lockstep(self):
        if self._timed_out:
            self._timed_out, self._stall_reported = False, None
            self.get_logger().info(f'a command answered t = {self.stamp * 1e-9:.3f} s: '
                                   'running again')
            self.publish_diagnostics()           # the WARN of the stall ends now, not later
        if not self.integrate():
            return
        if self.monitor_gate.ahead(self._state_k_stamp, MONITOR_LEAD) and \
                self.monitor_gate.silent(time.monotonic()):
            # on a loaded machine the plant can take longer than MONITOR_PATIENCE to get that
            # far ahead of a monitor that died: given up at once, as when a hold runs out
            self._abandon_the_monitor()
        elif self.monitor_gate.behind(self._state_k_stamp, MONITOR_LEAD, time.monotonic()):
            self.counts['monitor_waits'] += 1
            self._held_since = time.monotonic()
            self._stalled_since = None           # nobody is to answer a state not yet sent
            return
        self._stalled_since = time.monotonic()
        self.publish_state()
        self.collector.tick()

    @property
    def _state_k_stamp(self) -> int:
        """Return the stamp [ns] of state k, the one the monitor's lead is measured to."""
        return self.k * self.config.period_ns

    def on_monitor_progress(self, msg: Header):
        """Note the newest state the monitor has received; send a held state once it caught up."""
        with self._lock:
            self.monitor_gate.progress(stamp_ns(msg.stamp))
            if self._held_since is not None and not self.monitor_gate.behind(
                    self._state_k_stamp, MONITOR_LEAD // 2, time.monotonic()):
                self._release()

    def on_monitor_check(self):
        """Stop waiting for a monitor that has made no progress for MONITOR_PATIENCE."""
        with self._lock:
            if self._held_since is None or self.finished:
                return
            if time.monotonic() - max(self._held_since, self.monitor_gate.seen) > \
                    MONITOR_PATIENCE:
                self._abandon_the_monitor()
                self._release()

    def _abandon_the_monitor(self):
        behind = self.k - self.monitor_gate.stamp // self.config.period_ns
        self._refuse('monitor_waits_abandoned', f'the monitor made no progress for '
                     f'{MONITOR_PATIENCE:g} s, {behind} states behind: not waiting for it')
        self.monitor_gate.stamp = None

    def _release(self):
        self._held_since = None
        self._stalled_since = time.monotonic()
        self.publish_state()
        self.collector.tick()
