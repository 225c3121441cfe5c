"""The interface every plant engine implements: hold a state, step it under a held torque."""

from abc import ABC, abstractmethod
import math
from typing import NamedTuple, Optional, Sequence

from flma_ros.params.checks import per_joint
import numpy as np


class EngineStep(NamedTuple):
    """The state after one period, and the torque applied over it."""

    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def effort_limits(n_joints: int, override=None, urdf_limits: Optional[Sequence[float]] = None
                  ) -> np.ndarray:
    """
    Return the torque cap per joint [N m or N]; inf means none.

    ``override``: one number or one per joint, >= 0; an entry > 0 wins, an
    entry 0 (or None for all) means not given: the URDF's ``<limit effort>``
    for that joint when ``urdf_limits`` has one, else no cap.
    """
    urdf = (np.full(n_joints, math.inf) if urdf_limits is None else
            per_joint('URDF effort limits', urdf_limits, True, n_joints=n_joints,
                      allow_inf=True))
    if override is None:
        return urdf
    given = per_joint('effort_limit', override, n_joints=n_joints, allow_inf=True, minimum=0.0)
    return np.where(given > 0.0, given, urdf)


def loop_effort_limits(description, loop) -> np.ndarray:
    """
    Return the torque cap per controlled joint of a loop: its settings, else the URDF's.

    ``loop``: the ``loop`` settings group (``effort_limit``, ``unlimited_effort``).
    A joint for which neither gives a limit has none only when
    ``unlimited_effort`` says so; otherwise it is refused.

    Raises
    ------
    ValueError
        One line naming the joints without a limit and what to set.

    """
    n = description.n_joints
    caps = effort_limits(n, per_joint('effort_limit', loop.effort_limit, n_joints=n),
                         description.effort_limits())
    missing = [name for name, cap in zip(description.joint_names, caps) if math.isinf(cap)]
    if missing and not loop.unlimited_effort:
        joints = ', '.join(missing)
        raise ValueError(f"{'joint' if len(missing) == 1 else 'joints'} {joints} of "
                         f'{description.source} {"has" if len(missing) == 1 else "have"} no '
                         'effort limit (<limit effort> absent or 0): give effort_limit for '
                         f'{"it" if len(missing) == 1 else "them"} [N m], or set '
                         'unlimited_effort: true')
    return caps


class PlantEngine(ABC):
    """
    A simulated arm: ``reset(q, qd)``, then ``step(t, tau, period)`` once per control period.

    The torque is held over the period (zero-order hold) after being capped
    at ``effort_limit``; ``step`` returns the new state and that capped torque.
    """

    #: name of the engine in parameters and reports
    kind = ''
    n_joints: int
    joint_names: Sequence[str]

    def __init__(self, n_joints: int, joint_names: Sequence[str], effort_limit):
        self.n_joints = int(n_joints)
        self.joint_names = tuple(joint_names)
        self.effort_limit = (np.full(self.n_joints, math.inf) if effort_limit is None else
                             per_joint('effort_limit', effort_limit, True,
                                       n_joints=self.n_joints, allow_inf=True))
        self._capped = bool(np.isfinite(self.effort_limit).any())

    def _vector(self, name: str, value) -> np.ndarray:
        arr = np.array(value, dtype=float).reshape(-1)
        if arr.shape != (self.n_joints,):
            raise ValueError(f'{name} must have {self.n_joints} entries, got {arr.size}')
        if not np.isfinite(arr).all():
            raise ValueError(f'{name} must be finite, got {arr.tolist()}')
        return arr

    def applied_torque(self, tau) -> np.ndarray:
        """Return tau capped at the effort limit (after checking it)."""
        tau = self._vector('tau', tau)
        return np.clip(tau, -self.effort_limit, self.effort_limit) if self._capped else tau

    @abstractmethod
    def reset(self, q, qd) -> None:
        """Set the state: positions and velocities of the controlled joints."""

    @abstractmethod
    def step(self, t: float, tau, period: float) -> EngineStep:
        """Advance from time t over one period with tau held; return the new state."""

    @property
    @abstractmethod
    def state(self):
        """Return (q, qd), copies."""

    def describe(self) -> dict:
        """Return the engine's settings as plain data."""
        return {'engine': self.kind, 'joint_names': list(self.joint_names),
                'effort_limit': [None if math.isinf(v) else v for v in self.effort_limit]}
