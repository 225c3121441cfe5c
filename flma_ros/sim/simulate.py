"""
Closed-loop simulation of the FLMA with a sampled controller.

The controller samples the state every ``period`` seconds and its torque is
held (zero-order hold), optionally ``delay`` whole periods late. The plant is
integrated between samples with fixed-step RK4 substeps (fast) or scipy's
``solve_ivp`` (reference accuracy). The plant may differ from the
controller's model (uncertainty) and may be disturbed as in eqs. (111)-(112).
"""

from dataclasses import dataclass, field
import math
from typing import Optional

from flma_ros.arm.flma import ArmModel
from flma_ros.control.base import Controller
from flma_ros.params import PlantSettings
from flma_ros.params.checks import per_joint, positive
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.engine import PlantEngine
from flma_ros.sim.model_engine import integrate_period
import numpy as np
from scipy.integrate import solve_ivp

INTEGRATORS = ('rk4', 'solve_ivp')


@dataclass
class SimulationResult:
    """
    Sampled trajectories of a closed-loop run.

    Arrays have time first: ``t`` (K,), ``q``, ``qd``, ``tau`` and the
    reference (K, n) for one run or (K, N, n) for a batch (n joints). ``tau[k]`` is the
    torque held from ``t[k]`` on. ``diverged`` (N,) or bool marks runs stopped
    by a non-finite state or a speed beyond ``max_speed``.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    reference_position: np.ndarray
    reference_velocity: np.ndarray
    diverged: np.ndarray
    settings: dict = field(default_factory=dict)

    @property
    def output(self) -> np.ndarray:
        """Return sigma = theta + theta' (eqs. 113-116)."""
        return self.q + self.qd


def simulate(controller: Controller, reference, q0, qd0, duration: float,
             period: float = 1e-3, plant=None,
             disturbance: Optional[Disturbance] = None, delay: int = 0, substeps: int = 1,
             integrator: str = 'rk4', effort_limit: Optional[float] = None,
             record_every: int = 1, max_speed: float = 1e3,
             rtol: float = 1e-10) -> SimulationResult:
    """
    Simulate the sampled closed loop from (q0, qd0) for ``duration`` seconds.

    Parameters
    ----------
    controller : Controller
        Computes the torque from the sampled state.
    reference : object with ``sample(t)``
        The reference (see ``flma_ros.control.reference``).
    q0, qd0 : array_like, shape (n,) or (N, n)
        Initial state; a batch simulates N runs at once.
    duration, period : float
        Simulated time and control period T [s].
    plant : ArmDynamics or PlantEngine, optional
        The simulated arm; the controller's model (or the paper's) by default.
        A model (``ArmModel``, ``PinocchioModel``) is integrated here; an engine
        (``flma_ros.sim``: MuJoCo, ...) steps itself, with its own
        substeps and disturbance, one run at a time.
    disturbance : Disturbance, optional
        theta_noise added to the state rates.
    delay : int
        Periods between sampling the state and applying the torque computed from it.
    substeps : int
        RK4 steps per period.
    integrator : {'rk4', 'solve_ivp'}
        ``solve_ivp`` uses DOP853 with ``rtol`` between samples (one run only).
    effort_limit : float, optional
        Torques are clipped to +-effort_limit [N m].
    record_every : int
        Keep every n-th sample (the last sample is always kept).
    max_speed : float
        A run whose joint speed exceeds this [rad/s] is stopped as diverged.
    rtol : float
        Tolerance of ``solve_ivp``.

    """
    duration, period = positive('duration', duration), positive('period', period)
    if integrator not in INTEGRATORS:
        raise ValueError(f'unknown integrator {integrator!r}; use one of {", ".join(INTEGRATORS)}')
    for name, value in (('delay', delay), ('substeps', substeps), ('record_every', record_every)):
        if isinstance(value, bool) or int(value) != value or value < (0 if name == 'delay' else 1):
            raise ValueError(f'{name} must be a whole number '
                             f'{">= 0" if name == "delay" else ">= 1"}, got {value!r}')
    if effort_limit is not None:
        effort_limit = positive('effort_limit', effort_limit)
    plant = plant if plant is not None else getattr(controller, 'model', ArmModel.paper())
    engine = isinstance(plant, PlantEngine)
    n = plant.n_joints
    q = np.array(q0, dtype=float)
    qd = np.array(qd0, dtype=float)
    if q.shape != qd.shape or q.shape[-1:] != (n,) or q.ndim not in (1, 2):
        raise ValueError(f'q0 and qd0 must both have shape ({n},) or (N, {n}), '
                         f'got {q.shape} and {qd.shape}')
    if not (np.isfinite(q).all() and np.isfinite(qd).all()):
        raise ValueError('initial state contains non-finite values')
    batch = q.ndim == 2
    if batch and integrator == 'solve_ivp':
        raise ValueError('integrator solve_ivp simulates one run at a time')
    if engine:
        if batch:
            raise ValueError(f'a {plant.kind} engine simulates one run at a time')
        if disturbance is not None or substeps != 1 or integrator != 'rk4':
            raise ValueError('with an engine as the plant, set its disturbance, substeps '
                             'and integrator on the engine')
        plant.reset(q, qd)
    n_steps = int(round(duration / period))

    keep = sorted(set(range(0, n_steps + 1, int(record_every))) | {n_steps})
    out_shape = (len(keep),) + q.shape
    rec = {name: np.full(out_shape, np.nan) for name in ('q', 'qd', 'tau', 'y', 'y_dot')}
    diverged = np.zeros(q.shape[:-1], dtype=bool)
    alive = ~diverged
    pending = []                              # torques computed but not yet applied (delay)
    slot = 0
    for k in range(n_steps + 1):
        t = k * period
        ref = reference.sample(t)
        tau = np.zeros_like(q)
        if alive.any():
            index = alive if batch else Ellipsis
            computed = controller.torque(t, q[index], qd[index], ref)
            if effort_limit is not None:
                computed = np.clip(computed, -effort_limit, effort_limit)
            tau[index] = computed
        pending.append(tau)
        applied = pending.pop(0) if len(pending) > delay else np.zeros_like(q)
        if slot < len(keep) and keep[slot] == k:
            rec['q'][slot], rec['qd'][slot], rec['tau'][slot] = q, qd, applied
            rec['y'][slot], rec['y_dot'][slot] = ref.position, ref.velocity
            slot += 1
        if k == n_steps or not alive.any():
            if not alive.any():
                break
            continue
        index = alive if batch else Ellipsis
        q_new, qd_new = q.copy(), qd.copy()
        if engine:
            q_new, qd_new, _ = plant.step(t, applied, period)
        else:
            q_new[index], qd_new[index] = integrate_period(plant, t, q[index], qd[index],
                                                           applied[index], period, substeps,
                                                           disturbance, integrator, rtol)
        bad = ~(np.isfinite(q_new).all(axis=-1) & np.isfinite(qd_new).all(axis=-1)
                & (np.nan_to_num(np.abs(qd_new), nan=np.inf).max(axis=-1) <= max_speed))
        bad &= alive
        if np.any(bad):
            diverged = diverged | bad
            alive = alive & ~bad
            if batch:
                q_new[bad], qd_new[bad] = q[bad], qd[bad]
            else:
                q_new, qd_new = q, qd
        q, qd = q_new, qd_new
    settings = {'controller': controller.describe(), 'period': period, 'delay': int(delay),
                'substeps': int(substeps), 'integrator': integrator, 'duration': duration,
                'disturbance': None if disturbance is None else disturbance.describe(),
                'effort_limit': effort_limit}
    if engine:
        settings['engine'] = plant.describe()
    used = slice(0, slot)
    return SimulationResult(np.asarray(keep[:slot], dtype=float) * period,
                            rec['q'][used], rec['qd'][used], rec['tau'][used],
                            rec['y'][used], rec['y_dot'][used],
                            diverged if batch else bool(diverged), settings)


def initial_state(position=None, velocity=None, n_joints: int = 4):
    """Return (q0, qd0) for n joints; by default the plant's x(0) of config/flma.yaml (eq. 160)."""
    plant = PlantSettings.default()
    position = plant.initial_position if position is None else position
    velocity = plant.initial_velocity if velocity is None else velocity
    return (per_joint('initial position', position, n_joints=n_joints),
            per_joint('initial velocity', velocity, n_joints=n_joints))


CONTINUOUS_METHODS = ('Radau', 'BDF', 'LSODA', 'DOP853', 'RK45')


def simulate_continuous(controller: Controller, reference, q0, qd0, duration: float,
                        plant: Optional[ArmModel] = None,
                        disturbance: Optional[Disturbance] = None,
                        output_period: float = 1e-4, method: str = 'Radau',
                        rtol: float = 1e-10, atol: float = 1e-12, max_step: float = math.inf,
                        effort_limit: Optional[float] = None,
                        max_speed: float = 1e3) -> SimulationResult:
    """
    Simulate the continuous-time closed loop: the law evaluated inside the integrator.

    The paper's controller (eq. 163) is a continuous-time law and the paper
    names no sampling rate; this is its closed loop without sampling. With
    eps = 0.01 the sigma loop has the time constant eps / alpha = 0.2 ms, so
    the default integrator is the implicit, stiffly stable Radau IIA.

    Parameters
    ----------
    controller : Controller
        Evaluated at every right-hand-side call of the integrator.
    reference : object with ``sample(t)``
        The reference (see ``flma_ros.control.reference``).
    q0, qd0 : array_like, shape (n,)
        Initial state (one run).
    duration : float
        Simulated time [s].
    plant : ArmModel, optional
        The simulated arm; the controller's model (or the paper's) by default.
    disturbance : Disturbance, optional
        theta_noise added to the state rates (eqs. 111-112).
    output_period : float
        Spacing of the recorded samples [s]; the torque is the law evaluated there.
    method : {'Radau', 'BDF', 'LSODA', 'DOP853', 'RK45'}
        ``scipy.integrate.solve_ivp`` method.
    rtol, atol, max_step : float
        Integrator tolerances and largest step.
    effort_limit : float, optional
        Torques are clipped to +-effort_limit [N m].
    max_speed : float
        The run stops as diverged when a joint speed exceeds this [rad/s].

    """
    duration = positive('duration', duration)
    output_period = positive('output_period', output_period)
    if method not in CONTINUOUS_METHODS:
        raise ValueError(f'unknown method {method!r}; use one of {", ".join(CONTINUOUS_METHODS)}')
    if effort_limit is not None:
        effort_limit = positive('effort_limit', effort_limit)
    plant = plant if plant is not None else getattr(controller, 'model', ArmModel.paper())
    q0 = np.array(q0, dtype=float)
    qd0 = np.array(qd0, dtype=float)
    joints = plant.n_joints
    if q0.shape != (joints,) or qd0.shape != (joints,):
        raise ValueError(f'q0 and qd0 must both have shape ({joints},), got {q0.shape} and '
                         f'{qd0.shape}')
    if not (np.isfinite(q0).all() and np.isfinite(qd0).all()):
        raise ValueError('initial state contains non-finite values')

    def law(t, q, qd):
        tau = controller.torque(t, q, qd, reference.sample(t))
        return tau if effort_limit is None else np.clip(tau, -effort_limit, effort_limit)

    def rhs(t, x):
        q, qd = x[:joints], x[joints:]
        q_dot, qd_dot = qd, plant.forward_dynamics(q, qd, law(t, q, qd))   # eqs. (92), (163)
        if disturbance is not None:
            w = disturbance.state_rate(t)                                  # eqs. (111)-(112)
            q_dot, qd_dot = q_dot + w[0::2], qd_dot + w[1::2]
        return np.concatenate([q_dot, qd_dot])

    def too_fast(t, x):
        return max_speed - np.max(np.abs(x[joints:]))

    too_fast.terminal = True
    n = int(round(duration / output_period))
    grid = np.arange(n + 1) * output_period
    grid[-1] = min(grid[-1], duration)
    diverged = False
    try:
        sol = solve_ivp(rhs, (0.0, float(grid[-1])), np.concatenate([q0, qd0]), method=method,
                        t_eval=grid, rtol=rtol, atol=atol, max_step=max_step, events=too_fast)
        diverged = sol.status != 0
        t, x = sol.t, sol.y.T
    except ValueError:                      # a non-finite state reached the model
        diverged = True
        t, x = grid[:1], np.concatenate([q0, qd0])[None, :]
    if not np.isfinite(x).all():
        diverged = True
        good = np.isfinite(x).all(axis=1)
        t, x = t[good], x[good]
    q, qd = x[:, :joints], x[:, joints:]
    ref = reference.sample(t)
    tau = controller.torque(t, q, qd, ref) if t.size else np.zeros((0, joints))
    if effort_limit is not None:
        tau = np.clip(tau, -effort_limit, effort_limit)
    settings = {'controller': controller.describe(), 'period': None, 'delay': 0,
                'integrator': f'solve_ivp:{method}', 'rtol': rtol, 'atol': atol,
                'max_step': None if not math.isfinite(max_step) else max_step,
                'output_period': output_period, 'duration': duration,
                'disturbance': None if disturbance is None else disturbance.describe(),
                'effort_limit': effort_limit}
    return SimulationResult(t, q, qd, np.asarray(tau, dtype=float), np.asarray(ref.position),
                            np.asarray(ref.velocity), bool(diverged), settings)
