"""
Read rosbag2 bags (mcap or sqlite3) into arrays, fast.

``read_run`` reads /joint_states (required), /flma/reference and
/effort_controller/commands (optional) of any rosbag2 bag with rosbags'
AnyReader. Messages whose CDR bytes share one layout (same joint names,
frame id and array lengths: every message of a normal recording) are
decoded together with numpy views; any other message falls back to
rosbags' ``deserialize_cdr``.
"""

from dataclasses import dataclass, field
import json
from pathlib import Path
import struct
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
TOPICS = {'/joint_states': JOINT_STATE, '/flma/reference': JOINT_STATE,
          '/effort_controller/commands': FLOAT64_ARRAY}


class BagError(ValueError):
    """A bag that cannot be analysed; the message says why."""


# -- CDR layouts ---------------------------------------------------------------

def _align(pos: int, n: int) -> int:
    return 4 + ((pos - 4 + n - 1) // n) * n


def _u32(raw: bytes, pos: int) -> int:
    return struct.unpack_from('<I', raw, pos)[0]


def joint_state_layout(raw: bytes):
    """
    Return (names, {field: (offset, count)}, numeric byte mask) of a little-endian JointState.

    Raises ValueError for anything else.
    """
    if len(raw) < 16 or raw[1] != 1:
        raise ValueError('not little-endian CDR')
    pos = 12 + 4 + _u32(raw, 12)                     # stamp, frame_id
    pos = _align(pos, 4)
    count = _u32(raw, pos)
    pos += 4
    names = []
    for _ in range(count):
        pos = _align(pos, 4)
        length = _u32(raw, pos)
        names.append(raw[pos + 4:pos + 4 + length - 1].decode())
        pos += 4 + length
    fields = {}
    for name in ('position', 'velocity', 'effort'):
        pos = _align(pos, 4)
        count = _u32(raw, pos)
        pos += 4
        if count:
            pos = _align(pos, 8)
        fields[name] = (pos, count)
        pos += 8 * count
    if pos > len(raw):
        raise ValueError('truncated JointState')
    mask = np.zeros(len(raw), dtype=bool)
    mask[4:12] = True
    for offset, count in fields.values():
        mask[offset:offset + 8 * count] = True
    return names, fields, mask


def float_array_layout(raw: bytes):
    """Return ({'data': (offset, count)}, numeric byte mask) of a little-endian array."""
    if len(raw) < 12 or raw[1] != 1:
        raise ValueError('not little-endian CDR')
    pos = 4
    dims = _u32(raw, pos)
    pos += 4
    for _ in range(dims):
        pos = _align(pos, 4)
        pos += 4 + _u32(raw, pos)                       # label
        pos = _align(pos, 4) + 8                        # size, stride
    pos = _align(pos, 4) + 4                            # data_offset
    count = _u32(raw, pos)
    pos += 4
    if count:
        pos = _align(pos, 8)
    if pos + 8 * count > len(raw):
        raise ValueError('truncated Float64MultiArray')
    mask = np.zeros(len(raw), dtype=bool)
    mask[pos:pos + 8 * count] = True
    return {'data': (pos, count)}, mask


def _batched(raws: List[bytes], layout: Callable, decode_one: Callable):
    """
    Decode messages sharing the first message's layout with numpy; others with ``slow``.

    Returns (fields, template info, fallback indices, fallback values).
    """
    first = raws[0]
    try:
        info = layout(first)
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise ValueError(f'unreadable first message: {exc}') from None
    fields, mask = info[-2], info[-1]
    lengths = np.array(list(map(len, raws)), dtype=np.int64)
    index = np.nonzero(lengths == len(first))[0]
    joined = b''.join(raws) if index.size == len(raws) else b''.join([raws[i] for i in index])
    block = np.frombuffer(joined, dtype=np.uint8).reshape(index.size, len(first))
    template = np.frombuffer(first, np.uint8)
    matches = np.ones(index.size, dtype=bool)
    # compare the structure bytes (names, lengths, ...) run by run, without copying the block
    edges = np.flatnonzero(np.diff(np.concatenate([[1], mask.view(np.int8), [1]])))
    for start, stop in zip(edges[0::2], edges[1::2]):
        kind = f'V{stop - start}'                  # compare each run as one raw-bytes item
        matches &= (block[:, start:stop].view(kind)[:, 0]
                    == template[start:stop].view(kind)[0])
    fast = index[matches]
    if not matches.all():
        block = block[matches]
    decoded = {name: block[:, off:off + 8 * n].view('<f8').copy() for name, (off, n) in
               fields.items()}
    slow = np.ones(len(raws), dtype=bool)
    slow[fast] = False
    slow_index = np.nonzero(slow)[0]
    return fast, block, decoded, info, slow_index, [decode_one(raws[i]) for i in slow_index]


def decode_joint_states(raws: Sequence[bytes]):
    """Return (stamps_ns, names, {position, velocity, effort}) of JointState messages."""
    raws = list(raws)

    def slow(raw):
        try:
            return TYPESTORE.deserialize_cdr(raw, JOINT_STATE)
        except Exception:  # noqa: B902 - a corrupt message: unreadable, not fatal
            return None

    try:
        fast, block, decoded, info, slow_index, slow_msgs = _batched(raws, joint_state_layout,
                                                                     slow)
        names = info[0]
    except ValueError:
        fast, block, decoded, names = np.zeros(0, int), None, {}, None
        slow_index = np.arange(len(raws))
        slow_msgs = [slow(r) for r in raws]
        readable = [m for m in slow_msgs if m is not None]
        names = list(readable[0].name) if readable else []
    n = len(raws)
    width = len(names)
    if fast.size == n:                              # the usual case: one layout throughout
        sec = block[:, 4:8].view('<i4')[:, 0].astype(np.int64)
        nsec = block[:, 8:12].view('<u4')[:, 0].astype(np.int64)
        nan = np.full((n, width), np.nan)
        return sec * 1_000_000_000 + nsec, names, {
            name: decoded[name] if decoded[name].shape[1] == width else nan
            for name in ('position', 'velocity', 'effort')}
    stamps = np.zeros(n, dtype=np.int64)
    arrays = {name: np.full((n, width), np.nan) for name in ('position', 'velocity', 'effort')}
    if fast.size:
        sec = block[:, 4:8].view('<i4')[:, 0].astype(np.int64)
        nsec = block[:, 8:12].view('<u4')[:, 0].astype(np.int64)
        stamps[fast] = sec * 1_000_000_000 + nsec
        for name, values in decoded.items():
            if values.shape[1] == width:
                arrays[name][fast] = values
    for i, msg in zip(slow_index, slow_msgs):
        if msg is None:
            continue
        stamps[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        order = _order(list(msg.name), names)
        for name in arrays:
            values = np.asarray(getattr(msg, name), dtype=float)
            if order is not None and values.size == len(msg.name):
                arrays[name][i] = values[order]
    return stamps, names, arrays


def _order(names: List[str], wanted: List[str]):
    if sorted(names) != sorted(wanted) or len(set(names)) != len(names):
        return None
    return [names.index(n) for n in wanted]


def decode_float_arrays(raws: Sequence[bytes]) -> np.ndarray:
    """Return the data of Float64MultiArray messages, shape (n, width); nan where it differs."""
    raws = list(raws)

    def slow(raw):
        try:
            return np.asarray(TYPESTORE.deserialize_cdr(raw, FLOAT64_ARRAY).data, dtype=float)
        except Exception:  # noqa: B902 - a corrupt message: unreadable, not fatal
            return np.zeros(0)

    try:
        fast, _, decoded, _, slow_index, slow_values = _batched(raws, float_array_layout, slow)
        width = decoded['data'].shape[1]
    except ValueError:
        fast, decoded = np.zeros(0, int), {}
        slow_index = np.arange(len(raws))
        slow_values = [slow(r) for r in raws]
        width = max((v.size for v in slow_values), default=0)
    out = np.full((len(raws), width), np.nan)
    if fast.size:
        out[fast] = decoded['data']
    for i, values in zip(slow_index, slow_values):
        if values.size == width:
            out[i] = values
    return out


# -- salvaging an unfinished or damaged bag ------------------------------------------------

MCAP_MAGIC = b'\x89MCAP0\r\n'


def _string(data, pos):
    length = struct.unpack_from('<I', data, pos)[0]
    return data[pos + 4:pos + 4 + length].decode(), pos + 4 + length


def _read_mcap(data: bytes, wanted, out, note, progress=None):
    """
    Collect the messages of every complete record of an MCAP file, in file order.

    Handles chunked and unchunked files, uncompressed or zstd chunks, and a
    file that ends early (a killed recorder): its last incomplete record is
    dropped and ``note`` says so.
    """
    if data[:8] != MCAP_MAGIC:
        raise BagError('not an MCAP file')
    schemas, channels, names, counts = {}, {}, {}, {}
    raws, times = out['raws'], out['times']
    timed = {'/effort_controller/commands'}
    header = struct.Struct('<BQH').unpack_from
    footer = []

    def records(buf, pos, end):
        while pos + 11 <= end:
            opcode, length, channel_id = header(buf, pos)
            stop = pos + 9 + length
            if stop > end:
                return
            if opcode == 0x05:                                        # Message
                counts[channel_id] = counts.get(channel_id, 0) + 1
                topic = channels.get(channel_id)
                if topic is not None:
                    raws[topic].append(buf[pos + 31:stop])
                    if topic in timed:
                        times[topic].append(struct.unpack_from('<Q', buf, pos + 15)[0])
            elif opcode == 0x06:                                      # Chunk
                compression, at = _string(buf, pos + 37)
                size = struct.unpack_from('<Q', buf, at)[0]
                if progress is not None and buf is data:
                    progress(pos, len(data))              # bytes read so far
                if compression == '':
                    records(buf, at + 8, min(at + 8 + size, stop))
                elif compression == 'zstd':
                    import zstandard
                    inner = zstandard.ZstdDecompressor().decompress(buf[at + 8:at + 8 + size])
                    records(inner, 0, len(inner))
                else:
                    raise BagError(f'unsupported MCAP compression {compression!r}')
            elif opcode == 0x03:                                      # Schema
                schemas[channel_id] = _string(buf, pos + 11)[0]
            elif opcode == 0x04:                                      # Channel
                schema_id = struct.unpack_from('<H', buf, pos + 11)[0]
                topic = _string(buf, pos + 13)[0]
                names[channel_id] = topic
                channels[channel_id] = topic if wanted.get(topic) == schemas.get(schema_id) \
                    else None
            elif opcode == 0x02:                                      # Footer
                footer.append(True)
            pos = stop

    records(data, 8, len(data))
    if progress is not None:
        progress(len(data), len(data))
    for channel_id, count in counts.items():
        topic = names.get(channel_id, '')
        out['counts'][topic] = out['counts'].get(topic, 0) + count
    if not footer:
        note.append('the MCAP file ends early (no footer): read up to its last complete chunk')


def _scan_sqlite(path: Path, wanted, out, note):
    import sqlite3
    try:
        conn = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
        topics = {tid: (name, msgtype) for tid, name, msgtype in
                  conn.execute('SELECT id, name, type FROM topics')}
        cursor = conn.execute('SELECT topic_id, timestamp, data FROM messages ORDER BY id')
        while True:
            rows = cursor.fetchmany(10_000)
            if not rows:
                break
            for topic_id, timestamp, data in rows:
                topic, msgtype = topics.get(topic_id, ('', ''))
                out['counts'][topic] = out['counts'].get(topic, 0) + 1
                if wanted.get(topic) == msgtype:
                    out['raws'][topic].append(bytes(data))
                    out['times'][topic].append(timestamp)
        conn.close()
    except sqlite3.DatabaseError as exc:
        note.append(f'the sqlite3 file is damaged ({exc}): read what it gave')


def read_storage(path: Path, wanted=TOPICS, progress=None):
    """Read a bag's storage files directly: finished, unfinished or cut short."""
    out = {'raws': {t: [] for t in wanted}, 'times': {t: [] for t in wanted}, 'counts': {}}
    note: List[str] = []
    files = sorted(path.glob('*.mcap')) + sorted(path.glob('*.db3'))
    if not files:
        raise BagError(f'{path} has no metadata.yaml and no .mcap or .db3 file: not a rosbag2 bag')
    for file in files:
        if file.suffix == '.mcap':
            _read_mcap(file.read_bytes(), wanted, out, note, progress)
        else:
            _scan_sqlite(file, wanted, out, note)
    return out, note


# -- reading a run -------------------------------------------------------------------

@dataclass
class RunData:
    """The arrays of one recorded run; times in seconds, joints in ``joint_names`` order."""

    path: Path
    joint_names: List[str]
    t: np.ndarray                      # state stamps
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray
    reference_t: Optional[np.ndarray] = None
    reference: Optional[np.ndarray] = None
    reference_velocity: Optional[np.ndarray] = None
    command_t: Optional[np.ndarray] = None      # receive times of the commands
    command: Optional[np.ndarray] = None
    messages: Dict[str, int] = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    damage: List[str] = field(default_factory=list)


def _metadata(path: Path) -> dict:
    import yaml
    try:
        return yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError, ValueError):
        return {}


def _custom_settings(path: Path) -> dict:
    custom = _metadata(path).get('custom_data') or {}
    try:
        return json.loads(custom.get('flma_ros', '{}'))
    except (TypeError, ValueError):
        return {}


def _read_complete(path: Path, progress):
    """Read with rosbags' AnyReader (a closed bag with metadata.yaml)."""
    out = {'raws': {t: [] for t in TOPICS}, 'times': {t: [] for t in TOPICS}, 'counts': {}}
    note: List[str] = []
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        for connection in reader.connections:
            out['counts'][connection.topic] = connection.msgcount
        wanted = [c for c in reader.connections
                  if c.topic in TOPICS and c.msgtype == TOPICS[c.topic]]
        total = sum(c.msgcount for c in wanted)
        done = 0
        try:
            for connection in wanted:               # one topic at a time: a tight loop
                raws, times = out['raws'][connection.topic], out['times'][connection.topic]
                for _, timestamp, raw in reader.messages(connections=[connection]):
                    raws.append(raw)
                    times.append(timestamp)
                    done += 1
                    if progress is not None and not done % 100_000:
                        progress(done, total)
        except Exception as exc:  # noqa: B902 - a damaged file: keep what was read
            note.append(f'reading stopped after {done} of {total} messages: {exc}')
        if progress is not None:
            progress(done, total)
    return out, note


def gaps(t: np.ndarray, factor: float = 5.0) -> List[str]:
    """Describe gaps in a stamp sequence longer than ``factor`` median periods."""
    if t.size < 3:
        return []
    dt = np.diff(t)
    period = float(np.median(dt))
    found = np.nonzero(dt > factor * period)[0] if period > 0 else []
    return [f'gap of {dt[i]:.3f} s in /joint_states after t = {t[i]:.3f} s' for i in found[:10]]


def read_run(path, progress: Optional[Callable[[int, int], None]] = None) -> RunData:
    """
    Read one bag into a RunData.

    Raises
    ------
    BagError
        Missing path, not a bag, unreadable, or no /joint_states.

    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'no such bag: {path}')
    if not path.is_dir():
        raise BagError(f'{path} is not a bag folder (rosbag2 bags are folders)')
    if not (path / 'metadata.yaml').is_file():
        data, damage = read_storage(path)
        damage.insert(0, 'no metadata.yaml (the recorder did not close the bag): '
                         'salvaged its storage files')
    else:
        data = None
        if list(path.glob('*.mcap')) and not list(path.glob('*.db3')):
            # a finished MCAP bag: one pass over the file (much faster than AnyReader);
            # what that pass does not handle (e.g. lz4 chunks) goes to rosbags
            try:
                data, damage = read_storage(path, progress=progress)
            except BagError:
                data = None
        if data is None:
            try:
                data, damage = _read_complete(path, progress)
            except Exception as exc:  # noqa: B902 - rosbags raises several types for bad bags
                data, damage = read_storage(path)
                damage.insert(0, f'rosbags could not open the bag ({exc}); salvaged its files')
    raws, receive, counts = data['raws'], data['times'], data['counts']
    if not raws['/joint_states']:
        why = f' ({"; ".join(damage)})' if damage else ''
        raise BagError(f'bag {path} has no /joint_states (sensor_msgs/msg/JointState) '
                       f'messages{why}')
    stamps, names, arrays = decode_joint_states(raws['/joint_states'])
    run = RunData(path, names, stamps * 1e-9, arrays['position'], arrays['velocity'],
                  arrays['effort'], messages=counts, settings=_custom_settings(path),
                  damage=damage)
    run.damage.extend(gaps(run.t))
    bad = ~np.isfinite(run.q).all(axis=1)
    if bad.any():
        run.damage.append(f'{int(bad.sum())} /joint_states messages with other joint names '
                          'or non-finite positions were skipped')
        keep = ~bad
        run.t, run.q, run.qd, run.effort = run.t[keep], run.q[keep], run.qd[keep], run.effort[keep]
    if raws['/flma/reference']:
        ref_stamps, ref_names, ref = decode_joint_states(raws['/flma/reference'])
        order = _order(ref_names, names)
        if order is None:
            raise BagError(f'bag {path}: /flma/reference names {ref_names} do not match '
                           f'/joint_states names {names}')
        run.reference_t = ref_stamps * 1e-9
        run.reference = ref['position'][:, order]
        run.reference_velocity = ref['velocity'][:, order]
    if raws['/effort_controller/commands']:
        run.command_t = np.asarray(receive['/effort_controller/commands']) * 1e-9
        run.command = decode_float_arrays(raws['/effort_controller/commands'])
    return run
