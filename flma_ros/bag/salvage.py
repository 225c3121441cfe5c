"""
Read a bag's storage files directly: finished, unfinished or cut short.

``read_storage`` scans every ``.mcap`` file (chunked or not, uncompressed or
zstd chunks; a file that ends early is read up to its last complete record)
and every ``.db3`` file of a bag folder, without metadata.yaml. It is also
the fast path for finished MCAP bags: one pass over the file.
"""

from dataclasses import dataclass, field
from pathlib import Path
import sqlite3
import struct
from typing import Callable, Dict, List, Mapping, Optional

MCAP_MAGIC = b'\x89MCAP0\r\n'
Progress = Optional[Callable[[int, int], None]]


class SalvageError(ValueError):
    """Storage files that cannot be read at all; the message says why."""


@dataclass
class TopicMessages:
    """The serialized messages of one topic, in file order, with their log times [ns]."""

    msgtype: str
    raws: List[bytes] = field(default_factory=list)
    log_times: List[int] = field(default_factory=list)


@dataclass
class StorageContents:
    """What the storage files hold."""

    topics: Dict[str, TopicMessages]          # the wanted topics, with the wanted type
    counts: Dict[str, int]                    # messages per topic, every topic
    types: Dict[str, str]                     # message type per topic, every topic
    damage: List[str] = field(default_factory=list)


def _string(data, pos):
    length = struct.unpack_from('<I', data, pos)[0]
    return data[pos + 4:pos + 4 + length].decode(), pos + 4 + length


def _zstd():
    """Return the zstd module rosbags uses (Python 3.14's, else backports.zstd)."""
    try:
        from compression import zstd
    except ImportError:
        try:
            from backports import zstd
        except ImportError as exc:
            raise SalvageError('a zstd-compressed MCAP chunk needs backports.zstd') from exc
    return zstd


def _wants(wanted: Optional[Mapping[str, str]], topic: str, msgtype: str) -> bool:
    return wanted is None or wanted.get(topic) == msgtype


def read_mcap(data: bytes, wanted: Optional[Mapping[str, str]], out: StorageContents,
              progress: Progress = None, keep_raws: bool = True):
    """
    Add the messages of every complete record of an MCAP file to ``out``, in file order.

    ``wanted`` maps topic to message type (None: every topic); with
    ``keep_raws`` False only the log times are kept. A file that
    ends early (a killed recorder) loses its last incomplete record, and
    ``out.damage`` says so.
    """
    if data[:8] != MCAP_MAGIC:
        raise SalvageError('not an MCAP file')
    schemas, channels, names, counts = {}, {}, {}, {}
    header = struct.Struct('<BQH').unpack_from
    log_time = struct.Struct('<Q').unpack_from
    footer = []

    def records(buf, pos, end):
        while pos + 11 <= end:
            opcode, length, channel_id = header(buf, pos)
            stop = pos + 9 + length
            if stop > end:
                return
            if opcode == 0x05:                                        # Message
                counts[channel_id] = counts.get(channel_id, 0) + 1
                messages = channels.get(channel_id)
                if messages is not None:
                    if keep_raws:
                        messages.raws.append(buf[pos + 31:stop])
                    messages.log_times.append(log_time(buf, pos + 15)[0])
            elif opcode == 0x06:                                      # Chunk
                compression, at = _string(buf, pos + 37)
                size = struct.unpack_from('<Q', buf, at)[0]
                if progress is not None and buf is data:
                    progress(pos, len(data))              # bytes read so far
                if compression == '':
                    records(buf, at + 8, min(at + 8 + size, stop))
                elif compression == 'zstd':
                    zstd = _zstd()
                    try:
                        inner = zstd.decompress(buf[at + 8:at + 8 + size])
                    except zstd.ZstdError as exc:
                        out.damage.append(f'an MCAP zstd chunk is unreadable ({exc}): skipped')
                    else:
                        records(inner, 0, len(inner))
                else:
                    raise SalvageError(f'unsupported MCAP compression {compression!r}')
            elif opcode == 0x03:                                      # Schema
                schemas[channel_id] = _string(buf, pos + 11)[0]
            elif opcode == 0x04:                                      # Channel
                schema_id = struct.unpack_from('<H', buf, pos + 11)[0]
                topic = _string(buf, pos + 13)[0]
                msgtype = schemas.get(schema_id, '')
                names[channel_id] = topic
                out.types.setdefault(topic, msgtype)
                if _wants(wanted, topic, msgtype):
                    channels[channel_id] = out.topics.setdefault(topic, TopicMessages(msgtype))
                else:
                    channels[channel_id] = None
            elif opcode == 0x02:                                      # Footer
                footer.append(True)
            pos = stop

    try:
        records(data, 8, len(data))
    except (struct.error, UnicodeDecodeError) as exc:
        out.damage.append(f'the MCAP file has a malformed record ({exc}): read up to it')
    if progress is not None:
        progress(len(data), len(data))
    for channel_id, count in counts.items():
        topic = names.get(channel_id, '')
        out.counts[topic] = out.counts.get(topic, 0) + count
    if not footer:
        out.damage.append('the MCAP file ends early (no footer): read up to its last '
                          'complete record')


def read_sqlite(path: Path, wanted: Optional[Mapping[str, str]], out: StorageContents,
                keep_raws: bool = True):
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
                if _wants(wanted, topic, msgtype):
                    messages = out.topics.setdefault(topic, TopicMessages(msgtype))
                    if keep_raws:
                        messages.raws.append(bytes(data))
                    messages.log_times.append(int(timestamp))
    except sqlite3.DatabaseError as exc:
        out.damage.append(f'the sqlite3 file is damaged ({exc}): read what it gave')
    finally:
        if conn is not None:
            conn.close()


def storage_files(path: Path) -> List[Path]:
    """Return a bag folder's .mcap and .db3 files."""
    return sorted(path.glob('*.mcap')) + sorted(path.glob('*.db3'))


def read_storage(path: Path, wanted: Optional[Mapping[str, str]] = None,
                 progress: Progress = None, keep_raws: bool = True) -> StorageContents:
    """
    Read every storage file of a bag folder.

    Raises
    ------
    SalvageError
        No storage file, or one that is not MCAP or uses another compression.

    """
    out = StorageContents({}, {}, {})
    files = storage_files(path)
    if not files:
        raise SalvageError(f'{path} has no .mcap or .db3 file')
    for file in files:
        if file.suffix == '.mcap':
            try:
                data = file.read_bytes()
            except OSError as exc:
                raise SalvageError(f'cannot read {file}: {exc.strerror}') from exc
            try:
                read_mcap(data, wanted, out, progress, keep_raws)
            except SalvageError as exc:
                raise SalvageError(f'{file.name}: {exc}') from exc
        else:
            read_sqlite(file, wanted, out, keep_raws)
    return out
