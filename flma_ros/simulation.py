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
from typing import Optional, Sequence

from flma_ros.control.base import Controller
from flma_ros.model import ArmModel
from flma_ros.validation import per_joint, positive
import numpy as np
from scipy.integrate import solve_ivp

N_STATES = 8
INTEGRATORS = ('rk4', 'solve_ivp')


@dataclass(frozen=True)
class Disturbance:
    """
    theta_noise: amplitude sin(frequency t + phase) added to chosen state rates.

    ``channels`` index the paper's state x = [th1, th1', th2, th2', ...]; the
    paper (eqs. 111-112) adds sin t to x1' and x3' (indices 0 and 2): each
    channel j is the unit vector q_j* and theta_noise_j the same sinusoid.
    """

    amplitude: float = 1.0
    frequency: float = 1.0
    phase: float = 0.0
    channels: Sequence[int] = (0, 2)

    def __post_init__(self):
        """Validate the settings."""
        for name in ('amplitude', 'frequency', 'phase'):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f'disturbance {name} must be finite, got {value}')
            object.__setattr__(self, name, value)
        channels = tuple(int(c) for c in self.channels)
        if not channels or any(c < 0 or c >= N_STATES for c in channels) \
                or len(set(channels)) != len(channels):
            raise ValueError(f'disturbance channels must be distinct state indices 0..7, '
                             f'got {list(self.channels)}')
        object.__setattr__(self, 'channels', channels)

    @classmethod
    def paper(cls) -> 'Disturbance':
        """Return the paper's theta_noise: sin t on x1' and x3' (eqs. 111-112)."""
        return cls()

    @classmethod
    def from_mapping(cls, settings) -> Optional['Disturbance']:
        """
        Build from parameter-file settings; ``type: none`` gives None.

        ``{'type': 'paper', 'amplitude': 1.0, 'frequency': 1.0}`` is the paper's
        theta_noise; ``channels`` (state indices) may be given too.
        """
        options = dict(settings or {})
        kind = options.pop('type', 'none')
        if kind == 'none':
            return None
        if kind != 'paper':
            raise ValueError(f"unknown disturbance type {kind!r}; use 'none' or 'paper'")
        unknown = sorted(set(options) - {'amplitude', 'frequency', 'phase', 'channels'})
        if unknown:
            raise ValueError(f'unknown disturbance setting(s): {", ".join(unknown)}')
        return cls(**options)

    @property
    def q_star(self) -> np.ndarray:
        """Return the noise-adjoint vectors q_j* as columns, shape (8, p)."""
        q_star = np.zeros((N_STATES, len(self.channels)))
        q_star[list(self.channels), range(len(self.channels))] = 1.0
        return q_star

    def sup_norm(self) -> float:
        """Return sup_t ||theta_noise(t)|| = |amplitude| sqrt(p)."""
        return abs(self.amplitude) * math.sqrt(len(self.channels))

    def state_rate(self, t: float) -> np.ndarray:
        """Return sum_j q_j* theta_noise_j(t), shape (8,)."""
        rate = np.zeros(N_STATES)
        rate[list(self.channels)] = self.amplitude * math.sin(self.frequency * t + self.phase)
        return rate

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'amplitude': self.amplitude, 'frequency': self.frequency, 'phase': self.phase,
                'channels': list(self.channels)}


@dataclass
class SimulationResult:
    """
    Sampled trajectories of a closed-loop run.

    Arrays have time first: ``t`` (K,), ``q``, ``qd``, ``tau`` and the
    reference (K, 4) for one run or (K, N, 4) for a batch. ``tau[k]`` is the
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


def _rk4(rhs, t, q, qd, h, steps):
    """Advance q, qd by ``steps`` RK4 steps of length h."""
    for i in range(steps):
        ti = t + i * h
        k1q, k1v = rhs(ti, q, qd)
        k2q, k2v = rhs(ti + 0.5 * h, q + 0.5 * h * k1q, qd + 0.5 * h * k1v)
        k3q, k3v = rhs(ti + 0.5 * h, q + 0.5 * h * k2q, qd + 0.5 * h * k2v)
        k4q, k4v = rhs(ti + h, q + h * k3q, qd + h * k3v)
        q = q + h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        qd = qd + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return q, qd


def integrate_period(plant: ArmModel, t: float, q, qd, tau, period: float, substeps: int = 1,
                     disturbance: Optional[Disturbance] = None, integrator: str = 'rk4',
                     rtol: float = 1e-10):
    """
    Advance the arm over one control period with the torque held at ``tau``.

    Returns the new (q, qd). The plant node and ``simulate`` both step with this.
    """
    def rhs(s, q_, qd_):
        q_dot = qd_
        qd_dot = plant.forward_dynamics(q_, qd_, tau)
        if disturbance is not None:
            w = disturbance.state_rate(s)
            q_dot = q_dot + w[0::2]
            qd_dot = qd_dot + w[1::2]
        return q_dot, qd_dot

    if integrator == 'solve_ivp':
        sol = solve_ivp(lambda s, x: np.concatenate(rhs(s, x[:4], x[4:])), (t, t + period),
                        np.concatenate([q, qd]), method='DOP853', rtol=rtol, atol=rtol)
        return sol.y[:4, -1], sol.y[4:, -1]
    return _rk4(rhs, t, q, qd, period / substeps, int(substeps))


def simulate(controller: Controller, reference, q0, qd0, duration: float,
             period: float = 1e-3, plant: Optional[ArmModel] = None,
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
    q0, qd0 : array_like, shape (4,) or (N, 4)
        Initial state; a batch simulates N runs at once.
    duration, period : float
        Simulated time and control period T [s].
    plant : ArmModel, optional
        The simulated arm; the controller's model (or the paper's) by default.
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
    q = np.array(q0, dtype=float)
    qd = np.array(qd0, dtype=float)
    if q.shape != qd.shape or q.shape[-1:] != (4,) or q.ndim not in (1, 2):
        raise ValueError(f'q0 and qd0 must both have shape (4,) or (N, 4), '
                         f'got {q.shape} and {qd.shape}')
    if not (np.isfinite(q).all() and np.isfinite(qd).all()):
        raise ValueError('initial state contains non-finite values')
    batch = q.ndim == 2
    if batch and integrator == 'solve_ivp':
        raise ValueError('integrator solve_ivp simulates one run at a time')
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
    used = slice(0, slot)
    return SimulationResult(np.asarray(keep[:slot], dtype=float) * period,
                            rec['q'][used], rec['qd'][used], rec['tau'][used],
                            rec['y'][used], rec['y_dot'][used],
                            diverged if batch else bool(diverged), settings)


def initial_state(position=(1.0, 1.0, 1.0, 1.0), velocity=(0.0, 0.0, 0.0, 0.0)):
    """Return (q0, qd0), by default x(0) = [1 0 1 0 1 0 1 0] of eq. (160)."""
    return per_joint('initial position', position), per_joint('initial velocity', velocity)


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
    q0, qd0 : array_like, shape (4,)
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
    if q0.shape != (4,) or qd0.shape != (4,):
        raise ValueError(f'q0 and qd0 must both have shape (4,), got {q0.shape} and {qd0.shape}')
    if not (np.isfinite(q0).all() and np.isfinite(qd0).all()):
        raise ValueError('initial state contains non-finite values')

    def law(t, q, qd):
        tau = controller.torque(t, q, qd, reference.sample(t))
        return tau if effort_limit is None else np.clip(tau, -effort_limit, effort_limit)

    def rhs(t, x):
        q, qd = x[:4], x[4:]
        q_dot, qd_dot = qd, plant.forward_dynamics(q, qd, law(t, q, qd))   # eqs. (92), (163)
        if disturbance is not None:
            w = disturbance.state_rate(t)                                  # eqs. (111)-(112)
            q_dot, qd_dot = q_dot + w[0::2], qd_dot + w[1::2]
        return np.concatenate([q_dot, qd_dot])

    def too_fast(t, x):
        return max_speed - np.max(np.abs(x[4:]))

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
    q, qd = x[:, :4], x[:, 4:]
    ref = reference.sample(t)
    tau = controller.torque(t, q, qd, ref) if t.size else np.zeros((0, 4))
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
