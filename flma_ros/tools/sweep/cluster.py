"""
Where a study's batches run: a Dask cluster (local or given), the batch sizes, the progress.

By default a ``distributed.LocalCluster`` with one single-threaded worker process per
core of this machine; ``--scheduler ADDRESS`` (or Dask's own ``DASK_SCHEDULER_ADDRESS``)
an existing cluster (``dask scheduler`` on one host, ``dask worker ADDRESS`` on each).
``--workers 0`` runs the batches in this process, without Dask. One task simulates one
batch and returns its rows; this process writes each batch as it arrives
(``dataset``), so the workers need no shared file system.

Batch sizes come from the cost of a run: each group starts with a small probe batch;
its CPU time per run (wall time would grow with the machine's load and shrink the
batches below what vectorises well) then sizes the group's batches to about
``TARGET_S`` seconds of CPU each (at least ``EFFICIENT`` runs where that fits, at most
``MAX_BATCH``), and to a few batches per worker at the end, so that every worker stays
busy to the end.
"""

import importlib.util
import math
import os
import sys
import time
from typing import Callable, Optional

from flma_ros.tools.sweep.study import Study, StudyError

#: runs of a group's first batch, by engine (its CPU time sizes the others), and the
#: smallest batch that vectorises well
PROBE = {'model': 256, 'mujoco': 4}
EFFICIENT_BY_ENGINE = {'model': 2048, 'mujoco': 16}
#: the LocalCluster workers' environment: one thread each, and glibc's malloc left to keep
#: the freed temporaries (Dask's default MALLOC_TRIM_THRESHOLD_ of 64 KiB returns them to the
#: system after every numpy operation of a batch: 200 times the page faults, 25 % slower)
WORKER_ENVIRON = {'MALLOC_TRIM_THRESHOLD_': 128 << 20, 'MALLOC_MMAP_THRESHOLD_': 32 << 20,
                  'OMP_NUM_THREADS': 1, 'MKL_NUM_THREADS': 1, 'OPENBLAS_NUM_THREADS': 1}
#: wall time a batch aims at [s]
TARGET_S = 30.0
MAX_BATCH = 8192
EFFICIENT = 2048


def _task(mapping: dict, source: str, run_ids, start: int, stop: int):
    """Simulate one batch on a worker; return (start, stop, columns, wall time, CPU time)."""
    from flma_ros.tools.sweep.runs import simulate_runs
    started, cpu = time.perf_counter(), time.process_time()
    study = _study(mapping, source)
    columns, _ = simulate_runs(study, run_ids)
    return start, stop, columns, time.perf_counter() - started, time.process_time() - cpu


_STUDIES = {}


def _study(mapping: dict, source: str) -> Study:
    key = (source, repr(mapping))
    if key not in _STUDIES:
        _STUDIES.clear()
        _STUDIES[key] = Study(mapping, source)
    return _STUDIES[key]


def cores() -> int:
    """Return the cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


class InProcess:
    """Runs each batch in this process when it is submitted (``--workers 0``)."""

    n_workers = 1
    dashboard = 'none (in process, no Dask)'

    def __init__(self):
        self._done = []
        self.cpu_seconds = 0.0            # CPU time of the batches run so far

    def submit(self, *args):
        """Run the task now; keep its result for ``next``."""
        self._done.append(_task(*args))

    def result(self):
        """Return the oldest finished task's result."""
        return self._done.pop(0)

    def gather(self, calls):
        """Return [fn(*args) for (fn, args) in calls], run here one after the other."""
        return [fn(*args) for fn, args in calls]

    def close(self):
        """Nothing to stop."""


class DaskCluster:
    """A Dask client on a LocalCluster it starts, or on the scheduler at ``address``."""

    def __init__(self, address: Optional[str], workers: int):
        try:
            import distributed
        except ImportError:
            raise StudyError('sweep needs dask and distributed: pip install dask distributed '
                             '(or --workers 0)') from None
        self.cluster = None
        self.cpu_seconds = 0.0            # CPU time the workers spent on the batches so far
        bokeh = importlib.util.find_spec('bokeh') is not None
        try:
            if address:
                self.client = distributed.Client(address, timeout='10s')
            else:
                import logging
                import dask
                with dask.config.set({'distributed.nanny.pre-spawn-environ': WORKER_ENVIRON}):
                    self.cluster = distributed.LocalCluster(
                        n_workers=workers, threads_per_worker=1, processes=True,
                        dashboard_address=':0' if bokeh else None, silence_logs=logging.ERROR)
                self.client = distributed.Client(self.cluster)
        except (OSError, TimeoutError, RuntimeError) as exc:
            self.close()
            raise StudyError(f'--scheduler {address}: cannot connect ({exc})' if address else
                             f'cannot start a LocalCluster of {workers} workers ({exc})') from None
        self.n_workers = max(1, len(self.client.scheduler_info().get('workers', {})))
        self.dashboard = (self.client.dashboard_link if bokeh else
                          'off (the Dask dashboard needs bokeh: pip install bokeh)')
        self._futures = distributed.as_completed([], with_results=True)

    def submit(self, *args):
        """Send one batch to the cluster."""
        self._futures.add(self.client.submit(_task, *args, pure=False))

    def result(self):
        """Return the result of the next batch to finish (re-raising its error)."""
        _, result = next(self._futures)
        return result

    def gather(self, calls):
        """Return [fn(*args) for (fn, args) in calls], run on the cluster's workers."""
        futures = [self.client.submit(fn, *args, pure=False) for fn, args in calls]
        return self.client.gather(futures)

    def close(self):
        """Close the client, and the LocalCluster with its worker processes if it started one."""
        client = getattr(self, 'client', None)
        if client is not None:
            client.close()
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None


def executor(address: Optional[str], workers: Optional[int]):
    """Return where the batches run: in process (workers 0), a LocalCluster, or ``address``."""
    address = address or os.environ.get('DASK_SCHEDULER_ADDRESS') or None
    if workers == 0 and not address:
        return InProcess()
    return DaskCluster(address, workers or cores())


class Progress:
    """A plain-text progress line: runs done, runs/s, time left (stderr)."""

    def __init__(self, total: int, done: int, stream=None):
        self.total, self.start_done, self.done = total, done, done
        self.stream = stream if stream is not None else sys.stderr
        self.started = time.perf_counter()
        self.tty = getattr(self.stream, 'isatty', lambda: False)()
        self._last = 0.0

    def line(self) -> str:
        """Return the progress line."""
        elapsed = time.perf_counter() - self.started
        rate = (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        width = 30
        filled = int(width * self.done / self.total) if self.total else width
        eta = f'{left:.0f} s left' if math.isfinite(left) else 'time left unknown'
        return (f'[{"#" * filled}{"." * (width - filled)}] {self.done}/{self.total} runs  '
                f'{rate:.0f} runs/s  {eta}')

    def update(self, done: int, final: bool = False):
        """Show ``done`` runs: rewritten in place on a terminal, every 5 s in a log."""
        self.done = done
        now = time.perf_counter()
        if self.tty:
            self.stream.write('\r' + self.line() + ('\n' if final else ''))
        elif final or now - self._last >= 5.0:
            self.stream.write(self.line() + '\n')
            self._last = now
        self.stream.flush()


def batch_size(seconds_per_run: float, remaining: int, workers: int,
               efficient: int = EFFICIENT) -> int:
    """
    Return the runs of the next batches: about TARGET_S each, and a few per worker.

    At least ``efficient`` runs (the batch simulator's columns need a couple of thousand
    runs to pay for numpy's call overhead: 1024 runs do 30 % less per CPU second than
    2048) unless that takes more than ten times TARGET_S.
    """
    by_time = TARGET_S / max(seconds_per_run, 1e-9)
    by_balance = math.ceil(remaining / (3.0 * workers))
    return int(max(1, min(MAX_BATCH, max(min(efficient, 10.0 * by_time),
                                         min(by_time, by_balance)))))


def _pick(queue, plan, cost, probing, fixed_size):
    """Return the first span that may be submitted now (its group's probe is back), or None."""
    for span in queue:
        group = int(plan.group[span[0]])
        if fixed_size or group in cost or group not in probing:
            return span
    return None


def execute(plan, spans, run, write: Callable, progress: Progress, probe: Callable,
            fixed_size: Optional[int] = None, task_args=(), efficient: Callable = None):
    """
    Run the plan positions ``spans`` [(start, stop)] on ``run`` (an executor), writing each.

    A group's first batch is a probe of ``probe(group)`` runs unless ``fixed_size`` is
    given; the probe's time per run sizes the group's other batches. At most two
    batches per worker are in flight. Returns the runs done.
    """
    queue = [list(span) for span in spans]
    efficient = efficient or (lambda group: EFFICIENT)
    cost, probing = {}, set()
    in_flight, done = 0, progress.done
    remaining = sum(stop - start for start, stop in spans)
    while queue or in_flight:
        while in_flight < 2 * run.n_workers:
            span = _pick(queue, plan, cost, probing, fixed_size)
            if span is None:
                break
            group = int(plan.group[span[0]])
            if fixed_size:
                size = fixed_size
            elif group in cost:
                size = batch_size(cost[group], remaining, run.n_workers, efficient(group))
            else:
                size = probe(group)
                probing.add(group)
            start, stop = span[0], min(span[1], span[0] + size)
            run.submit(*task_args, plan.order[start:stop], start, stop)
            in_flight += 1
            if stop == span[1]:
                queue.remove(span)
            else:
                span[0] = stop
        start, stop, columns, seconds, cpu = run.result()
        in_flight -= 1
        run.cpu_seconds += cpu
        group = int(plan.group[start])
        if group not in cost:
            cost[group] = cpu / (stop - start)       # CPU time: the same on a loaded machine
            probing.discard(group)
        write(start, stop, columns, seconds)
        done += stop - start
        remaining -= stop - start
        progress.update(done, final=not queue and not in_flight)
    return done
