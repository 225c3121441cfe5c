"""
The control cycle as ros2_control runs it: read, update, write, once per period (no rclpy).

``timing``: absolute ticks that slip instead of catching up, and fixed-memory
histograms of durations. The cycle's other parts (the hardware interface, the
cycle itself, the commands a plant schedules) live beside it.
"""
