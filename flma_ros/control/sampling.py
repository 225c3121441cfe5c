"""
Sampled-data behaviour of the sigma-error loop under zero-order hold.

With d_oi = 1 the feedback-linearized output error e = sigma - y obeys
e' = -K e (eq. 190) in continuous time. A controller that samples every T
seconds, holds its torque and acts d periods late gives, to first order,
e[k+1] = e[k] - K T e[k-d], whose characteristic polynomial is
z^(d+1) - z^d + K T. It is stable iff K T < 2 sin(pi / (2 (2d + 1))): 2 for
d = 0, 1 for d = 1. With the paper's eps = 0.01, alpha = 50 the continuous
gain K = alpha / eps = 5000 1/s gives K T = 5 at T = 1 ms: unstable.

The ``exact`` discretization uses K = (1 - exp(-alpha T / eps)) / T, so that
the held input makes e contract by exp(-alpha T / eps) each period.
"""

import math
from typing import NamedTuple

from flma_ros.params.checks import positive
import numpy as np

DISCRETIZATIONS = ('continuous', 'exact')


class StabilityMargin(NamedTuple):
    """Stability of the sampled sigma-error loop for one (eps, alpha, T, delay)."""

    gain: float                 # K [1/s] used by the controller
    loop_gain: float            # K T
    max_stable_loop_gain: float  # 2 sin(pi / (2 (2d + 1)))
    spectral_radius: float      # largest |z| of z^(d+1) - z^d + K T
    margin: float               # 1 - spectral_radius (> 0: stable)
    stable: bool


def _delay(delay) -> int:
    if isinstance(delay, bool) or int(delay) != delay or delay < 0:
        raise ValueError(f'delay must be a whole number of periods >= 0, got {delay!r}')
    return int(delay)


def max_stable_loop_gain(delay: int = 0) -> float:
    """Return the largest K T for which e[k+1] = e[k] - K T e[k-d] is stable."""
    return 2.0 * math.sin(math.pi / (2.0 * (2 * _delay(delay) + 1)))


def sigma_gain(alpha: float, eps: float, period=None, discretization: str = 'continuous'):
    """
    Return the sigma-error gain K of u_v = y' - K (sigma - y).

    ``continuous``: K = alpha / eps (eq. 161 with d_oi = 1). ``exact``:
    K = (1 - exp(-alpha T / eps)) / T, which needs the period T.
    """
    alpha, eps = positive('alpha', alpha), positive('eps', eps)
    if discretization == 'continuous':
        return alpha / eps
    if discretization == 'exact':
        period = positive('period (exact discretization needs the control period)', period)
        return -math.expm1(-alpha * period / eps) / period
    raise ValueError(f'unknown discretization {discretization!r}; '
                     f'use one of {", ".join(DISCRETIZATIONS)}')


def stability_margin(alpha: float, eps: float, period: float, delay: int = 0,
                     discretization: str = 'continuous') -> StabilityMargin:
    """Return the stability margin of the sampled sigma-error loop."""
    period = positive('period', period)
    delay = _delay(delay)
    gain = sigma_gain(alpha, eps, period, discretization)
    loop_gain = gain * period
    coefficients = np.zeros(delay + 2)
    coefficients[:2] = 1.0, -1.0
    coefficients[-1] += loop_gain
    radius = float(np.max(np.abs(np.roots(coefficients))))
    return StabilityMargin(gain, loop_gain, max_stable_loop_gain(delay), radius, 1.0 - radius,
                           radius < 1.0)


def check_sampled_stability(alpha: float, eps: float, period: float, delay: int = 0,
                            discretization: str = 'continuous') -> StabilityMargin:
    """
    Return the margin, or raise ValueError naming a period or eps that would work.

    Raises
    ------
    ValueError
        If the sampled loop is unstable.

    """
    result = stability_margin(alpha, eps, period, delay, discretization)
    if result.stable:
        return result
    limit = max_stable_loop_gain(delay)
    if discretization == 'continuous':
        remedy = (f'use discretization exact, or T < {limit * eps / alpha:.3g} s, or eps > '
                  f'{alpha * period / limit:.3g}')
    else:
        # (1 - exp(-alpha T / eps)) < limit  <=>  eps > alpha T / -ln(1 - limit)
        remedy = f'eps > {alpha * period / -math.log1p(-limit):.3g}, or a shorter delay'
    raise ValueError(
        f'{discretization} sigma gain {result.gain:g} 1/s (alpha = {alpha:g}, eps = {eps:g}) is '
        f'unstable at T = {period:g} s with a delay of {delay} period(s) (gain*T = '
        f'{result.loop_gain:.4g}, stable only below {limit:.4g}): {remedy}')
