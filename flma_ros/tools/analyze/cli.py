"""
The command line of ``analyze``: its arguments, the reading progress bar, and ``main``.

``main`` reads each bag (``flma_ros.bag.reader.read_run``, with a Progress
bar), analyses it (``compute.analyze_run``), writes the CSV files and figures
that were asked for (``report.write_csv``, ``plots.write_plots``), and prints
the table (``report.print_table``) or one JSON document (``--json``).
"""

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Dict, Tuple, Union

from flma_ros.bag.metadata import OUTPUTS
from flma_ros.bag.reader import bag_info, BagError, format_info, read_run, Selection
from flma_ros.ros.topics import JOINT_STATES, REFERENCE
from flma_ros.tools.analyze.compute import analyze_run, Options
from flma_ros.tools.analyze.plots import write_plots
from flma_ros.tools.analyze.report import print_table, write_csv
from flma_ros.tools.cli import ArgumentParser, quiet_on_a_closed_pipe
import numpy as np

DESCRIPTION = '``analyze``: metrics, figures and comparisons from recorded bags.'


class Progress:
    """A one-line progress bar on stderr, shown only when stdout is a terminal."""

    def __init__(self, label: str, stream=None):
        self.label = label
        self.enabled = sys.stdout.isatty()
        self.stream = stream or sys.stderr

    def __call__(self, done: int, total: int):
        """Draw the bar."""
        if not self.enabled or total <= 0:
            return
        width = 30
        filled = int(width * done / total)
        self.stream.write(f'\r{self.label} [{"#" * filled}{"." * (width - filled)}] '
                          f'{done}/{total}')
        if done >= total:
            self.stream.write('\n')
        self.stream.flush()


# -- command line ---------------------------------------------------------------------

def _reference_values(text: str) -> Union[np.ndarray, Dict[str, float]]:
    """Return the values of ``--reference``: numbers, or ``{joint: value}`` of name=value pairs."""
    items = [item.strip() for item in text.split(',')]
    named = all('=' in item for item in items)
    try:
        if named:
            pairs = [item.split('=', 1) for item in items]
            names = [name.strip() for name, _ in pairs]
            if not all(names) or len(set(names)) != len(names):
                raise ValueError
            values = [float(value) for _, value in pairs]
        else:
            values = [float(v) for v in items]
    except ValueError:
        raise argparse.ArgumentTypeError(f'--reference must be one number or one per joint (or '
                                         f'joint=value pairs), separated by commas, got '
                                         f'{text!r}') from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f'--reference must be finite, got {text!r}')
    return dict(zip(names, values)) if named else np.asarray(values)


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got {text!r}') from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f'expected a number >= 0, got {text!r}')
    return value


def _joint_list(text: str) -> Tuple[str, ...]:
    names = tuple(name.strip() for name in text.split(','))
    if not all(names):
        raise argparse.ArgumentTypeError(f'--joints must be joint names separated by commas, '
                                         f'got {text!r}')
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f'--joints names a joint twice: {text!r}')
    return names


def _topic(text: str) -> str:
    if not text.startswith('/') or len(text) < 2 or any(c.isspace() for c in text):
        raise argparse.ArgumentTypeError(f'--topic must be a topic name such as /joint_states, '
                                         f'got {text!r}')
    return text


def _parser():
    parser = ArgumentParser(prog='analyze', description=DESCRIPTION)
    parser.add_argument('bags', nargs='+', metavar='BAG', help='rosbag2 bag folders')
    parser.add_argument('--info', action='store_true',
                        help='print what ros2 bag info would (storage, duration, start and '
                             'end, topics with types and counts) and stop')
    parser.add_argument('--topic', type=_topic, default=JOINT_STATES,
                        help=f'the state topic, sensor_msgs/JointState (default {JOINT_STATES})')
    parser.add_argument('--joints', type=_joint_list, default=None, metavar='NAMES',
                        help="joints to analyse, comma-separated (default: the bag's flma_ros "
                             'joint_names, else those of the first state)')
    parser.add_argument('--start', type=_non_negative_float, default=None, metavar='S',
                        help='analyse from S seconds (on --time-base)')
    parser.add_argument('--end', type=_non_negative_float, default=None, metavar='S',
                        help='analyse up to S seconds (on --time-base)')
    parser.add_argument('--time-base', choices=('first', 'stamp'), default='first',
                        help='what --start and --end count from: first = seconds from the '
                             "run's first state (default), stamp = the bag's own stamps "
                             '(seconds since the epoch for a real robot)')
    parser.add_argument('--reference', type=_reference_values, default=None,
                        help='constant reference: one value, one per joint, or joint=value '
                             "pairs, separated by commas (wins over the bag's "
                             f'{REFERENCE} and settings)')
    parser.add_argument('--reference-topic', type=_topic, default=None, metavar='T',
                        help='the desired positions, sensor_msgs/JointState, paired with the '
                             'states by stamp and matched by joint name (default '
                             f'{REFERENCE}); without --joints, its joints are analysed')
    parser.add_argument('--output', choices=OUTPUTS, default=None,
                        help='tracked output: sigma = theta + theta_dot or position (default: '
                             "what the bag's flma_ros metadata says the controller tracked, "
                             'else position)')
    parser.add_argument('--radius', type=_non_negative_float, default=None,
                        help='attractor radius (default: from the bag)')
    parser.add_argument('--tolerance', type=_non_negative_float, default=None,
                        help='inside means norm <= max(radius, tolerance) (default: the '
                             "bag's attractor_tolerance, else 0)")
    parser.add_argument('--json', action='store_true', help='print one JSON document')
    parser.add_argument('--csv', type=Path, metavar='DIR', help='write the time series')
    parser.add_argument('--plots', type=Path, metavar='DIR', help='write PNG figures')
    return parser


@quiet_on_a_closed_pipe
def main(argv=None) -> int:
    """Run ``analyze``."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.start is not None and args.end is not None and args.start >= args.end:
        parser.error(f'--start {args.start:g} must be before --end {args.end:g}')
    if args.reference is not None and args.reference_topic is not None:
        parser.error('give --reference or --reference-topic, not both')
    joints = args.joints
    if isinstance(args.reference, dict) and joints is None:
        joints = tuple(args.reference)          # the joints the reference names
    try:
        if args.info:
            for n, bag in enumerate(args.bags):
                print(('\n' if n else '') + format_info(bag_info(bag)))
            return 0
        selection = Selection(args.topic, joints, args.start, args.end, args.time_base,
                              args.reference_topic or REFERENCE)
        options = Options(args.reference, args.output, args.radius, args.tolerance,
                          args.reference_topic)
        results = [analyze_run(read_run(bag, selection, Progress(f'reading {bag}')), options)
                   for bag in args.bags]
        for folder, write, what in ((args.csv, write_csv, 'CSV files'),
                                    (args.plots, write_plots, 'figures')):
            if folder is not None:
                try:
                    write(results, folder)
                except OSError as exc:
                    raise BagError(f'cannot write the {what} to {folder}: '
                                   f'{exc.strerror or exc}') from exc
    except (BagError, OSError) as exc:
        print(f'analyze: {exc}', file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps({'bags': [r.as_dict() for r in results]}, indent=2))
    else:
        print_table(results)
    return 0


if __name__ == '__main__':
    sys.exit(main())
