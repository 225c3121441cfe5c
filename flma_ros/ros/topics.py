"""
Topic names and message types of the flma_ros loop (no rclpy: nodes and bag readers share them).

The loop follows ros2_control's conventions: the arm's state on
/joint_states, effort commands as a JointGroupEffortController takes them.
"""

JOINT_STATES = '/joint_states'
COMMANDS = '/effort_controller/commands'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
REFERENCE = '/flma/reference'
TRACKING_ERROR = '/flma/tracking_error'
#: the same errors per joint by name: std_msgs/Float64MultiArray of 2 x n_joints, row-major;
#: dim[0] is the quantities (label JOINT_ERROR_QUANTITIES joined by commas), dim[1] the joints
#: (label: their names joined by commas). Until 2026-12-18 a sensor_msgs/JointState
#: (position = sigma - y, velocity = theta - y), which JointState tools took for a robot.
JOINT_TRACKING_ERROR = '/flma/joint_tracking_error'
#: the rows of /flma/joint_tracking_error: sigma - y, theta - y, the joint's share of the norm
JOINT_ERROR_QUANTITIES = ('e', 'eta', 'norm_share')
#: what the controller runs (std_msgs/String, JSON), latched (transient local)
CONTROLLER_SETTINGS = '/flma/controller_settings'
#: what happened to the trajectories the controller received (std_msgs/String, JSON, one
#: event per message: accepted, refused, reached, aborted_path_error, late), latched
TRAJECTORY_STATUS = '/flma/trajectory_status'
#: the controller's trajectory input (trajectory_msgs/JointTrajectory), in its namespace
JOINT_TRAJECTORY = '~/joint_trajectory'
#: the stamp of the newest state the monitor has received (std_msgs/Header), every
#: PROGRESS_EVERY states: a lockstep plant holds its states while the monitor falls behind
MONITOR_PROGRESS = '/flma/monitor_progress'
PROGRESS_EVERY = 10

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
FLOAT64_ARRAY_TYPE = 'std_msgs/msg/Float64MultiArray'
STRING_TYPE = 'std_msgs/msg/String'
DIAGNOSTIC_ARRAY_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'

#: topic -> ROS 2 message type name, as a bag records them
TYPES = {
    JOINT_STATES: JOINT_STATE_TYPE,
    COMMANDS: FLOAT64_ARRAY_TYPE,
    CLOCK: CLOCK_TYPE,
    DIAGNOSTICS: DIAGNOSTIC_ARRAY_TYPE,
    REFERENCE: JOINT_STATE_TYPE,
    TRACKING_ERROR: FLOAT64_ARRAY_TYPE,
    JOINT_TRACKING_ERROR: FLOAT64_ARRAY_TYPE,
    CONTROLLER_SETTINGS: STRING_TYPE,
    TRAJECTORY_STATUS: STRING_TYPE,
}
