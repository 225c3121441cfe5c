"""
The plant's schedule of commands: which command acts in which period, and which is refused.

Pure (no rclpy): the plant node feeds it the commands it receives and asks it,
period by period, what to apply; ``flma_ros.loop.delayed`` runs the same
schedule offline. Everything here counts in periods of the loop: state k is
the state at the start of period k, period k is integrated from it.

A command names the state it answers (``answers``) and the period it is
meant for (``acts``: the controller predicted the state of that period; a
command that does not say is meant for the period of the state it answers,
and one that names no state acts at once). It can act from ``first`` on: the
first period that had not begun, past its deadline, when it arrived. Its
*lag* is ``first - answers``: how many periods the loop had moved on since
the state it answers (0: it came in time for that state's own period).

Period m is integrated with the command meant for m when it came in time;
otherwise with the newest one meant for an earlier period, whose *residual
delay* is m - acts, but only if that delay is within ``limit`` (the
controller's stability limit for delay, ``Controller.delay_limit``):
beyond it the schedule refuses it (``Choice.action == 'brake'``). Per
period, the command answering the newest state wins; a command answering an
older state than the newest answered, or the same state again for the same
period, is stale.
"""

from collections import deque
from typing import NamedTuple, Optional

import numpy as np

#: what ``CommandSchedule.choose`` returns for a period
COMMAND, BRAKE, NONE = 'command', 'brake', 'none'


class Entry(NamedTuple):
    """A command in the schedule (periods of the loop)."""

    tau: np.ndarray
    answers: Optional[int]          # the state it answers; None: not said
    acts: int                       # the period it is meant for
    first: int                      # the first period it can act in (its arrival)

    @property
    def lag(self) -> Optional[int]:
        """Return the periods between the state it answers and its first period (or None)."""
        return None if self.answers is None else self.first - self.answers


class Choice(NamedTuple):
    """What to apply over one period."""

    action: str                     # COMMAND, BRAKE (refused: too old) or NONE (no command yet)
    entry: Optional[Entry]          # the command applied, or refused
    residual: Optional[int]         # period - entry.acts


class CommandSchedule:
    """
    Commands by the period they are meant for; the choice of each period, in order.

    Parameters
    ----------
    lead : int
        A command meant for more than this many periods after the next one is
        refused (``add`` returns 'too far'): it bounds the schedule.

    """

    def __init__(self, lead: int = 1000):
        self.lead = int(lead)
        self.next = 0                   # the next period to choose
        self.newest_answered = None     # the newest state a command in the schedule answered
        self._ahead = {}                # acts >= next -> Entry
        self._past = None               # the entry meant for the latest period before next

    def __len__(self) -> int:
        """Return the number of commands held (those ahead and the one behind)."""
        return len(self._ahead) + (self._past is not None)

    def add(self, tau, answers: Optional[int], acts: Optional[int], first: int) -> str:
        """
        Take a command; return '' when it is scheduled, else why not ('stale', 'too far').

        ``acts`` None: the period of the state it answers, or ``first`` when it
        names no state either (at once).
        """
        first = int(first)
        acts = int(acts) if acts is not None else (int(answers) if answers is not None
                                                   else first)
        if acts - max(self.next, first) > self.lead:
            return 'too far'
        if answers is not None:
            if self.newest_answered is not None and answers < self.newest_answered:
                return 'stale'
            held = self._ahead.get(acts) if acts >= self.next else self._past
            if held is not None and held.acts == acts and held.answers == answers:
                return 'stale'                   # the same answer again (a duplicate)
            self.newest_answered = answers
        entry = Entry(np.asarray(tau, dtype=float), answers, acts, first)
        if acts < self.next:                     # late: it can only stand in for later periods
            if self._past is None or acts >= self._past.acts:
                self._past = entry
            return ''
        held = self._ahead.get(acts)
        if held is not None and entry.first > acts >= held.first:
            return 'stale'                       # keep the one that came in time for its period
        self._ahead[acts] = entry
        return ''

    def has_own(self, period: int) -> bool:
        """Return whether a command meant for ``period`` came in time for it."""
        entry = self._ahead.get(period)
        return entry is not None and entry.first <= period

    def choose(self, period: int, limit: Optional[int] = None) -> Choice:
        """
        Return what acts over ``period`` (the next one: periods are chosen in order).

        ``limit``: the largest residual delay allowed (None: any).
        """
        if period != self.next:
            raise ValueError(f'period {period} chosen out of order (next is {self.next})')
        own = self._ahead.pop(period, None)
        self.next = period + 1
        if own is not None and own.first <= period:
            self._past = own
            return Choice(COMMAND, own, 0)
        fallback = self._past
        if own is not None:                       # came too late for its period: from the next
            self._past = own
        if fallback is None:
            return Choice(NONE, None, None)
        residual = period - fallback.acts
        if limit is not None and residual > limit:
            return Choice(BRAKE, fallback, residual)
        return Choice(COMMAND, fallback, residual)


class LagWindow:
    """The lags of the last ``size`` answered states: p99 of the window, and the largest ever."""

    def __init__(self, size: int):
        self._lags = deque(maxlen=max(int(size), 1))
        self.largest = None
        self.last = None                # the newest state counted

    def add(self, lag: int, answered: Optional[int] = None) -> None:
        """Count the lag of one answered state (once: a state ``answered`` again is not)."""
        if answered is not None:
            if self.last is not None and answered <= self.last:
                return
            self.last = answered
        self._lags.append(int(lag))
        self.largest = lag if self.largest is None else max(self.largest, lag)

    def percentile(self, q: float = 99.0) -> Optional[int]:
        """Return the smallest lag at least q % of the window are within, or None if empty."""
        if not self._lags:
            return None
        return int(np.percentile(np.fromiter(self._lags, dtype=float), q, method='inverted_cdf'))


class PeriodCounts:
    """How the periods of a run were integrated: by residual delay, braked, without command."""

    def __init__(self):
        self.residual_delays = {}       # residual delay -> periods integrated with such a command
        self.too_old = 0                # periods whose command the schedule refused (braked)
        self.braked = 0                 # periods braked: refused commands and brake timeouts
        self.without_command = 0        # periods with no command at all (zero torque)

    def count(self, action: str, residual: Optional[int] = None) -> None:
        """
        Count one integrated period: COMMAND or BRAKE with the residual delay, or NONE.

        BRAKE with a residual is a refused command; without one, a brake for
        another reason (the plant's command timeout).
        """
        if action == COMMAND:
            self.residual_delays[residual] = self.residual_delays.get(residual, 0) + 1
        elif action == BRAKE:
            self.braked += 1
            self.too_old += residual is not None
        else:
            self.without_command += 1

    @property
    def periods(self) -> int:
        """Return the periods counted."""
        return sum(self.residual_delays.values()) + self.braked + self.without_command
