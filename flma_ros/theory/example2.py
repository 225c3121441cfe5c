"""
Example 2 (eqs. 263-266): a system the singular-perturbation method cannot decouple.

x1' = atan(x2) + w(t), x2' = u, y = x1, w = 0.1 sin t; y tracks sin t with
u = (1 + x2^2) [y'' - k1 (x1 - y) - k2 (atan x2 - y')] (eq. 266 has k1 = k2 = 52),
the design of eq. (248) with d = 2: L_f y = atan x2, L_g L_f y = 1 / (1 + x2^2).
"""

import math
from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

GAINS_EQ_266 = (52.0, 52.0)


def control(t: float, x, gains=GAINS_EQ_266) -> float:
    """Return u of eq. (266) for the reference y = sin t."""
    k1, k2 = gains
    x1, x2 = x
    return (1.0 + x2 * x2) * (-math.sin(t) - k1 * (x1 - math.sin(t))
                              - k2 * (math.atan(x2) - math.cos(t)))


def dynamics(t: float, x, u: float, noise_amplitude: float = 0.1):
    """Return x' of eq. (263) with w = noise_amplitude sin t (eq. 264)."""
    return np.array([math.atan(x[1]) + noise_amplitude * math.sin(t), u])


class Example2Result(NamedTuple):
    """Trajectory of the closed loop."""

    t: np.ndarray
    x: np.ndarray          # (K, 2)
    reference: np.ndarray  # sin t

    @property
    def tracking_error(self) -> np.ndarray:
        """Return x1 - sin t."""
        return self.x[:, 0] - self.reference


def simulate(duration: float = 10.0, x0=(0.0, 0.0), noise_amplitude: float = 0.1,
             gains=GAINS_EQ_266, samples: int = 2001) -> Example2Result:
    """Integrate the continuous closed loop (DOP853, rtol 1e-10)."""
    sol = solve_ivp(lambda t, x: dynamics(t, x, control(t, x, gains), noise_amplitude),
                    (0.0, duration), np.asarray(x0, dtype=float), method='DOP853',
                    rtol=1e-10, atol=1e-12, t_eval=np.linspace(0.0, duration, samples))
    if not sol.success:
        raise RuntimeError(f'Example 2 integration failed: {sol.message}')
    return Example2Result(sol.t, sol.y.T, np.sin(sol.t))
