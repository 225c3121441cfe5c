"""
The metrics of ``flma_ros.metrics`` accumulated period by period over N runs at once.

The batch simulator cannot keep 10^4 samples of 10^4 runs, so each metric is kept as
a running value and is, at the end, what the function of ``flma_ros.metrics`` gives on
the whole record (test_sweep.py checks each against it): ``output_error_final`` and
``position_error_final`` (max over joints of |sigma - y| and |theta - y| at the end),
``output_error_peak_late`` and ``position_error_peak_late`` (``peak_after`` from the
time ``late`` on), ``iae`` (``integral_abs_error``, worst joint), ``settling_time``
(``settling_time``, 2 % band, worst joint; nan when a joint never settles),
``torque_peak``, ``torque_total_variation`` (``total_variation`` of the applied torque),
``attractor_entry`` (``entry_time`` of ||[e; eta]|| into each run's radius), and
``hf_rms`` and ``reversals_per_s`` (``chattering``: they need the torque record, so a
batch that asks for them records it). ``diverged`` and ``diverged_at`` (the end of the
period whose integration left the finite states or ``max_speed``) come from the loop;
the error metrics of a diverged run are nan.
"""

import math
from typing import Sequence

from flma_ros import metrics
import numpy as np

ONLINE = ('output_error_final', 'position_error_final', 'output_error_peak_late',
          'position_error_peak_late', 'iae', 'settling_time', 'torque_peak',
          'torque_total_variation', 'attractor_entry')
RECORDED = ('hf_rms', 'reversals_per_s')
LOOP = ('diverged', 'diverged_at')
METRICS = ONLINE + RECORDED + LOOP
#: the band of ``settling_time`` (fraction of the initial error)
SETTLING_BAND = 0.02


def check_metrics(names: Sequence[str]) -> tuple:
    """Return the metric names, or raise ValueError naming an unknown one."""
    from flma_ros.params.spec import suggestion
    for name in names:
        if name not in METRICS:
            raise ValueError(f'unknown metric {name!r}{suggestion(name, METRICS)}; '
                             f'known: {", ".join(METRICS)}')
    return tuple(names)


class OnlineMetrics:
    """
    Running metrics of N runs; ``update`` once per sample with joint-major (n, N) arrays.

    Parameters
    ----------
    names : sequence of str
        Metrics of ``ONLINE`` to keep (the others are ignored here).
    n_runs : int
    period : float
        Sample spacing [s]: sample k is at t = k period.
    late : float
        Start of the ``*_peak_late`` window [s].
    radius : float or array (N,)
        Attractor radius of ``attractor_entry`` per run.

    """

    def __init__(self, names, n_runs: int, n_joints: int, period: float, late: float = 0.0,
                 radius=0.0):
        self.names = set(names) & set(ONLINE)
        self.period, self.late = float(period), float(late)
        self.radius = np.broadcast_to(np.asarray(radius, dtype=float), (n_runs,))
        shape = (n_joints, n_runs)
        self.iae = np.zeros(shape)
        self.last_outside = np.full(shape, -1, dtype=np.int64)
        self.limit = np.zeros(shape)
        self.peak_late = {'e': np.zeros(n_runs), 'eta': np.zeros(n_runs)}
        self.torque_peak = np.zeros(n_runs)
        self.variation = np.zeros(n_runs)
        self.entry = np.full(n_runs, -1, dtype=np.int64)
        self.k = -1
        self._abs_e = self._tau = None
        self._final = None

    def _wants(self, *names) -> bool:
        return any(name in self.names for name in names)

    def update(self, k: int, q, qd, y, tau):
        """Add sample k: true state q, qd (n, N), output reference y (n, 1), applied tau."""
        e = q + qd - y
        abs_e = np.abs(e)
        if self._wants('iae') and self._abs_e is not None:
            dt = k * self.period - (k - 1) * self.period       # as numpy's diff of k T
            self.iae += dt * (abs_e + self._abs_e) / 2.0
        if self._wants('settling_time'):
            if k == 0:
                self.limit = SETTLING_BAND * abs_e
            np.putmask(self.last_outside, abs_e > self.limit, k)
        eta = None
        if self._wants('position_error_peak_late', 'attractor_entry', 'position_error_final'):
            eta = q - y
        if k * self.period >= self.late:
            if self._wants('output_error_peak_late'):
                np.maximum(self.peak_late['e'], abs_e.max(axis=0), out=self.peak_late['e'])
            if self._wants('position_error_peak_late'):
                np.maximum(self.peak_late['eta'], np.abs(eta).max(axis=0),
                           out=self.peak_late['eta'])
        if self._wants('attractor_entry'):
            norm = metrics.error_norm(e.T, eta.T)
            np.putmask(self.entry, (self.entry < 0) & (norm <= self.radius), k)
        if self._wants('torque_peak'):
            np.maximum(self.torque_peak, np.abs(tau).max(axis=0), out=self.torque_peak)
        if self._wants('torque_total_variation') and self._tau is not None:
            self.variation += np.abs(tau - self._tau).sum(axis=0)
        self._abs_e = abs_e
        self._tau = tau.copy() if self._wants('torque_total_variation') else None
        self.k = k
        self._final = (abs_e, eta)

    def result(self, diverged: np.ndarray) -> dict:
        """Return {name: (N,) array} of the kept metrics; nan for diverged runs."""
        abs_e, eta = self._final
        t_of = self.period
        out = {}
        if 'output_error_final' in self.names:
            out['output_error_final'] = abs_e.max(axis=0)
        if 'position_error_final' in self.names:
            out['position_error_final'] = np.abs(eta).max(axis=0)
        if 'output_error_peak_late' in self.names:
            out['output_error_peak_late'] = self._late(self.peak_late['e'])
        if 'position_error_peak_late' in self.names:
            out['position_error_peak_late'] = self._late(self.peak_late['eta'])
        if 'iae' in self.names:
            out['iae'] = self.iae.max(axis=0)
        if 'settling_time' in self.names:
            last = self.last_outside
            per_joint = np.where(last < 0, 0.0, (last + 1) * t_of)
            per_joint = np.where(last == self.k, math.nan, per_joint)
            out['settling_time'] = per_joint.max(axis=0)
        if 'attractor_entry' in self.names:
            out['attractor_entry'] = np.where(self.entry < 0, math.nan, self.entry * t_of)
        if 'torque_peak' in self.names:
            out['torque_peak'] = self.torque_peak.copy()
        if 'torque_total_variation' in self.names:
            out['torque_total_variation'] = self.variation.copy()
        for name in out:
            out[name] = np.where(diverged, math.nan, out[name])
        return out

    def _late(self, peak):
        return peak if self.k * self.period >= self.late else np.full_like(peak, math.nan)


def recorded_metrics(names, t: np.ndarray, tau: np.ndarray, diverged: np.ndarray) -> dict:
    """Return the chattering metrics (``metrics.chattering``) of a record tau (K, N, n)."""
    wanted = [name for name in RECORDED if name in names]
    out = {name: np.full(tau.shape[1], math.nan) for name in wanted}
    if not wanted:
        return out
    for run in range(tau.shape[1]):
        if diverged[run]:
            continue
        measures = metrics.chattering(t, tau[:, run, :])
        for name in wanted:
            out[name][run] = measures[name]
    return out
