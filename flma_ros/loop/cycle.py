"""
The control cycle in one process: read, update, write, once per period (no rclpy).

As ros2_control's controller_manager runs its hardware and controllers,
``ControlCycle.step`` is cycle k: read state k from the ``Hardware``, check
that it is physical, compute the command from it (the reference at t = k T,
the controller's law, the effort limit), write it, so that it acts over
period k (no delay: no message goes anywhere in between), and put the
period's record into the ring (``flma_ros.loop.records``) for another thread
to publish. A run is therefore the offline simulation
(``flma_ros.sim.simulate.simulate`` with ``delay=0``), whatever the timing.

``run_realtime`` ticks with ``flma_ros.loop.timing.Ticker`` (a late tick
slips the schedule, never catches up) and counts the cycles that ended more
than a period after they were due (over budget), with histograms of the
cycle's run time and of its wake-up lateness. ``run_lockstep`` runs the
cycles back to back (deterministic, as fast as they go), holding while the
ring is full (the publisher's back-pressure) and while ``MonitorGate`` says
a monitor fell too far behind (the lockstep plant's rule).

Nothing in a cycle logs, waits or allocates beyond Python's small
temporaries (numpy's intermediate arrays of a few joints); a changed law
(``switch``) is picked up at the start of the next cycle.
"""

import time
from typing import Callable, NamedTuple, Optional

from flma_ros.control.base import Controller
from flma_ros.loop.hardware import Hardware, state_problem
from flma_ros.loop.records import Records
from flma_ros.loop.timing import Histogram, Ticker
import numpy as np


#: the slots of ``CycleCounters.array``
CYCLES, OVER_BUDGET, SLIPS, SLIPPED_NS, FINISHED, DIVERGED = range(6)
N_COUNTERS = 6


class CycleCounters:
    """The cycle's counters, in an int64 array that another process may share."""

    def __init__(self, array: Optional[np.ndarray] = None):
        self.array = np.zeros(N_COUNTERS, dtype=np.int64) if array is None else array

    @property
    def cycles(self) -> int:
        """Return the cycles run (= records written)."""
        return int(self.array[CYCLES])

    @property
    def over_budget(self) -> int:
        """Return the realtime cycles that ended more than a period after they were due."""
        return int(self.array[OVER_BUDGET])

    @property
    def slips(self) -> int:
        """Return how often the realtime schedule slipped (ticks more than a period late)."""
        return int(self.array[SLIPS])

    @property
    def slipped_ns(self) -> int:
        """Return the time the realtime schedule lost to its slips [ns]."""
        return int(self.array[SLIPPED_NS])

    @property
    def finished(self) -> bool:
        """Return whether the last state (``n_steps``) was recorded."""
        return bool(self.array[FINISHED])

    @property
    def diverged(self) -> bool:
        """Return whether the run stopped at an unphysical state or torque."""
        return bool(self.array[DIVERGED])


class CycleLaw(NamedTuple):
    """What the cycle computes and checks, from the settings (swapped whole on a change)."""

    controller: Controller
    reference: object                       # with sample(t) -> ReferenceSample
    effort_limit: Optional[np.ndarray]      # per joint, inf where none; None: no limit
    n_steps: Optional[int]                  # the last state is k = n_steps; None: no end
    max_speed: float                        # [rad/s] beyond it the run has diverged
    max_position: float


class ControlCycle:
    """
    Cycle k: read state k, compute its command, write it, record the period.

    Parameters
    ----------
    hardware : Hardware
        What the cycle reads and writes.
    law : CycleLaw
        What it computes.
    records : Records
        The ring the period's record goes into.
    period_ns : int
        The control period [ns].
    counters : CycleCounters, optional
        Where the cycle counts (shared memory, for another process to read).
    cycle_time, lateness : Histogram, optional
        Where the cycle's run times and its wake-up lateness are counted.

    """

    def __init__(self, hardware: Hardware, law: CycleLaw, records: Records, period_ns: int,
                 counters: Optional[CycleCounters] = None,
                 cycle_time: Optional[Histogram] = None,
                 lateness: Optional[Histogram] = None):
        self.hardware = hardware
        self.law = law
        self.records = records
        self.period_ns = int(period_ns)
        self.period = self.period_ns * 1e-9
        self.counters = counters or CycleCounters()
        self._counts = self.counters.array
        self.k = 0                          # the next cycle; cycles run = records written
        self.problem = ''                   # why the run diverged
        self.stopping = False               # set by another thread: end after this cycle
        self.cycle_time = cycle_time or Histogram()     # read -> write [ns]
        self.lateness = lateness or Histogram()         # tick due -> cycle start [ns]
        self.ticker: Optional[Ticker] = None
        self._pending = None                # (law, change) for the next cycle

    def switch(self, law: CycleLaw, change: Optional[Callable[[], None]] = None) -> None:
        """Run ``law`` from the next cycle on; ``change()`` runs first, on the cycle's thread."""
        self._pending = (law, change)

    def step(self) -> bool:
        """Run one cycle; return False when the run ended with it (finished or diverged)."""
        pending = self._pending
        if pending is not None:
            self._pending = None
            self.law, change = pending
            if change is not None:
                change()
        law, k = self.law, self.k
        t = k * self.period
        q, qd, effort = self.hardware.read()
        problem = state_problem(q, qd, law.max_speed, law.max_position)
        if problem is not None:
            return self._diverge(f'the integration diverged at t = {t:.3f} s: {problem}')
        reference = law.reference.sample(t)
        tau = law.controller.torque(t, q, qd, reference)
        if law.effort_limit is not None:
            tau = np.clip(tau, -law.effort_limit, law.effort_limit)
        if not np.isfinite(tau).all():
            return self._diverge(f'the controller produced a non-finite torque at t = {t:.3f} s')
        self.records.put(k * self.period_ns, q, qd, effort, tau, reference.position,
                         reference.velocity)
        self.k = k + 1
        self._counts[CYCLES] = k + 1
        if law.n_steps is not None and k >= law.n_steps:
            self._counts[FINISHED] = 1
            return False
        self.hardware.write(tau)
        return True

    def _diverge(self, problem: str) -> bool:
        self.problem = problem
        self._counts[DIVERGED] = 1
        return False

    def run_realtime(self, clock: Callable[[], int] = time.monotonic_ns,
                     sleep: Callable[[float], None] = time.sleep) -> None:
        """Run one cycle per tick until the run ends or ``stopping`` is set."""
        self.ticker = Ticker(self.period_ns, clock, sleep)
        self.ticker.start()
        late = 0
        while not self.stopping:
            begin = clock()
            going = self.step()
            took = clock() - begin
            self.cycle_time.add(took)
            self.lateness.add(late)
            if late + took > self.period_ns:
                self._counts[OVER_BUDGET] += 1
            if not going:
                return
            late = self.ticker.wait()
            if self.ticker.slips != self._counts[SLIPS]:
                self._counts[SLIPS] = self.ticker.slips
                self._counts[SLIPPED_NS] = self.ticker.slipped_ns

    def run_lockstep(self, hold: Optional[Callable[[int], None]] = None,
                     clock: Callable[[], int] = time.monotonic_ns) -> None:
        """Run the cycles back to back; before each, wait for room and for ``hold(stamp)``."""
        stopping = self._stopping
        while not self.stopping:
            self.records.wait_for_room(stopping)
            if hold is not None:
                hold(self.k * self.period_ns, stopping)
            if self.stopping:
                return
            begin = clock()
            going = self.step()
            self.cycle_time.add(clock() - begin)
            if not going:
                return

    def _stopping(self) -> bool:
        return self.stopping


class MonitorGate:
    """
    Lockstep's rule for a monitor that falls behind (the lockstep plant's).

    While a monitor reports the newest state it has received (``progress``),
    ``hold`` waits before a state more than ``lead`` states ahead of it, and
    goes on when the monitor is within ``lead // 2``, or after ``patience``
    seconds without progress (counted in ``abandoned``, as is a monitor found
    that far behind and silent that long, which is not held for): a monitor
    that died is then not waited for until it reports again. Before the first report
    nothing is held. ``hold`` looks for progress every ``POLL`` seconds,
    calling ``refresh`` (which may read it from another process).
    """

    POLL = 0.001

    def __init__(self, lead: int, patience: float, period_ns: int,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        self.lead, self.patience, self.period_ns = int(lead), float(patience), int(period_ns)
        self._clock, self._sleep = clock, sleep
        self.stamp: Optional[int] = None    # the newest stamp the monitor received [ns]
        self.seen: Optional[float] = None   # when it said so [s, monotonic]
        self.waits = 0
        self.abandoned = 0

    def progress(self, stamp: int, seen: Optional[float] = None) -> None:
        """Note the newest state the monitor has received (``seen``: when; default now)."""
        if self.stamp is None or stamp > self.stamp:
            self.stamp = int(stamp)
            self.seen = self._clock() if seen is None else seen

    def ahead(self, stamp: int, lead: int) -> bool:
        """Return whether ``stamp`` is more than ``lead`` states ahead of a reporting monitor."""
        return self.stamp is not None and stamp - self.stamp > lead * self.period_ns

    def silent(self, now: float) -> bool:
        """Return whether the monitor has reported no progress for longer than ``patience``."""
        return now - self.seen > self.patience

    def behind(self, stamp: int, lead: int, now: float) -> bool:
        """Return whether a monitor that reports progress is more than ``lead`` states behind."""
        return self.ahead(stamp, lead) and not self.silent(now)

    def hold(self, stamp: int, stopping: Callable[[], bool] = lambda: False,
             refresh: Callable[[], None] = lambda: None) -> None:
        """Wait before the state of ``stamp`` while the monitor is too far behind."""
        refresh()
        since = self._clock()
        if self.ahead(stamp, self.lead) and self.silent(since):
            self.abandoned += 1     # silent that long and that far behind: as a hold ran out
            self.stamp = None
            return
        if not self.behind(stamp, self.lead, since):
            return
        self.waits += 1
        while not stopping():
            self._sleep(self.POLL)
            refresh()
            now = self._clock()
            if now - max(since, self.seen) > self.patience:
                self.abandoned += 1
                self.stamp = None
                return
            if not self.behind(stamp, self.lead // 2, now):
                return
