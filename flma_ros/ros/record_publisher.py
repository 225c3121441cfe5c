"""
The outputs of ``control_node``'s cycle: a thread that publishes the records of the ring.

It takes each period's record from the ring (``flma_ros.loop.records``, in
the memory it shares with the cycle's process), in order, and publishes
/joint_states (as the plant: the controlled joints, then the locked ones;
effort = the torque applied over the period that ended at the stamp),
/effort_controller/commands (as the controller: the layout's label names
the state answered), /flma/reference (stamped like the state) and, while
someone listens, /clock. It wakes when the cycle puts a
record and publishes every record while it keeps up; when it falls more
than the ring behind, the ring drops the oldest records and counts them,
and the cycle never waits for it (in lockstep the cycle waits for room
instead). Once the cycle has ended it publishes what the ring still holds,
and ends. The garbage collector of this process runs here, between records.
"""

import threading
from typing import Callable, Optional, Sequence

from flma_ros.loop.records import Record, Records
from flma_ros.ros.messages import CommandWriter, JointStateWriter
from flma_ros.ros.qos import CLOCK_QOS, LOOP_QOS
from flma_ros.ros.scheduling import CollectorSchedule
from flma_ros.ros.topics import CLOCK, COMMANDS, JOINT_STATES, REFERENCE
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray


class RecordPublisher:
    """
    Publishes the records of ``records`` from a thread of its own, once ``start``ed.

    Parameters
    ----------
    node : rclpy.node.Node
        The node whose publishers these are.
    records : Records
        The ring the cycle writes.
    wait : callable
        ``wait(timeout)`` returns when the cycle has put records, or after ``timeout`` s.
    ended : callable
        Returns whether the cycle has ended (it puts no more records).
    joint_names, locked_names, locked_positions : sequences
        The controlled joints, and the locked ones with their fixed positions.

    """

    def __init__(self, node, records: Records, wait: Callable[[float], None],
                 ended: Callable[[], bool], joint_names: Sequence[str],
                 locked_names: Sequence[str] = (), locked_positions: Sequence[float] = ()):
        self.records = records
        self._wait, self._ended = wait, ended
        self.state_pub = node.create_publisher(JointState, JOINT_STATES, LOOP_QOS)
        self.command_pub = node.create_publisher(Float64MultiArray, COMMANDS, LOOP_QOS)
        self.reference_pub = node.create_publisher(JointState, REFERENCE, LOOP_QOS)
        self.clock_pub = node.create_publisher(Clock, CLOCK, CLOCK_QOS)
        self._states = JointStateWriter(joint_names, locked_names, locked_positions)
        self._commands = CommandWriter(len(joint_names))
        self._references = JointStateWriter(joint_names)
        self._clock = Clock()
        self.collector = CollectorSchedule()
        self.published = 0                      # records published (states, commands, ...)
        self.last_stamp: Optional[int] = None   # of the newest record published [ns]
        self._closing = False
        self._thread: Optional[threading.Thread] = None

    def start(self) -> None:
        """Start publishing on a thread of its own."""
        self._thread = threading.Thread(target=self._run, name='control_outputs', daemon=True)
        self._thread.start()

    @property
    def running(self) -> bool:
        """Return whether the thread runs (started and not yet drained after ``close``)."""
        return self._thread is not None and self._thread.is_alive()

    def close(self, timeout: float = 10.0) -> None:
        """Publish what the ring still holds (the cycle has ended), then end the thread."""
        self._closing = True
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        record = self.records.record()
        while True:
            # read before draining: a cycle that has ended puts nothing after
            closing = self._closing or self._ended()
            self._wait(0.1)
            while self.records.take(record):
                self.publish(record)
            if closing:
                return

    def publish(self, record: Record) -> None:
        """Publish one record: the state, the command answering it, the reference, the clock."""
        stamp = record.stamp
        state = self._states.write(stamp, record.position, record.velocity, record.effort)
        self.state_pub.publish(state)
        self.command_pub.publish(self._commands.write(record.command, stamp))
        self.reference_pub.publish(self._references.write(stamp, record.reference,
                                                          record.reference_velocity))
        if self.clock_pub.get_subscription_count():
            self._clock.clock = state.header.stamp
            self.clock_pub.publish(self._clock)
        self.published += 1
        self.last_stamp = stamp
        self.collector.tick()
