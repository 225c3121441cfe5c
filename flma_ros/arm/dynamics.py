"""
The interface every arm dynamics model implements: D q'' + C(q, q') q' + g(q) + f(q') = tau.

f(q') = B q' + F_c tanh(q' / v_s) is the joint friction the URDF states
(``flma_ros.arm.friction.JointFriction``), zero when the model has none
(the FLMA of the paper, or a model built without it).

A few precise verbs over a model object, as in Pinocchio (crba, rnea, aba):
``inertia``, ``coriolis_torque``, ``gravity``, ``bias``, ``dynamics_terms``,
``forward_dynamics``, ``inverse_dynamics``. Every verb takes one state,
shape (n,), or a batch, shape (N, n), and returns the matching shape; a bad
shape or a non-finite value raises ValueError naming the argument.
``flma_ros.arm.flma.ArmModel`` (the FLMA's closed form) and
``flma_ros.arm.urdf_model.PinocchioModel`` (any URDF) implement it.
"""

from abc import ABC, abstractmethod
import math
from typing import NamedTuple, Sequence, Tuple

import numpy as np


class DynamicsTerms(NamedTuple):
    """D(q), C(q, q') q', g(q) and the joint friction f(q'), evaluated together."""

    inertia: np.ndarray
    coriolis_torque: np.ndarray
    gravity: np.ndarray
    friction: np.ndarray

    @property
    def bias(self) -> np.ndarray:
        """Return h = C q' + g + f(q'), the torque that holds q'' = 0."""
        return self.coriolis_torque + self.gravity + self.friction


def joint_array(name: str, value, width: int) -> Tuple[np.ndarray, bool]:
    """
    Return ``value`` as a float array of shape (width,) or (N, width), and whether it is a batch.

    Raises
    ------
    ValueError
        If the value is not numeric, has another shape, or is not finite.

    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be numeric, got {type(value).__name__}') from None
    if arr.ndim not in (1, 2) or arr.shape[-1] != width:
        raise ValueError(f'{name} must have shape ({width},) or (N, {width}), got {arr.shape}')
    if not np.isfinite(arr).all():
        raise ValueError(f'{name} contains non-finite values'
                         + (f': {arr.tolist()}' if arr.ndim == 1 else ''))
    return arr, arr.ndim == 2


class ArmDynamics(ABC):
    """
    Rigid-body dynamics of an arm with ``n_joints`` controlled joints.

    Subclasses set ``n_joints`` and ``joint_names`` and implement
    ``dynamics_terms``, ``inertia``, ``gravity``, ``forward_dynamics``,
    ``inverse_dynamics`` and ``scaled``; ``coriolis_torque`` and ``bias``
    follow from them and may be overridden for speed.
    """

    n_joints: int
    joint_names: Sequence[str]
    #: B q' + F_c tanh(q' / v_s) of the controlled joints, or None (no joint friction)
    joint_friction = None

    def friction_torque(self, qd: np.ndarray) -> np.ndarray:
        """Return f(q') for a validated velocity (n,) or (N, n): zeros without joint friction."""
        if self.joint_friction is None:
            return np.zeros(np.shape(qd))
        return self.joint_friction.torque(qd)

    def joints(self, name: str, value) -> Tuple[np.ndarray, bool]:
        """Validate one (n,) or batch (N, n) argument; return it and whether it is a batch."""
        return joint_array(name, value, self.n_joints)

    def matching(self, reference: str, reference_shape, name: str, value) -> np.ndarray:
        """Validate ``value`` like ``joints`` and require the shape of ``reference``."""
        arr, _ = self.joints(name, value)
        if arr.shape != tuple(reference_shape):
            raise ValueError(f'{name} must have the shape of {reference}, got {arr.shape}')
        return arr

    @abstractmethod
    def dynamics_terms(self, q, qd) -> DynamicsTerms:
        """Return D(q), C(q, q') q', g(q) and f(q') from one evaluation."""

    @abstractmethod
    def inertia(self, q) -> np.ndarray:
        """Return D(q), shape (n, n) or (N, n, n)."""

    @abstractmethod
    def gravity(self, q) -> np.ndarray:
        """Return g(q), shape (n,) or (N, n)."""

    @abstractmethod
    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """Return q'' = D^-1 (tau - C q' - g - f(q'))."""

    @abstractmethod
    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """Return tau = D q'' + C q' + g + f(q')."""

    @abstractmethod
    def scaled(self, fraction: float) -> 'ArmDynamics':
        """Return the model with every mass and inertia multiplied by ``1 + fraction``."""

    def coriolis_torque(self, q, qd) -> np.ndarray:
        """Return C(q, q') q', the Coriolis and centrifugal torque."""
        return self.dynamics_terms(q, qd).coriolis_torque

    def bias(self, q, qd) -> np.ndarray:
        """Return C(q, q') q' + g(q) + f(q'), the torque that holds q'' = 0."""
        return self.dynamics_terms(q, qd).bias


def scale_factor(fraction: float) -> float:
    """Return ``1 + fraction`` for a mass/inertia uncertainty fraction > -1."""
    try:
        fraction = float(fraction)
    except (TypeError, ValueError):
        raise ValueError(f'uncertainty must be a number > -1, got {fraction!r}') from None
    if not (math.isfinite(fraction) and fraction > -1.0):
        raise ValueError(f'uncertainty must be a number > -1, got {fraction}')
    return 1.0 + fraction
