"""
The offset term: integral action on sigma - y, with anti-windup (off by default).

Feedback linearization cancels what its model knows. What it does not know
(friction the model lacks or underestimates, a wrong mass, a gravity error)
leaves a constant torque error d, which the proportional sigma loop holds
as an offset e = sigma - y = D^-1 d / K. The term adds z, the integral of e,
to the law: u_v = y' - K (e + lambda z), so that e' = -K e - K lambda z + d,
z' = e: the error dynamics gain one state, their poles are the roots of
s^2 + K s + K lambda (stable for every K, lambda > 0; for lambda << K one
near -K, one near -lambda: ``rate`` is the rate at which an offset dies
out), and at equilibrium e = 0 whatever the constant d. Sampled at T, z
sums T e[k]; ``sampled_radius`` is the spectral radius of that loop
(refused when >= 1).

Anti-windup, both: the state is clamped so that |lambda z| <= ``limit``
(the largest offset |sigma - y| the term may remove, per joint), and it
does not integrate in a period whose torque the effort limits reduced
(``flma_ros.control.saturation``): the torque cannot follow it there.

The state follows one run: time going backwards (a new run, a restarted
plant) resets it; a repeated sample time (a lockstep plant sending a state
again) integrates nothing.
"""

from typing import Optional

from flma_ros.params.checks import positive
import numpy as np


def sampled_radius(gain: float, rate: float, period: float) -> float:
    """Return the spectral radius of e[k+1] = e - K T (e + lambda z), z[k+1] = z + T e."""
    kt = gain * period
    loop = np.array([[1.0 - kt, -kt * rate], [period, 1.0]])
    return float(np.max(np.abs(np.linalg.eigvals(loop))))


class OffsetIntegral:
    """
    z, the integral of sigma - y, clamped at |lambda z| <= limit.

    Parameters
    ----------
    rate : float
        lambda [1/s] > 0: u_v gains -K lambda z.
    limit : float
        Bound of lambda z [rad] per joint (the anti-windup clamp).
    n_joints : int
        Number of joints.

    """

    def __init__(self, rate: float, limit: float, n_joints: int):
        self.rate = positive('integral rate', rate)
        self.limit = positive('integral limit', limit)
        self.n_joints = int(n_joints)
        self.reset()

    def reset(self) -> None:
        """Forget the run: z = 0."""
        self.z = np.zeros(self.n_joints)
        self._t: Optional[float] = None
        self._error: Optional[np.ndarray] = None

    def offset(self) -> np.ndarray:
        """Return lambda z [rad], the sigma offset the term removes (within +-limit)."""
        return self.rate * self.z

    def advance(self, t: float) -> None:
        """Integrate the error of the previous sample up to ``t``: z += (t - t_prev) e_prev."""
        t = float(t)
        if self._t is not None and t < self._t:         # a new run
            self.reset()
        if self._t is not None and self._error is not None and t > self._t:
            bound = self.limit / self.rate
            self.z = np.clip(self.z + (t - self._t) * self._error, -bound, bound)
        if self._t is None or t > self._t:
            self._t = t

    def remember(self, error: np.ndarray, hold: bool = False) -> None:
        """Keep this sample's e = sigma - y for the next period; ``hold``: integrate nothing."""
        self._error = None if hold else np.array(error, dtype=float)

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'rate': self.rate, 'limit': self.limit}
