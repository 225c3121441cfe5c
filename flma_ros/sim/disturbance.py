"""
theta_noise, the disturbance of eqs. (111)-(112): a sinusoid added to chosen state rates.

The plant applies it; Theorem 1 (``flma_ros.theory.theorem1``) takes its channels q_j*
and its bound.
"""

from dataclasses import dataclass
import math
from typing import Optional, Sequence

from flma_ros.arm.flma import N_JOINTS as FLMA_JOINTS
from flma_ros.params import DisturbanceSettings, SettingsError
import numpy as np


@dataclass(frozen=True)
class Disturbance:
    """
    theta_noise: amplitude sin(frequency t + phase) added to chosen state rates.

    ``channels`` index the paper's state x = [th1, th1', th2, th2', ...] of
    an arm of ``n_joints`` joints; the paper (eqs. 111-112) adds sin t to x1'
    and x3' (indices 0 and 2): each channel j is the unit vector q_j* and
    theta_noise_j the same sinusoid. ``n_joints`` has no default: the arm's own.
    """

    amplitude: float
    frequency: float
    phase: float
    channels: Sequence[int]
    n_joints: int

    def __post_init__(self):
        """Validate the settings."""
        for name in ('amplitude', 'frequency', 'phase'):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f'disturbance {name} must be finite, got {value}')
            object.__setattr__(self, name, value)
        n_states = 2 * int(self.n_joints)
        channels = tuple(int(c) for c in self.channels)
        if not channels or any(c < 0 or c >= n_states for c in channels) \
                or len(set(channels)) != len(channels):
            raise ValueError(f'disturbance channels must be distinct state indices '
                             f'0..{n_states - 1}, got {list(self.channels)}')
        object.__setattr__(self, 'channels', channels)

    @classmethod
    def from_settings(cls, settings: DisturbanceSettings,
                      n_joints: int) -> Optional['Disturbance']:
        """Return the disturbance the settings describe; ``type: none`` gives None."""
        if settings.type == 'none':
            return None
        try:
            return cls(settings.amplitude, settings.frequency, settings.phase, settings.channels,
                       n_joints)
        except ValueError as err:
            raise SettingsError(str(err)) from err

    @classmethod
    def paper(cls, n_joints: int = FLMA_JOINTS) -> 'Disturbance':
        """
        Return the paper's theta_noise (eqs. 111-112) with the amplitude of config/flma.yaml.

        The paper's disturbance is the FLMA's: its four joints unless told otherwise.
        """
        return cls.from_settings(DisturbanceSettings.default().replace(type='paper'), n_joints)

    @property
    def n_states(self) -> int:
        """Return the length 2 n of the paper's state x."""
        return 2 * self.n_joints

    @property
    def q_star(self) -> np.ndarray:
        """Return the noise-adjoint vectors q_j* as columns, shape (2 n, p)."""
        q_star = np.zeros((self.n_states, len(self.channels)))
        q_star[list(self.channels), range(len(self.channels))] = 1.0
        return q_star

    def sup_norm(self) -> float:
        """Return sup_t ||theta_noise(t)|| = |amplitude| sqrt(p)."""
        return abs(self.amplitude) * math.sqrt(len(self.channels))

    def state_rate(self, t: float) -> np.ndarray:
        """Return sum_j q_j* theta_noise_j(t), shape (2 n,)."""
        rate = np.zeros(self.n_states)
        rate[list(self.channels)] = self.amplitude * math.sin(self.frequency * t + self.phase)
        return rate

    def integral(self, t0: float, t1: float) -> np.ndarray:
        """Return the integral of ``state_rate`` from t0 to t1, shape (2 n,)."""
        w, h = self.frequency, t1 - t0
        if w == 0.0:
            value = self.amplitude * math.sin(self.phase) * h
        else:   # cos a - cos b = 2 sin((a + b) / 2) sin((b - a) / 2), exact for small h
            value = (2.0 * self.amplitude * math.sin(w * 0.5 * (t0 + t1) + self.phase)
                     * math.sin(0.5 * w * h) / w)
        out = np.zeros(self.n_states)
        out[list(self.channels)] = value
        return out

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'amplitude': self.amplitude, 'frequency': self.frequency, 'phase': self.phase,
                'channels': list(self.channels)}
