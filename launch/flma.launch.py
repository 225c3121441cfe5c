"""
Launch the loop on one URDF: control_node (or plant, controller), monitor, robot_state_publisher.

``loop:=single`` (the default) runs control_node, the plant and the
controller in one cycle; ``loop:=distributed`` runs them as the plant and
the controller nodes, over DDS; ``start_state:=unconfigured`` starts that
controller as a managed node waiting for ``ros2 lifecycle set /controller
configure`` and ``activate``. ``rsp:=false`` leaves robot_state_publisher
out. The node that publishes the states starts once its readers are there
(the monitor, the controller, robot_state_publisher). When any node ends
(a finished ``duration``, a failure, a bad parameter), the launch shuts
down: no node is left running alone.
"""

import os

from ament_index_python.packages import (get_package_prefix, get_package_share_directory,
                                         PackageNotFoundError)
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _node(executable, parameters, package='flma_ros'):
    """Return a node whose end ends the launch."""
    return Node(package=package, executable=executable, name=executable, output='screen',
                parameters=parameters,
                on_exit=[Shutdown(reason=f'{executable} ended')])


def _nodes(context):
    """Return the nodes, every one given the same robot_description."""
    share = get_package_share_directory('flma_ros')
    urdf = LaunchConfiguration('urdf_path').perform(context) or \
        os.path.join(share, 'urdf', 'flma.urdf')
    with open(urdf) as handle:
        robot_description = handle.read()
    params_file = LaunchConfiguration('params_file')
    # the packaged FLMA keeps its closed form: its URDF is passed to robot_state_publisher only
    arm = {} if not LaunchConfiguration('urdf_path').perform(context) \
        else {'robot_description': robot_description}
    rsp = LaunchConfiguration('rsp').perform(context) == 'true'
    plant = {'mode': LaunchConfiguration('mode'), 'engine': LaunchConfiguration('engine')}
    if LaunchConfiguration('loop').perform(context) == 'single':
        # it starts once the monitor (and robot_state_publisher) read its states
        loop = [_node('control_node', [params_file, arm,
                                       {**plant, 'wait_for_subscribers': 1 + rsp}])]
    else:                                       # and the controller
        loop = [_node('plant', [params_file, arm, {**plant, 'wait_for_subscribers': 2 + rsp}]),
                _node('controller', [params_file, arm,
                                     {'start_state': LaunchConfiguration('start_state')}])]
    nodes = loop + [_node('monitor', [params_file, arm,
                                      {'bag_path': LaunchConfiguration('bag_path')}])]
    if rsp:
        # before any node starts: a launch that fails on a missing package leaves running
        # the nodes it had started
        try:
            get_package_prefix('robot_state_publisher')
        except PackageNotFoundError:
            raise RuntimeError('robot_state_publisher is not installed (apt install '
                               'ros-jazzy-robot-state-publisher), or launch with rsp:=false'
                               ) from None
        nodes.append(_node('robot_state_publisher',
                           [{'robot_description': robot_description}],
                           package='robot_state_publisher'))
    return nodes


def generate_launch_description():
    """Return the launch description; ``params_file`` defaults to config/flma.yaml."""
    share = get_package_share_directory('flma_ros')
    return LaunchDescription([
        DeclareLaunchArgument('params_file',
                              default_value=os.path.join(share, 'config', 'flma.yaml'),
                              description='flma_ros parameter file'),
        DeclareLaunchArgument('urdf_path', default_value='',
                              description='URDF of the arm (empty: the packaged FLMA and its '
                                          'closed-form model)'),
        DeclareLaunchArgument('loop', default_value='single', choices=['single', 'distributed'],
                              description='single: control_node (plant and controller in one '
                                          'cycle); distributed: the plant and controller nodes'),
        DeclareLaunchArgument('start_state', default_value='active',
                              choices=['active', 'unconfigured'],
                              description='the controller of loop:=distributed: active, or a '
                                          'managed node waiting for configure and activate'),
        DeclareLaunchArgument('rsp', default_value='true', choices=['true', 'false'],
                              description='run robot_state_publisher'),
        DeclareLaunchArgument('mode', default_value='realtime', choices=['realtime', 'lockstep'],
                              description='realtime or lockstep'),
        DeclareLaunchArgument('engine', default_value='model', choices=['model', 'mujoco'],
                              description='plant engine: model or mujoco'),
        DeclareLaunchArgument('bag_path', default_value='runs/{utc}/bag',
                              description='bag folder ({utc}: the start time; empty: record '
                                          'nothing)'),
        OpaqueFunction(function=_nodes),
    ])
