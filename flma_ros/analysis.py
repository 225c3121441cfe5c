"""
``analyze``: metrics, figures and comparisons from recorded bags.

Reads any rosbag2 bag (mcap or sqlite3) with sensor_msgs/JointState on
/joint_states; /flma/reference and /effort_controller/commands are used when
present. The reference comes from /flma/reference, else from ``--reference``,
else from the bag's flma_ros custom data. The output is sigma = theta +
theta' (the paper) or, with ``--output position``, theta. All metrics are
``flma_ros.metrics``, the same functions the monitor and ``reproduce`` use.
"""

import argparse
import csv
import json
import math
from pathlib import Path
import sys
from typing import List, Optional

from flma_ros import metrics
from flma_ros.bag_reader import BagError, read_run, RunData
from flma_ros.cli import ArgumentParser
from flma_ros.control import reference_from_mapping
import numpy as np

OUTPUTS = ('sigma', 'position')


def _reference_values(text: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError(f'--reference must be one number or one per joint, '
                                         f'separated by commas, got {text!r}') from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f'--reference must be finite, got {text!r}')
    return np.asarray(values)


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got {text!r}') from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f'expected a number >= 0, got {text!r}')
    return value


def reference_for(run: RunData, reference: Optional[np.ndarray]):
    """Return (y, y', source) at the state times."""
    n = run.t.size
    if run.reference is not None:
        index = {round(t * 1e9): i for i, t in enumerate(run.reference_t)}
        rows = [index.get(round(t * 1e9), -1) for t in run.t]
        rows = np.asarray(rows)
        y = np.where((rows >= 0)[:, None], run.reference[rows], np.nan)
        yd = np.where((rows >= 0)[:, None], run.reference_velocity[rows], np.nan)
        return y, yd, '/flma/reference'
    if reference is not None:
        joints = len(run.joint_names)
        if reference.size not in (1, joints):
            raise BagError(f'--reference has {reference.size} values for {joints} joints')
        values = np.broadcast_to(reference, (joints,))
        return np.tile(values, (n, 1)), np.zeros((n, joints)), '--reference'
    settings = run.settings.get('reference')
    if settings:
        sample = reference_from_mapping(settings).sample(run.t)
        return sample.position, sample.velocity, 'bag custom data'
    raise BagError(f'bag {run.path} has no /flma/reference and no flma_ros settings: '
                   'give --reference')


def analyze_run(run: RunData, reference=None, output: str = 'sigma',
                radius: Optional[float] = None) -> dict:
    """Return the metrics of one run (the JSON document's per-bag entry)."""
    y, y_dot, source = reference_for(run, reference)
    paired = np.isfinite(y).all(axis=1)
    if not paired.all():
        run.damage.append(f'{int((~paired).sum())} states without a matching reference '
                          'were left out')
    t, q, qd, y = run.t[paired], run.q[paired], run.qd[paired], y[paired]
    if t.size < 2:
        raise BagError(f'bag {run.path}: fewer than 2 states with a reference')
    if output == 'sigma' and not np.isfinite(qd).all():
        raise BagError(f'bag {run.path}: /joint_states has no velocities; use --output position')
    error = metrics.output_error(q, qd, y) if output == 'sigma' else metrics.position_error(q, y)
    eta = metrics.position_error(q, y)
    norm = metrics.error_norm(error, eta)
    settling = metrics.settling_time(t, error)
    transient_end = float(np.nanmax(settling)) if np.isfinite(settling).any() else t[-1]
    radius_value = radius if radius is not None else run.settings.get('radius')
    torque, torque_t = _torque(run)
    joints = []
    rates = metrics.fitted_rate(t, error)
    iae, ise = metrics.integral_abs_error(t, error), metrics.integral_square_error(t, error)
    for j, name in enumerate(run.joint_names):
        after = t >= (settling[j] if math.isfinite(settling[j]) else t[-1])
        joints.append({
            'name': name,
            'output_error_final': float(abs(error[-1, j])),
            'iae': float(iae[j]), 'ise': float(ise[j]),
            'peak_after_transient': float(np.max(np.abs(error[after, j]))),
            'settling_time': _number(settling[j] - t[0]),
            'rate_fit': _number(rates[j]),
        })
    attractor = {'radius': _number(radius_value), 'entry_time': None, 'inside_fraction': None}
    if radius_value is not None:
        attractor['entry_time'] = _number(metrics.entry_time(t, norm, radius_value) - t[0])
        attractor['inside_fraction'] = metrics.inside_fraction(t, norm, radius_value)
    result = {
        'path': str(run.path),
        'messages': run.messages,
        'output': output,
        'reference_source': source,
        'duration': float(t[-1] - t[0]),
        'joints': joints,
        'attractor': attractor,
        'torque_peak': float(np.max(np.abs(torque))) if torque.size else None,
        'torque_total_variation': metrics.total_variation(torque) if torque.size else None,
        'transient_end': transient_end - t[0],
        'settings': run.settings,
        # eq. (260) is the rate of J; the error bound (A.21) decays at half of it
        'theory': {'rate': run.settings.get('theorem_rate'),
                   'error_rate': None if run.settings.get('theorem_rate') is None
                   else 0.5 * run.settings['theorem_rate'],
                   'radius': run.settings.get('radius'),
                   'conditions_met': run.settings.get('conditions_met')},
        # the ultimate bound: the largest ||[e; eta]|| over the second half of the record
        'measured': {'rate': _number(np.nanmin(rates)) if np.isfinite(rates).any() else None,
                     'ultimate_bound': metrics.ultimate_bound(t, norm, 0.5 * (t[0] + t[-1]))},
        'damage': list(run.damage),
    }
    result['_series'] = {'t': t, 'q': q, 'qd': qd, 'y': y, 'error': error, 'eta': eta,
                         'norm': norm, 'torque': torque, 'torque_t': torque_t}
    return result


def _torque(run: RunData):
    if run.command is not None and run.command.size and np.isfinite(run.command).all():
        return run.command, run.command_t
    if run.effort.size and np.isfinite(run.effort).all():
        return run.effort, run.t
    return np.zeros((0, len(run.joint_names))), np.zeros(0)


def _number(value):
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _label(result: dict) -> str:
    s = result['settings']
    name = Path(result['path']).name if Path(result['path']).name != 'bag' \
        else Path(result['path']).parent.name
    if s.get('method'):
        extra = f" eps={s['eps']:g}" if s.get('method') == 'feedback_linearization' else ''
        dist = ', disturbed' if s.get('disturbance') else ''
        return f"{s['method']}{extra}{dist} ({name})"
    return name


# -- output ---------------------------------------------------------------------------

def print_table(results: List[dict], out=sys.stdout):
    """Print the per-joint metrics as a table."""
    for result in results:
        print(f"{result['path']}: {_label(result)}, {result['duration']:.3f} s, output "
              f"{result['output']}, reference from {result['reference_source']}", file=out)
        print(f"  {'joint':8} {'final':>10} {'IAE':>10} {'ISE':>10} {'peak>tr':>10} "
              f"{'settle s':>9} {'rate 1/s':>9}", file=out)
        for j in result['joints']:
            print(f"  {j['name']:8} {j['output_error_final']:10.3e} {j['iae']:10.3e} "
                  f"{j['ise']:10.3e} {j['peak_after_transient']:10.3e} "
                  f"{_fmt(j['settling_time']):>9} {_fmt(j['rate_fit']):>9}", file=out)
        a = result['attractor']
        print(f"  attractor radius {_fmt(a['radius'])}: entry {_fmt(a['entry_time'])} s, "
              f"inside {_fmt(a['inside_fraction'])}; torque peak {_fmt(result['torque_peak'])}"
              f" N m, total variation {_fmt(result['torque_total_variation'])}", file=out)
        th, me = result['theory'], result['measured']
        if th['rate'] is not None:
            print(f"  theory: error rate {_fmt(th['error_rate'])} 1/s (J rate {_fmt(th['rate'])}),"
                  f" radius {_fmt(th['radius'])} (conditions met: {th['conditions_met']}); "
                  f"measured: error rate {_fmt(me['rate'])} 1/s, ultimate bound "
                  f"{_fmt(me['ultimate_bound'])}", file=out)
        for note in result['damage']:
            print(f'  damage: {note}', file=out)


def _fmt(value) -> str:
    return 'n/a' if value is None else f'{value:.4g}'


def write_csv(results: List[dict], folder: Path) -> List[Path]:
    """Write each run's time series to ``<folder>/<n>_<bag>.csv``."""
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for n, result in enumerate(results):
        s = result['_series']
        joints = [j['name'] for j in result['joints']]
        path = folder / f'{n}_{Path(result["path"]).name}.csv'
        with path.open('w', newline='') as handle:
            writer = csv.writer(handle)
            header = ['t'] + [f'{k}_{j}' for k in ('q', 'qd', 'y', 'e', 'eta') for j in joints]
            writer.writerow(header + ['norm'])
            data = np.column_stack([s['t'], s['q'], s['qd'], s['y'], s['error'], s['eta'],
                                    s['norm']])
            writer.writerows(data.tolist())
        files.append(path)
    return files


def write_plots(results: List[dict], folder: Path) -> List[Path]:
    """Write the figures: outputs, errors, torques, attractor, and an overlay of all runs."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    folder.mkdir(parents=True, exist_ok=True)
    files = []

    def save(fig, name):
        fig.tight_layout()
        path = folder / name
        fig.savefig(path, dpi=100)
        plt.close(fig)
        files.append(path)

    for n, result in enumerate(results):
        s, label = result['_series'], _label(result)
        names = [j['name'] for j in result['joints']]
        output = s['q'] + s['qd'] if result['output'] == 'sigma' else s['q']
        fig, ax = plt.subplots(figsize=(7, 4))
        for j, name in enumerate(names):
            line, = ax.plot(s['t'], output[:, j], label=f'{result["output"]} {name}')
            if result['output'] == 'sigma':
                ax.plot(s['t'], s['q'][:, j], '--', lw=0.8, color=line.get_color(),
                        label=f'theta {name}')
            ax.plot(s['t'], s['y'][:, j], 'k:', lw=0.8)
        ax.set_title(f'outputs and reference: {label}')
        ax.set_xlabel('t [s]')
        ax.legend(fontsize=7)
        save(fig, f'{n}_outputs.png')
        fig, ax = plt.subplots(figsize=(7, 4))
        for j, name in enumerate(names):
            ax.plot(s['t'], s['error'][:, j], label=name)
        ax.set_title(f'tracking errors: {label}')
        ax.set_xlabel('t [s]')
        ax.legend(fontsize=7)
        save(fig, f'{n}_errors.png')
        if s['torque'].size:
            fig, ax = plt.subplots(figsize=(7, 4))
            for j, name in enumerate(names):
                ax.plot(s['torque_t'] - s['torque_t'][0], s['torque'][:, j], label=name)
            ax.set_title(f'torques: {label}')
            ax.set_xlabel('t [s]')
            ax.set_ylabel('[N m]')
            ax.legend(fontsize=7)
            save(fig, f'{n}_torques.png')
        fig = plt.figure(figsize=(11, 4))
        ax = fig.add_subplot(1, 2, 1)
        ax.semilogy(s['t'], np.maximum(s['norm'], 1e-16), label='||[e; eta]||')
        radius = result['attractor']['radius']
        if radius:
            ax.axhline(radius, color='k', ls='--', label=f'radius {radius:.3g}')
        ax.set_xlabel('t [s]')
        ax.legend(fontsize=7)
        if s['eta'].shape[1] >= 3:
            ax3 = fig.add_subplot(1, 2, 2, projection='3d')
            ax3.plot(s['eta'][:, 0], s['eta'][:, 1], s['eta'][:, 2], lw=0.8)
            if radius:
                u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
                ax3.plot_wireframe(radius * np.cos(u) * np.sin(v),
                                   radius * np.sin(u) * np.sin(v), radius * np.cos(v),
                                   color='grey', lw=0.3)
            ax3.set_xlabel('eta1')
            ax3.set_ylabel('eta2')
            ax3.set_zlabel('eta3')
        fig.suptitle(f'error trajectory and attractor: {label}')
        save(fig, f'{n}_attractor.png')
    if len(results) > 1:
        names = [j['name'] for j in results[0]['joints']]
        for j, name in enumerate(names):
            fig, ax = plt.subplots(figsize=(7, 4))
            for result in results:
                s = result['_series']
                ax.plot(s['t'] - s['t'][0], s['error'][:, j], label=_label(result))
            ax.set_title(f'comparison: tracking error of {name}')
            ax.set_xlabel('t [s]')
            ax.legend(fontsize=7)
            save(fig, f'compare_{name}.png')
    return files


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


def _parser():
    parser = ArgumentParser(prog='analyze', description=__doc__.strip().splitlines()[0])
    parser.add_argument('bags', nargs='+', metavar='BAG', help='rosbag2 bag folders')
    parser.add_argument('--reference', type=_reference_values, default=None,
                        help='reference when the bag has no /flma/reference: one value, or '
                             'one per joint separated by commas')
    parser.add_argument('--output', choices=OUTPUTS, default='sigma',
                        help='tracked output: sigma = theta + theta_dot (default) or position')
    parser.add_argument('--radius', type=_non_negative_float, default=None,
                        help='attractor radius (default: from the bag)')
    parser.add_argument('--json', action='store_true', help='print one JSON document')
    parser.add_argument('--csv', type=Path, metavar='DIR', help='write the time series')
    parser.add_argument('--plots', type=Path, metavar='DIR', help='write PNG figures')
    return parser


def main(argv=None) -> int:
    """Run ``analyze``."""
    args = _parser().parse_args(argv)
    results = []
    try:
        for bag in args.bags:
            run = read_run(bag, Progress(f'reading {bag}'))
            results.append(analyze_run(run, args.reference, args.output, args.radius))
        if args.csv:
            write_csv(results, args.csv)
        if args.plots:
            write_plots(results, args.plots)
    except (BagError, OSError) as exc:
        print(f'analyze: {exc}', file=sys.stderr)
        return 1
    for result in results:
        result.pop('_series')
    if args.json:
        print(json.dumps({'bags': results}, indent=2))
    else:
        print_table(results)
    return 0


if __name__ == '__main__':
    sys.exit(main())
