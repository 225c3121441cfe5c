"""
CDR decoding of sensor_msgs/JointState and std_msgs/Float64MultiArray, fast.

Messages whose bytes share one layout (the same joint names, frame id and
array lengths) are decoded together with numpy views over their joined
bytes. Up to ``MAX_LAYOUTS`` layouts are batched this way (an arm and a
gripper publishing on one topic are two); any other message goes to
rosbags' ``deserialize_cdr`` (``flma_ros.bag.typestore``). Joints are mapped
by name.
"""

from enum import IntEnum
import struct
from typing import Callable, List, NamedTuple, Optional, Sequence

from flma_ros.bag.errors import BagError
from flma_ros.bag.typestore import TYPESTORE
from flma_ros.ros.topics import FLOAT64_ARRAY_TYPE, JOINT_STATE_TYPE
import numpy as np

#: layouts batched with numpy before the rest falls back to deserialize_cdr
MAX_LAYOUTS = 16
ARRAYS = ('position', 'velocity', 'effort')


class CdrError(BagError):
    """Bytes that are not the expected little-endian CDR message."""


class Field(NamedTuple):
    """Where a float64 array lies in a message: byte offset and element count."""

    offset: int
    count: int


class JointStateLayout(NamedTuple):
    """The layout of one serialized JointState."""

    names: List[str]
    position: Field
    velocity: Field
    effort: Field
    mask: np.ndarray            # True on the bytes that vary: stamp and array values


class FloatArrayLayout(NamedTuple):
    """The layout of one serialized Float64MultiArray."""

    data: Field
    mask: np.ndarray


class Status(IntEnum):
    """What became of one JointState message."""

    USED = 0                    # it has every selected joint
    OTHER_JOINTS = 1            # it has none of them (another device on the topic)
    MISSING_JOINTS = 2          # it has some of them, not all
    BAD_ARRAYS = 3              # repeated names, or positions not one per name
    UNREADABLE = 4              # not a JointState


class JointStates(NamedTuple):
    """Decoded JointState messages, in message order, joints in ``joints`` order."""

    stamps: np.ndarray          # int64 ns (0 where unreadable)
    joints: List[str]
    position: np.ndarray        # (n, len(joints)); nan unless status is USED
    velocity: np.ndarray        # nan also where a message has no velocities
    effort: np.ndarray          # nan also where a message has no efforts
    status: np.ndarray          # Status per message (int8)
    first_names: List[str]      # the names of the first readable message
    other_names: List[str]      # names in messages with none of the selected (sorted, <= 20)
    unselected_names: List[str]  # names beside the selected ones in USED messages (<= 20)


def _align(pos: int, n: int) -> int:
    return 4 + ((pos - 4 + n - 1) // n) * n


def _u32(raw: bytes, pos: int) -> int:
    return struct.unpack_from('<I', raw, pos)[0]


def joint_state_layout(raw: bytes) -> JointStateLayout:
    """Return the layout of a little-endian JointState; raise CdrError for anything else."""
    try:
        if len(raw) < 16 or raw[1] != 1:
            raise CdrError('not little-endian CDR')
        pos = 12 + 4 + _u32(raw, 12)                     # stamp, frame_id
        pos = _align(pos, 4)
        count = _u32(raw, pos)
        pos += 4
        if count > len(raw):
            raise CdrError('truncated JointState')
        names = []
        for _ in range(count):
            pos = _align(pos, 4)
            length = _u32(raw, pos)
            names.append(raw[pos + 4:pos + 4 + length - 1].decode())
            pos += 4 + length
        fields = []
        for _ in ARRAYS:
            pos = _align(pos, 4)
            count = _u32(raw, pos)
            pos += 4
            if count:
                pos = _align(pos, 8)
            fields.append(Field(pos, count))
            pos += 8 * count
    except (struct.error, UnicodeDecodeError) as exc:
        raise CdrError(f'unreadable JointState: {exc}') from exc
    if pos > len(raw):
        raise CdrError('truncated JointState')
    mask = np.zeros(len(raw), dtype=bool)
    mask[4:12] = True
    for offset, count in fields:
        mask[offset:offset + 8 * count] = True
    return JointStateLayout(names, *fields, mask)


def float_array_layout(raw: bytes) -> FloatArrayLayout:
    """Return the layout of a little-endian Float64MultiArray; raise CdrError otherwise."""
    try:
        if len(raw) < 12 or raw[1] != 1:
            raise CdrError('not little-endian CDR')
        pos = 4
        dims = _u32(raw, pos)
        pos += 4
        if dims > len(raw):
            raise CdrError('truncated Float64MultiArray')
        for _ in range(dims):
            pos = _align(pos, 4)
            pos += 4 + _u32(raw, pos)                       # label
            pos = _align(pos, 4) + 8                        # size, stride
        pos = _align(pos, 4) + 4                            # data_offset
        count = _u32(raw, pos)
    except struct.error as exc:
        raise CdrError(f'unreadable Float64MultiArray: {exc}') from exc
    pos += 4
    if count:
        pos = _align(pos, 8)
    if pos + 8 * count > len(raw):
        raise CdrError('truncated Float64MultiArray')
    mask = np.zeros(len(raw), dtype=bool)
    mask[pos:pos + 8 * count] = True
    return FloatArrayLayout(Field(pos, count), mask)


class _Group(NamedTuple):
    index: np.ndarray           # message indices
    block: np.ndarray           # (len(index), message length) uint8
    layout: NamedTuple


def _groups(raws: List[bytes], layout: Callable):
    """
    Split messages into groups of one layout each (at most MAX_LAYOUTS) and the rest.

    Returns (groups, indices of the rest).
    """
    lengths = np.fromiter(map(len, raws), dtype=np.int64, count=len(raws))
    remaining = np.arange(len(raws))
    groups, rest = [], []
    attempts = 0
    while remaining.size and attempts < MAX_LAYOUTS:
        attempts += 1
        first = int(remaining[0])
        try:
            info = layout(raws[first])
        except CdrError:
            rest.append(first)
            remaining = remaining[1:]
            continue
        same = lengths[remaining] == len(raws[first])
        candidates = remaining[same]
        joined = b''.join(raws) if candidates.size == len(raws) else \
            b''.join([raws[i] for i in candidates])
        block = np.frombuffer(joined, dtype=np.uint8).reshape(candidates.size, len(raws[first]))
        template = np.frombuffer(raws[first], np.uint8)
        matches = np.ones(candidates.size, dtype=bool)
        # compare the structure bytes (names, lengths, ...) run by run, without copying
        edges = np.flatnonzero(np.diff(np.concatenate([[1], info.mask.view(np.int8), [1]])))
        for start, stop in zip(edges[0::2], edges[1::2]):
            kind = f'V{stop - start}'              # each run compared as one raw-bytes item
            matches &= (block[:, start:stop].view(kind)[:, 0]
                        == template[start:stop].view(kind)[0])
        if not matches.all():
            block = block[matches]
        groups.append(_Group(candidates[matches], block, info))
        same[same] = matches
        remaining = remaining[~same]
    return groups, np.concatenate([np.asarray(rest, dtype=np.int64), remaining])


def _values(block: np.ndarray, where: Field) -> np.ndarray:
    return block[:, where.offset:where.offset + 8 * where.count].view('<f8')


def _stamps(block: np.ndarray) -> np.ndarray:
    sec = block[:, 4:8].view('<i4')[:, 0].astype(np.int64)
    nsec = block[:, 8:12].view('<u4')[:, 0].astype(np.int64)
    return sec * 1_000_000_000 + nsec


def _classify(names: Sequence[str], joints: Sequence[str], position_count: int):
    """Return (Status, column order) of a message with ``names`` for the selected joints."""
    if len(set(names)) != len(names) or position_count != len(names):
        return Status.BAD_ARRAYS, None
    where = {name: i for i, name in enumerate(names)}
    present = [j for j in joints if j in where]
    if not present:
        return Status.OTHER_JOINTS, None
    if len(present) < len(joints):
        return Status.MISSING_JOINTS, None
    return Status.USED, np.array([where[j] for j in joints], dtype=np.intp)


def decode_joint_states(raws: Sequence[bytes],
                        joints: Optional[Sequence[str]] = None) -> JointStates:
    """
    Decode JointState messages for the selected joints (default: the first message's).

    A message with every selected joint (in any order, other joints beside
    them) is USED; the others are classified by Status and left nan.
    """
    raws = list(raws)
    n = len(raws)
    groups, rest = _groups(raws, joint_state_layout) if n else ([], np.zeros(0, np.int64))

    def slow(raw):
        try:
            msg = TYPESTORE.deserialize_cdr(raw, JOINT_STATE_TYPE)
            names = [str(name) for name in msg.name]
        except Exception:  # noqa: B902 - a corrupt message: unreadable, not fatal
            return None
        return msg, names

    slow_msgs = [slow(raws[i]) for i in rest]
    firsts = [(int(g.index[0]), g.layout.names) for g in groups if g.index.size]
    firsts += [(int(i), m[1]) for i, m in zip(rest, slow_msgs) if m is not None]
    first_names = min(firsts)[1] if firsts else []
    joints = list(first_names if joints is None else joints)
    width = len(joints)
    stamps = np.zeros(n, dtype=np.int64)
    arrays = {name: np.full((n, width), np.nan) for name in ARRAYS}
    status = np.full(n, Status.UNREADABLE, dtype=np.int8)
    selected = set(joints)
    others, beside = set(), set()

    def seen(kind, names):
        if kind == Status.OTHER_JOINTS:
            others.update(names)
        elif kind == Status.USED:
            beside.update(name for name in names if name not in selected)

    for group in groups:
        layout = group.layout
        stamps[group.index] = _stamps(group.block)
        kind, order = _classify(layout.names, joints, layout.position.count)
        status[group.index] = kind
        seen(kind, layout.names)
        if kind != Status.USED:
            continue
        for name in ARRAYS:
            where = getattr(layout, name)
            if where.count == len(layout.names):
                arrays[name][group.index] = _values(group.block, where)[:, order]
    for i, decoded in zip(rest, slow_msgs):
        if decoded is None:
            continue
        msg, names = decoded
        stamps[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        kind, order = _classify(names, joints, len(msg.position))
        status[i] = kind
        seen(kind, names)
        if kind != Status.USED:
            continue
        for name in ARRAYS:
            values = np.asarray(getattr(msg, name), dtype=float)
            if values.size == len(names):
                arrays[name][i] = values[order]
    return JointStates(stamps, joints, arrays['position'], arrays['velocity'], arrays['effort'],
                       status, list(first_names), sorted(others)[:20], sorted(beside)[:20])


def decode_float_arrays(raws: Sequence[bytes]) -> np.ndarray:
    """Return the data of Float64MultiArray messages, (n, width of the first); nan otherwise."""
    raws = list(raws)
    if not raws:
        return np.zeros((0, 0))
    groups, rest = _groups(raws, float_array_layout)

    def slow(raw):
        try:
            return np.asarray(TYPESTORE.deserialize_cdr(raw, FLOAT64_ARRAY_TYPE).data,
                              dtype=float)
        except Exception:  # noqa: B902 - a corrupt message: unreadable, not fatal
            return None

    slow_values = [slow(raws[i]) for i in rest]
    firsts = [(int(g.index[0]), g.layout.data.count) for g in groups if g.index.size]
    firsts += [(int(i), v.size) for i, v in zip(rest, slow_values) if v is not None]
    width = min(firsts)[1] if firsts else 0
    out = np.full((len(raws), width), np.nan)
    for group in groups:
        if group.layout.data.count == width:
            out[group.index] = _values(group.block, group.layout.data)
    for i, values in zip(rest, slow_values):
        if values is not None and values.size == width:
            out[i] = values
    return out


def decode_string(raw: bytes) -> str:
    """Return the text of a std_msgs/String message (CDR: header, uint32 length, bytes, NUL)."""
    if len(raw) < 8:
        raise CdrError('a std_msgs/String message shorter than its header')
    size = _u32(raw, 4)
    if size < 1 or 8 + size > len(raw):
        raise CdrError('a std_msgs/String message whose length does not fit')
    try:
        return raw[8:8 + size - 1].decode('utf-8')
    except UnicodeDecodeError as exc:
        raise CdrError(f'a std_msgs/String message that is not UTF-8 ({exc})') from None


def decode_joint_errors(raws: Sequence[bytes], joints: Sequence[str]):
    """
    Return (e, eta) of /flma/joint_tracking_error Float64MultiArray messages for ``joints``.

    The layout names the rows (``JOINT_ERROR_QUANTITIES``) and the joints;
    a message without all of ``joints``, or not so labelled, gives nan rows.
    """
    n = len(joints)
    e, eta = np.full((len(raws), n), np.nan), np.full((len(raws), n), np.nan)
    for i, raw in enumerate(raws):
        try:
            msg = TYPESTORE.deserialize_cdr(raw, FLOAT64_ARRAY_TYPE)
            rows, columns = msg.layout.dim
            quantities, names = rows.label.split(','), columns.label.split(',')
            data = np.asarray(msg.data, dtype=float).reshape(len(quantities), len(names))
            at = [names.index(name) for name in joints]
            e[i], eta[i] = data[quantities.index('e'), at], data[quantities.index('eta'), at]
        except Exception:  # noqa: B902 - not this layout, or corrupt: a nan row
            continue
    return e, eta
