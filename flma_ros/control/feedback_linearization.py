"""The paper's robust feedback-linearization controller (eqs. 155-170)."""

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.control.base import Controller, matvec
from flma_ros.control.reference import ReferenceSample
from flma_ros.control.sampling import (check_sampled_stability, DISCRETIZATIONS, sigma_gain,
                                       sigma_loop_delay_limit, stability_margin)
from flma_ros.params.checks import per_joint, positive
import numpy as np

TARGETS = ('sigma', 'position')


class FeedbackLinearization(Controller):
    """
    tau = A^-1 (-u_b + u_v) with outputs sigma_i = theta_i + theta_i' (eqs. 113-116, 163).

    With d_oi = 1, A^-1 = D (eq. 164), u_b = L_f sigma = q' + D^-1 (-C q' - g)
    (eq. 166) and u_v = y' - (alpha / eps) (sigma - y) (eq. 161), so
    tau = D (u_v - q') + C q' + g.

    Parameters
    ----------
    model : ArmDynamics
        The controller's model of the arm: the FLMA's closed form
        (``ArmModel``) or any URDF arm (``PinocchioModel``), n joints.
    eps : float
        epsilon of eq. (161) (the paper: 0.01).
    alpha : float or sequence of n float
        Hurwitz gain alpha_1^i of eq. (162) (A_c^i = [-alpha]; the paper: 50).
    discretization : {'continuous', 'exact'}
        ``exact`` replaces alpha / eps by (1 - exp(-alpha T / eps)) / T.
    period : float, optional
        Control period T [s]. When given with ``continuous``, a gain that the
        sampled loop cannot sustain is refused (ValueError).
    delay : int
        Whole periods between sampling the state and applying the torque,
        for the stability check.
    target : {'sigma', 'position'}
        ``sigma`` (the paper): sigma tracks y. ``position``: theta tracks y, by
        tracking sigma_ref = y + y' (then eta' = -eta, so theta -> y also for
        time-varying y).

    """

    method = 'feedback_linearization'

    def __init__(self, model: ArmDynamics, eps: float, alpha, discretization: str,
                 period=None, delay: int = 0, target: str = 'sigma'):
        if not isinstance(model, ArmDynamics):
            raise ValueError('model must be an ArmDynamics (ArmModel or PinocchioModel)')
        if discretization not in DISCRETIZATIONS:
            raise ValueError(f'unknown discretization {discretization!r}; '
                             f'use one of {", ".join(DISCRETIZATIONS)}')
        if target not in TARGETS:
            raise ValueError(f'unknown target {target!r}; use one of {", ".join(TARGETS)}')
        self.alpha = per_joint('alpha', alpha, require_positive=True, n_joints=model.n_joints)
        self.eps = positive('eps', eps)
        self.period = None if period is None else positive('period', period)
        self.delay = delay
        self.discretization = discretization
        self.target = target
        self.model = model
        if self.period is not None:
            for a in set(self.alpha.tolist()):
                check_sampled_stability(a, self.eps, self.period, delay, discretization)
        self.gain = np.array([sigma_gain(a, self.eps, self.period, discretization)
                              for a in self.alpha])

    def margin(self):
        """Return the sampled-loop stability margin per joint (needs ``period``)."""
        if self.period is None:
            raise ValueError('the stability margin needs the control period')
        return [stability_margin(a, self.eps, self.period, self.delay, self.discretization)
                for a in self.alpha]

    def delay_limit(self, period: float):
        """Return the largest delay of the sigma loops (eq. 161) at ``period``, or None."""
        limits = [sigma_loop_delay_limit(a, self.eps, period, self.discretization)
                  for a in set(self.alpha.tolist())]
        return None if None in limits else min(limits)

    def sigma_reference(self, reference: ReferenceSample):
        """Return the reference of sigma and its derivative."""
        if self.target == 'position':
            return (reference.position + reference.velocity,
                    reference.velocity + reference.acceleration)
        return reference.position, reference.velocity

    def torque(self, t, q, qd, reference: ReferenceSample) -> np.ndarray:
        """Return tau of eq. (163)."""
        inertia, coriolis, gravity = self.model.dynamics_terms(q, qd)
        y, y_dot = self.sigma_reference(reference)
        sigma = np.asarray(q) + qd                     # eqs. (113)-(116)
        u_v = y_dot - self.gain * (sigma - y)          # eq. (161), d_oi = 1
        return matvec(inertia, u_v - qd) + coriolis + gravity

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'method': self.method, 'eps': self.eps, 'alpha': self.alpha.tolist(),
                'discretization': self.discretization, 'period': self.period,
                'delay': self.delay, 'target': self.target, 'gain': self.gain.tolist()}
