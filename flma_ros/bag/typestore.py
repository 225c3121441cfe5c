"""
The one message type store of ``flma_ros.bag``: ROS 2 Jazzy's, from rosbags.

The recorder takes a topic's message definition (the ``ros2msg`` text that
rosbag2 stores as an MCAP schema and in sqlite3's message_definitions) and
its RIHS01 type hash from here; ``flma_ros.bag.cdr`` deserializes the
messages it cannot batch with it.
"""

from typing import NamedTuple

from rosbags.typesys import get_typestore, Stores

#: the distribution whose message definitions the type store holds
ROS_DISTRO = 'jazzy'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class TypeInfo(NamedTuple):
    """What rosbag2 stores of a message type."""

    msgtype: str                # e.g. sensor_msgs/msg/JointState
    definition: str             # ros2msg text, the types it uses appended
    type_hash: str              # RIHS01_...


def type_info(msgtype: str) -> TypeInfo:
    """Return a message type's definition and hash; raise KeyError if the store lacks it."""
    if msgtype not in TYPESTORE.types:
        raise KeyError(msgtype)
    definition, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return TypeInfo(msgtype, definition, TYPESTORE.hash_rihs01(msgtype))
