"""The nodes on any URDF arm and on either plant engine, over real DDS (issue 12)."""

import json
from pathlib import Path

from flma_ros.params.files import share_directory
from helpers import offline_fig2, read_bag, stamp
import numpy as np
import pytest

URDF = share_directory() / 'urdf'
ARM7_JOINTS = '[joint1,joint2,joint3,joint4,joint5,joint6,joint7]'


def _bringup(processes, bag, *parameters, timeout=180):
    proc = processes.start('bringup', f'bag_path:={bag}', 'mode:=lockstep', *parameters)
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return json.loads(out[out.index('{'):])


def _states(bag):
    messages, custom = read_bag(bag)
    return [m for _, m in messages['/joint_states']], json.loads(custom['flma_ros'])


@pytest.mark.parametrize('parameters, tolerance', [
    ((f'urdf_path:={URDF / "flma.urdf"}',), 1e-9),       # Pinocchio on the FLMA's URDF
    (('engine:=mujoco',), 1e-6),                          # MuJoCo, RK4, no extra effects
    ((f'urdf_path:={URDF / "flma.urdf"}', 'engine:=mujoco'), 1e-6),
])
def test_the_flma_from_its_urdf_or_on_mujoco_equals_the_closed_form(processes, tmp_path,
                                                                    parameters, tolerance):
    bag = tmp_path / 'bag'
    summary = _bringup(processes, bag, 'duration:=1.0', *parameters)
    assert summary['messages']['/joint_states'] == 1001
    states, meta = _states(bag)
    offline = offline_fig2(1.0)
    np.testing.assert_allclose([m.position for m in states], offline.q, rtol=0, atol=tolerance)
    np.testing.assert_allclose([m.velocity for m in states], offline.qd, rtol=0, atol=tolerance)
    assert meta['joint_names'] == ['joint1', 'joint2', 'joint3', 'joint4']


def test_a_seven_joint_arm_with_a_gripper_tracks_a_sinusoid_on_mujoco(processes, tmp_path):
    bag = tmp_path / 'bag'
    summary = _bringup(processes, bag, f'urdf_path:={URDF / "arm7.urdf"}',
                       f'joint_names:={ARM7_JOINTS}', 'engine:=mujoco', 'duration:=3.0',
                       'controller.target:=position', 'controller.reference.type:=sinusoid',
                       'controller.reference.amplitude:=[0.15]',
                       'controller.reference.offset:=[0.2]', 'initial_position:=[0.0]')
    assert summary['messages']['/joint_states'] == 3001
    messages, custom = read_bag(bag)
    states = [m for _, m in messages['/joint_states']]
    # the plant publishes the fingers too (locked, at 0), so robot_state_publisher can draw them
    assert list(states[0].name) == [f'joint{i}' for i in range(1, 8)] + \
        ['finger_left_joint', 'finger_right_joint']
    assert np.array_equal(np.array([m.position[7:] for m in states]), np.zeros((3001, 2)))
    commands = [m for _, m in messages['/effort_controller/commands']]
    assert {len(c.data) for c in commands} == {7}
    # theta follows y = 0.2 + 0.15 sin t on every joint (inside joint2's 0-0.4 m: a reference
    # outside a joint's range is refused); the error decays from 0.2 rad
    t = np.array([stamp(m) for m in states]) * 1e-9
    y = 0.2 + 0.15 * np.sin(t)
    error = np.abs(np.array([m.position[:7] for m in states]) - y[:, None])
    assert error[0].max() == pytest.approx(0.2)
    assert error[-1].max() < 0.1 and np.median(error[-1]) < 0.02
    meta = json.loads(custom['flma_ros'])
    assert meta['joint_names'] == [f'joint{i}' for i in range(1, 8)] and len(meta['alpha']) == 7


@pytest.mark.parametrize('urdf, message', [
    ('<robot name="x"><link name="a"/>', 'is not valid XML'),
    ('<robot name="x"><link name="a"/></robot>', 'has no movable joint'),
    ('<robot name="x"><link name="w"/><link name="a"><inertial><mass value="1"/>'
     '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
     '<joint name="free" type="floating"><parent link="w"/><child link="a"/></joint></robot>',
     'floating'),
    ('<robot name="x"><link name="w"/><link name="a"/>'
     '<joint name="j" type="revolute"><parent link="w"/><child link="a"/><axis xyz="0 0 1"/>'
     '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>', 'inertial'),
])
def test_a_bad_robot_description_is_one_line_and_exit_2(in_process, urdf, message):
    for exe in ('plant', 'controller', 'monitor'):
        code, _, err = in_process.run(exe, f'robot_description:={urdf}')
        assert code == 2, err
        assert len(err.strip().splitlines()) == 1 and message in err, err


@pytest.mark.parametrize('exe, parameters, message', [
    ('controller', ['joint_names:=[joint1,elbow]'], 'elbow'),
    ('plant', ['initial_position:=[1.0,2.0]'], 'initial_position must be a number or a list of 4'),
    ('plant', [f'urdf_path:={URDF / "arm7.urdf"}', 'initial_position:=[0.0,0.0,0.0,0.0]'],
     'initial_position must be a number or a list of 9'),
    ('controller', [f'urdf_path:={URDF / "arm7.urdf"}', 'controller.alpha:=[50.0,50.0]'],
     'alpha must be a number or a list of 9'),
    ('plant', [f'urdf_path:={URDF / "arm7.urdf"}', f'joint_names:={ARM7_JOINTS}',
               'initial_position:=[0.5]'],
     "initial_position: joint 'joint2' at 0.5 m is outside its range [0, 0.4] m"),
    ('controller', [f'urdf_path:={URDF / "arm7.urdf"}', f'joint_names:={ARM7_JOINTS}',
                    'controller.reference.value:=[0.2,0.2,0.2,3.0,0.2,0.2,0.2]'],
     "controller.reference: joint 'joint4' at 3 rad is outside its range [-2.6, 2.6] rad"),
    ('plant', ['urdf_path:=/nonexistent.urdf'], 'cannot read urdf_path /nonexistent.urdf'),
    ('plant', ['engine:=bullet'], 'engine must be one of model, mujoco'),
    ('plant', ['engine:=mujoco', 'mujoco.integrator:=euler'], 'mujoco.integrator must be one of'),
    ('plant', ['engine:=mujoco', 'arm.masses:=[2.0,1.0,1.0,1.0]'],
     'engine mujoco simulates urdf/flma.urdf, not the arm.* parameters'),
])
def test_bad_arm_parameters_are_one_line_and_exit_2(in_process, exe, parameters, message):
    code, _, err = in_process.run(exe, *parameters)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and message in err, err


def test_engine_mujoco_without_the_package_is_one_line(processes, tmp_path):
    # a mujoco module that cannot be imported, ahead of the real one on the path
    (tmp_path / 'mujoco').mkdir()
    (tmp_path / 'mujoco' / '__init__.py').write_text("raise ImportError('no mujoco here')\n")
    processes.env['PYTHONPATH'] = str(tmp_path)
    proc = processes.start('plant', 'engine:=mujoco')
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert err.strip() == ('plant: engine mujoco needs the mujoco package: pip install mujoco '
                           '(rosdep key python3-mujoco-pip)')
    assert Path(tmp_path / 'mujoco').is_dir()


def test_a_gripper_with_a_mimic_finger_runs_by_default_its_limits_counted(processes, tmp_path):
    from test_arm_effects import GRIPPER
    urdf = tmp_path / 'gripper.urdf'
    urdf.write_text(GRIPPER)
    bag = tmp_path / 'bag'
    summary = _bringup(processes, bag, f'urdf_path:={urdf}', 'engine:=mujoco', 'duration:=0.5',
                       'initial_position:=[0.0,0.01]', 'controller.reference.value:=[0.5,0.03]',
                       'effort_limit:=[0.5,0.0]')
    assert summary['messages']['/joint_states'] == 501
    messages, _ = read_bag(bag)
    states = [m for _, m in messages['/joint_states']]
    assert list(states[0].name) == ['yaw', 'finger']          # the mimic follows, unpublished
    assert {len(m.data) for _, m in messages['/effort_controller/commands']} == {2}
    assert max(abs(m.data[0]) for _, m in messages['/effort_controller/commands']) <= 0.5
    controller = [{kv.key: kv.value for kv in status.values}
                  for _, m in messages['/diagnostics'] for status in m.status
                  if status.name == 'flma_ros/controller']
    assert int(controller[-1]['torque_limited_periods']) > 0        # the 0.5 N m yaw limit
    assert controller[-1]['torque_clipped_periods'] == '0'
    monitor = [{kv.key: kv.value for kv in status.values}
               for _, m in messages['/diagnostics'] for status in m.status
               if status.name == 'flma_ros/monitor']
    assert 'velocity_limit_exceeded' in monitor[-1]
