"""
Record rosbag2 bags (mcap or sqlite3) as ``ros2 bag record`` writes them, without rosbag2.

``BagRecorder`` writes the serialized CDR bytes received, with their
timestamps, through ``storage_mcap.McapFile`` (the ``mcap`` package's
Writer on a stream the recorder owns) or ``storage_sqlite3.Sqlite3File``
(Python's sqlite3, rosbag2's schema); ``close`` finishes the storage and
writes ``metadata.yaml`` (``metadata.bagfile_information``, with the custom
data). A bag path is never overwritten (``unused_path``). ``NoRecording``
stands in for it where nothing is to be recorded.

What survives a SIGKILL: ``flush`` (called every ``flush_period`` seconds by
``write``) ends the MCAP chunk in progress and hands it to the OS, or commits
the sqlite3 transaction, so a killed recorder loses at most the last period.
The bag has no metadata.yaml then; ``flma_ros.bag.reader`` reads its storage
file up to the last flush (an MCAP without footer is scanned).

What survives a full disk: the recorder keeps a small reserve file beside
the storage. When a write fails (ENOSPC, EIO, ...), recording stops: the
reserve is given back first, the storage is cut back to the last flush (the
MCAP file is truncated there and finished with a summary of the chunks it
holds; sqlite3 rolls back), and the bag is closed with metadata.yaml, so it
opens with any reader and holds exactly ``counts``; what it does not hold is
``not_written``. Nothing is raised: ``failure`` says what happened.
"""

from contextlib import suppress
from pathlib import Path
import sqlite3
import time
from typing import Dict, NamedTuple, Optional, Union

from flma_ros.bag.errors import BagError
from flma_ros.bag.metadata import (bagfile_information, dump_information, RecordedTopic,
                                   write_metadata)
from flma_ros.bag.storage_mcap import McapFile
from flma_ros.bag.storage_sqlite3 import Sqlite3File
from flma_ros.bag.typestore import type_info, TypeInfo

STORAGES = {'mcap': McapFile, 'sqlite3': Sqlite3File}
#: room kept free for closing the bag on a full disk (summary, metadata.yaml)
RESERVE_BYTES = 512 * 1024
RESERVE_NAME = '.space_reserve'
#: what a storage raises when the disk refuses a write
WRITE_ERRORS = (OSError, sqlite3.Error)
#: no message yet: rosbag2's (and rosbags') start of an empty bag
NO_TIME = 2**63 - 1
#: the log times both storages hold: ns from the epoch, below 2**63 (sqlite3's int64)
TIMES = range(0, 2**63)


def unused_path(path: Union[str, Path]) -> Path:
    """Return ``path``, or ``path_1``, ``path_2``, ... if it exists: a bag is never overwritten."""
    path = Path(path)
    candidate, n = path, 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f'{path.name}_{n}')
    return candidate


class _Topic(NamedTuple):
    storage_id: int
    info: TypeInfo


class _Held(NamedTuple):
    """What the storage holds on disk: at the last flush."""

    counts: Dict[str, int]
    start: int
    end: int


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
        Seconds between flushes to disk (0: only on close).

    Raises
    ------
    BagError
        An unknown storage, or a bag folder that cannot be created.

    """

    def __init__(self, path: Union[str, Path], storage: str = 'mcap',
                 custom_data: Optional[Dict[str, str]] = None, flush_period: float = 1.0):
        if storage not in STORAGES:
            raise BagError(f'unknown bag storage {storage!r}; use mcap or sqlite3')
        self.path = unused_path(path)
        self.storage = storage
        try:
            self.path.mkdir(parents=True)
            self._file = STORAGES[storage](self.path)
            self._reserve = self.path / RESERVE_NAME
            self._reserve.write_bytes(b'\0' * RESERVE_BYTES)
        except WRITE_ERRORS as err:
            raise BagError(f'cannot create the bag {self.path}: '
                           f'{getattr(err, "strerror", None) or err}') from err
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._topics: Dict[str, _Topic] = {}
        self.counts: Dict[str, int] = {}
        self.not_written: Dict[str, int] = {}
        self.failure: Optional[str] = None
        self.closed = False
        self.flush_period = float(flush_period)
        self._flushed_at = time.monotonic()
        self._start, self._end = NO_TIME, 0
        self._held = _Held({}, NO_TIME, 0)

    def add_topic(self, topic: str, msgtype: str):
        """Register a topic of a ROS 2 message type such as ``sensor_msgs/msg/JointState``."""
        try:
            info = type_info(msgtype)
        except KeyError:
            raise BagError(f'unknown message type {msgtype!r}') from None
        self._topics[topic] = _Topic(self._file.add_topic(topic, info), info)
        self.counts[topic] = 0
        self.not_written[topic] = 0
        self._held.counts[topic] = 0

    def set_custom_data(self, key: str, value: str):
        """Set a custom_data entry of metadata.yaml (written when the bag closes)."""
        self.custom_data[str(key)] = str(value)

    def write(self, topic: str, timestamp_ns: int, data: bytes):
        """
        Write one serialized message.

        After a failure, and for a log time outside ``TIMES`` (before the
        epoch), the message is counted as not written.
        """
        timestamp_ns = int(timestamp_ns)
        if self.closed or self.failure is not None or timestamp_ns not in TIMES:
            self.not_written[topic] += 1
            return
        try:
            self._file.write(self._topics[topic].storage_id, timestamp_ns, data)
        except WRITE_ERRORS as err:
            self.not_written[topic] += 1
            self._fail(err)
            return
        self.counts[topic] += 1
        self._start = min(self._start, timestamp_ns)
        self._end = max(self._end, timestamp_ns)
        if self.flush_period > 0.0 and time.monotonic() - self._flushed_at > self.flush_period:
            self.flush()

    def flush(self):
        """Put what was written so far on disk (see the module's note on SIGKILL)."""
        self._flushed_at = time.monotonic()
        if self.closed or self.failure is not None:
            return
        try:
            self._file.flush()
        except WRITE_ERRORS as err:
            self._fail(err)
            return
        self._held = _Held(dict(self.counts), self._start, self._end)

    def _information(self) -> dict:
        topics = [RecordedTopic(name, topic.info.msgtype, topic.info.type_hash,
                                self.counts[name]) for name, topic in self._topics.items()]
        return bagfile_information(self.storage, self._file.path.name, topics, self._start,
                                   self._end, self.custom_data)

    def _fail(self, err: Exception):
        """Stop recording: give back the reserve, cut back to the last flush, close the bag."""
        self.failure = f'writing the bag failed: {getattr(err, "strerror", None) or err}'
        with suppress(OSError):
            self._reserve.unlink(missing_ok=True)
        held = self._held
        for topic, written in held.counts.items():
            self.not_written[topic] += self.counts[topic] - written
        self.counts = dict(held.counts)
        self._start, self._end = held.start, held.end
        information = self._information()
        try:
            self._file.abandon(dump_information(information))
            write_metadata(self.path, information)
            self.failure += '; the bag is closed with what its last flush had written'
        except WRITE_ERRORS as close_err:
            self.failure += (f'; the bag could not be closed ({close_err}): analyze salvages '
                             'what it holds')
        self.closed = True

    def close(self):
        """Finish the bag: flush the storage and write metadata.yaml (idempotent)."""
        if self.closed:
            return
        self.flush()
        if self.closed:                 # the flush failed: _fail closed the bag
            return
        try:
            self._reserve.unlink(missing_ok=True)
            information = self._information()
            self._file.close(dump_information(information))
            write_metadata(self.path, information)
        except WRITE_ERRORS as err:
            self._fail(err)
            return
        self.closed = True


class NoRecording:
    """
    The recorder of a monitor told to record nothing (``bag_path`` empty).

    It has ``BagRecorder``'s interface: every message is dropped, not counted
    (``counts`` and ``not_written`` stay empty), nothing touches the disk.
    """

    path = None
    failure = None
    closed = True

    def __init__(self):
        self.counts: Dict[str, int] = {}
        self.not_written: Dict[str, int] = {}

    def add_topic(self, topic: str, msgtype: str):
        """Take note of nothing."""

    def set_custom_data(self, key: str, value: str):
        """Keep nothing."""

    def write(self, topic: str, timestamp_ns: int, data: bytes):
        """Drop the message."""

    def close(self):
        """Nothing to finish."""
