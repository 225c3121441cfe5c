"""Theorem 1 evaluated from its formulas, against values computed by hand."""

import math

from flma_ros.disturbance import Disturbance
from flma_ros.theory import (companion, flma_theorem, K_GAIN_EQ_203, K_GAIN_SECTION_4,
                             lyapunov_matrix,
                             LyapunovConstants, theorem1)
import numpy as np
import pytest


def test_lyapunov_matrix_first_and_second_order():
    # d = 1: A_c = [-alpha], 2 (-alpha) P = -1 -> P = 1 / (2 alpha) (eq. 183: 0.01 for 50)
    assert lyapunov_matrix([50.0])[0, 0] == pytest.approx(0.01)
    # d = 2, A_c = [[0, 1], [-2, -3]]: p12 = 1/(2 a1), p22 = (p12 + 1/2)/a2, p11 = a1 p22 + a2 p12
    np.testing.assert_allclose(lyapunov_matrix([2.0, 3.0]), [[1.25, 0.25], [0.25, 0.25]])
    np.testing.assert_allclose(companion([2.0, 3.0]), [[0.0, 1.0], [-2.0, -3.0]])
    with pytest.raises(ValueError, match='not Hurwitz'):
        lyapunov_matrix([-1.0])


def test_flma_without_disturbance_matches_the_hand_computation():
    th = flma_theorem(eps=0.01, alpha=50.0, k_gain=2000.0)
    k = 2000.0 * 0.1                      # 200
    gamma = 0.01
    assert th.k == pytest.approx(k)
    assert th.H11 == pytest.approx(16 * 0.125)                      # 2
    assert th.H12 == pytest.approx(-2.0 / math.sqrt(2 * k * gamma))  # -1
    assert th.H22 == pytest.approx(1 / (0.01 * gamma))               # 10000
    alpha_s = (2 + 1e4 - math.sqrt((2 - 1e4) ** 2 + 4)) / 4
    assert th.alpha_s == pytest.approx(alpha_s)
    assert th.T == pytest.approx(2 * alpha_s)
    assert th.T == pytest.approx(th.H_min_eigenvalue)                # eq. (221)
    assert th.T2 == pytest.approx(min(1.0, k / 2 * gamma))
    assert th.T1 == 0.0 and th.radius == 0.0
    assert th.rate == pytest.approx(th.T * th.T2 / max(1.0, k / 2 * gamma))
    assert th.conditions_met


def test_flma_with_the_paper_disturbance_fails_the_conditions():
    th = flma_theorem(eps=0.01, alpha=50.0, k_gain=2000.0, disturbance=Disturbance.paper())
    # phi_eta = [[1, 0], [0, 1], [0, 0], [0, 0]]: ||.|| = 1, H11 = 2 - (121/22) 4 = -20
    assert th.phi_eta_norm == pytest.approx(1.0)
    assert th.H11 == pytest.approx(-20.0)
    # phi_xi^1 = [eps, 0], phi_xi^2 = [0, eps]: H22 = 1e4 - 2 (121/22) k eps^2 P^2 / (eps^2 P / 2)
    assert th.phi_xi_norms == pytest.approx((0.01, 0.01, 0.0, 0.0))
    assert th.H22 == pytest.approx(1e4 - 2 * 5.5 * 200 * 0.01 ** 2 / (0.5 * 0.01))
    assert th.T1 == pytest.approx(5 / 22 * 2)                        # sup ||[sin t, sin t]||^2 = 2
    assert not th.H_positive_definite and not th.conditions_met
    assert math.isnan(th.radius)
    assert 'not positive definite' in th.verdict
    assert th.as_dict()['radius'] is None


def test_k_of_eps_is_a_parameter():
    section4 = flma_theorem(0.01, 50.0, K_GAIN_SECTION_4)
    eq203 = flma_theorem(0.01, 50.0, K_GAIN_EQ_203)
    assert section4.k == pytest.approx(200.0) and eq203.k == pytest.approx(2000.0)
    assert eq203.H12 == pytest.approx(-2.0 / math.sqrt(2 * 2000.0 * 0.01))


def test_rate_product_below_one_fails():
    # a weak J_non (16 alpha_x = 0.5) gives T < 1
    th = theorem1(0.01, 200.0, [[50.0]], [np.zeros((1, 1))], None, 0.0,
                  LyapunovConstants(alpha_x=0.5 / 16))
    assert th.H_positive_definite and th.T < 1.0 and not th.conditions_met
    assert 'is not > 1' in th.verdict


@pytest.mark.parametrize('kwargs, message', [
    ({'eps': 0.0}, 'eps must be a positive number'),
    ({'k_gain': -1.0}, 'k_gain must be a positive number'),
    ({'alpha': float('nan')}, 'alpha must be a positive number'),
])
def test_bad_theory_arguments_are_named(kwargs, message):
    arguments = {'eps': 0.01, 'alpha': 50.0, 'k_gain': 2000.0}
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=message):
        flma_theorem(**arguments)


def test_example2_tracking_error_matches_its_linear_error_dynamics():
    from flma_ros import example2
    result = example2.simulate(20.0)
    # e1' = e2 + w, e2' = -52 e1 - 52 e2: |E1 / W| at 1 rad/s = |(52 + j) / (51 + 52 j)|
    amplitude = 0.1 * abs((52 + 1j) / (51 + 52j))
    late = result.t >= 10.0
    assert np.abs(result.tracking_error[late]).max() == pytest.approx(amplitude, rel=0.01)
