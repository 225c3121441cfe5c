"""Launch the FLMA closed loop: plant, controller, monitor and robot_state_publisher (for RViz)."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Return the launch description; ``params_file`` defaults to config/flma.yaml."""
    share = get_package_share_directory('flma_ros')
    params_file = LaunchConfiguration('params_file')
    with open(os.path.join(share, 'urdf', 'flma.urdf')) as urdf:
        robot_description = urdf.read()
    return LaunchDescription([
        DeclareLaunchArgument('params_file',
                              default_value=os.path.join(share, 'config', 'flma.yaml'),
                              description='flma_ros parameter file'),
        DeclareLaunchArgument('mode', default_value='realtime',
                              description='plant mode: realtime or lockstep'),
        DeclareLaunchArgument('bag_path', default_value='',
                              description='bag folder (default runs/<UTC time>/bag)'),
        Node(package='flma_ros', executable='plant', name='plant', output='screen',
             parameters=[params_file, {'mode': LaunchConfiguration('mode')}]),
        Node(package='flma_ros', executable='controller', name='controller', output='screen',
             parameters=[params_file]),
        Node(package='flma_ros', executable='monitor', name='monitor', output='screen',
             parameters=[params_file, {'bag_path': LaunchConfiguration('bag_path')}]),
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             name='robot_state_publisher', output='screen',
             parameters=[{'robot_description': robot_description}]),
    ])
