"""Controllers: the paper's law, its sampled-data forms, and the baselines."""

import math
import os

from flma_ros.arm.flma import ArmModel
from flma_ros.control import (ComputedTorquePD, ConstantReference, FeedbackLinearization, Fuzzy,
                              LQR, make_controller, make_reference, METHODS,
                              reference_from_mapping, SampledReference, SinusoidReference)
from flma_ros.control.fuzzy import CENTRES, FuzzyInference, LABELS, RULES
from flma_ros.control.lqr import linearize
from flma_ros.control.sampling import (delayed_loop_radius, max_stable_delay,
                                       max_stable_loop_gain, sigma_gain,
                                       sigma_loop_delay_limit, stability_margin)
from flma_ros.params import ControllerSettings, ReferenceSettings
from flma_ros.sim.simulate import initial_state, simulate
from helpers import assert_reference_derivatives
import numpy as np
import pytest

MODEL = ArmModel.paper()
PI_6 = math.pi / 6
FUZZY = (1.0, 2.0, 100.0)              # error, rate and torque scales of Section 5


def _errors(result):
    e = result.output - result.reference_position
    eta = result.q - result.reference_position
    return e, eta


def test_feedback_linearization_is_eq_163():
    # tau = A^-1 (-u_b + u_v) with A = D^-1 (eq. 164), u_b = f_odd + f_even (eq. 166).
    rng = np.random.default_rng(1)
    controller = FeedbackLinearization(MODEL, 0.01, 50.0, 'continuous')
    ref = ConstantReference(PI_6, n_joints=4).sample(0.0)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, 4), rng.uniform(-3, 3, 4)
        x = np.empty(8)
        x[0::2], x[1::2] = q, qd
        f, g_fb = MODEL.state_space(x)
        a = g_fb[1::2, :] + g_fb[0::2, :]          # L_g sigma_i: rows d(x_odd + x_even)
        u_b = f[0::2] + f[1::2]
        u_v = -(50.0 / 0.01) * (q + qd - PI_6)
        np.testing.assert_allclose(controller.torque(0.0, q, qd, ref),
                                   np.linalg.solve(a, -u_b + u_v), rtol=1e-9, atol=1e-6)


def test_closed_loop_drives_sigma_to_the_reference_and_theta_at_rate_one():
    controller = FeedbackLinearization(MODEL, 0.01, 50.0, 'exact', period=1e-3)
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    result = simulate(controller, ConstantReference(PI_6, n_joints=4), q0, qd0, 6.0, 1e-3)
    e, eta = _errors(result)
    after = result.t >= 0.1
    # sampled: a residual of order T times the change of the needed torque per period
    assert np.abs(e[after]).max() < 1e-5
    assert np.abs(e[-1]).max() < 1e-7
    # With sigma = y: eta' = -eta, so eta(t) = eta(t0) exp(-(t - t0)).
    k1, k5 = np.searchsorted(result.t, [1.0, 5.0])
    np.testing.assert_allclose(eta[k5] / eta[k1], math.exp(-4.0), rtol=1e-3)
    assert np.abs(eta[-1]).max() < 0.01


def test_continuous_sigma_error_decays_at_alpha_over_eps():
    # Finely sampled, the continuous law shows the designed rate alpha / eps = 50:
    # e[k] = (1 - K T)^k e[0] under zero-order hold, close to exp(-K t).
    controller = FeedbackLinearization(MODEL, 1.0, 50.0, 'continuous', period=1e-4)
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    result = simulate(controller, ConstantReference(PI_6, n_joints=4), q0, qd0, 0.2, 1e-4)
    e, _ = _errors(result)
    k = np.searchsorted(result.t, 0.1)
    np.testing.assert_allclose(e[k] / e[0], (1.0 - 50.0 * 1e-4) ** k, rtol=2e-3)
    np.testing.assert_allclose(e[k] / e[0], math.exp(-5.0), rtol=0.02)


def test_exact_discretization_converges_at_1khz_where_continuous_is_refused():
    with pytest.raises(ValueError, match=r'unstable at T = 0.001 s.*use discretization exact, '
                                         r'or T < 0.0004 s, or eps > 0.025'):
        FeedbackLinearization(MODEL, 0.01, 50.0, 'continuous', period=1e-3)
    exact = FeedbackLinearization(MODEL, 0.01, 50.0, 'exact', period=1e-3)
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    result = simulate(exact, ConstantReference(PI_6, n_joints=4), q0, qd0, 1.0, 1e-3)
    e, _ = _errors(result)
    assert not result.diverged
    assert np.abs(e[-1]).max() < 1e-5
    # the held torque contracts the sigma error by about exp(-alpha T / eps) per period
    np.testing.assert_allclose(np.abs(e[1] / e[0]), math.exp(-5.0), rtol=0.2)


def test_printed_continuous_gain_diverges_within_a_few_periods_at_1khz():
    naive = FeedbackLinearization(MODEL, 0.01, 50.0, 'continuous')   # no period: not checked
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    result = simulate(naive, ConstantReference(PI_6, n_joints=4), q0, qd0, 0.05, 1e-3)
    e, _ = _errors(result)
    grows = np.nonzero(np.abs(e).max(axis=1) > 100 * np.abs(e[0]).max())[0]
    assert grows.size and result.t[grows[0]] <= 0.006


@pytest.mark.parametrize('delay', [0, 1, 2, 3])
def test_stability_limit_of_the_sampled_loop(delay):
    limit = max_stable_loop_gain(delay)
    eps, period = 1.0, 1e-3
    for factor, stable in ((0.99, True), (1.01, False)):
        alpha = factor * limit * eps / period
        margin = stability_margin(alpha, eps, period, delay)
        assert margin.stable is stable
        assert margin.loop_gain == pytest.approx(factor * limit)


def test_stability_margin_values():
    assert max_stable_loop_gain(0) == pytest.approx(2.0)
    assert max_stable_loop_gain(1) == pytest.approx(1.0)
    margin = stability_margin(50.0, 0.01, 1e-3, 0, 'exact')
    assert margin.spectral_radius == pytest.approx(math.exp(-5.0))
    assert sigma_gain(50.0, 0.01, 1e-3, 'exact') == pytest.approx((1 - math.exp(-5.0)) / 1e-3)
    margin = stability_margin(50.0, 0.01, 1e-3)
    assert margin.spectral_radius == pytest.approx(4.0) and not margin.stable


def test_exact_gain_with_delay_is_checked():
    margin = FeedbackLinearization(MODEL, 0.01, 50.0, 'exact', period=1e-3, delay=1).margin()
    # K T = 1 - e^-5 < 1: stable with one period of delay too
    assert all(m.stable for m in margin)
    with pytest.raises(ValueError, match='delay of 1 period'):
        FeedbackLinearization(MODEL, 0.4, 50.0, 'continuous', period=1e-2, delay=1)


def _sigma_roots_stable(loop_gain, delay):
    """Return whether z^(d+1) - z^d + K T has every root inside the unit circle (np.roots)."""
    coefficients = np.zeros(delay + 2)
    coefficients[:2] = 1.0, -1.0
    coefficients[-1] += loop_gain
    return np.abs(np.roots(coefficients)).max() < 1.0


def _scan_limit(stable):
    """Return the largest d before the first unstable one, scanning d = 0, 1, 2, ..."""
    if not stable(0):
        return None
    d = 0
    while stable(d + 1):
        d += 1
    return d


@pytest.mark.parametrize('eps, period, expected', [(0.01, 1e-3, 1), (1.0, 1e-3, 31),
                                                   (0.1, 1e-3, None), (0.05, 5e-3, None),
                                                   (0.1, 1e-2, None), (3.0, 1e-3, None)])
def test_the_sigma_loop_delay_limit_is_the_last_stable_delay(eps, period, expected):
    # the closed form (arcsine) against a scan of the characteristic roots, one delay at a time
    loop_gain = sigma_gain(50.0, eps, period, 'exact') * period
    scanned = _scan_limit(lambda d: _sigma_roots_stable(loop_gain, d))
    assert sigma_loop_delay_limit(50.0, eps, period, 'exact') == scanned
    if expected is not None:                     # the values the plant's refusal uses (issue 21)
        assert scanned == expected
    # and the general search on the same loop (x = e, phi = 1, gamma = T, gain K)
    assert max_stable_delay(1.0, period, loop_gain / period) == scanned


def test_the_sigma_loop_delay_limit_is_none_when_unstable_without_delay():
    # the printed gain alpha / eps = 5000 1/s at 1 kHz: K T = 5
    assert sigma_loop_delay_limit(50.0, 0.01, 1e-3, 'continuous') is None
    assert max_stable_delay(1.0, 1e-3, 5000.0) is None


def _pd_polynomial_stable(kp, kd, period, delay):
    """Return whether det(z^(d+1) I - z^d phi + gamma k) has every root inside |z| < 1."""
    from numpy.polynomial import polynomial as P
    phi = np.array([[1.0, period], [0.0, 1.0]])
    gamma = np.array([0.5 * period * period, period])
    k = np.array([kp, kd])

    def entry(i, j):           # coefficients, lowest power first
        c = np.zeros(delay + 2)
        c[delay] -= phi[i, j]
        if i == j:
            c[delay + 1] += 1.0
        c[0] += gamma[i] * k[j]
        return c

    det = P.polysub(P.polymul(entry(0, 0), entry(1, 1)), P.polymul(entry(0, 1), entry(1, 0)))
    return np.abs(P.polyroots(det)).max() < 1.0


@pytest.mark.parametrize('kp, kd', [(100.0, 20.0), (2500.0, 100.0), (1e4, 300.0)])
def test_the_general_delay_search_agrees_with_the_characteristic_polynomial(kp, kd):
    period = 1e-3
    scanned = _scan_limit(lambda d: _pd_polynomial_stable(kp, kd, period, d))
    phi = np.array([[1.0, period], [0.0, 1.0]])
    gamma = np.array([[0.5 * period * period], [period]])
    assert max_stable_delay(phi, gamma, [[kp, kd]]) == scanned
    assert ComputedTorquePD(MODEL, kp, kd).delay_limit(period) == scanned
    assert delayed_loop_radius(phi, gamma, [[kp, kd]], scanned) < 1.0
    assert delayed_loop_radius(phi, gamma, [[kp, kd]], scanned + 1) >= 1.0


def test_the_delay_search_stops_at_most():
    # a loop that tolerates any delay below the cap (a tiny gain)
    assert max_stable_delay(1.0, 1e-3, 1e-3, most=40) == 40


def test_position_target_tracks_a_sinusoid_in_theta():
    reference = SinusoidReference(amplitude=0.3, frequency=1.0, phase=0.0, offset=0.5, n_joints=4)
    controller = FeedbackLinearization(MODEL, 0.01, 50.0, 'exact', period=1e-3, target='position')
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    result = simulate(controller, reference, q0, qd0, 8.0, 1e-3)
    _, eta = _errors(result)
    assert np.abs(eta[result.t >= 7.0]).max() < 2e-3


def _skfuzzy_reference(universe, error, rate):
    # scikit-fuzzy is a required test dependency (requirements-test.txt): on CI (CI set) a
    # missing one fails the test instead of skipping it; elsewhere only this test is skipped
    if os.environ.get('CI'):
        import skfuzzy as fuzz
    else:
        fuzz = pytest.importorskip('skfuzzy')
    sets = {label: fuzz.trimf(universe, [c - 1 / 3, c, c + 1 / 3])
            for label, c in zip(LABELS, CENTRES)}
    error, rate = np.clip(error, -1, 1), np.clip(rate, -1, 1)
    mu_e = {label: fuzz.interp_membership(universe, sets[label], error) for label in LABELS}
    mu_r = {label: fuzz.interp_membership(universe, sets[label], rate) for label in LABELS}
    aggregated = np.zeros_like(universe)
    for i, rate_label in enumerate(LABELS):
        for j, error_label in enumerate(LABELS):
            firing = np.fmin(mu_r[rate_label], mu_e[error_label])
            aggregated = np.fmax(aggregated, np.fmin(firing, sets[RULES[i][j]]))
    return fuzz.defuzz(universe, aggregated, 'centroid')


@pytest.mark.parametrize('resolution', [241, 61])
def test_fuzzy_inference_matches_scikit_fuzzy(resolution):
    inference = FuzzyInference(resolution)
    grid = np.linspace(-1.25, 1.25, 37)
    error, rate = np.meshgrid(grid, grid)
    ours = inference(error, rate)
    expected = np.vectorize(lambda a, b: _skfuzzy_reference(inference.universe, a, b))(error,
                                                                                       rate)
    np.testing.assert_allclose(ours, expected, atol=1e-6)
    # Mac Vicar-Whelan: odd symmetry and negative feedback
    np.testing.assert_allclose(inference(-error, -rate), -ours, atol=1e-12)
    assert inference(np.array(0.5), np.array(0.0)) < 0.0


def test_fuzzy_rejects_a_universe_that_misses_the_peaks():
    with pytest.raises(ValueError, match='resolution must be 6 k \\+ 1'):
        FuzzyInference(200)


@pytest.mark.parametrize('controller', [
    Fuzzy(*FUZZY, MODEL, 241),
    LQR(MODEL, [PI_6] * 4, 100.0, 10.0, 1.0),
    ComputedTorquePD(MODEL, 100.0, 20.0),
], ids=['fuzzy', 'lqr', 'pd'])
def test_baselines_reach_the_set_point(controller):
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    result = simulate(controller, ConstantReference(PI_6, n_joints=4), q0, qd0, 10.0, 1e-3)
    _, eta = _errors(result)
    assert not result.diverged
    assert np.abs(eta[-1]).max() < 1e-3


def test_fuzzy_without_gravity_compensation_keeps_a_steady_error():
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    result = simulate(Fuzzy(*FUZZY, None, 241, n_joints=4), ConstantReference(PI_6, n_joints=4),
                      q0, qd0, 10.0, 1e-3)
    _, eta = _errors(result)
    assert np.abs(eta[-1]).max() > 0.05


def test_lqr_linearization_matches_the_full_model():
    q0 = np.array([PI_6] * 4)
    a, b = linearize(MODEL, q0)
    tau0 = MODEL.gravity(q0)
    h = 1e-6
    for k in range(4):
        dq = np.zeros(4)
        dq[k] = h
        column = (MODEL.forward_dynamics(q0 + dq, np.zeros(4), tau0)
                  - MODEL.forward_dynamics(q0 - dq, np.zeros(4), tau0)) / (2 * h)
        np.testing.assert_allclose(a[4:, k], column, atol=1e-6)
        np.testing.assert_allclose(a[4:, 4 + k],
                                   (MODEL.forward_dynamics(q0, dq, tau0)
                                    - MODEL.forward_dynamics(q0, -dq, tau0)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(b[4:], np.linalg.inv(MODEL.inertia(q0)))
    assert np.max(LQR(MODEL, q0, 100.0, 10.0, 1.0).closed_loop_poles.real) < 0.0


def test_computed_torque_tracks_a_sinusoid_with_the_designed_poles():
    reference = SinusoidReference(amplitude=0.4, frequency=2.0, phase=0.0, offset=0.3, n_joints=4)
    q0, _ = initial_state(n_joints=MODEL.n_joints)
    ref0 = reference.sample(0.0)
    pd = ComputedTorquePD(MODEL, 100.0, 20.0)
    result = simulate(pd, reference, q0, ref0.velocity, 3.0, 1e-4)
    _, eta = _errors(result)
    # poles at -10 (double): e(t) = e0 (1 + 10 t) exp(-10 t) from zero initial rate error
    k = np.searchsorted(result.t, 1.0)
    np.testing.assert_allclose(eta[k], eta[0] * 11.0 * math.exp(-10.0), rtol=0.05, atol=1e-6)


def test_controllers_accept_batches():
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-2, 2, (5, 4)), rng.uniform(-2, 2, (5, 4))
    ref = ConstantReference(PI_6, n_joints=4).sample(0.0)
    for controller in (FeedbackLinearization(MODEL, 0.01, 50.0, 'continuous'),
                       Fuzzy(*FUZZY, MODEL, 241), LQR(MODEL, [PI_6] * 4, 100.0, 10.0, 1.0),
                       ComputedTorquePD(MODEL, 100.0, 20.0)):
        batch = controller.torque(0.0, q, qd, ref)
        assert batch.shape == (5, 4)
        for n in range(5):
            np.testing.assert_allclose(controller.torque(0.0, q[n], qd[n], ref), batch[n],
                                       rtol=1e-12, atol=1e-9)


def test_sinusoid_reference_derivatives():
    reference = SinusoidReference(amplitude=[0.1, 0.2, 0.3, 0.4], frequency=[1, 2, 3, 4],
                                  phase=0.3, offset=0.5, n_joints=4)
    assert_reference_derivatives(reference, 0.7)
    assert reference.sample(np.zeros(3)).position.shape == (3, 4)


def test_sampled_reference_interpolates_and_holds():
    times = [0.0, 1.0, 2.0, 3.0]
    positions = np.outer([0.0, 1.0, 0.5, 0.2], [1, 2, 3, 4])
    reference = SampledReference(times, positions, n_joints=4)
    np.testing.assert_allclose(reference.sample(2.0).position, positions[2])
    after = reference.sample(5.0)
    np.testing.assert_allclose(after.position, positions[-1])
    np.testing.assert_array_equal(after.velocity, 0.0)


@pytest.mark.parametrize('settings, message', [
    ({'type': 'ramp'}, "unknown reference type 'ramp'"),
    ({'type': 'constant', 'value': [1, 2]}, 'a list of 4 numbers'),
    ({'type': 'constant', 'value': [0, 0, float('nan'), 0]}, 'must be finite'),
    ({'type': 'sinusoid', 'amplitud': 1}, r'unknown sinusoid reference setting\(s\): amplitud'),
    ({'type': 'sampled', 'times': [0, 1]}, 'bad settings for a sampled reference'),
    ({'value': 1.0}, 'must be a mapping with a type'),
    ({'type': 'sampled', 'times': [0, 0], 'positions': [[0] * 4] * 2}, 'strictly increasing'),
    ('pi/6', 'must be a mapping'),
])
def test_bad_reference_settings_are_named(settings, message):
    with pytest.raises(ValueError, match=message):
        reference_from_mapping(settings, n_joints=4)


@pytest.mark.parametrize('settings, message', [
    ({'type': 'ramp'}, 'controller.reference.type must be one of constant, sinusoid, sampled'),
    ({'value': [1, 2]}, 'a list of 4 numbers'),
    ({'type': 'sampled', 'times': [0, 1], 'positions': [0] * 4},
     'positions with 4 entries per sample time: 2 times, 4 positions'),
    ({'type': 'sampled', 'times': [0, 0], 'positions': [0] * 8}, 'strictly increasing'),
])
def test_bad_reference_parameters_are_named(settings, message):
    with pytest.raises(ValueError, match=message):
        make_reference(ReferenceSettings.from_mapping(settings), n_joints=4)


def test_reference_parameters_build_each_type():
    constant = make_reference(ReferenceSettings.from_mapping({'value': 0.5}), n_joints=4)
    np.testing.assert_array_equal(constant.sample(3.0).position, [0.5] * 4)
    sinusoid = make_reference(ReferenceSettings.from_mapping(
        {'type': 'sinusoid', 'amplitude': [0.1, 0.2, 0.3, 0.4], 'frequency': 2.0,
         'phase': 0.0, 'offset': 0.0}), n_joints=4)
    np.testing.assert_allclose(sinusoid.sample(0.25).position,
                               np.array([0.1, 0.2, 0.3, 0.4]) * math.sin(0.5))
    sampled = make_reference(ReferenceSettings.from_mapping(
        {'type': 'sampled', 'times': [0.0, 1.0], 'positions': [0, 0, 0, 0, 1, 2, 3, 4]}),
        n_joints=4)
    np.testing.assert_allclose(sampled.sample(1.0).position, [1, 2, 3, 4])


@pytest.mark.parametrize('settings, message', [
    ({'method': 'mpc'}, 'controller.method must be one of feedback_linearization'),
    ({'eps': 0.0}, 'controller.eps must be > 0, got 0'),
    ({'eps': -1}, 'controller.eps must be > 0, got -1'),
    ({'alpha': [1, 2]}, 'alpha must be a number or a list of 4 numbers'),
    ({'alpha': -50}, r'controller.alpha\[0\] must be > 0'),
    ({'discretization': 'tustin'}, 'controller.discretization must be one of continuous, exact'),
    ({'target': 'velocity'}, 'controller.target must be one of sigma, position'),
    ({'method': 'fuzzy', 'fuzzy': {'gain': 1}}, "unknown parameter 'controller.fuzzy.gain'"),
    ({'method': 'pd', 'pd': {'kp': 0}}, r'controller.pd.kp\[0\] must be > 0'),
    ({'method': 'fuzzy', 'fuzzy': {'resolution': 100}}, 'must be 6 k \\+ 1'),
])
def test_bad_controller_settings_are_named(settings, message):
    with pytest.raises(ValueError, match=message):
        make_controller(ControllerSettings.from_mapping(settings), MODEL, period=1e-3)


def test_factory_builds_every_method_from_the_config():
    settings = ControllerSettings.default()
    for method in METHODS:
        controller = make_controller(settings.replace(method=method), MODEL, period=1e-3)
        assert controller.method == method
        assert controller.describe()['method'] == method


# -- the sliding-mode chattering reference --------------------------------------------------------

def test_sliding_mode_reaches_in_finite_time_and_then_chatters_in_a_band_k_t():
    from flma_ros.control.sliding_mode import SlidingMode
    controller = SlidingMode(MODEL, 5.0, 0.0)
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    e0 = 1.0 - PI_6
    for period in (1e-3, 1e-4):
        result = simulate(controller, ConstantReference(PI_6, n_joints=4), q0, qd0, 0.5, period)
        e, _ = _errors(result)
        # e' = -K sign(e) on the exact model: e falls linearly and reaches 0 at e0 / K
        reach = result.t[np.argmax(np.abs(e[:, 0]) <= 5.0 * period)]
        assert reach == pytest.approx(e0 / 5.0 - period, abs=2 * period)
        # then each held sign overshoots: |e| <= K T, and the sign of e flips every period
        after = result.t >= 0.2
        assert np.abs(e[after]).max() <= 5.0 * period * 1.01
        assert np.abs(e[after]).max() >= 5.0 * period * 0.5
        flips = np.mean(np.diff(np.sign(e[after, 0])) != 0)
        assert flips == pytest.approx(1.0, abs=0.01)


def test_sliding_mode_with_a_boundary_layer_is_linear_inside_it():
    from flma_ros.control.sliding_mode import SlidingMode
    # inside |e| < phi: u_v = -(K / phi) e, so the sampled error contracts by 1 - K T / phi
    controller = SlidingMode(MODEL, 5.0, 0.05)
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    result = simulate(controller, ConstantReference(PI_6, n_joints=4), q0, qd0, 0.3, 1e-3)
    e, _ = _errors(result)
    for j in range(4):
        # inside the layer with e still large; the held torque misses the drift of the state
        # within each period, a relative effect of order 1e-3 over 10 periods
        k = np.argmax(np.abs(e[:, j]) < 0.04)
        expected = (1.0 - 5.0 * 1e-3 / 0.05) ** 10
        assert e[k + 10, j] / e[k, j] == pytest.approx(expected, rel=5e-3)


def test_factory_builds_the_sliding_mode_and_names_bad_settings():
    def settings(sliding_mode):
        return ControllerSettings.from_mapping({'method': 'sliding_mode',
                                                'sliding_mode': sliding_mode})

    controller = make_controller(settings({'gain': 3.0}), MODEL)
    assert controller.describe() == {'method': 'sliding_mode', 'gain': [3.0] * 4,
                                     'boundary_layer': 0.0}
    with pytest.raises(ValueError, match=r'controller.sliding_mode.gain\[0\] must be > 0'):
        make_controller(settings({'gain': 0.0}), MODEL)
    with pytest.raises(ValueError, match="unknown parameter 'controller.sliding_mode.phi'"):
        make_controller(settings({'phi': 1}), MODEL)


# -- the fuzzy rule base against the paper's Table 1 ----------------------------------------------

#: Table 1 of the paper, transcribed from its text: rows de/dt = NB..PB, columns e = NB..PB.
TABLE_1 = """
NB  PB PB PB PB PM PS ZE
NM  PB PB PB PM PS ZE NS
NS  PB PB PM PS ZE NS NM
ZE  PB PM PS ZE NS NM NB
PS  PM PS ZE NS NM NB NB
PM  PS ZE NS NM NB NB NB
PB  ZE NS NM NB NB NB NB
"""
PAPER_LABELS = ('NB', 'NM', 'NS', 'ZE', 'PS', 'PM', 'PB')


def _table_1():
    rows = [line.split() for line in TABLE_1.strip().splitlines()]
    assert [row[0] for row in rows] == list(PAPER_LABELS)
    return [row[1:] for row in rows]


def test_rule_base_is_the_papers_table_1():
    assert list(LABELS) == list(PAPER_LABELS)
    assert [list(row) for row in RULES] == _table_1()


def _mamdani(error, rate, points=40001):
    """Mamdani min-max with centroid, on a fine grid, from the transcribed Table 1."""
    u = np.linspace(-1.0, 1.0, points)
    centres = np.linspace(-1.0, 1.0, 7)                 # seven evenly spaced triangles

    def mu(x, i):
        return max(0.0, 1.0 - abs(min(max(x, -1.0), 1.0) - centres[i]) * 3.0)

    table = _table_1()
    aggregated = np.zeros_like(u)
    for i in range(7):
        for j in range(7):
            strength = min(mu(rate, i), mu(error, j))
            if strength > 0.0:
                out = PAPER_LABELS.index(table[i][j])
                shape = np.maximum(0.0, 1.0 - np.abs(u - centres[out]) * 3.0)
                aggregated = np.maximum(aggregated, np.minimum(strength, shape))
    return float(np.sum(u * aggregated) / np.sum(aggregated))


@pytest.mark.parametrize('error, rate, expected', [
    # halfway between ZE and PS: ZE and NS fire at 0.5, symmetric about -1/6
    (1 / 6, 0.0, -1 / 6), (0.0, 1 / 6, -1 / 6), (-1 / 6, 0.0, 1 / 6),
    # ZE, NS, NS, NM at 0.5: symmetric about -1/3
    (1 / 6, 1 / 6, -1 / 3),
])
def test_fuzzy_between_knots_hand_derived(error, rate, expected):
    assert float(FuzzyInference(241)(np.array(error), np.array(rate))) == pytest.approx(
        expected, abs=1e-12)
    assert _mamdani(error, rate) == pytest.approx(expected, abs=1e-6)


def test_fuzzy_between_knots_against_an_independent_inference():
    rng = np.random.default_rng(7)
    points = rng.uniform(-1.1, 1.1, (60, 2))
    inference = FuzzyInference(241)
    ours = inference(points[:, 0], points[:, 1])
    # a set's kink between two samples of the 241-point universe moves the centroid by at
    # most about (1/120)^2
    expected = [_mamdani(e, r) for e, r in points]
    np.testing.assert_allclose(ours, expected, atol=2e-4)
