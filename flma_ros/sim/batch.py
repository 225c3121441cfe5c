"""
The batch simulator: N closed-loop runs at once, each with its own settings.

The loop of ``flma_ros.sim.simulate.simulate`` (zero-order hold, ``delay`` whole
periods, RK4 substeps, disturbance, effort limit, divergence) over N runs as numpy
columns: states are joint-major (n, N), the FLMA's closed form evaluates (N,) rows
(``batch_model.BatchArmModel``), the law gets (N, n) views. Per run: the initial state,
the delay and its jitter, the sensor noise and quantisation the controller sees
(``loop_effects``), the plant's parameters and damping, the disturbance's amplitude
and frequency, the effort limit, and the FLMA's gain (``batch_model.PerRunGains``).
Shared by the batch: the law's kind and its other settings, the reference, the period,
the duration and the plant's kind (runs that differ there are grouped apart by the
caller). A run equals ``simulate`` run alone with the same settings (to 1e-12,
test_sweep.py). Runs are processed in lanes of ``LANE`` runs so that a lane's columns
stay in the core's cache.

Plants: an ``ArmDynamics`` (or ``BatchArmModel``) integrated here, or one
``PlantEngine`` per run (MuJoCo), stepped run by run while the law and the metrics
stay vectorised.
"""

import copy
from dataclasses import dataclass, field
import math
from typing import Optional, Sequence

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.arm.flma import ArmModel
from flma_ros.sim.batch_metrics import OnlineMetrics, RECORDED, recorded_metrics
from flma_ros.sim.batch_model import BatchArmModel, fast_model, PerRunGains
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.engine import PlantEngine
from flma_ros.sim.loop_effects import LoopEffects
import numpy as np

#: runs per lane: the columns of one lane (tens of (N,) arrays) fit a 512 KiB L2 cache
LANE = 2048


@dataclass
class BatchRuns:
    """
    What differs between the N runs of a batch (arrays with runs first).

    ``effort_limit`` (N,) or (N, n): inf for none. ``damping`` (N,) or (N, n) viscous
    damping of the model engine [N m s/rad]. ``disturbance_amplitude`` and
    ``disturbance_frequency`` (N,) scale the batch's disturbance channels (amplitude 0:
    none). ``effects``: the sensor and the delays (``LoopEffects``).
    """

    q0: np.ndarray
    qd0: np.ndarray
    effects: LoopEffects
    effort_limit: Optional[np.ndarray] = None
    damping: Optional[np.ndarray] = None
    disturbance_amplitude: Optional[np.ndarray] = None
    disturbance_frequency: Optional[np.ndarray] = None
    radius: Optional[np.ndarray] = None

    @property
    def n_runs(self) -> int:
        """Return N."""
        return self.q0.shape[0]

    def lane(self, index: slice) -> 'BatchRuns':
        """Return the runs ``index``."""
        def cut(a):
            return None if a is None else a[index]
        return BatchRuns(self.q0[index], self.qd0[index], self.effects.lane(index),
                         cut(self.effort_limit), cut(self.damping),
                         cut(self.disturbance_amplitude), cut(self.disturbance_frequency),
                         cut(self.radius))


@dataclass
class BatchResult:
    """Per-run metrics (N,), the final states and, recorded, the trajectories (K, N, n)."""

    metrics: dict
    diverged: np.ndarray
    diverged_at: np.ndarray
    t: Optional[np.ndarray] = None
    record: dict = field(default_factory=dict)
    q_final: Optional[np.ndarray] = None        # (N, n): the last state (a diverged run's last
    qd_final: Optional[np.ndarray] = None       # finite one, as ``simulate`` keeps it)

    def run(self, i: int, settings=None):
        """Return run i's recorded trajectories as a ``SimulationResult`` (with ``settings``)."""
        from flma_ros.sim.simulate import SimulationResult
        if not self.record:
            raise ValueError('the batch was simulated without record=True')
        last = self.t.size
        if self.diverged[i]:
            last = int(round(self.diverged_at[i] / (self.t[1] - self.t[0]))) + 1
        r = {name: value[:last, i] for name, value in self.record.items()}
        return SimulationResult(self.t[:last], r['q'], r['qd'], r['tau'], r['y'], r['y_dot'],
                                bool(self.diverged[i]), dict(settings or {}))


def _lane(obj, index: slice):
    return obj.lane(index) if hasattr(obj, 'lane') else obj


class _Plant:
    """The right-hand side of one lane: q'' of every run, its damping and disturbance."""

    def __init__(self, plant, runs: BatchRuns, disturbance: Optional[Disturbance], n: int):
        self.model = plant
        self.columns = isinstance(plant, BatchArmModel)
        self.damping = None if runs.damping is None else \
            np.broadcast_to(np.asarray(runs.damping, dtype=float).T, (n, runs.n_runs)) \
            if np.ndim(runs.damping) == 2 else np.asarray(runs.damping, dtype=float)[None, :]
        self.disturbance = disturbance
        if disturbance is not None:
            count = runs.n_runs
            self.amplitude = np.broadcast_to(
                disturbance.amplitude if runs.disturbance_amplitude is None
                else runs.disturbance_amplitude, (count,)).astype(float)
            self.frequency = np.broadcast_to(
                disturbance.frequency if runs.disturbance_frequency is None
                else runs.disturbance_frequency, (count,)).astype(float)
            self.channels = list(disturbance.channels)

    def rates(self, s: float, q, qd, tau, out_q, out_v):
        """Write (q', q'') at time s into out_q, out_v; return them (q' may be qd itself)."""
        torque = tau if self.damping is None else tau - self.damping * qd
        if self.columns:
            self.model.forward_columns(q, qd, torque, out_v)
        else:
            out_v[...] = self.model.forward_dynamics(q.T, qd.T, torque.T).T
        if self.disturbance is None:
            return qd, out_v
        w = self.amplitude * np.sin(self.frequency * s + self.disturbance.phase)
        np.copyto(out_q, qd)
        for c in self.channels:
            (out_q if c % 2 == 0 else out_v)[c // 2] += w
        return out_q, out_v


def _rk4(plant: _Plant, t: float, q, qd, tau, h: float, steps: int, buffers):
    """Advance (n, N) states by ``steps`` RK4 steps of length h (``model_engine._rk4``)."""
    kq, kv, sq, sv = buffers
    for i in range(steps):
        ti = t + i * h
        k1q, k1v = plant.rates(ti, q, qd, tau, kq[0], kv[0])
        k2q, k2v = plant.rates(ti + 0.5 * h, np.add(q, 0.5 * h * k1q, out=sq[0]),
                               np.add(qd, 0.5 * h * k1v, out=sv[0]), tau, kq[1], kv[1])
        k3q, k3v = plant.rates(ti + 0.5 * h, np.add(q, 0.5 * h * k2q, out=sq[1]),
                               np.add(qd, 0.5 * h * k2v, out=sv[1]), tau, kq[2], kv[2])
        k4q, k4v = plant.rates(ti + h, np.add(q, h * k3q, out=sq[2]),
                               np.add(qd, h * k3v, out=sv[2]), tau, kq[3], kv[3])
        q = q + h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        qd = qd + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return q, qd


class _Commands:
    """Commands computed but not yet acting: the newest arrived one acts (``loop_effects``)."""

    def __init__(self, effects: LoopEffects, shape):
        self.effects = effects
        self.size = effects.max_delay + 1
        self.ring = np.zeros((self.size,) + shape)
        self.zero = np.zeros(shape)
        self.runs = np.arange(shape[1])
        if effects.jittered:
            self.arrivals = np.full((self.size, shape[1]), -1, dtype=np.int64)
            self.newest = np.full(shape[1], -1, dtype=np.int64)

    def push(self, k: int, tau: np.ndarray) -> np.ndarray:
        """Store the command of period k; return the torque that acts over period k."""
        slot = k % self.size
        self.ring[slot] = tau
        if self.size == 1:
            return self.ring[0]
        delays = self.effects.command_delays(k)
        if not self.effects.jittered:
            if (delays == delays[0]).all():
                d = int(delays[0])
                return self.ring[(k - d) % self.size] if k >= d else self.zero
            return self._gather(k - delays)
        arrival = (k + delays) % self.size                       # the slot of its arrival
        self.arrivals[arrival, self.runs] = np.maximum(self.arrivals[arrival, self.runs], k)
        np.maximum(self.newest, self.arrivals[slot], out=self.newest)
        self.arrivals[slot] = -1
        return self._gather(self.newest)

    def _gather(self, source: np.ndarray) -> np.ndarray:
        picked = self.ring[source % self.size, :, self.runs].T          # (n, N)
        return np.where(source[None, :] >= 0, picked, 0.0)


def _check(runs: BatchRuns, n: int, duration: float, period: float, substeps: int):
    for name, value in (('duration', duration), ('period', period)):
        if not (math.isfinite(float(value)) and value > 0.0):
            raise ValueError(f'{name} must be a positive number, got {value}')
    if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
        raise ValueError(f'substeps must be a whole number >= 1, got {substeps!r}')
    q0, qd0 = np.asarray(runs.q0, dtype=float), np.asarray(runs.qd0, dtype=float)
    if q0.shape != qd0.shape or q0.ndim != 2 or q0.shape[1] != n:
        raise ValueError(f'q0 and qd0 must both have shape (N, {n}), got {q0.shape} and '
                         f'{qd0.shape}')
    if not (np.isfinite(q0).all() and np.isfinite(qd0).all()):
        raise ValueError('initial state contains non-finite values')
    if runs.effects.n_runs != q0.shape[0]:
        raise ValueError(f'the loop effects are for {runs.effects.n_runs} runs, the batch has '
                         f'{q0.shape[0]}')


def simulate_batch(controller, reference, plant, runs: BatchRuns, duration: float,
                   period: float, substeps: int = 1, disturbance: Optional[Disturbance] = None,
                   metrics: Sequence[str] = ('output_error_final',), late: float = 0.0,
                   max_speed: float = 1e3, record: bool = False, lane: int = LANE
                   ) -> BatchResult:
    """
    Simulate the N runs of ``runs``; return their metrics (and trajectories with ``record``).

    ``controller``: one law for every run (``PerRunGains`` for per-run eps, alpha).
    ``plant``: an ``ArmDynamics`` (a ``BatchArmModel`` for per-run FLMA parameters), or a
    sequence of N ``PlantEngine`` (one per run, each with its own settings, reset here).
    ``disturbance``: its channels and phase; amplitude and frequency per run from ``runs``.
    ``metrics``: names of ``batch_metrics.METRICS``; ``late``: start of the late window.
    """
    engines = not isinstance(plant, ArmDynamics)
    n = plant[0].n_joints if engines else plant.n_joints
    _check(runs, n, duration, period, substeps)
    if engines and (len(plant) != runs.n_runs
                    or not all(isinstance(e, PlantEngine) for e in plant)):
        raise ValueError(f'give one PlantEngine per run ({runs.n_runs}) or an ArmDynamics')
    record = record or any(name in RECORDED for name in metrics)
    n_steps = int(round(duration / period))
    parts = []
    for start in range(0, runs.n_runs, max(1, int(lane))):
        index = slice(start, min(start + max(1, int(lane)), runs.n_runs))
        part_plant = plant[index] if engines else _lane(fast_model(plant), index)
        parts.append(_simulate_lane(_lane(controller, index), reference, part_plant,
                                    runs.lane(index), n_steps, period, substeps, disturbance,
                                    metrics, late, max_speed, record))
    return _joined(parts, n_steps, period, metrics)


def _fast_controller(controller):
    """Return ``controller`` on the batch's view of its model (same formulas, no checks)."""
    if isinstance(controller, PerRunGains):
        model = controller.law.model
        return controller.with_model(fast_model(model)) if type(model) is ArmModel \
            else controller
    if type(getattr(controller, 'model', None)) is ArmModel:
        controller = copy.copy(controller)
        controller.model = fast_model(controller.model)
    return controller


def _limits(runs: BatchRuns, n: int):
    if runs.effort_limit is None:
        return None
    limit = np.asarray(runs.effort_limit, dtype=float)
    limit = limit.T if limit.ndim == 2 else np.broadcast_to(limit[None, :], (n, runs.n_runs))
    return None if np.isinf(limit).all() else np.ascontiguousarray(limit)


class _Lane:
    """The state of one lane of runs through the loop."""

    def __init__(self, runs: BatchRuns, plant, disturbance, n: int, n_steps: int,
                 record: bool):
        self.engines = not isinstance(plant, ArmDynamics)
        self.q = np.ascontiguousarray(np.asarray(runs.q0, dtype=float).T)
        self.qd = np.ascontiguousarray(np.asarray(runs.qd0, dtype=float).T)
        shape = self.q.shape
        if self.engines:
            if disturbance is not None:
                raise ValueError('with engines as the plant, set the disturbance on each engine')
            for engine, q0, qd0 in zip(plant, runs.q0, runs.qd0):
                engine.reset(q0, qd0)
            self.plant = list(plant)
        else:
            self.plant = _Plant(plant, runs, disturbance, n)
            self.buffers = tuple(np.empty((4,) + shape) for _ in range(2)) \
                + tuple(np.empty((3,) + shape) for _ in range(2))
        self.diverged = np.zeros(shape[1], dtype=bool)
        self.diverged_at = np.full(shape[1], math.nan)
        self.record = {name: np.full((n_steps + 1, shape[1], n), math.nan)
                       for name in ('q', 'qd', 'tau', 'y', 'y_dot')} if record else {}

    def store(self, k: int, applied, ref):
        """Keep sample k of the trajectories."""
        r = self.record
        r['q'][k], r['qd'][k], r['tau'][k] = self.q.T, self.qd.T, applied.T
        r['y'][k], r['y_dot'][k] = ref.position, ref.velocity

    def advance(self, k: int, t: float, applied, period: float, substeps: int,
                max_speed: float):
        """Integrate period k under ``applied``; stop the runs that leave the finite states."""
        q, qd = self.q, self.qd
        if self.engines:
            q_new, qd_new = q.copy(), qd.copy()
            for i in np.nonzero(~self.diverged)[0]:
                q_new[:, i], qd_new[:, i], _ = self.plant[i].step(t, applied[:, i], period)
        else:
            q_new, qd_new = _rk4(self.plant, t, q, qd, applied, period / substeps,
                                 int(substeps), self.buffers)
        # a nan or inf speed fails the comparison: simulate's test without nan_to_num
        bad = ~(np.isfinite(q_new).all(axis=0) & (np.abs(qd_new).max(axis=0) <= max_speed))
        bad &= ~self.diverged
        if bad.any():
            self.diverged |= bad
            self.diverged_at[bad] = (k + 1) * period
        stopped = self.diverged
        if stopped.any():
            q_new[:, stopped], qd_new[:, stopped] = q[:, stopped], qd[:, stopped]
        self.q, self.qd = q_new, qd_new


def _simulate_lane(controller, reference, plant, runs: BatchRuns, n_steps: int, period: float,
                   substeps: int, disturbance, names, late: float, max_speed: float,
                   record: bool):
    n = runs.q0.shape[1]
    lane = _Lane(runs, plant, disturbance, n, n_steps, record)
    controller = _fast_controller(controller)
    limit = _limits(runs, n)
    commands = _Commands(runs.effects, lane.q.shape)
    online = OnlineMetrics(names, runs.n_runs, n, period, late,
                           0.0 if runs.radius is None else runs.radius)
    effects = runs.effects
    for k in range(n_steps + 1):
        t = k * period
        ref = reference.sample(t)
        seen_q, seen_qd = effects.sense(k, lane.q, lane.qd)
        tau = np.asarray(controller.torque(t, seen_q.T, seen_qd.T, ref)).T
        if limit is not None:
            tau = np.clip(tau, -limit, limit)
        applied = commands.push(k, tau)
        online.update(k, lane.q, lane.qd, np.asarray(ref.position)[:, None], applied)
        if record:
            lane.store(k, applied, ref)
        if k < n_steps:
            lane.advance(k, t, applied, period, substeps, max_speed)
    out = online.result(lane.diverged)
    if record:
        t = np.arange(n_steps + 1, dtype=float) * period
        out.update(recorded_metrics(names, t, lane.record['tau'], lane.diverged))
    return out, lane.diverged, lane.diverged_at, lane.record, lane.q.T, lane.qd.T


def _joined(parts, n_steps: int, period: float, names) -> BatchResult:
    metrics = {name: np.concatenate([p[0][name] for p in parts]) for name in parts[0][0]}
    diverged = np.concatenate([p[1] for p in parts])
    diverged_at = np.concatenate([p[2] for p in parts])
    if 'diverged' in names:
        metrics['diverged'] = diverged
    if 'diverged_at' in names:
        metrics['diverged_at'] = diverged_at
    record = {name: np.concatenate([p[3][name] for p in parts], axis=1)
              for name in parts[0][3]}
    t = np.arange(n_steps + 1, dtype=float) * period
    return BatchResult(metrics, diverged, diverged_at, t, record,
                       np.concatenate([p[4] for p in parts]),
                       np.concatenate([p[5] for p in parts]))
