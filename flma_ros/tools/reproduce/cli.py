"""The command line of ``reproduce``: its arguments, and the run that writes --out."""

import json
from pathlib import Path
import sys

from flma_ros.tools.cli import ArgumentParser, quiet_on_a_closed_pipe
from flma_ros.tools.reproduce.build import build
from flma_ros.tools.reproduce.claims_audit import verdict_rows
from flma_ros.tools.reproduce.figures import write_figures
from flma_ros.tools.reproduce.report import (README_BEGIN, README_END, update_readme,
                                             write_report)
from flma_ros.tools.reproduce.scenarios import Setup
from flma_ros.tools.sweep.cluster import executor as sweep_executor
from flma_ros.tools.sweep.study import StudyError


# -- command line ---------------------------------------------------------------------------------

def _parser():
    from flma_ros.tools import reproduce      # the package: its docstring is the description
    parser = ArgumentParser(prog='reproduce',
                            description=reproduce.__doc__.strip().splitlines()[0])
    parser.add_argument('--json', action='store_true', help='print one JSON document to stdout')
    parser.add_argument('--out', default='reproduce_out',
                        help='folder for the figures and REPORT.md (default: reproduce_out)')
    parser.add_argument('--params-file', default=None, help='parameter file (default: packaged)')
    parser.add_argument('--monte-carlo', type=int, default=1000, metavar='N',
                        help='initial states for the sampled Monte Carlo test (default: 1000)')
    parser.add_argument('--monte-carlo-continuous', type=int, default=20, metavar='N',
                        help='initial states run in continuous time (default: 20)')
    parser.add_argument('--seed', type=int, default=2026, help='Monte Carlo seed (default: 2026)')
    parser.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    parser.add_argument('--readme', default=None, metavar='FILE',
                        help='also rewrite the results block of this README')
    parser.add_argument('--workers', type=int, default=None, metavar='N',
                        help='Dask LocalCluster workers for the runs (default: the cores); 0: '
                             'this process, without Dask')
    parser.add_argument('--scheduler', default=None, metavar='ADDRESS',
                        help='a running Dask scheduler for the runs (as sweep --scheduler)')
    return parser


@quiet_on_a_closed_pipe
def main(argv=None) -> int:
    """Run ``reproduce``."""
    args = _parser().parse_args(argv)
    try:
        if args.monte_carlo < 1:
            raise ValueError(f'--monte-carlo must be at least 1, got {args.monte_carlo}')
        if args.workers is not None and args.workers < 0:
            raise ValueError(f'--workers must be at least 0, got {args.workers}')
        if args.monte_carlo_continuous < 0:
            raise ValueError('--monte-carlo-continuous must be at least 0, got '
                             f'{args.monte_carlo_continuous}')
        if args.readme is not None:
            text = Path(args.readme).read_text()
            if README_BEGIN not in text or README_END not in text:
                raise ValueError(f'{args.readme} has no results block ({README_BEGIN})')
        setup = Setup(args.params_file)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f'reproduce: {exc}', file=sys.stderr)
        return 2
    try:
        executor = sweep_executor(args.scheduler, args.workers)
    except StudyError as exc:
        print(f'reproduce: {exc}', file=sys.stderr)
        return 2
    try:
        doc, raw = build(setup, args.monte_carlo, args.seed, args.monte_carlo_continuous,
                         executor)
    finally:
        executor.close()
    files = [] if args.no_figures else write_figures(
        out, raw['scenarios'], raw['example2'], doc=doc, uncertainty=raw['uncertainty'],
        ex2_family=raw['example2_family'], mujoco=raw['mujoco'], arm7=raw['arm7'])
    write_report(out, doc, files)
    (out / 'results.json').write_text(json.dumps(doc, indent=2) + '\n')
    if args.readme is not None:
        update_readme(Path(args.readme), doc)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        for claim, *_, verdict in verdict_rows(doc):
            print(f'- {claim}: {verdict}')
        print(f'report: {out / "REPORT.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
