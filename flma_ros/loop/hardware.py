"""
The hardware interface of the control cycle: read the joints' state, write their torques.

As a ros2_control hardware component does, ``Hardware`` gives the cycle two
calls: ``read()`` returns the state of the controlled joints now (position,
velocity, and the effort applied over the period that just ended), and
``write(tau)`` hands over the torques for the coming period. A driver for a
real arm implements these two; ``SimulatedHardware`` implements them over a
``flma_ros.sim`` engine, whose arm is stepped by the cycle (``write``
integrates the coming period with the torque held), not by wall time: a
run is the same however late its cycles come. ``state_problem`` is the
check that a state is physical (the plant's divergence test).
"""

from abc import ABC, abstractmethod
from typing import NamedTuple, Optional, Sequence

from flma_ros.sim.engine import PlantEngine
import numpy as np


class JointReading(NamedTuple):
    """The controlled joints' state, and the torque applied over the period that ended."""

    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def state_problem(q: np.ndarray, qd: np.ndarray, max_speed: float,
                  max_position: float) -> Optional[str]:
    """Return what makes a state unphysical (non-finite, too fast, too far), or None."""
    speed, position = float(np.abs(qd).max()), float(np.abs(q).max())
    if speed <= max_speed and position <= max_position:     # (false for nan)
        return None
    if not (np.isfinite(q).all() and np.isfinite(qd).all()):
        return 'a non-finite state'
    if speed > max_speed:
        return f'a joint speed of {speed:.3g} rad/s, beyond max_speed {max_speed:g}'
    return f'a joint position of {position:.3g}, beyond max_position {max_position:g}'


class Hardware(ABC):
    """What the control cycle reads and writes once per period (a ros2_control system)."""

    joint_names: Sequence[str]

    @abstractmethod
    def read(self) -> JointReading:
        """Return the state of the controlled joints now."""

    @abstractmethod
    def write(self, tau: np.ndarray) -> None:
        """Apply ``tau`` (one torque per joint, finite) over the coming period."""


class SimulatedHardware(Hardware):
    """
    A ``flma_ros.sim`` engine as hardware: ``write`` steps the simulated arm by one period.

    Parameters
    ----------
    engine : PlantEngine
        The simulated arm (``model`` or ``mujoco``); reset to (q0, qd0) here.
    period : float
        The control period T [s]; period k runs from k T to (k + 1) T.
    q0, qd0 : array_like
        The initial state.

    """

    def __init__(self, engine: PlantEngine, period: float, q0, qd0):
        self.joint_names = tuple(engine.joint_names)
        self.period = float(period)
        self.engine = engine
        self.k = 0                                  # periods integrated
        self._reading = JointReading(np.array(q0, dtype=float), np.array(qd0, dtype=float),
                                     np.zeros(engine.n_joints))
        engine.reset(self._reading.position, self._reading.velocity)

    def read(self) -> JointReading:
        """Return the state at the end of the last period written (the initial one at first)."""
        return self._reading

    def write(self, tau: np.ndarray) -> None:
        """Integrate period k with ``tau`` held; a model that fails gives a non-finite state."""
        try:
            with np.errstate(all='ignore'):
                q, qd, applied = self.engine.step(self.k * self.period, tau, self.period)
        except ValueError:                       # the model refuses non-finite intermediates
            q = qd = np.full(self.engine.n_joints, np.nan)
            applied = np.asarray(tau, dtype=float)
        self._reading = JointReading(q, qd, np.asarray(applied, dtype=float))
        self.k += 1

    def use_engine(self, engine: PlantEngine) -> None:
        """Go on with ``engine`` (changed plant settings) from the current state."""
        if engine is not self.engine:
            engine.reset(self._reading.position, self._reading.velocity)
            self.engine = engine
