"""The FLMA model: structure, energy, and agreement with Pinocchio on the package's URDF."""

from pathlib import Path

from flma_ros.arm.flma import ArmModel
from flma_ros.params import ArmSettings, node_settings
from flma_ros.params.files import share_directory
import numpy as np
# a run-time requirement (requirements.txt): missing, this file fails to import, loudly
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

URDF = share_directory() / 'urdf' / 'flma.urdf'
N_STATES = 1000


@pytest.fixture(scope='module')
def model():
    return ArmModel.paper()


@pytest.fixture(scope='module')
def states():
    rng = np.random.default_rng(20261213)
    q = rng.uniform(-np.pi, np.pi, (N_STATES, 4))
    qd = rng.uniform(-5.0, 5.0, (N_STATES, 4))
    tau = rng.uniform(-50.0, 50.0, (N_STATES, 4))
    return q, qd, tau


@pytest.fixture(scope='module')
def pinocchio_model(model):
    pm = pin.buildModelFromUrdf(str(URDF))
    pm.gravity.linear[:] = [0.0, 0.0, -model.params.gravity]
    return pm, pm.createData()


def test_urdf_describes_the_configured_arm(model, pinocchio_model):
    pm, _ = pinocchio_model
    p = model.params
    assert list(pm.names)[1:] == ['joint1', 'joint2', 'joint3', 'joint4']
    for i in range(4):
        inertia = pm.inertias[i + 1]
        assert inertia.mass == pytest.approx(p.masses[i])
        np.testing.assert_allclose(inertia.inertia, p.inertias[i] * np.eye(3), atol=1e-12)
        assert np.linalg.norm(inertia.lever) == pytest.approx(p.com_distances[i])
    # Joint placements: joint2 sits l1 above joint1, joint3 and joint4 l2 and l3 along the arm.
    offsets = [np.linalg.norm(pm.jointPlacements[i].translation) for i in range(2, 5)]
    np.testing.assert_allclose(offsets, p.link_lengths[:3])


def test_inertia_is_symmetric_positive_definite(model, states):
    q, _, _ = states
    d = model.inertia(q)
    np.testing.assert_array_equal(d, np.swapaxes(d, -1, -2))
    assert np.linalg.eigvalsh(d).min() > 0.0


def test_inertia_does_not_depend_on_base_yaw(model, states):
    q, _, _ = states
    turned = q.copy()
    turned[:, 0] += 1.234
    np.testing.assert_allclose(model.inertia(turned), model.inertia(q), atol=1e-12)


def test_inertia_derivative_minus_twice_coriolis_is_skew(model, states):
    q, qd, _ = states
    h = 1e-6
    d_dot = (model.inertia(q + h * qd) - model.inertia(q - h * qd)) / (2.0 * h)
    n = d_dot - 2.0 * model.coriolis(q, qd)
    np.testing.assert_allclose(n + np.swapaxes(n, -1, -2), 0.0, atol=1e-6)


def test_coriolis_matrix_times_velocity_is_the_bias_minus_gravity(model, states):
    q, qd, _ = states
    c_qd = np.einsum('nij,nj->ni', model.coriolis(q, qd), qd)
    np.testing.assert_allclose(c_qd, model.bias(q, qd) - model.gravity(q), atol=1e-12)


def test_free_swing_conserves_energy(model):
    def rhs(_t, x):
        return np.concatenate([x[4:], model.forward_dynamics(x[:4], x[4:], np.zeros(4))])

    x0 = np.array([1.0, 1.0, 1.0, 1.0, 0.5, -1.0, 2.0, -0.5])
    sol = solve_ivp(rhs, (0.0, 10.0), x0, method='DOP853', rtol=1e-13, atol=1e-13,
                    t_eval=np.linspace(0.0, 10.0, 501))
    assert sol.success
    energy = model.energy(sol.y[:4].T, sol.y[4:].T)
    assert np.ptp(sol.y[4:]) > 1.0, 'the arm should actually swing'
    assert np.max(np.abs(energy - energy[0])) / abs(energy[0]) < 1e-8


def test_energy_balance_under_torque(model, states):
    # dE/dt = qd . tau for the actuated, undisturbed arm.
    q, qd, tau = states
    qdd = model.forward_dynamics(q, qd, tau)
    h = 1e-6
    e_plus = model.energy(q + h * qd + 0.5 * h**2 * qdd, qd + h * qdd)
    e_minus = model.energy(q - h * qd + 0.5 * h**2 * qdd, qd - h * qdd)
    np.testing.assert_allclose((e_plus - e_minus) / (2 * h), np.sum(qd * tau, axis=1),
                               rtol=1e-6, atol=1e-5)


def test_agrees_with_pinocchio(model, states, pinocchio_model):
    pm, data = pinocchio_model
    q, qd, tau = states
    d, bias, qdd = model.inertia(q), model.bias(q, qd), model.forward_dynamics(q, qd, tau)
    grav, com = model.gravity(q), model.com_positions(q)
    for n in range(N_STATES):
        d_pin = pin.crba(pm, data, q[n])
        d_pin = np.triu(d_pin) + np.triu(d_pin, 1).T
        np.testing.assert_allclose(d[n], d_pin, atol=1e-9)
        np.testing.assert_allclose(bias[n], pin.nonLinearEffects(pm, data, q[n], qd[n]), atol=1e-9)
        np.testing.assert_allclose(grav[n], pin.computeGeneralizedGravity(pm, data, q[n]),
                                   atol=1e-9)
        np.testing.assert_allclose(qdd[n], pin.aba(pm, data, q[n], qd[n], tau[n]), atol=1e-9)
        pin.forwardKinematics(pm, data, q[n])
        com_pin = [data.oMi[i + 1].act(pm.inertias[i + 1].lever) for i in range(4)]
        np.testing.assert_allclose(com[n], com_pin, atol=1e-9)


def test_inverse_dynamics_inverts_forward_dynamics(model, states):
    q, qd, tau = states
    np.testing.assert_allclose(model.inverse_dynamics(q, qd, model.forward_dynamics(q, qd, tau)),
                               tau, atol=1e-9)


@pytest.mark.parametrize('method, args', [
    ('inertia', 1), ('gravity', 1), ('com_positions', 1), ('potential_energy', 1),
    ('coriolis', 2), ('bias', 2), ('kinetic_energy', 2), ('dynamics_terms', 2),
    ('forward_dynamics', 3), ('inverse_dynamics', 3),
])
def test_batch_equals_single_state(model, states, method, args):
    batch_args = states[:args]
    batch = getattr(model, method)(*(a[:50] for a in batch_args))
    batch = batch if isinstance(batch, tuple) else (batch,)
    for n in range(50):
        single = getattr(model, method)(*(a[n] for a in batch_args))
        single = single if isinstance(single, tuple) else (single,)
        for one, many in zip(single, batch, strict=True):
            assert one.shape == many[n].shape
            # A single state is evaluated with math, a batch with numpy: equal to rounding.
            np.testing.assert_allclose(one, many[n], rtol=1e-13, atol=1e-12)


def test_state_space_form(model, states):
    q, qd, tau = states
    x = np.empty((N_STATES, 8))
    x[:, 0::2], x[:, 1::2] = q, qd
    f, g_fb = model.state_space(x)
    assert f.shape == (N_STATES, 8) and g_fb.shape == (N_STATES, 8, 4)
    x_dot = f + np.einsum('nij,nj->ni', g_fb, tau)
    np.testing.assert_allclose(x_dot[:, 0::2], qd)
    np.testing.assert_allclose(x_dot[:, 1::2], model.forward_dynamics(q, qd, tau), atol=1e-9)
    np.testing.assert_array_equal(g_fb[:, 0::2, :], 0.0)
    f1, g1 = model.state_space(x[0])
    np.testing.assert_allclose(f1, f[0], atol=1e-12)
    np.testing.assert_allclose(g1, g_fb[0], atol=1e-12)


def test_parameters_load_from_the_config():
    # Section 2 of the paper, independently of the file: l = 1 m, r = 0.25 m, m = 1 kg,
    # I = 1 kg m^2, g = 9.8 m/s^2
    assert ArmSettings.default() == ArmSettings((1.0,) * 4, (0.25,) * 4, (1.0,) * 4, (1.0,) * 4,
                                                9.8)


@pytest.mark.parametrize('call, message', [
    (lambda m: m.inertia(np.zeros(3)), r'q must have shape \(4,\) or \(N, 4\)'),
    (lambda m: m.inertia(np.zeros((2, 2, 4))), r'q must have shape'),
    (lambda m: m.inertia([0.0, np.nan, 0.0, 0.0]), 'q contains non-finite'),
    (lambda m: m.inertia(np.full((3, 4), np.inf)), 'q contains non-finite'),
    (lambda m: m.inertia('abcd'), 'q must be numeric'),
    (lambda m: m.coriolis(np.zeros(4), np.zeros((2, 4))), 'qd must have the shape of q'),
    (lambda m: m.bias(np.zeros(4), [0.0, 0.0, np.inf, 0.0]), 'qd contains non-finite'),
    (lambda m: m.forward_dynamics(np.zeros(4), np.zeros(4), np.zeros(5)), 'tau must have shape'),
    (lambda m: m.forward_dynamics(np.zeros(4), np.zeros(4), np.zeros((1, 4))),
     'tau must have the shape of q'),
    (lambda m: m.forward_dynamics(np.zeros(4), np.zeros(4), [np.nan] * 4),
     'tau contains non-finite'),
    (lambda m: m.state_space(np.zeros(4)), r'x must have shape \(8,\)'),
])
def test_bad_state_input_is_named(model, call, message):
    with pytest.raises(ValueError, match=message):
        call(model)


@pytest.mark.parametrize('kwargs, message', [
    ({'masses': (1.0, 0.0, 1.0, 1.0)}, r'arm.masses\[1\] must be > 0, got 0'),
    ({'masses': (1.0, 1.0, -2.0, 1.0)}, r'arm.masses\[2\] must be > 0, got -2'),
    ({'link_lengths': (1.0, 1.0, 1.0, 0.0)}, r'arm.link_lengths\[3\] must be > 0'),
    ({'link_lengths': (1.0, 1.0)}, 'arm.link_lengths must have 4 entries'),
    ({'inertias': (1.0, 1.0, 1.0, float('nan'))}, r'arm.inertias\[3\] must be finite'),
    ({'com_distances': (0.25, -0.1, 0.25, 0.25)}, r'arm.com_distances\[1\] must be >= 0'),
    ({'masses': 'heavy'}, 'arm.masses must be a list of numbers'),
    ({'gravity': float('inf')}, 'arm.gravity must be finite'),
])
def test_bad_parameters_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ArmSettings.default().replace(**kwargs)
    with pytest.raises(ValueError, match=message):
        ArmSettings.from_mapping(kwargs)


def test_bad_parameter_file_is_named(tmp_path: Path):
    with pytest.raises(ValueError, match='cannot read parameter file'):
        node_settings('plant', tmp_path / 'missing.yaml')
    broken = tmp_path / 'broken.yaml'
    broken.write_text('/**: [unclosed')
    with pytest.raises(ValueError, match='is not valid YAML'):
        node_settings('plant', broken)
    no_block = tmp_path / 'no_block.yaml'
    no_block.write_text('/**:\n  other: 1\n')
    with pytest.raises(ValueError, match="node '/\\*\\*' has no ros__parameters mapping"):
        node_settings('plant', no_block)
    unknown = tmp_path / 'unknown.yaml'
    unknown.write_text('/**:\n  ros__parameters:\n    arm:\n      mass: [1, 1, 1, 1]\n')
    with pytest.raises(ValueError, match="unknown parameter 'arm.mass' "
                                         "\\(did you mean 'arm.masses'\\?\\)"):
        node_settings('plant', unknown)
    heavier = tmp_path / 'heavier.yaml'
    heavier.write_text('/**:\n  ros__parameters:\n    arm:\n      masses: [2, 2, 2, 2]\n')
    assert node_settings('plant', heavier).arm.masses == (2.0,) * 4


def test_dynamics_terms_equal_the_separate_calls(model, states):
    q, qd, _ = states
    terms = model.dynamics_terms(q, qd)
    np.testing.assert_array_equal(terms.inertia, model.inertia(q))
    np.testing.assert_array_equal(terms.gravity, model.gravity(q))
    np.testing.assert_allclose(terms.coriolis_torque + terms.gravity, model.bias(q, qd),
                               rtol=1e-14, atol=1e-12)
