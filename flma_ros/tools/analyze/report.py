"""
What ``analyze`` prints and writes as text: the metrics table and the CSV time series.

``print_table`` is the report without ``--json`` (the per-joint metrics, and
where every input came from), ``attractor_line`` its one-line attractor
verdict, ``write_csv`` the ``--csv`` files (each with a ``.columns.json``
sidecar naming every column, its meaning and unit); ``file_stems`` names each run's
files, here and in ``plots``. The JSON document is ``Analysis.as_dict``
(``compute``).
"""

import csv
import json
from pathlib import Path
import sys
from typing import List

from flma_ros import metrics
from flma_ros.tools.analyze.compute import (Analysis, Attractor, bag_name, format_stamp,
                                            OUTPUT_NAMES)
import numpy as np


def print_table(results: List[Analysis], out=None):
    """Print the per-joint metrics as a table, with where every input came from."""
    out = out or sys.stdout
    for r in results:
        output = OUTPUT_NAMES[r.output]
        print(f'{r.path}: {r.label}, {r.duration:.3f} s from t = {r.window[0]:g} s '
              f'(t = 0 at the first state, stamp {format_stamp(r.t0)} s)', file=out)
        print(f'  output {r.output}: {output} (from {r.output_source}); reference from '
              f'{r.reference_source}', file=out)
        print(f'  joints from {r.joints_source}, topic {r.topic}, {r.series.t.size} states',
              file=out)
        width = max([5] + [len(j.name) for j in r.joints])
        error = '|sigma-y|' if r.output == 'sigma' else '|theta-y|'
        marks = {}
        header = (f"  {'joint':<{width}} {'final ' + error:>16} {'IAE':>10} {'ISE':>10} "
                  f"{'peak>tr':>10} {'settle s':>10} {'rate 1/s':>10}")
        print(header, file=out)
        for j in r.joints:
            cells = []
            for key, value, spec in (('settling_time', j.settling_time, '.4f'),
                                     ('rate_fit', j.rate_fit, '.4g')):
                if value is None:
                    mark = marks.setdefault(j.why[key], f'[{len(marks) + 1}]')
                    cells.append(f'n/a{mark}')
                else:
                    cells.append(format(value, spec))
            print(f'  {j.name:<{width}} {j.output_error_final:16.4e} {j.iae:10.3e} '
                  f'{j.ise:10.3e} {j.peak_after_transient:10.3e} {cells[0]:>10} '
                  f'{cells[1]:>10}', file=out)
        for why, mark in marks.items():
            print(f'  {mark} {why}', file=out)
        print(f'  {attractor_line(r.attractor)}', file=out)
        if r.torque_source is None:
            print('  torque: n/a (no commands and no JointState.effort in the bag)', file=out)
        else:
            print(f'  torque from {r.torque_source}: peak {r.torque_peak:.4g} N m, total '
                  f'variation {r.torque_total_variation:.4g} N m', file=out)
        th, me = r.theory, r.measured
        rate = 'n/a (no joint has an exponential decay to fit)' if me['rate'] is None \
            else f"{me['rate']:.4g} 1/s"
        measured = (f"measured: error rate {rate}, ultimate bound {me['ultimate_bound']:.4g} "
                    f"(largest norm after t = {me['ultimate_bound_from']:.3f} s)")
        if th['rate'] is None:
            print(f"  theory: n/a ({th['why']}); {measured}", file=out)
        else:
            radius = 'n/a (none in the bag)' if th['radius'] is None else f"{th['radius']:.4g}"
            print(f"  theory: error rate {th['error_rate']:.4g} 1/s (J rate {th['rate']:.4g}),"
                  f" radius {radius} (conditions met: {th['conditions_met']}); {measured}",
                  file=out)
        if r.monitor is not None:
            m = r.monitor
            agree = 'none paired with these states' if m['max_difference'] is None else \
                f"largest difference from these errors {m['max_difference']:.3g}"
            print(f"  the monitor's {m['topic']} ({m['form']}): {m['paired']} of "
                  f"{m['messages']} paired by stamp, {agree}", file=out)
        if r.segments:
            _print_segments(r, out)
        for note in r.notes:
            print(f'  note: {note}', file=out)
        for note in r.damage:
            print(f'  damage: {note}', file=out)


def _print_segments(r: Analysis, out):
    """Print one row per segment of a run whose controller settings changed."""
    print('  segments: one per controller settings version, each judged on its own', file=out)
    width = max(len(s.label) for s in r.segments)
    print(f"  {'#':<3}{'from s':>9} {'to s':>9}  {'label':<{width}}  {'final norm':>10}  "
          f"{'entered s':>9}  {'rate 1/s':>8}  theorem (J rate, conditions met)", file=out)
    for n, s in enumerate(r.segments):
        entry = s.attractor.entry_time
        entered = 'n/a' if entry is None else f'{entry:.3f}'
        rate = s.measured['rate']
        fitted = 'n/a' if rate is None else f'{rate:.4g}'
        theory = 'n/a' if s.theory['rate'] is None else \
            f"{s.theory['rate']:.4g}, {s.theory['conditions_met']}"
        print(f'  {n + 1:<3}{s.series.t[0]:9.3f} {s.series.t[-1]:9.3f}  {s.label:<{width}}  '
              f'{s.series.norm[-1]:10.3e}  {entered:>9}  {fitted:>8}  {theory}', file=out)


def attractor_line(a: Attractor) -> str:
    """Return the attractor's one-line report (``metrics.membership_report``, as bringup's)."""
    if a.radius is None:
        return f'attractor: n/a ({a.why})'
    inside = '' if a.inside_fraction is None else \
        f'; inside {100 * a.inside_fraction:.1f} % of the time'
    why = f' ({a.why})' if a.why else ''
    return (f'attractor: {metrics.membership_report(a.radius, a.tolerance, a.entry_time)}'
            f'{inside}; radius from {a.radius_source}{why}')


def file_stems(results: List[Analysis]) -> List[str]:
    """Return each run's file stem: its bag's name, then ``_2``, ``_3``... if names repeat."""
    stems, seen = [], {}
    for r in results:
        stem = bag_name(r.path)
        seen[stem] = seen.get(stem, 0) + 1
        stems.append(stem if seen[stem] == 1 else f'{stem}_{seen[stem]}')
    return stems


def write_csv(results: List[Analysis], folder: Path) -> List[Path]:
    """Write each run's time series to ``<folder>/<bag name>.csv``."""
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for stem, r in zip(file_stems(results), results):
        s = r.series
        names = [j.name for j in r.joints]
        groups = [('q', s.q), ('qd', s.qd), ('y', s.y)]
        if r.output == 'sigma':
            groups.append(('e', s.error))
        groups.append(('eta', s.eta))
        header = ['t'] + [f'{k}_{j}' for k, _ in groups for j in names] + ['norm']
        columns = [s.t[:, None]] + [v for _, v in groups] + [s.norm[:, None]]
        if r.torque_source is not None:
            header += [f'tau_{j}' for j in names]
            columns.append(s.torque)
        path = folder / f'{stem}.csv'
        with path.open('w', newline='') as handle:
            writer = csv.writer(handle)
            writer.writerow(header)
            writer.writerows(np.column_stack(columns).tolist())
        legend = folder / f'{stem}.columns.json'
        legend.write_text(json.dumps(_legend(r, header, path.name), indent=2) + '\n')
        files += [path, legend]
    return files


#: what each CSV column group holds: (meaning, unit); sigma's unit is a sum (eq. 113)
COLUMNS = {'t': ('time from the first state (message stamps)', 's'),
           'q': ('theta, the joint position', 'rad'),
           'qd': ('theta_dot, the joint velocity', 'rad/s'),
           'y': ('y, the reference position', 'rad'),
           'e': ('sigma - y, sigma = theta + theta_dot: the tracked output error (eqs. 113-116)',
                 'rad + rad/s'),
           'eta': ('eta = theta - y, the position error (eqs. 135-138)', 'rad'),
           'tau': ('the torque answering the state (nan: none did)', 'N m')}


def _legend(r: Analysis, header: List[str], file: str) -> dict:
    """Return the sidecar of a CSV file: each column's meaning and unit, in order."""
    norm = ('||[e; eta]||, the distance to the attractor centre (eq. A.23)', 'rad + rad/s') \
        if r.output == 'sigma' else ('||theta - y||', 'rad')
    columns = {}
    for name in header:
        group, _, joint = name.partition('_')
        meaning, unit = norm if name == 'norm' else COLUMNS[group]
        columns[name] = {'meaning': meaning + (f', joint {joint}' if joint else ''),
                         'unit': unit}
    return {'file': file, 'bag': str(r.path), 'output': r.output,
            'columns': columns}
