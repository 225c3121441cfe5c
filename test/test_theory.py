"""Theorem 1 evaluated from its formulas, against values computed by hand."""

import math

from flma_ros.params import ControllerSettings
from flma_ros.sim.disturbance import Disturbance
from flma_ros.theory.theorem1 import (ACCELERATION_CHANNELS, appendix_bounds, BoundConstants,
                                      channel_matrix, companion, flma_lyapunov, flma_theorem,
                                      flma_theorem_channels, K_GAIN_EQ_203, K_GAIN_SECTION_4,
                                      lyapunov_matrix, LyapunovConstants, theorem1)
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


def test_k_of_eps_is_a_parameter_and_eq_203_by_default():
    assert ControllerSettings.default().k_gain == K_GAIN_EQ_203     # config/flma.yaml
    default = flma_theorem(0.01, 50.0, ControllerSettings.default().k_gain)
    section4 = flma_theorem(0.01, 50.0, K_GAIN_SECTION_4)
    assert default.k == pytest.approx(20000.0 * 0.1)          # eq. (203)
    assert section4.k == pytest.approx(2000.0 * 0.1)
    assert default.H12 == pytest.approx(-2.0 / math.sqrt(2 * 2000.0 * 0.01))


@pytest.mark.parametrize('eps', [0.01, 0.1, 1.0])
def test_printed_h12_follows_from_eq_203_only(eps):
    # Section 4 prints H12 = -0.1 eps^(-1/4). By eq. (214) with omega3 = 2, M = omega1 = 1,
    # gamma = 0.01 and k = K sqrt(eps): H12 = -2 / sqrt(0.02 K) eps^(-1/4), -0.1 iff K = 20000.
    printed = -0.1 * eps ** -0.25
    assert flma_theorem(eps, 50.0, K_GAIN_EQ_203).H12 == pytest.approx(printed, rel=1e-12)
    assert flma_theorem(eps, 50.0, K_GAIN_SECTION_4).H12 == pytest.approx(
        math.sqrt(10.0) * printed, rel=1e-12)
    # the other printed constants do not depend on k: H11 = 2, H22 = 100 / eps, T2 = 1
    th = flma_theorem(eps, 50.0, K_GAIN_EQ_203)
    assert (th.H11, th.H22, th.T2) == pytest.approx((2.0, 100.0 / eps, 1.0))


def test_delta_max_and_rate_of_eq_260_for_both_k():
    # Dmax = max(omega2, k gamma_max / 2) (eq. 261): 10 for k = 2000, 1 for k = 200
    paper = flma_theorem(0.01, 50.0, K_GAIN_EQ_203)
    section4 = flma_theorem(0.01, 50.0, K_GAIN_SECTION_4)
    assert (paper.delta_max, section4.delta_max) == pytest.approx((10.0, 1.0))
    assert paper.rate == pytest.approx(paper.T * 1.0 / 10.0)
    assert section4.rate == pytest.approx(section4.T)


def test_acceleration_channels_keep_the_conditions():
    # theta_un on x2, x4, x6, x8: d sigma_i / dX q_j* = delta_ij, d eta / dX q_j* = 0, so
    # H11 = 16 alpha_x = 2 and H22 = 1 / (eps gamma) - 4 (121/22) k eps^2 P^2 / (eps^2 P / 2)
    # = 1e4 - 44 k P = 1e4 - 880 for k = 2000, P = 0.01.
    th = flma_theorem_channels(channel_matrix(ACCELERATION_CHANNELS), 3.0)
    assert th.phi_eta_norm == 0.0
    assert th.H11 == pytest.approx(2.0)
    assert th.H22 == pytest.approx(1e4 - 880.0)
    assert th.T1 == pytest.approx(5.0 / 22.0 * 9.0)              # eq. (255), m = 4
    assert th.conditions_met
    # the paper's channels give the same as flma_theorem with its disturbance
    paper = flma_theorem(0.01, 50.0, K_GAIN_EQ_203, Disturbance.paper())
    same = flma_theorem_channels(Disturbance.paper().q_star, math.sqrt(2.0))
    assert (same.H11, same.H22, same.T1) == pytest.approx((paper.H11, paper.H22, paper.T1))


def test_lyapunov_function_of_eqs_201_204_205():
    # J = sum eta^2 + k sum W, W = P e^2 / 2 = 0.005 e^2 for alpha = 50 (eq. 204)
    e, eta = np.array([0.1, 0.2, 0.0, 0.0]), np.array([0.3, 0.0, 0.0, 0.4])
    assert flma_lyapunov(e, eta, 2000.0) == pytest.approx(0.25 + 2000.0 * 0.005 * 0.05)


def test_appendix_bounds_against_the_paper_formulas():
    # printed T = 2, T2 = 1, T1 = 5/22 * 2, k = 2000, gamma = 0.01, Dmax = 10, Dmin = 1
    c = BoundConstants(2.0, 1.0, 10.0 / 22.0, 10.0, 1.0, 2000.0, 0.01, 4, 'test')
    j0, n0 = 9.975, 1.8136
    b = appendix_bounds(c, np.array([0.0, 1.0]), j0, n0, np.array([0.0, 0.5]))
    t1 = 10.0 / 22.0
    # (A.19): J0 e^(-0.2 t) + 10 T1 / 2
    np.testing.assert_allclose(b['lyapunov_A19'], [j0 + 5 * t1, j0 * math.exp(-0.2) + 5 * t1])
    # (A.20): sqrt(2 J0 / 20) e^(-0.1 t) + sqrt(20 T1 / 40)
    np.testing.assert_allclose(b['pointwise_A20'],
                               [math.sqrt(j0 / 10) + math.sqrt(t1 / 2),
                                math.sqrt(j0 / 10) * math.exp(-0.1) + math.sqrt(t1 / 2)])
    # (A.5): J0 / 2 + 5 / 44 int ||theta||^2
    np.testing.assert_allclose(b['integral_A5'], [j0 / 2, j0 / 2 + 5 / 44 * 0.5])
    # (A.26): 10 n0 e^(-0.2 t) + 10 T1 / 2
    np.testing.assert_allclose(b['norm_A26'], [10 * n0 + 5 * t1,
                                               10 * n0 * math.exp(-0.2) + 5 * t1])
    # (216) integrated: J0 e^(-2 t) + T1 (1 - e^(-2 t)) / 2
    np.testing.assert_allclose(b['lyapunov_216'], [j0, j0 * math.exp(-2) + t1 * (1 - math.exp(-2))
                                                   / 2])


def test_bound_constants_refuse_failed_conditions():
    failed = flma_theorem(0.01, 50.0, K_GAIN_EQ_203, Disturbance.paper())
    with pytest.raises(ValueError, match='conditions fail'):
        BoundConstants.from_theorem(failed)
    printed = BoundConstants.printed(failed)
    assert (printed.T, printed.T2, printed.delta_max) == (2.0, 1.0, 10.0)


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
    from flma_ros.theory import example2
    result = example2.simulate(20.0)
    # e1' = e2 + w, e2' = -52 e1 - 52 e2: |E1 / W| at 1 rad/s = |(52 + j) / (51 + 52 j)|
    amplitude = 0.1 * abs((52 + 1j) / (51 + 52j))
    late = result.t >= 10.0
    assert np.abs(result.tracking_error[late]).max() == pytest.approx(amplitude, rel=0.01)
