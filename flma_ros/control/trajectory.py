"""
Joint trajectories (trajectory_msgs/JointTrajectory as plain data) as references.

``make_trajectory`` validates a ``TrajectoryData`` (joint names, points with
``time_from_start``, positions, optional velocities and accelerations, a start
time: 0 = now) against the controlled joints and returns a
``TrajectoryReference``: ``sample(t)`` returns a ``ReferenceSample`` as every
reference of ``flma_ros.control.reference`` does, so the laws, the controller
node and the predictor use it unchanged. The semantics follow ros2_controllers'
joint_trajectory_controller (docs/control.md, "Trajectories"):

- the spline starts at the start time from the current reference's sample
  there (y, y', y''), so that a new trajectory replaces the current one from
  its start continuous in y and y' (and y'' where accelerations are given);
  before its start the current reference goes on;
- positions and velocities: cubic Hermite segments; positions, velocities and
  accelerations: quintic segments; positions only: the C2 cubic spline through
  the points, clamped to the current velocity at the start and to rest at the
  last point (joint_trajectory_controller interpolates linearly there; a
  linear reference has a velocity step at every point, which a law that
  feeds y' forward turns into a torque step);
- after the last point its position is held (y' = y'' = 0);
- joints matched by name; a trajectory for a subset of the joints holds the
  others at their reference position at the start (they come to rest there by
  the first point, through the same interpolation).
"""

import bisect
import copy
from typing import NamedTuple, Optional, Sequence

from flma_ros.arm.limits import check_positions
from flma_ros.control.reference import ConstantReference, ReferenceSample
import numpy as np


class TrajectoryPoint(NamedTuple):
    """One point of a trajectory: seconds after its start, one value per named joint."""

    time_from_start: float
    positions: Sequence[float]
    velocities: Sequence[float] = ()
    accelerations: Sequence[float] = ()


class TrajectoryData(NamedTuple):
    """A JointTrajectory message as plain data; ``start`` [s] on the states' clock, 0: now."""

    joint_names: Sequence[str]
    points: Sequence[TrajectoryPoint]
    start: float = 0.0


class TrajectoryReference:
    """
    A spline from the current reference's sample at ``start`` through the points.

    Parameters
    ----------
    start : float
        The start time [s] (the first knot).
    initial : ReferenceSample
        y, y', y'' at ``start`` (the reference it replaces, sampled there).
    times : array_like, shape (K,)
        The points' times [s], after ``start``, strictly increasing.
    positions, velocities, accelerations : array_like, shape (K, n)
        Per point; velocities and accelerations may be None (see the module).
    before : reference or None
        What is sampled before ``start`` (None: ``initial`` held).

    """

    kind = 'trajectory'

    def __init__(self, start: float, initial: ReferenceSample, times, positions,
                 velocities=None, accelerations=None, before=None):
        self.start = float(start)
        self.times = np.asarray(times, dtype=float)
        self.positions = np.asarray(positions, dtype=float)
        self.velocities = None if velocities is None else np.asarray(velocities, dtype=float)
        self.accelerations = None if accelerations is None else \
            np.asarray(accelerations, dtype=float)
        self.initial = ReferenceSample(*(np.asarray(a, dtype=float).copy() for a in initial))
        self.n_joints = self.positions.shape[1]
        self.before = before
        self.end = float(self.times[-1])
        self.interpolation, self._spline = _spline(self.start, self.initial, self.times,
                                                   self.positions, self.velocities,
                                                   self.accelerations)
        self._derivatives = (self._spline.derivative(1), self._spline.derivative(2))
        # the scalar path (one sample per state): per interval, the power-form coefficients of
        # y, y', y'' side by side (lower degrees padded with zeros): one product per sample
        degree = self._spline.c.shape[0] - 1
        blocks = np.zeros((self.times.size, degree + 1, 3 * self.n_joints))
        for m, piece in enumerate((self._spline, *self._derivatives)):
            rows = piece.c.shape[0]
            blocks[:, degree + 1 - rows:, m * self.n_joints:(m + 1) * self.n_joints] = \
                np.moveaxis(piece.c, 0, 1)
        self._blocks, self._powers = blocks, np.arange(degree, -1, -1)
        self._breaks = self._spline.x.tolist()
        zeros = np.zeros(self.n_joints)
        self._hold = ReferenceSample(self.positions[-1].copy(), zeros, zeros.copy())

    def sample(self, t) -> ReferenceSample:
        """Return y, y', y'' at time(s) t."""
        if isinstance(t, float) or np.ndim(t) == 0:
            t = float(t)
            if t < self.start:
                return self.before.sample(t) if self.before is not None else \
                    ReferenceSample(self.initial.position, np.zeros(self.n_joints),
                                    np.zeros(self.n_joints))
            if t > self.end:
                return self._hold
            return self._at(t)
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, self.start, self.end)
        inside = ((t >= self.start) & (t <= self.end))[..., None]
        out = [self._spline(tc), np.where(inside, self._derivatives[0](tc), 0.0),
               np.where(inside, self._derivatives[1](tc), 0.0)]
        out[0][t > self.end] = self._hold.position
        early = t < self.start
        if early.any():
            ahead = self.before.sample(t[early]) if self.before is not None else ReferenceSample(
                np.broadcast_to(self.initial.position, (int(early.sum()), self.n_joints)),
                np.zeros((int(early.sum()), self.n_joints)),
                np.zeros((int(early.sum()), self.n_joints)))
            for array, value in zip(out, ahead):
                array[early] = value
        return ReferenceSample(*out)

    def _at(self, t: float) -> ReferenceSample:
        """Return y, y', y'' at one t in [start, end] (the PPolys' own values, evaluated here)."""
        i = min(max(bisect.bisect_right(self._breaks, t) - 1, 0), len(self._breaks) - 2)
        values = np.power(t - self._breaks[i], self._powers) @ self._blocks[i]
        n = self.n_joints
        return ReferenceSample(values[:n], values[n:2 * n], values[2 * n:])

    def spline_range(self) -> np.ndarray:
        """Return the lowest and the highest y_i from the start on, shape (2, n)."""
        knots = np.vstack([self.initial.position, self.positions])
        low, high = knots.min(axis=0), knots.max(axis=0)
        from scipy.interpolate import PPoly
        for j in range(self.n_joints):
            piece = PPoly(self._spline.c[..., j], self._spline.x)
            turns = piece.derivative().roots(extrapolate=False)
            turns = turns[np.isfinite(turns)]
            if turns.size:
                values = piece(turns)
                low[j], high[j] = min(low[j], values.min()), max(high[j], values.max())
        return np.stack([low, high])

    def position_range(self) -> np.ndarray:
        """Return the lowest and the highest y_i over all time, shape (2, n)."""
        out = self.spline_range()
        if self.before is not None:
            earlier = self.before.position_range()
            out = np.stack([np.minimum(out[0], earlier[0]), np.maximum(out[1], earlier[1])])
        return out

    def forget_before(self) -> 'TrajectoryReference':
        """Return this trajectory without what came before its start (the initial sample held)."""
        out = copy.copy(self)
        out.before = None
        return out

    def describe(self) -> dict:
        """Return the trajectory as plain data (absolute times [s])."""
        def rows(values):
            return None if values is None else values.tolist()
        return {'type': self.kind, 'interpolation': self.interpolation, 'start': self.start,
                'initial': [a.tolist() for a in self.initial], 'times': self.times.tolist(),
                'positions': rows(self.positions), 'velocities': rows(self.velocities),
                'accelerations': rows(self.accelerations)}


def _spline(start, initial, times, positions, velocities, accelerations):
    """Return (interpolation name, PPoly over [start, times...] of shape (n,))."""
    from scipy.interpolate import BPoly, CubicHermiteSpline, CubicSpline, PPoly
    knots = np.concatenate([[start], times])
    y = np.vstack([initial.position, positions])
    if velocities is None:
        zeros = np.zeros(positions.shape[1])
        return 'cubic_spline', CubicSpline(knots, y, axis=0,
                                           bc_type=((1, initial.velocity), (1, zeros)))
    v = np.vstack([initial.velocity, velocities])
    if accelerations is None:
        return 'cubic', CubicHermiteSpline(knots, y, v, axis=0)
    a = np.vstack([initial.acceleration, accelerations])
    pieces = [PPoly.from_bernstein_basis(BPoly.from_derivatives(
        knots, [[y[i, j], v[i, j], a[i, j]] for i in range(knots.size)]))
        for j in range(y.shape[1])]
    return 'quintic', PPoly(np.stack([p.c for p in pieces], axis=-1), knots)


def _values(points, field: str, n: int, required: bool) -> Optional[np.ndarray]:
    """Return one field of every point as (K, n), None when no point has it."""
    lengths = [len(getattr(p, field)) for p in points]
    if not required and not any(lengths):
        return None
    for i, length in enumerate(lengths):
        if length != n:
            given = 'every point or none' if not required else f'{n} (one per joint name)'
            raise ValueError(f'trajectory point {i} has {length} {field}: give {given}'
                             + ('' if required else f' with {n} each'))
    out = np.array([list(getattr(p, field)) for p in points], dtype=float)
    if not np.isfinite(out).all():
        i = int(np.flatnonzero(~np.isfinite(out).all(axis=1))[0])
        raise ValueError(f'trajectory point {i} has a non-finite {field[:-1]}')
    return out


def _check_names(names: Sequence[str], joint_names: Sequence[str]) -> list:
    """Return the column of each controlled joint the trajectory names (None: not named)."""
    if not names:
        raise ValueError('trajectory names no joint')
    seen = set()
    for name in names:
        if name in seen:
            raise ValueError(f'trajectory names joint {name!r} twice')
        seen.add(name)
        if name not in joint_names:
            raise ValueError(f'trajectory names unknown joint {name!r} (the controlled '
                             f'joints: {", ".join(joint_names)})')
    return [list(names).index(j) if j in seen else None for j in joint_names]


def _check_times(points) -> np.ndarray:
    if not points:
        raise ValueError('trajectory has no points')
    times = np.array([float(p.time_from_start) for p in points])
    if not np.isfinite(times).all():
        raise ValueError('trajectory has a non-finite time_from_start')
    if times[0] <= 0.0:
        raise ValueError(f'trajectory point 0 has time_from_start {times[0]:g} s: the first '
                         'point must come after the start (> 0)')
    bad = np.flatnonzero(np.diff(times) <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ValueError(f'trajectory times must increase: point {i} at {times[i]:g} s after '
                         f'point {i - 1} at {times[i - 1]:g} s')
    return times


def _start_time(start: float, now: float, tolerance: float) -> float:
    start = float(start)
    if not np.isfinite(start):
        raise ValueError('trajectory start time is not finite')
    if start == 0.0:
        return now
    if start < now - tolerance:
        raise ValueError(f'trajectory starts {now - start:.6g} s in the past (at {start:.6g} s, '
                         f'now {now:.6g} s; start_tolerance {tolerance:g} s)')
    return max(start, now)


def make_trajectory(data: TrajectoryData, joint_names: Sequence[str], now: float, current,
                    description=None, start_tolerance: float = 0.0) -> TrajectoryReference:
    """
    Return the reference a trajectory describes, replacing ``current`` from its start.

    Parameters
    ----------
    data : TrajectoryData
        The trajectory (``start`` 0: ``now``; within ``start_tolerance`` before ``now``:
        ``now``).
    joint_names : sequence of str
        The controlled joints, in the order of the reference's values.
    now : float
        The current time [s] (on the states' clock).
    current : reference
        What is tracked now (any reference); sampled at the start.
    description : ArmDescription or None
        The arm, for its joint limits (None: not checked).
    start_tolerance : float
        How far in the past a trajectory may start [s].

    Raises
    ------
    ValueError
        One line naming the problem.

    """
    n = len(joint_names)
    columns = _check_names(data.joint_names, joint_names)
    points = list(data.points)
    times = _check_times(points)
    given = len(data.joint_names)
    positions = _values(points, 'positions', given, True)
    velocities = _values(points, 'velocities', given, False)
    accelerations = _values(points, 'accelerations', given, False)
    if accelerations is not None and velocities is None:
        raise ValueError('trajectory gives accelerations without velocities')
    start = _start_time(data.start, now, start_tolerance)
    initial = current.sample(start)
    full = [np.repeat(initial.position[None, :], len(points), axis=0),
            None if velocities is None else np.zeros((len(points), n)),
            None if accelerations is None else np.zeros((len(points), n))]
    for j, column in enumerate(columns):
        if column is not None:
            for out, values in zip(full, (positions, velocities, accelerations)):
                if out is not None:
                    out[:, j] = values[:, column]
    if description is not None:
        check_positions(description, full[0], 'trajectory')
    if isinstance(current, TrajectoryReference) and current.start <= now:
        current = current.forget_before()         # what came before it is past
    out = TrajectoryReference(start, initial, start + times, *full, before=current)
    if description is not None:
        check_positions(description, out.spline_range(), 'trajectory (between its points)')
    return out


def hold(position) -> ConstantReference:
    """Return the reference holding ``position`` (y' = y'' = 0): an aborted trajectory's."""
    value = np.asarray(position, dtype=float)
    return ConstantReference(value, value.size)
