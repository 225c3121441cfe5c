"""
A first-order sliding-mode baseline on the paper's outputs sigma_i = theta_i + theta_i'.

The same feedback linearization as eq. (163), with the linear virtual input
of eq. (161) replaced by sign-function switching on the same sigma:
u_v = y' - K sign(sigma - y), so tau = D (u_v - q') + C q' + g. In continuous
time sigma - y reaches 0 in finite time |e(0)| / (K - d) and then slides,
provided K exceeds the bound d of the disturbance entering sigma' (1 for the
paper's sin t, eqs. 111-112). It is the approach robust-control papers
compare against; implemented with a sampled sign it chatters (Utkin, "Sliding
Modes in Control and Optimization", 1992), which makes it the reference for
the paper's claim that its controller avoids torque chattering.
"""

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.control.base import Controller, matvec
from flma_ros.control.reference import ReferenceSample
from flma_ros.params.checks import non_negative, per_joint
import numpy as np


class SlidingMode(Controller):
    """
    tau = D (y' - K sign(sigma - y) - q') + C q' + g, sigma = theta + theta'.

    Parameters
    ----------
    model : ArmDynamics
        The controller's model of the arm.
    gain : float or sequence (one per joint)
        Switching gain K [rad/s]; it must exceed the disturbance's bound on
        sigma' (1 for the paper's sin t) for sliding to start.
    boundary_layer : float
        0 for the pure sign function; phi > 0 replaces sign(e) by
        sat(e / phi), the usual chattering remedy (not used by ``reproduce``).

    """

    method = 'sliding_mode'

    def __init__(self, model: ArmDynamics, gain, boundary_layer: float):
        if not isinstance(model, ArmDynamics):
            raise ValueError('model must be an ArmDynamics')
        self.model = model
        self.gain = per_joint('sliding_mode gain', gain, require_positive=True,
                              n_joints=model.n_joints)
        self.boundary_layer = non_negative('sliding_mode boundary_layer', boundary_layer)

    def switching(self, error: np.ndarray) -> np.ndarray:
        """Return sign(e), or sat(e / phi) with a boundary layer phi > 0."""
        if self.boundary_layer > 0.0:
            return np.clip(error / self.boundary_layer, -1.0, 1.0)
        return np.sign(error)

    def torque(self, t, q, qd, reference: ReferenceSample) -> np.ndarray:
        """Return the sliding-mode torque."""
        terms = self.model.dynamics_terms(q, qd)
        error = np.asarray(q) + qd - reference.position           # sigma - y, eqs. (113)-(116)
        u_v = reference.velocity - self.gain * self.switching(error)
        return (matvec(terms.inertia, u_v - qd) + terms.coriolis_torque + terms.gravity
                + terms.friction)                                  # as eq. (163)

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'method': self.method, 'gain': self.gain.tolist(),
                'boundary_layer': self.boundary_layer}
