"""
``analyze``: metrics, figures and comparisons from recorded bags.

Reads any rosbag2 bag (mcap or sqlite3) with sensor_msgs/JointState states
(``--topic``, default /joint_states); /flma/reference and
/effort_controller/commands are used when present. One time base throughout:
seconds from the run's first state, from the message stamps. All metrics are
``flma_ros.metrics``, the same functions the monitor and ``reproduce`` use.
"""

import argparse
import csv
from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import sys
from typing import Dict, List, NamedTuple, Optional, Tuple

from flma_ros import metrics
from flma_ros.bag.metadata import OUTPUTS
from flma_ros.bag.reader import bag_info, BagError, format_info, read_run, Run, Selection
from flma_ros.control import reference_from_mapping
from flma_ros.ros.topics import JOINT_STATES, REFERENCE
from flma_ros.tools.cli import ArgumentParser
import numpy as np

OUTPUT_NAMES = {'sigma': 'sigma = theta + theta_dot', 'position': 'theta'}
SIGNIFICANT = 6             # digits of measured quantities in the JSON document
RATE_SIGNIFICANT = 4        # digits of fitted and theoretical rates


@dataclass(frozen=True)
class Options:
    """What the command line overrides; None: from the bag."""

    reference: Optional[np.ndarray] = None
    output: Optional[str] = None
    radius: Optional[float] = None
    tolerance: Optional[float] = None


class Series(NamedTuple):
    """The time series of one analysed run, on its time base (s from its first state)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    y: np.ndarray
    error: np.ndarray           # the tracked output's error: sigma - y, or theta - y
    eta: np.ndarray             # theta - y
    norm: np.ndarray            # ||[e; eta]|| (sigma), ||theta - y|| (position)
    torque: np.ndarray          # (states, joints): the torque answering each state, or nan
    torque_t: np.ndarray        # every torque, on the same time base
    torque_values: np.ndarray


class JointMetrics(NamedTuple):
    """The metrics of one joint; ``why`` gives the reason of each None."""

    name: str
    output_error_final: float
    iae: float
    ise: float
    peak_after_transient: float
    settling_time: Optional[float]
    rate_fit: Optional[float]
    why: Dict[str, str]


class Attractor(NamedTuple):
    """Membership of ||.|| in the ball of max(radius, tolerance) (metrics.membership_radius)."""

    radius: Optional[float]
    radius_source: str
    tolerance: float
    tolerance_source: str
    membership_radius: Optional[float]
    entry_time: Optional[float]
    inside_fraction: Optional[float]
    why: str                    # why entry or fraction is None, or why the radius is 0


@dataclass(frozen=True)
class Analysis:
    """The analysis of one run; ``as_dict`` is its entry of the JSON document."""

    path: Path
    label: str
    topic: str
    joints_source: str
    output: str
    output_source: str
    reference_source: str
    t0: int
    duration: float
    joints: Tuple[JointMetrics, ...]
    attractor: Attractor
    torque_source: Optional[str]
    torque_pairing: Optional[str]
    torque_peak: Optional[float]
    torque_total_variation: Optional[float]
    transient_end: float
    theory: dict
    measured: dict
    messages: Dict[str, int]
    settings: dict
    window: Tuple[float, float]
    gaps: tuple
    notes: Tuple[str, ...]
    damage: Tuple[str, ...]
    series: Series = field(repr=False)

    def as_dict(self) -> dict:
        """Return the JSON document's entry: numbers rounded to what the data supports."""
        samples = self.series.t.size
        return {
            'path': str(self.path),
            'topic': self.topic,
            'time_base': 's from the first state (message stamps)',
            'first_stamp': _stamp(self.t0),
            'window': [_time(v) for v in self.window],
            'messages': self.messages,
            'joint_names': [j.name for j in self.joints],
            'joints_source': self.joints_source,
            'output': self.output,
            'output_source': self.output_source,
            'reference_source': self.reference_source,
            'duration': _time(self.duration),
            'states': samples,
            'joints': [{
                'name': j.name,
                'output_error_final': _sig(j.output_error_final),
                'iae': _sig(j.iae), 'ise': _sig(j.ise),
                'peak_after_transient': _sig(j.peak_after_transient),
                'settling_time': _time(j.settling_time),
                'rate_fit': _sig(j.rate_fit, RATE_SIGNIFICANT),
                'why': j.why} for j in self.joints],
            'attractor': {
                'radius': _sig(self.attractor.radius),
                'radius_source': self.attractor.radius_source,
                'tolerance': _sig(self.attractor.tolerance),
                'tolerance_source': self.attractor.tolerance_source,
                'membership_radius': _sig(self.attractor.membership_radius),
                'entry_time': _time(self.attractor.entry_time),
                'inside_fraction': _fraction(self.attractor.inside_fraction, samples),
                'why': self.attractor.why},
            'torque_source': self.torque_source,
            'torque_pairing': self.torque_pairing,
            'torque_peak': _sig(self.torque_peak),
            'torque_total_variation': _sig(self.torque_total_variation),
            'transient_end': _time(self.transient_end),
            'settings': self.settings,
            'theory': {k: _sig(v, RATE_SIGNIFICANT) if k in ('rate', 'error_rate') else
                       _sig(v) if isinstance(v, float) else v for k, v in self.theory.items()},
            'measured': {'rate': _sig(self.measured['rate'], RATE_SIGNIFICANT),
                         'ultimate_bound': _sig(self.measured['ultimate_bound']),
                         'ultimate_bound_from': _time(self.measured['ultimate_bound_from'])},
            'gaps': [{'after': _time(g.after), 'length': _time(g.length)} for g in self.gaps],
            'notes': list(self.notes),
            'damage': list(self.damage),
        }


def _number(value) -> Optional[float]:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _sig(value, digits: int = SIGNIFICANT):
    value = _number(value)
    return None if value is None else float(f'{value:.{digits}g}')


def _time(value):
    """Round a time to 1 ns, the stamps' resolution."""
    value = _number(value)
    return None if value is None else round(value, 9)


def _fraction(value, samples: int):
    """Round a fraction of samples to the resolution 1 / samples supports."""
    value = _number(value)
    digits = max(1, math.ceil(math.log10(max(samples, 2))))
    return None if value is None else round(value, digits)


def _stamp(ns: int) -> str:
    return f'{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}'


# -- the analysis ------------------------------------------------------------------

def choose_output(run: Run, requested: Optional[str]) -> Tuple[str, str]:
    """Return (output, where it came from): --output, the bag's metadata, or position."""
    if requested is not None:
        return requested, '--output'
    if run.settings.get('output'):
        return run.settings.get('output'), "the bag's flma_ros metadata: what the controller " \
                                           'tracked'
    if run.settings.present:
        target = run.settings.get('target') or 'sigma'
        return target, "the bag's flma_ros metadata: the controller's target"
    return 'position', 'the default for a bag without flma_ros metadata'


class _Reference(NamedTuple):
    y: np.ndarray
    y_dot: np.ndarray
    source: str
    paired: np.ndarray          # states that have a reference
    damage: Tuple[str, ...]


def reference_for(run: Run, reference: Optional[np.ndarray]) -> _Reference:
    """Return the reference at the states: --reference, else /flma/reference, else settings."""
    n, joints = run.t.size, len(run.joint_names)
    everything = np.ones(n, dtype=bool)
    if reference is not None:
        if reference.size not in (1, joints):
            raise BagError(f'--reference has {reference.size} values for {joints} joints')
        values = np.broadcast_to(reference, (joints,))
        note = f" (the bag's {REFERENCE} is not used)" if run.reference is not None else ''
        return _Reference(np.tile(values, (n, 1)), np.zeros((n, joints)),
                          '--reference (command line)' + note, everything, ())
    if run.reference is not None:
        ref = run.reference
        if not ref.stamps.size:
            raise BagError(f'bag {run.path}: {REFERENCE} names {ref.names} do not match the '
                           f'joints {list(run.joint_names)}')
        order = np.argsort(ref.stamps, kind='stable')
        stamps = ref.stamps[order]
        at = np.minimum(np.searchsorted(stamps, run.stamps), stamps.size - 1)
        paired = stamps[at] == run.stamps
        rows = order[at]
        damage = ()
        if not paired.all():
            damage = (f'{int((~paired).sum())} states without a {REFERENCE} of the same stamp '
                      'were left out',)
        return _Reference(ref.position[rows], ref.velocity[rows],
                          f'{REFERENCE} (paired by stamp)', paired, damage)
    settings = run.settings.get('reference')
    if settings:
        try:
            sample = reference_from_mapping(settings).sample(run.stamps / 1e9)
        except ValueError as exc:
            raise BagError(f'bag {run.path}: the reference in its flma_ros metadata is '
                           f'unusable ({exc}): give --reference') from exc
        if sample.position.shape != (n, joints):
            raise BagError(f'bag {run.path}: the reference in its flma_ros metadata is not '
                           f'one per joint for {joints} joints: give --reference')
        return _Reference(sample.position, sample.velocity,
                          "the bag's flma_ros metadata (reference settings at the state "
                          'stamps)', everything, ())
    raise BagError(f'bag {run.path} has no {REFERENCE} and no flma_ros reference settings: '
                   'give --reference')


def _attractor(run: Run, options: Options, t, norm) -> Attractor:
    if options.radius is not None:
        radius, radius_source = options.radius, '--radius'
    else:
        radius = run.settings.get('radius')
        radius_source = "the bag's flma_ros metadata" + (
            f", {run.settings.get('radius_source')}" if run.settings.get('radius_source')
            else '')
    if options.tolerance is not None:
        tolerance, tolerance_source = options.tolerance, '--tolerance'
    elif run.settings.get('attractor_tolerance') is not None:
        tolerance = run.settings.get('attractor_tolerance')
        tolerance_source = "the bag's flma_ros metadata"
    else:
        tolerance, tolerance_source = 0.0, 'none'
    if radius is None:
        cause = run.settings.get('radius_source')
        why = f'no radius ({cause}): give --radius' if cause else \
            'no radius: the bag has no flma_ros radius; give --radius'
        return Attractor(None, 'none', tolerance, tolerance_source, None, None, None, why)
    within = metrics.membership_radius(radius, tolerance)
    entry = _number(metrics.entry_time(t, norm, within))
    fraction = _number(metrics.inside_fraction(t, norm, within, float(t[0])))
    why = []
    if radius == 0.0:
        cause = ' without disturbance (T1 = 0)' if run.settings.present and \
            run.settings.get('disturbance') is None and radius_source != '--radius' else ''
        why.append(f'the radius is 0{cause}, a point a sampled trajectory never reaches exactly'
                   + (f': inside counts within the tolerance {tolerance:g}' if tolerance > 0
                      else '; give --tolerance'))
    if entry is None:
        why.append(f'the norm never falls to {within:.4g} (its least value is '
                   f'{float(np.min(norm)):.4g})')
    return Attractor(radius, radius_source, tolerance, tolerance_source, within, entry,
                     fraction, '; '.join(why))


def _theory(run: Run) -> dict:
    rate = run.settings.get('theorem_rate')
    if rate is None:
        return {'rate': None, 'error_rate': None, 'radius': None, 'conditions_met': None,
                'why': "no Theorem 1 settings in the bag's flma_ros metadata"}
    # eq. (260) is the rate of J; the error bound (A.21) decays at half of it
    return {'rate': rate, 'error_rate': 0.5 * rate, 'radius': run.settings.get('radius'),
            'conditions_met': run.settings.get('conditions_met')}


def _label(path: Path, settings) -> str:
    name = _bag_name(path)
    if settings.get('method'):
        extra = f" eps={settings.get('eps'):g}" if settings.get('method') == \
            'feedback_linearization' and settings.get('eps') is not None else ''
        dist = ', disturbed' if settings.get('disturbance') else ''
        return f"{settings.get('method')}{extra}{dist} ({name})"
    return name


def _bag_name(path: Path) -> str:
    """Return a bag's name: its folder's, or ``<parent>_bag`` for the package's runs/*/bag."""
    path = Path(path)
    if path.name in ('bag', '') and path.resolve().parent.name:
        return f'{path.resolve().parent.name}_{path.name or "bag"}'
    return path.name


def analyze_run(run: Run, options: Options = Options()) -> Analysis:
    """Return the analysis of one run (the run is not changed)."""
    output, output_source = choose_output(run, options.output)
    ref = reference_for(run, options.reference)
    keep = ref.paired
    t, q, qd, y = run.t[keep], run.q[keep], run.qd[keep], ref.y[keep]
    if t.size < 2:
        raise BagError(f'bag {run.path}: fewer than 2 states with a reference')
    if output == 'sigma' and not np.isfinite(qd).all():
        raise BagError(f'bag {run.path}: {run.topic} has no velocities for every state, and '
                       'the output sigma needs them; use --output position')
    eta = metrics.position_error(q, y)
    if output == 'sigma':
        error = metrics.output_error(q, qd, y)
        norm = metrics.error_norm(error, eta)
    else:
        error, norm = eta, metrics.position_norm(eta)
    settling = metrics.settling_time(t, error)
    transient_end = float(np.nanmax(settling)) if np.isfinite(settling).any() else float(t[-1])
    rates = metrics.fitted_rate(t, error)
    iae, ise = metrics.integral_abs_error(t, error), metrics.integral_square_error(t, error)
    joints = []
    for j, name in enumerate(run.joint_names):
        after = t >= (settling[j] if math.isfinite(settling[j]) else t[-1])
        why = {}
        if not math.isfinite(settling[j]):
            why['settling_time'] = 'the error is not within 2 % of its initial value at the end'
        if not math.isfinite(rates[j]):
            why['rate_fit'] = ('no exponential decay to fit (fewer than 3 samples between half '
                               'the initial error and 10 times the final one)')
        joints.append(JointMetrics(name, float(abs(error[-1, j])), float(iae[j]), float(ise[j]),
                                   float(np.max(np.abs(error[after, j]))),
                                   _number(settling[j]), _number(rates[j]), why))
    torques = run.torques
    if torques is not None:
        torque, torque_t, values = torques.per_state[keep], torques.t, torques.values
    else:
        torque = np.full((t.size, len(run.joint_names)), np.nan)
        torque_t, values = np.zeros(0), np.zeros((0, len(run.joint_names)))
    middle = 0.5 * (t[0] + t[-1])
    return Analysis(
        path=run.path, label=_label(run.path, run.settings), topic=run.topic,
        joints_source=run.joints_source, output=output, output_source=output_source,
        reference_source=ref.source, t0=run.t0, duration=float(t[-1] - t[0]),
        joints=tuple(joints), attractor=_attractor(run, options, t, norm),
        torque_source=None if torques is None else torques.source,
        torque_pairing=None if torques is None else torques.pairing,
        torque_peak=float(np.max(np.abs(values))) if values.size else None,
        torque_total_variation=metrics.total_variation(values) if values.size else None,
        transient_end=transient_end, theory=_theory(run),
        measured={'rate': float(np.nanmin(rates)) if np.isfinite(rates).any() else None,
                  # the ultimate bound: the largest norm over the second half of the record
                  'ultimate_bound': metrics.ultimate_bound(t, norm, middle),
                  'ultimate_bound_from': middle},
        messages=dict(run.messages), settings=dict(run.settings.values), window=run.window,
        gaps=run.gaps, notes=run.notes, damage=run.damage + ref.damage,
        series=Series(t, q, qd, y, error, eta, norm, torque, torque_t, values))


# -- output ---------------------------------------------------------------------------

def _fmt(value, spec: str = '.4g') -> str:
    return 'n/a' if value is None else format(value, spec)


def print_table(results: List[Analysis], out=None):
    """Print the per-joint metrics as a table, with where every input came from."""
    out = out or sys.stdout
    for r in results:
        output = OUTPUT_NAMES[r.output]
        print(f'{r.path}: {r.label}, {r.duration:.3f} s from t = {r.window[0]:g} s '
              f'(t = 0 at the first state, stamp {_stamp(r.t0)} s)', file=out)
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
        for note in r.notes:
            print(f'  note: {note}', file=out)
        for note in r.damage:
            print(f'  damage: {note}', file=out)


def attractor_line(a: Attractor) -> str:
    """Return the attractor's one-line report (``metrics.membership_report``, as bringup's)."""
    if a.radius is None:
        return f'attractor: n/a ({a.why})'
    inside = '' if a.inside_fraction is None else \
        f'; inside {100 * a.inside_fraction:.1f} % of the time'
    why = f' ({a.why})' if a.why else ''
    return (f'attractor: {metrics.membership_report(a.radius, a.tolerance, a.entry_time)}'
            f'{inside}; radius from {a.radius_source}{why}')


def _stems(results: List[Analysis]) -> List[str]:
    stems, seen = [], {}
    for r in results:
        stem = _bag_name(r.path)
        seen[stem] = seen.get(stem, 0) + 1
        stems.append(stem if seen[stem] == 1 else f'{stem}_{seen[stem]}')
    return stems


def write_csv(results: List[Analysis], folder: Path) -> List[Path]:
    """Write each run's time series to ``<folder>/<bag name>.csv``."""
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for stem, r in zip(_stems(results), results):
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
        files.append(path)
    return files


def _styles(n: int, samples: int) -> List[dict]:
    """Return line styles that keep every one of n coinciding curves visible."""
    dashes = ['-', '--', '-.', ':']
    markers = ['o', 's', '^', 'v', 'D', 'x', '+', '*']
    step = max(1, samples // 12)
    return [{'lw': 1.0 + 1.5 * (n - 1 - j) / max(n - 1, 1), 'ls': dashes[j % len(dashes)],
             'marker': markers[j % len(markers)], 'ms': 5, 'mfc': 'none',
             'markevery': (j * step // max(n, 1), step)} for j in range(n)]


def write_plots(results: List[Analysis], folder: Path) -> List[Path]:
    """Write the figures: outputs, errors, torques, error trajectory, and an overlay of runs."""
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

    for stem, r in zip(_stems(results), results):
        s = r.series
        names = [j.name for j in r.joints]
        styles = _styles(len(names), s.t.size)
        sigma = r.output == 'sigma'
        fig, ax = plt.subplots(figsize=(8, 4.5))
        output = s.q + s.qd if sigma else s.q
        for j, name in enumerate(names):
            line, = ax.plot(s.t, output[:, j], label=f'{r.output} {name}', **styles[j])
            ax.plot(s.t, s.y[:, j], color=line.get_color(), lw=0.8, ls=(0, (1, 2)),
                    label=f'reference y {name}')
        ax.set_title(f'tracked output {OUTPUT_NAMES[r.output]} and reference: {r.label}',
                     fontsize=9)
        ax.set_xlabel('t [s] (from the first state)')
        ax.set_ylabel('sigma [rad + rad/s x 1 s]' if sigma else 'theta [rad]')
        ax.legend(fontsize=7, ncol=2)
        save(fig, f'{stem}_outputs.png')
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for j, name in enumerate(names):
            magnitude = np.abs(s.error[:, j])
            ax.semilogy(s.t, np.where(magnitude > 0, magnitude, np.nan), label=name, **styles[j])
        ax.set_title(f'tracking error |{"sigma" if sigma else "theta"} - y| (log scale): '
                     f'{r.label}', fontsize=9)
        ax.set_xlabel('t [s] (from the first state)')
        ax.set_ylabel(f'|{"sigma" if sigma else "theta"} - y| [rad]')
        ax.legend(fontsize=7)
        save(fig, f'{stem}_errors.png')
        if r.torque_source is not None and s.torque_values.size:
            fig, ax = plt.subplots(figsize=(8, 4.5))
            for j, name in enumerate(names):
                ax.plot(s.torque_t, s.torque_values[:, j], label=name,
                        **_styles(len(names), s.torque_t.size)[j])
            ax.set_title(f'torques ({r.torque_source}): {r.label}', fontsize=9)
            ax.set_xlabel('t [s] (from the first state)')
            ax.set_ylabel('torque [N m]')
            ax.legend(fontsize=7)
            save(fig, f'{stem}_torques.png')
        save(_trajectory_figure(plt, r), f'{stem}_trajectory.png')
    if len(results) > 1:
        common = [j.name for j in results[0].joints
                  if all(j.name in [k.name for k in r.joints] for r in results)]
        for name in common:
            fig, ax = plt.subplots(figsize=(8, 4.5))
            styles = _styles(len(results), results[0].series.t.size)
            for n, r in enumerate(results):
                j = [k.name for k in r.joints].index(name)
                magnitude = np.abs(r.series.error[:, j])
                ax.semilogy(r.series.t, np.where(magnitude > 0, magnitude, np.nan),
                            label=f'{r.label}: {r.output}', **styles[n])
            ax.set_title(f'comparison: tracking error of {name} (log scale)', fontsize=9)
            ax.set_xlabel('t [s] (from the first state)')
            ax.set_ylabel('|output - y| [rad]')
            ax.legend(fontsize=7)
            save(fig, f'compare_{name}.png')
    return files


def _trajectory_figure(plt, r: Analysis):
    """Return the figure of the norm and of the error trajectory in 3-D (or 2-D)."""
    s, a = r.series, r.attractor
    ball = a.radius is not None and a.radius > 0
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1)
    norm_name = '||[e; eta]||' if r.output == 'sigma' else '||theta - y||'
    ax.semilogy(s.t, np.where(s.norm > 0, s.norm, np.nan), label=norm_name)
    if ball:
        ax.axhline(a.radius, color='k', ls='--', lw=0.8, label=f'radius {a.radius:.3g}')
    if a.membership_radius is not None and a.tolerance > (a.radius or 0.0):
        ax.axhline(a.tolerance, color='grey', ls=':', lw=0.8,
                   label=f'tolerance {a.tolerance:.3g} (counted as inside)')
    if a.entry_time is not None:
        ax.axvline(a.entry_time, color='g', ls=':', lw=0.8, label=f'entry {a.entry_time:.3f} s')
    ax.set_xlabel('t [s] (from the first state)')
    ax.set_ylabel(f'{norm_name} [rad]')
    ax.legend(fontsize=7)
    n = s.eta.shape[1]
    if n >= 3:
        ax3 = fig.add_subplot(1, 2, 2, projection='3d')
        ax3.plot(s.eta[:, 0], s.eta[:, 1], s.eta[:, 2], lw=0.8)
        if ball:
            u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
            ax3.plot_wireframe(a.radius * np.cos(u) * np.sin(v), a.radius * np.sin(u) * np.sin(v),
                               a.radius * np.cos(v), color='grey', lw=0.3)
        for setter, k in ((ax3.set_xlabel, 0), (ax3.set_ylabel, 1), (ax3.set_zlabel, 2)):
            setter(f'theta - y, {r.joints[k].name} [rad]', fontsize=7)
        shown = 'theta - y' + (f' (first 3 of {n} joints)' if n > 3 else '')
    else:
        ax2 = fig.add_subplot(1, 2, 2)
        if n == 2:
            ax2.plot(s.eta[:, 0], s.eta[:, 1], lw=0.8)
            ax2.set_xlabel(f'theta - y, {r.joints[0].name} [rad]')
            ax2.set_ylabel(f'theta - y, {r.joints[1].name} [rad]')
        else:
            ax2.plot(s.eta[:, 0], s.norm, lw=0.8)
            ax2.set_xlabel(f'theta - y, {r.joints[0].name} [rad]')
            ax2.set_ylabel(f'{norm_name} [rad]')
        if ball and n == 2:
            angle = np.linspace(0, 2 * np.pi, 200)
            ax2.plot(a.radius * np.cos(angle), a.radius * np.sin(angle), 'k--', lw=0.8)
        ax2.set_aspect('equal', adjustable='datalim') if n == 2 else None
        shown = 'theta - y'
    title = f'error trajectory, {shown}'
    if ball:
        title += f', and the attractor of radius {a.radius:.3g}'
    fig.suptitle(f'{title}: {r.label}', fontsize=10)
    return fig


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
    parser = ArgumentParser(prog='analyze', description=__doc__.strip().splitlines()[0])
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
                        help='analyse from S seconds after the first state')
    parser.add_argument('--end', type=_non_negative_float, default=None, metavar='S',
                        help='analyse up to S seconds after the first state')
    parser.add_argument('--reference', type=_reference_values, default=None,
                        help='constant reference, one value or one per joint separated by '
                             f"commas (wins over the bag's {REFERENCE} and settings)")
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


def main(argv=None) -> int:
    """Run ``analyze``."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.start is not None and args.end is not None and args.start >= args.end:
        parser.error(f'--start {args.start:g} must be before --end {args.end:g}')
    try:
        if args.info:
            for n, bag in enumerate(args.bags):
                print(('\n' if n else '') + format_info(bag_info(bag)))
            return 0
        selection = Selection(args.topic, args.joints, args.start, args.end)
        options = Options(args.reference, args.output, args.radius, args.tolerance)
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
