"""LQR on the Jacobian-linearized arm, the approach the paper says it replaces."""

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.control.base import Controller, matvec
from flma_ros.control.reference import ReferenceSample
from flma_ros.control.sampling import max_stable_delay
from flma_ros.params.checks import per_joint, positive
import numpy as np


def linearize(model: ArmDynamics, q0, step: float = 1e-6):
    """
    Return A, B of the arm linearized at rest at q0: x = [q - q0, q'], u = tau - g(q0).

    At q' = 0 the Coriolis terms vanish to first order, so
    A = [[0, I], [-D(q0)^-1 dg/dq(q0), 0]] and B = [[0], [D(q0)^-1]].
    """
    n = model.n_joints
    q0 = per_joint('operating point', q0, n_joints=n)
    jac = np.empty((n, n))
    for k in range(n):
        dq = np.zeros(n)
        dq[k] = step
        jac[:, k] = (model.gravity(q0 + dq) - model.gravity(q0 - dq)) / (2.0 * step)
    d_inv = np.linalg.inv(model.inertia(q0))
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -d_inv @ jac
    b = np.zeros((2 * n, n))
    b[n:, :] = d_inv
    return a, b


class LQR(Controller):
    """
    tau = g(y) - K [theta - y; theta' - y'], K from the continuous algebraic Riccati equation.

    Parameters
    ----------
    model : ArmDynamics
        n joints.
    operating_point : sequence of n float
        Configuration at which the arm is linearized (the set point).
    position_weight, velocity_weight, effort_weight : float
        Q = diag(position_weight I, velocity_weight I), R = effort_weight I.

    """

    method = 'lqr'

    def __init__(self, model: ArmDynamics, operating_point, position_weight: float,
                 velocity_weight: float, effort_weight: float):
        self.model = model
        n = model.n_joints
        self.operating_point = per_joint('operating point', operating_point, n_joints=n)
        self.weights = (positive('position_weight', position_weight),
                        positive('velocity_weight', velocity_weight),
                        positive('effort_weight', effort_weight))
        a, b = linearize(model, self.operating_point)
        q = np.diag([self.weights[0]] * n + [self.weights[1]] * n)
        r = self.weights[2] * np.eye(n)
        from scipy.linalg import solve_continuous_are  # here: every node imports lqr.py
        p = solve_continuous_are(a, b, q, r)
        self.gain = np.linalg.solve(r, b.T @ p)                         # (n, 2n)
        self.closed_loop_poles = np.linalg.eigvals(a - b @ self.gain)
        self._linear = (a, b)

    def torque(self, t, q, qd, reference: ReferenceSample) -> np.ndarray:
        """Return tau = g(y) - K x_err."""
        error = np.concatenate([np.asarray(q) - reference.position,
                                np.asarray(qd) - reference.velocity], axis=-1)
        return self.model.gravity(np.broadcast_to(reference.position, np.shape(q))) \
            - matvec(self.gain, error)

    def delay_limit(self, period: float):
        """Return the largest delay of the linearized loop under hold at ``period``, or None."""
        a, b = self._linear
        from scipy.signal import cont2discrete         # 0.7-1 s to import: only LQR needs it
        phi, gamma, *_ = cont2discrete((a, b, np.eye(len(a)), 0.0), period, method='zoh')
        return max_stable_delay(phi, gamma, self.gain)

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'method': self.method, 'operating_point': self.operating_point.tolist(),
                'position_weight': self.weights[0], 'velocity_weight': self.weights[1],
                'effort_weight': self.weights[2]}
