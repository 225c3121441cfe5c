"""Plant engines: MuJoCo against the model engine, MuJoCo's frames, extra effects, limits."""

import math
import sys

from flma_ros.arm.dynamics import ArmDynamics, DynamicsTerms
from flma_ros.arm.flma import ArmModel
from flma_ros.arm.urdf import ArmDescription
from flma_ros.arm.urdf_model import PinocchioModel
from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.params.files import share_directory
from flma_ros.sim import effort_limits, ModelEngine, MujocoEngine
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.simulate import initial_state, simulate
import mujoco
import numpy as np
import pinocchio as pin
import pytest

ARM7 = share_directory() / 'urdf' / 'arm7.urdf'
ARM7_JOINTS = [f'joint{i}' for i in range(1, 8)]
GRAVITY = 9.8
PERIOD = 1e-3
FLMA = ArmModel.paper()


def _mujoco(description=None, **options):
    settings = {'gravity': GRAVITY, 'period': PERIOD, 'substeps': 1, 'integrator': 'RK4',
                'joint_limits': False}
    settings.update(options)
    return MujocoEngine(description or ArmDescription.load(), **settings)


def _closed_loop(engine, controller, reference, q0, qd0, steps):
    """Run the sampled loop as simulate() does: sample, hold the torque one period, step."""
    engine.reset(q0, qd0)
    q, qd = engine.state
    positions, torques = [q], []
    for k in range(steps):
        t = k * PERIOD
        result = engine.step(t, controller(t, q, qd, reference.sample(t)), PERIOD)
        q, qd = result.position, result.velocity
        positions.append(q)
        torques.append(result.effort)
    return np.array(positions), np.array(torques)


def _fig2_controller():
    controller = FeedbackLinearization(FLMA, 0.01, 50.0, 'exact', period=PERIOD)
    return controller.torque


def test_model_engine_is_the_simulator_integrator():
    q0, qd0 = initial_state(n_joints=ArmModel.n_joints)
    controller = FeedbackLinearization(FLMA, 0.01, 50.0, 'exact', period=PERIOD)
    run = simulate(controller, ConstantReference(math.pi / 6, n_joints=4), q0, qd0, 1.0, PERIOD,
                   substeps=2, disturbance=Disturbance.paper())
    positions, torques = _closed_loop(ModelEngine(FLMA, 2, Disturbance.paper()),
                                      controller.torque,
                                      ConstantReference(math.pi / 6, n_joints=4), q0, qd0, 1000)
    np.testing.assert_array_equal(positions, run.q)
    np.testing.assert_array_equal(torques, run.tau[:-1])


def test_mujoco_equals_the_model_engine_over_the_fig2_scenario():
    # feedback linearization, eps = 0.01, exact gain at 1 kHz, x(0) = [1 0 1 0 1 0 1 0],
    # reference pi/6, 10 s, RK4, no extra effects: the two plants must be one arm.
    q0, qd0 = initial_state(n_joints=ArmModel.n_joints)
    controller, reference = _fig2_controller(), ConstantReference(math.pi / 6, n_joints=4)
    model_q, model_tau = _closed_loop(ModelEngine(FLMA, 1), controller, reference, q0, qd0,
                                      10000)
    mujoco_q, mujoco_tau = _closed_loop(_mujoco(), controller, reference, q0, qd0, 10000)
    assert np.abs(mujoco_q - model_q).max() < 1e-6
    np.testing.assert_allclose(mujoco_tau, model_tau, rtol=1e-6, atol=1e-6)
    # the run is the paper's: sigma on the reference, theta within 1e-4 of it at 10 s
    assert np.abs(mujoco_q[-1] - math.pi / 6).max() < 1e-4


def test_mujoco_disturbance_injection_is_second_order():
    # eqs. (111)-(112) by Strang splitting: within 1e-6 rad of the model engine's RK4
    # over the 10 s scenario, and the difference falls by ~4 when the step halves.
    q0, qd0 = initial_state(n_joints=ArmModel.n_joints)
    controller, reference = _fig2_controller(), ConstantReference(math.pi / 6, n_joints=4)
    noise = Disturbance.paper()
    model_q, _ = _closed_loop(ModelEngine(FLMA, 1, noise), controller, reference, q0, qd0,
                              10000)
    mujoco_q, _ = _closed_loop(_mujoco(disturbance=noise), controller, reference, q0, qd0,
                               10000)
    difference = np.abs(mujoco_q - model_q).max()
    assert difference < 1e-6
    assert np.abs(mujoco_q[5000:, :2] - math.pi / 6).max() > 0.6   # the noise acts: eta ~ 0.71
    short = 2000
    fine_model, _ = _closed_loop(ModelEngine(FLMA, 2, noise), controller, reference, q0, qd0,
                                 short)
    fine_mujoco, _ = _closed_loop(_mujoco(disturbance=noise, substeps=2), controller, reference,
                                  q0, qd0, short)
    ratio = np.abs(mujoco_q[:short + 1] - model_q[:short + 1]).max() / np.abs(
        fine_mujoco - fine_model).max()
    assert 3.0 < ratio < 5.0


def test_mujoco_frames_are_the_closed_form_positions():
    engine = _mujoco()
    rng = np.random.default_rng(8)
    for _ in range(50):
        q = rng.uniform(-3, 3, 4)
        engine.reset(q, np.zeros(4))
        # body i is link i: its centre of mass (xipos) against eq. (26)
        np.testing.assert_allclose(engine.data.xipos[1:], FLMA.com_positions(q), atol=1e-12)
        qd, tau = rng.uniform(-5, 5, 4), rng.uniform(-50, 50, 4)
        engine.data.qvel[:], engine.data.qfrc_applied[:] = qd, tau
        mujoco.mj_forward(engine.model, engine.data)
        np.testing.assert_allclose(engine.data.qacc, FLMA.forward_dynamics(q, qd, tau),
                                   atol=1e-11)


def test_mujoco_frames_of_arm7_are_pinocchios():
    description = ArmDescription.from_file(ARM7, ARM7_JOINTS)
    fingers = np.array([0.013, 0.031])
    engine = _mujoco(description, locked_positions=fingers, damping=0.0, friction=0.0)
    model = PinocchioModel(description, GRAVITY, fingers)
    full = pin.buildModelFromUrdf(str(ARM7))
    data = full.createData()
    rng = np.random.default_rng(9)
    for _ in range(30):
        q = rng.uniform(-2.5, 2.5, 7)
        q[1] = rng.uniform(0.0, 0.4)
        engine.reset(q, np.zeros(7))
        q_full = np.concatenate([[math.cos(q[0]), math.sin(q[0])], q[1:6],
                                 [math.cos(q[6]), math.sin(q[6])], fingers])
        pin.framesForwardKinematics(full, data, q_full)
        for link in [f'link{i}' for i in range(1, 8)]:
            body = mujoco.mj_name2id(engine.model, mujoco.mjtObj.mjOBJ_BODY, link)
            frame = data.oMf[full.getFrameId(link)]
            np.testing.assert_allclose(engine.data.xpos[body], frame.translation, atol=1e-12)
            np.testing.assert_allclose(engine.data.xmat[body].reshape(3, 3), frame.rotation,
                                       atol=1e-12)
        # the fused hand + fingers: total mass of the moving tree
        assert engine.model.body_subtreemass[1] == pytest.approx(13.6)
        # and the dynamics: MuJoCo's acceleration is Pinocchio's (fingers locked alike)
        qd, tau = rng.uniform(-2, 2, 7), rng.uniform(-20, 20, 7)
        engine.data.qvel[:], engine.data.qfrc_applied[:] = qd, tau
        mujoco.mj_forward(engine.model, engine.data)
        np.testing.assert_allclose(engine.data.qacc, model.forward_dynamics(q, qd, tau),
                                   rtol=1e-9, atol=1e-9)


def test_arm7_with_locked_fingers_on_mujoco_equals_the_pinocchio_model_engine():
    description = ArmDescription.from_file(ARM7, ARM7_JOINTS)
    fingers = [0.02, 0.01]
    model = PinocchioModel(description, GRAVITY, fingers)
    kp, kd = 100.0, 20.0
    target = np.array([0.5, 0.2, 0.6, -0.8, 0.4, 0.7, -1.0])

    def controller(t, q, qd, _reference):      # computed-torque PD
        inertia, coriolis, gravity, _ = model.dynamics_terms(q, qd)
        return inertia @ (kp * (target - q) - kd * qd) + coriolis + gravity

    q0 = np.array([0.0, 0.1, 0.3, -0.2, 0.0, 0.2, 0.0])
    qd0 = np.array([0.5, 0.0, -0.5, 0.5, 1.0, -1.0, 2.0])
    hold = ConstantReference(0.0, n_joints=model.n_joints)
    model_q, _ = _closed_loop(ModelEngine(model, 1), controller, hold, q0, qd0, 2000)
    engine = _mujoco(description, damping=0.0, friction=0.0, locked_positions=fingers)
    mujoco_q, _ = _closed_loop(engine, controller, hold, q0, qd0, 2000)
    assert np.abs(mujoco_q - model_q).max() < 1e-6
    assert np.abs(model_q[-1] - target).max() < 0.05         # it did move to the target


class _WithJointEffects(ArmDynamics):
    """The closed form plus viscous damping b q' and armature a on D's diagonal (the test's)."""

    n_joints = 4
    joint_names = ArmModel.joint_names

    def __init__(self, damping, armature):
        self.base, self.b, self.a = FLMA, np.asarray(damping), np.asarray(armature)

    def dynamics_terms(self, q, qd):
        d, c, g, f = self.base.dynamics_terms(q, qd)
        return DynamicsTerms(d + np.diag(self.a), c + self.b * qd, g, f)

    def inertia(self, q):
        return self.base.inertia(q) + np.diag(self.a)

    def gravity(self, q):
        return self.base.gravity(q)

    def forward_dynamics(self, q, qd, tau):
        d, c, g, _ = self.dynamics_terms(q, qd)
        return np.linalg.solve(d, tau - c - g)

    def inverse_dynamics(self, q, qd, qdd):
        d, c, g, _ = self.dynamics_terms(q, qd)
        return d @ qdd + c + g

    def scaled(self, fraction):
        raise NotImplementedError


def test_mujoco_damping_and_armature_are_the_textbook_terms():
    damping, armature = np.array([0.5, 1.0, 0.2, 0.7]), np.array([0.05, 0.1, 0.02, 0.3])
    reference_model = _WithJointEffects(damping, armature)
    q0, qd0 = initial_state(n_joints=ArmModel.n_joints)
    # open loop (no feedback to hide a difference): the arm falls for 2 s with zero torque

    def controller(t, q, qd, sample):
        return np.zeros(4)
    reference = ConstantReference(0.0, n_joints=4)
    expected, _ = _closed_loop(ModelEngine(reference_model, 1), controller, reference, q0, qd0,
                               2000)
    got, _ = _closed_loop(_mujoco(damping=damping, armature=armature), controller, reference,
                          q0, qd0, 2000)
    assert np.abs(got - expected).max() < 1e-9
    nominal, _ = _closed_loop(_mujoco(), controller, reference, q0, qd0, 2000)
    assert np.abs(got - nominal).max() > 0.1            # the effects change the motion


def test_mujoco_friction_is_coulomb_frictionloss():
    # joint 1 alone (joints 2-4 locked), no gravity: a rotor of inertia D11
    description = ArmDescription.load(joint_names=['joint1'])
    locked = [0.3, -0.5, 0.8]
    inertia = FLMA.inertia(np.concatenate([[0.0], locked]))[0, 0]
    friction = 2.0
    engine = _mujoco(description, gravity=0.0, friction=friction, locked_positions=locked)
    engine.reset([0.0], [0.0])
    for k in range(500):                              # below breakaway: it stays put
        engine.step(k * PERIOD, [0.5 * friction], PERIOD)
    assert abs(engine.state[1][0]) < 1e-3 and abs(engine.state[0][0]) < 1e-3
    engine.reset([0.0], [0.0])
    for k in range(500):                              # above: accelerates by (tau - F) / I
        engine.step(k * PERIOD, [3.0 * friction], PERIOD)
    assert engine.state[1][0] == pytest.approx(2.0 * friction / inertia * 0.5, rel=0.02)


def test_mujoco_uses_the_urdf_dynamics_unless_overridden():
    description = ArmDescription.from_file(ARM7, ARM7_JOINTS)
    urdf = pin.buildModelFromUrdf(str(ARM7))          # an independent parser of <dynamics>
    engine = _mujoco(description)
    np.testing.assert_array_equal(engine.model.dof_damping, urdf.damping[:7])
    np.testing.assert_array_equal(engine.model.dof_frictionloss, urdf.friction[:7])
    np.testing.assert_array_equal(engine.model.dof_armature, 0.0)
    override = _mujoco(description, damping=0.25, friction=[0.1] * 7, armature=0.01)
    np.testing.assert_array_equal(override.model.dof_damping, 0.25)
    np.testing.assert_array_equal(override.model.dof_frictionloss, 0.1)
    np.testing.assert_array_equal(override.model.dof_armature, 0.01)


def test_uncertainty_scales_masses_as_the_closed_form():
    # open loop under a constant torque (free fall alone does not see a common mass scale)
    q0, qd0 = initial_state(n_joints=ArmModel.n_joints)
    torque = np.array([3.0, 20.0, 8.0, 2.0])
    controller, reference = (lambda t, q, qd, sample: torque), ConstantReference(0.0, n_joints=4)
    expected, _ = _closed_loop(ModelEngine(FLMA.scaled(0.2), 1), controller, reference, q0, qd0,
                               1000)
    got, _ = _closed_loop(_mujoco(uncertainty=0.2), controller, reference, q0, qd0, 1000)
    assert np.abs(got - expected).max() < 1e-9
    nominal, _ = _closed_loop(_mujoco(), controller, reference, q0, qd0, 1000)
    assert np.abs(got - nominal).max() > 1e-2


def test_effort_limit_caps_the_applied_torque():
    description = ArmDescription.from_file(ARM7, ARM7_JOINTS)
    urdf_caps = pin.buildModelFromUrdf(str(ARM7)).effortLimit[:7]
    np.testing.assert_array_equal(effort_limits(7, None, description.effort_limits()),
                                  urdf_caps)
    np.testing.assert_array_equal(effort_limits(7, 0.0, description.effort_limits()),
                                  urdf_caps)
    np.testing.assert_array_equal(effort_limits(7, 50.0, description.effort_limits()), 50.0)
    mixed = effort_limits(7, [0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 1.0], description.effort_limits())
    np.testing.assert_array_equal(mixed, [200.0, 400.0, 5.0, 80.0, 30.0, 20.0, 1.0])
    assert np.isinf(effort_limits(4)).all() and np.isinf(effort_limits(4, 0.0)).all()
    with pytest.raises(ValueError, match='effort_limit must be >= 0'):
        effort_limits(4, -1.0)
    engine = _mujoco(description, effort_limit=urdf_caps)
    engine.reset(np.full(7, 0.1), np.zeros(7))
    tau = np.array([500.0, -500.0, 10.0, -100.0, 40.0, 0.0, -11.0])
    step = engine.step(0.0, tau, PERIOD)
    np.testing.assert_array_equal(step.effort, [200.0, -400.0, 10.0, -80.0, 30.0, 0.0, -10.0])
    np.testing.assert_array_equal(engine.data.qfrc_applied, step.effort)
    model_engine = ModelEngine(FLMA, 1, effort_limit=100.0)
    model_engine.reset(np.ones(4), np.zeros(4))
    np.testing.assert_array_equal(model_engine.step(0.0, [150.0, -150.0, 5.0, 0.0],
                                                    PERIOD).effort, [100.0, -100.0, 5.0, 0.0])


def test_position_limits_only_when_asked():
    description = ArmDescription.from_file(ARM7, ARM7_JOINTS)   # joint2 lifts 0 .. 0.4 m
    lift = np.zeros(7)
    lift[1] = 400.0
    for limits, expected in ((True, lambda z: z < 0.41), (False, lambda z: z > 0.5)):
        engine = _mujoco(description, gravity=0.0, joint_limits=limits, damping=0.0,
                         friction=0.0)
        engine.reset(np.zeros(7), np.zeros(7))
        for k in range(500):
            engine.step(k * PERIOD, lift, PERIOD)
        assert expected(engine.state[0][1])


def test_implicitfast_and_substeps():
    q0, qd0 = initial_state(n_joints=ArmModel.n_joints)
    controller, reference = _fig2_controller(), ConstantReference(math.pi / 6, n_joints=4)
    rk4, _ = _closed_loop(_mujoco(substeps=4), controller, reference, q0, qd0, 1000)
    model, _ = _closed_loop(ModelEngine(FLMA, 4), controller, reference, q0, qd0, 1000)
    assert np.abs(rk4 - model).max() < 1e-12
    engine = _mujoco(integrator='implicitfast', substeps=4)
    assert engine.model.opt.timestep == pytest.approx(PERIOD / 4)
    implicit, _ = _closed_loop(engine, controller, reference, q0, qd0, 1000)
    # first order: close to RK4, but not equal
    assert 1e-9 < np.abs(implicit - rk4).max() < 1e-2


@pytest.mark.parametrize('options, message', [
    ({'integrator': 'euler'}, "unknown mujoco integrator 'euler'"),
    ({'substeps': 0}, 'substeps must be a whole number'),
    ({'damping': [0.1, 0.2]}, r'mujoco.damping must be a number or a list of 4 numbers'),
    ({'friction': -1.0}, r'mujoco.friction must be >= 0'),
    ({'armature': math.nan}, 'mujoco.armature must be finite'),
    ({'effort_limit': 0.0}, 'effort_limit must be positive'),
    ({'joint_limits': 'yes'}, 'joint_limits must be true or false'),
    ({'period': 0.0}, 'period must be a positive number'),
    ({'uncertainty': -1.0}, 'uncertainty must be a number > -1'),
])
def test_bad_mujoco_settings_are_named(options, message):
    with pytest.raises(ValueError, match=message):
        _mujoco(**options)


def test_bad_steps_are_named():
    engine = _mujoco()
    with pytest.raises(ValueError, match='tau must have 4 entries'):
        engine.step(0.0, np.zeros(3), PERIOD)
    with pytest.raises(ValueError, match='tau must be finite'):
        engine.step(0.0, [0.0, math.nan, 0.0, 0.0], PERIOD)
    with pytest.raises(ValueError, match='q must have 4 entries'):
        ModelEngine(FLMA, 1).reset(np.zeros(5), np.zeros(4))


def test_an_inertia_mujoco_refuses_is_one_line():
    text = (share_directory() / 'urdf' / 'flma.urdf').read_text().replace(
        'ixx="1.0" ixy="0" ixz="0" iyy="1.0"', 'ixx="0.1" ixy="0" ixz="0" iyy="0.1"', 1)
    with pytest.raises(ValueError, match='MuJoCo cannot load robot_description: .*A \\+ B >= C'
                       ) as info:
        _mujoco(ArmDescription(text))
    assert '\n' not in str(info.value)


def test_mujoco_missing_is_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, 'mujoco', None)
    with pytest.raises(ValueError, match='engine mujoco needs the mujoco package: pip install '
                                         'mujoco'):
        _mujoco()
