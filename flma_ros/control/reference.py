"""
Reference trajectories y_track(t) for the controllers.

Each reference returns position, velocity and acceleration for its joints
(``n_joints``, 4 for the FLMA) at time t (a float, or an array of times for a
batch of samples).
"""

from typing import Mapping, NamedTuple, Sequence

from flma_ros.params import ReferenceSettings
from flma_ros.params.checks import per_joint
import numpy as np


class ReferenceSample(NamedTuple):
    """y, y' and y'' of the reference, each shape (n,) (or (K, n) for K times)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


class ConstantReference:
    """
    A set point, the same at every time (Section 3: pi/6 for every joint).

    Parameters
    ----------
    value : float or sequence of n_joints float
        y_track for each joint [rad].
    n_joints : int
        Number of joints.

    """

    kind = 'constant'

    def __init__(self, value, n_joints: int):
        self.value = per_joint('reference value', value, n_joints=n_joints)
        self.n_joints = n_joints
        zeros = np.zeros(n_joints)
        # one sample serves every scalar time (read-only: a caller cannot change it for others)
        self._sample = ReferenceSample(self.value.copy(), zeros, zeros.copy())
        for array in self._sample:
            array.setflags(write=False)

    def sample(self, t) -> ReferenceSample:
        """Return y, y', y'' at time(s) t."""
        if np.ndim(t) == 0:
            return self._sample
        shape = np.shape(t) + (self.n_joints,)
        zeros = np.zeros(shape)
        return ReferenceSample(np.broadcast_to(self.value, shape).copy(), zeros, zeros.copy())

    def position_range(self):
        """Return the lowest and the highest y_i over all time, shape (2, n)."""
        return np.stack([self.value, self.value])

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'type': self.kind, 'value': self.value.tolist()}


class SinusoidReference:
    """
    y_i(t) = offset_i + amplitude_i sin(frequency_i t + phase_i).

    Parameters
    ----------
    amplitude, frequency, phase, offset : float or sequence of n_joints float
        Per joint; frequency in rad/s.
    n_joints : int
        Number of joints.

    """

    kind = 'sinusoid'

    def __init__(self, amplitude, frequency, phase, offset, n_joints: int):
        self.n_joints = n_joints
        self.amplitude = per_joint('reference amplitude', amplitude, n_joints=n_joints)
        self.frequency = per_joint('reference frequency', frequency, n_joints=n_joints)
        self.phase = per_joint('reference phase', phase, n_joints=n_joints)
        self.offset = per_joint('reference offset', offset, n_joints=n_joints)

    def sample(self, t) -> ReferenceSample:
        """Return y, y', y'' at time(s) t."""
        angle = np.multiply.outer(np.asarray(t, dtype=float), self.frequency) + self.phase
        s, c = np.sin(angle), np.cos(angle)
        w = self.frequency
        return ReferenceSample(self.offset + self.amplitude * s,
                               self.amplitude * w * c,
                               -self.amplitude * w * w * s)

    def position_range(self):
        """Return the lowest and the highest y_i over all time, shape (2, n)."""
        moving = self.frequency != 0.0
        still = self.offset + self.amplitude * np.sin(self.phase)     # frequency 0: constant
        return np.stack([np.where(moving, self.offset - np.abs(self.amplitude), still),
                         np.where(moving, self.offset + np.abs(self.amplitude), still)])

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'type': self.kind, 'amplitude': self.amplitude.tolist(),
                'frequency': self.frequency.tolist(), 'phase': self.phase.tolist(),
                'offset': self.offset.tolist()}


class SampledReference:
    """
    A trajectory given at sample times, interpolated by a cubic spline.

    Before the first and after the last sample the end values are held
    (velocity and acceleration zero).

    Parameters
    ----------
    times : sequence of float, strictly increasing, at least 2
    positions : array_like, shape (len(times), n_joints)
    n_joints : int
        Number of joints.

    """

    kind = 'sampled'

    def __init__(self, times: Sequence[float], positions, n_joints: int):
        from scipy.interpolate import CubicSpline
        t = np.asarray(times, dtype=float)
        y = np.asarray(positions, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError('sampled reference needs at least 2 sample times')
        if y.shape != (t.size, n_joints):
            raise ValueError(f'sampled reference positions must have shape '
                             f'({t.size}, {n_joints}), got {y.shape}')
        if not (np.isfinite(t).all() and np.isfinite(y).all()):
            raise ValueError('sampled reference contains non-finite values')
        if np.any(np.diff(t) <= 0.0):
            raise ValueError('sampled reference times must be strictly increasing')
        self.times, self.positions, self.n_joints = t, y, n_joints
        self._spline = CubicSpline(t, y, axis=0, bc_type='clamped')

    def sample(self, t) -> ReferenceSample:
        """Return y, y', y'' at time(s) t."""
        tc = np.clip(np.asarray(t, dtype=float), self.times[0], self.times[-1])
        inside = ((np.asarray(t) >= self.times[0]) & (np.asarray(t) <= self.times[-1]))[..., None]
        return ReferenceSample(self._spline(tc),
                               np.where(inside, self._spline(tc, 1), 0.0),
                               np.where(inside, self._spline(tc, 2), 0.0))

    def position_range(self):
        """Return the lowest and the highest y_i of the spline (its extrema too), shape (2, n)."""
        from scipy.interpolate import CubicSpline
        low, high = self.positions.min(axis=0), self.positions.max(axis=0)
        for j in range(self.n_joints):
            spline = CubicSpline(self.times, self.positions[:, j], bc_type='clamped')
            turns = spline.derivative().roots(extrapolate=False)
            turns = turns[np.isfinite(turns)]
            if turns.size:
                values = spline(turns)
                low[j], high[j] = min(low[j], values.min()), max(high[j], values.max())
        return np.stack([low, high])

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'type': self.kind, 'times': self.times.tolist(),
                'positions': self.positions.tolist()}


def make_reference(settings: ReferenceSettings, n_joints: int):
    """
    Return the reference that ``settings`` (``controller.reference``) describes.

    Raises
    ------
    ValueError
        For per-joint values of the wrong length or a malformed sampled trajectory.

    """
    if settings.type == 'constant':
        return ConstantReference(settings.value, n_joints)
    if settings.type == 'sinusoid':
        return SinusoidReference(settings.amplitude, settings.frequency, settings.phase,
                                 settings.offset, n_joints)
    times, positions = settings.times, settings.positions
    if not times or len(positions) != len(times) * n_joints:
        raise ValueError(f'a sampled reference needs positions with {n_joints} entries per '
                         f'sample time: {len(times)} times, {len(positions)} positions')
    return SampledReference(times, np.reshape(positions, (len(times), n_joints)), n_joints)


def reference_from_mapping(settings: Mapping, n_joints: int):
    """
    Rebuild a reference of ``n_joints`` joints from its ``describe()`` data (a bag's metadata).

    ``{'type': 'constant', 'value': ...}``, ``{'type': 'sinusoid', 'amplitude': ...,
    'frequency': ..., 'phase': ..., 'offset': ...}`` or ``{'type': 'sampled',
    'times': [...], 'positions': [[...], ...]}``.
    """
    if not isinstance(settings, Mapping) or 'type' not in settings:
        raise ValueError(f'reference must be a mapping with a type, got {settings!r}')
    options = dict(settings)
    kind = options.pop('type')
    if kind not in _SETTINGS:
        raise ValueError(f'unknown reference type {kind!r}; use one of {", ".join(_SETTINGS)}')
    unknown = sorted(set(options) - _SETTINGS[kind])
    if unknown:
        raise ValueError(f'unknown {kind} reference setting(s): {", ".join(unknown)}')
    builder = {'constant': ConstantReference, 'sinusoid': SinusoidReference,
               'sampled': SampledReference}[kind]
    try:
        return builder(**options, n_joints=n_joints)
    except TypeError as err:
        raise ValueError(f'bad settings for a {kind} reference: {err}') from err


_SETTINGS = {'constant': {'value'}, 'sinusoid': {'amplitude', 'frequency', 'phase', 'offset'},
             'sampled': {'times', 'positions'}}
