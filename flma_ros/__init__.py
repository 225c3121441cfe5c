"""
flma_ros: robust feedback-linearization tracking control of a four-link arm.

The core (``model``, ``config`` and, later, ``control``, ``simulation``,
``theory``, ``metrics``) imports no rclpy; the ROS nodes wrap it.
"""

__version__ = '0.1.0'
