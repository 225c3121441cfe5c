"""
The URDF's position and velocity limits as checks the runners and the nodes call.

``check_positions`` refuses any position of a controlled joint outside its
``<limit lower upper>`` (continuous joints have none) with one line naming
the joint and its range: the plant's initial position, a reference
(``controller.reference.*``, over its whole range), or a trajectory's
samples. ``VelocityWatch`` counts the states in which a joint moves faster
than its ``<limit velocity>`` (a report, not a refusal: the arm is already
moving).
"""

from typing import Dict, Sequence

import numpy as np

#: positions within this of a limit count as inside (rounding of a value written in the URDF)
TOLERANCE = 1e-9


class JointLimitError(ValueError):
    """A position outside a controlled joint's range; the message is one line naming both."""


def _unit(joint_type: str) -> str:
    return 'm' if joint_type == 'prismatic' else 'rad'


def check_positions(description, positions, what: str) -> None:
    """
    Refuse positions of the controlled joints outside their ``<limit lower upper>``.

    Parameters
    ----------
    description : ArmDescription
        The arm (its controlled joints, in order).
    positions : array_like, shape (n,) or (K, n)
        One position per controlled joint, or K of them (a trajectory's samples,
        or a reference's lowest and highest value).
    what : str
        What the positions are, for the message (``initial_position``, ...).

    Raises
    ------
    JointLimitError
        ``reference: joint 'elbow' at 0.4 rad is outside its range [-2.88, 0] rad``.

    """
    lower, upper = description.position_limits()
    values = np.atleast_2d(np.asarray(positions, dtype=float))
    if values.shape[-1] != lower.size:
        raise ValueError(f'{what} must have {lower.size} entries per sample (one per '
                         f'controlled joint), got {values.shape[-1]}')
    below = values < lower - TOLERANCE
    above = values > upper + TOLERANCE
    bad = np.flatnonzero((below | above).any(axis=0))
    if bad.size == 0:
        return
    i = int(bad[0])
    column = values[:, i]
    value = float(column[below[:, i]].min() if below[:, i].any() else column[above[:, i]].max())
    unit = _unit(description.joint_types()[i])
    others = f' (and {bad.size - 1} more joint(s))' if bad.size > 1 else ''
    raise JointLimitError(f'{what}: joint {description.joint_names[i]!r} at {value:.6g} {unit} '
                          f'is outside its range [{lower[i]:.6g}, {upper[i]:.6g}] {unit}'
                          f'{others}')


class VelocityWatch:
    """
    Counts joint states whose speed exceeds the URDF's ``<limit velocity>``.

    Parameters
    ----------
    joint_names : sequence of str
        The controlled joints.
    limits : sequence of float
        Their velocity limits; inf (or <= 0 in the URDF: no limit) is never exceeded.

    """

    def __init__(self, joint_names: Sequence[str], limits):
        self.joint_names = tuple(joint_names)
        self.limits = np.asarray(limits, dtype=float)
        self.exceeded = 0                       # states with at least one joint too fast
        self.per_joint: Dict[str, int] = {}     # joint -> states in which it was too fast
        self.peak = {}                          # joint -> largest speed seen beyond its limit
        self._active = bool(np.isfinite(self.limits).any())

    @classmethod
    def of(cls, description) -> 'VelocityWatch':
        """Return the watch of an arm's controlled joints."""
        return cls(description.joint_names, description.velocity_limits())

    def check(self, qd) -> tuple:
        """Count one state; return the names of the joints beyond their limit (empty: none)."""
        if not self._active:
            return ()
        speed = np.abs(np.asarray(qd, dtype=float))
        over = np.flatnonzero(speed > self.limits)
        if over.size == 0:
            return ()
        self.exceeded += 1
        names = tuple(self.joint_names[i] for i in over)
        for i, name in zip(over, names):
            self.per_joint[name] = self.per_joint.get(name, 0) + 1
            self.peak[name] = max(self.peak.get(name, 0.0), float(speed[i]))
        return names

    def message(self) -> str:
        """Return one line on what was exceeded, or '' when nothing was."""
        if not self.exceeded:
            return ''
        name = max(self.per_joint, key=self.per_joint.get)
        limit = float(self.limits[self.joint_names.index(name)])
        return (f'velocity limit exceeded in {self.exceeded} state(s): joint {name!r} up to '
                f'{self.peak[name]:.3g} (limit {limit:g})')

    def report(self) -> dict:
        """Return the counts as plain data (for /diagnostics)."""
        return {'velocity_limit_exceeded': self.exceeded,
                'velocity_limit_joints': ','.join(sorted(self.per_joint)),
                'velocity_limit_worst_ratio': max(
                    (self.peak[n] / self.limits[self.joint_names.index(n)]
                     for n in self.peak), default=0.0) if self.peak else 0.0}
