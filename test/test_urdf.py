"""The URDF description: the packaged arms, per-joint data, locked joints, bad input."""

import re
import xml.etree.ElementTree as ET

from flma_ros.arm.flma import ArmModel
from flma_ros.arm.urdf import (ArmDescription, DuplicateNameError, FloatingBaseError,
                               JointNameError, MissingInertialError, NoMovableJointError,
                               NotATreeError, UnsupportedJointError, URDFError, URDFParseError)
from flma_ros.params.files import share_directory
import mujoco
import numpy as np
import pinocchio as pin
import pytest

FLMA = share_directory() / 'urdf' / 'flma.urdf'
ARM7 = share_directory() / 'urdf' / 'arm7.urdf'
ARM7_JOINTS = [f'joint{i}' for i in range(1, 8)]


def test_the_packaged_flma_is_the_default():
    description = ArmDescription.load()
    assert description.name == 'flma'
    assert description.joint_names == ArmModel.joint_names
    assert description.locked_joint_names == ()
    assert description.joint_types() == ('revolute',) * 4
    assert ArmDescription.load(urdf_path=str(FLMA)).joint_names == description.joint_names
    assert ArmDescription.load(robot_description=FLMA.read_text()).source == 'robot_description'


def test_arm7_tree_order_and_data_agree_with_pinocchio_and_mujoco():
    # Two independent URDF parsers: Pinocchio's (urdfdom) and MuJoCo's.
    description = ArmDescription.from_file(ARM7)
    model = pin.buildModelFromUrdf(str(ARM7))
    assert list(description.movable_joint_names) == list(model.names)[1:]
    assert description.joint_types() == ('continuous', 'prismatic', 'revolute', 'revolute',
                                         'revolute', 'revolute', 'continuous', 'prismatic',
                                         'prismatic')
    np.testing.assert_array_equal(description.effort_limits(), model.effortLimit)
    np.testing.assert_array_equal(description.velocity_limits(), model.velocityLimit)
    np.testing.assert_array_equal(description.damping(), model.damping)
    np.testing.assert_array_equal(description.friction(), model.friction)
    lower, upper = description.position_limits()
    bounded = [i for i, kind in enumerate(description.joint_types()) if kind != 'continuous']
    q_index = [model.joints[model.getJointId(description.joint_names[i])].idx_q
               for i in bounded]
    np.testing.assert_array_equal(lower[bounded], model.lowerPositionLimit[q_index])
    np.testing.assert_array_equal(upper[bounded], model.upperPositionLimit[q_index])
    assert np.isinf(lower[[0, 6]]).all() and np.isinf(upper[[0, 6]]).all()
    m = mujoco.MjModel.from_xml_path(str(ARM7))
    np.testing.assert_array_equal(description.damping(), m.dof_damping)
    np.testing.assert_array_equal(description.friction(), m.dof_frictionloss)


def test_controlled_joints_in_the_given_order_the_rest_locked():
    description = ArmDescription.from_file(ARM7, list(reversed(ARM7_JOINTS)))
    assert description.joint_names == tuple(reversed(ARM7_JOINTS))
    assert description.locked_joint_names == ('finger_left_joint', 'finger_right_joint')
    assert description.n_joints == 7
    np.testing.assert_array_equal(description.effort_limits(),
                                  [10, 20, 30, 80, 150, 400, 200])
    np.testing.assert_array_equal(description.lock_positions({'finger_right_joint': 0.01}),
                                  [0.0, 0.01])
    assert description.joint('hand_joint').joint_type == 'fixed'
    assert not description.joint('hand_joint').movable


def test_locked_joints_fixed_at_their_positions_place_the_links_as_the_full_model():
    description = ArmDescription.from_file(ARM7, ARM7_JOINTS)
    full = pin.buildModelFromUrdf(str(ARM7))
    rng = np.random.default_rng(4)
    for _ in range(20):
        arm = rng.uniform(-2.0, 2.0, 7)
        fingers = rng.uniform(0.0, 0.04, 2)
        fixed = pin.buildModelFromXML(description.to_xml(fingers))
        assert fixed.nv == 7
        q_fixed = np.concatenate([[np.cos(arm[0]), np.sin(arm[0])], arm[1:6],
                                  [np.cos(arm[6]), np.sin(arm[6])]])
        q_full = np.concatenate([q_fixed, fingers])
        data_full, data_fixed = full.createData(), fixed.createData()
        pin.framesForwardKinematics(full, data_full, q_full)
        pin.framesForwardKinematics(fixed, data_fixed, q_fixed)
        for link in ('finger_left', 'finger_right', 'tool0', 'link7'):
            expected = data_full.oMf[full.getFrameId(link)]
            got = data_fixed.oMf[fixed.getFrameId(link)]
            np.testing.assert_allclose(got.translation, expected.translation, atol=1e-12)
            np.testing.assert_allclose(got.rotation, expected.rotation, atol=1e-12)


def test_locking_a_revolute_joint_turns_the_links_after_it():
    # FLMA with joints 2-4 locked: the URDF with them fixed is the arm at that pose.
    description = ArmDescription.load(joint_names=['joint1'])
    locked = np.array([0.3, -0.7, 1.1])
    fixed = pin.buildModelFromXML(description.to_xml(locked))
    data = fixed.createData()
    pin.framesForwardKinematics(fixed, data, np.array([0.4]))
    com = ArmModel.paper().com_positions(np.concatenate([[0.4], locked]))
    for i, link in enumerate(('link2', 'link3', 'link4')):
        # the URDF puts each centre of mass 0.25 m along its link's x axis
        centre = data.oMf[fixed.getFrameId(link)].act(np.array([0.25, 0.0, 0.0]))
        np.testing.assert_allclose(centre, com[i + 1], atol=1e-12)


def test_geometry_can_be_dropped():
    xml = ArmDescription.from_file(ARM7).to_xml(geometry=False)
    assert '<visual' not in xml and '<collision' not in xml
    assert ArmDescription(xml).movable_joint_names == ArmDescription.from_file(
        ARM7).movable_joint_names


def _flma_with(old: str, new: str, count: int = 1) -> str:
    text = FLMA.read_text()
    assert old in text
    return text.replace(old, new, count)


JOINT2 = '<joint name="joint2" type="revolute">'


@pytest.mark.parametrize('text, error, message', [
    ('<robot name="x"><link name="a"></robot>', URDFParseError, 'is not valid XML: mismatched'),
    ('<sdf/>', URDFParseError, 'root element is <sdf>, not <robot>'),
    ('   ', URDFParseError, 'the URDF is empty'),
    ('<robot name="x"><link name="a"/></robot>', NoMovableJointError, 'no movable joint'),
    (_flma_with('type="revolute"', 'type="floating"'), FloatingBaseError,
     "joint 'joint1' is floating: only fixed-base arms"),
    (_flma_with(JOINT2, '<joint name="joint2" type="planar">'), FloatingBaseError,
     "joint 'joint2' is planar"),
    (_flma_with(JOINT2, '<joint name="joint2" type="spherical">'), UnsupportedJointError,
     "joint 'joint2' has type 'spherical'"),
    (re.sub(r'(<link name="link2">\s*)<inertial>.*?</inertial>', r'\1', FLMA.read_text(),
            flags=re.DOTALL), MissingInertialError,
     r"link 'link2' \(moved by joint 'joint2'\) has no <inertial>"),
    (_flma_with('<mass value="1.0"/>', '<mass value="0.0"/>'), MissingInertialError,
     r"link 'link1' \(moved by joint 'joint1'\) has no <inertial> with a positive mass"),
    (_flma_with(JOINT2, '<joint name="joint1" type="revolute">'), DuplicateNameError,
     "two joints are named 'joint1'"),
    (_flma_with('<link name="link2">', '<link name="link1">'), DuplicateNameError,
     "two links are named 'link1'"),
    (_flma_with('<child link="link2"/>', '<child link="link3"/>'), NotATreeError,
     "link 'link3' is the child of joints"),
    (_flma_with('<parent link="link1"/>', '<parent link="nowhere"/>'), NotATreeError,
     "refers to link 'nowhere', which is not defined"),
    (_flma_with('<link name="tool0"/>', '<link name="tool0"/><link name="stray"/>'),
     NotATreeError, 'exactly one root link, found 2: base_link, stray'),
    (_flma_with('<axis xyz="0 -1 0"/>', '<axis xyz="0 one 0"/>'), URDFParseError,
     'xyz="0 one 0" is not 3 number'),
    (_flma_with('<axis xyz="0 -1 0"/>', '<axis xyz="0 0 0"/>'), UnsupportedJointError,
     'zero axis'),
])
def test_bad_urdf_is_one_line_naming_the_problem(text, error, message):
    with pytest.raises(error, match=message) as info:
        ArmDescription(text)
    assert isinstance(info.value, URDFError) and isinstance(info.value, ValueError)
    assert '\n' not in str(info.value)


def test_a_moving_link_may_take_its_mass_from_a_link_fixed_to_it():
    text = _flma_with('<link name="link4">',
                      '<link name="link4"/><joint name="link4_mass" type="fixed">'
                      '<parent link="link4"/><child link="link4_body"/></joint>'
                      '<link name="link4_body">')
    assert ArmDescription(text).joint_names == ArmModel.joint_names


def test_a_mimic_joint_follows_its_leader_and_is_never_controlled():
    text = ARM7.read_text().replace(
        '<joint name="finger_right_joint" type="prismatic">',
        '<joint name="finger_right_joint" type="prismatic">'
        '<mimic joint="finger_left_joint" multiplier="0.5" offset="0.01"/>')
    assert mujoco.MjModel.from_xml_string(text).neq == 1     # MuJoCo couples the fingers
    default = ArmDescription(text)                            # the default leaves it out
    assert default.joint_names == tuple(ARM7_JOINTS) + ('finger_left_joint',)
    assert default.mimic_joint_names == ('finger_right_joint',)
    assert default.locked_joint_names == ()
    info = default.joint('finger_right_joint')
    assert (info.mimic, info.mimic_multiplier, info.mimic_offset) == \
        ('finger_left_joint', 0.5, 0.01)
    with pytest.raises(UnsupportedJointError, match="joint 'finger_right_joint' mimics "
                                                    "'finger_left_joint'.*cannot be controlled"):
        ArmDescription(text, ARM7_JOINTS + ['finger_right_joint'])
    locked = ArmDescription(text, ARM7_JOINTS)                # leader locked: the mimic with it
    assert locked.locked_joint_names == ('finger_left_joint',)
    fixed = locked.to_xml([0.02])
    assert mujoco.MjModel.from_xml_string(fixed).neq == 0
    right = [j for j in ET.fromstring(fixed).iter('joint')
             if j.get('name') == 'finger_right_joint'][0]
    assert right.get('type') == 'fixed'
    origin = np.array(right.find('origin').get('xyz').split(), dtype=float)
    plain = ArmDescription(ARM7.read_text(), ARM7_JOINTS)     # the same finger locked by hand
    reference = [j for j in ET.fromstring(plain.to_xml([0.0, 0.5 * 0.02 + 0.01])).iter('joint')
                 if j.get('name') == 'finger_right_joint'][0]
    np.testing.assert_allclose(origin, np.array(reference.find('origin').get('xyz').split(),
                                                dtype=float), atol=1e-15)


def test_a_mimic_of_a_joint_that_is_not_movable_is_refused():
    text = ARM7.read_text().replace(
        '<joint name="finger_right_joint" type="prismatic">',
        '<joint name="finger_right_joint" type="prismatic"><mimic joint="hand_joint"/>')
    with pytest.raises(UnsupportedJointError, match="mimics 'hand_joint', which is not a "
                                                    'movable joint'):
        ArmDescription(text)


def test_revolute_without_limit_is_refused():
    text = re.sub(r'<limit [^>]*/>', '', FLMA.read_text(), count=1)
    with pytest.raises(UnsupportedJointError, match="joint 'joint1' is revolute without <limit>"):
        ArmDescription(text)


@pytest.mark.parametrize('names, error, message', [
    (['joint1', 'elbow', 'wrist'], JointNameError, r'joint_names elbow, wrist not in .*flma'),
    (['joint1', 'joint1'], DuplicateNameError, 'joint_names repeats joint1'),
    (['tool0_joint'], JointNameError, 'tool0_joint: fixed joints cannot be controlled'),
    ('joint1', JointNameError, 'must be a list of names'),
])
def test_bad_joint_names_are_named(names, error, message):
    with pytest.raises(error, match=message):
        ArmDescription.load(joint_names=names)


def test_bad_sources_are_named(tmp_path):
    # robot_description wins over urdf_path (a launch file passes it to every node)
    both = ArmDescription.load(robot_description=ARM7.read_text(), urdf_path=str(FLMA))
    assert both.name == 'arm7' and both.source == 'robot_description'
    with pytest.raises(URDFError, match='cannot read urdf_path'):
        ArmDescription.load(urdf_path=str(tmp_path / 'missing.urdf'))
    with pytest.raises(ValueError, match='locked positions must have 2 entries'):
        ArmDescription.from_file(ARM7, ARM7_JOINTS).lock_positions([0.0])
    with pytest.raises(JointNameError, match='not locked joints'):
        ArmDescription.from_file(ARM7, ARM7_JOINTS).lock_positions({'joint1': 0.0})


def _loop(effort_limit=(0.0,), unlimited=False):
    from flma_ros.params import LoopSettings
    return LoopSettings.default().replace(effort_limit=tuple(effort_limit),
                                          unlimited_effort=unlimited)


def test_the_flma_has_a_finite_effort_limit_above_the_papers_peak():
    from flma_ros.sim.engine import loop_effort_limits
    caps = loop_effort_limits(ArmDescription.load(), _loop())
    # above the largest torque of the paper's scenarios: Fig. 2 in continuous time asks
    # 30153 N m (docs/results/results.json), sampled at 1 kHz 5986 N m
    assert caps.tolist() == [50000.0] * 4 and caps.min() > 30153.0


def test_a_joint_without_an_effort_limit_is_refused_unless_the_user_says():
    from flma_ros.sim.engine import loop_effort_limits
    text = FLMA.read_text().replace('effort="50000"', 'effort="0"', 2)  # joint1, joint2
    description = ArmDescription(text, source='arm.urdf')
    with pytest.raises(ValueError) as raised:
        loop_effort_limits(description, _loop())
    message = str(raised.value)
    assert message == ('joints joint1, joint2 of arm.urdf have no effort limit (<limit effort> '
                       'absent or 0): give effort_limit for them [N m], or set '
                       'unlimited_effort: true')
    # a limit for those joints, or the word that they have none
    assert loop_effort_limits(description, _loop([10.0, 20.0, 0.0, 0.0])).tolist() == \
        [10.0, 20.0, 50000.0, 50000.0]
    assert loop_effort_limits(description, _loop(unlimited=True)).tolist() == \
        [np.inf, np.inf, 50000.0, 50000.0]
