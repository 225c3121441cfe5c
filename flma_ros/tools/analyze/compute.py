"""
The analysis of one run: the model of ``analyze`` and the numbers of its JSON document.

``analyze_run`` turns a ``flma_ros.bag.reader.Run`` into an Analysis: which
output is tracked and against which reference (and where each came from), the
per-joint metrics (JointMetrics), the membership of the attractor (Attractor),
the torques, Theorem 1's rates from the bag's settings, and the time series
(Series) the table, the CSV files and the figures are drawn from. One time
base throughout: seconds from the run's first state, from the message stamps.
All metrics are ``flma_ros.metrics``, the same functions the monitor and
``reproduce`` use. ``Analysis.as_dict`` rounds to what the data supports.
"""

import dataclasses
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Dict, NamedTuple, Optional, Tuple, Union

from flma_ros import metrics
from flma_ros.bag.reader import BagError, Run
from flma_ros.control import reference_from_mapping
from flma_ros.ros.topics import JOINT_TRACKING_ERROR, REFERENCE
from flma_ros.tools.analyze import segments
import numpy as np

OUTPUT_NAMES = {'sigma': 'sigma = theta + theta_dot', 'position': 'theta'}
SIGNIFICANT = 6             # digits of measured quantities in the JSON document
RATE_SIGNIFICANT = 4        # digits of fitted and theoretical rates
#: settled means inside the band for at least this fraction of the window, up to its end
SETTLING_HOLD = 0.1


@dataclass(frozen=True)
class Options:
    """What the command line overrides; None: from the bag."""

    reference: Union[None, np.ndarray, Dict[str, float]] = None   # values, or by joint name
    output: Optional[str] = None
    radius: Optional[float] = None
    tolerance: Optional[float] = None
    reference_topic: Optional[str] = None       # given on the command line: it must be there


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
    #: one analysis per controller settings version when they changed (``segments``)
    segments: Tuple['Analysis', ...] = ()
    #: the monitor's recorded per-joint errors against these (``monitor_agreement``), or None
    monitor: Optional[dict] = None

    def as_dict(self) -> dict:
        """Return the JSON document's entry: numbers rounded to what the data supports."""
        samples = self.series.t.size
        return {
            'path': str(self.path),
            'topic': self.topic,
            'time_base': 's from the first state (message stamps)',
            'first_stamp': format_stamp(self.t0),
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
            'label': self.label,
            'monitor_errors': None if self.monitor is None else dict(
                self.monitor, max_difference=_sig(self.monitor['max_difference'])),
            'segments': [dict(index=n + 1, start=_time(s.series.t[0]), end=_time(s.series.t[-1]),
                              **s.as_dict()) for n, s in enumerate(self.segments)],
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


def format_stamp(ns: int) -> str:
    """Return a stamp in ns as ``<s>.<9 digits>``, exactly."""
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


def _constant(run: Run, reference) -> np.ndarray:
    """Return ``--reference`` per joint of the run: broadcast, in order, or by name."""
    joints = len(run.joint_names)
    if isinstance(reference, dict):
        missing = [name for name in run.joint_names if name not in reference]
        if missing:
            raise BagError(f'--reference names no value for the joints {", ".join(missing)}')
        return np.array([reference[name] for name in run.joint_names])
    if reference.size not in (1, joints):
        raise BagError(f'--reference has {reference.size} values for {joints} joints '
                       f'({", ".join(run.joint_names)}): give --joints with {reference.size} '
                       'names, or joint=value pairs')
    return np.broadcast_to(reference, (joints,))


def reference_for(run: Run, reference, topic: Optional[str] = None) -> _Reference:
    """
    Return the reference at the states: --reference, else the reference topic, else settings.

    ``topic``: the reference topic the user named (it must be in the bag).
    """
    n, joints = run.t.size, len(run.joint_names)
    everything = np.ones(n, dtype=bool)
    name = run.reference_topic
    if reference is not None:
        values = _constant(run, reference)
        note = f" (the bag's {name} is not used)" if run.reference is not None else ''
        return _Reference(np.tile(values, (n, 1)), np.zeros((n, joints)),
                          '--reference (command line)' + note, everything, ())
    if run.reference is None and topic is not None:
        raise BagError(f'bag {run.path} has no {topic} messages (--reference-topic)')
    if run.reference is not None:
        ref = run.reference
        if not ref.stamps.size:
            raise BagError(f'bag {run.path}: {name} names {ref.names} do not match the '
                           f'joints {list(run.joint_names)}')
        if ref.interpolate:
            return _interpolated(run, ref, name)
        order = np.argsort(ref.stamps, kind='stable')
        stamps = ref.stamps[order]
        at = np.minimum(np.searchsorted(stamps, run.stamps), stamps.size - 1)
        paired = stamps[at] == run.stamps
        rows = order[at]
        damage = ()
        if not paired.all():
            damage = (f'{int((~paired).sum())} states without a {name} of the same stamp '
                      'were left out',)
        return _Reference(ref.position[rows], ref.velocity[rows],
                          f'{name} (paired by stamp)', paired, damage)
    settings = run.settings.get('reference')
    if settings:
        try:
            sample = reference_from_mapping(settings, joints).sample(run.stamps / 1e9)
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
                   'give --reference or --reference-topic')


def _interpolated(run: Run, ref, name: str) -> _Reference:
    """Return trajectory points interpolated linearly at the states within their span."""
    origin = int(ref.stamps[0])
    at, points = (run.stamps - origin).astype(float), (ref.stamps - origin).astype(float)
    y = np.column_stack([np.interp(at, points, ref.position[:, j])
                         for j in range(ref.position.shape[1])])
    y_dot = np.gradient(y, run.t, axis=0) if run.t.size > 1 else np.zeros_like(y)
    paired = (run.stamps >= ref.stamps[0]) & (run.stamps <= ref.stamps[-1])
    damage = () if paired.all() else (f'{int((~paired).sum())} states outside the span of '
                                      f'the {name} points were left out',)
    return _Reference(y, y_dot, f'{name} (trajectory points, interpolated linearly)', paired,
                      damage)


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


def monitor_agreement(run: Run, stamps: np.ndarray, e: np.ndarray, eta: np.ndarray):
    """
    Return how the monitor's recorded /flma/joint_tracking_error agrees with these errors.

    Either form (the labelled Float64MultiArray, or the JointState of old) is
    paired with the states by stamp; ``max_difference`` is the largest
    |difference| of sigma - y and theta - y over the paired states.
    """
    errors = run.monitor_errors
    if errors is None:
        return None
    at = np.searchsorted(stamps, errors.stamps)
    inside = at < stamps.size
    paired = np.zeros(errors.stamps.size, dtype=bool)
    paired[inside] = stamps[at[inside]] == errors.stamps[inside]
    difference = None
    if paired.any():
        rows = at[paired]
        difference = float(max(np.max(np.abs(errors.e[paired] - e[rows])),
                               np.max(np.abs(errors.eta[paired] - eta[rows]))))
    return {'topic': JOINT_TRACKING_ERROR, 'form': errors.form, 'messages': errors.messages,
            'paired': int(paired.sum()), 'max_difference': difference}


def _label(path: Path, settings) -> str:
    name = bag_name(path)
    if settings.get('method'):
        extra = f" eps={settings.get('eps'):g}" if settings.get('method') == \
            'feedback_linearization' and settings.get('eps') is not None else ''
        dist = ', disturbed' if settings.get('disturbance') else ''
        return f"{settings.get('method')}{extra}{dist} ({name})"
    return name


def bag_name(path: Path) -> str:
    """Return a bag's name: its folder's, or ``<parent>_bag`` for the package's runs/*/bag."""
    path = Path(path)
    if path.name in ('bag', '') and path.resolve().parent.name:
        return f'{path.resolve().parent.name}_{path.name or "bag"}'
    return path.name


def analyze_run(run: Run, options: Options = Options()) -> Analysis:
    """
    Return the analysis of one run (the run is not changed).

    When the controller's settings changed during the run (more than one
    version of /flma/controller_settings in the bag), each version's part is
    analysed on its own (``segments``) and the run as a whole gets no label,
    theorem or attractor of one version: it is never reported as one run.
    """
    whole = _analyze(run, options)
    if len(run.settings_versions) < 2:
        return whole
    parts, notes = segments.split(run)
    analysed = []
    for part in parts:
        try:
            analysed.append(_analyze(part, options))
        except BagError as exc:
            notes.append(f'a segment from t = {part.t[0]:.3f} s is not analysed: {exc}')
    changes = len(run.settings_versions) - 1
    why = f'the controller settings changed {changes} time(s): judged per segment'
    methods = ', '.join(dict.fromkeys(str(v.settings.get('method')) for v in
                                      run.settings_versions))
    attractor = Attractor(None, 'none', whole.attractor.tolerance,
                          whole.attractor.tolerance_source, None, None, None, why)
    return dataclasses.replace(
        whole, label=f'{len(run.settings_versions)} controller settings versions: {methods} '
                     f'({bag_name(run.path)})',
        theory={'rate': None, 'error_rate': None, 'radius': None, 'conditions_met': None,
                'why': why}, attractor=attractor, segments=tuple(analysed),
        notes=whole.notes + tuple(notes))


def _joint_metrics(names, t, error):
    """Return (JointMetrics per joint, the transient's end, the fitted rates)."""
    settling = metrics.settling_time(t, error, hold=SETTLING_HOLD)
    transient_end = float(np.nanmax(settling)) if np.isfinite(settling).any() else float(t[-1])
    rates = metrics.fitted_rate(t, error, robust=True)
    iae, ise = metrics.integral_abs_error(t, error), metrics.integral_square_error(t, error)
    joints = []
    for j, name in enumerate(names):
        after = t >= (settling[j] if math.isfinite(settling[j]) else t[-1])
        why = {}
        if not math.isfinite(settling[j]):
            why['settling_time'] = ('the error does not stay within the band (2 % of its '
                                    'initial value) for the last 10 % of the window')
        if not math.isfinite(rates[j]):
            why['rate_fit'] = ('no exponential decay to fit (fewer than 3 samples after the '
                               'error halved, above its residual level)')
        joints.append(JointMetrics(name, float(abs(error[-1, j])), float(iae[j]), float(ise[j]),
                                   float(np.max(np.abs(error[after, j]))),
                                   _number(settling[j]), _number(rates[j]), why))
    return tuple(joints), transient_end, rates


def _analyze(run: Run, options: Options) -> Analysis:
    """Return the analysis of one run, or of one segment of it, as one settings version."""
    output, output_source = choose_output(run, options.output)
    ref = reference_for(run, options.reference, options.reference_topic)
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
    joints, transient_end, rates = _joint_metrics(run.joint_names, t, error)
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
        joints=joints, attractor=_attractor(run, options, t, norm),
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
        series=Series(t, q, qd, y, error, eta, norm, torque, torque_t, values),
        monitor=monitor_agreement(run, run.stamps[keep], metrics.output_error(q, qd, y), eta))
