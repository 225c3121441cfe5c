"""
The paper's robust feedback-linearization controller (eqs. 155-170), and two additions.

With the model's joint friction (``flma_ros.arm.friction``) h = C q' + g + f(q')
is what the law cancels. The additions, both outside the paper: effort limits
met by scaling the virtual input (``saturation='scale'``,
``flma_ros.control.saturation``), and the offset term (integral action on
sigma - y, ``flma_ros.control.integral``, off unless ``integral_rate`` > 0).
"""

from typing import Optional

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.control.base import Controller, matvec
from flma_ros.control.integral import OffsetIntegral, sampled_radius
from flma_ros.control.reference import ReferenceSample
from flma_ros.control.sampling import (check_sampled_stability, DISCRETIZATIONS, sigma_gain,
                                       sigma_loop_delay_limit, stability_margin)
from flma_ros.control.saturation import input_scale
from flma_ros.params.checks import per_joint, positive
import numpy as np

TARGETS = ('sigma', 'position')
SATURATIONS = ('scale', 'clip')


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
    effort_limit : float or sequence of n float, optional
        Torque limit per joint (inf: none); None: no limit known to the law.
    saturation : {'scale', 'clip'}
        With an effort limit: ``scale`` the virtual input (the largest s <= 1
        that keeps every torque within its limit), or ``clip`` each torque.
    integral_rate, integral_limit : float
        The offset term: lambda [1/s] (0: off, the paper's law) and the bound
        of lambda z [rad].

    """

    method = 'feedback_linearization'

    def __init__(self, model: ArmDynamics, eps: float, alpha, discretization: str,
                 period=None, delay: int = 0, target: str = 'sigma', effort_limit=None,
                 saturation: str = 'scale', integral_rate: float = 0.0,
                 integral_limit: float = 0.5):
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
        self._limits(effort_limit, saturation)
        self.integral = self._integral(integral_rate, integral_limit)

    def _limits(self, effort_limit, saturation: str) -> None:
        if saturation not in SATURATIONS:
            raise ValueError(f'unknown saturation {saturation!r}; use one of '
                             f'{", ".join(SATURATIONS)}')
        self.saturation = saturation
        self.effort_limit = None if effort_limit is None else per_joint(
            'effort_limit', effort_limit, True, n_joints=self.model.n_joints, allow_inf=True)
        if self.effort_limit is not None and not np.isfinite(self.effort_limit).any():
            self.effort_limit = None
        self.limited_periods = 0            # torques the limits reduced (scaled or clipped)
        self.clipped_periods = 0            # ... of which no scale could keep within limits
        self.last_scale = 1.0

    def _integral(self, rate: float, limit: float) -> Optional[OffsetIntegral]:
        if float(rate) == 0.0:
            return None
        integral = OffsetIntegral(rate, limit, self.model.n_joints)
        if self.period is not None:
            for k in set(self.gain.tolist()):
                radius = sampled_radius(k, integral.rate, self.period)
                if radius >= 1.0:
                    raise ValueError(f'integral rate {integral.rate:g} 1/s is unstable with the '
                                     f'sigma gain {k:.4g} 1/s at T = {self.period:g} s '
                                     f'(spectral radius {radius:.4f}); lower it')
        return integral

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
        """Return tau of eq. (163), within the effort limits, with the offset term if on."""
        terms = self.model.dynamics_terms(q, qd)
        y, y_dot = self.sigma_reference(reference)
        error = np.asarray(q) + qd - y                 # sigma - y, eqs. (113)-(116)
        if self.integral is not None:
            if np.ndim(q) != 1:
                raise ValueError('the integral term follows one run: give one state, not a '
                                 'batch')
            self.integral.advance(t)
            u_v = y_dot - self.gain * (error + self.integral.offset())
        else:
            u_v = y_dot - self.gain * error            # eq. (161), d_oi = 1
        friction = self._friction(terms, q, qd, y)
        tau = matvec(terms.inertia, u_v - qd) + terms.coriolis_torque + terms.gravity \
            + friction                                 # eq. (163), h = C q' + g + f(q')
        limited = False
        if self.effort_limit is not None:
            bias = terms.coriolis_torque + terms.gravity + friction
            tau, limited = self._limit(tau, terms.inertia, bias, u_v, qd)
        if self.integral is not None:
            self.integral.remember(error, hold=limited)
        return tau

    def _friction(self, terms, q, qd, y):
        """
        Return f = B v + F_c tanh(v / v_s) at the velocity the law imposes, v = y - theta.

        v is theta' once sigma = y (sigma = theta + theta'), which the sigma loop reaches
        within a few eps / alpha: there f(v) = f(theta'). Held over a period, f of the
        sampled velocity is a steep velocity feedback (F_c / v_s) that overshoots every
        sign change on a light joint (docs/arms.md); f(v) depends on the position only.
        """
        friction = self.model.joint_friction
        if friction is None:
            return terms.friction
        intended = y - np.asarray(q)            # theta' once sigma = y (sigma = theta + theta')
        return friction.torque(intended)

    def _limit(self, tau, inertia, bias, u_v, qd):
        """Return the torque within the effort limits (scaled or clipped), and if it changed."""
        limit = self.effort_limit
        over = np.abs(tau) > limit
        if not over.any():
            self.last_scale = 1.0
            return tau, False
        self.limited_periods += int(np.count_nonzero(over.any(axis=-1)))
        if self.saturation == 'clip':
            return np.clip(tau, -limit, limit), True
        scale = input_scale(matvec(inertia, u_v), bias - matvec(inertia, qd), limit)
        self.clipped_periods += int(np.count_nonzero(~scale.feasible))
        self.last_scale = float(np.min(scale.scale))
        s = np.asarray(scale.scale)[..., None] if np.ndim(tau) == 2 else float(scale.scale)
        return np.clip(matvec(inertia, s * u_v - qd) + bias, -limit, limit), True

    def report(self) -> dict:
        """Return what the effort limits did since the controller was built (for /diagnostics)."""
        return {'torque_limited_periods': self.limited_periods,
                'torque_clipped_periods': self.clipped_periods,
                'input_scale': self.last_scale}

    def describe(self) -> dict:
        """Return the settings as plain data (the additions only where they are used)."""
        out = {'method': self.method, 'eps': self.eps, 'alpha': self.alpha.tolist(),
               'discretization': self.discretization, 'period': self.period,
               'delay': self.delay, 'target': self.target, 'gain': self.gain.tolist()}
        if self.effort_limit is not None:
            out.update(effort_limit=[None if np.isinf(v) else float(v)
                                     for v in self.effort_limit], saturation=self.saturation)
        if self.integral is not None:
            out['integral'] = self.integral.describe()
        if self.model.joint_friction is not None:
            out['joint_friction'] = self.model.joint_friction.describe()
        return out
