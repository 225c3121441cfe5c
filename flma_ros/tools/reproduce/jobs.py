"""
reproduce's runs as independent jobs on sweep's machinery: Dask workers, or this process.

Every run of reproduce is independent of the others, so they are collected as jobs
(``Jobs``) and run together on ``sweep``'s executor (``flma_ros.tools.sweep.cluster``:
a LocalCluster on this machine's cores by default, ``--workers 0`` in process). The
sampled runs of the proposed controller on the model plant (Figs. 2-3 with and without
sin t, and the plants with masses and inertias x0.8, x1.2) go through the batch
simulator as one batch (per-run eps, disturbance amplitude and plant); the Monte Carlo
box runs in batches of ``MC_PART`` states; each MuJoCo plant's scenarios run as a batch
of engines. The continuous-time runs (LSODA) and the baselines stay single runs of
``simulate_continuous`` and ``simulate``, one job each.
"""

import time

from flma_ros.arm.flma import ArmModel
from flma_ros.sim.batch import BatchRuns, simulate_batch
from flma_ros.sim.batch_model import BatchArmModel, PerRunGains
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.loop_effects import LoopEffects, run_keys
import numpy as np

#: Monte Carlo states per job (one lane of the batch simulator)
MC_PART = 1000


def run_settings(setup, law, disturbed: bool, duration: float) -> dict:
    """Return the ``settings`` ``simulate`` records for a sampled run of the model plant."""
    return {'controller': law.describe(), 'period': setup.period, 'delay': 0,
            'substeps': int(setup.substeps), 'integrator': 'rk4', 'duration': float(duration),
            'disturbance': Disturbance.paper().describe() if disturbed else None,
            'effort_limit': None}


def sampled_flma(setup, cases, duration: float) -> dict:
    """
    Simulate the proposed controller's sampled runs as one batch; return {key: result}.

    ``cases``: [(key, eps, disturbed, mass factor or None)]: the model plant, x(0) of
    eq. (160), the exact gain at the configured period, sin t where ``disturbed``.
    """
    laws = [setup.controller_for('feedback_linearization', eps) for _, eps, _, _ in cases]
    plants = [setup.model if factor is None else ArmModel(setup.model.params.scaled(
        factor - 1.0)) for _, _, _, factor in cases]
    n = len(cases)
    runs = BatchRuns(np.tile(setup.q0, (n, 1)), np.tile(setup.qd0, (n, 1)),
                     LoopEffects(run_keys(0, range(n)), setup.model.n_joints),
                     disturbance_amplitude=np.array([Disturbance.paper().amplitude if d else 0.0
                                                     for _, _, d, _ in cases]))
    result = simulate_batch(PerRunGains.from_controllers(laws), setup.reference,
                            BatchArmModel(plants), runs, duration, setup.period,
                            setup.substeps, Disturbance.paper(), metrics=('diverged',),
                            record=True)
    return {key: result.run(i, run_settings(setup, laws[i], disturbed, duration))
            for i, (key, _, disturbed, _) in enumerate(cases)}


def monte_carlo_part(setup, method: str, q0, qd0, duration: float):
    """Simulate Monte Carlo states at once; return their final errors and divergence."""
    started = time.perf_counter()
    controller = setup.controller_for(method, 0.01 if method == 'feedback_linearization'
                                      else None)
    runs = BatchRuns(q0, qd0, LoopEffects(run_keys(0, range(len(q0))), q0.shape[1]))
    result = simulate_batch(controller, setup.reference, setup.model, runs, duration,
                            setup.period, setup.substeps, metrics=('diverged',))
    y = setup.reference.sample(duration).position
    e = np.abs(result.q_final + result.qd_final - y).max(axis=-1)
    eta = np.abs(result.q_final - y).max(axis=-1)
    return e, eta, result.diverged, time.perf_counter() - started


def mujoco_batch(setup, engines, laws, duration: float):
    """Simulate one MuJoCo engine per run under the runs' laws; return the results."""
    n = len(engines)
    runs = BatchRuns(np.tile(setup.q0, (n, 1)), np.tile(setup.qd0, (n, 1)),
                     LoopEffects(run_keys(0, range(n)), setup.model.n_joints))
    result = simulate_batch(PerRunGains.from_controllers(laws), setup.reference, engines,
                            runs, duration, setup.period, metrics=('diverged',), record=True)
    out = []
    for i, (engine, law) in enumerate(zip(engines, laws)):
        settings = run_settings(setup, law, False, duration)
        settings['engine'] = engine.describe()
        settings['substeps'] = 1
        out.append(result.run(i, settings))
    return out


class Jobs:
    """
    Independent calls collected first and run together (``run``), largest first.

    ``add(key, fn, *args, cost=...)`` queues ``fn(*args)``; ``flma(key, eps, disturbed,
    factor)`` queues a sampled run of the proposed controller for the shared batch.
    """

    def __init__(self, setup, duration: float):
        self.setup, self.duration = setup, duration
        self.calls, self.cases = {}, []
        self.seconds = {}

    def add(self, key, fn, *args, cost: float = 1.0):
        """Queue ``fn(*args)`` under ``key``; ``cost`` orders the jobs (largest first)."""
        self.calls[key] = (cost, fn, args)

    def flma(self, key, eps: float, disturbed: bool, factor=None):
        """Queue a sampled run of the proposed controller on the model plant."""
        self.cases.append((key, eps, disturbed, factor))

    def run(self, executor) -> dict:
        """Run every job on ``executor`` (``sweep.cluster``); return {key: result}."""
        from flma_ros.tools.sweep.cluster import InProcess
        executor = executor or InProcess()
        if self.cases:
            self.add('flma batch', sampled_flma, self.setup, self.cases, self.duration,
                     cost=3.0 * len(self.cases) ** 0.5)
        order = sorted(self.calls, key=lambda k: -self.calls[k][0])
        timed = executor.gather([(_timed_call, (self.calls[k][1], self.calls[k][2]))
                                 for k in order])
        self.seconds = {k: seconds for k, (_, seconds) in zip(order, timed)}   # (wall, CPU)
        out = {k: result for k, (result, _) in zip(order, timed)}
        out.update(out.pop('flma batch', {}))
        return out


def _timed_call(fn, args):
    """Return (fn(*args), (its wall time, its CPU time) [s])."""
    started, cpu = time.perf_counter(), time.process_time()
    result = fn(*args)
    return result, (time.perf_counter() - started, time.process_time() - cpu)
