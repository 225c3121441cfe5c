"""The Pinocchio model of a URDF arm: the FLMA against its closed form, locked joints, arm7."""

import math

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.arm.flma import ArmModel
from flma_ros.arm.urdf import ArmDescription
from flma_ros.arm.urdf_model import PinocchioModel
from flma_ros.control import FeedbackLinearization, SinusoidReference
from flma_ros.control.sampling import sigma_gain
from flma_ros.params.files import share_directory
import numpy as np
import pinocchio as pin
import pytest

ARM7 = share_directory() / 'urdf' / 'arm7.urdf'
ARM7_JOINTS = [f'joint{i}' for i in range(1, 8)]
N_STATES = 1000
GRAVITY = 9.8


@pytest.fixture(scope='module')
def flma_models():
    return ArmModel.paper(), PinocchioModel(ArmDescription.load(), GRAVITY)


@pytest.fixture(scope='module')
def states():
    rng = np.random.default_rng(20261214)
    return (rng.uniform(-np.pi, np.pi, (N_STATES, 4)), rng.uniform(-5.0, 5.0, (N_STATES, 4)),
            rng.uniform(-50.0, 50.0, (N_STATES, 4)))


def _feedback_linearization_torque(model, q, qd, y, y_dot, gain):
    """Return tau = D (u_v - q') + C q' + g with u_v = y' - K (sigma - y) (eq. 163)."""
    inertia, coriolis, gravity, _ = model.dynamics_terms(q, qd)     # no joint friction
    u_v = y_dot - gain * (q + qd - y)
    return np.einsum('nij,nj->ni', inertia, u_v - qd) + coriolis + gravity


def test_both_models_implement_the_common_interface(flma_models):
    closed_form, urdf_model = flma_models
    for model in flma_models:
        assert isinstance(model, ArmDynamics)
        assert model.n_joints == 4
    assert urdf_model.joint_names == closed_form.joint_names


def test_flma_from_its_urdf_gives_the_closed_form_feedback_linearization_torque(
        flma_models, states):
    closed_form, urdf_model = flma_models
    q, qd, _ = states
    rng = np.random.default_rng(7)
    y, y_dot = rng.uniform(-1.0, 1.0, (N_STATES, 4)), rng.uniform(-1.0, 1.0, (N_STATES, 4))
    gain = sigma_gain(50.0, 0.01, 1e-3, 'exact')
    expected = _feedback_linearization_torque(closed_form, q, qd, y, y_dot, gain)
    got = _feedback_linearization_torque(urdf_model, q, qd, y, y_dot, gain)
    relative = np.linalg.norm(got - expected, axis=1) / np.linalg.norm(expected, axis=1)
    assert relative.max() < 1e-9
    for ours, theirs in zip(urdf_model.dynamics_terms(q, qd), closed_form.dynamics_terms(q, qd)):
        np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-9)


def test_the_controller_on_the_urdf_model_gives_the_closed_form_torques(flma_models, states):
    closed_form, urdf_model = flma_models
    q, qd, _ = states
    reference = SinusoidReference(0.3, 1.0, 0.0, 0.5, n_joints=4).sample(0.7)
    for target in ('sigma', 'position'):
        torques = [FeedbackLinearization(model, 0.01, 50.0, 'exact', period=1e-3,
                                         target=target).torque(0.7, q, qd, reference)
                   for model in (closed_form, urdf_model)]
        relative = (np.linalg.norm(torques[1] - torques[0], axis=1)
                    / np.linalg.norm(torques[0], axis=1))
        assert relative.max() < 1e-9


def test_flma_from_its_urdf_forward_and_inverse_dynamics(flma_models, states):
    closed_form, urdf_model = flma_models
    q, qd, tau = states
    np.testing.assert_allclose(urdf_model.forward_dynamics(q, qd, tau),
                               closed_form.forward_dynamics(q, qd, tau), atol=1e-9)
    np.testing.assert_allclose(urdf_model.inverse_dynamics(q, qd, tau),
                               closed_form.inverse_dynamics(q, qd, tau), atol=1e-9)
    np.testing.assert_allclose(urdf_model.bias(q, qd), closed_form.bias(q, qd), atol=1e-9)
    np.testing.assert_allclose(urdf_model.coriolis_torque(q, qd),
                               closed_form.coriolis_torque(q, qd), atol=1e-9)


def test_gravity_magnitude_and_mass_scale(flma_models, states):
    _, urdf_model = flma_models
    q, qd, _ = states
    light = PinocchioModel(ArmDescription.load(), 3.7)
    np.testing.assert_allclose(light.gravity(q[:50]), urdf_model.gravity(q[:50]) * 3.7 / 9.8,
                               atol=1e-12)
    # dynamics are linear in the inertial parameters: all scaled by 1.2 scales D, C q', g
    heavier = urdf_model.scaled(0.2)
    for ours, nominal in zip(heavier.dynamics_terms(q[:50], qd[:50]),
                             urdf_model.dynamics_terms(q[:50], qd[:50])):
        np.testing.assert_allclose(ours, 1.2 * nominal, rtol=1e-12, atol=1e-12)
    closed_form = ArmModel.paper().scaled(0.2)
    np.testing.assert_allclose(heavier.inertia(q[:50]), closed_form.inertia(q[:50]), atol=1e-9)


def _reduced(model, locked_names, locked_values, q_arm):
    """Pinocchio's own reduced model and its configuration for arm angles q_arm."""
    full_q = pin.neutral(model)
    for name, value in zip(locked_names, locked_values):
        full_q[model.joints[model.getJointId(name)].idx_q] = value
    reduced = pin.buildReducedModel(model, [model.getJointId(n) for n in locked_names], full_q)
    q = pin.neutral(reduced)
    for name, value in zip(ARM7_JOINTS, q_arm):
        joint = reduced.joints[reduced.getJointId(name)]
        if joint.nq == 2:
            q[joint.idx_q:joint.idx_q + 2] = math.cos(value), math.sin(value)
        else:
            q[joint.idx_q] = value
    return reduced, q


def test_locked_joints_match_pinocchios_reduced_model():
    description = ArmDescription.from_file(ARM7, ARM7_JOINTS)
    model = PinocchioModel(description, GRAVITY)
    full = pin.buildModelFromUrdf(str(ARM7))
    full.gravity.linear = np.array([0.0, 0.0, -GRAVITY])
    rng = np.random.default_rng(11)
    for _ in range(30):
        fingers = rng.uniform(0.0, 0.04, 2)
        model.set_locked_positions(fingers)
        q, qd, qdd = rng.uniform(-2, 2, 7), rng.uniform(-2, 2, 7), rng.uniform(-5, 5, 7)
        reduced, q_reduced = _reduced(full, description.locked_joint_names, fingers, q)
        assert [reduced.names[i] for i in range(1, reduced.njoints)] == ARM7_JOINTS
        data = reduced.createData()
        terms = model.dynamics_terms(q, qd)
        np.testing.assert_allclose(terms.inertia, pin.crba(reduced, data, q_reduced), atol=1e-12)
        gravity = pin.computeGeneralizedGravity(reduced, data, q_reduced).copy()
        np.testing.assert_allclose(terms.gravity, gravity, atol=1e-12)
        np.testing.assert_allclose(terms.coriolis_torque,
                                   pin.nonLinearEffects(reduced, data, q_reduced, qd) - gravity,
                                   atol=1e-12)
        np.testing.assert_allclose(model.inverse_dynamics(q, qd, qdd),
                                   pin.rnea(reduced, data, q_reduced, qd, qdd), atol=1e-11)
        tau = model.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(model.forward_dynamics(q, qd, tau), qdd, atol=1e-9)


def test_frozen_locks_give_the_same_dynamics():
    model = PinocchioModel(ArmDescription.from_file(ARM7, ARM7_JOINTS), GRAVITY, [0.03, 0.005])
    frozen = model.frozen()
    assert frozen.locked_joint_names == () and frozen.model.nv == 7
    rng = np.random.default_rng(12)
    q, qd, tau = (rng.uniform(-2, 2, (20, 7)), rng.uniform(-2, 2, (20, 7)),
                  rng.uniform(-20, 20, (20, 7)))
    for ours, theirs in zip(frozen.dynamics_terms(q, qd), model.dynamics_terms(q, qd)):
        np.testing.assert_allclose(ours, theirs, atol=1e-12)
    np.testing.assert_allclose(frozen.forward_dynamics(q, qd, tau),
                               model.forward_dynamics(q, qd, tau), rtol=1e-10, atol=1e-10)


def test_continuous_joint_angles_are_those_of_a_revolute_joint():
    # Pinocchio stores continuous joints as (cos, sin): the same arm with revolute joints
    # (nq = 1, the angle itself) must give the same dynamics at the same angles.
    text = ARM7.read_text()
    revolute = text.replace('type="continuous"', 'type="revolute"').replace(
        '<limit effort="200" velocity="2.0"/>',
        '<limit lower="-10" upper="10" effort="200" velocity="2.0"/>').replace(
        '<limit effort="10" velocity="4.0"/>',
        '<limit lower="-10" upper="10" effort="10" velocity="4.0"/>')
    continuous = PinocchioModel(ArmDescription(text, ARM7_JOINTS), GRAVITY, [0.01, 0.02])
    plain = PinocchioModel(ArmDescription(revolute, ARM7_JOINTS), GRAVITY, [0.01, 0.02])
    assert continuous.model.nq == 11 and plain.model.nq == 9
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-3, 3, (20, 7)), rng.uniform(-2, 2, (20, 7))
    for ours, theirs in zip(continuous.dynamics_terms(q, qd), plain.dynamics_terms(q, qd)):
        np.testing.assert_allclose(ours, theirs, atol=1e-12)


def test_arm7_inertia_is_symmetric_positive_definite_and_batches_match():
    model = PinocchioModel(ArmDescription.from_file(ARM7, ARM7_JOINTS), GRAVITY)
    rng = np.random.default_rng(5)
    q, qd, tau = (rng.uniform(-3, 3, (40, 7)), rng.uniform(-2, 2, (40, 7)),
                  rng.uniform(-20, 20, (40, 7)))
    d = model.inertia(q)
    assert d.shape == (40, 7, 7)
    np.testing.assert_allclose(d, np.swapaxes(d, 1, 2), atol=1e-15)
    assert np.linalg.eigvalsh(d).min() > 0.0
    batch = model.forward_dynamics(q, qd, tau)
    for n in range(40):
        np.testing.assert_allclose(model.forward_dynamics(q[n], qd[n], tau[n]), batch[n],
                                   rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize('call, message', [
    (lambda m: m.inertia(np.zeros(3)), r'q must have shape \(4,\) or \(N, 4\)'),
    (lambda m: m.gravity([0.0, np.nan, 0.0, 0.0]), 'q contains non-finite'),
    (lambda m: m.inertia('abcd'), 'q must be numeric'),
    (lambda m: m.dynamics_terms(np.zeros(4), np.zeros((2, 4))), 'qd must have the shape of q'),
    (lambda m: m.forward_dynamics(np.zeros(4), np.zeros(4), [np.inf] * 4),
     'tau contains non-finite'),
    (lambda m: m.inverse_dynamics(np.zeros(4), np.zeros(4), np.zeros(5)), 'qdd must have shape'),
])
def test_bad_state_input_is_named(flma_models, call, message):
    with pytest.raises(ValueError, match=message):
        call(flma_models[1])


def test_bad_construction_is_named():
    with pytest.raises(ValueError, match='description must be an ArmDescription'):
        PinocchioModel('flma.urdf', GRAVITY)
    with pytest.raises(ValueError, match='gravity must be finite'):
        PinocchioModel(ArmDescription.load(), math.inf)
    with pytest.raises(ValueError, match='uncertainty must be a number > -1'):
        PinocchioModel(ArmDescription.load(), GRAVITY).scaled(-1.0)
