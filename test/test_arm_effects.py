"""
What a URDF states, in the controller's model (issue 22): friction, limits, mimic joints.

Small URDFs of the test's own, one effect each, every behaviour checked against an
independent computation: Pinocchio's own algorithms with the terms added by hand,
MuJoCo's passive forces, closed-form recursions of the sampled loop, brute force.
"""

import math

from flma_ros.arm.flma import ArmModel
from flma_ros.arm.friction import JointFriction
from flma_ros.arm.limits import check_positions, JointLimitError, VelocityWatch
from flma_ros.arm.urdf import ArmDescription
from flma_ros.arm.urdf_model import PinocchioModel
from flma_ros.control import ConstantReference, FeedbackLinearization, SampledReference
from flma_ros.control.integral import sampled_radius
from flma_ros.control.saturation import input_scale
from flma_ros.control.setup import controller_setup
from flma_ros.params import node_defaults
from flma_ros.sim import ModelEngine, MujocoEngine
from flma_ros.sim.setup import plant_setup
from flma_ros.sim.simulate import simulate
import numpy as np
import pinocchio as pin
import pytest
from scipy.interpolate import CubicSpline

T = 1e-3
INERTIA = '<inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/>'


def _link(name, mass, inertia, com='0 0 0'):
    return (f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>'
            + INERTIA.format(i=inertia) + '</inertial></link>')


#: two pitch joints under gravity, each with <dynamics> (damping, friction) and limits
TWO_LINK = ('<robot name="two">' '<link name="base"/>' + _link('l1', 2.0, 0.05, '0.3 0 0')
            + _link('l2', 1.0, 0.02, '0.25 0 0')
            + '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>'
            '<axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="50" velocity="2"/>'
            '<dynamics damping="0.8" friction="0.3"/></joint>'
            '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>'
            '<origin xyz="0.6 0 0"/><axis xyz="0 1 0"/>'
            '<limit lower="-1.5" upper="0.5" effort="20" velocity="3"/>'
            '<dynamics damping="0.2" friction="0.1"/></joint></robot>')


def _one_joint(dynamics='', limit='<limit lower="-3" upper="3" effort="100" velocity="5"/>',
               kind='revolute', axis='0 0 1'):
    """One joint about the vertical axis (no gravity torque) or a vertical prismatic lift."""
    return ('<robot name="one"><link name="base"/>' + _link('body', 2.0, 0.1, '0.5 0 0')
            + f'<joint name="j" type="{kind}"><parent link="base"/><child link="body"/>'
            f'<axis xyz="{axis}"/>{limit}{dynamics}</joint></robot>')


def test_the_urdf_terms_are_pinocchios_rnea_plus_b_qd_plus_coulomb_by_hand():
    description = ArmDescription(TWO_LINK)
    friction = JointFriction.from_description(description, smoothing=0.01)
    model = PinocchioModel(description, 9.81, friction=friction)
    reference = pin.buildModelFromXML(TWO_LINK)          # Pinocchio's own, without the terms
    reference.gravity.linear = np.array([0.0, 0.0, -9.81])
    data = reference.createData()
    rng = np.random.default_rng(3)
    b, f = np.array([0.8, 0.2]), np.array([0.3, 0.1])     # as the URDF text says
    for _ in range(20):
        q, qd, qdd = rng.uniform(-1, 1, 2), rng.uniform(-0.05, 0.05, 2), rng.uniform(-3, 3, 2)
        by_hand = b * qd + f * np.tanh(qd / 0.01)
        tau = pin.rnea(reference, data, q, qd, qdd) + by_hand
        np.testing.assert_allclose(model.inverse_dynamics(q, qd, qdd), tau, atol=1e-12)
        np.testing.assert_allclose(model.forward_dynamics(q, qd, tau), qdd, atol=1e-9)
        np.testing.assert_allclose(model.bias(q, qd),
                                   pin.nonLinearEffects(reference, data, q, qd) + by_hand,
                                   atol=1e-12)
        terms = model.dynamics_terms(q, qd)
        np.testing.assert_allclose(terms.friction, by_hand, atol=1e-15)
        np.testing.assert_allclose(terms.bias, model.bias(q, qd), atol=1e-12)
    # each part can be left out (the unmodelled case); none at all gives no term
    only_damping = JointFriction.from_description(description, friction=False)
    np.testing.assert_array_equal(only_damping.coulomb, [0.0, 0.0])
    assert JointFriction.from_description(description, False, False) is None


def test_the_closed_form_flma_takes_the_same_terms_as_pinocchio():
    friction = JointFriction([0.5, 0.4, 0.3, 0.2], [0.1, 0.2, 0.3, 0.4], 4, 0.05)
    closed = ArmModel(ArmModel.paper().params, friction)
    urdf = PinocchioModel(ArmDescription.load(), 9.8, friction=friction)
    plain = ArmModel.paper()
    rng = np.random.default_rng(4)
    q, qd, tau = rng.uniform(-3, 3, (50, 4)), rng.uniform(-0.2, 0.2, (50, 4)), \
        rng.uniform(-50, 50, (50, 4))
    by_hand = np.array([0.5, 0.4, 0.3, 0.2]) * qd + np.array([0.1, 0.2, 0.3, 0.4]) * np.tanh(
        qd / 0.05)
    np.testing.assert_allclose(closed.bias(q, qd), plain.bias(q, qd) + by_hand, atol=1e-12)
    np.testing.assert_allclose(closed.forward_dynamics(q, qd, tau),
                               plain.forward_dynamics(q, qd, tau - by_hand), atol=1e-10)
    np.testing.assert_allclose(closed.forward_dynamics(q, qd, tau),
                               urdf.forward_dynamics(q, qd, tau), atol=1e-9)
    np.testing.assert_allclose(closed.inverse_dynamics(q[0], qd[0], tau[0]),
                               urdf.inverse_dynamics(q[0], qd[0], tau[0]), atol=1e-9)
    assert closed.scaled(0.2).joint_friction is friction
    # without friction the paper's model is untouched, bit for bit
    np.testing.assert_array_equal(ArmModel(plain.params).bias(q, qd), plain.bias(q, qd))


def test_mujoco_damping_is_the_models_damping_term():
    description = ArmDescription(TWO_LINK)
    engine = MujocoEngine(description, gravity=9.81, period=T, substeps=1, integrator='RK4',
                          joint_limits=False, friction=0.0)
    engine.reset([0.3, -0.2], [0.7, -1.1])
    import mujoco
    mujoco.mj_forward(engine.model, engine.data)
    model_damping = JointFriction.from_description(description, friction=False).torque(
        [0.7, -1.1])
    np.testing.assert_allclose(-engine.data.qfrc_passive, model_damping, atol=1e-12)
    np.testing.assert_allclose(model_damping, [0.8 * 0.7, 0.2 * -1.1])


def _one_joint_law(description, friction, **options):
    model = PinocchioModel(description, 9.81, friction=friction)
    return FeedbackLinearization(model, 0.1, 50.0, 'exact', T, **options)


def test_modelled_coulomb_friction_takes_the_arm_out_of_its_friction_band():
    description = ArmDescription(_one_joint('<dynamics friction="0.5"/>'))
    inertia = PinocchioModel(description, 9.81).inertia([0.0])[0, 0]   # 2 (0.5^2) + 0.1
    finals = {}
    for modelled in (False, True):
        law = _one_joint_law(description, JointFriction.from_description(
            description, friction=modelled))
        plant = MujocoEngine(description, gravity=9.81, period=T, substeps=1,
                             integrator='implicitfast', joint_limits=False)
        run = simulate(law, ConstantReference(0.4, 1), [0.2], [0.0], 3.0, T, plant=plant)
        finals[modelled] = abs(run.output[-1, 0] - 0.4)
    band = 0.5 / (inertia * law.gain[0])       # static friction holds |sigma - y| <= F / (D K)
    assert inertia == pytest.approx(0.6)
    assert 0.2 * band < finals[False] <= band * 1.01
    assert finals[True] < 1e-3 and finals[True] < 0.05 * finals[False]


def test_the_coulomb_term_of_a_light_joint_is_compensated_at_the_imposed_velocity():
    # D = 6e-4 kg m^2, F_c = 0.5 N m: one period of friction changes the velocity by
    # F_c T / D = 0.83 rad/s, so a compensation from the sampled velocity overshoots every
    # sign change (it ran away to |sigma - y| = 1.4 rad in 3 s); at the velocity the law
    # imposes, sigma_ref - theta, it takes the joint to its set point
    urdf = ('<robot name="light"><link name="base"/>' + _link('body', 0.05, 1e-4, '0.1 0 0')
            + '<joint name="j" type="revolute"><parent link="base"/><child link="body"/>'
            '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="5"/>'
            '<dynamics friction="0.5"/></joint></robot>')
    description = ArmDescription(urdf)
    assert PinocchioModel(description, 9.81).inertia([0.0])[0, 0] == pytest.approx(6e-4)
    errors = {}
    for modelled in (False, True):
        law = _one_joint_law(description, JointFriction.from_description(
            description, friction=modelled))
        plant = MujocoEngine(description, gravity=9.81, period=T, substeps=1,
                             integrator='implicitfast', joint_limits=False)
        run = simulate(law, ConstantReference(0.4, 1), [0.2], [0.0], 3.0, T, plant=plant)
        errors[modelled] = np.abs(run.output[:, 0] - 0.4)
    assert errors[False][-1] > 0.01                     # friction holds the arm back
    assert errors[True][-1] < 1e-6 and errors[True][1000:].max() < 1e-6


def _bisect_scale(a, b, limit):
    """Return the largest s in [0, 1] with |s a + b| <= limit, by bisection (brute force)."""
    if np.any(np.abs(b) > limit):
        return 0.0
    if np.all(np.abs(a + b) <= limit):
        return 1.0
    low, high = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if np.all(np.abs(mid * a + b) <= limit) else (low, mid)
    return low


def test_input_scale_is_the_largest_admissible_scale():
    rng = np.random.default_rng(5)
    for _ in range(300):
        a, b = rng.normal(0, 10, 3), rng.normal(0, 2, 3)
        limit = rng.uniform(0.5, 5, 3)
        limit[rng.integers(3)] = math.inf if rng.random() < 0.3 else limit[0]
        s = input_scale(a, b, limit)
        assert float(s.scale) == pytest.approx(_bisect_scale(a, b, limit), abs=1e-12)
        assert bool(s.feasible) == bool(np.all(np.abs(b) <= limit))
    batch = input_scale(np.array([[1.0, 2.0], [0.0, 0.0]]), np.zeros((2, 2)), np.array([1.0, 1]))
    np.testing.assert_allclose(batch.scale, [0.5, 1.0])


def test_a_saturating_limit_scales_the_virtual_input_and_the_error_decays_as_e_1_minus_s_k_t():
    description = ArmDescription(_one_joint(limit='<limit lower="-3" upper="3" effort="3" '
                                            'velocity="5"/>'))
    law = _one_joint_law(description, None, effort_limit=[3.0])
    plant = ModelEngine(PinocchioModel(description, 9.81), 1, effort_limit=[3.0])
    run = simulate(law, ConstantReference(1.0, 1), [0.0], [0.0], 1.0, T, plant=plant)
    inertia, gain = 0.6, law.gain[0]
    e = run.output[:, 0] - 1.0
    assert np.abs(run.tau).max() <= 3.0 + 1e-12 and law.limited_periods > 10
    assert law.clipped_periods == 0
    # a constant inertia under a held torque: q'' = s u_v - q'_k over the period, so
    # e[k+1] = e[k] + T s u_v + T^2 / 2 (s u_v - q'_k), with s_k by bisection
    for k in range(200):
        u_v, qd = -gain * e[k], run.qd[k, 0]
        s = _bisect_scale(np.array([inertia * u_v]), np.array([-inertia * qd]), np.array([3.0]))
        expected = e[k] + T * s * u_v + 0.5 * T * T * (s * u_v - qd)
        assert e[k + 1] == pytest.approx(expected, abs=1e-12)
    assert abs(e[-1]) < 1e-6                        # the limited arm still gets there
    assert law.report()['torque_limited_periods'] == law.limited_periods


def test_scaling_keeps_the_direction_of_the_error_where_clipping_turns_it():
    # two coupled joints, both errors from rest: the ideal loop keeps e(t) proportional to
    # e(0); scaling the virtual input keeps it so at the limits, clipping each torque does not
    description = ArmDescription(TWO_LINK)
    model = PinocchioModel(description, 9.81)
    deviation = {}
    for saturation in ('scale', 'clip'):
        law = FeedbackLinearization(model, 0.1, 50.0, 'exact', T, effort_limit=[50.0, 20.0],
                                    saturation=saturation)
        run = simulate(law, ConstantReference([0.5, 0.3], 2), [0.0, 0.0], [0.0, 0.0], 0.5, T,
                       plant=ModelEngine(model, 1, effort_limit=[50.0, 20.0]))
        e = run.output - run.reference_position
        assert law.limited_periods > 0 and np.abs(e[-1]).max() < 1e-4
        large = np.abs(e).min(axis=1) > 1e-2
        deviation[saturation] = np.abs(e[large, 0] / e[large, 1] / (e[0, 0] / e[0, 1]) - 1).max()
    assert deviation['scale'] < 1e-3 and deviation['clip'] > 0.5


def test_the_offset_term_removes_a_constant_unmodelled_force_as_its_recursion_says():
    lift = _one_joint(kind='prismatic', axis='0 0 1',
                      limit='<limit lower="-5" upper="5" effort="1000" velocity="50"/>')
    description = ArmDescription(lift)
    controller_model = PinocchioModel(description, 0.0)        # knows no gravity
    plant = ModelEngine(PinocchioModel(description, 9.81), 1)  # m g = 19.62 N it does not know
    rate = 5.0
    runs = {}
    for r in (0.0, rate):
        law = FeedbackLinearization(controller_model, 0.1, 50.0, 'exact', T, integral_rate=r)
        runs[r] = simulate(law, ConstantReference(0.3, 1), [0.0], [0.0], 3.0, T,
                           plant=ModelEngine(PinocchioModel(description, 9.81), 1))
    gain, g = law.gain[0], 9.81
    assert runs[0.0].output[-1, 0] - 0.3 == pytest.approx(-g / gain, rel=1e-6)   # the offset
    # the sampled loop by its recursion: q'' = u_v - q'_k - g held over each period
    e, qd, z = runs[0.0].output[0, 0] - 0.3, 0.0, 0.0
    errors = [e]
    for _ in range(3000):
        u_v = -gain * (e + rate * z)
        acc = u_v - qd - g
        e, qd, z = e + T * (qd + acc) + 0.5 * T * T * acc, qd + T * acc, z + T * e
        errors.append(e)
    np.testing.assert_allclose(runs[rate].output[:, 0] - 0.3, errors, atol=1e-9)
    assert abs(errors[-1]) < 1e-5 < g / gain
    assert sampled_radius(gain, rate, T) < 1.0
    with pytest.raises(ValueError, match='integral term follows one run'):
        law.torque(0.0, np.zeros((2, 1)), np.zeros((2, 1)), ConstantReference(0.3, 1).sample(0))
    assert plant is not None


#: a gripper: a yaw joint, a leader finger and a <mimic> finger (multiplier -1, offset 0.01)
GRIPPER = ('<robot name="grip"><link name="base"/>' + _link('palm', 1.0, 0.01, '0.1 0 0')
           + _link('left', 0.3, 0.001, '0 0.02 0') + _link('right', 0.2, 0.001, '0 -0.02 0')
           + '<joint name="yaw" type="revolute"><parent link="base"/><child link="palm"/>'
           '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="50" velocity="3"/></joint>'
           '<joint name="finger" type="prismatic"><parent link="palm"/><child link="left"/>'
           '<origin xyz="0.2 0 0"/><axis xyz="0 1 0"/>'
           '<limit lower="0" upper="0.04" effort="20" velocity="0.2"/>'
           '<dynamics damping="0.4" friction="0.2"/></joint>'
           '<joint name="finger_mimic" type="prismatic"><parent link="palm"/><child link="right"/>'
           '<origin xyz="0.2 0 0"/><axis xyz="1 1 0"/>'
           '<limit lower="-0.04" upper="0.01" effort="20" velocity="0.2"/>'
           '<mimic joint="finger" multiplier="-1" offset="0.01"/>'
           '<dynamics damping="0.3" friction="0.1"/></joint></robot>')


def test_a_mimic_finger_follows_its_leader_in_the_model():
    description = ArmDescription(GRIPPER)
    assert description.joint_names == ('yaw', 'finger')
    assert description.mimic_joint_names == ('finger_mimic',)
    model = PinocchioModel(description, 9.81)
    # independent: the model with both fingers free, restricted to q_m = -q_f + 0.01
    full = pin.buildModelFromXML(GRIPPER)
    full.gravity.linear = np.array([0.0, 0.0, -9.81])
    data = full.createData()
    jacobian = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])      # (yaw, finger, mimic)
    rng = np.random.default_rng(6)
    for _ in range(10):
        q, qd = rng.uniform([-1, 0], [1, 0.04]), rng.uniform(-0.3, 0.3, 2)
        q_full, v_full = np.array([q[0], q[1], -q[1] + 0.01]), jacobian @ qd
        d_full = pin.crba(full, data, q_full)
        np.testing.assert_allclose(model.inertia(q), jacobian.T @ d_full @ jacobian, atol=1e-12)
        # C q' of the restricted model: J^T (D_full J_dot q' + h_full), J constant here
        h = pin.nonLinearEffects(full, data, q_full, v_full)
        np.testing.assert_allclose(model.bias(q, qd), jacobian.T @ h, atol=1e-12)
    friction = JointFriction.from_description(description)
    np.testing.assert_allclose(friction.damping, [0.0, 0.4 + 0.3])        # m^2 B_m
    np.testing.assert_allclose(friction.coulomb, [0.0, 0.2 + 0.1])        # |m| F_m


def test_a_mimic_finger_follows_its_leader_on_mujoco():
    description = ArmDescription(GRIPPER)
    model = PinocchioModel(description, 9.81)
    engine = MujocoEngine(description, gravity=9.81, period=T, substeps=1, integrator='RK4',
                          joint_limits=False, damping=0.0, friction=0.0)
    import mujoco
    follower = engine.model.joint('finger_mimic')
    np.testing.assert_allclose(engine.model.eq_data[0, :2], [0.01, -1.0])
    q = np.array([0.3, 0.02])
    engine.reset(q, np.zeros(2))
    assert engine.data.qpos[follower.qposadr[0]] == pytest.approx(-0.02 + 0.01)
    tau = model.gravity(q) + np.array([0.5, 0.3])
    engine.data.qfrc_applied[:2] = tau
    mujoco.mj_forward(engine.model, engine.data)
    # the joints accelerate as the model with the mimic's mass says, to what MuJoCo's soft
    # constraint leaks: 1 % of the yaw's, 5 % of the finger's scale 0.3 N / 0.5 kg
    qdd = model.forward_dynamics(q, [0.0, 0.0], tau)
    assert engine.data.qacc[0] == pytest.approx(qdd[0], rel=0.01)
    assert engine.data.qacc[1] == pytest.approx(qdd[1], abs=0.05 * 0.6)
    assert engine.data.qacc[follower.dofadr[0]] == pytest.approx(-qdd[1], abs=0.05 * 0.6)
    for k in range(200):
        q, qd, _ = engine.step(k * T, tau, T)
    assert engine.data.qpos[follower.qposadr[0]] == pytest.approx(-q[1] + 0.01, abs=1e-5)
    assert mujoco.mj_name2id(engine.model, mujoco.mjtObj.mjOBJ_JOINT, 'finger_mimic') >= 0


def test_joint_limits_refuse_positions_with_the_joint_and_its_range():
    description = ArmDescription(TWO_LINK)
    check_positions(description, [1.9, 0.5], 'initial_position')
    with pytest.raises(JointLimitError, match=r"^initial_position: joint 'j2' at 0\.6 rad is "
                                              r'outside its range \[-1\.5, 0\.5\] rad$'):
        check_positions(description, [0.0, 0.6], 'initial_position')
    with pytest.raises(JointLimitError, match=r"joint 'j1' at -2\.5 .*\(and 1 more joint"):
        check_positions(description, [[-2.5, 0.0], [0.0, 0.7]], 'trajectory')
    continuous = ArmDescription(_one_joint(kind='continuous', limit=''))
    check_positions(continuous, [[1e6], [-1e6]], 'trajectory')          # no range
    spline_knots = np.array([[0.0, 0.0], [0.5, 0.5], [0.5, 0.5], [0.0, 0.0]])
    reference = SampledReference([0, 1, 2, 3], spline_knots, n_joints=2)
    dense = CubicSpline([0, 1, 2, 3], spline_knots[:, 1], bc_type='clamped')(
        np.linspace(0, 3, 30001))
    assert dense.max() > 0.5 + 1e-3                  # every knot inside, the spline is not
    assert reference.position_range()[1, 1] == pytest.approx(dense.max(), abs=1e-6)
    with pytest.raises(JointLimitError, match="reference: joint 'j2'"):
        check_positions(description, reference.position_range(), 'reference')


def _settings(node, urdf, tmp_path, **values):
    path = tmp_path / 'arm.urdf'
    path.write_text(urdf)
    return node_defaults(node).with_values(dict({'urdf_path': str(path)}, **values))


def test_the_setups_refuse_an_initial_position_or_a_reference_outside_the_range(tmp_path):
    with pytest.raises(JointLimitError, match="initial_position: joint 'j2' at 1 rad"):
        plant_setup(_settings('plant', TWO_LINK, tmp_path, initial_position=(1.0,)))
    plant_setup(_settings('plant', TWO_LINK, tmp_path, initial_position=(0.2,)))
    with pytest.raises(JointLimitError, match="controller.reference: joint 'j2' at 0.8 rad"):
        controller_setup(_settings('controller', TWO_LINK, tmp_path, **{
            'controller.reference.type': 'sinusoid', 'controller.reference.offset': (0.3,),
            'controller.reference.amplitude': (0.5,)}))
    setup = controller_setup(_settings('controller', TWO_LINK, tmp_path, **{
        'controller.reference.value': (0.4,)}))
    assert setup.model.joint_friction is not None                     # the URDF's, by default
    assert setup.description['joint_friction']['damping'] == [0.8, 0.2]
    off = controller_setup(_settings('controller', TWO_LINK, tmp_path, **{
        'controller.reference.value': (0.4,), 'controller.model_damping': False,
        'controller.model_friction': False}))
    assert off.model.joint_friction is None
    grip = plant_setup(_settings('plant', GRIPPER, tmp_path, initial_position=(0.0, 0.02)))
    assert grip.joint_names == ('yaw', 'finger')                      # the default, no mimic


def test_velocity_watch_counts_states_beyond_the_velocity_limit():
    watch = VelocityWatch.of(ArmDescription(TWO_LINK))        # limits 2 and 3 rad/s
    assert watch.check([1.9, -2.9]) == () and watch.message() == ''
    assert watch.check([-2.5, 0.0]) == ('j1',)
    assert watch.check([2.1, 3.5]) == ('j1', 'j2')
    assert watch.exceeded == 2 and watch.per_joint == {'j1': 2, 'j2': 1}
    assert watch.message() == ("velocity limit exceeded in 2 state(s): joint 'j1' up to 2.5 "
                               '(limit 2)')
    assert watch.report()['velocity_limit_worst_ratio'] == pytest.approx(1.25)


def test_engine_model_says_it_leaves_the_urdfs_dynamics_out(tmp_path):
    model = plant_setup(_settings('plant', TWO_LINK, tmp_path, initial_position=(0.2,)))
    assert model.warning.startswith("engine model does not simulate the URDF's <dynamics>")
    assert '(j1, j2)' in model.warning and '\n' not in model.warning
    mujoco = plant_setup(_settings('plant', TWO_LINK, tmp_path, initial_position=(0.2,),
                                   engine='mujoco'))
    assert mujoco.warning == ''                        # MuJoCo simulates them
    assert plant_setup(_settings('plant', _one_joint(), tmp_path)).warning == ''
