"""Launch the closed loop: plant, controller, monitor and robot_state_publisher, on one URDF."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    """Return the four nodes, every one given the same robot_description."""
    share = get_package_share_directory('flma_ros')
    urdf = LaunchConfiguration('urdf_path').perform(context) or \
        os.path.join(share, 'urdf', 'flma.urdf')
    with open(urdf) as handle:
        robot_description = handle.read()
    params_file = LaunchConfiguration('params_file')
    # the packaged FLMA keeps its closed form: its URDF is passed to robot_state_publisher only
    arm = {} if not LaunchConfiguration('urdf_path').perform(context) \
        else {'robot_description': robot_description}
    return [
        Node(package='flma_ros', executable='plant', name='plant', output='screen',
             parameters=[params_file, arm, {'mode': LaunchConfiguration('mode'),
                                            'engine': LaunchConfiguration('engine')}]),
        Node(package='flma_ros', executable='controller', name='controller', output='screen',
             parameters=[params_file, arm]),
        Node(package='flma_ros', executable='monitor', name='monitor', output='screen',
             parameters=[params_file, arm, {'bag_path': LaunchConfiguration('bag_path')}]),
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             name='robot_state_publisher', output='screen',
             parameters=[{'robot_description': robot_description}]),
    ]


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
        DeclareLaunchArgument('mode', default_value='realtime',
                              description='plant mode: realtime or lockstep'),
        DeclareLaunchArgument('engine', default_value='model',
                              description='plant engine: model or mujoco'),
        DeclareLaunchArgument('bag_path', default_value='',
                              description='bag folder (default runs/<UTC time>/bag)'),
        OpaqueFunction(function=_nodes),
    ])
