"""The closed-loop simulation: integrators, batch, delay, disturbance, uncertainty."""

import math

from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.disturbance import Disturbance
from flma_ros.model import ArmModel
from flma_ros.simulation import initial_state, simulate
import numpy as np
import pytest

MODEL = ArmModel.paper()
REFERENCE = ConstantReference(math.pi / 6)


def _controller(**kwargs):
    return FeedbackLinearization(MODEL, kwargs.pop('eps', 0.01), 50.0, 'exact', period=1e-3,
                                 **kwargs)


def test_rk4_agrees_with_solve_ivp():
    q0, qd0 = initial_state()
    fast = simulate(_controller(), REFERENCE, q0, qd0, 0.5, 1e-3, substeps=2)
    accurate = simulate(_controller(), REFERENCE, q0, qd0, 0.5, 1e-3,
                        integrator='solve_ivp')
    np.testing.assert_allclose(fast.q, accurate.q, atol=1e-9)
    np.testing.assert_allclose(fast.qd, accurate.qd, atol=1e-8)


def test_batch_equals_single_runs():
    rng = np.random.default_rng(5)
    q0, qd0 = rng.uniform(-3, 3, (3, 4)), rng.uniform(-5, 5, (3, 4))
    batch = simulate(_controller(), REFERENCE, q0, qd0, 0.3, 1e-3)
    assert batch.q.shape == (301, 3, 4) and batch.diverged.shape == (3,)
    for n in range(3):
        single = simulate(_controller(), REFERENCE, q0[n], qd0[n], 0.3, 1e-3)
        np.testing.assert_allclose(batch.q[:, n], single.q, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(batch.tau[:, n], single.tau, rtol=1e-10, atol=1e-8)


def test_disturbance_enters_the_position_rates():
    q0, qd0 = initial_state()
    d = Disturbance.paper()
    np.testing.assert_array_equal(d.q_star[[0, 2], [0, 1]], [1.0, 1.0])
    assert d.sup_norm() == pytest.approx(math.sqrt(2))
    result = simulate(_controller(), REFERENCE, q0, qd0, 10.0, 1e-3, disturbance=d)
    eta = result.q - result.reference_position
    late = result.t >= 5.0
    # sigma = y leaves eta' = -eta + sin t: amplitude 1 / sqrt(2) on joints 1 and 2 only
    assert np.abs(eta[late, :2]).max() == pytest.approx(1 / math.sqrt(2), rel=0.02)
    assert np.abs(eta[late, 2:]).max() < 0.01


def test_delay_shifts_the_torque_by_whole_periods():
    q0, qd0 = initial_state()
    # eps = 1: the exact gain is stable with two periods of delay (0.01 is not)
    prompt = simulate(_controller(eps=1.0), REFERENCE, q0, qd0, 0.01, 1e-3)
    late = simulate(_controller(eps=1.0, delay=2), REFERENCE, q0, qd0, 0.01, 1e-3, delay=2)
    np.testing.assert_array_equal(late.tau[:2], 0.0)
    np.testing.assert_allclose(late.tau[2], prompt.tau[0])


def test_model_uncertainty_and_effort_limit():
    q0, qd0 = initial_state()
    plant = ArmModel(MODEL.params.scaled(0.2))
    result = simulate(_controller(), REFERENCE, q0, qd0, 10.0, 1e-3, plant=plant,
                      effort_limit=500.0)
    assert np.abs(result.tau).max() <= 500.0
    assert not result.diverged
    assert np.abs(result.q[-1] - result.reference_position[-1]).max() < 0.05


def test_divergence_is_reported_not_raised():
    naive = FeedbackLinearization(MODEL, 0.01, 50.0, 'continuous')
    rng = np.random.default_rng(2)
    q0 = rng.uniform(-1, 1, (2, 4))
    result = simulate(naive, REFERENCE, q0, np.zeros((2, 4)), 0.1, 1e-3)
    assert result.diverged.all()
    assert np.isfinite(result.q[~np.isnan(result.q)]).all()


@pytest.mark.parametrize('kwargs, message', [
    ({'duration': 0.0}, 'duration must be a positive number'),
    ({'period': -1e-3}, 'period must be a positive number'),
    ({'integrator': 'euler'}, "unknown integrator 'euler'"),
    ({'delay': -1}, 'delay must be a whole number'),
    ({'substeps': 0}, 'substeps must be a whole number'),
    ({'q0': np.zeros(3)}, 'q0 and qd0 must both have shape'),
    ({'q0': [np.nan, 0, 0, 0]}, 'initial state contains non-finite'),
])
def test_bad_simulation_arguments_are_named(kwargs, message):
    args = {'q0': np.ones(4), 'qd0': np.zeros(4), 'duration': 1.0, 'period': 1e-3}
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        simulate(_controller(), REFERENCE, **args)


@pytest.mark.parametrize('kwargs, message', [
    ({'channels': (0, 8)}, 'distinct state indices'),
    ({'channels': ()}, 'distinct state indices'),
    ({'amplitude': float('inf')}, 'amplitude must be finite'),
])
def test_bad_disturbance_is_named(kwargs, message):
    settings = {'amplitude': 1.0, 'frequency': 1.0, 'phase': 0.0, 'channels': (0, 2)}
    settings.update(kwargs)
    with pytest.raises(ValueError, match=message):
        Disturbance(**settings)
