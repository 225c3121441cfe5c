"""
Joint friction as a URDF's ``<dynamics damping friction>`` states it, as a term of the model.

The model becomes D(q) q'' + C(q, q') q' + g(q) + B q' + F_c s(q') = tau, with B
the viscous damping [N m s/rad] and F_c the Coulomb friction [N m] of each
controlled joint (N s/m and N for prismatic ones). The sign function is
smoothed: s(q') = tanh(q' / v_s).

Why smoothed: feedback linearization cancels the model's terms with the
torque it commands, once per period from the sampled velocity. sign(q')
would switch the whole friction torque +-F_c on measurement noise and on
every crossing of q' = 0 (the chattering the paper's law avoids), and it has
no derivative at 0, which the linearised baselines (LQR) and the smooth
closed loop of Theorem 1 need. What it costs: below |q'| ~ v_s the
compensation fades (tanh(1) = 0.76 of F_c at q' = v_s), so a joint that
slows down near its set point is compensated less and less, and a joint at
rest not at all: static friction then holds it wherever the law's restoring
torque D K |sigma - y| stays below F_c (the band |sigma - y| <= F_c / (D K)
the offset term of ``flma_ros.control.feedback_linearization`` removes).
A small v_s keeps the compensation up to low speeds but makes the term a
steep function (slope F_c / v_s), which is why the sampled law does not
evaluate it at the sampled velocity.

A ``<mimic>`` joint that follows a controlled leader (q_m = m q_l + offset)
passes its own damping and friction on to the leader: m^2 B_m and |m| F_m.

Feedback linearization, sampled, evaluates f at the velocity it imposes
rather than at the sampled one (``flma_ros.control.feedback_linearization``;
docs/arms.md: why).
"""

import math
from typing import Optional

from flma_ros.params.checks import per_joint
import numpy as np

#: default v_s of s(q') = tanh(q' / v_s) [rad/s or m/s]
SMOOTHING = 1e-3


class JointFriction:
    """
    B q' + F_c tanh(q' / v_s), per controlled joint.

    Parameters
    ----------
    damping, coulomb : float or sequence of n float
        B [N m s/rad] and F_c [N m], >= 0.
    n_joints : int
        Number of controlled joints (no default: the arm's, as from_description gives).
    smoothing : float
        v_s > 0 [rad/s].

    """

    def __init__(self, damping, coulomb, n_joints: int, smoothing: float = SMOOTHING):
        self.n_joints = int(n_joints)
        self.damping = per_joint('joint damping', damping, n_joints=self.n_joints, minimum=0.0)
        self.coulomb = per_joint('joint friction', coulomb, n_joints=self.n_joints, minimum=0.0)
        smoothing = float(smoothing)
        if not (math.isfinite(smoothing) and smoothing > 0.0):
            raise ValueError(f'friction smoothing v_s must be a positive number, got {smoothing}')
        self.smoothing = smoothing

    @classmethod
    def from_description(cls, description, damping: bool = True, friction: bool = True,
                         smoothing: float = SMOOTHING) -> Optional['JointFriction']:
        """
        Return the friction the URDF states for the controlled joints, or None if there is none.

        ``damping`` / ``friction`` false leave that part out (the unmodelled case).
        Mimic joints that follow a controlled leader add m^2 B_m and |m| F_m to it.
        """
        b = description.damping() if damping else np.zeros(description.n_joints)
        f = description.friction() if friction else np.zeros(description.n_joints)
        index = {name: i for i, name in enumerate(description.joint_names)}
        for name in description.mimic_joint_names:
            joint = description.joint(name)
            if joint.mimic not in index:
                continue
            m = joint.mimic_multiplier
            b[index[joint.mimic]] += m * m * (joint.damping or 0.0) if damping else 0.0
            f[index[joint.mimic]] += abs(m) * (joint.friction or 0.0) if friction else 0.0
        if not (b.any() or f.any()):
            return None
        return cls(b, f, description.n_joints, smoothing)

    def torque(self, qd, smoothing=None) -> np.ndarray:
        """
        Return B q' + F_c tanh(q' / v_s) for one velocity (n,) or a batch (N, n).

        ``smoothing``: another v_s (one, or per joint, broadcasting against q').
        """
        qd = np.asarray(qd, dtype=float)
        v_s = self.smoothing if smoothing is None else smoothing
        return self.damping * qd + self.coulomb * np.tanh(qd / v_s)

    def describe(self) -> dict:
        """Return the terms as plain data."""
        return {'damping': self.damping.tolist(), 'coulomb': self.coulomb.tolist(),
                'smoothing': self.smoothing}
