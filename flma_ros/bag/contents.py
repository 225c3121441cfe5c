"""
What the storage readers return: a bag's messages per topic, as serialized bytes.

``storage_mcap`` and ``storage_sqlite3`` add to one ``StorageContents``, or
raise ``StorageError`` for a file they cannot read at all; ``wants`` says
whether a topic of a type is asked for.
"""

from dataclasses import dataclass, field
from typing import Callable, Dict, List, Mapping, Optional, Tuple, Union

from flma_ros.bag.errors import BagError

#: called as (done, total) while a storage file is read
ProgressCallback = Optional[Callable[[int, int], None]]
#: topic -> message type (or a tuple of types) to keep (None: every topic)
Wanted = Optional[Mapping[str, Union[str, Tuple[str, ...]]]]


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


def wants(wanted: Wanted, topic: str, msgtype: str) -> bool:
    """Return whether the messages of ``topic`` with type ``msgtype`` are to be kept."""
    want = None if wanted is None else wanted.get(topic)
    return wanted is None or want == msgtype or (isinstance(want, tuple) and msgtype in want)


class StorageError(BagError):
    """Storage files that cannot be read at all; the message says why."""
