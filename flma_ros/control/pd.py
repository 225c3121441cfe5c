"""Computed-torque PD, a model-based baseline."""

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.control.base import Controller, matvec
from flma_ros.control.reference import ReferenceSample
from flma_ros.control.sampling import max_stable_delay
from flma_ros.params.checks import per_joint
import numpy as np


class ComputedTorquePD(Controller):
    """
    tau = D (y'' - Kp (theta - y) - Kd (theta' - y')) + C theta' + g.

    Parameters
    ----------
    model : ArmDynamics
        n joints.
    kp, kd : float or sequence of n float
        Gains [1/s^2], [1/s]; config/flma.yaml's (100, 20) place both poles at -10.

    """

    method = 'pd'

    def __init__(self, model: ArmDynamics, kp, kd):
        self.model = model
        self.kp = per_joint('kp', kp, require_positive=True, n_joints=model.n_joints)
        self.kd = per_joint('kd', kd, require_positive=True, n_joints=model.n_joints)

    def torque(self, t, q, qd, reference: ReferenceSample) -> np.ndarray:
        """Return the computed torque."""
        terms = self.model.dynamics_terms(q, qd)
        acc = (reference.acceleration - self.kp * (np.asarray(q) - reference.position)
               - self.kd * (np.asarray(qd) - reference.velocity))
        return matvec(terms.inertia, acc) + terms.coriolis_torque + terms.gravity + terms.friction

    def delay_limit(self, period: float):
        """Return the largest delay of the error loops e'' = -kp e - kd e' under hold, or None."""
        phi = np.array([[1.0, period], [0.0, 1.0]])            # a double integrator, held input
        gamma = np.array([[0.5 * period * period], [period]])
        limits = {max_stable_delay(phi, gamma, [[kp, kd]])
                  for kp, kd in zip(self.kp.tolist(), self.kd.tolist())}
        return None if None in limits else min(limits)

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'method': self.method, 'kp': self.kp.tolist(), 'kd': self.kd.tolist()}
