"""
Reference trajectories y_track(t) for the controllers.

Each reference returns position, velocity and acceleration for the 4 joints
at time t (a float, or an array of times for a batch of samples).
"""

from typing import Mapping, NamedTuple, Sequence

from flma_ros.settings import ReferenceSettings
from flma_ros.validation import N_JOINTS, per_joint
import numpy as np


class ReferenceSample(NamedTuple):
    """y, y' and y'' of the reference, each shape (4,) (or (K, 4) for K times)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


class ConstantReference:
    """
    A set point, the same at every time (Section 3: pi/6 for every joint).

    Parameters
    ----------
    value : float or sequence of 4 float
        y_track for each joint [rad].

    """

    kind = 'constant'

    def __init__(self, value):
        self.value = per_joint('reference value', value)

    def sample(self, t) -> ReferenceSample:
        """Return y, y', y'' at time(s) t."""
        shape = np.shape(t) + (N_JOINTS,)
        zeros = np.zeros(shape)
        return ReferenceSample(np.broadcast_to(self.value, shape).copy(), zeros, zeros.copy())

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'type': self.kind, 'value': self.value.tolist()}


class SinusoidReference:
    """
    y_i(t) = offset_i + amplitude_i sin(frequency_i t + phase_i).

    Parameters
    ----------
    amplitude, frequency, phase, offset : float or sequence of 4 float
        Per joint; frequency in rad/s.

    """

    kind = 'sinusoid'

    def __init__(self, amplitude, frequency, phase, offset):
        self.amplitude = per_joint('reference amplitude', amplitude)
        self.frequency = per_joint('reference frequency', frequency)
        self.phase = per_joint('reference phase', phase)
        self.offset = per_joint('reference offset', offset)

    def sample(self, t) -> ReferenceSample:
        """Return y, y', y'' at time(s) t."""
        angle = np.multiply.outer(np.asarray(t, dtype=float), self.frequency) + self.phase
        s, c = np.sin(angle), np.cos(angle)
        w = self.frequency
        return ReferenceSample(self.offset + self.amplitude * s,
                               self.amplitude * w * c,
                               -self.amplitude * w * w * s)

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
    positions : array_like, shape (len(times), 4)

    """

    kind = 'sampled'

    def __init__(self, times: Sequence[float], positions):
        from scipy.interpolate import CubicSpline
        t = np.asarray(times, dtype=float)
        y = np.asarray(positions, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError('sampled reference needs at least 2 sample times')
        if y.shape != (t.size, N_JOINTS):
            raise ValueError(f'sampled reference positions must have shape ({t.size}, 4), '
                             f'got {y.shape}')
        if not (np.isfinite(t).all() and np.isfinite(y).all()):
            raise ValueError('sampled reference contains non-finite values')
        if np.any(np.diff(t) <= 0.0):
            raise ValueError('sampled reference times must be strictly increasing')
        self.times, self.positions = t, y
        self._spline = CubicSpline(t, y, axis=0, bc_type='clamped')

    def sample(self, t) -> ReferenceSample:
        """Return y, y', y'' at time(s) t."""
        tc = np.clip(np.asarray(t, dtype=float), self.times[0], self.times[-1])
        inside = ((np.asarray(t) >= self.times[0]) & (np.asarray(t) <= self.times[-1]))[..., None]
        return ReferenceSample(self._spline(tc),
                               np.where(inside, self._spline(tc, 1), 0.0),
                               np.where(inside, self._spline(tc, 2), 0.0))

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'type': self.kind, 'times': self.times.tolist(),
                'positions': self.positions.tolist()}


def make_reference(settings: ReferenceSettings, n_joints: int = N_JOINTS):
    """
    Return the reference that ``settings`` (``controller.reference``) describes.

    Raises
    ------
    ValueError
        For per-joint values of the wrong length or a malformed sampled trajectory.

    """
    if settings.type == 'constant':
        return ConstantReference(settings.value)
    if settings.type == 'sinusoid':
        return SinusoidReference(settings.amplitude, settings.frequency, settings.phase,
                                 settings.offset)
    times, positions = settings.times, settings.positions
    if not times or len(positions) != len(times) * n_joints:
        raise ValueError(f'a sampled reference needs positions with {n_joints} entries per '
                         f'sample time: {len(times)} times, {len(positions)} positions')
    return SampledReference(times, np.reshape(positions, (len(times), n_joints)))


def reference_from_mapping(settings: Mapping):
    """
    Rebuild a reference from its ``describe()`` data (as a bag's metadata holds it).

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
        return builder(**options)
    except TypeError as err:
        raise ValueError(f'bad settings for a {kind} reference: {err}') from err


_SETTINGS = {'constant': {'value'}, 'sinusoid': {'amplitude', 'frequency', 'phase', 'offset'},
             'sampled': {'times', 'positions'}}
