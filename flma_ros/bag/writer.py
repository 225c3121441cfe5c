"""
Record rosbag2 bags with rosbags (no rosbag2 needed), as ``ros2 bag record`` writes them.

Messages are written as the serialized CDR bytes received, with their
timestamps; ``close`` writes ``metadata.yaml``.

What survives a SIGKILL: rosbags keeps an MCAP chunk (up to 1 MiB) in memory
and commits sqlite3 only on close. ``flush`` (called every ``flush_period``
seconds by ``write``) closes the MCAP chunk and flushes the file, or commits
the sqlite3 transaction, so a killed recorder loses at most the last period;
``flma_ros.bag.reader`` salvages the rest (the bag has no metadata.yaml then).

What survives a full disk: the recorder keeps a small reserve file beside
the storage. When a write fails (ENOSPC, EIO, ...), recording stops: the
storage is cut back to the last flush, the reserve is given back, and the bag
is closed so that it opens, with exact counts of what it holds
(``counts``) and of what it does not (``not_written``).
"""

from collections import defaultdict
from io import BytesIO
from pathlib import Path
import sqlite3
import time
from typing import Dict, Optional, Union

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: room kept free for closing the bag on a full disk (summary, metadata.yaml)
RESERVE_BYTES = 512 * 1024
#: what a storage raises when the disk refuses a write
WRITE_ERRORS = (OSError, sqlite3.Error)


class BagError(OSError):
    """A bag that cannot be created."""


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
    flush_period : float
        Seconds between flushes to disk.

    """

    def __init__(self, path: Union[str, Path], storage: str = 'mcap',
                 custom_data: Optional[Dict[str, str]] = None, flush_period: float = 1.0):
        if storage not in STORAGES:
            raise ValueError(f'unknown bag storage {storage!r}; use mcap or sqlite3')
        self.path = unused_path(path)
        self.storage = storage
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                                  storage_plugin=STORAGES[storage])
            self._writer.open()
            self._reserve = self.path / '.space_reserve'
            with self._reserve.open('wb') as reserve:
                reserve.write(b'\0' * RESERVE_BYTES)
        except OSError as err:
            raise BagError(f'cannot create the bag {self.path}: {err.strerror or err}') from err
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        self._connections = {}
        self.counts: Dict[str, int] = {}
        self.not_written: Dict[str, int] = {}
        self.failure: Optional[str] = None
        self.closed = False
        self.flush_period = float(flush_period)
        self._flushed_at = time.monotonic()
        self._good = self._snapshot()

    def add_topic(self, topic: str, msgtype: str):
        """Register a topic of a ROS 2 message type such as ``sensor_msgs/msg/JointState``."""
        if msgtype not in TYPESTORE.types:
            raise ValueError(f'unknown message type {msgtype!r}')
        self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                               typestore=TYPESTORE)
        self.counts[topic] = 0
        self.not_written[topic] = 0

    def set_custom_data(self, key: str, value: str):
        """Set a custom_data entry of metadata.yaml (written when the bag closes)."""
        self._writer.set_custom_data(str(key), str(value))

    def write(self, topic: str, timestamp_ns: int, data: bytes):
        """Write one serialized message (after a failure, count it as not written)."""
        if self.closed or self.failure is not None:
            self.not_written[topic] += 1
            return
        try:
            self._writer.write(self._connections[topic], int(timestamp_ns), data)
        except WRITE_ERRORS as err:
            self.not_written[topic] += 1
            self._fail(err)
            return
        self.counts[topic] += 1
        if self.flush_period > 0.0 and time.monotonic() - self._flushed_at > self.flush_period:
            try:
                self.flush()
            except WRITE_ERRORS as err:
                self._fail(err)

    def flush(self):
        """Put what was written so far on disk (see the module's note on SIGKILL)."""
        self._flushed_at = time.monotonic()
        storage = self._writer.storage
        if self.closed or self.failure is not None or storage is None:
            return
        # rosbags has no public flush: use its storage writers' own members where present
        if self.storage == 'sqlite3' and hasattr(storage, 'conn'):
            storage.conn.commit()
        elif getattr(getattr(storage, 'chunk', None), 'msgs', None) \
                and hasattr(storage, 'close_chunk'):
            storage.close_chunk()
            storage.bio.flush()
        self._good = self._snapshot()

    def _snapshot(self) -> dict:
        """Return what the bag holds on disk now, to cut back to after a failure."""
        writer, storage = self._writer, self._writer.storage
        good = {'counts': dict(self.counts), 'writer_counts': dict(writer.counts),
                'min': writer.min_timestamp, 'max': writer.max_timestamp}
        if self.storage == 'mcap':
            good.update(size=storage.bio.tell(), chunks=len(storage.chunks),
                        stats=dict(storage.channel_stats), start=storage.message_start_time,
                        end=storage.message_end_time)
        return good

    def _fail(self, err: Exception):
        """Stop recording: cut back to the last flush, give back the reserve, close the bag."""
        self.failure = f'writing the bag failed: {getattr(err, "strerror", None) or err}'
        good = self._good
        self._reserve.unlink(missing_ok=True)
        try:
            self._restore(good)
            for topic, written in good['counts'].items():
                self.not_written[topic] += self.counts[topic] - written
            self.counts = dict(good['counts'])
            self._writer.close()
            self.failure += '; the bag is closed with what its last flush had written'
        except Exception as close_err:  # noqa: B902 - whatever rosbags raises, report it
            self.failure += (f'; the bag could not be closed ({close_err}): analyze salvages '
                             'what it holds')
        self.closed = True

    def _restore(self, good: dict):
        writer, storage = self._writer, self._writer.storage
        writer.counts.clear()
        writer.counts.update(good['writer_counts'])
        writer.min_timestamp, writer.max_timestamp = good['min'], good['max']
        if self.storage == 'sqlite3':
            storage.conn.rollback()
            return
        try:
            storage.bio.close()                  # may fail again: its buffer is lost anyway
        except OSError:
            pass
        handle = storage.path.open('r+b')
        handle.truncate(good['size'])
        handle.seek(good['size'])
        storage.bio = handle
        del storage.chunks[good['chunks']:]
        storage.channel_stats = dict(good['stats'])
        storage.message_start_time, storage.message_end_time = good['start'], good['end']
        storage.chunk = type(storage.chunk)(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def close(self):
        """Finish the bag: flush the storage and write metadata.yaml (idempotent)."""
        if self.closed:
            return
        try:
            self.flush()
            self._reserve.unlink(missing_ok=True)
            self._writer.close()
            self.closed = True
        except WRITE_ERRORS as err:
            self.closed = False
            self._fail(err)
