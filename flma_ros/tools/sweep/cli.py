"""The command line of ``sweep``: run a study, resume it, re-run one run, write its report."""

import json
import math
from pathlib import Path
import sys

from flma_ros.tools.cli import ArgumentParser, quiet_on_a_closed_pipe
from flma_ros.tools.sweep.cluster import (cores, EFFICIENT_BY_ENGINE, execute, executor, PROBE,
                                          Progress)
from flma_ros.tools.sweep.dataset import Dataset
from flma_ros.tools.sweep.report import write_report
from flma_ros.tools.sweep.runs import check_study, rerun
from flma_ros.tools.sweep.study import Study, StudyError
import numpy as np


def _parser():
    from flma_ros.tools import sweep      # the package: its docstring is the description
    parser = ArgumentParser(prog='sweep',
                            description=sweep.__doc__.strip().splitlines()[0])
    parser.add_argument('study', metavar='STUDY.yaml', help='the study file (docs/sweep.md)')
    parser.add_argument('--out', default=None,
                        help='results folder (default: sweep_out/<study name>)')
    parser.add_argument('--resume', action='store_true',
                        help='finish the study in --out: only the batches not yet written run')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='a running Dask scheduler (tcp://host:8786; default: '
                             '$DASK_SCHEDULER_ADDRESS, else a LocalCluster on this machine)')
    parser.add_argument('--workers', type=int, default=None, metavar='N',
                        help=f'LocalCluster workers (default: the cores, {cores()}); 0: run in '
                             'this process without Dask')
    parser.add_argument('--batch-size', type=int, default=None, metavar='N',
                        help="runs per batch (default: sized from a probe batch's cost)")
    parser.add_argument('--rerun', type=int, default=None, metavar='ID',
                        help='simulate run ID alone and write its time series to --out')
    parser.add_argument('--check', action='store_true',
                        help='check the study and print its plan; run nothing')
    parser.add_argument('--report', action='store_true',
                        help='only write the report of the results in --out')
    parser.add_argument('--no-report', action='store_true', help='do not write the report')
    return parser


def _write_rerun(out: Path, run_id: int, result) -> list:
    import pyarrow as pa
    import pyarrow.parquet as pq
    n = result.q.shape[1]
    columns = {'t': result.t}
    for name, values in (('q', result.q), ('qd', result.qd), ('tau', result.tau),
                         ('y', result.reference_position)):
        for j in range(n):
            columns[f'{name}{j + 1}'] = values[:, j]
    out.mkdir(parents=True, exist_ok=True)
    csv, parquet = out / f'rerun-{run_id}.csv', out / f'rerun-{run_id}.parquet'
    header = ','.join(columns)
    np.savetxt(csv, np.column_stack(list(columns.values())), delimiter=',', header=header,
               comments='', fmt='%.17g')
    pq.write_table(pa.table(columns), parquet)
    return [csv, parquet]


def _rerun(study: Study, run_id: int, out: Path) -> int:
    row, result = rerun(study, run_id)
    files = _write_rerun(out, run_id, result)
    print(json.dumps({key: (None if isinstance(v, float) and math.isnan(v) else v)
                      for key, v in row.items()}, indent=2))
    print(f'time series: {files[0]} and {files[1]} (t, q, qd, tau, y per joint)')
    return 0


def _run(study: Study, args, out: Path, plan) -> int:
    dataset = Dataset(out, study, args.resume)
    spans = dataset.remaining(plan.starts)
    todo = sum(stop - start for start, stop in spans)
    done = study.n_runs - todo
    groups = len(plan.starts) - 1
    print(f'study {study.name}: {study.n_runs} runs in {groups} group(s); {done} done, '
          f'{todo} to run; results: {out}')
    if todo:
        run = executor(args.scheduler, args.workers)
        try:
            print(f'workers: {run.n_workers}; dashboard: {run.dashboard}', flush=True)
            engines = {int(plan.group[start]): str(study.setting(
                'plant.engine', plan.order[start:start + 1])[0]) for start in plan.starts[:-1]}
            execute(plan, spans, run, dataset.write, Progress(study.n_runs, done),
                    lambda group: PROBE[engines[group]], args.batch_size,
                    (study.mapping, study.source),
                    lambda group: EFFICIENT_BY_ENGINE[engines[group]])
        except KeyboardInterrupt:
            print('sweep: interrupted; the finished batches are kept: --resume runs the rest',
                  file=sys.stderr)
            return 130
        except StudyError:
            raise
        except Exception as exc:        # a batch that failed on a worker: one line, not a trace
            print(f'sweep: a batch failed ({type(exc).__name__}: {exc}); the finished batches '
                  'are kept: --resume runs the rest', file=sys.stderr)
            return 1
        finally:
            run.close()
    if not args.no_report:
        print(f'report: {write_report(out, study)}')
    return 0


@quiet_on_a_closed_pipe
def main(argv=None) -> int:
    """Run ``sweep``."""
    args = _parser().parse_args(argv)
    try:
        for name in ('workers', 'batch_size', 'rerun'):
            value = getattr(args, name)
            if value is not None and value < (1 if name == 'batch_size' else 0):
                raise StudyError(f'--{name.replace("_", "-")} must be at least '
                                 f'{1 if name == "batch_size" else 0}, got {value}')
        try:
            study = Study.load(args.study)
            plan = None if args.rerun is not None or args.report else check_study(study)
        except StudyError as exc:
            text = str(exc)
            raise StudyError(text if text.startswith(args.study) else
                             f'{args.study}: {text}') from None
        out = Path(args.out) if args.out else Path('sweep_out') / study.name
        if args.rerun is not None:
            return _rerun(study, args.rerun, out)
        if args.report:
            print(f'report: {write_report(out, study)}')
            return 0
        if args.check:
            print(f'study {study.name}: {study.n_runs} runs in {len(plan.starts) - 1} group(s); '
                  f'varying: {", ".join(study.varying) or "nothing"}')
            return 0
        return _run(study, args, out, plan)
    except StudyError as exc:
        print(f'sweep: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
