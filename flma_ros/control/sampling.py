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


def delayed_loop_radius(phi, gamma, gain, delay: int) -> float:
    """
    Return the spectral radius of x[k+1] = phi x[k] + gamma u[k - d], u[k] = -gain x[k].

    The loop's state is [x[k], u[k-1], ..., u[k-d]]: what the arm is, and the
    commands computed but not yet acting (d whole periods of delay).
    """
    phi, gamma, gain = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (phi, gamma, gain))
    n, m = phi.shape[0], gamma.shape[1]
    delay = _delay(delay)
    if delay == 0:
        return float(np.max(np.abs(np.linalg.eigvals(phi - gamma @ gain))))
    size = n + delay * m
    loop = np.zeros((size, size))
    loop[:n, :n] = phi
    loop[:n, n + (delay - 1) * m:] = gamma                 # the oldest command acts now
    loop[n:n + m, :n] = -gain                               # the newest command, computed now
    for i in range(1, delay):                               # the others move one period on
        loop[n + i * m:n + (i + 1) * m, n + (i - 1) * m:n + i * m] = np.eye(m)
    return float(np.max(np.abs(np.linalg.eigvals(loop))))


def max_stable_delay(phi, gamma, gain, most: int = 1000):
    """
    Return the largest whole delay (periods) for which the delayed loop is stable.

    None when it is unstable without delay; ``most`` when it is stable up to there.
    The loops here lose stability once and for all as the delay grows, so the
    boundary is bracketed by doubling the delay from 1 and then found by
    bisection: about 2 log2(limit) spectral radii, none of a loop much longer
    than twice the limit (the loop of delay d has n + d m states).
    """
    if delayed_loop_radius(phi, gamma, gain, 0) >= 1.0:
        return None
    stable, unstable = 0, 1
    while delayed_loop_radius(phi, gamma, gain, min(unstable, most)) < 1.0:
        if unstable >= most:
            return most
        stable, unstable = unstable, 2 * unstable
    unstable = min(unstable, most)
    while unstable - stable > 1:
        middle = (stable + unstable) // 2
        if delayed_loop_radius(phi, gamma, gain, middle) < 1.0:
            stable = middle
        else:
            unstable = middle
    return stable


def sigma_loop_delay_limit(alpha: float, eps: float, period: float,
                           discretization: str = 'continuous'):
    """
    Return the largest delay (periods) the sigma-error loop of eq. (161) tolerates, or None.

    e[k+1] = e[k] - K T e[k-d]: stable iff K T < 2 sin(pi / (2 (2d + 1))), a
    bound that falls as d grows, so the largest such d follows from the
    arcsine, checked against the bound itself at the boundary. With the exact
    gain at 1 kHz, alpha = 50: 1 period at eps = 0.01 (spectral radius
    0.9966), 31 at eps = 1. None when the loop is unstable without delay
    (K T >= 2).
    """
    period = positive('period', period)
    loop_gain = sigma_gain(alpha, eps, period, discretization) * period
    if loop_gain >= max_stable_loop_gain(0):
        return None
    # K T < 2 sin(pi / (2 (2d + 1)))  <=>  2d + 1 < pi / (2 arcsin(K T / 2))
    estimate = int((math.pi / (2.0 * math.asin(loop_gain / 2.0)) - 1.0) / 2.0)
    delay = max(estimate - 1, 0)
    while loop_gain < max_stable_loop_gain(delay + 1):
        delay += 1
    while delay > 0 and loop_gain >= max_stable_loop_gain(delay):
        delay -= 1
    return delay
