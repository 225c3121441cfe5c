"""Build a controller from the ``controller`` block of a parameter file."""

from typing import Mapping, Optional

from flma_ros.control.base import Controller
from flma_ros.control.feedback_linearization import FeedbackLinearization
from flma_ros.control.fuzzy import Fuzzy
from flma_ros.control.lqr import LQR
from flma_ros.control.pd import ComputedTorquePD
from flma_ros.control.reference import reference_from_mapping
from flma_ros.control.sliding_mode import SlidingMode
from flma_ros.model import ArmModel

METHODS = ('feedback_linearization', 'fuzzy', 'lqr', 'pd', 'sliding_mode')


def _options(settings: Mapping, name: str, allowed) -> dict:
    block = dict(settings.get(name) or {})
    unknown = sorted(set(block) - set(allowed))
    if unknown:
        raise ValueError(f'unknown {name} setting(s): {", ".join(unknown)}')
    return block


def make_controller(settings: Mapping, model: ArmModel, period: Optional[float] = None,
                    delay: int = 0) -> Controller:
    """
    Return the controller that ``settings`` (a ``controller`` parameter block) describes.

    Raises
    ------
    ValueError
        For an unknown method or a bad setting; the message names it.

    """
    method = settings.get('method', 'feedback_linearization')
    if method not in METHODS:
        raise ValueError(f'unknown controller method {method!r}; use one of {", ".join(METHODS)}')
    if method == 'feedback_linearization':
        return FeedbackLinearization(model, eps=settings.get('eps', 0.01),
                                     alpha=settings.get('alpha', 50.0),
                                     discretization=settings.get('discretization', 'exact'),
                                     period=period, delay=delay,
                                     target=settings.get('target', 'sigma'))
    if method == 'fuzzy':
        options = _options(settings, 'fuzzy', ('error_scale', 'rate_scale', 'torque_scale',
                                               'gravity_compensation', 'resolution'))
        gravity = options.pop('gravity_compensation', True)
        return Fuzzy(gravity_model=model if gravity else None, **options)
    if method == 'lqr':
        options = _options(settings, 'lqr', ('position_weight', 'velocity_weight',
                                             'effort_weight'))
        reference = reference_from_mapping(settings.get('reference', {'type': 'constant'}))
        return LQR(model, reference.sample(0.0).position, **options)
    if method == 'sliding_mode':
        options = _options(settings, 'sliding_mode', ('gain', 'boundary_layer'))
        return SlidingMode(model, **options)
    options = _options(settings, 'pd', ('kp', 'kd'))
    return ComputedTorquePD(model, **options)
