"""
rosbag2's MCAP storage, written and read with the ``mcap`` package.

``McapFile`` is the recorder's ``.mcap`` file, with the records rosbag2
writes: profile ``ros2``; a schema per message type (encoding ``ros2msg``,
the definition text); a channel per topic (encoding ``cdr``, metadata
``offered_qos_profiles`` and ``topic_type_hash``); uncompressed chunks with
message indexes; at close the ``rosbag2`` metadata record and the summary
(schemas, channels, statistics, chunk and metadata indexes). ``flush`` ends
the chunk in progress and puts it on disk: a killed recorder leaves an MCAP
without summary or footer, which ends after the last flush's records.

After a failed write, ``abandon`` finishes the file as it was at its last
flush: it is cut back to that flush's end, and a summary describing exactly
the chunks before it is appended (read back from the file itself), then the
footer. So a bag whose disk filled is a finished MCAP that any reader opens
with its index (rosbags' AnyReader needs the index for messages that are not
in log-time order), not an unfinished one to be scanned.

``read_mcap`` reads any MCAP file of a bag: through its summary when it has
one, else (a killed recorder, a file cut short) by scanning it to its last
complete record.
"""

from collections import defaultdict
from contextlib import suppress
from pathlib import Path
import struct
from typing import Dict, List

from flma_ros.bag.contents import (ProgressCallback, StorageContents, StorageError,
                                   TopicMessages, Wanted, wants)
from flma_ros.bag.typestore import TypeInfo
from mcap.data_stream import RecordBuilder
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, MessageIndex, Metadata,
                          MetadataIndex, Schema, Statistics)
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, MCAP0_MAGIC, Writer
import zstandard

PROFILE = 'ros2'
LIBRARY = f'flma_ros; {LIBRARY_IDENTIFIER}'
#: the name of the metadata record that holds metadata.yaml's information
ROSBAG2_METADATA = 'rosbag2'
#: what a damaged or unusual MCAP file raises while it is read
READ_ERRORS = (McapError, OSError, RuntimeError, struct.error, ValueError, zstandard.ZstdError)
#: messages between two progress calls
PROGRESS_EVERY = 100_000


# -- writing -----------------------------------------------------------------------------

class McapFile:
    """The ``.mcap`` file of a bag being recorded in ``folder``."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / f'{Path(folder).name}.mcap'
        self._stream = self.path.open('xb')         # the recorder's own stream
        self._writer = Writer(self._stream, compression=CompressionType.NONE)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schemas: Dict[str, Schema] = {}
        self._channels: List[Channel] = []
        self.flushed_size = 0                        # bytes on disk at the last flush
        self.finished = False
        self.flush()

    def add_topic(self, topic: str, info: TypeInfo, offered_qos_profiles: str = '[]') -> int:
        """Register a topic (and its type's schema, once); return its channel id."""
        schema = self._schemas.get(info.msgtype)
        if schema is None:
            data = info.definition.encode()
            schema_id = self._writer.register_schema(info.msgtype, 'ros2msg', data)
            schema = Schema(id=schema_id, name=info.msgtype, encoding='ros2msg', data=data)
            self._schemas[info.msgtype] = schema
        metadata = {'offered_qos_profiles': offered_qos_profiles,
                    'topic_type_hash': info.type_hash}
        channel_id = self._writer.register_channel(topic, 'cdr', schema.id, metadata)
        self._channels.append(Channel(id=channel_id, topic=topic, message_encoding='cdr',
                                      metadata=metadata, schema_id=schema.id))
        return channel_id

    def write(self, channel_id: int, timestamp_ns: int, data: bytes):
        """Add one serialized message to the chunk in progress."""
        self._writer.add_message(channel_id, log_time=timestamp_ns, data=data,
                                 publish_time=timestamp_ns)

    def flush(self):
        """End the chunk in progress and hand the file's buffer to the OS."""
        self._writer.flush()
        self.flushed_size = self._stream.tell()

    def close(self, metadata: str):
        """Finish the file: the last chunk, the rosbag2 metadata record, summary and footer."""
        self._writer.flush()
        self._writer.add_metadata(ROSBAG2_METADATA, {'serialized_metadata': metadata})
        self._writer.finish()
        self._stream.close()
        self.finished = True

    def abandon(self, metadata: str):
        """After a failed write: finish the file as it was at its last flush (raises OSError)."""
        if self.finished:
            return                                  # what failed came after the file
        with suppress(OSError):
            self._stream.close()                    # its buffer holds what failed
        finish_at(self.path, self.flushed_size, list(self._schemas.values()), self._channels,
                  metadata)


def _index(stream, size: int):
    """Return (chunk indexes, message count per channel, end of the last whole record)."""
    stream.seek(0)
    chunks: List[ChunkIndex] = []
    counts: Dict[int, int] = defaultdict(int)
    start = len(MCAP0_MAGIC)
    try:
        for record in StreamReader(stream, emit_chunks=True).records:
            end = stream.tell()
            if isinstance(record, Chunk):
                chunks.append(ChunkIndex(
                    message_start_time=record.message_start_time,
                    message_end_time=record.message_end_time, chunk_start_offset=start,
                    chunk_length=end - start, message_index_offsets={}, message_index_length=0,
                    compression=record.compression, compressed_size=len(record.data),
                    uncompressed_size=record.uncompressed_size))
            elif isinstance(record, MessageIndex) and chunks:
                index = chunks[-1]
                index.message_index_offsets[record.channel_id] = start
                index.message_index_length = end - index.chunk_start_offset - index.chunk_length
                counts[record.channel_id] += len(record.records)
            start = end
    except (EndOfFile, struct.error):
        pass                                        # the end of what the flush wrote
    return chunks, counts, min(start, size)


def finish_at(path: Path, size: int, schemas: List[Schema], channels: List[Channel],
              metadata: str):
    """
    Cut an MCAP file back to ``size`` bytes and finish it with a summary of what it holds.

    ``size`` is where a flush ended; the chunks, message counts and times of
    the summary are read back from the file.
    """
    with path.open('r+b') as stream:
        stream.truncate(size)
        chunks, counts, size = _index(stream, size)
        stream.truncate(size)
        stream.seek(size)
        data = RecordBuilder()
        Metadata(name=ROSBAG2_METADATA, metadata={'serialized_metadata': metadata}).write(data)
        metadata_index = MetadataIndex(offset=size, length=data.count, name=ROSBAG2_METADATA)
        DataEnd(data_section_crc=0).write(data)
        summary = RecordBuilder()
        for record in [*schemas, *channels]:
            record.write(summary)
        Statistics(message_count=sum(counts.values()), schema_count=len(schemas),
                   channel_count=len(channels), attachment_count=0, metadata_count=1,
                   chunk_count=len(chunks),
                   message_start_time=min((c.message_start_time for c in chunks), default=0),
                   message_end_time=max((c.message_end_time for c in chunks), default=0),
                   channel_message_counts=dict(counts)).write(summary)
        for record in [*chunks, metadata_index]:
            record.write(summary)
        Footer(summary_start=size + data.count, summary_offset_start=0,
               summary_crc=0).write(summary)
        stream.write(data.end() + summary.end() + MCAP0_MAGIC)


# -- reading -----------------------------------------------------------------------------

def _open_reader(path: Path, stream) -> SeekingReader:
    try:
        return SeekingReader(stream)
    except (McapError, OSError, struct.error) as exc:
        raise StorageError(f'{path.name}: not an MCAP file') from exc


def _usable_summary(reader: SeekingReader):
    """Return the file's summary if it can index every message, else None."""
    try:
        summary = reader.get_summary()
    except READ_ERRORS:
        return None                     # no footer: an unfinished or cut file
    if summary is None or summary.statistics is None or not summary.chunk_indexes:
        return None
    return summary


def _topic_of(channel: Channel, schemas: Dict[int, Schema]):
    schema = schemas.get(channel.schema_id)
    return channel.topic, schema.name if schema is not None else ''


def _read_indexed(reader: SeekingReader, summary, wanted: Wanted, out: StorageContents,
                  progress: ProgressCallback, keep_raws: bool):
    """Read the wanted topics through the summary; count every topic from its statistics."""
    chosen: Dict[int, TopicMessages] = {}
    counts = summary.statistics.channel_message_counts
    for channel_id, channel in summary.channels.items():
        topic, msgtype = _topic_of(channel, summary.schemas)
        out.types.setdefault(topic, msgtype)
        out.counts[topic] = out.counts.get(topic, 0) + counts.get(channel_id, 0)
        if wants(wanted, topic, msgtype):
            chosen[channel_id] = out.topics.setdefault(topic, TopicMessages(msgtype))
    total = sum(counts.get(channel_id, 0) for channel_id in chosen)
    topics = None if wanted is None else sorted({summary.channels[c].topic for c in chosen})
    done = 0
    try:
        for _, _, message in reader.iter_messages(topics, log_time_order=False):
            messages = chosen.get(message.channel_id)
            if messages is None:
                continue                # a wanted topic's channel of another type
            if keep_raws:
                messages.raws.append(message.data)
            messages.log_times.append(message.log_time)
            done += 1
            if progress is not None and not done % PROGRESS_EVERY:
                progress(done, total)
    except READ_ERRORS as exc:
        out.damage.append(f'reading stopped after {done} of {total} messages: {exc}')
    if progress is not None:
        progress(done, total)


def _scan(stream, size: int, wanted: Wanted, out: StorageContents, progress: ProgressCallback,
          keep_raws: bool):
    """Read a file without a usable summary from its start, up to its last complete record."""
    stream.seek(0)
    channels: Dict[int, tuple] = {}                 # id -> (topic, TopicMessages or None)
    done = 0
    try:
        for schema, channel, message in NonSeekingReader(stream).iter_messages(
                log_time_order=False):
            seen = channels.get(message.channel_id)
            if seen is None:
                topic, msgtype = channel.topic, schema.name if schema is not None else ''
                out.types.setdefault(topic, msgtype)
                out.counts.setdefault(topic, 0)
                keep = out.topics.setdefault(topic, TopicMessages(msgtype)) \
                    if wants(wanted, topic, msgtype) else None
                seen = channels[message.channel_id] = (topic, keep)
            topic, keep = seen
            out.counts[topic] += 1
            if keep is not None:
                if keep_raws:
                    keep.raws.append(message.data)
                keep.log_times.append(message.log_time)
            done += 1
            if progress is not None and not done % PROGRESS_EVERY:
                progress(stream.tell(), size)       # bytes read so far
    except EndOfFile:
        out.damage.append('the MCAP file ends early (no footer): read up to its last '
                          'complete record')
    except READ_ERRORS as exc:
        out.damage.append(f'the MCAP file has a malformed record ({exc}): read up to it')
    if progress is not None:
        progress(size, size)


def read_mcap(path: Path, wanted: Wanted, out: StorageContents,
              progress: ProgressCallback = None, keep_raws: bool = True):
    """
    Add the messages of an MCAP file to ``out``, in file order.

    ``wanted`` maps topic to message type (None: every topic); with
    ``keep_raws`` False only the log times are kept. Raises StorageError
    for a file that cannot be opened or is not MCAP.
    """
    try:
        stream = path.open('rb')
        size = path.stat().st_size
    except OSError as exc:
        raise StorageError(f'cannot read {path}: {exc.strerror}') from exc
    with stream:
        reader = _open_reader(path, stream)
        summary = _usable_summary(reader)
        if summary is not None:
            _read_indexed(reader, summary, wanted, out, progress, keep_raws)
        else:
            _scan(stream, size, wanted, out, progress, keep_raws)
