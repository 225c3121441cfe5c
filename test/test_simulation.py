"""The closed-loop simulation: integrators, batch, delay, disturbance, uncertainty."""

import math

from flma_ros.arm.flma import ArmModel
from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.simulate import initial_state, simulate, simulate_continuous
import numpy as np
import pytest

MODEL = ArmModel.paper()
REFERENCE = ConstantReference(math.pi / 6, n_joints=4)


def _controller(**kwargs):
    return FeedbackLinearization(MODEL, kwargs.pop('eps', 0.01), 50.0, 'exact', period=1e-3,
                                 **kwargs)


def test_rk4_agrees_with_solve_ivp():
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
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
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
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
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    # eps = 1: the exact gain is stable with two periods of delay (0.01 is not)
    prompt = simulate(_controller(eps=1.0), REFERENCE, q0, qd0, 0.01, 1e-3)
    late = simulate(_controller(eps=1.0, delay=2), REFERENCE, q0, qd0, 0.01, 1e-3, delay=2)
    np.testing.assert_array_equal(late.tau[:2], 0.0)
    np.testing.assert_allclose(late.tau[2], prompt.tau[0])


def test_model_uncertainty_and_effort_limit():
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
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
    settings = {'amplitude': 1.0, 'frequency': 1.0, 'phase': 0.0, 'channels': (0, 2),
                'n_joints': MODEL.n_joints}
    settings.update(kwargs)
    with pytest.raises(ValueError, match=message):
        Disturbance(**settings)


# -- the continuous-time closed loop -------------------------------------------------------------

E0 = 1.0 - math.pi / 6          # sigma - y and theta - y at x(0) of eq. (160)
K = 50.0 / 0.01                 # the printed gain alpha / eps


def _continuous(**kwargs):
    controller = FeedbackLinearization(MODEL, 0.01, 50.0, 'continuous')   # no period
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    return simulate_continuous(controller, REFERENCE, q0, qd0,
                               kwargs.pop('duration', 10.0), **kwargs)


def test_continuous_loop_is_the_closed_form_of_the_nominal_error_dynamics():
    # eq. (163) on the exact model: e' = -K e, eta' = -eta + e, so
    # e = e0 exp(-K t), eta = e0 exp(-t) + e0 (exp(-t) - exp(-K t)) / (K - 1).
    run = _continuous()
    e = run.output - run.reference_position
    eta = run.q - run.reference_position
    for t in (2e-4, 5e-4, 1e-3):
        k = int(round(t / 1e-4))
        np.testing.assert_allclose(e[k], E0 * math.exp(-K * t), rtol=1e-6)
    for t in (1.0, 5.0, 10.0):
        k = int(round(t / 1e-4))
        expected = E0 * math.exp(-t) + E0 * (math.exp(-t) - math.exp(-K * t)) / (K - 1.0)
        np.testing.assert_allclose(eta[k], expected, rtol=1e-6)
    # tau(0) = D(q0) (-K e0 - 0) + g(q0): the printed gain demands this at t = 0
    np.testing.assert_allclose(run.tau[0], MODEL.inertia(np.ones(4)) @ np.full(4, -K * E0)
                               + MODEL.gravity(np.ones(4)), rtol=1e-9)


def test_continuous_loop_under_the_disturbance_follows_its_linear_error_dynamics():
    # sin t on x1', x3' (eqs. 111-112): joints 1, 2 obey e' = -K e + sin t and
    # eta' = -eta + e + sin t; integrated here on their own, independent of the arm model.
    run = _continuous(disturbance=Disturbance.paper())
    from scipy.integrate import solve_ivp as reference_solver
    sol = reference_solver(lambda t, z: [-K * z[0] + math.sin(t), -z[1] + z[0] + math.sin(t)],
                           (0.0, 10.0), [E0, E0], method='Radau', rtol=1e-12, atol=1e-14,
                           t_eval=run.t[::1000], dense_output=False)
    e = (run.output - run.reference_position)[::1000]
    eta = (run.q - run.reference_position)[::1000]
    for j in (0, 1):
        np.testing.assert_allclose(e[:, j], sol.y[0], atol=1e-9)
        np.testing.assert_allclose(eta[:, j], sol.y[1], atol=1e-8)
    # joints 3, 4 carry no disturbance: as without it
    np.testing.assert_allclose(eta[-1, 2:], E0 * math.exp(-10.0) * (1 + 1 / (K - 1)), rtol=1e-5)


def test_lsoda_and_radau_agree():
    lsoda = _continuous(duration=1.0, method='LSODA', output_period=1e-3)
    radau = _continuous(duration=1.0, method='Radau', output_period=1e-3)
    np.testing.assert_allclose(lsoda.q, radau.q, atol=1e-9)
    np.testing.assert_allclose(lsoda.qd, radau.qd, atol=1e-8)


def test_model_uncertainty_leaves_the_equilibrium_offset():
    # Plant masses and inertias c times the model's: at rest (q' = 0, sigma = q = y + e) the
    # plant needs tau = c g(q), the law gives D(q) (-K e) + g(q), so
    # e = -(c - 1) D(q)^-1 g(q) / K, solved here by fixed-point iteration.
    c = 1.2
    plant = ArmModel(MODEL.params.scaled(c - 1.0))
    y = np.full(4, math.pi / 6)

    def offset(gain):
        e = np.zeros(4)
        for _ in range(20):
            e = -(c - 1.0) * np.linalg.solve(MODEL.inertia(y + e), MODEL.gravity(y + e)) / gain
        return e

    # at 10 s theta still carries its transient e0 exp(-10) = 2e-5 (eta' = -eta + e): 1e-3
    run = _continuous(plant=plant, output_period=1e-2)
    np.testing.assert_allclose(run.output[-1] - y, offset(K), rtol=1e-3, atol=1e-8)
    exact = FeedbackLinearization(MODEL, 0.01, 50.0, 'exact', period=1e-3)
    sampled = simulate(exact, REFERENCE, *initial_state(n_joints=MODEL.n_joints), 10.0, 1e-3,
                       plant=plant)
    np.testing.assert_allclose(sampled.output[-1] - y, offset(exact.gain[0]), rtol=1e-3,
                               atol=1e-8)


def test_continuous_divergence_is_reported():
    class Unstable(FeedbackLinearization):
        def torque(self, t, q, qd, reference):
            return 1e3 * np.asarray(qd) + 1e2

    run = simulate_continuous(Unstable(MODEL, 0.01, 50.0, 'continuous'), REFERENCE, np.zeros(4),
                              np.zeros(4), 5.0,
                              output_period=1e-3)
    assert run.diverged and run.t[-1] < 5.0


@pytest.mark.parametrize('kwargs, message', [
    ({'method': 'euler'}, "unknown method 'euler'"),
    ({'output_period': 0.0}, 'output_period must be a positive number'),
    ({'q0': np.zeros((2, 4))}, 'must both have shape'),
])
def test_bad_continuous_arguments_are_named(kwargs, message):
    args = {'q0': np.ones(4), 'qd0': np.zeros(4), 'duration': 1.0}
    args.update(kwargs)
    if args['q0'].ndim == 2:
        args['qd0'] = np.zeros((2, 4))
    with pytest.raises(ValueError, match=message):
        simulate_continuous(_controller(), REFERENCE, **args)
