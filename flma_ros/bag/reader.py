"""
Read a rosbag2 bag (mcap or sqlite3) into one run of arrays, fast.

``read_run`` reads the state topic (default /joint_states, required),
/flma/reference and /effort_controller/commands (optional) of any rosbag2
bag, selects joints by name, and puts every time on one base: seconds from
the run's first state, from the message stamps. ``bag_info`` returns what
``ros2 bag info`` prints. The storage files are read by
``flma_ros.bag.storage`` (finished or not, with or without metadata.yaml),
the messages decoded by ``flma_ros.bag.cdr``.
"""

from dataclasses import dataclass, field
from datetime import datetime
import json
import math
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

from flma_ros.bag import cdr as bag_cdr
from flma_ros.bag.cdr import decode_float_arrays, Status
from flma_ros.bag.contents import ProgressCallback, StorageContents, StorageError, TopicMessages
from flma_ros.bag.errors import BagError
from flma_ros.bag.metadata import (BagSettings, Metadata, MetadataError, parse_settings,
                                   read_metadata, TopicInfo)
from flma_ros.bag.repeats import drop_repeats
from flma_ros.bag.storage import read_storage, storage_files, storage_kind
from flma_ros.bag.trajectory import trajectory_points, TRAJECTORY_TYPE
from flma_ros.bag.typestore import TYPESTORE
from flma_ros.ros.topics import (COMMANDS, CONTROLLER_SETTINGS, FLOAT64_ARRAY_TYPE,
                                 JOINT_STATE_TYPE, JOINT_STATES, JOINT_TRACKING_ERROR,
                                 REFERENCE, STRING_TYPE)
import numpy as np

#: the topics read beside the states and the reference when the bag has them
OPTIONAL = {COMMANDS: FLOAT64_ARRAY_TYPE, CONTROLLER_SETTINGS: STRING_TYPE,
            JOINT_TRACKING_ERROR: (FLOAT64_ARRAY_TYPE, JOINT_STATE_TYPE)}
#: a gap is a step between states longer than this many median periods
GAP_FACTOR = 5.0


@dataclass(frozen=True)
class Selection:
    """Which states of a bag make the run."""

    topic: str = JOINT_STATES
    joints: Optional[Tuple[str, ...]] = None     # default: the metadata's, else the first state's
    start: Optional[float] = None                # s on ``time_base``
    end: Optional[float] = None
    #: 'first': s from the run's first state; 'stamp': the bag's own stamps (s since the epoch,
    #: or since the simulation's start for a bag of simulation time)
    time_base: str = 'first'
    #: the topic of the desired positions (sensor_msgs/JointState), paired by stamp
    reference_topic: str = REFERENCE


class SettingsVersion(NamedTuple):
    """One /flma/controller_settings message of the bag: what the controller ran from ``t``."""

    t: float                    # [s] the first state after it was recorded (0: from the start)
    settings: dict              # the JSON object as published


class Gap(NamedTuple):
    """A step between consecutive states longer than GAP_FACTOR median periods."""

    after: float                # t of the state before it [s]
    length: float               # [s]


class Reference(NamedTuple):
    """The bag's /flma/reference, decoded for the run's joints."""

    stamps: np.ndarray          # int64 ns of the usable messages
    position: np.ndarray
    velocity: np.ndarray
    names: List[str]            # the first message's names
    messages: int
    interpolate: bool = False   # trajectory points: interpolated at the states, not paired


class MonitorErrors(NamedTuple):
    """What the monitor published on /flma/joint_tracking_error, for the run's joints."""

    form: str                   # the message type: the current one, or the JointState of old
    stamps: np.ndarray          # int64 ns: JointState's stamps, else the log times (the
    e: np.ndarray               # monitor logs them at the state's stamp); e = sigma - y
    eta: np.ndarray             # theta - y
    messages: int


class Torques(NamedTuple):
    """The torques of a run, on the run's time base."""

    source: str                 # the commands topic, or 'JointState.effort'
    t: np.ndarray               # [s] of each torque: the state it answers
    values: np.ndarray          # (K, joints)
    per_state: np.ndarray       # (states, joints): the last torque answering each state, or nan
    pairing: str                # how commands were matched to states


@dataclass(frozen=True)
class Run:
    """One recorded run: arrays in ``joint_names`` order, times in s from its first state."""

    path: Path
    topic: str
    joint_names: Tuple[str, ...]
    joints_source: str
    stamps: np.ndarray          # int64 ns of each state
    t0: int                     # stamp [ns] of the run's first state: t = 0
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray
    reference: Optional[Reference]
    torques: Optional[Torques]
    messages: Dict[str, int]
    storage: str
    settings: BagSettings
    gaps: Tuple[Gap, ...] = ()
    notes: Tuple[str, ...] = ()             # normal facts worth saying (other joints, ...)
    damage: Tuple[str, ...] = ()            # what was wrong with the bag, and what was done
    window: Tuple[float, float] = (0.0, 0.0)
    #: every version of /flma/controller_settings recorded, in order (empty: none)
    settings_versions: Tuple[SettingsVersion, ...] = ()
    reference_topic: str = REFERENCE
    monitor_errors: Optional[MonitorErrors] = None


# -- reading the storage -----------------------------------------------------------

def _check_folder(path: Path):
    if not path.exists():
        raise BagError(f'no such bag: {path}')
    if not path.is_dir():
        raise BagError(f'{path} is not a bag folder (rosbag2 bags are folders)')


def _salvage(path: Path, wanted, progress: ProgressCallback, reason: str,
             action: str) -> StorageContents:
    """Read the storage files without metadata; the damage note gives the reason and the action."""
    try:
        contents = read_storage(path, wanted, progress)
    except StorageError as exc:
        raise BagError(f'{path}: {reason}, and its storage files cannot be read either: '
                       f'{exc}') from exc
    contents.damage.insert(0, f'{reason}: {action}')
    return contents


class OpenedBag(NamedTuple):
    """A bag's metadata (None when unusable) and what its storage files hold."""

    metadata: Optional[Metadata]
    contents: StorageContents


def read_contents(path: Path, wanted=None, progress: ProgressCallback = None) -> OpenedBag:
    """
    Return the metadata and the wanted topics of a bag folder.

    Every bag is read the same way, by ``flma_ros.bag.storage``; without a
    usable metadata.yaml, the damage notes say so.
    """
    path = Path(path)
    _check_folder(path)
    try:
        metadata = read_metadata(path)
    except MetadataError as exc:
        if not storage_files(path):
            raise BagError(f'{path}: {exc}, and it has no .mcap or .db3 file') from exc
        return OpenedBag(None, _salvage(path, wanted, progress, str(exc),
                                        'read the storage files directly'))
    if metadata is None:
        if not storage_files(path):
            raise BagError(f'{path} has no metadata.yaml and no .mcap or .db3 file: '
                           'not a rosbag2 bag')
        return OpenedBag(None, _salvage(path, wanted, progress, 'no metadata.yaml (the '
                                        'recorder did not close the bag)',
                                        'salvaged its storage files'))
    try:
        return OpenedBag(metadata, read_storage(path, wanted, progress,
                                                compression=metadata.compression))
    except StorageError as exc:
        raise BagError(f'{path}: {exc}') from exc


# -- assembling a run ------------------------------------------------------------

def gaps(t: np.ndarray, factor: float = GAP_FACTOR) -> List[Gap]:
    """Return the steps of a stamp sequence longer than ``factor`` median periods."""
    if t.size < 3:
        return []
    dt = np.diff(t)
    period = float(np.median(dt))
    found = np.nonzero(dt > factor * period)[0] if period > 0 else []
    return [Gap(float(t[i]), float(dt[i])) for i in found]


def _names(names: Sequence[str], limit: int = 8) -> str:
    shown = ', '.join(names[:limit])
    return shown + (f' and {len(names) - limit} more' if len(names) > limit else '')


def _decode_states(path: Path, topic: str, messages: TopicMessages, joints, settings):
    """Decode the states for the chosen joints; return (decoded, joints source, damage)."""
    damage = []
    if joints is not None:
        decoded = bag_cdr.decode_joint_states(messages.raws, joints)
        if not (decoded.status == Status.USED).any():
            seen = sorted(set(decoded.first_names) | set(decoded.other_names)
                          | set(decoded.unselected_names))
            raise BagError(f'bag {path}: no {topic} message has all of the joints '
                           f'{_names(list(joints))} (the topic has {_names(seen) or "none"})')
        return decoded, '--joints', damage
    if settings.get('joint_names'):
        decoded = bag_cdr.decode_joint_states(messages.raws, settings.get('joint_names'))
        if (decoded.status == Status.USED).any():
            return decoded, "the bag's flma_ros metadata", damage
        damage.append(f"the metadata's joint_names ({_names(settings.get('joint_names'))}) "
                      f"match no {topic} message: used the first message's joints")
    decoded = bag_cdr.decode_joint_states(messages.raws)
    return decoded, f'the first {topic} message', damage


def _status_notes(topic: str, decoded, finite: np.ndarray):
    notes, damage = [], []
    status = decoded.status
    other = int((status == Status.OTHER_JOINTS).sum())
    if other:
        notes.append(f'{other} {topic} messages carry only other joints '
                     f'({_names(decoded.other_names)}): counted, not used')
    if decoded.unselected_names:
        notes.append(f'{topic} also carries the joints {_names(decoded.unselected_names)}: '
                     'not selected (--joints selects)')
    for kind, what in ((Status.MISSING_JOINTS, 'lack some of the selected joints'),
                       (Status.BAD_ARRAYS, 'repeat a joint name or do not have one position '
                        'per name'),
                       (Status.UNREADABLE, 'are not readable JointState messages')):
        count = int((status == kind).sum())
        if count:
            damage.append(f'{count} {topic} messages {what}: skipped')
    nonfinite = int(((status == Status.USED) & ~finite).sum())
    if nonfinite:
        damage.append(f'{nonfinite} {topic} messages with non-finite positions: skipped')
    return notes, damage


def _command_columns(width: int, joints: Sequence[str], settings: BagSettings):
    """Return (columns of the commands for the joints, or None, and a note)."""
    names = settings.get('joint_names')
    if names and width == len(names) and all(j in names for j in joints):
        return [names.index(j) for j in joints], ''
    if width == len(joints):
        return list(range(width)), ''
    return None, (f'{COMMANDS} has {width} values per message for {len(joints)} joints '
                  'and the bag names no joint order for them: not used')


def _pair_commands(command_log: np.ndarray, state_log: np.ndarray):
    """
    Return (state row of each command, or -1, and how they were paired).

    A command answers the latest state logged at or before it, when both
    topics' log times are on one clock; otherwise the k-th command answers
    the k-th state.
    """
    lo, hi = state_log.min() - 1_000_000_000, state_log.max() + 1_000_000_000
    if np.mean((command_log >= lo) & (command_log <= hi)) >= 0.9:
        order = np.argsort(state_log, kind='stable')
        at = np.searchsorted(state_log[order], command_log, side='right') - 1
        rows = np.where(at >= 0, order[np.maximum(at, 0)], -1)
        return rows, 'each command answers the latest state logged at or before it'
    rows = np.arange(command_log.size)
    rows[rows >= state_log.size] = -1
    return rows, ('by order (the k-th command answers the k-th state): the log times of the '
                  'commands and of the states are on different clocks')


def _torques(contents: StorageContents, joints, settings, t, state_log, effort):
    """Return (Torques or None, notes, damage)."""
    notes, damage = [], []
    commands = contents.topics.get(COMMANDS)
    if commands is not None and commands.raws:
        values = decode_float_arrays(commands.raws)
        columns, note = _command_columns(values.shape[1], joints, settings)
        if columns is None:
            notes.append(note)
        else:
            values = values[:, columns]
            log = np.asarray(commands.log_times, dtype=np.int64)
            finite = np.isfinite(values).all(axis=1)
            if not finite.all():
                damage.append(f'{int((~finite).sum())} {COMMANDS} messages unreadable or '
                              'non-finite: skipped')
            rows, pairing = _pair_commands(log, state_log)
            keep = finite & (rows >= 0)
            unpaired = int((finite & (rows < 0)).sum())
            if unpaired:
                notes.append(f'{unpaired} commands came before the first state (or after the '
                             'last, when paired by order): left out')
            if keep.any():
                rows, values = rows[keep], values[keep]
                order = np.argsort(rows, kind='stable')
                rows, values = rows[order], values[order]
                per_state = np.full((t.size, len(joints)), np.nan)
                per_state[rows] = values                  # the last answer wins
                repeated = int(rows.size - np.unique(rows).size)
                if repeated:
                    notes.append(f'{repeated} commands answered a state another command had '
                                 'answered (per state, the last is kept)')
                return Torques(COMMANDS, t[rows], values, per_state, pairing), notes, damage
    if effort.size and np.isfinite(effort).all():
        return Torques('JointState.effort', t, effort, effort, "the state's own effort"), \
            notes, damage
    return None, notes, damage


def _reference(contents: StorageContents, joints, topic: str) -> Optional[Reference]:
    messages = contents.topics.get(topic)
    if messages is None or not messages.raws:
        return None
    if messages.msgtype == TRAJECTORY_TYPE:
        points = trajectory_points(messages.raws, messages.log_times, joints)
        if points is None:
            return Reference(np.zeros(0, np.int64), np.zeros((0, len(joints))),
                             np.zeros((0, len(joints))), [], len(messages.raws), True)
        return Reference(points.stamps, points.position, np.full(points.position.shape, np.nan),
                         points.names, points.messages, True)
    decoded = bag_cdr.decode_joint_states(messages.raws, joints)
    usable = (decoded.status == Status.USED) & np.isfinite(decoded.position).all(axis=1)
    return Reference(decoded.stamps[usable], decoded.position[usable], decoded.velocity[usable],
                     decoded.first_names, len(messages.raws))


def _monitor_errors(contents: StorageContents, joints) -> Optional[MonitorErrors]:
    """Return the monitor's per-joint errors in either form (JointState until 2026-12-18)."""
    messages = contents.topics.get(JOINT_TRACKING_ERROR)
    if messages is None or not messages.raws:
        return None
    if messages.msgtype == JOINT_STATE_TYPE:        # position = sigma - y, velocity = theta - y
        decoded = bag_cdr.decode_joint_states(messages.raws, joints)
        usable = decoded.status == Status.USED
        return MonitorErrors('sensor_msgs/JointState (position = sigma - y, velocity = theta '
                             '- y; before 2026-12-18)', decoded.stamps[usable],
                             decoded.position[usable], decoded.velocity[usable],
                             len(messages.raws))
    e, eta = bag_cdr.decode_joint_errors(messages.raws, joints)
    usable = np.isfinite(e).all(axis=1)
    stamps = np.asarray(messages.log_times, dtype=np.int64)
    return MonitorErrors(f'{FLOAT64_ARRAY_TYPE} (labelled layout)', stamps[usable], e[usable],
                         eta[usable], len(messages.raws))


def _window(selection: Selection, t: np.ndarray, t0: int):
    """Return the window on the run's time base (s from its first state), and its states."""
    shift = t0 / 1e9 if selection.time_base == 'stamp' else 0.0
    start = 0.0 if selection.start is None else selection.start - shift
    end = float(t[-1]) if selection.end is None else selection.end - shift
    return start, end, (t >= start) & (t <= end)


def _window_text(selection: Selection, start: float, end: float, t0: int) -> str:
    if selection.time_base == 'stamp':
        return (f'the window [{selection.start if selection.start is not None else "-"}, '
                f'{selection.end if selection.end is not None else "-"}] s of the stamps '
                f'(the first state is stamped {t0 / 1e9:.9f} s)')
    return (f'the window [{start:g}, {end:g}] s from the first state (give --time-base '
            'stamp for times in the stamps)')


def _settings_versions(contents: StorageContents, t: np.ndarray, log: np.ndarray):
    """Return the controller's settings versions, each from the first state recorded after."""
    messages = contents.topics.get(CONTROLLER_SETTINGS)
    if messages is None:
        return (), []
    versions, damage = [], []
    order = np.argsort(messages.log_times, kind='stable')
    for n, i in enumerate(order):
        try:
            settings = json.loads(bag_cdr.decode_string(messages.raws[i]))
        except (ValueError, BagError):
            damage.append(f'a {CONTROLLER_SETTINGS} message is not a JSON object: skipped')
            continue
        if not isinstance(settings, dict):
            damage.append(f'a {CONTROLLER_SETTINGS} message is not a JSON object: skipped')
            continue
        after = np.nonzero(log > messages.log_times[i])[0]
        start = 0.0 if not versions else (float(t[after[0]]) if after.size else math.inf)
        versions.append(SettingsVersion(start, settings))
    return tuple(versions), damage


def _joints_asked(selection: Selection, contents: StorageContents, states: TopicMessages):
    """Return (joints, source) of --joints or of the user's reference topic, else (None, '')."""
    if selection.joints is not None:
        return selection.joints, '--joints'
    desired = contents.topics.get(selection.reference_topic)
    if selection.reference_topic == REFERENCE or not desired or not desired.raws:
        return None, ''
    # a reference topic of the user's: its joints are the ones it gives a reference for, in
    # the states' order
    named = set(TYPESTORE.deserialize_cdr(desired.raws[0], TRAJECTORY_TYPE).joint_names
                if desired.msgtype == TRAJECTORY_TYPE
                else bag_cdr.decode_joint_states(desired.raws[:1]).first_names)
    first = bag_cdr.decode_joint_states(states.raws[:1]).first_names
    joints = tuple(n for n in first if n in named) or tuple(sorted(named))
    return (joints, f'the first {selection.reference_topic} message') if joints else (None, '')


def _no_states(path: Path, topic: str, contents: StorageContents, damage) -> BagError:
    """Return the error of a bag without states on ``topic``, naming its JointState topics."""
    why = f' ({"; ".join(damage)})' if damage else ''
    kind = contents.types.get(topic)
    if kind and kind != JOINT_STATE_TYPE:
        return BagError(f'bag {path}: {topic} is {kind}, not {JOINT_STATE_TYPE}')
    others = sorted(name for name, kind in contents.types.items() if kind == JOINT_STATE_TYPE)
    hint = f'; its {JOINT_STATE_TYPE} topics: {", ".join(others)} (--topic)' if others else ''
    return BagError(f'bag {path} has no {topic} ({JOINT_STATE_TYPE}) messages{why}{hint}')


def read_run(path, selection: Selection = Selection(),
             progress: ProgressCallback = None) -> Run:
    """
    Read one bag into a Run.

    Raises
    ------
    BagError
        Missing path, not a bag, unreadable, no states, no selected joints,
        or fewer than 2 states in the window.

    """
    path = Path(path)
    topic = selection.topic
    wanted = {**OPTIONAL, selection.reference_topic: (JOINT_STATE_TYPE, TRAJECTORY_TYPE),
              topic: JOINT_STATE_TYPE}
    metadata, contents = read_contents(path, wanted, progress)
    settings, problems = parse_settings(metadata.custom if metadata else {})
    damage = contents.damage + problems
    states = contents.topics.get(topic)
    if states is None or not states.raws:
        raise _no_states(path, topic, contents, damage)
    joints, joints_source = _joints_asked(selection, contents, states)
    decoded, source, more = _decode_states(path, topic, states, joints, settings)
    joints_source = joints_source or source
    damage += more
    joints = decoded.joints
    finite = np.isfinite(decoded.position).all(axis=1)
    notes, more = _status_notes(topic, decoded, finite)
    damage += more
    used = (decoded.status == Status.USED) & finite
    stamps = decoded.stamps[used]
    log = np.asarray(states.log_times, dtype=np.int64)[used]
    q, qd, effort = decoded.position[used], decoded.velocity[used], decoded.effort[used]
    if stamps.size >= 2 and (stamps == stamps[0]).all():
        damage.append(f'all {stamps.size} states have the same stamp ({stamps[0]} ns): '
                      "used the bag's log times instead")
        stamps = log.copy()
    backwards = int((np.diff(stamps) < 0).sum())
    if backwards:
        damage.append(f'{topic} stamps go backwards {backwards} times: the states were sorted '
                      'by stamp')
        order = np.argsort(stamps, kind='stable')
        stamps, log, q, qd, effort = stamps[order], log[order], q[order], qd[order], effort[order]
    stamps, log, q, qd, effort = drop_repeats((stamps, log, q, qd, effort), notes, damage)
    if stamps.size < 2:
        raise BagError(f'bag {path}: fewer than 2 usable {topic} states'
                       + (f' ({"; ".join(damage)})' if damage else ''))
    t0 = int(stamps[0])
    t = (stamps - t0) / 1e9          # division: whole milliseconds stay exact
    torques, more_notes, more = _torques(contents, joints, settings, t, log, effort)
    notes += more_notes
    damage += more
    versions, more = _settings_versions(contents, t, log)
    damage += more
    start, end, inside = _window(selection, t, t0)
    if inside.sum() < 2:
        raise BagError(f'bag {path}: {_window_text(selection, start, end, t0)} holds '
                       f'{int(inside.sum())} states (the run lasts {t[-1]:.6g} s)')
    if not inside.all():
        stamps, t, q, qd, effort = stamps[inside], t[inside], q[inside], qd[inside], \
            effort[inside]
        if torques is not None:
            chosen = (torques.t >= start) & (torques.t <= end)
            torques = torques._replace(t=torques.t[chosen], values=torques.values[chosen],
                                       per_state=torques.per_state[inside])
    found = gaps(t)
    damage += [f'gap of {g.length:.6g} s in {topic} after t = {g.after:.6g} s' for g in found[:10]]
    if len(found) > 10:
        damage.append(f'{len(found) - 10} more gaps in {topic}')
    storage = metadata.storage if metadata else storage_kind(storage_files(path))
    return Run(path, topic, tuple(joints), joints_source, stamps, t0, t, q, qd, effort,
               _reference(contents, joints, selection.reference_topic), torques,
               dict(contents.counts), storage, settings, tuple(found), tuple(notes),
               tuple(damage), (start, end), versions, selection.reference_topic,
               _monitor_errors(contents, joints))


# -- ros2 bag info -------------------------------------------------------------------

@dataclass(frozen=True)
class BagInfo:
    """What ``ros2 bag info`` shows of a bag."""

    path: Path
    files: Tuple[Tuple[str, int], ...]        # (name, bytes)
    storage: str
    ros_distro: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: Tuple[TopicInfo, ...]
    damage: Tuple[str, ...] = field(default_factory=tuple)


def bag_info(path) -> BagInfo:
    """Return a bag's info: from metadata.yaml, or from a scan of its storage files."""
    path = Path(path)
    _check_folder(path)
    try:
        metadata = read_metadata(path)
        why = 'no metadata.yaml (the recorder did not close the bag): scanned the storage files'
    except MetadataError as exc:
        metadata, why = None, f'{exc}: scanned the storage files'
    files = tuple((f.name, f.stat().st_size) for f in storage_files(path))
    if metadata is not None:
        return BagInfo(path, files, metadata.storage, metadata.ros_distro, metadata.start_ns,
                       metadata.start_ns + metadata.duration_ns, metadata.message_count,
                       metadata.topics)
    try:
        contents = read_storage(path, keep_raws=False)
    except StorageError as exc:
        raise BagError(f'{path}: {why.split(":")[0]}, and {exc}') from exc
    times = [t for messages in contents.topics.values() for t in messages.log_times]
    topics = tuple(TopicInfo(name, contents.types.get(name, ''), count, 'cdr')
                   for name, count in contents.counts.items())
    storage = storage_kind(storage_files(path))
    return BagInfo(path, files, storage, '', min(times, default=0), max(times, default=0),
                   sum(contents.counts.values()), topics, (why, *contents.damage))


def _size(count: int) -> str:
    size = float(count)
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if size < 1024 or unit == 'GiB':
            return f'{size:.1f} {unit}' if unit != 'B' else f'{count} B'
        size /= 1024
    return f'{count} B'


def _when(ns: int) -> str:
    moment = datetime.fromtimestamp(ns // 1_000_000_000)
    return (f'{moment.strftime("%b %e %Y %H:%M:%S")}.{ns % 1_000_000_000:09d} '
            f'({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})')


def format_info(info: BagInfo) -> str:
    """Return the info as ``ros2 bag info`` prints it."""
    duration = info.end_ns - info.start_ns
    lines = [f'Files:             {", ".join(name for name, _ in info.files)}',
             f'Bag size:          {_size(sum(size for _, size in info.files))}',
             f'Storage id:        {info.storage}',
             f'ROS Distro:        {info.ros_distro or "unknown"}',
             f'Duration:          {duration // 1_000_000_000}.{duration % 1_000_000_000:09d}s',
             f'Start:             {_when(info.start_ns)}',
             f'End:               {_when(info.end_ns)}',
             f'Messages:          {info.message_count}']
    width = max((len(t.name) for t in info.topics), default=0)
    kinds = max((len(t.msgtype) for t in info.topics), default=0)
    for n, topic in enumerate(info.topics):
        label = 'Topic information: ' if n == 0 else ' ' * 19
        lines.append(f'{label}Topic: {topic.name:{width}} | Type: {topic.msgtype:{kinds}} | '
                     f'Count: {topic.count} | Serialization Format: '
                     f'{topic.serialization_format}')
    if not info.topics:
        lines.append('Topic information: ')
    lines += [f'damage: {note}' for note in info.damage]
    return '\n'.join(lines)
