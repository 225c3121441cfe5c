"""A bare reliable reader of /joint_states, run as its own process by the fault tests."""

import sys

import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState


def main() -> int:
    """Subscribe until killed; KEEP_ALL makes it the hardest kind of reader to leave behind."""
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('third_reader')
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    count = [0]
    node.create_subscription(JointState, '/joint_states', lambda _: count.__setitem__(
        0, count[0] + 1), qos)
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        print(count[0], flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
