"""
A trajectory's path and goal tolerances, judged state by state (joint_trajectory_controller's).

``GoalWatch`` follows one ``TrajectoryReference``: from its start to its last
point every joint's position error |theta_i - y_i(t)| must stay within its
``path_tolerance`` (0: not checked), else the outcome is ``aborted_path_error``;
after the last point the goal is ``reached`` at the first state with every
|theta_i - y_i(end)| within ``goal_tolerance`` (0: not checked), and ``late``
if that has not happened ``goal_time`` seconds after the last point (0: no
limit). The errors are in the joint positions theta, whatever the law's
target (with ``controller.target: sigma`` theta follows y through
sigma = theta + theta', about 1 s behind: docs/control.md).
"""

from typing import NamedTuple, Optional

import numpy as np

REACHED = 'reached'
ABORTED = 'aborted_path_error'
LATE = 'late'
EXECUTING = 'executing'


class Tolerances(NamedTuple):
    """Per joint path and goal error [rad] (0: not checked), goal time [s] (0: no limit)."""

    path: np.ndarray
    goal: np.ndarray
    goal_time: float


class Outcome(NamedTuple):
    """How a trajectory ended: at which state time, on which joint, by how much."""

    result: str
    time: float
    joint: str = ''
    error: float = 0.0

    def message(self) -> str:
        """Return one line on the outcome."""
        if self.result == REACHED:
            return f'trajectory reached its goal at t = {self.time:.3f} s'
        if self.result == ABORTED:
            return (f'trajectory aborted at t = {self.time:.3f} s: joint {self.joint!r} '
                    f'{self.error:.3g} rad off its path; holding the position')
        return (f'trajectory late: joint {self.joint!r} {self.error:.3g} rad off its goal at '
                f't = {self.time:.3f} s; holding the position')


class GoalWatch:
    """Judges the states of one trajectory against its tolerances."""

    def __init__(self, trajectory, tolerances: Tolerances, joint_names):
        self.trajectory = trajectory
        self.tolerances = tolerances
        self.joint_names = tuple(joint_names)
        self.outcome: Optional[Outcome] = None
        self.largest_path_error = 0.0

    @property
    def state(self) -> str:
        """Return ``executing`` or the outcome's result."""
        return EXECUTING if self.outcome is None else self.outcome.result

    def check(self, t: float, q) -> Optional[Outcome]:
        """Judge the state at time t; return the outcome when it is decided by this state."""
        traj, tol = self.trajectory, self.tolerances
        if self.outcome is not None or t < traj.start:
            return None
        q = np.asarray(q, dtype=float)
        if t <= traj.end:
            error = np.abs(q - traj.sample(t).position)
            self.largest_path_error = max(self.largest_path_error, float(error.max()))
            over = np.flatnonzero((tol.path > 0.0) & (error > tol.path))
            if over.size:
                return self._decide(ABORTED, t, error, over)
            return None
        error = np.abs(q - traj.positions[-1])
        over = np.flatnonzero((tol.goal > 0.0) & (error > tol.goal))
        if over.size == 0:
            return self._decide(REACHED, t, error, over)
        if tol.goal_time > 0.0 and t > traj.end + tol.goal_time:
            return self._decide(LATE, t, error, over)
        return None

    def _decide(self, result: str, t: float, error, over) -> Outcome:
        i = int(over[np.argmax(error[over])]) if over.size else int(np.argmax(error))
        self.outcome = Outcome(result, float(t), self.joint_names[i], float(error[i]))
        return self.outcome
