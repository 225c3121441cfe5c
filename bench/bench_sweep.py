"""
Benchmark ``sweep``: the batch simulator's rate, Dask's overhead, 2 workers against 1.

Runs of the packaged FLMA (feedback linearization, exact gain, eps in a grid, initial
states in the Monte Carlo box), 10 s at 1 kHz each, model engine. Measured in one run,
side by side: the batch simulator in this process without Dask (``--probe`` runs), a
LocalCluster with 1 worker and with 2 workers on the same study (``--runs`` runs); the
rate is in run-steps per second (runs x 10^4 steps / wall time). Prints the table of
docs/benchmarks.md and the targets: 10^5 runs in under 10 minutes on 2 cores (the rate
it needs: 1.7e6 run-steps/s), Dask's rate per core within 1.5x of the in-process rate,
2 workers >= 1.8x one worker. The machine's load average is printed with it (the
machine is shared: a loaded machine lowers every number and the scale-out most).

Usage: python bench/bench_sweep.py [--runs N] [--probe N] [--full]
"""

import os
from pathlib import Path
import sys
import tempfile
import time

from flma_ros.tools.cli import ArgumentParser
from flma_ros.tools.sweep.cluster import DaskCluster, execute, Progress
from flma_ros.tools.sweep.dataset import Dataset
from flma_ros.tools.sweep.runs import check_study, simulate_runs
from flma_ros.tools.sweep.study import Study

STEPS = 10_000                   # 10 s at 1 kHz


def study(runs: int) -> Study:
    """Return a study of about ``runs`` runs: 10 eps values x the Monte Carlo box."""
    return Study({'name': 'bench', 'duration': 10.0, 'seed': 1,
                  'grid': {'controller.eps': {'geomspace': [0.01, 1.0, 10]}},
                  'initial_states': {'count': max(1, runs // 10), 'position': [-3.14, 3.14],
                                     'velocity': [-5.0, 5.0]},
                  'metrics': ['output_error_final', 'iae', 'settling_time', 'torque_peak',
                              'diverged']})


def in_process(runs: int) -> tuple:
    """Return the batch simulator's rate in this process (run-steps/s): (wall, CPU time)."""
    s = study(runs)
    plan = check_study(s)
    started, cpu = time.perf_counter(), time.process_time()
    simulate_runs(s, plan.order)
    return (s.n_runs * STEPS / (time.perf_counter() - started),
            s.n_runs * STEPS / (time.process_time() - cpu))


def on_dask(runs: int, workers: int) -> tuple:
    """Return (wall rate, rate per CPU second of the tasks, wall time) on ``workers`` workers."""
    s = study(runs)
    plan = check_study(s)
    cluster = DaskCluster(None, workers)
    try:
        with tempfile.TemporaryDirectory() as out:
            dataset = Dataset(Path(out), s, False)
            cluster.gather([(check_study, (s,))] * workers)       # workers warm: imports done
            started = time.perf_counter()
            execute(plan, dataset.remaining(plan.starts), cluster, dataset.write,
                    Progress(s.n_runs, 0, open(os.devnull, 'w')), lambda group: 256, None,
                    (s.mapping, s.source))
            wall = time.perf_counter() - started
    finally:
        cluster.close()
    return s.n_runs * STEPS / wall, s.n_runs * STEPS / cluster.cpu_seconds, wall


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--runs', type=int, default=20_000, help='runs on Dask (default 2e4)')
    parser.add_argument('--probe', type=int, default=4096,
                        help='runs in process (default 4096)')
    parser.add_argument('--full', action='store_true', help='also run 10^5 runs on 2 workers')
    args = parser.parse_args(argv)
    load = os.getloadavg()
    single, single_cpu = in_process(args.probe)
    one, one_cpu, wall_one = on_dask(args.runs, 1)
    two, two_cpu, wall_two = on_dask(args.runs, 2)
    print(f'load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; after: '
          f'{" ".join(f"{v:.2f}" for v in os.getloadavg())} (2 cores)')
    print()
    print('| run | runs | wall time | run-steps/s (wall) | per core (wall) | per CPU second |')
    print('| --- | --- | --- | --- | --- | --- |')
    print(f'| batch simulator, this process, no Dask | {args.probe} | '
          f'{args.probe * STEPS / single:.1f} s | {single:.3g} | {single:.3g} | '
          f'{single_cpu:.3g} |')
    print(f'| LocalCluster, 1 worker | {args.runs} | {wall_one:.1f} s | {one:.3g} | {one:.3g} | '
          f'{one_cpu:.3g} |')
    print(f'| LocalCluster, 2 workers | {args.runs} | {wall_two:.1f} s | {two:.3g} | '
          f'{two / 2:.3g} | {two_cpu:.3g} |')
    if args.full:
        full, full_cpu, wall_full = on_dask(100_000, 2)
        print(f'| LocalCluster, 2 workers | 100000 | {wall_full:.1f} s | {full:.3g} | '
              f'{full / 2:.3g} | {full_cpu:.3g} |')
    print()
    needed = 1e5 * STEPS / 600.0
    print('| target | measured | met |')
    print('| --- | --- | --- |')
    print(f'| 10^5 runs in < 10 min on 2 cores (needs {needed:.3g} run-steps/s) | '
          f'{1e5 * STEPS / two / 60:.1f} min at {two:.3g} run-steps/s (2 idle cores at the '
          f"tasks' rate per CPU second: {1e5 * STEPS / (2 * two_cpu) / 60:.1f} min) | "
          f'{"yes" if two >= needed else "no"} |')
    print(f'| Dask per core within 1.5x of in process (wall) | {single / (two / 2):.2f}x | '
          f'{"yes" if single / (two / 2) <= 1.5 else "no"} |')
    print(f'| 2 workers vs 1 >= 1.8x (wall) | {two / one:.2f}x | '
          f'{"yes" if two / one >= 1.8 else "no"} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
