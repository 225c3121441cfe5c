"""
A rosbag2 bag's metadata.yaml, written and read, and the flma_ros settings its custom data carries.

``bagfile_information`` and ``write_metadata`` write what rosbag2 writes
(metadata version 9: storage, files, duration, start, topics with types,
type hashes and counts, custom data), for the recorder; ``read_metadata``
returns what ``ros2 bag info`` shows; ``parse_settings`` checks each field of
the ``flma_ros`` custom data the package's monitor writes and names the
fields it had to drop.
"""

from contextlib import suppress
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
from typing import Dict, List, Mapping, NamedTuple, Optional, Sequence, Tuple

from flma_ros.bag.errors import BagError
from flma_ros.bag.typestore import ROS_DISTRO
import yaml

OUTPUTS = ('sigma', 'position')
CUSTOM_KEY = 'flma_ros'
#: the metadata version rosbag2 writes on Jazzy
METADATA_VERSION = 9
#: the first key of metadata.yaml
INFORMATION = 'rosbag2_bagfile_information'


class MetadataError(BagError):
    """A metadata.yaml that is not rosbag2 metadata; the message says why."""


# -- writing ---------------------------------------------------------------------------

class RecordedTopic(NamedTuple):
    """One topic of a bag being closed: what metadata.yaml lists of it."""

    name: str
    msgtype: str
    type_hash: str              # RIHS01_...
    count: int


def bagfile_information(storage: str, file_name: str, topics: Sequence[RecordedTopic],
                        start_ns: int, end_ns: int,
                        custom: Optional[Mapping[str, str]] = None) -> dict:
    """
    Return the rosbag2_bagfile_information of a one-file bag, as rosbag2 writes it.

    ``start_ns`` and ``end_ns`` are the smallest and largest log time of the
    messages the bag holds; the duration is their difference.
    """
    duration = {'nanoseconds': max(0, end_ns - start_ns)}
    start = {'nanoseconds_since_epoch': start_ns}
    count = sum(topic.count for topic in topics)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': storage,
        'relative_file_paths': [file_name],
        'duration': duration,
        'starting_time': start,
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {'name': topic.name, 'type': topic.msgtype,
                                'serialization_format': 'cdr', 'offered_qos_profiles': [],
                                'type_description_hash': topic.type_hash},
             'message_count': topic.count}
            for topic in topics],
        'compression_format': '',
        'compression_mode': '',
        'files': [{'path': file_name, 'starting_time': dict(start), 'duration': dict(duration),
                   'message_count': count}],
        'custom_data': dict(custom) if custom else None,
        'ros_distro': ROS_DISTRO,
    }


def dump_information(information: dict) -> str:
    """Return the information as YAML: what the storage file keeps of metadata.yaml."""
    return yaml.safe_dump(information, default_flow_style=False).strip()


def write_metadata(folder: Path, information: dict):
    """Write ``folder``/metadata.yaml whole or not at all (raises OSError)."""
    final = Path(folder) / 'metadata.yaml'
    partial = final.with_suffix('.yaml.tmp')
    try:
        partial.write_text(yaml.safe_dump({INFORMATION: information}, default_flow_style=False),
                           'utf8')
        partial.replace(final)
    except OSError:
        with suppress(OSError):
            partial.unlink(missing_ok=True)
        raise


# -- reading ---------------------------------------------------------------------------


class TopicInfo(NamedTuple):
    """One topic as metadata.yaml lists it."""

    name: str
    msgtype: str
    count: int
    serialization_format: str


@dataclass(frozen=True)
class Metadata:
    """The fields of metadata.yaml that ``ros2 bag info`` prints, and the custom data."""

    storage: str
    ros_distro: str
    duration_ns: int
    start_ns: int
    message_count: int
    topics: Tuple[TopicInfo, ...]
    files: Tuple[str, ...]
    compression: str
    custom: Dict[str, str] = field(default_factory=dict)


def _int(mapping, *keys) -> int:
    value = mapping
    for key in keys:
        value = value[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f'{".".join(keys)} is not an integer')
    return value


def read_metadata(path: Path) -> Optional[Metadata]:
    """
    Return the metadata of a bag folder, or None if it has no metadata.yaml.

    Raises
    ------
    MetadataError
        If metadata.yaml is unreadable, not YAML, or not rosbag2 metadata.

    """
    file = Path(path) / 'metadata.yaml'
    if not file.is_file():
        return None
    try:
        document = yaml.safe_load(file.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise MetadataError(f'metadata.yaml is unreadable ({exc})') from exc
    except yaml.YAMLError as exc:
        raise MetadataError(f'metadata.yaml is not valid YAML ({str(exc).splitlines()[0]})') \
            from exc
    info = document.get(INFORMATION) if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise MetadataError('metadata.yaml has no rosbag2_bagfile_information mapping')
    try:
        topics = tuple(
            TopicInfo(str(t['topic_metadata']['name']), str(t['topic_metadata']['type']),
                      _int(t, 'message_count'),
                      str(t['topic_metadata'].get('serialization_format', 'cdr')))
            for t in info.get('topics_with_message_count') or [])
        custom = info.get('custom_data') or {}
        if not isinstance(custom, dict):
            raise TypeError('custom_data is not a mapping')
        return Metadata(
            storage=str(info.get('storage_identifier', '')),
            ros_distro=str(info.get('ros_distro', '')),
            duration_ns=_int(info, 'duration', 'nanoseconds'),
            start_ns=_int(info, 'starting_time', 'nanoseconds_since_epoch'),
            message_count=_int(info, 'message_count'),
            topics=topics,
            files=tuple(str(f) for f in info.get('relative_file_paths') or []),
            compression=str(info.get('compression_mode') or ''),
            custom={str(k): str(v) for k, v in custom.items()})
    except (KeyError, TypeError, AttributeError) as exc:
        raise MetadataError(f'metadata.yaml is not rosbag2 metadata ({exc!r})') from exc


@dataclass(frozen=True)
class BagSettings:
    """The checked ``flma_ros`` custom data: what the package's monitor recorded."""

    present: bool = False
    values: dict = field(default_factory=dict)      # every field that passed its check

    def get(self, key: str, default=None):
        """Return a checked field, or ``default``."""
        return self.values.get(key, default)


def _number(value, minimum=None, strict=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    if not math.isfinite(value):
        return None
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        return None
    return value


def _names(value):
    if not isinstance(value, list) or not value:
        return None
    if not all(isinstance(v, str) and v for v in value) or len(set(value)) != len(value):
        return None
    return list(value)


_CHECKS = {
    'radius': lambda v: _number(v, 0.0),
    'attractor_tolerance': lambda v: _number(v, 0.0),
    'eps': lambda v: _number(v, 0.0, strict=True),
    'k_gain': lambda v: _number(v, 0.0, strict=True),
    'rate': lambda v: _number(v, 0.0, strict=True),
    'theorem_rate': _number,
    'output': lambda v: v if v in OUTPUTS else None,
    'target': lambda v: v if v in OUTPUTS else None,
    'joint_names': _names,
    'reference': lambda v: v if isinstance(v, dict) else None,
    'conditions_met': lambda v: v if isinstance(v, bool) else None,
    'method': lambda v: v if isinstance(v, str) else None,
    'radius_source': lambda v: v if isinstance(v, str) else None,
}


def parse_settings(custom: Mapping[str, str]) -> Tuple[BagSettings, List[str]]:
    """Return the checked flma_ros settings and one note per field that failed its check."""
    if CUSTOM_KEY not in custom:
        return BagSettings(), []
    try:
        document = json.loads(custom[CUSTOM_KEY])
    except ValueError as exc:
        return BagSettings(), [f"metadata.yaml's {CUSTOM_KEY} custom data is not JSON ({exc}): "
                               'its settings are ignored']
    if not isinstance(document, dict):
        return BagSettings(), [f"metadata.yaml's {CUSTOM_KEY} custom data is not a JSON "
                               'object: its settings are ignored']
    values, notes = {}, []
    for key, value in document.items():
        check = _CHECKS.get(key)
        if check is None or value is None:
            values[key] = value
            continue
        checked = check(value)
        if checked is None:
            notes.append(f"metadata.yaml's {CUSTOM_KEY} custom data has an invalid {key} "
                         f'({json.dumps(value)[:60]}): ignored')
        else:
            values[key] = checked
    return BagSettings(True, values), notes
