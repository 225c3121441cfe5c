"""Print 'heard' once the plant's /diagnostics show a monitor's progress, else 'not heard'."""

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import rclpy


def main() -> int:
    """Watch /diagnostics for 60 s at most; run in a network namespace by test_network."""
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('plant_watch')
    heard = []

    def on_diagnostics(msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            progress = values.get('monitor_progress', 'None')
            if status.name == 'flma_ros/plant' and progress != 'None':
                heard.append(progress)

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 100)
    end = time.monotonic() + 60.0
    try:
        while not heard and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
        print('heard' if heard else 'not heard', flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
