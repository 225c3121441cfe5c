"""
``PrintedArmModel``: eqs. (35)-(96) as printed, checked against the derived model.

The derived ``ArmModel`` is verified against Pinocchio (test_model.py). Here every typo
docs/model.md names is checked as a closed-form difference from it, written from the
paper and the docs, not from the code under test; parameters are drawn unequal so that
a swapped mass or length shows; with every typo corrected the printed chain must be
the derived model.
"""

import math

from flma_ros.arm.flma import ArmModel
from flma_ros.arm.flma_printed import PrintedArmModel, TYPOS
from flma_ros.params import ArmSettings
import numpy as np
import pytest

RNG = np.random.default_rng(7)
N = 300


def _params():
    return ArmSettings.default().replace(
        link_lengths=(0.9, 0.7, 0.55, 0.4), com_distances=(0.3, 0.33, 0.21, 0.17),
        masses=(1.3, 2.1, 1.4, 0.8), inertias=(0.4, 0.25, 0.15, 0.07), gravity=9.81)


PARAMS = _params()
TRUE = ArmModel(PARAMS)


def _states():
    return RNG.uniform(-math.pi, math.pi, (N, 4)), RNG.uniform(-3.0, 3.0, (N, 4))


def _trig(q):
    q1, q2, q3, q4 = q.T
    return {'s1': np.sin(q1), 'c1': np.cos(q1), 's2': np.sin(q2), 'c2': np.cos(q2),
            'c3': np.cos(q3), 'c4': np.cos(q4), 's23': np.sin(q2 + q3), 'c23': np.cos(q2 + q3),
            'c34': np.cos(q3 + q4), 's234': np.sin(q2 + q3 + q4),
            'c234': np.cos(q2 + q3 + q4)}


def _constants():
    _, l2, l3, _ = PARAMS.link_lengths
    _, r2, r3, r4 = PARAMS.com_distances
    _, m2, m3, m4 = PARAMS.masses
    return l2, l3, r2, r3, r4, m2, m3, m4


def _d_d11(q, joint, h=1e-6):
    """Return dD11/dq_joint of the derived model by central differences."""
    step = np.zeros(4)
    step[joint] = h
    return (TRUE.inertia(q + step)[:, 0, 0] - TRUE.inertia(q - step)[:, 0, 0]) / (2 * h)


def test_with_every_typo_corrected_the_printed_chain_is_the_derived_model():
    q, qd = _states()
    tau = RNG.uniform(-30.0, 30.0, (N, 4))
    fixed = PrintedArmModel(PARAMS, TYPOS)
    np.testing.assert_allclose(fixed.inertia(q), TRUE.inertia(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(fixed.gravity(q), TRUE.gravity(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(fixed.bias(q, qd), TRUE.bias(q, qd), rtol=0, atol=1e-11)
    np.testing.assert_allclose(fixed.forward_dynamics(q, qd, tau),
                               TRUE.forward_dynamics(q, qd, tau), rtol=1e-10, atol=1e-10)


def test_d22_of_eq_37_against_the_derived_one():
    q, _ = _states()
    t = _trig(q)
    l2, l3, r2, r3, r4, m2, m3, m4 = _constants()
    # m2 r3^2 for m3 r3^2, and the m4 terms of the wrong J_v4 (eq. 30) in place of the planar
    # arm's: m4 c1^2 (l2 s2 + l3 s23 + r4 s234)^2 against m4 |l2 + l3 + r4 rotated|^2
    planar_m4 = m4 * (l2**2 + l3**2 + r4**2 + 2 * l2 * l3 * t['c3'] + 2 * l2 * r4 * t['c34']
                      + 2 * l3 * r4 * t['c4'])
    printed_m4 = m4 * t['c1']**2 * (l2 * t['s2'] + l3 * t['s23'] + r4 * t['s234'])**2
    expected = TRUE.inertia(q)[:, 1, 1] + (m2 - m3) * r3**2 - planar_m4 + printed_m4
    printed = PrintedArmModel(PARAMS).inertia(q)
    np.testing.assert_allclose(printed[:, 1, 1], expected, rtol=0, atol=1e-12)
    # eqs. (38)-(42) are right: the rest of the pitch block is the derived one
    for i, j in ((1, 2), (1, 3), (2, 2), (2, 3), (3, 3)):
        np.testing.assert_allclose(printed[:, i, j], TRUE.inertia(q)[:, i, j], atol=1e-12)


def test_joint_1_gets_d11_as_gain_and_its_bias_through_delta1():
    q, qd = _states()
    printed = PrintedArmModel(PARAMS)
    d = printed.inertia(q)
    r4, m4 = _constants()[4], _constants()[7]
    # eq. (164): the law's A^-1 is D, with D11 of eq. (36), which lacks m4 r4^2 c234^2
    d11 = TRUE.inertia(q)[:, 0, 0] - m4 * r4**2 * _trig(q)['c234']**2
    np.testing.assert_allclose(d[:, 0, 0], d11, rtol=0, atol=1e-12)
    np.testing.assert_allclose(PrintedArmModel(PARAMS, ['D11']).inertia(q)[:, 0, 0],
                               TRUE.inertia(q)[:, 0, 0], rtol=0, atol=1e-12)
    # u_b of eq. (100): D_g1 = I11 (eq. 88) with I11 = 1 / Delta1 (eq. 65), Delta1 the
    # determinant of the pitch block (eq. 64): the law's joint-1 "gravity" is D11 / Delta1
    delta1 = np.linalg.det(d[:, 1:, 1:])
    np.testing.assert_allclose(printed.gravity(q)[:, 0], d11 / delta1, rtol=1e-9)
    np.testing.assert_allclose(printed.gravity(q)[:, 1:], TRUE.gravity(q)[:, 1:], atol=1e-12)
    # only D_g1 printed (I11 = 1 / D11): the derived model plus 1 N m on joint 1
    dg1 = PrintedArmModel(PARAMS, [t for t in TYPOS if t != 'Dg1'])
    np.testing.assert_allclose(dg1.gravity(q) - TRUE.gravity(q), [[1.0, 0, 0, 0]] * N,
                               atol=1e-12)
    # eq. (93) takes I11 = 1 / Delta1 where eq. (164) takes D11: the law's torque for the
    # printed q'' is tau with joint 1 scaled by D11 / Delta1, the pitch joints unchanged
    tau = RNG.uniform(-30.0, 30.0, (N, 4))
    back = printed.inverse_dynamics(q, qd, printed.forward_dynamics(q, qd, tau))
    np.testing.assert_allclose(back[:, 0], tau[:, 0] * d11 / delta1, rtol=1e-8)
    np.testing.assert_allclose(back[:, 1:], tau[:, 1:], rtol=1e-8, atol=1e-8)


def _row(model, q, qd, row):
    return model.coriolis_torque(q, qd)[:, row]


def test_the_printed_coriolis_terms_against_dd11():
    q, _ = _states()
    t = _trig(q)
    l2, l3, r2, r3, r4, m2, m3, m4 = _constants()
    printed = PrintedArmModel(PARAMS, ['I11'])   # joint 1's row: C11 q1' + C12 q2' itself
    ones = np.ones(N)
    zero = np.zeros(N)

    def velocity(*columns):
        return np.stack(columns, axis=1)
    # row 1 is C11 q1' + C12 q2' (eq. 43); C11 = a2 q2' + a3 q3' + a4 q4' (eq. 44)
    a4 = _row(printed, q, velocity(ones, zero, zero, ones), 0)
    a3 = _row(printed, q, velocity(ones, zero, ones, zero), 0)
    a2_c12 = _row(printed, q, velocity(ones, ones, zero, zero), 0)
    c12 = _row(printed, q, velocity(zero, ones, zero, zero), 0)
    # a4 = dD11/dq4 (right); a3 misses -2 m4 l3 r4 s23 c234 (docs/model.md)
    np.testing.assert_allclose(a4, _d_d11(q, 3), atol=1e-7)
    np.testing.assert_allclose(a3, _d_d11(q, 2) + 2 * m4 * l3 * r4 * t['s23'] * t['c234'],
                               atol=1e-7)
    # a2: the sign of m2 r2^2 sin 2q2, and the arguments 2q2+q3+q4 / 2q2+2q3+q4 of the two
    # m4 r4 terms swapped
    sa = np.sin(2 * q[:, 1] + q[:, 2] + q[:, 3])
    sb = np.sin(2 * q[:, 1] + 2 * q[:, 2] + q[:, 3])
    a2 = _d_d11(q, 1) + 2 * m2 * r2**2 * np.sin(2 * q[:, 1]) + 2 * m4 * r4 * (l2 - l3) * (sa - sb)
    np.testing.assert_allclose(a2_c12 - c12, a2, atol=1e-7)
    # C12 (eq. 45) depends on q1, where eq. (22) gives 0: m4 s1 c1 (l2 s2 + l3 s23 + r4 s234)^2
    np.testing.assert_allclose(c12, m4 * t['s1'] * t['c1'] * (l2 * t['s2'] + l3 * t['s23']
                                                              + r4 * t['s234'])**2, atol=1e-12)
    # C21 (eq. 46): -dD11/dq2 / 2 with m4 l2 l3 s2 c23 twice (for s23 c2) and s2 for s23 in
    # the m4 l3^2 and m4 l3 r4 c234 terms
    c21 = _row(printed, q, velocity(ones, zero, zero, zero), 1)
    expected = (-0.5 * _d_d11(q, 1) + m4 * l2 * l3 * (t['s2'] * t['c23'] - t['c2'] * t['s23'])
                + m4 * l3 * (t['s2'] - t['s23']) * (l3 * t['c23'] + r4 * t['c234']))
    np.testing.assert_allclose(c21, expected, atol=1e-7)


def test_single_states_match_the_batch_and_inverse_dynamics_inverts():
    q, qd = _states()
    tau = RNG.uniform(-30.0, 30.0, (N, 4))
    for printed in (PrintedArmModel(PARAMS), PrintedArmModel(PARAMS, ['I11'])):
        qdd = printed.forward_dynamics(q, qd, tau)
        bias = printed.bias(q, qd)
        for i in range(5):
            np.testing.assert_allclose(printed.forward_dynamics(q[i], qd[i], tau[i]), qdd[i],
                                       rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(printed.bias(q[i], qd[i]), bias[i], rtol=1e-12,
                                       atol=1e-12)
    # where eq. (65) is corrected the law's torque form inverts eqs. (93)-(96)
    np.testing.assert_allclose(printed.inverse_dynamics(q, qd, qdd), tau, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize('corrected, message', [
    (['D33'], "unknown typo 'D33'"), (['C', 'x'], "unknown typo 'x'")])
def test_unknown_typos_are_refused(corrected, message):
    with pytest.raises(ValueError, match=message):
        PrintedArmModel(PARAMS, corrected)


def test_bad_states_are_refused_like_the_derived_model():
    printed = PrintedArmModel.paper()
    with pytest.raises(ValueError, match='q contains non-finite'):
        printed.inertia([0.0, math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match='qd must have the shape of q'):
        printed.dynamics_terms(np.zeros((3, 4)), np.zeros(4))


def test_a_singular_printed_pitch_block_is_refused_not_divided_by():
    printed = PrintedArmModel.paper()
    # Delta1 changes sign between these two configurations (the arm stretched out: the m4
    # terms of eq. 37 vanish with s2 = s23 = s234 = 0; folded back at q1 = pi/2: c1 = 0)
    a, b = np.zeros(4), np.array([np.pi / 2, 0.0, np.pi, 0.0])
    assert printed.delta1(a) < 0.0 < printed.delta1(b)
    lo, hi = 0.0, 1.0                      # bisect q = b + s (a - b) to a float zero of Delta1
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if printed.delta1(b + mid * (a - b)) > 0.0:
            lo = mid
        else:
            hi = mid
    q = b + hi * (a - b)
    if printed.delta1(q) != 0.0:
        pytest.skip('no configuration with Delta1 exactly 0.0 on this segment')
    with pytest.raises(ValueError, match='singular here'):
        printed.forward_dynamics(q, np.zeros(4), np.zeros(4))
