"""
The FLMA's dynamics as the paper prints them, eqs. (35)-(96), typos included.

``flma_ros.arm.flma.ArmModel`` is derived from the kinematics and verified against
Pinocchio; this module is the other reading, for the audit (issue 26, item 5): the
closed forms exactly as printed, so that a controller built on them can be run
against the true arm and the typos' cost measured. Nothing else in the package uses
it. ``docs/model.md`` lists each typo; ``TYPOS`` names the ones that change the
dynamics, and ``PrintedArmModel(params, corrected=...)`` replaces any of them by the
derived value, so that each typo's cost can be measured alone:

- ``D11``: eq. (36) lacks m4 r4^2 c234^2;
- ``D22``: eq. (37) (m2 r3^2 for m3 r3^2, the theta1-dependent terms of eq. (30)'s l1);
- ``C``: eqs. (44)-(57), the printed Coriolis matrix;
- ``I11``: eq. (65), I11 = 1 / Delta1 (the pitch block's determinant) for 1 / D11;
- ``Dg1``: eq. (88), D_g1 = I11 for I11 g1 = 0.

The paper's law uses the printed model twice, and not consistently. Its
u_b = L_f sigma comes from the state-space form (eqs. 100-106), which reaches f through
D^-1 (eqs. 63-91) with I11 = 1 / Delta1 (eq. 65) and D_g1 = I11 (eq. 88); its A^-1
(eq. 164) is D of eq. (35) itself, with D11 of eq. (36). So ``inertia`` returns D as
printed and ``dynamics_terms`` the law's torque form: D (u_v - q') + D (D_c q' + D_g),
whose joint-1 entries are D11 I11 (C11 q1' + C12 q2') and D11 D_g1 = D11 / Delta1
(1 where eq. (65) is corrected). ``forward_dynamics`` is eqs. (93)-(96); it is the
inverse of ``inverse_dynamics`` only where eq. (65) is corrected.
"""

import math
from typing import Iterable, NamedTuple

from flma_ros.arm.dynamics import ArmDynamics, DynamicsTerms
from flma_ros.arm.flma import ArmModel, JOINT_NAMES, N_JOINTS
from flma_ros.params import ArmSettings
import numpy as np

#: The printed typos that change the dynamics (module docstring), in equation order.
TYPOS = ('D11', 'D22', 'C', 'I11', 'Dg1')


class _Printed(NamedTuple):
    """The printed entries at one state: D (eqs. 36-42), C rows (44-57), g (59-62)."""

    d11: object
    pitch: tuple          # D22, D23, D24, D33, D34, D44
    c_rows: tuple         # C q' per row: ((C11, C12), C2j, C3j, C4j) contracted with q'
    g: tuple              # g2, g3, g4


class PrintedArmModel(ArmDynamics):
    """
    The FLMA of eqs. (35)-(96) as printed, with the typos of ``corrected`` replaced.

    Parameters
    ----------
    params : ArmSettings
        Physical parameters (Section 2).
    corrected : iterable of str
        Names from ``TYPOS`` to replace by the derived model's value (none: as printed).

    """

    n_joints = N_JOINTS
    joint_names = JOINT_NAMES

    def __init__(self, params: ArmSettings, corrected: Iterable[str] = ()):
        corrected = tuple(corrected)
        unknown = sorted(set(corrected) - set(TYPOS))
        if unknown:
            raise ValueError(f'unknown typo {unknown[0]!r}: the printed typos are '
                             + ', '.join(TYPOS))
        self.true_model = ArmModel(params)
        self.params = params
        self.corrected = frozenset(corrected)

    @classmethod
    def paper(cls, corrected: Iterable[str] = ()) -> 'PrintedArmModel':
        """Return the printed model with the paper's Section 2 parameters."""
        return cls(ArmSettings.default(), corrected)

    def scaled(self, fraction: float) -> 'PrintedArmModel':
        """Return the printed model with masses and inertias multiplied by ``1 + fraction``."""
        return PrintedArmModel(self.params.scaled(fraction), self.corrected)

    # -- the printed closed forms ---------------------------------------------------------

    def _printed(self, q, qd, batch) -> _Printed:
        """Evaluate eqs. (36)-(62) as printed at the joint columns ``q``, ``qd``."""
        xp = math if batch is None else np
        q1, q2, q3, q4 = q
        trig = {'s1': xp.sin(q1), 'c1': xp.cos(q1), 's2': xp.sin(q2), 'c2': xp.cos(q2),
                's3': xp.sin(q3), 'c3': xp.cos(q3), 'c4': xp.cos(q4),
                's23': xp.sin(q2 + q3), 'c23': xp.cos(q2 + q3),
                's34': xp.sin(q3 + q4), 'c34': xp.cos(q3 + q4),
                's234': xp.sin(q2 + q3 + q4), 'c234': xp.cos(q2 + q3 + q4)}
        d11, pitch = self._printed_inertia(trig)
        return _Printed(d11, pitch, self._printed_coriolis(xp.sin, q, qd, trig),
                        self._printed_gravity(trig))

    def _constants(self):
        p = self.params
        _, l2, l3, _ = p.link_lengths
        _, r2, r3, r4 = p.com_distances
        _, m2, m3, m4 = p.masses
        return l2, l3, r2, r3, r4, m2, m3, m4

    def _printed_inertia(self, t):
        """Return D11 and the pitch block (D22, D23, D24, D33, D34, D44), eqs. (36)-(42)."""
        l2, l3, r2, r3, r4, m2, m3, m4 = self._constants()
        i1, i2, i3, i4 = self.params.inertias   # I_x = I_y = I_z = I_i (docs/model.md)
        c1, s2, c2, c3, c4 = t['c1'], t['s2'], t['c2'], t['c3'], t['c4']
        s23, c23, c34, s234, c234 = t['s23'], t['c23'], t['c34'], t['s234'], t['c234']
        cc1 = c1 * c1
        d11 = (i1 + i2 + i3 + i4 + m2 * r2**2 * c2**2 + m3 * l2**2 * c2**2         # eq. (36)
               + 2 * m3 * l2 * r3 * c2 * c23 + m3 * r3**2 * c23**2 + m4 * l2**2 * c2**2
               + 2 * m4 * l2 * l3 * c2 * c23 + 2 * m4 * l2 * r4 * c2 * c234
               + m4 * l3**2 * c23**2 + 2 * m4 * l3 * r4 * c23 * c234)
        d22 = (i2 + i3 + i4 + m2 * r2**2 + m3 * l2**2 + m2 * r3**2                   # eq. (37)
               + 2 * m3 * l2 * r3 * c3 + m4 * l2**2 * s2**2 * cc1
               + 2 * m4 * l2 * l3 * s2 * s23 * cc1 + m4 * l3**2 * s23**2 * cc1
               + 2 * m4 * l3 * r4 * s23 * s234 * cc1 + 2 * m4 * l2 * r4 * s2 * s234 * cc1
               + m4 * r4**2 * s234**2 * cc1)
        d23 = (i3 + i4 + m3 * l2 * r3 * c3 + m4 * l2 * l3 * c3 + m4 * l2 * r4 * c34  # eq. (38)
               + 2 * m4 * l3 * r4 * c4 + m3 * r3**2 + m4 * l3**2 + m4 * r4**2)
        d24 = i4 + m4 * l2 * r4 * c34 + m4 * l3 * r4 * c4 + m4 * r4**2               # eq. (39)
        d33 = i3 + i4 + m3 * r3**2 + m4 * l3**2 + 2 * m4 * l3 * r4 * c4 + m4 * r4**2  # (40)
        d34 = i4 + m4 * l3 * r4 * c4 + m4 * r4**2                                    # eq. (41)
        d44 = i4 + m4 * r4**2                                                        # eq. (42)
        return d11, (d22, d23, d24, d33, d34, d44)

    def _printed_coriolis(self, sin, q, qd, t):
        """Return C q' row by row, C of eqs. (43)-(57) as printed."""
        l2, l3, r2, r3, r4, m2, m3, m4 = self._constants()
        _, q2, q3, q4 = q
        w1, w2, w3, w4 = qd
        s1, c1, s2, c2, s3 = t['s1'], t['c1'], t['s2'], t['c2'], t['s3']
        s23, c23, s34, s234, c234 = t['s23'], t['c23'], t['s34'], t['s234'], t['c234']
        cc1 = c1 * c1
        c11 = ((m2 * r2**2 * sin(2 * q2) - m3 * l2**2 * sin(2 * q2)                  # eq. (44)
                - 2 * m3 * l2 * r3 * sin(2 * q2 + q3) - m3 * r3**2 * sin(2 * q2 + 2 * q3)
                - m4 * l2**2 * sin(2 * q2) - 2 * m4 * l2 * l3 * sin(2 * q2 + q3)
                - 2 * m4 * l2 * r4 * sin(2 * q2 + 2 * q3 + q4)
                - m4 * l3**2 * sin(2 * q2 + 2 * q3) - 2 * m4 * l3 * r4 * sin(2 * q2 + q3 + q4)
                - m4 * r4**2 * sin(2 * q2 + 2 * q3 + 2 * q4)) * w2
               + (-2 * m3 * l2 * r3 * s23 * c2 - 2 * m3 * r3**2 * s23 * c23
                  - 2 * m4 * l2 * l3 * s23 * c2 - 2 * m4 * l2 * r4 * s234 * c2
                  - 2 * m4 * l3**2 * s23 * c23 - 2 * m4 * l3 * r4 * s234 * c23
                  - 2 * m4 * r4**2 * s234 * c234) * w3
               + (-2 * m4 * l2 * r4 * s234 * c2 - 2 * m4 * l3 * r4 * s234 * c23
                  - 2 * m4 * r4**2 * s234 * c234) * w4)
        c12 = (m4 * l2**2 * s1 * s2**2 * c1 + 2 * m4 * l2 * l3 * s1 * s2 * s23 * c1  # eq. (45)
               + m4 * l3**2 * s1 * s23**2 * c1 + 2 * m4 * l3 * r4 * s1 * s23 * s234 * c1
               + 2 * m4 * l2 * r4 * s1 * s2 * s234 * c1 + m4 * r4**2 * s1 * s234**2 * c1) * w2
        c21 = (m2 * r2**2 * s2 * c2 + m3 * l2**2 * s2 * c2 + m3 * l2 * r3 * s23 * c2  # eq. (46)
               + m3 * l2 * r3 * s2 * c23 + m3 * r3**2 * s23 * c23 + m4 * l2**2 * s2 * c2
               + m4 * l2 * l3 * s2 * c23 + m4 * l2 * l3 * s2 * c23 + m4 * l2 * r4 * s234 * c2
               + m4 * l2 * r4 * s2 * c234 + m4 * l3**2 * s2 * c23 + m4 * l3 * r4 * s234 * c23
               + m4 * l3 * r4 * s2 * c234 + m4 * r4**2 * s234 * c234) * w1
        c22 = ((-2 * m4 * l2**2 * s1 * s2**2 * c1 - 4 * m4 * l2 * l3 * s1 * s2 * s23 * c1  # (47)
                - 2 * m4 * l3**2 * s1 * s2**2 * c1 - 4 * m4 * l3 * r4 * s1 * s23 * c1
                - 4 * m4 * l2 * r4 * s1 * s23 * c1 - 2 * m4 * r4**2 * s1**2 * s23 * c1) * w1
               + (m4 * l2**2 * s2 * cc1 * c2 + m4 * l2 * l3 * s2 * cc1 * c23
                  + m4 * l2 * l3 * s23 * cc1 * c2 + m4 * l3**2 * s23 * cc1 * c23
                  + m4 * l3 * r4 * s23 * cc1 * c234 + m4 * l3 * r4 * s234 * cc1 * c23
                  + m4 * l2 * r4 * s2 * cc1 * c234 + m4 * l2 * r4 * s234 * cc1 * c2
                  + m4 * r4**2 * s234 * cc1 * c234) * w2
               + (-2 * m3 * l2 * r3 * s3 + 2 * m4 * l2 * l3 * s2 * cc1 * c23
                  + 2 * m4 * l3**2 * s23 * cc1 * c23 + 2 * m4 * l3 * r4 * s23 * cc1 * c234
                  + 2 * m4 * l3 * r4 * s234 * cc1 * c23 + 2 * m4 * l2 * r4 * s2 * cc1 * c234
                  + 2 * m4 * r4**2 * s234 * cc1 * c234) * w3
               + (2 * m4 * l3 * r4 * s23 * cc1 * c234 + 2 * m4 * l2 * r4 * s2 * cc1 * c234
                  + 2 * m4 * r4**2 * s234 * cc1 * c234) * w4)
        c23_ = ((-m3 * l2 * r3 * s3 - m4 * l2 * l3 * s3 - m4 * l2 * r4 * s34) * w3   # eq. (48)
                + (-m4 * l2 * r4 * s34 - 2 * m4 * l3 * r4 * s34) * w4)
        c24 = (-m4 * l2 * r4 * s34) * w3 + (-m4 * l2 * r4 * s34 - m4 * l3 * r4 * s34) * w4  # (49)
        c31 = (m4 * l2 * r3 * s23 * c2 + m3 * r3**2 * s23 * c23                       # eq. (50)
               + m4 * l2 * l3 * s23 * c2 + m4 * l2 * r4 * s234 * c2 + m4 * l3**2 * s23 * c23
               + m4 * l3 * r4 * s234 * c23 + m4 * l3 * r4 * s23 * c234
               + m4 * r4**2 * s234 * c234) * w1
        c32 = ((m3 * l2 * r3 * s3 - m4 * l2 * l3 * s2 * cc1 * c23                     # eq. (51)
                - m4 * l3**2 * s23 * cc1 * c23 - m4 * l3 * r4 * s23 * cc1 * c234
                - m4 * l3 * r4 * s234 * cc1 * c23 - m4 * l2 * r4 * s2 * cc1 * c234
                - m4 * r4**2 * s234 * cc1 * c234) * w2
               + (-0.5 * m3 * l2 * r3 * s3 - 0.5 * m4 * l2 * l3 * s3
                  - 0.5 * m4 * l2 * r4 * s34) * w3
               + (-m4 * l2 * r4 * s34 - 2 * m4 * l3 * r4 * s34 + 0.5 * m4 * l2 * r4 * s34) * w4)
        c33 = ((0.5 * m3 * l2 * r3 * s3 + 0.5 * m4 * l2 * l3 * s3                     # eq. (52)
                + 0.5 * m4 * l2 * r4 * s34) * w2 + (-2 * m4 * l3 * r4 * s34) * w4)
        c34 = (0.5 * m4 * l2 * r4 * s34) * w2 + (-m4 * l3 * r4 * s34) * w4           # eq. (53)
        c41 = (m4 * l2 * r4 * s234 * c2 + m4 * l3 * r4 * s234 * c23                   # eq. (54)
               + m4 * r4**2 * s234 * c234) * w1
        c42 = ((-m4 * l3 * r4 * s23 * cc1 * c234 - m4 * l2 * r4 * s2 * cc1 * c234     # eq. (55)
                - m4 * r4**2 * s234 * cc1 * c234) * w2
               + (m4 * l2 * r4 * s34 + 0.5 * m4 * l2 * r4 * s34 + m4 * l3 * r4 * s34) * w3
               + (-0.5 * m4 * l2 * r4 * s34 - 0.5 * m4 * l3 * r4 * s34) * w4)
        c43 = ((0.5 * m4 * l2 * r4 * s34 + m4 * l3 * r4 * s34) * w2                   # eq. (56)
               + (m4 * l3 * r4 * s34) * w3 + (-0.5 * m4 * l3 * r4 * s34) * w4)
        c44 = ((0.5 * m4 * l2 * r4 * s34 + 0.5 * m4 * l3 * r4 * s34) * w2             # eq. (57)
               + (0.5 * m4 * l3 * r4 * s34) * w3)
        return (c11 * w1 + c12 * w2,                       # eq. (43): C13 = C14 = 0
                c21 * w1 + c22 * w2 + c23_ * w3 + c24 * w4,
                c31 * w1 + c32 * w2 + c33 * w3 + c34 * w4,
                c41 * w1 + c42 * w2 + c43 * w3 + c44 * w4)

    def _printed_gravity(self, t):
        """Return g2, g3, g4 of eqs. (60)-(62) (g1 = 0, eq. 59)."""
        l2, l3, r2, r3, r4, m2, m3, m4 = self._constants()
        g = self.params.gravity
        c2, c23, c234 = t['c2'], t['c23'], t['c234']
        g2 = g * (m2 * r2 * c2 + m3 * l2 * c2 + m3 * r3 * c23 + m4 * l2 * c2         # eq. (60)
                  + m4 * l3 * c23 + m4 * r4 * c234)
        g3 = g * (m3 * r3 * c23 + m4 * l3 * c23 + m4 * r4 * c234)                   # eq. (61)
        g4 = g * m4 * r4 * c234                                                      # eq. (62)
        return g2, g3, g4

    def _entries(self, q, qd, batch) -> _Printed:
        """Return the printed entries with the ``corrected`` typos replaced by derived ones."""
        printed = self._printed(q, qd, batch)
        if not self.corrected & {'D11', 'D22', 'C'}:
            return printed
        true = self.true_model._terms(q, batch)
        d11 = true.d11 if 'D11' in self.corrected else printed.d11
        pitch = ((true.d22,) + printed.pitch[1:]) if 'D22' in self.corrected \
            else printed.pitch
        rows = printed.c_rows
        if 'C' in self.corrected:
            rows = self.true_model._coriolis_torque(true, qd)
        return _Printed(d11, pitch, rows, printed.g)

    def _chain(self, q, qd, batch):
        """
        Return the printed chain of eqs. (63)-(91): I11, the pitch block, C q', g, D_g1.

        I11 = 1 / Delta1 (eq. 65) unless ``I11`` is corrected (then 1 / D11);
        D_g1 = I11 (eq. 88) unless ``Dg1`` is corrected (then I11 g1 = 0).
        """
        e = self._entries(q, qd, batch)
        delta1 = self._delta1(e.pitch)
        if np.any(np.asarray(delta1) == 0.0):
            raise ValueError('the printed pitch block of D is singular here (Delta1 = 0, '
                             'eq. 64): eqs. (65)-(71) divide by it')
        i11 = 1.0 / e.d11 if 'I11' in self.corrected else 1.0 / delta1               # eq. (65)
        dg1 = 0.0 * i11 if 'Dg1' in self.corrected else i11                          # eq. (88)
        return i11, e, delta1, dg1

    @staticmethod
    def _delta1(pitch):
        d22, d23, d24, d33, d34, d44 = pitch
        return (d22 * d33 * d44 - d22 * d34**2 - d23**2 * d44                         # eq. (64)
                + 2 * d23 * d24 * d34 - d24**2 * d33)

    @staticmethod
    def _pitch_solve(pitch, delta1, r2, r3, r4):
        """Return (I22 I23 I24; I23 I33 I34; I24 I34 I44) r, eqs. (66)-(71)."""
        d22, d23, d24, d33, d34, d44 = pitch
        i22 = (d33 * d44 - d34**2) / delta1
        i23 = (-d23 * d44 + d24 * d34) / delta1
        i24 = (d23 * d34 - d24 * d33) / delta1
        i33 = (d22 * d44 - d24**2) / delta1
        i34 = (-d22 * d34 + d23 * d24) / delta1
        i44 = (d22 * d33 - d23**2) / delta1
        return (i22 * r2 + i23 * r3 + i24 * r4,
                i23 * r2 + i33 * r3 + i34 * r4,
                i24 * r2 + i34 * r3 + i44 * r4)

    # -- the ArmDynamics verbs ------------------------------------------------------------

    def _columns(self, q, qd=None):
        q_cols, batch = ArmModel._joints('q', q)
        if qd is None:
            return q_cols, (0.0,) * N_JOINTS if batch is None else [np.zeros(batch)] * 4, batch
        return q_cols, ArmModel._matching('q', batch, 'qd', qd), batch

    def inertia(self, q) -> np.ndarray:
        """Return D of eq. (35) as printed, the law's A^-1 (eq. 164)."""
        q_cols, qd_cols, batch = self._columns(q)
        _, e, _, _ = self._chain(q_cols, qd_cols, batch)
        return ArmModel._inertia_array((e.d11,) + tuple(e.pitch), batch)

    def delta1(self, q) -> np.ndarray:
        """Return Delta1 of eq. (64), the determinant of the pitch block, shape () or (N,)."""
        q_cols, qd_cols, batch = self._columns(q)
        return np.asarray(self._delta1(self._entries(q_cols, qd_cols, batch).pitch), dtype=float)

    def gravity(self, q) -> np.ndarray:
        """Return D D_g (eqs. 87-91, 164): (D11 D_g1, g2, g3, g4); D_g1 = I11 as printed."""
        q_cols, qd_cols, batch = self._columns(q)
        _, e, _, dg1 = self._chain(q_cols, qd_cols, batch)
        return ArmModel._stack((e.d11 * dg1,) + tuple(e.g), batch)

    def dynamics_terms(self, q, qd) -> DynamicsTerms:
        """
        Return D (eq. 164), D D_c q' and D D_g (eqs. 72-91), no friction.

        The law of eqs. (163)-(164) computes D (u_v - u_b) with u_b from eqs. (100)-(106),
        that is D (u_v - q') + D (D_c q' + D_g): these terms. In the pitch rows D D_c q' is
        C q' of eqs. (46)-(57); in joint 1 it is D11 I11 (C11 q1' + C12 q2').
        """
        q_cols, qd_cols, batch = self._columns(q, qd)
        i11, e, _, dg1 = self._chain(q_cols, qd_cols, batch)
        h1, h2, h3, h4 = e.c_rows
        stack = ArmModel._stack
        return DynamicsTerms(ArmModel._inertia_array((e.d11,) + tuple(e.pitch), batch),
                             stack((e.d11 * i11 * h1, h2, h3, h4), batch),
                             stack((e.d11 * dg1,) + tuple(e.g), batch),
                             np.zeros((N_JOINTS,) if batch is None else (batch, N_JOINTS)))

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """Return q'' of eqs. (93)-(96) as printed (with the ``corrected`` typos replaced)."""
        q_cols, qd_cols, batch = self._columns(q, qd)
        u1, u2, u3, u4 = ArmModel._matching('q', batch, 'tau', tau)
        i11, e, delta1, dg1 = self._chain(q_cols, qd_cols, batch)
        h1, h2, h3, h4 = e.c_rows
        g2, g3, g4 = e.g
        qdd1 = -i11 * h1 - dg1 + i11 * u1                                            # eq. (93)
        pitch = self._pitch_solve(e.pitch, delta1, u2 - h2 - g2, u3 - h3 - g3,       # (94)-(96)
                                  u4 - h4 - g4)
        return ArmModel._stack((qdd1,) + pitch, batch)

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """
        Return D q'' + D D_c q' + D D_g, the torque the law (eq. 163) asks for ``qdd``.

        It inverts ``forward_dynamics`` only where eq. (65) is corrected: as printed the law
        takes D11 (eq. 164) for the joint-1 gain and eq. (93) I11 = 1 / Delta1.
        """
        terms = self.dynamics_terms(q, qd)
        a = self.matching('q', np.shape(q), 'qdd', qdd)
        return np.einsum('...ij,...j->...i', terms.inertia, a) + terms.bias
