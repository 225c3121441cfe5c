"""
The plant's side of the control cycle: commands in, one decision per period out, all counted.

Pure (no rclpy). ``PlantCycle`` holds the schedule of commands
(``flma_ros.loop.schedule``), takes each command the plant receives
(``receive``: scheduled or refused, its lag counted once per answered state)
and decides what acts over each period (``choose``: the command the schedule
chooses, refused beyond the controller's limit, or what the plant's command
timeout says), and counts how every period was integrated. The plant node
and the offline loop (``flma_ros.loop.delayed``) both use it, so that they
decide alike. Everything is in periods of the loop.
"""

from typing import NamedTuple, Optional

from flma_ros.loop.schedule import (BRAKE, COMMAND, CommandSchedule, LagWindow, NONE,
                                    PeriodCounts)
import numpy as np


class Decision(NamedTuple):
    """What acts over one period, and why."""

    action: str                     # COMMAND, BRAKE or NONE (zero torque)
    tau: Optional[np.ndarray]       # COMMAND: the torque
    residual: Optional[int]         # the command's residual delay (None: no command)
    refused: bool                   # BRAKE because the command was too old
    late: bool                      # not the command in time for this period


class PlantCycle:
    """
    Commands by period, the choice of each period, and the counts.

    Parameters
    ----------
    rate : float
        The loop's rate [Hz]: the lag window holds one second of states.
    own_delay : int
        The delay a command answering its state without prediction has when it
        comes in time: 0 with a command deadline, 1 without one (it acts in the
        next period); a command later than that (or than its prediction) is late.
    lead : int
        Commands meant for more periods ahead than this are refused.

    """

    def __init__(self, rate: float, own_delay: int = 0, lead: int = 1000):
        self.schedule = CommandSchedule(lead)
        self.lags = LagWindow(int(round(rate)))
        self.periods = PeriodCounts()
        self.own_delay = int(own_delay)
        self.limit = None               # the controller's max_delay_periods (None: no refusal)
        self.delays = {}                # periods from the state answered to the period acted in
        self.late_periods = 0
        self.first_late = None          # the first period that was late
        self.newest_lead = None         # acts - answers of the newest command (its horizon)
        self.last_refused = None        # (period, residual) of the newest refusal
        self.reported_lag = None        # the lag p99 the last statistics said
        self._lag_rose = False          # a lag above it came since

    def receive(self, tau, answers: Optional[int], acts: Optional[int], first: int) -> str:
        """Schedule a command that can act from period ``first``; return '' or why not."""
        problem = self.schedule.add(tau, answers, acts, first)
        if not problem and answers is not None:
            self.lags.add(first - answers, answers)
            self.newest_lead = (answers if acts is None else acts) - answers
            self._lag_rose |= self.reported_lag is None or first - answers > self.reported_lag
        return problem

    def lag_grew(self) -> bool:
        """
        Return whether the lag p99 is above the one last reported (``statistics``).

        The controller predicts over the lag the plant reports: a plant that reports
        at once when it grows (not only every diagnostics period) spares it periods
        of commands that come too late.
        """
        if not self._lag_rose:
            return False
        self._lag_rose = False
        p99 = self.lags.percentile(99)
        return p99 is not None and (self.reported_lag is None or p99 > self.reported_lag)

    def has_own(self, period: int) -> bool:
        """Return whether the command meant for ``period`` came in time for it."""
        return self.schedule.has_own(period)

    def choose(self, period: int, timeout_action: Optional[str] = None) -> Decision:
        """
        Return what acts over ``period`` (periods in order), and count it.

        ``timeout_action``: the plant's command timeout has passed (``brake``,
        ``zero`` or ``hold``), or None. Refusal on age comes first: ``hold``
        holds the newest command only while it is within the limit.
        """
        choice = self.schedule.choose(period, self.limit)
        action, residual = choice.action, choice.residual
        refused = action == BRAKE
        if timeout_action == 'brake':
            action, residual, refused = BRAKE, None, False
        elif timeout_action == 'zero':
            action, residual, refused = NONE, None, False
        self.periods.count(action, residual if refused or action == COMMAND else None)
        # the first own_delay periods cannot have a command in time: by design, not late
        late = action != COMMAND and not (action == NONE and period < self.own_delay)
        if action == COMMAND and choice.entry.answers is None:
            late = residual > 0                  # a command that names no state: at once
        elif action == COMMAND:
            delay = period - choice.entry.answers
            self.delays[delay] = self.delays.get(delay, 0) + 1
            late = delay > max(choice.entry.acts - choice.entry.answers, self.own_delay)
        if refused:
            self.last_refused = (period, residual)
        if late:
            self.late_periods += 1
            if self.first_late is None:
                self.first_late = period
        return Decision(action, choice.entry.tau if action == COMMAND else None, residual,
                        refused, late)

    def statistics(self) -> dict:
        """Return the counts for a summary or /diagnostics (plain data): the lag is reported."""
        counts = self.periods
        self.reported_lag = self.lags.percentile(99)
        return {'residual_delay_periods': {str(k): v
                                           for k, v in sorted(counts.residual_delays.items())},
                'commands_too_old': counts.too_old, 'periods_braked': counts.braked,
                'periods_without_command': counts.without_command,
                'answer_lag_p99': self.reported_lag, 'answer_lag_max': self.lags.largest,
                'command_horizon': self.newest_lead, 'max_delay_periods': self.limit,
                'delay_periods': {str(k): v for k, v in sorted(self.delays.items())}}
