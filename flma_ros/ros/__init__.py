"""
The ROS 2 layer: thin rclpy nodes over the core.

``node``: the base node that takes its parameters from ``flma_ros.params``;
``runtime``: the ``main`` every node executable shares (init, spin, wind
down); ``qos``: the loop's QoS profiles; ``messages``: conversions between
messages and arrays; ``diagnostics``: /diagnostics statuses; ``scheduling``:
SCHED_FIFO, affinity and the collector; ``topics``: names and types (no
rclpy, shared with the bag readers); ``nodes``: the executables.
"""
