"""
The realtime loop offline: commands that reach the plant periods late, the schedule, prediction.

``run_delayed_loop`` is the plant node's realtime cycle with the transport
replaced by a lag per state: the commands answering state k reach the plant
``lags[k]`` periods later (0: in time for period k), in the order they were
sent, as a reliable DDS writer delivers them. The plant decides each period
as the node does (``flma_ros.loop.plant_cycle.PlantCycle``: the command its
schedule chooses, refused with ``limit`` when its residual delay is beyond
the controller's limit: it brakes for that period); the controller answers
every state with a ``Predictor`` of horizon ``horizon``: a number of periods
(0: none), or a ``Horizon`` that the plant's lag report updates every
``report`` periods (p99 of the last second's lags, as the plant node's
/diagnostics say it; at once, but not within ``report`` / 10 periods of the
last, when it grew, as the plant node does) and that each state's applied
torque raises (as the controller node does it). As in the plant node, the clock starts with the
answer to state 0, so that period 0 has its command whatever the lag. Used
by the tests and ``bench/bench_delay.py``.
"""

from typing import NamedTuple, Optional

from flma_ros.control.base import Controller
from flma_ros.control.prediction import Horizon, Predictor
from flma_ros.loop.plant_cycle import PlantCycle
from flma_ros.loop.schedule import BRAKE, COMMAND, PeriodCounts
from flma_ros.sim.model_engine import integrate_period
from flma_ros.sim.simulate import SimulationResult
import numpy as np


class DelayedRun(NamedTuple):
    """A run of ``run_delayed_loop``: the trajectories and how its periods were integrated."""

    result: SimulationResult
    counts: PeriodCounts
    horizons: np.ndarray            # the horizon each state was answered with


def _lag(lags, k: int) -> int:
    if np.ndim(lags) == 0:
        return int(lags)
    return int(lags[min(k, len(lags) - 1)])


def _law(controller: Controller, reference, period: float, effort_limit: Optional[float]):
    """Return the predictor's law: the torque at the start of period j, clipped."""
    def law(j, q, qd):
        t = j * period
        tau = controller.torque(t, q, qd, reference.sample(t))
        return tau if effort_limit is None else np.clip(tau, -effort_limit, effort_limit)
    return law


def _integrate(plant, decision, t: float, q, qd, period: float, substeps: int):
    """Return (torque, q, qd) after one period as the plant integrates ``decision``."""
    if decision.action == BRAKE:                 # the joints stop and hold
        return np.zeros_like(q), q, np.zeros_like(qd)
    tau = decision.tau if decision.action == COMMAND else np.zeros_like(q)
    return (tau,) + tuple(integrate_period(plant, t, q, qd, tau, period, substeps))


def run_delayed_loop(controller: Controller, reference, q0, qd0, duration: float,
                     period: float, lags=0, horizon=0, limit: Optional[int] = None,
                     plant=None, substeps: int = 1, effort_limit: Optional[float] = None,
                     max_speed: float = 1e3, report: int = 200) -> DelayedRun:
    """
    Simulate the realtime loop with late commands; return the run and its period counts.

    Parameters
    ----------
    controller, reference, q0, qd0, duration, period
        As ``flma_ros.sim.simulate.simulate`` (one run).
    lags : int or sequence of int
        Periods between state k and the arrival of its commands (one value: all).
    horizon : int or Horizon
        The controller's prediction horizon (0: the command is for the state's
        period), or the ``Horizon`` that chooses it.
    limit : int, optional
        The plant refuses a command whose residual delay is beyond this (brakes).
    plant : ArmDynamics, optional
        The simulated arm (the controller's model by default).
    substeps : int
        RK4 steps per period, of the plant and of the controller's prediction.
    effort_limit : float, optional
        Torques are clipped to +-effort_limit [N m] by the controller.
    max_speed : float
        A joint speed beyond this [rad/s] stops the run as diverged.
    report : int
        Periods between the plant's lag reports (a ``Horizon`` only).

    """
    model = controller.model
    plant = plant if plant is not None else model
    n_steps = int(round(duration / period))
    predictor = Predictor(_law(controller, reference, period, effort_limit), model, period,
                          substeps)
    chooser = horizon if isinstance(horizon, Horizon) else None
    cycle = PlantCycle(1.0 / period, lead=n_steps + 1000)
    cycle.limit = limit
    in_flight = []                               # (arrival period, acts, tau, answers), in order
    q, qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
    rec = {name: np.full((n_steps + 1, q.size), np.nan) for name in ('q', 'qd', 'tau')}
    horizons = np.zeros(n_steps, dtype=int)
    diverged, arrival, tau, reported = False, 0, None, 0
    for k in range(n_steps + 1):
        rec['q'][k], rec['qd'][k] = q, qd
        if k == n_steps:
            break
        if chooser is not None:
            if k - reported >= report or (k - reported >= report // 10 and cycle.lag_grew()):
                chooser.update(cycle.statistics()['answer_lag_p99'], k * period)
                reported = k
            if tau is not None:
                chooser.raise_for(predictor.late_delay(k - 1, tau))
        horizons[k] = chooser.value if chooser is not None else int(horizon)
        arrival = max(arrival, 0 if k == 0 else k + _lag(lags, k))    # in order; clock: state 0
        sent = predictor.answer(k, q, qd, horizons[k])
        in_flight += [(arrival, acts, u, k) for acts, u in sent]
        while in_flight and in_flight[0][0] <= k:
            first, acts, u, answers = in_flight.pop(0)
            cycle.receive(u, answers, acts, first)
        tau, q_new, qd_new = _integrate(plant, cycle.choose(k), k * period, q, qd, period,
                                        substeps)
        rec['tau'][k] = tau
        if not (np.isfinite(q_new).all() and np.isfinite(qd_new).all()
                and np.abs(qd_new).max() <= max_speed):
            diverged = True
            break
        q, qd = q_new, qd_new
    last = k + 1
    t = np.arange(last) * period
    ref = reference.sample(t)
    result = SimulationResult(t, rec['q'][:last], rec['qd'][:last], rec['tau'][:last],
                              np.asarray(ref.position), np.asarray(ref.velocity), diverged,
                              {'controller': controller.describe(), 'period': period,
                               'limit': limit, 'duration': duration})
    return DelayedRun(result, cycle.periods, horizons[:last])
