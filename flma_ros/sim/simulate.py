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


class CommandQueue:
    """
    Commands computed but not yet acting, for ``simulate``.

    With a fixed ``delay`` the command of period k acts over period k + delay (zero
    torque before the first one). With ``delays`` (a function of k, the jitter of
    ``flma_ros.sim.loop_effects``) the command of period j arrives at j + delays(j), and
    the newest arrived command acts; one overtaken by a newer one never does.
    """

    def __init__(self, delay: int = 0, delays=None):
        self.delay, self.delays = int(delay), delays
        self.pending = []                 # (arrival, period, torque), or torques (fixed)
        self.acting = None

    def push(self, k: int, tau: np.ndarray) -> np.ndarray:
        """Store the command of period k; return the torque that acts over period k."""
        if self.delays is None:
            self.pending.append(tau)
            return self.pending.pop(0) if len(self.pending) > self.delay else np.zeros_like(tau)
        self.pending.append((k + int(self.delays(k)), k, tau))
        arrived = [entry for entry in self.pending if entry[0] <= k]
        if arrived:
            newest = max(arrived, key=lambda entry: entry[1])
            if self.acting is None or newest[1] > self.acting[1]:
                self.acting = newest
            self.pending = [entry for entry in self.pending if entry[0] > k]
        return np.zeros_like(tau) if self.acting is None else self.acting[2]


def _whole(name: str, value, smallest: int):
    if isinstance(value, bool) or int(value) != value or value < smallest:
        raise ValueError(f'{name} must be a whole number >= {smallest}, got {value!r}')


def _checked(duration, period, integrator, delay, substeps, record_every, effort_limit):
    """Return the checked (duration, period, effort_limit), or raise ValueError naming one."""
    duration, period = positive('duration', duration), positive('period', period)
    if integrator not in INTEGRATORS:
        raise ValueError(f'unknown integrator {integrator!r}; use one of {", ".join(INTEGRATORS)}')
    _whole('delay', delay, 0)
    _whole('substeps', substeps, 1)
    _whole('record_every', record_every, 1)
    if effort_limit is not None:
        effort_limit = positive('effort_limit', effort_limit)
    return duration, period, effort_limit


def _initial(plant, q0, qd0, integrator, disturbance, substeps):
    """Return the checked initial state (q, qd), whether it is a batch, and reset an engine."""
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
    return q, qd, batch


class _Record:
    """The kept samples of a run: every ``record_every``-th and the last."""

    def __init__(self, n_steps: int, record_every: int, shape):
        self.keep = sorted(set(range(0, n_steps + 1, int(record_every))) | {n_steps})
        out_shape = (len(self.keep),) + shape
        self.rec = {name: np.full(out_shape, np.nan) for name in ('q', 'qd', 'tau', 'y', 'y_dot')}
        self.slot = 0

    def add(self, k: int, q, qd, applied, ref):
        """Keep sample k if it is one of the kept."""
        if self.slot < len(self.keep) and self.keep[self.slot] == k:
            rec, slot = self.rec, self.slot
            rec['q'][slot], rec['qd'][slot], rec['tau'][slot] = q, qd, applied
            rec['y'][slot], rec['y_dot'][slot] = ref.position, ref.velocity
            self.slot += 1

    def arrays(self, period: float):
        """Return t and the kept arrays."""
        used = slice(0, self.slot)
        rec = self.rec
        return (np.asarray(self.keep[:self.slot], dtype=float) * period, rec['q'][used],
                rec['qd'][used], rec['tau'][used], rec['y'][used], rec['y_dot'][used])


def _command(controller, t, q, qd, ref, alive, batch, effort_limit):
    """Return the (capped) torque the controller computes for the runs still alive."""
    tau = np.zeros_like(q)
    if alive.any():
        index = alive if batch else Ellipsis
        computed = controller.torque(t, q[index], qd[index], ref)
        if effort_limit is not None:
            computed = np.clip(computed, -effort_limit, effort_limit)
        tau[index] = computed
    return tau


def _advance(plant, t, q, qd, applied, period, substeps, disturbance, integrator, rtol,
             alive, batch):
    """Return the state after one period (an engine steps itself)."""
    if isinstance(plant, PlantEngine):
        q_new, qd_new, _ = plant.step(t, applied, period)
        return q_new, qd_new
    index = alive if batch else Ellipsis
    q_new, qd_new = q.copy(), qd.copy()
    q_new[index], qd_new[index] = integrate_period(plant, t, q[index], qd[index],
                                                   applied[index], period, substeps,
                                                   disturbance, integrator, rtol)
    return q_new, qd_new


def _stop_diverged(q, qd, q_new, qd_new, alive, diverged, max_speed, batch):
    """Return (q, qd, diverged, alive) after stopping the runs that left the finite states."""
    # a nan speed fails the comparison (the max of a row with a nan is nan)
    bad = ~(np.isfinite(q_new).all(axis=-1) & (np.abs(qd_new).max(axis=-1) <= max_speed))
    bad &= alive
    if np.any(bad):
        diverged = diverged | bad
        alive = alive & ~bad
        if batch:
            q_new[bad], qd_new[bad] = q[bad], qd[bad]
        else:
            q_new, qd_new = q, qd
    return q_new, qd_new, diverged, alive


def simulate(controller: Controller, reference, q0, qd0, duration: float,
             period: float = 1e-3, plant=None,
             disturbance: Optional[Disturbance] = None, delay: int = 0, substeps: int = 1,
             integrator: str = 'rk4', effort_limit: Optional[float] = None,
             record_every: int = 1, max_speed: float = 1e3,
             rtol: float = 1e-10, sensor=None, delays=None) -> SimulationResult:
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
    sensor : callable, optional
        ``sensor(k, q, qd) -> (q, qd)``: what the controller sees at period k (noise,
        quantisation: ``flma_ros.sim.loop_effects.single_run``); the true state by default.
    delays : callable, optional
        ``delays(k)``: the delay of the command of period k (jitter; the newest arrived
        command acts, see ``CommandQueue``); instead of ``delay``.

    """
    duration, period, effort_limit = _checked(duration, period, integrator, delay, substeps,
                                              record_every, effort_limit)
    if delays is not None and delay:
        raise ValueError('give delay or delays, not both')
    plant = plant if plant is not None else getattr(controller, 'model', ArmModel.paper())
    q, qd, batch = _initial(plant, q0, qd0, integrator, disturbance, substeps)
    n_steps = int(round(duration / period))
    record = _Record(n_steps, record_every, q.shape)
    diverged = np.zeros(q.shape[:-1], dtype=bool)
    alive = ~diverged
    queue = CommandQueue(delay, delays)
    for k in range(n_steps + 1):
        t = k * period
        ref = reference.sample(t)
        seen = (q, qd) if sensor is None else sensor(k, q, qd)
        applied = queue.push(k, _command(controller, t, *seen, ref, alive, batch, effort_limit))
        record.add(k, q, qd, applied, ref)
        if not alive.any():
            break
        if k == n_steps:
            continue
        q_new, qd_new = _advance(plant, t, q, qd, applied, period, substeps, disturbance,
                                 integrator, rtol, alive, batch)
        q, qd, diverged, alive = _stop_diverged(q, qd, q_new, qd_new, alive, diverged,
                                                max_speed, batch)
    settings = {'controller': controller.describe(), 'period': period, 'delay': int(delay),
                'substeps': int(substeps), 'integrator': integrator, 'duration': duration,
                'disturbance': None if disturbance is None else disturbance.describe(),
                'effort_limit': effort_limit,
                **({'engine': plant.describe()} if isinstance(plant, PlantEngine) else {})}
    return SimulationResult(*record.arrays(period), diverged if batch else bool(diverged),
                            settings)


def initial_state(position=None, velocity=None, *, n_joints: int):
    """
    Return (q0, qd0) for ``n_joints`` joints; by default the plant's x(0) of config/flma.yaml.

    The packaged x(0) is eq. (160)'s, one value for every joint; ``n_joints`` has no
    default (the arm's own count, ``model.n_joints``).
    """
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
    q0, qd0 = _continuous_start(plant, q0, qd0)
    law = _capped_law(controller, reference, effort_limit)
    t, x, diverged = _solve_continuous(_closed_loop(plant, law, disturbance), q0, qd0, duration,
                                       output_period, method, rtol, atol, max_step, max_speed)
    joints = plant.n_joints
    q, qd = x[:, :joints], x[:, joints:]
    ref = reference.sample(t)
    tau = law(t, q, qd) if t.size else np.zeros((0, joints))
    settings = {'controller': controller.describe(), 'period': None, 'delay': 0,
                'integrator': f'solve_ivp:{method}', 'rtol': rtol, 'atol': atol,
                'max_step': None if not math.isfinite(max_step) else max_step,
                'output_period': output_period, 'duration': duration,
                'disturbance': None if disturbance is None else disturbance.describe(),
                'effort_limit': effort_limit}
    return SimulationResult(t, q, qd, np.asarray(tau, dtype=float), np.asarray(ref.position),
                            np.asarray(ref.velocity), bool(diverged), settings)


def _continuous_start(plant, q0, qd0):
    """Return the checked initial state of one continuous-time run."""
    q0 = np.array(q0, dtype=float)
    qd0 = np.array(qd0, dtype=float)
    joints = plant.n_joints
    if q0.shape != (joints,) or qd0.shape != (joints,):
        raise ValueError(f'q0 and qd0 must both have shape ({joints},), got {q0.shape} and '
                         f'{qd0.shape}')
    if not (np.isfinite(q0).all() and np.isfinite(qd0).all()):
        raise ValueError('initial state contains non-finite values')
    return q0, qd0


def _capped_law(controller, reference, effort_limit):
    """Return tau(t, q, qd): the law on the reference, clipped to the effort limit."""
    def law(t, q, qd):
        tau = controller.torque(t, q, qd, reference.sample(t))
        return tau if effort_limit is None else np.clip(tau, -effort_limit, effort_limit)
    return law


def _closed_loop(plant, law, disturbance):
    """Return the right-hand side x' of the continuous closed loop, x = [q, qd]."""
    joints = plant.n_joints

    def rhs(t, x):
        q, qd = x[:joints], x[joints:]
        q_dot, qd_dot = qd, plant.forward_dynamics(q, qd, law(t, q, qd))   # eqs. (92), (163)
        if disturbance is not None:
            w = disturbance.state_rate(t)                                  # eqs. (111)-(112)
            q_dot, qd_dot = q_dot + w[0::2], qd_dot + w[1::2]
        return np.concatenate([q_dot, qd_dot])
    return rhs


def _solve_continuous(rhs, q0, qd0, duration, output_period, method, rtol, atol, max_step,
                      max_speed):
    """Return (t, x, diverged) of the closed loop sampled every ``output_period``."""
    joints = q0.size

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
    return t, x, diverged
