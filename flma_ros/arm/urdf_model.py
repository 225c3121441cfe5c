"""
Dynamics of any arm described by a URDF, from Pinocchio (``pin``).

``PinocchioModel`` implements ``flma_ros.arm.dynamics.ArmDynamics`` for the
controlled joints of an ``ArmDescription``. Joints that are not controlled
are locked: held at their lock positions with zero velocity and
acceleration. The locked model's D, C q' and g are the controlled rows and
columns of the full model's, evaluated with the locked joints at their
positions and at rest (the same numbers as Pinocchio's ``buildReducedModel``,
tested); so new lock positions only overwrite an array.

Positions are joint angles [rad] or displacements [m], also for continuous
joints (Pinocchio stores those as cos, sin: converted here).

``<mimic>`` joints are Pinocchio's mimic joints (the URDF is read with
``mimic=True``): no degree of freedom of their own, their position the
multiplier times the leader's plus the offset, so their mass moves with the
leader in D, C q' and g. Joint friction (``friction``: the URDF's
``<dynamics>``, ``flma_ros.arm.friction``) is added to the rigid-body terms.
"""

import math

from flma_ros.arm.dynamics import ArmDynamics, DynamicsTerms, scale_factor
from flma_ros.arm.urdf import ArmDescription
import numpy as np


def _pinocchio():
    try:
        import pinocchio
    except ImportError:
        raise ValueError('the URDF model needs Pinocchio: pip install pin '
                         '(rosdep key pinocchio)') from None
    return pinocchio


class PinocchioModel(ArmDynamics):
    """
    D(q) q'' + C(q, q') q' + g(q) = tau of a URDF arm's controlled joints.

    Parameters
    ----------
    description : ArmDescription
        The arm, its controlled and locked joints.
    gravity : float
        g [m/s^2], acting along -z of the URDF's root link.
    locked_positions : mapping or sequence, optional
        Positions of the locked joints (see ``ArmDescription.lock_positions``);
        zero by default.
    mass_scale : float
        Every link's mass and inertia multiplied by this (``scaled``).
    friction : JointFriction, optional
        Joint damping and Coulomb friction f(q') of the controlled joints.

    """

    def __init__(self, description: ArmDescription, gravity: float,
                 locked_positions=None, mass_scale: float = 1.0, friction=None):
        if not isinstance(description, ArmDescription):
            raise ValueError(f'description must be an ArmDescription, '
                             f'got {type(description).__name__}')
        gravity = float(gravity)
        if not math.isfinite(gravity):
            raise ValueError(f'gravity must be finite, got {gravity}')
        pin = _pinocchio()
        self._pin = pin
        self.description = description
        self.gravity_magnitude = gravity
        self.mass_scale = float(mass_scale)
        self.joint_names = description.joint_names
        self.locked_joint_names = description.locked_joint_names
        self.n_joints = len(self.joint_names)
        if friction is not None and friction.n_joints != self.n_joints:
            raise ValueError(f'the arm has {self.n_joints} controlled joints, the joint '
                             f'friction {friction.n_joints}')
        self.joint_friction = friction
        try:
            model = pin.buildModelFromXML(description.xml, mimic=bool(
                description.mimic_joint_names))
        except (RuntimeError, ValueError) as exc:
            raise ValueError(f'Pinocchio cannot load {description.source}: '
                             f'{" ".join(str(exc).split())}') from None
        if self.mass_scale != 1.0:
            for i in range(1, model.njoints):
                inertia = model.inertias[i]
                model.inertias[i] = pin.Inertia(inertia.mass * self.mass_scale, inertia.lever,
                                                inertia.inertia * self.mass_scale)
        model.gravity.linear = np.array([0.0, 0.0, -gravity])
        self.model, self.data = model, model.createData()
        joints = [model.joints[model.getJointId(n)] for n in self.joint_names]
        locked = [model.joints[model.getJointId(n)] for n in self.locked_joint_names]
        # where each controlled joint sits in q (1 or 2 entries: angle or cos, sin) and in v
        self._q_index = [(j.idx_q, j.nq == 2) for j in joints]
        self._locked_q_index = [(j.idx_q, j.nq == 2) for j in locked]
        self._v_index = np.array([j.idx_v for j in joints], dtype=int)
        start = int(self._v_index[0])
        if np.array_equal(self._v_index, np.arange(start, start + len(joints))):
            # controlled joints contiguous in v (locked ones at the ends): slices are cheaper
            self._v_index = slice(start, start + len(joints))
            self._v_block = (self._v_index, self._v_index)
        else:
            self._v_block = np.ix_(self._v_index, self._v_index)
        self._full = not locked and len(joints) == model.nv and (
            isinstance(self._v_index, slice) and start == 0)
        # q can be passed to Pinocchio as it is: every joint controlled, in Pinocchio's
        # order, none stored as cos, sin
        self._plain = self._full and model.nq == model.nv and not any(
            unbounded for _, unbounded in self._q_index)
        self._q_template = pin.neutral(model)
        self.locked_positions = np.zeros(len(locked))
        self.set_locked_positions(locked_positions)

    def set_locked_positions(self, positions) -> None:
        """Hold the locked joints at new positions (a mapping by name, or one per locked joint)."""
        values = self.description.lock_positions(positions)
        self._write(self._q_template, self._locked_q_index, values)
        self.locked_positions = values

    def frozen(self) -> 'PinocchioModel':
        """
        Return the same dynamics with the locked joints fixed into the URDF.

        Faster (Pinocchio's ABA on the controlled joints alone), but the lock
        positions can no longer change: for a plant, not for a controller
        that follows the fingers.
        """
        if not self.locked_joint_names:
            return self
        description = ArmDescription(self.description.to_xml(self.locked_positions),
                                     self.joint_names, self.description.source)
        return PinocchioModel(description, self.gravity_magnitude, None, self.mass_scale,
                              self.joint_friction)

    def scaled(self, fraction: float) -> 'PinocchioModel':
        """Return the model with every mass and inertia multiplied by ``1 + fraction``."""
        return PinocchioModel(self.description, self.gravity_magnitude,
                              self.locked_positions, self.mass_scale * scale_factor(fraction),
                              self.joint_friction)

    # -- helpers --------------------------------------------------------

    @staticmethod
    def _write(q_full, index, values):
        for (start, unbounded), value in zip(index, values):
            if unbounded:
                q_full[start], q_full[start + 1] = math.cos(value), math.sin(value)
            else:
                q_full[start] = value

    def _configuration(self, q) -> np.ndarray:
        if self._plain:
            return q
        q_full = self._q_template.copy()
        self._write(q_full, self._q_index, q)
        return q_full

    def _velocity(self, v) -> np.ndarray:
        if self._full:
            return v
        v_full = np.zeros(self.model.nv)
        v_full[self._v_index] = v
        return v_full

    def _select(self, matrix: np.ndarray) -> np.ndarray:
        if self._full:
            return matrix
        return matrix[self._v_block].copy()      # a slice is a view of Pinocchio's data

    def _pick(self, vector: np.ndarray) -> np.ndarray:
        return vector[self._v_index].copy()     # Pinocchio returns its data's own arrays

    def _mass_matrix(self, q_full) -> np.ndarray:
        # Pinocchio's Python crba returns the whole symmetric matrix (tested against the
        # closed form, whose D is symmetric by construction)
        matrix = self._pin.crba(self.model, self.data, q_full)
        return matrix.copy() if self._full else self._select(matrix)

    def _gravity(self, q_full) -> np.ndarray:
        return self._pick(self._pin.computeGeneralizedGravity(self.model, self.data, q_full))

    def _each(self, fn, *arrays):
        """Apply fn to one state or to each state of a batch; stack the results."""
        if arrays[0].ndim == 1:
            return fn(*arrays)
        return np.stack([fn(*row) for row in zip(*arrays)])

    # -- ArmDynamics ----------------------------------------------------

    def inertia(self, q) -> np.ndarray:
        """Return D(q) (Pinocchio's CRBA), shape (n, n) or (N, n, n)."""
        q, _ = self.joints('q', q)
        return self._each(lambda a: self._mass_matrix(self._configuration(a)), q)

    def gravity(self, q) -> np.ndarray:
        """Return g(q), shape (n,) or (N, n)."""
        q, _ = self.joints('q', q)
        return self._each(lambda a: self._gravity(self._configuration(a)), q)

    def _terms(self, q, qd):
        q_full = self._configuration(q)
        nle = self._pin.nonLinearEffects(self.model, self.data, q_full, self._velocity(qd))
        gravity = self._gravity(q_full)
        return (self._mass_matrix(q_full), self._pick(nle) - gravity, gravity,
                self.friction_torque(qd))

    def dynamics_terms(self, q, qd) -> DynamicsTerms:
        """Return D(q), C(q, q') q', g(q) and f(q')."""
        q, _ = self.joints('q', q)
        qd = self.matching('q', q.shape, 'qd', qd)
        if q.ndim == 1:
            return DynamicsTerms(*self._terms(q, qd))
        rows = [self._terms(a, b) for a, b in zip(q, qd)]
        return DynamicsTerms(*(np.stack(part) for part in zip(*rows)))

    def bias(self, q, qd) -> np.ndarray:
        """Return C(q, q') q' + g(q) (Pinocchio's nonLinearEffects) + f(q')."""
        q, _ = self.joints('q', q)
        qd = self.matching('q', q.shape, 'qd', qd)
        return self._each(lambda a, b: self._pick(self._pin.nonLinearEffects(
            self.model, self.data, self._configuration(a), self._velocity(b))), q, qd) \
            + self.friction_torque(qd)

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """Return q'' = D^-1 (tau - C q' - g - f(q')) (Pinocchio's ABA without locked joints)."""
        q, _ = self.joints('q', q)
        qd = self.matching('q', q.shape, 'qd', qd)
        tau = self.matching('q', q.shape, 'tau', tau)
        if self.joint_friction is not None:
            tau = tau - self.friction_torque(qd)
        pin, model, data = self._pin, self.model, self.data

        def one(a, b, u):
            q_full = self._configuration(a)
            if self._full and not self.description.mimic_joint_names:   # ABA knows no mimic
                return pin.aba(model, data, q_full, b, u).copy()
            nle = self._pick(pin.nonLinearEffects(model, data, q_full, self._velocity(b)))
            return np.linalg.solve(self._mass_matrix(q_full), u - nle)

        return self._each(one, q, qd, tau)

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """Return tau = D q'' + C q' + g (Pinocchio's RNEA) + f(q')."""
        q, _ = self.joints('q', q)
        qd = self.matching('q', q.shape, 'qd', qd)
        qdd = self.matching('q', q.shape, 'qdd', qdd)
        return self._each(lambda a, b, c: self._pick(self._pin.rnea(
            self.model, self.data, self._configuration(a), self._velocity(b),
            self._velocity(c))), q, qd, qdd) + self.friction_torque(qd)

    def describe(self) -> dict:
        """Return the model as plain data."""
        return {'type': 'pinocchio', 'robot': self.description.name,
                'source': self.description.source, 'joint_names': list(self.joint_names),
                'locked_joint_names': list(self.locked_joint_names),
                'locked_positions': self.locked_positions.tolist(),
                'mimic_joint_names': list(self.description.mimic_joint_names),
                'gravity': self.gravity_magnitude, 'mass_scale': self.mass_scale,
                'joint_friction': None if self.joint_friction is None
                else self.joint_friction.describe()}
