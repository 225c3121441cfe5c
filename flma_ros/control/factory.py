"""Build a controller from its settings (``controller.*`` of config/flma.yaml)."""

from typing import Optional

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.control.base import Controller
from flma_ros.control.feedback_linearization import FeedbackLinearization
from flma_ros.control.fuzzy import Fuzzy
from flma_ros.control.lqr import LQR
from flma_ros.control.pd import ComputedTorquePD
from flma_ros.control.reference import make_reference
from flma_ros.control.sliding_mode import SlidingMode
from flma_ros.params import ControllerSettings

METHODS = ControllerSettings.specs()['controller.method'].choices


def make_controller(settings: ControllerSettings, model: ArmDynamics,
                    period: Optional[float] = None, delay: int = 0,
                    effort_limit=None) -> Controller:
    """
    Return the controller that ``settings`` describe, for ``model`` sampled every ``period``.

    ``effort_limit`` (per joint, inf: none) is what feedback linearization meets with
    ``settings.saturation``; the other laws leave limits to the caller's clipping.

    Raises
    ------
    ValueError
        For a setting the controller refuses (per-joint lengths, an unstable gain, ...).

    """
    method = settings.method
    if method == 'feedback_linearization':
        return FeedbackLinearization(model, settings.eps, settings.alpha, settings.discretization,
                                     period=period, delay=delay, target=settings.target,
                                     effort_limit=effort_limit, saturation=settings.saturation,
                                     integral_rate=settings.integral.rate,
                                     integral_limit=settings.integral.limit)
    if method == 'fuzzy':
        fuzzy = settings.fuzzy
        return Fuzzy(fuzzy.error_scale, fuzzy.rate_scale, fuzzy.torque_scale,
                     model if fuzzy.gravity_compensation else None, fuzzy.resolution,
                     model.n_joints)
    if method == 'lqr':
        lqr = settings.lqr
        operating_point = make_reference(settings.reference, model.n_joints).sample(0.0).position
        return LQR(model, operating_point, lqr.position_weight, lqr.velocity_weight,
                   lqr.effort_weight)
    if method == 'pd':
        return ComputedTorquePD(model, settings.pd.kp, settings.pd.kd)
    if method == 'sliding_mode':
        return SlidingMode(model, settings.sliding_mode.gain, settings.sliding_mode.boundary_layer)
    raise ValueError(f'unknown controller method {method!r}; use one of {", ".join(METHODS)}')
