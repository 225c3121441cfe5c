"""The core for an arm of n != 4 joints (arm7): validation, references, control, theory."""

import math

from flma_ros.arm.urdf import ArmDescription
from flma_ros.arm.urdf_model import PinocchioModel
from flma_ros.control import (ComputedTorquePD, ConstantReference, FeedbackLinearization, Fuzzy,
                              LQR, make_controller, make_reference, METHODS,
                              reference_from_mapping, SampledReference, SinusoidReference)
from flma_ros.control.lqr import linearize
from flma_ros.params import ControllerSettings, ReferenceSettings
from flma_ros.params.checks import per_joint
from flma_ros.params.files import share_directory
from flma_ros.sim import ModelEngine, MujocoEngine
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.simulate import initial_state, integrate_period, simulate
from flma_ros.theory.theorem1 import flma_theorem
from helpers import assert_reference_derivatives
import numpy as np
import pinocchio as pin
import pytest

ARM7 = share_directory() / 'urdf' / 'arm7.urdf'
ARM7_JOINTS = [f'joint{i}' for i in range(1, 8)]
FINGERS = np.array([0.02, 0.01])
GRAVITY = 9.8
PERIOD = 1e-3
N = 7
#: a configuration inside every joint's limits (joint2 is the 0 .. 0.4 m lift)
SET_POINT = np.array([0.5, 0.2, 0.6, -0.8, 0.4, 0.7, -1.0])
START = np.array([0.0, 0.1, 0.3, -0.4, 0.0, 0.3, 0.0])


@pytest.fixture(scope='module')
def description():
    return ArmDescription.from_file(ARM7, ARM7_JOINTS)


@pytest.fixture(scope='module')
def model(description):
    return PinocchioModel(description, GRAVITY, FINGERS)


@pytest.fixture(scope='module')
def reduced():
    """Pinocchio's own reduced model of arm7 with the fingers locked (independent of ours)."""
    full = pin.buildModelFromUrdf(str(ARM7))
    full.gravity.linear = np.array([0.0, 0.0, -GRAVITY])
    q_ref = pin.neutral(full)
    q_ref[-2:] = FINGERS
    locked = [full.getJointId('finger_left_joint'), full.getJointId('finger_right_joint')]
    reduced = pin.buildReducedModel(full, locked, q_ref)
    return reduced, reduced.createData()


def _pin_q(q):
    """Arm7 angles to Pinocchio's configuration (continuous joints 1 and 7 as cos, sin)."""
    return np.concatenate([[math.cos(q[0]), math.sin(q[0])], q[1:6],
                           [math.cos(q[6]), math.sin(q[6])]])


def test_per_joint_broadcasts_one_value_and_checks_n_entries():
    np.testing.assert_array_equal(per_joint('kp', 3.0, n_joints=N), np.full(N, 3.0))
    np.testing.assert_array_equal(per_joint('kp', range(N), n_joints=N), np.arange(N))
    with pytest.raises(ValueError, match='kp must be a number or a list of 7 numbers'):
        per_joint('kp', [1.0] * 4, n_joints=N)
    with pytest.raises(ValueError, match='kp must be positive'):
        per_joint('kp', [1.0] * 6 + [0.0], require_positive=True, n_joints=N)


def test_references_for_seven_joints():
    constant = ConstantReference(0.3, n_joints=N)
    assert constant.sample(0.0).position.shape == (N,)
    assert constant.sample(np.zeros(5)).position.shape == (5, N)
    sinusoid = SinusoidReference(amplitude=np.linspace(0.1, 0.7, N), frequency=2.0,
                                 phase=0.3, offset=0.1, n_joints=N)
    assert_reference_derivatives(sinusoid, 0.4)
    sampled = SampledReference([0.0, 1.0, 2.0], np.outer([0.0, 1.0, 0.5], np.arange(N)),
                               n_joints=N)
    np.testing.assert_allclose(sampled.sample(1.0).position, np.arange(N))
    built = reference_from_mapping({'type': 'constant', 'value': 0.2}, N)
    np.testing.assert_array_equal(built.sample(0.0).position, np.full(N, 0.2))
    with pytest.raises(ValueError, match='a list of 7 numbers'):
        reference_from_mapping({'type': 'constant', 'value': [0.1] * 4}, N)
    from_settings = make_reference(ReferenceSettings.from_mapping(
        {'type': 'sinusoid', 'amplitude': [0.3], 'frequency': [1.0], 'phase': [0.0],
         'offset': SET_POINT.tolist()}), N)
    np.testing.assert_allclose(from_settings.sample(0.0).position, SET_POINT)
    sampled_settings = make_reference(ReferenceSettings.from_mapping(
        {'type': 'sampled', 'times': [0.0, 1.0], 'positions': [0.0] * N + SET_POINT.tolist()}), N)
    np.testing.assert_allclose(sampled_settings.sample(1.0).position, SET_POINT)
    with pytest.raises(ValueError, match=r'must have shape \(2, 7\)'):
        SampledReference([0.0, 1.0], np.zeros((2, 4)), n_joints=N)


def test_feedback_linearization_torque_is_pinocchios_rnea(model, reduced):
    # tau = D (u_v - q') + C q' + g is inverse dynamics at the acceleration u_v - q'
    rm, data = reduced
    controller = FeedbackLinearization(model, 0.01, np.linspace(20.0, 80.0, N), 'exact',
                                       period=PERIOD)
    reference = SinusoidReference(0.3, 1.0, 0.0, 0.2, n_joints=N)
    rng = np.random.default_rng(21)
    for _ in range(50):
        q, qd, t = rng.uniform(-2, 2, N), rng.uniform(-2, 2, N), rng.uniform(0, 10)
        sample = reference.sample(t)
        gain = (1.0 - np.exp(-np.linspace(20.0, 80.0, N) * PERIOD / 0.01)) / PERIOD
        u_v = sample.velocity - gain * (q + qd - sample.position)
        expected = pin.rnea(rm, data, _pin_q(q), qd, u_v - qd)
        np.testing.assert_allclose(controller.torque(t, q, qd, sample), expected,
                                   rtol=1e-10, atol=1e-10)


def test_feedback_linearization_on_arm7_sigma_exact_and_theta_at_rate_one(model):
    controller = FeedbackLinearization(model, 0.01, 50.0, 'exact', period=PERIOD)
    reference = ConstantReference(SET_POINT, n_joints=N)
    result = simulate(controller, reference, START, np.zeros(N), 3.0, PERIOD)
    assert not result.diverged
    e = result.output - result.reference_position
    eta = result.q - result.reference_position
    # the held torque removes about 1 - exp(-alpha T / eps) of the sigma error in one period
    # (to first order in T: the light wrist joints deviate most)
    assert np.abs(e[1]).max() < 0.01 * np.abs(e[0]).max()
    # sampled: a residual of order T times the change of the needed torque per period,
    # larger than the FLMA's (1e-5) on the light wrist
    assert np.abs(e[result.t >= 0.1]).max() < 1e-4
    # sigma = y leaves eta' = -eta: eta(t) = eta(t0) exp(-(t - t0)), whatever the arm
    k1, k3 = np.searchsorted(result.t, [1.0, 3.0])
    np.testing.assert_allclose(eta[k3] / eta[k1], math.exp(-2.0), rtol=1e-3)


def test_simulate_with_the_mujoco_engine_as_the_plant(description, model):
    controller = FeedbackLinearization(model, 0.01, 50.0, 'exact', period=PERIOD,
                                       target='position')
    reference = SinusoidReference(0.2, 1.0, 0.0, SET_POINT, n_joints=N)
    on_model = simulate(controller, reference, START, np.zeros(N), 1.0, PERIOD,
                        plant=model.frozen())
    engine = MujocoEngine(description, gravity=GRAVITY, period=PERIOD, substeps=1,
                          integrator='RK4', joint_limits=False, damping=0.0, friction=0.0,
                          locked_positions=FINGERS)
    on_mujoco = simulate(controller, reference, START, np.zeros(N), 1.0, PERIOD, plant=engine)
    assert np.abs(on_mujoco.q - on_model.q).max() < 1e-6
    assert on_mujoco.settings['engine']['engine'] == 'mujoco'
    with pytest.raises(ValueError, match='one run at a time'):
        simulate(controller, reference, np.tile(START, (2, 1)), np.zeros((2, N)), 0.1, PERIOD,
                 plant=engine)
    with pytest.raises(ValueError, match='set its disturbance, substeps and integrator'):
        simulate(controller, reference, START, np.zeros(N), 0.1, PERIOD, plant=engine,
                 substeps=2)


def test_computed_torque_pd_on_arm7_has_the_designed_poles(model):
    # poles at -10 (double): e(t) = e0 (1 + 10 t) exp(-10 t) from zero initial rate error
    reference = ConstantReference(SET_POINT, n_joints=N)
    result = simulate(ComputedTorquePD(model, 100.0, 20.0), reference, START, np.zeros(N), 1.0,
                      1e-4)
    eta = result.q - result.reference_position
    k = np.searchsorted(result.t, 0.5)
    np.testing.assert_allclose(eta[k], eta[0] * 6.0 * math.exp(-5.0), rtol=0.02, atol=1e-6)


def test_lqr_linearization_of_arm7_against_pinocchios_aba(model, reduced):
    rm, data = reduced
    a, b = linearize(model, SET_POINT)
    assert a.shape == (2 * N, 2 * N) and b.shape == (2 * N, N)
    tau0 = pin.computeGeneralizedGravity(rm, data, _pin_q(SET_POINT)).copy()
    h = 1e-6
    for k in range(N):
        dq = np.zeros(N)
        dq[k] = h
        column = (pin.aba(rm, data, _pin_q(SET_POINT + dq), np.zeros(N), tau0)
                  - pin.aba(rm, data, _pin_q(SET_POINT - dq), np.zeros(N), tau0)) / (2 * h)
        np.testing.assert_allclose(a[N:, k], column, atol=1e-5)
    np.testing.assert_allclose(b[N:], np.linalg.inv(pin.crba(rm, data, _pin_q(SET_POINT))),
                               rtol=1e-9, atol=1e-9)
    controller = LQR(model, SET_POINT, 100.0, 10.0, 1.0)
    assert np.max(controller.closed_loop_poles.real) < 0.0
    start = SET_POINT + np.array([0.05, -0.03, 0.04, -0.05, 0.05, 0.03, -0.04])
    result = simulate(controller, ConstantReference(SET_POINT, n_joints=N), start, np.zeros(N),
                      5.0, 1e-4)
    assert np.abs(result.q[-1] - SET_POINT).max() < 1e-3


def test_fuzzy_on_arm7_at_the_peak_of_one_set(model, reduced):
    # e = 1/3 of the error scale with e' = 0 fires one rule, (ZE, PS) -> NS: the centroid of
    # the NS triangle is -1/3 exactly, so tau = -torque_scale / 3 + g(q)
    rm, data = reduced
    scales = np.array([40.0, 400.0, 60.0, 30.0, 3.0, 2.0, 0.5])
    controller = Fuzzy(0.6, 2.0, scales, model, 241)
    q = SET_POINT + 0.2
    tau = controller.torque(0.0, q, np.zeros(N), ConstantReference(SET_POINT, n_joints=N)
                            .sample(0.0))
    gravity = pin.computeGeneralizedGravity(rm, data, _pin_q(q))
    np.testing.assert_allclose(tau, -scales / 3.0 + gravity, rtol=1e-12, atol=1e-12)
    assert Fuzzy(1.0, 2.0, 100.0, None, 241, n_joints=N).error_scale.shape == (N,)
    with pytest.raises(ValueError, match='differs from the 7 joints of the gravity model'):
        Fuzzy(1.0, 2.0, 100.0, model, 241, n_joints=4)


def test_factory_builds_every_method_for_seven_joints(model):
    settings = ControllerSettings.from_mapping({
        'reference': {'type': 'constant', 'value': SET_POINT.tolist()},
        'pd': {'kp': [100.0] * N, 'kd': [20.0]}})
    sample = ConstantReference(SET_POINT, n_joints=N).sample(0.0)
    for method in METHODS:
        controller = make_controller(settings.replace(method=method), model, period=PERIOD)
        assert controller.method == method
        assert controller.torque(0.0, START, np.zeros(N), sample).shape == (N,)
    lqr = make_controller(settings.replace(method='lqr'), model, period=PERIOD)
    np.testing.assert_array_equal(lqr.operating_point, SET_POINT)
    with pytest.raises(ValueError, match='alpha must be a number or a list of 7 numbers'):
        make_controller(settings.replace(alpha=(50.0,) * 4), model, period=PERIOD)


def test_disturbance_for_seven_joints_on_both_engines(description, model):
    noise = Disturbance.paper(N)
    assert noise.state_rate(0.5).shape == (2 * N,) and noise.q_star.shape == (2 * N, 2)
    np.testing.assert_allclose(noise.integral(0.2, 0.7)[[0, 2]],
                               math.cos(0.2) - math.cos(0.7), rtol=1e-14)
    with pytest.raises(ValueError, match='the disturbance acts on 8 states, the arm has 14'):
        integrate_period(model, 0.0, START, np.zeros(N), np.zeros(N), PERIOD, 1,
                         Disturbance.paper())
    with pytest.raises(ValueError, match=r'distinct state indices 0..13'):
        Disturbance(1.0, 1.0, 0.0, (0, 14), n_joints=N)
    controller = FeedbackLinearization(model, 0.01, 50.0, 'exact', period=PERIOD)
    reference = ConstantReference(SET_POINT, n_joints=N)

    def run(engine):
        engine.reset(START, np.zeros(N))
        q, qd, out = START, np.zeros(N), [START]
        for k in range(1000):
            t = k * PERIOD
            q, qd, _ = engine.step(t, controller.torque(t, q, qd, reference.sample(t)), PERIOD)
            out.append(q)
        return np.array(out)

    on_model = run(ModelEngine(model.frozen(), 1, noise))
    on_mujoco = run(MujocoEngine(description, gravity=GRAVITY, period=PERIOD, substeps=1,
                                 integrator='RK4', joint_limits=False, damping=0.0,
                                 friction=0.0, disturbance=noise, locked_positions=FINGERS))
    assert np.abs(on_mujoco - on_model).max() < 1e-6
    # eta' = -eta + sin t on joints 1 and 2: eta_1(t) -> eta_1(0) e^-t + (sin t - cos t + e^-t)/2
    t = 1.0
    eta0 = START[0] - SET_POINT[0]
    expected = eta0 * math.exp(-t) + 0.5 * (math.sin(t) - math.cos(t) + math.exp(-t))
    assert on_model[-1, 0] - SET_POINT[0] == pytest.approx(expected, abs=1e-3)


def test_theorem1_constants_for_seven_joints():
    # sigma_i = theta_i + theta_i' for every joint: d_oi = 1, P_i = 1 / (2 alpha_i)
    alphas = np.array([50.0, 40.0, 60.0, 50.0, 50.0, 80.0, 25.0])
    eps, k = 0.01, 2000.0 * 0.1
    plain = flma_theorem(eps, alphas, 2000.0, n_joints=N)
    gamma_max, gamma_min = 1 / (2 * 25.0), 1 / (2 * 80.0)
    assert plain.gamma_max == pytest.approx(gamma_max)
    assert plain.gamma_min == pytest.approx(gamma_min)
    assert plain.H11 == pytest.approx(2.0)
    assert plain.H12 == pytest.approx(-2.0 / math.sqrt(2 * k * gamma_min))
    assert plain.H22 == pytest.approx(1 / (eps * gamma_max))
    assert plain.T2 == pytest.approx(min(1.0, k * gamma_min / 2))
    assert plain.T1 == 0.0
    noisy = flma_theorem(eps, 50.0, 2000.0, disturbance=Disturbance.paper(N), n_joints=N)
    # T1 = (n + 1) / 22 sup ||theta||^2 with sup ||[sin t, sin t]||^2 = 2
    assert noisy.T1 == pytest.approx(8 / 22 * 2)
    assert noisy.phi_xi_norms == pytest.approx((0.01, 0.01) + (0.0,) * 5)
    assert noisy.H11 == pytest.approx(-20.0)
    assert noisy.H22 == pytest.approx(1e4 - 2 * 5.5 * k * eps ** 2 * 0.01 ** 2 /
                                      (0.5 * eps ** 2 * 0.01))
    # the four-joint FLMA is the n = 4 case
    assert flma_theorem(eps, 50.0, 2000.0, n_joints=4) == flma_theorem(eps, 50.0, 2000.0)


def test_initial_state_and_bad_simulation_shapes_for_seven_joints(model):
    q0, qd0 = initial_state(0.1, 0.0, n_joints=N)
    assert q0.shape == qd0.shape == (N,)
    controller = ComputedTorquePD(model, 100.0, 20.0)
    with pytest.raises(ValueError, match=r'q0 and qd0 must both have shape \(7,\) or \(N, 7\)'):
        simulate(controller, ConstantReference(0.0, n_joints=N), np.zeros(4), np.zeros(4),
                 0.1, PERIOD)
    batch = simulate(controller, ConstantReference(SET_POINT, n_joints=N),
                     np.tile(START, (2, 1)), np.zeros((2, N)), 0.05, PERIOD)
    single = simulate(controller, ConstantReference(SET_POINT, n_joints=N), START,
                      np.zeros(N), 0.05, PERIOD)
    np.testing.assert_allclose(batch.q[:, 1], single.q, rtol=1e-12, atol=1e-12)
