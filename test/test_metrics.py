"""Metrics on signals whose values are known in closed form."""

import math

from flma_ros import metrics
import numpy as np
import pytest

T = np.linspace(0.0, 10.0, 10001)


def test_exponential_error():
    error = np.stack([0.5 * np.exp(-2.0 * T), -0.2 * np.exp(-0.5 * T)], axis=1)
    np.testing.assert_allclose(metrics.integral_abs_error(T, error),
                               [0.25 * (1 - math.exp(-20)), 0.4 * (1 - math.exp(-5))], rtol=1e-6)
    np.testing.assert_allclose(metrics.integral_square_error(T, error),
                               [0.0625 * (1 - math.exp(-40)), 0.04 * (1 - math.exp(-10))],
                               rtol=1e-5)  # trapezoid error (4 dt)^2 / 12
    np.testing.assert_allclose(metrics.settling_time(T, error),
                               [math.log(50) / 2.0, math.log(50) / 0.5], atol=1e-3)
    np.testing.assert_allclose(metrics.fitted_rate(T, error), [2.0, 0.5], rtol=1e-6)
    assert metrics.peak_after(T, error, 5.0) == pytest.approx(0.2 * math.exp(-2.5), rel=1e-9)


def test_attractor_membership():
    norm = 2.0 * np.exp(-T)
    assert metrics.entry_time(T, norm, 0.5) == pytest.approx(math.log(4), abs=1e-3)
    assert metrics.inside_fraction(T, norm, 0.5, 0.0) == pytest.approx(1 - math.log(4) / 10,
                                                                       abs=1e-3)
    assert math.isnan(metrics.entry_time(T, norm, 1e-9))
    e, eta = np.array([[3.0, 0, 0, 0]]), np.array([[0, 4.0, 0, 0]])
    assert metrics.error_norm(e, eta)[0] == pytest.approx(5.0)


def test_total_variation_and_errors():
    tau = np.array([[0.0, 1.0], [1.0, -1.0], [0.0, 0.0]])
    assert metrics.total_variation(tau) == pytest.approx(1 + 2 + 1 + 1)
    np.testing.assert_allclose(metrics.output_error([1.0], [0.5], [1.2]), [0.3])
    np.testing.assert_allclose(metrics.position_error([1.0], [1.2]), [-0.2])


def test_settling_is_the_time_after_which_the_error_stays_inside_the_band():
    """An error that enters the 2 % band and leaves it again has not settled at its entry."""
    first = np.select([T < 1.0, T < 2.0, T < 3.0], [1.0, 0.01, 0.5], 0.01)
    # negative, and back outside by a hair (0.03 > 0.02 of |e(0)| = 1) from 5 s to 5.5 s
    second = np.select([T < 1.0, T < 5.0, T < 5.5], [-1.0, -0.019, -0.03], 0.0)
    settled = metrics.settling_time(T, np.stack([first, second], axis=1))
    np.testing.assert_allclose(settled, [3.0, 5.5], atol=1e-12)


def test_never_settling_is_nan():
    error = np.sin(T)[:, None] + 1.0
    assert math.isnan(metrics.settling_time(T, error)[0])


def test_mismatched_time_is_named():
    with pytest.raises(ValueError, match='do not match'):
        metrics.integral_abs_error(T[:10], np.zeros((11, 4)))


def test_membership_radius_is_the_larger_of_radius_and_tolerance():
    assert metrics.membership_radius(0.0, 1e-3) == 1e-3
    assert metrics.membership_radius(0.25, 1e-3) == 0.25
    assert metrics.membership_radius(0.0, 0.0) == 0.0


def test_position_norm_is_the_euclidean_norm_of_eta():
    assert metrics.position_norm(np.array([[3.0, 4.0, 0.0, 0.0]]))[0] == pytest.approx(5.0)


def _not_monotone_after_half(e):
    """Return whether |e| rises again after halving (fitted_rate's second branch)."""
    e = np.abs(e)
    return not np.all(np.diff(e[np.argmax(e <= 0.5 * e[0]):]) <= 0.0)


def test_fitted_rate_of_an_oscillating_decay():
    """|e| = exp(-t) (1 + 0.5 sin 4 pi t): a periodic factor leaves the rate 1 (to 3 %)."""
    error = np.exp(-T) * (1 + 0.5 * np.sin(4 * np.pi * T))
    assert _not_monotone_after_half(error)
    assert metrics.fitted_rate(T, error[:, None])[0] == pytest.approx(1.0, rel=0.03)


def test_fitted_rate_stops_at_a_noise_floor():
    """exp(-2 t) down to a 1e-6 oscillating floor: the fit ends where the floor begins."""
    error = np.exp(-2.0 * T) + 1e-6 * np.sin(50 * T)
    assert _not_monotone_after_half(error)
    assert metrics.fitted_rate(T, error[:, None])[0] == pytest.approx(2.0, rel=1e-3)
    # a fit through the floor to the end of the record would be far off
    start = np.argmax(np.abs(error) <= 0.5)
    slope = np.polyfit(T[start:], np.log(np.abs(error[start:])), 1)[0]
    assert abs(-slope - 2.0) > 0.2


def test_membership_report_wording():
    assert metrics.membership_report(0.0, 1e-3, 6.86) == \
        'radius 0, inside within 0.001 (the tolerance): entered at t = 6.860 s'
    assert metrics.membership_report(0.25, 1e-3, None) == \
        'radius 0.25, inside within 0.25: never entered'
    assert metrics.membership_report(0.25, 0.0, math.nan).endswith('never entered')


def test_high_frequency_rms_keeps_only_the_part_above_the_cutoff():
    t = np.arange(0.0, 10.0, 1e-4)                      # 10 kHz
    low, high = 3.0 * np.sin(2 * math.pi * 1.0 * t), 0.5 * np.sin(2 * math.pi * 200.0 * t)
    signal = np.stack([low + high, low, high + 7.0], axis=1)
    rms = metrics.high_frequency_rms(t, signal, 50.0, start=1.0)
    # the RMS of b sin is b / sqrt(2); a 1 Hz component and a constant carry none above 50 Hz
    np.testing.assert_allclose(rms, [0.5 / math.sqrt(2), 0.0, 0.5 / math.sqrt(2)],
                               rtol=1e-3, atol=1e-6)


def test_reversals_per_second_count_the_extrema():
    t = np.arange(0.0, 10.0 + 1e-9, 1e-3)
    # sin(2 pi f t) has 2 f extrema per second: its increments change sign there
    wave = np.sin(2 * math.pi * 3.0 * t)[:, None]
    assert metrics.reversals_per_second(t, wave)[0] == pytest.approx(6.0, abs=0.11)
    # a torque that switches every sample reverses at every sample
    chatter = np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)[:, None]
    rate = metrics.reversals_per_second(t, chatter, start=1.0)[0]
    assert rate == pytest.approx(1000.0, rel=1e-3)
    # a converged signal with rounding noise: none once the noise is below the resolution
    noisy = 20.0 + 1e-14 * np.random.default_rng(0).standard_normal(t.size)
    assert metrics.reversals_per_second(t, noisy[:, None])[0] > 100.0
    assert metrics.reversals_per_second(t, noisy[:, None], resolution=1e-12)[0] == 0.0


def test_chattering_measures_refuse_bad_records():
    t = np.array([0.0, 0.1, 0.3, 0.4])
    with pytest.raises(ValueError, match='uniformly'):
        metrics.high_frequency_rms(t, np.zeros((4, 1)), 1.0)
    with pytest.raises(ValueError, match='Nyquist'):
        metrics.high_frequency_rms(T, np.zeros((T.size, 1)), 600.0)
