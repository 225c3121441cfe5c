"""
rosbag2's sqlite3 storage (schema version 4, as on Jazzy), with Python's sqlite3.

``Sqlite3File`` is the recorder's ``.db3`` file: the tables rosbag2 creates
(schema, metadata, topics, message_definitions, messages with its timestamp
index), one transaction per flush period, so a killed recorder leaves every
committed message readable and a failed write is rolled back to the last
commit. ``read_sqlite`` reads any rosbag2 ``.db3`` file, finished or not,
read-only, in insertion order.
"""

from pathlib import Path
import sqlite3

from flma_ros.bag.contents import StorageContents, TopicMessages, Wanted, wants
from flma_ros.bag.metadata import METADATA_VERSION
from flma_ros.bag.typestore import ROS_DISTRO, TypeInfo

#: rosbag2's sqlite3 schema version of Jazzy
SCHEMA_VERSION = 4
SCHEMA = f"""
CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL,
                      metadata TEXT NOT NULL);
CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                    serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL,
                    type_description_hash TEXT NOT NULL);
CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL,
                                 encoding TEXT NOT NULL,
                                 encoded_message_definition TEXT NOT NULL,
                                 type_description_hash TEXT NOT NULL);
CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                      timestamp INTEGER NOT NULL, data BLOB NOT NULL);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
INSERT INTO schema(schema_version, ros_distro) VALUES ({SCHEMA_VERSION}, '{ROS_DISTRO}');
"""
INSERT_MESSAGE = 'INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)'


class Sqlite3File:
    """The ``.db3`` file of a bag being recorded in ``folder``."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / f'{Path(folder).name}.db3'
        if self.path.exists():
            raise FileExistsError(f'{self.path} exists')
        self._conn = sqlite3.connect(f'file:{self.path}?mode=rwc', uri=True)
        self._conn.executescript(SCHEMA)
        self._cursor = self._conn.cursor()
        self._types = set()
        self._topics = 0
        self.finished = False

    def add_topic(self, topic: str, info: TypeInfo, offered_qos_profiles: str = '[]') -> int:
        """Register a topic (and its type's definition, once); return its id."""
        if info.msgtype not in self._types:
            self._cursor.execute(
                'INSERT INTO message_definitions (topic_type, encoding, '
                'encoded_message_definition, type_description_hash) VALUES (?, ?, ?, ?)',
                (info.msgtype, 'ros2msg', info.definition, info.type_hash))
            self._types.add(info.msgtype)
        self._topics += 1
        self._cursor.execute('INSERT INTO topics VALUES (?, ?, ?, ?, ?, ?)',
                             (self._topics, topic, info.msgtype, 'cdr', offered_qos_profiles,
                              info.type_hash))
        return self._topics

    def write(self, topic_id: int, timestamp_ns: int, data: bytes):
        """Insert one serialized message (in the open transaction)."""
        self._cursor.execute(INSERT_MESSAGE, (topic_id, timestamp_ns, data))

    def flush(self):
        """Commit what was written since the last flush."""
        self._conn.commit()

    def close(self, metadata: str):
        """Store the bag's metadata, commit and close."""
        self._cursor.execute('INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)',
                             (METADATA_VERSION, metadata))
        self._conn.commit()
        self._conn.close()
        self.finished = True

    def abandon(self, metadata: str):
        """
        After a failed write: roll back to the last flush and close with the metadata.

        Raises ``sqlite3.Error`` or ``OSError`` if even that cannot be written.
        """
        if self.finished:
            return                                  # what failed came after the file
        try:
            self._conn.rollback()
            self.close(metadata)
        finally:
            self._conn.close()


def read_sqlite(path: Path, wanted: Wanted, out: StorageContents, keep_raws: bool = True):
    """Add the messages of a rosbag2 sqlite3 file to ``out``, in insertion order."""
    conn = None
    try:
        conn = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
        topics = {}
        for tid, name, msgtype in conn.execute('SELECT id, name, type FROM topics'):
            topics[tid] = (name, msgtype)
            out.types.setdefault(name, msgtype)
            out.counts.setdefault(name, 0)
        cursor = conn.execute('SELECT topic_id, timestamp, data FROM messages ORDER BY id')
        while True:
            rows = cursor.fetchmany(10_000)
            if not rows:
                break
            for topic_id, timestamp, data in rows:
                topic, msgtype = topics.get(topic_id, ('', ''))
                out.counts[topic] = out.counts.get(topic, 0) + 1
                if wants(wanted, topic, msgtype):
                    messages = out.topics.setdefault(topic, TopicMessages(msgtype))
                    if keep_raws:
                        messages.raws.append(bytes(data))
                    messages.log_times.append(int(timestamp))
    except sqlite3.DatabaseError as exc:
        out.damage.append(f'the sqlite3 file is damaged ({exc}): read what it gave')
    finally:
        if conn is not None:
            conn.close()
