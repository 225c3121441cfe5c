"""
ROS 2 nodes: thin rclpy wrappers over the core.

``plant`` integrates the arm and publishes /joint_states and /clock;
``controller`` answers each state with an effort command; ``monitor``
computes tracking errors and attractor membership and records a bag;
``bringup`` runs all three in one process.
"""
