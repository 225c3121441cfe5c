"""
``model``: the plant integrated from a dynamics model (the closed form or Pinocchio).

Fixed-step RK4 over each period (``flma_ros.simulation.integrate_period``),
``substeps`` steps per period, with the disturbance added to the state rates
as in eqs. (111)-(112). Model uncertainty is a model with scaled masses and
inertias: ``ModelEngine(model.scaled(0.2), ...)``.
"""

from typing import Optional

from flma_ros.dynamics import ArmDynamics
from flma_ros.engines.base import EngineStep, PlantEngine
import numpy as np


class ModelEngine(PlantEngine):
    """
    The arm integrated from ``model``.

    Parameters
    ----------
    model : ArmDynamics
        The plant's dynamics (``ArmModel`` or ``PinocchioModel``).
    substeps : int
        RK4 steps per control period.
    disturbance : flma_ros.simulation.Disturbance, optional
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
        from flma_ros.simulation import integrate_period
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
