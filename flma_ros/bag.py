"""
Record rosbag2 bags with rosbags (no rosbag2 needed), as ``ros2 bag record`` writes them.

Messages are written as the serialized CDR bytes received, with their
receive timestamps; ``close`` writes ``metadata.yaml``.

What survives a SIGKILL: rosbags keeps an MCAP chunk (up to 1 MiB) in memory
and commits sqlite3 only on close. ``flush`` (called every ``flush_period``
seconds by ``write``) closes the MCAP chunk and flushes the file, or commits
the sqlite3 transaction, so a killed recorder loses at most the last period;
``flma_ros.bag_reader`` salvages the rest (the bag has no metadata.yaml then).
"""

from pathlib import Path
import time
from typing import Dict, Optional, Union

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def unused_path(path: Union[str, Path]) -> Path:
    """Return ``path``, or ``path_1``, ``path_2``, ... if it exists: a bag is never overwritten."""
    path = Path(path)
    candidate, n = path, 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f'{path.name}_{n}')
    return candidate


class BagRecorder:
    """
    A rosbag2 bag being written.

    Parameters
    ----------
    path : path
        Bag folder to create (a suffix is added if it exists).
    storage : {'mcap', 'sqlite3'}
    custom_data : dict of str, optional
        Stored in metadata.yaml (rosbag2's custom_data).

    """

    def __init__(self, path: Union[str, Path], storage: str = 'mcap',
                 custom_data: Optional[Dict[str, str]] = None, flush_period: float = 1.0):
        if storage not in STORAGES:
            raise ValueError(f'unknown bag storage {storage!r}; use mcap or sqlite3')
        self.path = unused_path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.storage = storage
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                              storage_plugin=STORAGES[storage])
        self._writer.open()
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        self._connections = {}
        self.counts: Dict[str, int] = {}
        self.closed = False
        self.flush_period = float(flush_period)
        self._flushed_at = time.monotonic()

    def add_topic(self, topic: str, msgtype: str):
        """Register a topic of a ROS 2 message type such as ``sensor_msgs/msg/JointState``."""
        if msgtype not in TYPESTORE.types:
            raise ValueError(f'unknown message type {msgtype!r}')
        self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                               typestore=TYPESTORE)
        self.counts[topic] = 0

    def set_custom_data(self, key: str, value: str):
        """Set a custom_data entry of metadata.yaml (written when the bag closes)."""
        self._writer.set_custom_data(str(key), str(value))

    def write(self, topic: str, timestamp_ns: int, data: bytes):
        """Write one serialized message."""
        if self.closed:
            return
        self._writer.write(self._connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1
        if self.flush_period > 0.0 and time.monotonic() - self._flushed_at > self.flush_period:
            self.flush()

    def flush(self):
        """Put what was written so far on disk (see the module's note on SIGKILL)."""
        self._flushed_at = time.monotonic()
        storage = self._writer.storage
        if self.closed or storage is None:
            return
        # rosbags has no public flush: use its storage writers' own members where present
        if self.storage == 'sqlite3' and hasattr(storage, 'conn'):
            storage.conn.commit()
        elif getattr(getattr(storage, 'chunk', None), 'msgs', None) \
                and hasattr(storage, 'close_chunk'):
            storage.close_chunk()
            storage.bio.flush()

    def close(self):
        """Finish the bag: flush the storage and write metadata.yaml (idempotent)."""
        if not self.closed:
            self.closed = True
            self._writer.close()
