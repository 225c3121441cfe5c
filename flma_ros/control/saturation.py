"""
Effort limits for a feedback-linearizing law: scale the virtual input, keep its direction.

A torque clipped joint by joint no longer cancels the dynamics: the joints
that are not clipped still get their share, the clipped ones get less, and
the closed loop is neither linear nor decoupled. ``input_scale`` instead
finds the largest s in [0, 1] with |D (s u_v - q') + h| <= limit on every
joint, i.e. |s a + b| <= limit with a = D u_v, b = h - D q'. The commanded
torque is then exact feedback linearization with the virtual input s u_v:
sigma' = s u_v, so for a set point every sigma error still decays
(e' = -s K e), all at the same slowed rate and along the same direction,
and the arm converges from wherever the limits can hold it (|b| <= limit).
Where even s = 0 is out of reach (|h - D q'| above the limit: the torque
that holds the arm still exceeds it) nothing can keep the linearization;
the torque is then b clipped, and the period counted as clipped.
"""

from typing import NamedTuple

import numpy as np


class Scale(NamedTuple):
    """The largest admissible scale of the virtual input, for one state or a batch."""

    scale: np.ndarray          # s in [0, 1], shape () or (N,)
    feasible: np.ndarray       # |b| <= limit on every joint, shape () or (N,)


def input_scale(a: np.ndarray, b: np.ndarray, limit: np.ndarray) -> Scale:
    """
    Return the largest s in [0, 1] with |s a_i + b_i| <= limit_i for every joint i.

    ``a``, ``b``: shape (n,) or (N, n); ``limit``: (n,), > 0, inf where none.
    Where some |b_i| > limit_i no s is admissible: s = 0, ``feasible`` false.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    with np.errstate(divide='ignore', invalid='ignore'):
        # a_i > 0: s <= (limit - b) / a; a_i < 0: s <= (-limit - b) / a; a_i = 0: no bound
        bound = np.where(a > 0.0, (limit - b) / a, np.where(a < 0.0, (-limit - b) / a, np.inf))
    bound = np.where(np.isnan(bound), np.inf, bound)       # inf / inf: no limit on that joint
    feasible = np.all(np.abs(b) <= limit, axis=-1)
    scale = np.clip(np.min(bound, axis=-1), 0.0, 1.0)
    return Scale(np.where(feasible, scale, 0.0), feasible)
