"""
Prediction over the delay: the controller answers state k with the torque for period k + h.

A command computed from state x_k acts some periods later. ``Predictor``
predicts x_{k+h} with the controller's model, integrated as the model plant
integrates (``flma_ros.sim.model_engine.integrate_period``: RK4 under the
held torque) over the commands it has already sent for periods k..k+h-1,
and evaluates the law there, at the reference of t_{k+h}: a command that
reaches the plant before period k + h begins then acts on the state it was
computed for, and a model plant is predicted exactly (the loop equals the
delay-free one). With an inexact model the prediction is only as good as
the model over h periods.

The cost is O(1) model steps per state: the predicted window x_k..x_{k+h-1}
is kept between states; state k corrects it with the innovation
x_k - x_k_predicted (position error growing at the velocity error over the
window, velocity error constant: dq + j T dqd, dqd) and one RK4 step
extends it. After states were lost it goes on from the first state that
came, when the window still covers it; it is rebuilt (h steps) only at the
first state and after a gap longer than the window, and when h grows it is
extended by the new periods; the first state after a (re)build is answered
with the commands of every period k..k+h, so that no period lacks one.

``Horizon`` chooses h: ``none`` (0: answer for the state's own period),
``fixed`` (``max_horizon``), or ``auto``, from the lag the plant reports
(``answer_lag_p99``: 99 % of the commands of the last second reached the
plant within that many periods of their state): 0 while the lag is 0 or
unknown (lockstep, before the plant's first report), else that lag plus
one period of margin, at most ``max_horizon``; it grows at once and shrinks
only after the lag stayed lower for ``hold`` seconds. Between reports it
also grows when a state shows that the plant applied, over the period
before it, a command later than the horizon it was sent with (the state's
effort is the torque applied; ``Predictor.late_delay`` finds which of the
commands sent it was, and so the periods D from the state it answered to
the period it acted in): to D + 1 at once. That matters: a loop that predicts over h
tolerates a *persistent* residual delay less well than one that does not
predict at all (eps = 0.01 at 1 kHz: one period of residual delay makes it
diverge for every h >= 1, spectral radius 1.06-1.32, against 0.9966
without prediction), so the horizon must not wait for the next report when
the commands start coming late.
"""

from typing import Callable, List, Optional, Tuple

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.sim.model_engine import integrate_period
import numpy as np

MODES = ('auto', 'fixed', 'none')      # not 'off': YAML (and -p) reads off as false
#: commands kept to tell which one the plant applied (``Predictor.residual``)
SENT_KEPT = 256


class Predictor:
    """
    Commands for the periods ahead, from each state and the commands already sent.

    Parameters
    ----------
    law : callable
        ``law(j, q, qd) -> tau``: the control law at the start of period j
        with the reference of that time, as the plant will apply it (clipped
        to the effort limit).
    model : ArmDynamics
        The controller's model of the arm.
    period : float
        Control period T [s].
    substeps : int
        RK4 steps per period (the plant's ``substeps`` for an exact prediction).

    """

    def __init__(self, law: Callable, model: ArmDynamics, period: float, substeps: int = 1):
        self.law = law
        self.model = model
        self.period = float(period)
        self.substeps = int(substeps)
        self.model_steps = 0            # periods integrated in all
        self.rebuilds = 0
        self._sent = {}                 # period -> (bytes of the command sent for it, state)
        self._periods = {}              # those bytes -> the latest period they were sent for
        self._next = None               # the state expected next (window[0] is its period)
        self._q = self._qd = self._u = None     # the window: rows for periods next, next + 1, ...

    @property
    def horizon(self) -> int:
        """Return the horizon of the window kept (0: none)."""
        return 0 if self._u is None else len(self._u)

    def reset(self) -> None:
        """Forget the window: the next state rebuilds it."""
        self._next = self._q = self._qd = self._u = None

    def _step(self, j: int, q, qd, u):
        """Return the state one period after (q, qd) with ``u`` held over period j."""
        self.model_steps += 1
        return integrate_period(self.model, j * self.period, q, qd, u, self.period,
                                self.substeps)

    def _command(self, j: int, q, qd) -> np.ndarray:
        return np.asarray(self.law(j, q, qd), dtype=float)

    def answer(self, k: int, q, qd, horizon: int) -> List[Tuple[int, np.ndarray]]:
        """
        Return the commands answering state k: [(period, tau), ...], the last for k + horizon.

        One entry (k + horizon) while the window carries on; k..k + horizon after a
        (re)build; the new periods when the horizon grows.
        """
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        sent = self._answer(k, q, qd, int(horizon))
        for period, tau in sent:
            key = tau.tobytes()
            self._sent[period] = (key, k)
            self._periods[key] = max(period, self._periods.get(key, period))
        while len(self._sent) > SENT_KEPT:
            oldest = next(iter(self._sent))
            key, _ = self._sent.pop(oldest)
            if self._periods.get(key) == oldest:
                del self._periods[key]
        return sent

    def late_delay(self, period: int, applied) -> Optional[int]:
        """
        Return the periods from its state to ``period`` of a command that acted late there.

        ``applied`` is the torque the plant applied over ``period`` (a state's
        effort). None when that was the command meant for ``period``, none of
        the last SENT_KEPT commands sent (a brake, zero torque, another
        controller's) or one meant for a later period. Of equal commands, the
        one for the latest period counts.
        """
        meant = self._periods.get(np.asarray(applied, dtype=float).tobytes())
        if meant is None or meant >= period:
            return None
        return period - self._sent[meant][1]

    def _answer(self, k: int, q, qd, horizon: int) -> List[Tuple[int, np.ndarray]]:
        if horizon <= 0:
            self.reset()
            return [(k, self._command(k, q, qd))]
        if self._u is None or not self._next <= k < self._next + len(self._u):
            return self._rebuild(k, q, qd, horizon)
        skipped = k - self._next              # states lost: the window still covers state k
        self._q, self._qd, self._u = self._q[skipped:], self._qd[skipped:], self._u[skipped:]
        self._correct(q, qd)
        kept = len(self._u)
        if horizon < kept:                      # shrink: the period k + h is in the window
            self._q, self._qd = self._q[:horizon + 1], self._qd[:horizon + 1]
            self._u = self._u[:horizon + 1]
            self._u[horizon] = self._command(k + horizon, self._q[horizon], self._qd[horizon])
            sent = [(k + horizon, self._u[horizon])]
        else:
            sent = self._extend(k, kept, horizon)
        self._q, self._qd, self._u = self._q[1:], self._qd[1:], self._u[1:]
        self._next = k + 1
        return sent

    def _correct(self, q, qd) -> None:
        """Correct the window with the innovation of the state that came (window row 0)."""
        dq, dqd = q - self._q[0], qd - self._qd[0]
        steps = self.period * np.arange(len(self._q))[:, None]
        self._q = self._q + dq + steps * dqd
        self._qd = self._qd + dqd
        self._q[0], self._qd[0] = q, qd               # exactly the state, not its rounding

    def _extend(self, k: int, kept: int, horizon: int) -> List[Tuple[int, np.ndarray]]:
        """Predict periods k + kept .. k + horizon from the window's last row; return them."""
        rows_q, rows_qd, rows_u, sent = [self._q], [self._qd], [self._u], []
        q, qd, u = self._q[-1], self._qd[-1], self._u[-1]
        for j in range(k + kept, k + horizon + 1):
            q, qd = self._step(j - 1, q, qd, u)
            u = self._command(j, q, qd)
            rows_q.append(q[None])
            rows_qd.append(qd[None])
            rows_u.append(u[None])
            sent.append((j, u))
        self._q, self._qd = np.concatenate(rows_q), np.concatenate(rows_qd)
        self._u = np.concatenate(rows_u)
        return sent

    def _rebuild(self, k: int, q, qd, horizon: int) -> List[Tuple[int, np.ndarray]]:
        """Predict k .. k + horizon from state k alone; return every command."""
        self.rebuilds += 1
        u = self._command(k, q, qd)
        self._q, self._qd, self._u = q[None].copy(), qd[None].copy(), u[None]
        sent = [(k, u)] + self._extend(k, 1, horizon)
        self._q, self._qd, self._u = self._q[1:], self._qd[1:], self._u[1:]
        self._next = k + 1
        return sent


class Horizon:
    """
    The prediction horizon [periods]: none, fixed, or auto from the plant's reported lag.

    Parameters
    ----------
    mode : {'auto', 'fixed', 'none'}
    max_horizon : int
        ``fixed``: the horizon; ``auto``: the largest.
    hold : float
        ``auto``: seconds the lag must stay lower before the horizon shrinks.

    """

    def __init__(self, mode: str, max_horizon: int, hold: float = 1.0):
        if mode not in MODES:
            raise ValueError(f'unknown prediction mode {mode!r}; use one of {", ".join(MODES)}')
        self.mode, self.max_horizon, self.hold = mode, int(max_horizon), float(hold)
        self.value = self.max_horizon if mode == 'fixed' else 0
        self._lower_since = None

    @staticmethod
    def target(lag_p99: Optional[int], max_horizon: int) -> int:
        """Return the horizon for a reported lag: 0 for none or 0, else lag + 1, capped."""
        if lag_p99 is None or lag_p99 <= 0:
            return 0
        return min(int(lag_p99) + 1, int(max_horizon))

    def raise_for(self, delay: Optional[int]) -> int:
        """
        ``auto``: grow to ``delay`` + 1 after a period ran on a command ``delay`` periods old.

        ``delay``: periods from the state a command that acted late answered to the
        period it acted in (``Predictor.late_delay``); a horizon of ``delay`` would
        have made it act in its own period, one more is the margin.
        """
        if self.mode == 'auto' and delay is not None and delay >= self.value:
            self.value, self._lower_since = min(int(delay) + 1, self.max_horizon), None
        return self.value

    def update(self, lag_p99: Optional[int], now: float) -> int:
        """Take the plant's newest lag report (``now``: steady seconds); return the horizon."""
        if self.mode != 'auto':
            return self.value
        target = self.target(lag_p99, self.max_horizon)
        if target >= self.value:
            self.value, self._lower_since = target, None
        elif self._lower_since is None:
            self._lower_since = now
        elif now - self._lower_since >= self.hold:
            self.value, self._lower_since = target, None
        return self.value
