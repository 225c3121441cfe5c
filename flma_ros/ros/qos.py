"""The QoS profiles of the loop's topics: reliable, keep-last, bounded (docs/reliability.md)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: History of the loop's writers and of the monitor's readers: one second at 1 kHz.
LOOP_DEPTH = 1000
#: The closed loop's topics: reliable, but keep-last, so that no reader (slow, stopped or
#: dead) can block a writer; a reader that falls LOOP_DEPTH messages behind loses the
#: oldest, and counts them (see README, "Reliability").
LOOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOOP_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE)
#: The controller answers the newest states: a backlog beyond this is dropped.
CONTROL_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                               reliability=ReliabilityPolicy.RELIABLE)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE)
#: What the controller runs: the last one kept for late joiners (latched).
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: /diagnostics: for people and tools, a short history
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE)
#: The trajectories' events: the last 100 kept for late joiners (a monitor matched late
#: still records the events it missed)
EVENTS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
