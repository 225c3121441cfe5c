"""
A bag folder's storage files, read whichever way rosbag2 wrote them.

``storage_files`` lists a bag folder's ``.mcap`` and ``.db3`` files and
their ``.zstd`` forms (rosbag2's file compression); ``read_storage`` reads
them all, finished or not, with ``storage_mcap`` and ``storage_sqlite3``,
and undoes rosbag2's file and message compression (zstd).
"""

from pathlib import Path
import tempfile
from typing import List

from flma_ros.bag.contents import (ProgressCallback, StorageContents, StorageError,
                                   TopicMessages, Wanted)
from flma_ros.bag.storage_mcap import read_mcap
from flma_ros.bag.storage_sqlite3 import read_sqlite
import zstandard

SUFFIXES = ('.mcap', '.db3')
#: rosbag2's only compression format, as a file suffix
COMPRESSED = '.zstd'


def storage_files(path: Path) -> List[Path]:
    """Return a bag folder's .mcap and .db3 files (and their .zstd forms)."""
    return [file for suffix in SUFFIXES
            for file in sorted([*path.glob(f'*{suffix}'), *path.glob(f'*{suffix}{COMPRESSED}')])]


def storage_kind(files: List[Path]) -> str:
    """Return the storage identifier of a bag's files: mcap or sqlite3."""
    return 'mcap' if any('.mcap' in file.suffixes for file in files) else 'sqlite3'


def _read_file(file: Path, wanted: Wanted, out: StorageContents, progress: ProgressCallback,
               keep_raws: bool):
    if file.suffix == '.mcap':
        read_mcap(file, wanted, out, progress, keep_raws)
    else:
        read_sqlite(file, wanted, out, keep_raws)


def _read_compressed(file: Path, wanted: Wanted, out: StorageContents,
                     progress: ProgressCallback, keep_raws: bool):
    """Read a zstd-compressed storage file through a decompressed copy."""
    with tempfile.TemporaryDirectory(prefix='flma_ros_bag_') as folder:
        plain = Path(folder) / file.stem
        try:
            with file.open('rb') as source, plain.open('wb') as target:
                zstandard.ZstdDecompressor().copy_stream(source, target)
        except (OSError, zstandard.ZstdError) as exc:
            raise StorageError(f'{file.name}: cannot decompress it ({exc})') from exc
        _read_file(plain, wanted, out, progress, keep_raws)


def _decompress_messages(out: StorageContents):
    """Undo rosbag2's message compression (each message a zstd frame)."""
    for topic, messages in out.topics.items():
        kept = TopicMessages(messages.msgtype)
        for raw, log_time in zip(messages.raws, messages.log_times):
            try:
                kept.raws.append(zstandard.ZstdDecompressor().decompressobj().decompress(raw))
            except zstandard.ZstdError:
                continue
            kept.log_times.append(log_time)
        lost = len(messages.raws) - len(kept.raws)
        if lost:
            out.damage.append(f'{lost} {topic} messages are not zstd-compressed as the '
                              'metadata says: skipped')
        messages.raws, messages.log_times = kept.raws, kept.log_times


def read_storage(path: Path, wanted: Wanted = None, progress: ProgressCallback = None,
                 keep_raws: bool = True, compression: str = '') -> StorageContents:
    """
    Read every storage file of a bag folder.

    ``compression`` is metadata.yaml's compression_mode ('', 'file' or
    'message'); compressed files are recognized by their suffix in any case.

    Raises
    ------
    StorageError
        No storage file, or one that cannot be read at all (not MCAP, ...).

    """
    out = StorageContents({}, {}, {})
    files = storage_files(path)
    if not files:
        raise StorageError(f'{path} has no .mcap or .db3 file')
    for file in files:
        if file.suffix == COMPRESSED:
            _read_compressed(file, wanted, out, progress, keep_raws)
        else:
            _read_file(file, wanted, out, progress, keep_raws)
    if compression == 'message' and keep_raws:
        _decompress_messages(out)
    return out
