"""
``model``: the plant integrated from a dynamics model (the closed form or Pinocchio).

Fixed-step RK4 over each period (``integrate_period``, which ``simulate`` uses too),
``substeps`` steps per period, with the disturbance added to the state rates
as in eqs. (111)-(112). Model uncertainty is a model with scaled masses and
inertias: ``ModelEngine(model.scaled(0.2), ...)``.
"""

from typing import Optional

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.engine import EngineStep, PlantEngine
import numpy as np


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


def integrate_period(plant: ArmDynamics, t: float, q, qd, tau, period: float,
                     substeps: int = 1, disturbance: Optional[Disturbance] = None,
                     integrator: str = 'rk4', rtol: float = 1e-10):
    """
    Advance the arm over one control period with the torque held at ``tau``.

    Returns the new (q, qd). The plant node and ``simulate`` both step with this.
    """
    n = plant.n_joints
    if disturbance is not None and disturbance.n_states != 2 * n:
        raise ValueError(f'the disturbance acts on {disturbance.n_states} states, '
                         f'the arm has {2 * n}')

    def rhs(s, q_, qd_):
        q_dot = qd_
        qd_dot = plant.forward_dynamics(q_, qd_, tau)
        if disturbance is not None:
            w = disturbance.state_rate(s)
            q_dot = q_dot + w[0::2]
            qd_dot = qd_dot + w[1::2]
        return q_dot, qd_dot

    if integrator == 'solve_ivp':
        from scipy.integrate import solve_ivp   # 0.5 s to import: not in every node's start
        sol = solve_ivp(lambda s, x: np.concatenate(rhs(s, x[:n], x[n:])), (t, t + period),
                        np.concatenate([q, qd]), method='DOP853', rtol=rtol, atol=rtol)
        return sol.y[:n, -1], sol.y[n:, -1]
    return _rk4(rhs, t, q, qd, period / substeps, int(substeps))


class ModelEngine(PlantEngine):
    """
    The arm integrated from ``model``.

    Parameters
    ----------
    model : ArmDynamics
        The plant's dynamics (``ArmModel`` or ``PinocchioModel``).
    substeps : int
        RK4 steps per control period.
    disturbance : flma_ros.sim.disturbance.Disturbance, optional
        theta_noise added to the state rates.
    effort_limit : float or sequence, optional
        Torque cap per joint (inf: none); none by default.

    """

    kind = 'model'

    def __init__(self, model: ArmDynamics, substeps: int, disturbance=None,
                 effort_limit=None):
        if not isinstance(model, ArmDynamics):
            raise ValueError(f'model must be an ArmDynamics, got {type(model).__name__}')
        super().__init__(model.n_joints, model.joint_names, effort_limit)
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f'substeps must be a whole number >= 1, got {substeps!r}')
        self.model = model
        self.substeps = int(substeps)
        self.disturbance = disturbance
        self._q = np.zeros(self.n_joints)
        self._qd = np.zeros(self.n_joints)

    def reset(self, q, qd) -> None:
        """Set the state."""
        self._q, self._qd = self._vector('q', q), self._vector('qd', qd)

    @property
    def state(self):
        """Return (q, qd), copies."""
        return self._q.copy(), self._qd.copy()

    def step(self, t: float, tau, period: float) -> EngineStep:
        """Integrate one period with the capped torque held."""
        applied = self.applied_torque(tau)
        self._q, self._qd = integrate_period(self.model, t, self._q, self._qd, applied, period,
                                             self.substeps, self.disturbance)
        return EngineStep(self._q.copy(), self._qd.copy(), applied)

    def describe(self) -> dict:
        """Return the settings as plain data."""
        out = super().describe()
        out.update(substeps=self.substeps, integrator='rk4',
                   disturbance=None if self.disturbance is None else self.disturbance.describe())
        return out


def model_engine(model: ArmDynamics, substeps: int, uncertainty: float = 0.0,
                 disturbance=None, effort_limit: Optional[object] = None) -> ModelEngine:
    """Return a ``ModelEngine`` on ``model`` with masses and inertias scaled by 1 + uncertainty."""
    plant = model.scaled(uncertainty) if uncertainty else model
    return ModelEngine(plant, substeps, disturbance, effort_limit)
