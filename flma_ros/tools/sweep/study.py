"""
A study: its file's schema, its validation, and the runs it declares.

A study file (YAML) names ``duration``, ``seed``, the ``grid`` axes (every combination),
the ``random`` axes (``draws`` values per grid point), the ``fixed`` settings, the
``initial_states`` (the configured x(0), or ``count`` states drawn in a box), the
``metrics`` to keep, what ``converged`` means and the ``report``'s axes. Every key an
axis or ``fixed`` may name is in ``KEYS`` (``controller.*``: any parameter of the
controller group of config/flma.yaml, checked by the settings layer). A bad study is
refused before any run with one line naming the key (``StudyError``).

Runs are numbered in the order grid point, draw, initial state (the last fastest); a
run's settings and its random streams follow from the study and its id alone, so any
run can be simulated again by itself (``sweep --rerun ID``).
"""

import hashlib
import itertools
import json
import math
from pathlib import Path
from typing import Dict, NamedTuple, Optional

from flma_ros.params import (ControllerSettings, LoopSettings, PlantSettings, SettingsError,
                             suggestion)
from flma_ros.params.files import yaml_problem
from flma_ros.sim.batch_metrics import METRICS
from flma_ros.sim.loop_effects import JITTER_DISTRIBUTIONS
import numpy as np
import yaml


class StudyError(ValueError):
    """A study that cannot run: the message names the key and the problem."""


class Key(NamedTuple):
    """A setting a study may vary or fix."""

    kind: str                 # float, int, str
    default: object
    minimum: Optional[float] = None
    choices: tuple = ()
    description: str = ''


_PLANT, _LOOP = PlantSettings.default(), LoopSettings.default()
#: the settings a study names besides ``controller.*`` (which the settings layer owns)
KEYS: Dict[str, Key] = {
    'loop.rate': Key('float', float(_LOOP.rate), 0.0, (), 'control rate [Hz]'),
    'loop.substeps': Key('int', int(_PLANT.substeps), 1, (), 'RK4 (or MuJoCo) steps '
                         'per period'),
    'loop.delay': Key('int', 0, 0, (), 'whole periods between sampling and acting'),
    'loop.jitter': Key('int', 0, 0, (), 'largest extra delay of a command [periods]'),
    'loop.jitter_distribution': Key('str', 'uniform', None, JITTER_DISTRIBUTIONS,
                                    'how the extra delay is drawn per command'),
    'loop.jitter_probability': Key('float', 0.5, 0.0, (), 'p of the bernoulli jitter'),
    'loop.position_noise': Key('float', 0.0, 0.0, (), 'std of the noise on q the '
                               'controller sees [rad]'),
    'loop.velocity_noise': Key('float', 0.0, 0.0, (), "std of the noise on q' [rad/s]"),
    'loop.position_step': Key('float', 0.0, 0.0, (), 'quantisation of q [rad] (0: none)'),
    'loop.velocity_step': Key('float', 0.0, 0.0, (), "quantisation of q' [rad/s]"),
    'loop.effort_limit': Key('float', 0.0, 0.0, (), 'torque budget per joint [N m] (0: none)'),
    'plant.engine': Key('str', 'model', None, ('model', 'mujoco'), 'plant engine'),
    'plant.arm': Key('str', '', None, (), "a URDF file; '': the packaged FLMA (closed form)"),
    'plant.mass_factor': Key('float', 1.0, 0.0, (), "plant masses / the model's (a URDF "
                             'arm, MuJoCo: masses and inertias)'),
    'plant.inertia_factor': Key('float', 1.0, 0.0, (), "plant inertias / the model's"),
    'plant.com_factor': Key('float', 1.0, 0.0, (), "plant centre-of-mass distances / the model's "
                            '(closed form only)'),
    'plant.damping': Key('float', 0.0, 0.0, (), 'viscous joint damping [N m s/rad]'),
    'plant.friction': Key('float', 0.0, 0.0, (), 'joint friction [N m] (mujoco only)'),
    'plant.armature': Key('float', 0.0, 0.0, (), 'rotor inertia [kg m^2] (mujoco only)'),
    'disturbance.type': Key('str', 'none', None, ('none', 'paper'), 'theta_noise of eqs. '
                            '(111)-(112)'),
    'disturbance.amplitude': Key('float', 1.0, None, (), 'its amplitude [rad/s]'),
    'disturbance.frequency': Key('float', 1.0, None, (), 'its angular frequency [rad/s]'),
    'disturbance.phase': Key('float', 0.0, None, (), 'its phase [rad]'),
}
EXCLUSIVE_MINIMUM = ('loop.rate', 'plant.mass_factor', 'plant.inertia_factor',
                     'plant.com_factor')
TOP = ('name', 'description', 'duration', 'seed', 'grid', 'random', 'draws', 'fixed',
       'initial_states', 'metrics', 'converged', 'late', 'report')
DEFAULT_METRICS = ('output_error_final', 'position_error_final', 'iae', 'settling_time',
                   'torque_peak', 'diverged')
GRID_FORMS = ('values', 'linspace', 'geomspace', 'range')
RANDOM_FORMS = ('uniform', 'loguniform', 'normal', 'choice', 'integers')


def _controller_keys():
    return ControllerSettings.specs()


def known_keys():
    """Return every key an axis or ``fixed`` may name."""
    return sorted(set(KEYS) | set(_controller_keys()))


def _fail(where: str, problem: str):
    raise StudyError(f'{where}: {problem}')


def check_value(key: str, value, where: str):
    """Return ``value`` checked for ``key``, or raise StudyError naming ``where``."""
    if key in _controller_keys():
        try:
            ControllerSettings.default().with_values({key: value})
        except SettingsError as exc:
            _fail(where, str(exc))
        return value
    spec = KEYS[key]
    if spec.kind == 'str':
        if not isinstance(value, str) or (spec.choices and value not in spec.choices):
            _fail(where, f'must be one of {", ".join(spec.choices)}, got {value!r}'
                  if spec.choices else f'must be a string, got {value!r}')
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(where, f'must be a number, got {value!r}')
    if spec.kind == 'int' and int(value) != value:
        _fail(where, f'must be a whole number, got {value!r}')
    if not math.isfinite(value):
        _fail(where, f'must be finite, got {value!r}')
    exclusive = key in EXCLUSIVE_MINIMUM
    if spec.minimum is not None and (value < spec.minimum or (exclusive
                                                              and value == spec.minimum)):
        _fail(where, f'must be {">" if exclusive else ">="} {spec.minimum:g}, got {value!r}')
    if key == 'loop.jitter_probability' and value > 1.0:
        _fail(where, f'must be at most 1, got {value!r}')
    return int(value) if spec.kind == 'int' else float(value)


def _check_key(key, where: str):
    known = known_keys()
    if not isinstance(key, str) or key not in known:
        _fail(where, f'unknown key{suggestion(str(key), known)}')


def _grid_values(key: str, spec, where: str) -> list:
    """Return the values of one grid axis: a list, or {linspace|geomspace|range: [...]}."""
    if isinstance(spec, list):
        values = spec
    elif isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in GRID_FORMS:
        form, args = next(iter(spec.items()))
        if form == 'values':
            values = args if isinstance(args, list) else [args]
        elif not (isinstance(args, list) and len(args) in (2, 3) and all(
                isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)):
            _fail(f'{where}.{form}', 'must be [start, stop] or [start, stop, count]')
        elif form == 'range':
            values = list(range(int(args[0]), int(args[1]) + 1, int(args[2]) if len(args) > 2
                                else 1))
        else:
            if len(args) != 3 or args[2] < 1 or int(args[2]) != args[2]:
                _fail(f'{where}.{form}', 'must be [start, stop, count] with a whole count')
            if form == 'geomspace' and (args[0] <= 0 or args[1] <= 0):
                _fail(f'{where}.{form}', 'needs start and stop > 0')
            values = getattr(np, form)(args[0], args[1], int(args[2])).tolist()
    else:
        _fail(where, f'must be a list of values or one of {{{", ".join(GRID_FORMS)}: ...}}')
    if not values:
        _fail(where, 'has no values')
    return [check_value(key, v, f'{where}[{i}]') for i, v in enumerate(values)]


def _random_spec(key: str, spec, where: str) -> tuple:
    """Return (form, args) of one random axis, its bounds checked as values of ``key``."""
    if not (isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in RANDOM_FORMS):
        _fail(where, f'must be one of {{{", ".join(RANDOM_FORMS)}: [...]}}')
    form, args = next(iter(spec.items()))
    if form == 'choice':
        if not isinstance(args, list) or not args:
            _fail(f'{where}.choice', 'must be a non-empty list of values')
        return form, [check_value(key, v, f'{where}.choice[{i}]') for i, v in enumerate(args)]
    if not (isinstance(args, list) and len(args) == 2 and all(
            isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)):
        _fail(f'{where}.{form}', 'must be [low, high]' if form != 'normal' else
              'must be [mean, std]')
    low, high = args
    if form == 'normal':
        if high < 0:
            _fail(f'{where}.normal', f'std must be >= 0, got {high}')
        check_value(key, low, f'{where}.normal[0]')
        return form, [float(low), float(high)]
    if not low < high and not (form == 'integers' and low == high):
        _fail(f'{where}.{form}', f'needs low < high, got [{low}, {high}]')
    if form == 'loguniform' and low <= 0:
        _fail(f'{where}.loguniform', 'needs low > 0')
    check_value(key, low, f'{where}.{form}[0]')
    check_value(key, high, f'{where}.{form}[1]')
    return form, [low, high]


def _mapping(value, where: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        _fail(where, f'must be a mapping, got {type(value).__name__}')
    return value


def box_states(count: int, seed: int, position, velocity, n_joints: int):
    """
    Return ``count`` uniform states (q0, qd0) of a box; the first m of n are a draw of m.

    ``position`` and ``velocity`` are [low, high] for every joint of the ``n_joints``.
    """
    rng = np.random.default_rng(seed)
    low = np.array([position[0]] * n_joints + [velocity[0]] * n_joints, dtype=float)
    high = np.array([position[1]] * n_joints + [velocity[1]] * n_joints, dtype=float)
    states = low + (high - low) * rng.random((count, 2 * n_joints))
    return states[:, :n_joints], states[:, n_joints:]


def _pair(value, where: str):
    if not (isinstance(value, list) and len(value) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in value) and value[0] <= value[1]):
        _fail(where, f'must be [low, high] with low <= high, got {value!r}')
    return (float(value[0]), float(value[1]))


class InitialStates(NamedTuple):
    """``count`` states drawn in a box (``box_states``), or None: the configured x(0)."""

    count: int
    position: Optional[tuple]
    velocity: Optional[tuple]
    seed: int


def _initial_states(value, seed: int) -> InitialStates:
    value = _mapping(value, 'initial_states')
    for key in value:
        if key not in ('count', 'position', 'velocity', 'seed'):
            _fail(f'initial_states.{key}', 'unknown key'
                  + suggestion(str(key), ('count', 'position', 'velocity', 'seed')))
    count = value.get('count', 1)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        _fail('initial_states.count', f'must be a whole number >= 1, got {count!r}')
    box = 'position' in value or 'velocity' in value
    if not box and count != 1:
        _fail('initial_states', 'a count > 1 needs a box: position: [low, high], '
              'velocity: [low, high]')
    states_seed = value.get('seed', seed)
    if isinstance(states_seed, bool) or not isinstance(states_seed, int) or states_seed < 0:
        _fail('initial_states.seed', f'must be a whole number >= 0, got {states_seed!r}')
    return InitialStates(count,
                         _pair(value.get('position', [0.0, 0.0]), 'initial_states.position')
                         if box else None,
                         _pair(value.get('velocity', [0.0, 0.0]), 'initial_states.velocity')
                         if box else None, states_seed)


def _converged(value) -> dict:
    value = _mapping(value, 'converged')
    out = {'output_error': 1e-3, 'position_error': 1e-2}
    for key, limit in value.items():
        if key not in out:
            _fail(f'converged.{key}', 'unknown key' + suggestion(str(key), tuple(out)))
        if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not limit > 0:
            _fail(f'converged.{key}', f'must be a number > 0, got {limit!r}')
        out[key] = float(limit)
    return out


def _number(mapping, key, default, where, positive=True, whole=False):
    value = mapping.get(key, default)
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (positive and value <= 0) or (whole and (int(value) != value or value < 0)):
        kind = 'a whole number >= 0' if whole else 'a number > 0' if positive else 'a number'
        _fail(where, f'must be {kind}, got {value!r}')
    return int(value) if whole else float(value)


class Study:
    """
    A validated study: its axes, fixed settings, initial states, metrics and convergence.

    Raises
    ------
    StudyError
        One line naming the key and the problem.

    """

    def __init__(self, mapping, source: str = 'study'):
        if not isinstance(mapping, dict):
            raise StudyError(f'{source}: a study is a mapping of {", ".join(TOP)}')
        for key in mapping:
            if key not in TOP:
                _fail(str(key), 'unknown key' + suggestion(str(key), TOP))
        self.source = source
        self.mapping = mapping
        self.name = str(mapping.get('name', Path(source).stem))
        self.description = str(mapping.get('description', ''))
        if 'duration' not in mapping:
            _fail('duration', 'missing: the simulated time of every run [s]')
        self.duration = _number(mapping, 'duration', None, 'duration')
        self.seed = _number(mapping, 'seed', 0, 'seed', positive=False, whole=True)
        self.late = _number(mapping, 'late', self.duration / 2.0, 'late', positive=False)
        self.grid = {}
        for key, spec in _mapping(mapping.get('grid'), 'grid').items():
            _check_key(key, f'grid.{key}')
            self.grid[key] = _grid_values(key, spec, f'grid.{key}')
        self.random = {}
        for key, spec in _mapping(mapping.get('random'), 'random').items():
            _check_key(key, f'random.{key}')
            if key in self.grid:
                _fail(f'random.{key}', 'is also a grid axis')
            self.random[key] = _random_spec(key, spec, f'random.{key}')
        self.draws = _number(mapping, 'draws', 1, 'draws', positive=False, whole=True)
        if self.draws < 1 or (self.draws > 1 and not self.random):
            _fail('draws', 'must be >= 1, and > 1 only with random axes')
        self.fixed = {}
        for key, value in _mapping(mapping.get('fixed'), 'fixed').items():
            _check_key(key, f'fixed.{key}')
            if key in self.grid or key in self.random:
                _fail(f'fixed.{key}', 'is also an axis')
            self.fixed[key] = check_value(key, value, f'fixed.{key}')
        self.states = _initial_states(mapping.get('initial_states'), self.seed)
        metrics = mapping.get('metrics', list(DEFAULT_METRICS))
        if not isinstance(metrics, list) or not metrics:
            _fail('metrics', f'must be a list of metric names ({", ".join(METRICS)})')
        for i, name in enumerate(metrics):
            if name not in METRICS:
                _fail(f'metrics[{i}]', f'unknown metric {name!r}'
                      + suggestion(str(name), METRICS))
        self.metrics = tuple(dict.fromkeys(metrics))
        self.converged = _converged(mapping.get('converged'))
        self.report = _mapping(mapping.get('report'), 'report')
        self.n_grid = int(np.prod([len(v) for v in self.grid.values()], dtype=np.int64))
        self.n_runs = self.n_grid * self.draws * self.states.count
        if self.n_runs > 10**8:
            _fail('grid', f'declares {self.n_runs} runs, more than 10^8')
        self._draws = {}

    @classmethod
    def load(cls, path) -> 'Study':
        """Return the study of a YAML file, or raise StudyError naming the problem."""
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise StudyError(f'{path}: cannot be read ({exc.strerror})') from None
        try:
            mapping = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise StudyError(f'{path}: not YAML ({yaml_problem(exc)})') from None
        return cls(mapping, str(path))

    def digest(self) -> str:
        """Return a hash of what decides the runs (the study without its name and report)."""
        decisive = {k: v for k, v in self.mapping.items()
                    if k not in ('name', 'description', 'report')}
        return hashlib.sha256(json.dumps(decisive, sort_keys=True, default=str)
                              .encode()).hexdigest()[:16]

    @property
    def varying(self) -> list:
        """Return the keys that take more than one value: grid axes, then random axes."""
        return list(self.grid) + list(self.random)

    def value(self, key: str, default=None):
        """Return the fixed value of ``key`` (or its default) when it is not an axis."""
        if key in self.fixed:
            return self.fixed[key]
        if key in KEYS:
            return KEYS[key].default
        return ControllerSettings.default().flat()[key] if default is None else default

    def possible(self, key: str) -> list:
        """Return every value ``key`` may take: grid values, random bounds or choices, fixed."""
        if key in self.grid:
            return list(self.grid[key])
        if key in self.random:
            return list(self.random[key][1])
        return [self.value(key)]

    def _drawn(self, key: str) -> np.ndarray:
        """Return the values of a random axis for every (grid point, draw), drawn once."""
        if key not in self._draws:
            form, args = self.random[key]
            rng = np.random.default_rng([self.seed, 1 + list(self.random).index(key)])
            size = self.n_grid * self.draws
            if form == 'uniform':
                values = rng.uniform(args[0], args[1], size)
            elif form == 'loguniform':
                values = np.exp(rng.uniform(math.log(args[0]), math.log(args[1]), size))
            elif form == 'normal':
                values = rng.normal(args[0], args[1], size)
            elif form == 'integers':
                values = rng.integers(int(args[0]), int(args[1]) + 1, size)
            else:
                values = np.asarray(args, dtype=object)[rng.integers(0, len(args), size)]
            self._draws[key] = values
        return self._draws[key]

    def settings(self, run_ids) -> dict:
        """Return {key: array of the runs' values} for every axis and fixed key."""
        ids = np.asarray(run_ids, dtype=np.int64)
        point = ids // self.states.count                     # (grid point, draw)
        grid_index = point // self.draws
        out = {}
        strides = np.cumprod([1] + [len(v) for v in reversed(list(self.grid.values()))])[::-1]
        for i, (key, values) in enumerate(self.grid.items()):
            which = (grid_index // strides[i + 1]) % len(values)
            out[key] = np.asarray(values, dtype=object if isinstance(values[0], str)
                                  else None)[which]
        for key in self.random:
            out[key] = self._drawn(key)[point]
        for key, value in self.fixed.items():
            out[key] = np.full(ids.size, value, dtype=object if isinstance(value, str)
                               else None)
        return out

    def setting(self, key: str, run_ids, values=None) -> np.ndarray:
        """Return ``key``'s value for each run (its default where the study leaves it)."""
        values = self.settings(run_ids) if values is None else values
        if key in values:
            return values[key]
        default = self.value(key)
        return np.full(len(run_ids), default, dtype=object if isinstance(default, (str, tuple))
                       else None)

    def initial(self, run_ids, n_joints: int):
        """Return the runs' initial states (q0, qd0), each (N, n)."""
        ids = np.asarray(run_ids, dtype=np.int64)
        state = ids % self.states.count
        if self.states.position is None:
            from flma_ros.sim.simulate import initial_state
            q0, qd0 = initial_state(n_joints=n_joints)
            return np.tile(q0, (ids.size, 1)), np.tile(qd0, (ids.size, 1))
        q0, qd0 = box_states(self.states.count, self.states.seed, self.states.position,
                             self.states.velocity, n_joints)
        return q0[state], qd0[state]

    def describe_run(self, run_id: int) -> dict:
        """Return the values of the varying keys of one run, as plain data."""
        values = self.settings([run_id])
        return {key: _plain(values[key][0]) for key in self.varying}


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    return value


def grid_points(study: Study):
    """Yield the grid's points as {key: value} in run order (the last axis fastest)."""
    for combination in itertools.product(*study.grid.values()):
        yield dict(zip(study.grid, combination))
