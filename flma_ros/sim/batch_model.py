"""
Models and laws with per-run parameters, for the batch simulator (``flma_ros.sim.batch``).

- ``BatchArmModel``: the FLMA's closed form (``ArmModel``, same formulas) with per-run
  physical parameters (one set of constants per run, as (N,) columns) and a fast
  column path: the batch holds states joint-major, (n, N), and evaluates the closed
  form on the rows without copies or checks.
- ``DampedArm``: any arm with viscous joint damping, q'' = D^-1 (tau - b q' - C q' - g):
  the plant ``simulate`` integrates when a study sets ``plant.damping`` on the model
  engine.
- ``PerRunGains``: the feedback linearization with an (N, n) sigma gain, one row per
  run: the law's ``torque`` broadcasts a gain of that shape, so runs that differ only in
  eps and alpha share one law (runs that differ in method, discretization, target or a
  baseline's gains are grouped apart by the caller).
- ``plant_parameters``: the FLMA's Section 2 parameters with mass, inertia and
  centre-of-mass factors.
"""

import copy
from typing import Sequence

from flma_ros.arm.dynamics import ArmDynamics, DynamicsTerms
from flma_ros.arm.flma import ArmModel
from flma_ros.control.base import Controller
from flma_ros.control.feedback_linearization import FeedbackLinearization
from flma_ros.params import ArmSettings
import numpy as np


def plant_parameters(base: ArmSettings, mass_factor: float = 1.0, inertia_factor: float = 1.0,
                     com_factor: float = 1.0) -> ArmSettings:
    """Return ``base`` with masses, inertias and centre-of-mass distances multiplied."""
    return base.replace(masses=tuple(m * mass_factor for m in base.masses),
                        inertias=tuple(i * inertia_factor for i in base.inertias),
                        com_distances=tuple(r * com_factor for r in base.com_distances))


class BatchArmModel(ArmModel):
    """
    The FLMA's closed form with one set of physical parameters per run.

    Parameters
    ----------
    models : sequence of ArmModel
        One model per run (or one for every run); the constants of eqs. (35)-(62) are
        stacked into (N,) columns, so the closed form evaluates every run's own arm.

    """

    def __init__(self, models: Sequence[ArmModel]):
        models = list(models)
        if not models or not all(type(m) is ArmModel or isinstance(m, BatchArmModel)
                                 for m in models):
            raise ValueError('BatchArmModel needs one or more ArmModel (the FLMA closed form)')
        if any(m.joint_friction is not None for m in models):
            raise ValueError('BatchArmModel has no joint friction (the model engine '
                             "integrates the rigid-body model; the sweep's damping is its own)")
        super().__init__(models[0].params)
        rows = np.array([m._constants for m in models], dtype=float)       # (N, 18)
        self.n_runs = None if len(models) == 1 else len(models)
        if self.n_runs is not None and not (rows == rows[0]).all():
            self._constants = tuple(np.ascontiguousarray(rows.T))
        self._rows = rows

    def lane(self, index: slice) -> 'BatchArmModel':
        """Return the model of the runs ``index``."""
        if self.n_runs is None or not isinstance(self._constants[0], np.ndarray):
            return self
        out = copy.copy(self)
        out._constants = tuple(np.ascontiguousarray(c[index]) for c in self._constants)
        out.n_runs = out._constants[0].size
        return out

    def dynamics_terms(self, q, qd) -> DynamicsTerms:
        """Return D(q), C(q, q') q' and g(q); a batch (N, 4) is evaluated unchecked."""
        q = np.asarray(q)
        if q.ndim != 2:
            return super().dynamics_terms(q, qd)
        columns = q.T                                  # views: the batch is joint-major
        n_runs = q.shape[0]
        terms = self._terms(columns, n_runs)
        coriolis = self._coriolis_torque(terms, np.asarray(qd).T)
        return DynamicsTerms(self._inertia_array(terms, n_runs),
                             self._stack(coriolis, n_runs),
                             self._stack((0.0, terms.g2, terms.g3, terms.g4), n_runs),
                             self._zeros(n_runs, 4))

    def forward_columns(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                        out: np.ndarray) -> np.ndarray:
        """Write q'' = D^-1 (tau - C q' - g) (eq. 92) of joint-major (4, N) arrays into out."""
        terms = self._terms(q, q.shape[1])
        h1, h2, h3, h4 = self._coriolis_torque(terms, qd)
        out[0], out[1], out[2], out[3] = self._solve(
            terms, tau[0] - h1, tau[1] - h2 - terms.g2, tau[2] - h3 - terms.g3,
            tau[3] - h4 - terms.g4)
        return out


def fast_model(model: ArmDynamics) -> ArmDynamics:
    """Return the batch's view of ``model``: a ``BatchArmModel`` for the FLMA's closed form."""
    if type(model) is ArmModel:
        return BatchArmModel([model])
    return model


class DampedArm(ArmDynamics):
    """
    ``model`` with viscous joint damping b [N m s/rad]: q'' = D^-1 (tau - b q' - C q' - g).

    Only ``forward_dynamics`` and ``inverse_dynamics`` see the damping (a plant, not a
    controller's model).
    """

    def __init__(self, model: ArmDynamics, damping):
        self.model = model
        self.n_joints = model.n_joints
        self.joint_names = model.joint_names
        self.damping = np.broadcast_to(np.asarray(damping, dtype=float), (model.n_joints,))
        if not (np.isfinite(self.damping).all() and (self.damping >= 0.0).all()):
            raise ValueError(f'damping must be >= 0, got {self.damping.tolist()}')

    def dynamics_terms(self, q, qd) -> DynamicsTerms:
        """Return the undamped model's D, C q' and g."""
        return self.model.dynamics_terms(q, qd)

    def inertia(self, q) -> np.ndarray:
        """Return D(q)."""
        return self.model.inertia(q)

    def gravity(self, q) -> np.ndarray:
        """Return g(q)."""
        return self.model.gravity(q)

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """Return q'' = D^-1 (tau - b q' - C q' - g)."""
        return self.model.forward_dynamics(q, qd, np.asarray(tau) - self.damping
                                           * np.asarray(qd))

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """Return tau = D q'' + C q' + g + b q'."""
        return self.model.inverse_dynamics(q, qd, qdd) + self.damping * np.asarray(qd)

    def scaled(self, fraction: float) -> 'DampedArm':
        """Return the damped arm with scaled masses and inertias."""
        return DampedArm(self.model.scaled(fraction), self.damping)


class PerRunGains(Controller):
    """
    One feedback linearization whose sigma gain differs per run: ``gain`` (N, n).

    Built from the runs' own laws (``from_controllers``), which must agree on
    everything but eps and alpha; ``torque`` is the law's own, on an (N, n) batch.
    """

    method = FeedbackLinearization.method

    def __init__(self, law: FeedbackLinearization, gains: np.ndarray):
        self.law = copy.copy(law)
        self.law.gain = np.ascontiguousarray(gains, dtype=float)
        self.model = law.model

    @classmethod
    def from_controllers(cls, controllers: Sequence[Controller]) -> Controller:
        """Return one controller for the runs: the shared one, or a ``PerRunGains``."""
        first = controllers[0]
        if all(c is first for c in controllers):
            return first
        if not all(isinstance(c, FeedbackLinearization) for c in controllers):
            raise ValueError('only feedback linearization takes per-run gains; group the '
                             'runs of other controllers by their settings')
        key = (first.model, first.discretization, first.target, first.period)
        for c in controllers:
            if (c.model, c.discretization, c.target, c.period) != key:
                raise ValueError('per-run gains need one model, discretization, target and '
                                 'period')
        return cls(first, np.stack([c.gain for c in controllers]))

    def lane(self, index: slice) -> 'PerRunGains':
        """Return the law of the runs ``index``."""
        return PerRunGains(self.law, self.law.gain[index])

    def with_model(self, model: ArmDynamics) -> 'PerRunGains':
        """Return the same gains on another (equal) model object."""
        law = copy.copy(self.law)
        law.model = model
        return PerRunGains(law, self.law.gain)

    def torque(self, t, q, qd, reference) -> np.ndarray:
        """Return the law's torque with each run's own gain."""
        return self.law.torque(t, q, qd, reference)

    def describe(self) -> dict:
        """Return the law's settings (its gain: one row per run)."""
        return self.law.describe()
