"""
A study's results as a Parquet dataset: one row per run, one file per finished batch.

``OUT/runs/batch-<start>-<stop>.parquet`` holds the runs at positions start..stop-1 of
the study's plan (``runs.plan``): ``run_id``, the varying keys' values, the initial
state's index, the metrics, ``converged``, ``diverged``, ``diverged_at``. A file is
written to a temporary name and renamed when complete, so a study killed at any
moment leaves whole batches only; ``--resume`` takes the finished positions from the
file names and runs the rest. ``OUT/study.json`` holds the study, its digest and the
provenance (package version, git commit and whether the code differed, seed, library
versions); every file's Parquet metadata repeats the digest and the provenance.

Read it with pyarrow (``load``), pandas (``pandas.read_parquet('OUT/runs')``), polars
(``polars.read_parquet('OUT/runs/*.parquet')``) or duckdb (``SELECT * FROM
read_parquet('OUT/runs/*.parquet')``).
"""

import json
import os
from pathlib import Path
import re

from flma_ros.tools.provenance import git_state, package_version, versions
from flma_ros.tools.sweep.study import Study, StudyError
import numpy as np

RUNS = 'runs'
MANIFEST = 'study.json'
_NAME = re.compile(r'batch-(\d{9})-(\d{9})\.parquet$')


def provenance(study: Study) -> dict:
    """Return where the results come from: package, commit, study digest, seed, versions."""
    commit, modified = git_state()
    import pyarrow
    return {'package': 'flma_ros', 'version': package_version(), 'commit': commit,
            'code_modified': modified, 'study': study.name, 'study_digest': study.digest(),
            'seed': study.seed, 'runs': study.n_runs, **versions(),
            'pyarrow': pyarrow.__version__}


class Dataset:
    """
    The results folder of one study: what is finished, and the writing of each batch.

    Raises
    ------
    StudyError
        When ``out`` holds another study's results, or results without ``resume``.

    """

    def __init__(self, out, study: Study, resume: bool):
        self.out = Path(out)
        self.folder = self.out / RUNS
        self.study = study
        manifest = self.out / MANIFEST
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text())
            except (OSError, ValueError) as exc:
                raise StudyError(f'{manifest}: cannot be read ({exc})') from None
            if not resume:
                raise StudyError(f'{self.out} already holds results of study '
                                 f"{old.get('name')!r}: --resume finishes it, or give another "
                                 '--out')
            if old.get('digest') != study.digest():
                raise StudyError(f'{self.out} holds results of another version of the study '
                                 f"(digest {old.get('digest')}, now {study.digest()}): give "
                                 'another --out')
            self.provenance = old['provenance']
        else:
            self.provenance = provenance(study)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            for stale in self.folder.glob('.*.tmp'):
                stale.unlink()                   # a batch that was being written at a kill
            if not manifest.exists():
                manifest.write_text(json.dumps({
                    'name': study.name, 'digest': study.digest(), 'source': study.source,
                    'study': study.mapping, 'provenance': self.provenance}, indent=2,
                    default=str) + '\n')
        except OSError as exc:
            raise StudyError(f'{self.out}: cannot write ({exc.strerror})') from None

    def finished(self) -> list:
        """Return the (start, stop) positions of the batches already written, sorted."""
        spans = []
        for path in self.folder.glob('batch-*.parquet'):
            match = _NAME.search(path.name)
            if match:
                spans.append((int(match.group(1)), int(match.group(2))))
        return sorted(spans)

    def remaining(self, starts) -> list:
        """Return the (start, stop) spans of plan positions not yet written, within groups."""
        done = np.zeros(int(starts[-1]), dtype=bool)
        for start, stop in self.finished():
            done[start:stop] = True
        spans = []
        for g in range(len(starts) - 1):
            todo = np.nonzero(~done[starts[g]:starts[g + 1]])[0] + starts[g]
            if todo.size:
                breaks = np.nonzero(np.diff(todo) > 1)[0]
                for a, b in zip(np.concatenate([[0], breaks + 1]),
                                np.concatenate([breaks, [todo.size - 1]])):
                    spans.append((int(todo[a]), int(todo[b]) + 1))
        return spans

    def write(self, start: int, stop: int, columns: dict, seconds: float) -> Path:
        """Write one finished batch (plan positions start..stop-1) at once."""
        import pyarrow as pa
        import pyarrow.parquet as pq
        table = pa.table({name: _column(value) for name, value in columns.items()})
        metadata = {b'flma_ros.sweep': json.dumps({
            'study': self.study.name, 'digest': self.study.digest(), 'start': start,
            'stop': stop, 'wall_time_s': seconds, 'provenance': self.provenance},
            default=str).encode()}
        table = table.replace_schema_metadata(metadata)
        path = self.folder / f'batch-{start:09d}-{stop:09d}.parquet'
        tmp = self.folder / f'.{path.name}.tmp'       # hidden: readers skip it
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        return path


def _column(value):
    arr = np.asarray(value)
    if arr.dtype == object:
        return arr.astype(str)
    return arr


def load(out):
    """Return every finished run of the results folder ``out`` as one pyarrow Table, by id."""
    import pyarrow.parquet as pq
    folder = Path(out) / RUNS
    files = sorted(folder.glob('batch-*.parquet'))
    if not files:
        raise StudyError(f'{out}: no results (no {RUNS}/batch-*.parquet)')
    table = pq.read_table(folder)
    return table.sort_by('run_id')
