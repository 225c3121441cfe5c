"""
Rigid-body model of the four-link manipulator arm (FLMA), Section 2.

Joint 1 turns the arm about the vertical axis; joints 2-4 are parallel
horizontal pitch joints, with theta_2 the elevation of link 2 above the
horizontal and theta_3, theta_4 relative angles (eq. 26). The closed forms
below are derived from the kinematics (eq. 26) and the Jacobians (eqs. 25-34);
``docs/model.md`` lists where they differ from the printed equations and why.

Every method accepts one state, shape (4,), or a batch, shape (N, 4), and
returns the matching shape. A single state is evaluated with Python floats,
a batch with numpy arrays, through the same formulas.
"""

import math
from typing import NamedTuple, Sequence, Union

from flma_ros.arm.dynamics import ArmDynamics, DynamicsTerms
from flma_ros.params import ArmSettings
import numpy as np

N_JOINTS = 4
#: the FLMA's joints, as urdf/flma.urdf names them
JOINT_NAMES = ('joint1', 'joint2', 'joint3', 'joint4')
ArrayLike = Union[Sequence[float], np.ndarray]


class _Terms(NamedTuple):
    """Configuration-dependent entries shared by every model function."""

    d11: object   # D11 (eq. 36, corrected)
    d22: object   # pitch block of D (eqs. 37-42, D22 corrected)
    d23: object
    d24: object
    d33: object
    d34: object
    d44: object
    e2: object    # dD11/dq2, dD11/dq3, dD11/dq4
    e3: object
    e4: object
    a_s3: object  # a sin(q3), with a = m3 l2 r3 + m4 l2 l3
    b_s34: object  # b sin(q3 + q4), with b = m4 l2 r4
    c_s4: object  # c sin(q4), with c = m4 l3 r4
    g2: object    # eqs. (60)-(62)
    g3: object
    g4: object


class ArmModel(ArmDynamics):
    """
    Dynamics D(q) q'' + C(q, q') q' + g(q) = tau of the FLMA (eq. 20).

    Parameters
    ----------
    params : ArmSettings
        Physical parameters (Section 2); ``ArmModel.paper()`` takes those of
        config/flma.yaml.
    friction : JointFriction, optional
        Joint damping and Coulomb friction f(q') added to the model (none in
        the paper, nor in urdf/flma.urdf).

    """

    n_joints = N_JOINTS
    joint_names = JOINT_NAMES

    def __init__(self, params: ArmSettings, friction=None):
        if not isinstance(params, ArmSettings):
            raise ValueError(f'params must be ArmSettings, got {type(params).__name__}')
        if friction is not None and friction.n_joints != N_JOINTS:
            raise ValueError(f'the FLMA has {N_JOINTS} joints, the joint friction '
                             f'{friction.n_joints}')
        self.params = params
        self.joint_friction = friction
        p = self.params
        _, l2, l3, _ = p.link_lengths
        _, r2, r3, r4 = p.com_distances
        _, m2, m3, m4 = p.masses
        i1, i2, i3, i4 = p.inertias
        g = p.gravity
        # The pitch block of D is k + a cos q3 + b cos(q3+q4) + c cos q4 terms.
        a = m3 * l2 * r3 + m4 * l2 * l3
        b = m4 * l2 * r4
        c = m4 * l3 * r4
        k22 = i2 + i3 + i4 + m2 * r2**2 + m3 * (l2**2 + r3**2) + m4 * (l2**2 + l3**2 + r4**2)
        k23 = i3 + i4 + m3 * r3**2 + m4 * (l3**2 + r4**2)
        k44 = i4 + m4 * r4**2
        self._constants = (a, b, c, k22, k23, k44, i1 + i2 + i3 + i4,
                           l2, l3, r2, r3, r4, m2 * r2 * r2, m3, m4,
                           g * (m2 * r2 + m3 * l2 + m4 * l2), g * (m3 * r3 + m4 * l3),
                           g * m4 * r4)

    @classmethod
    def paper(cls) -> 'ArmModel':
        """Return the model with the paper's Section 2 parameters (config/flma.yaml)."""
        return cls(ArmSettings.default())

    # -- input handling -------------------------------------------------

    @staticmethod
    def _joints(name: str, value: ArrayLike, width: int = N_JOINTS):
        """Validate one (width,) or batch (N, width) argument; return columns and batch size."""
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f'{name} must be numeric, got {type(value).__name__}') from None
        if arr.ndim == 1 and arr.shape[0] == width:
            cols = arr.tolist()
            if not all(map(math.isfinite, cols)):
                raise ValueError(f'{name} contains non-finite values: {cols}')
            return cols, None
        if arr.ndim == 2 and arr.shape[1] == width:
            if not np.isfinite(arr).all():
                raise ValueError(f'{name} contains non-finite values')
            return list(np.ascontiguousarray(arr.T)), arr.shape[0]
        raise ValueError(f'{name} must have shape ({width},) or (N, {width}), got {arr.shape}')

    @classmethod
    def _matching(cls, reference: str, ref_batch, name: str, value: ArrayLike):
        cols, batch = cls._joints(name, value)
        if batch != ref_batch:
            raise ValueError(f'{name} must have the shape of {reference}, '
                             f'got {np.shape(value)}')
        return cols

    def _friction(self, qd_columns, batch) -> np.ndarray:
        """Return f(q') from the velocity columns: zeros without joint friction."""
        if self.joint_friction is None:
            return self._zeros(batch, N_JOINTS)
        return self.joint_friction.torque(self._stack(qd_columns, batch))

    @staticmethod
    def _columns(array: np.ndarray, batch):
        """Return the columns of an (4,) or (N, 4) array as ``_joints`` does."""
        return array.tolist() if batch is None else list(np.ascontiguousarray(array.T))

    @staticmethod
    def _zeros(batch, *shape):
        return np.zeros(shape if batch is None else (batch,) + shape)

    @staticmethod
    def _stack(entries, batch):
        if batch is None:
            return np.array(entries, dtype=float)
        out = np.empty((batch, len(entries)))
        for i, entry in enumerate(entries):
            out[:, i] = entry
        return out

    # -- closed forms ---------------------------------------------------

    def _terms(self, q, batch) -> _Terms:
        """Evaluate the entries of D, dD11/dq and g (eqs. 35-42, 59-62, corrected)."""
        xp = math if batch is None else np
        (a, b, c, k22, k23, k44, i_sum, l2, l3, r2, r3, r4, m2r2r2, m3, m4,
         g_c2, g_c23, g_c234) = self._constants
        q2, q3, q4 = q[1], q[2], q[3]
        c2, s2 = xp.cos(q2), xp.sin(q2)
        c3, s3 = xp.cos(q3), xp.sin(q3)
        c4, s4 = xp.cos(q4), xp.sin(q4)
        c23, s23 = c2 * c3 - s2 * s3, s2 * c3 + c2 * s3
        c34, s34 = c3 * c4 - s3 * s4, s3 * c4 + c3 * s4
        c234, s234 = c23 * c4 - s23 * s4, s23 * c4 + c23 * s4
        # Horizontal distance rho_i of centre of mass i from the vertical axis
        # (eq. 26); d rho_i / d q_k is minus the matching height increment.
        l2c2, l2s2, r3s23 = l2 * c2, l2 * s2, r3 * s23
        rho3 = l2c2 + r3 * c23
        rho4 = l2c2 + l3 * c23 + r4 * c234
        w3, w4 = m3 * rho3, m4 * rho4
        up4 = r4 * s234
        up3 = l3 * s23 + up4
        ac3, bc34, cc4 = a * c3, b * c34, c * c4
        g4 = g_c234 * c234
        g3 = g_c23 * c23 + g4
        return _Terms(
            i_sum + m2r2r2 * c2 * c2 + w3 * rho3 + w4 * rho4,
            k22 + 2.0 * (ac3 + bc34 + cc4),
            k23 + ac3 + bc34 + 2.0 * cc4,
            k44 + bc34 + cc4,
            k23 + 2.0 * cc4,
            k44 + cc4,
            k44,
            -2.0 * (m2r2r2 * c2 * s2 + w3 * (l2s2 + r3s23) + w4 * (l2s2 + up3)),
            -2.0 * (w3 * r3s23 + w4 * up3),
            -2.0 * w4 * up4,
            a * s3, b * s34, c * s4,
            g_c2 * c2 + g3, g3, g4,
        )

    @staticmethod
    def _inertia_array(t: _Terms, batch):
        """Return D from its entries D11, D22, D23, D24, D33, D34, D44 (the first of ``t``)."""
        d11, d22, d23, d24, d33, d34, d44 = t[:7]
        if batch is None:
            return np.array((d11, 0.0, 0.0, 0.0, 0.0, d22, d23, d24,
                             0.0, d23, d33, d34, 0.0, d24, d34, d44)).reshape(4, 4)
        out = np.zeros((batch, 4, 4))
        out[:, 0, 0] = d11
        out[:, 1, 1] = d22
        out[:, 1, 2] = out[:, 2, 1] = d23
        out[:, 1, 3] = out[:, 3, 1] = d24
        out[:, 2, 2] = d33
        out[:, 2, 3] = out[:, 3, 2] = d34
        out[:, 3, 3] = d44
        return out

    @staticmethod
    def _coriolis_rows(t: _Terms, qd):
        """Rows of C from the Christoffel symbols of D (replaces eqs. 43-57)."""
        w1, w2, w3, w4 = qd
        e2, e3, e4, a_s3, b_s34, c_s4 = t[7:13]
        w23 = w2 + w3
        w234 = w23 + w4
        half_w1 = 0.5 * w1
        return (
            (0.5 * (e2 * w2 + e3 * w3 + e4 * w4), half_w1 * e2, half_w1 * e3, half_w1 * e4),
            (-half_w1 * e2, -(a_s3 * w3 + b_s34 * (w3 + w4) + c_s4 * w4),
             -(a_s3 * w23 + b_s34 * w234 + c_s4 * w4), -(b_s34 + c_s4) * w234),
            (-half_w1 * e3, (a_s3 + b_s34) * w2 - c_s4 * w4, -c_s4 * w4, -c_s4 * w234),
            (-half_w1 * e4, b_s34 * w2 + c_s4 * w23, c_s4 * w23, 0.0),
        )

    @staticmethod
    def _coriolis_torque(t: _Terms, qd):
        """C(q, q') q', the rows of ``_coriolis_rows`` contracted with q'."""
        w1, w2, w3, w4 = qd
        e2, e3, e4, a_s3, b_s34, c_s4 = t[7:13]
        w34 = w3 + w4
        w23 = w2 + w3
        two_w2 = w2 + w2
        half_w1_sq = 0.5 * w1 * w1
        c_s4_w4 = c_s4 * w4 * (two_w2 + w3 + w34)
        return (
            w1 * (e2 * w2 + e3 * w3 + e4 * w4),
            -half_w1_sq * e2 - a_s3 * w3 * (two_w2 + w3) - b_s34 * w34 * (two_w2 + w34) - c_s4_w4,
            -half_w1_sq * e3 + (a_s3 + b_s34) * w2 * w2 - c_s4_w4,
            -half_w1_sq * e4 + b_s34 * w2 * w2 + c_s4 * w23 * w23,
        )

    @staticmethod
    def _solve(t: _Terms, r1, r2, r3, r4):
        """Solve D x = r with the block structure of D (eqs. 63-71, I11 corrected)."""
        d11, d22, d23, d24, d33, d34, d44 = t[:7]
        # Adjugate of the 3x3 pitch block and its determinant, eqs. (64)-(71).
        i22 = d33 * d44 - d34 * d34
        i23 = d24 * d34 - d23 * d44
        i24 = d23 * d34 - d24 * d33
        i33 = d22 * d44 - d24 * d24
        i34 = d23 * d24 - d22 * d34
        i44 = d22 * d33 - d23 * d23
        det = d22 * i22 + d23 * i23 + d24 * i24
        return (r1 / d11,
                (i22 * r2 + i23 * r3 + i24 * r4) / det,
                (i23 * r2 + i33 * r3 + i34 * r4) / det,
                (i24 * r2 + i34 * r3 + i44 * r4) / det)

    # -- public API -----------------------------------------------------

    def inertia(self, q: ArrayLike) -> np.ndarray:
        """Return the inertia matrix D(q) (eq. 35), shape (4, 4) or (N, 4, 4)."""
        cols, batch = self._joints('q', q)
        return self._inertia_array(self._terms(cols, batch), batch)

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        """
        Return C(q, q') with C q' the Coriolis and centrifugal torque (eq. 20).

        C is built from the Christoffel symbols of D, so that D' - 2C is
        skew-symmetric.
        """
        cols, batch = self._joints('q', q)
        rows = self._coriolis_rows(self._terms(cols, batch), self._matching('q', batch, 'qd', qd))
        out = self._zeros(batch, 4, 4)
        for i, row in enumerate(rows):
            for j, entry in enumerate(row):
                out[..., i, j] = entry
        return out

    def gravity(self, q: ArrayLike) -> np.ndarray:
        """Return the gravity torque g(q) (eqs. 59-62), shape (4,) or (N, 4)."""
        cols, batch = self._joints('q', q)
        t = self._terms(cols, batch)
        return self._stack((0.0, t.g2, t.g3, t.g4), batch)

    def coriolis_torque(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        """Return C(q, q') q', the Coriolis and centrifugal torque."""
        cols, batch = self._joints('q', q)
        t = self._terms(cols, batch)
        return self._stack(self._coriolis_torque(t, self._matching('q', batch, 'qd', qd)), batch)

    def scaled(self, fraction: float) -> 'ArmModel':
        """Return the model with masses and inertias multiplied by ``1 + fraction``."""
        return ArmModel(self.params.scaled(fraction), self.joint_friction)

    def bias(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        """Return C(q, q') q' + g(q), the torque that holds q'' = 0."""
        cols, batch = self._joints('q', q)
        t = self._terms(cols, batch)
        w = self._matching('q', batch, 'qd', qd)
        h1, h2, h3, h4 = self._coriolis_torque(t, w)
        out = self._stack((h1, h2 + t.g2, h3 + t.g3, h4 + t.g4), batch)
        return out if self.joint_friction is None else out + self._friction(w, batch)

    def dynamics_terms(self, q: ArrayLike, qd: ArrayLike) -> DynamicsTerms:
        """Return D(q), C(q, q') q' and g(q) from one evaluation of the closed forms."""
        cols, batch = self._joints('q', q)
        t = self._terms(cols, batch)
        w = self._matching('q', batch, 'qd', qd)
        coriolis = self._coriolis_torque(t, w)
        return DynamicsTerms(self._inertia_array(t, batch),
                             self._stack(coriolis, batch),
                             self._stack((0.0, t.g2, t.g3, t.g4), batch),
                             self._friction(w, batch))

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> np.ndarray:
        """Return q'' = D^-1 (tau - C q' - g) (eq. 92)."""
        cols, batch = self._joints('q', q)
        t = self._terms(cols, batch)
        w = self._matching('q', batch, 'qd', qd)
        h1, h2, h3, h4 = self._coriolis_torque(t, w)
        u1, u2, u3, u4 = self._matching('q', batch, 'tau', tau)
        if self.joint_friction is not None:
            u1, u2, u3, u4 = self._columns(self._stack((u1, u2, u3, u4), batch)
                                           - self._friction(w, batch), batch)
        return self._stack(self._solve(t, u1 - h1, u2 - h2 - t.g2, u3 - h3 - t.g3,
                                       u4 - h4 - t.g4), batch)

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> np.ndarray:
        """Return tau = D q'' + C q' + g (eq. 20)."""
        cols, batch = self._joints('q', q)
        t = self._terms(cols, batch)
        w = self._matching('q', batch, 'qd', qd)
        h1, h2, h3, h4 = self._coriolis_torque(t, w)
        a1, a2, a3, a4 = self._matching('q', batch, 'qdd', qdd)
        d11, d22, d23, d24, d33, d34, d44 = t[:7]
        out = self._stack((d11 * a1 + h1,
                           d22 * a2 + d23 * a3 + d24 * a4 + h2 + t.g2,
                           d23 * a2 + d33 * a3 + d34 * a4 + h3 + t.g3,
                           d24 * a2 + d34 * a3 + d44 * a4 + h4 + t.g4), batch)
        return out if self.joint_friction is None else out + self._friction(w, batch)

    def com_positions(self, q: ArrayLike) -> np.ndarray:
        """
        Return the centre-of-mass positions P_ci (eq. 26), shape (4, 3) or (N, 4, 3).

        Link 1's centre of mass is at height r_1 on the vertical axis.
        """
        cols, batch = self._joints('q', q)
        xp = math if batch is None else np
        p = self.params
        l1, l2, l3, _ = p.link_lengths
        r1, r2, r3, r4 = p.com_distances
        q1, q2, q3, q4 = cols
        angles = (q2, q2 + q3, q2 + q3 + q4)
        c = [xp.cos(a) for a in angles]
        s = [xp.sin(a) for a in angles]
        rho = (0.0, r2 * c[0], l2 * c[0] + r3 * c[1], l2 * c[0] + l3 * c[1] + r4 * c[2])
        height = (r1, l1 + r2 * s[0], l1 + l2 * s[0] + r3 * s[1],
                  l1 + l2 * s[0] + l3 * s[1] + r4 * s[2])
        c1, s1 = xp.cos(q1), xp.sin(q1)
        out = self._zeros(batch, 4, 3)
        for i in range(4):
            out[..., i, 0] = rho[i] * c1
            out[..., i, 1] = rho[i] * s1
            out[..., i, 2] = height[i]
        return out

    def kinetic_energy(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        """Return E_K = q'^T D q' / 2 (eq. 13)."""
        cols, batch = self._joints('q', q)
        d = self._inertia_array(self._terms(cols, batch), batch)
        v = self._stack(self._matching('q', batch, 'qd', qd), batch)
        return 0.5 * np.einsum('...i,...ij,...j->...', v, d, v)

    def potential_energy(self, q: ArrayLike) -> np.ndarray:
        """Return E_P = g sum_i m_i z_ci (eq. 58, link 1 at height r_1)."""
        heights = self.com_positions(q)[..., 2]
        return self.params.gravity * heights @ np.asarray(self.params.masses)

    def energy(self, q: ArrayLike, qd: ArrayLike) -> np.ndarray:
        """Return the total mechanical energy E_K + E_P."""
        return self.kinetic_energy(q, qd) + self.potential_energy(q)

    def state_space(self, x: ArrayLike):
        """
        Return f(x) and g_fb(x) of x' = f(x) + g_fb(x) u (eqs. 97-110).

        Parameters
        ----------
        x : array_like, shape (8,) or (N, 8)
            The paper's state order [th1, th1', th2, th2', th3, th3', th4, th4'].

        Returns
        -------
        f : ndarray, shape (8,) or (N, 8)
        g_fb : ndarray, shape (8, 4) or (N, 8, 4)

        """
        arr = np.asarray(x, dtype=float)
        if arr.ndim not in (1, 2) or arr.shape[-1] != 2 * N_JOINTS:
            raise ValueError(f'x must have shape (8,) or (N, 8), got {arr.shape}')
        q, qd = arr[..., 0::2], arr[..., 1::2]
        qdd_free = self.forward_dynamics(q, qd, np.zeros_like(q))
        f = np.empty_like(arr)
        f[..., 0::2] = qd
        f[..., 1::2] = qdd_free
        g_fb = np.zeros(arr.shape + (N_JOINTS,))
        g_fb[..., 1::2, :] = np.linalg.inv(self.inertia(q))
        return f, g_fb
