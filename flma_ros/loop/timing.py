"""
Time in a realtime loop: ticks due at absolute times that slip instead of catching up.

A loop that falls behind its schedule must not run the overdue periods back to
back: a simulated arm would then run faster than the clock, and act on
commands computed for states long gone. ``Ticker`` keeps tick k due at
start + k T while the loop keeps up (no drift), and when a tick comes more
than one period late it moves the schedule (a slip, counted with the time
lost) so that the next tick is due one period after this one. ``Histogram``
counts durations in fixed memory for the reports.
"""

import time
from typing import Callable, Optional

import numpy as np


class Histogram:
    """
    Durations in 10 us bins up to 50 ms (fixed memory), optionally one per minute.

    ``storage`` (an int64 array of ``STORAGE`` entries, e.g. in memory shared
    with another process) holds the bins, the maximum and the count of a
    histogram without windows, so that another process can read it.
    """

    BIN_NS = 10_000
    BINS = 5_000
    #: entries of a ``storage`` array: the bins, the maximum [ns], the count
    STORAGE = BINS + 3

    def __init__(self, window_s: Optional[float] = None, storage: Optional[np.ndarray] = None):
        self.window_ns = None if window_s is None else int(window_s * 1e9)
        self.windows = []
        self._totals = np.zeros(2, dtype=np.int64)      # the maximum [ns], the count
        if storage is not None:
            if window_s is not None or storage.shape != (self.STORAGE,):
                raise ValueError(f'a histogram in storage has no windows and {self.STORAGE} '
                                 'entries')
            self.windows = [storage[:self.BINS + 1]]
            self._totals = storage[self.BINS + 1:]
        self._start = None

    @property
    def max_ns(self) -> int:
        """Return the longest duration counted [ns]."""
        return int(self._totals[0])

    @property
    def count(self) -> int:
        """Return how many durations were counted."""
        return int(self._totals[1])

    def add(self, duration_ns: int):
        """Count one duration."""
        index = 0
        if self.window_ns is not None:
            now = time.monotonic_ns()
            self._start = self._start or now
            index = (now - self._start) // self.window_ns
        while len(self.windows) <= index:
            self.windows.append(np.zeros(self.BINS + 1, dtype=np.int64))
        duration_ns = max(int(duration_ns), 0)
        self.windows[index][min(duration_ns // self.BIN_NS, self.BINS)] += 1
        if duration_ns > self._totals[0]:
            self._totals[0] = duration_ns
        self._totals[1] += 1

    def percentile(self, q: float, window=None):
        """Return the q-th percentile in ms (upper bin edge), overall or of one window."""
        if not self.windows:
            return None
        counts = self.windows[window] if window is not None else np.sum(self.windows, axis=0)
        if counts.sum() == 0:
            return None
        rank = np.searchsorted(np.cumsum(counts), q / 100.0 * counts.sum())
        return float((rank + 1) * self.BIN_NS / 1e6)

    def summary(self, prefix: str) -> dict:
        """Return p50, p99 and max in ms, keyed ``<prefix>_ms_p50`` ...."""
        return {f'{prefix}_ms_p50': self.percentile(50), f'{prefix}_ms_p99': self.percentile(99),
                f'{prefix}_ms_max': self.max_ns / 1e6 if self.windows else None}


class Ticker:
    """
    Ticks every ``period_ns`` on a monotonic clock; late ticks slip the schedule.

    ``start()`` anchors tick 0 at now; ``wait()`` sleeps until the next tick is
    due and returns how late it woke [ns]. A tick found more than one period
    overdue is run at once and becomes the new anchor: the ticks that would
    have been run back to back are not run (``slips`` counts the moves,
    ``slipped_ns`` the time the schedule lost).
    """

    def __init__(self, period_ns: int, clock: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep):
        if int(period_ns) <= 0:
            raise ValueError(f'period must be positive, got {period_ns} ns')
        self.period_ns = int(period_ns)
        self._clock, self._sleep = clock, sleep
        self._anchor = None
        self._ticks = 0                 # ticks since the anchor
        self.slips = 0
        self.slipped_ns = 0

    def start(self, now_ns: Optional[int] = None) -> None:
        """Anchor tick 0 at ``now_ns`` (default: now)."""
        self._anchor = self._clock() if now_ns is None else int(now_ns)
        self._ticks = 0

    def wait(self) -> int:
        """Sleep until the next tick is due; return its lateness [ns] (after a slip: 0)."""
        if self._anchor is None:
            self.start()
        self._ticks += 1
        due = self._anchor + self._ticks * self.period_ns
        now = self._clock()
        if due > now:
            self._sleep((due - now) * 1e-9)
            now = self._clock()
        late = now - due
        if late > self.period_ns:        # behind by more than a period: slip, do not catch up
            self.slips += 1
            self.slipped_ns += late
            self._anchor, self._ticks = now, 0
        return late
