"""
A study's runs through the batch simulator: groups, one batch of runs, one run again.

Runs that can share one batch (``flma_ros.sim.batch``) form a group: those equal in
every setting the batch holds in common (the law's method and its settings but eps and
alpha, the rate, the substeps, the engine, the arm, the disturbance's type and phase,
the jitter's distribution; for a URDF arm on the model engine also the plant factors).
Everything else differs per run inside a batch: eps and alpha of the FLMA law
(``PerRunGains``), the delay and its jitter, the sensor, the effort limit, the plant
factors and damping, the disturbance's amplitude and frequency, the initial state.
``simulate_runs`` builds and simulates one batch of a group; ``rerun`` one run with its
trajectories.
"""

from functools import lru_cache
import math
from typing import NamedTuple

from flma_ros import metrics as metric_functions
from flma_ros.arm.flma import ArmModel
from flma_ros.control import make_controller, make_reference
from flma_ros.params import ArmSettings, ControllerSettings, DisturbanceSettings
from flma_ros.sim.batch import BatchRuns, simulate_batch
from flma_ros.sim.batch_model import BatchArmModel, PerRunGains, plant_parameters
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.loop_effects import LoopEffects, run_keys
from flma_ros.tools.sweep.study import KEYS, Study, StudyError
import numpy as np

FLMA = 'feedback_linearization'
#: keys that may differ between the runs of one batch (some only in some contexts: see
#: ``group_columns``)
PER_RUN = ('controller.eps', 'controller.alpha', 'controller.k_gain', 'loop.delay',
           'loop.jitter', 'loop.jitter_probability', 'loop.position_noise',
           'loop.velocity_noise', 'loop.position_step', 'loop.velocity_step',
           'loop.effort_limit', 'plant.mass_factor', 'plant.inertia_factor',
           'plant.com_factor', 'plant.damping', 'plant.friction', 'plant.armature',
           'disturbance.amplitude', 'disturbance.frequency')
FACTORS = ('plant.mass_factor', 'plant.inertia_factor', 'plant.com_factor')
#: metrics every batch computes besides the study's: what ``converged`` needs
NEEDED = ('output_error_final', 'position_error_final', 'diverged', 'diverged_at')


def _codes(values) -> np.ndarray:
    return np.unique(np.asarray(values).astype(str), return_inverse=True)[1].reshape(-1)


def group_columns(study: Study, ids, values) -> list:
    """Return the integer-coded columns whose equal rows may share a batch."""
    def get(key):
        return study.setting(key, ids, values)
    method = get('controller.method').astype(str)
    engine = get('plant.engine').astype(str)
    arm = get('plant.arm').astype(str)
    columns = []
    for key in study.varying:
        if key not in PER_RUN:
            columns.append(_codes(get(key)))
        elif key in ('controller.eps', 'controller.alpha'):
            columns.append(np.where(method == FLMA, 0, _codes(get(key))))
        elif key in FACTORS:
            columns.append(np.where((engine == 'model') & (arm != ''), _codes(get(key)), 0))
    return columns


class Plan(NamedTuple):
    """The runs in the order batches take them: grouped, then by id."""

    order: np.ndarray          # run ids
    group: np.ndarray          # the group of each position
    starts: np.ndarray         # first position of each group (and the end)


def plan(study: Study) -> Plan:
    """Return the study's runs ordered by group (a stable order: the same for a resume)."""
    ids = np.arange(study.n_runs, dtype=np.int64)
    columns = group_columns(study, ids, study.settings(ids))
    if columns:
        _, group = np.unique(np.stack(columns, axis=1), axis=0, return_inverse=True)
        group = group.reshape(-1)
    else:
        group = np.zeros(ids.size, dtype=np.int64)
    order = np.argsort(group, kind='stable')
    group = group[order]
    starts = np.concatenate([[0], np.nonzero(np.diff(group))[0] + 1, [ids.size]])
    return Plan(ids[order], group, starts)


@lru_cache(maxsize=32)
def _description(arm: str):
    from flma_ros.arm.urdf import ArmDescription
    return ArmDescription.load('', arm, None) if arm else ArmDescription.load()


@lru_cache(maxsize=32)
def _model(arm: str):
    """Return the controller's model: the FLMA's closed form, or Pinocchio for a URDF."""
    if not arm:
        return ArmModel.paper()
    from flma_ros.arm.urdf_model import PinocchioModel
    return PinocchioModel(_description(arm), ArmSettings.default().gravity)


def _scalar(value):
    return value.item() if isinstance(value, np.generic) else value


class _Batch:
    """The settings of one batch's runs, read from the study."""

    def __init__(self, study: Study, run_ids):
        self.study = study
        self.ids = np.asarray(run_ids, dtype=np.int64)
        self.values = study.settings(self.ids)
        columns = group_columns(study, self.ids, self.values)
        if any((column != column[0]).any() for column in columns):
            raise ValueError('a batch holds runs of one group only (runs.plan)')
        self.method = str(self.first('controller.method'))
        self.engine = str(self.first('plant.engine'))
        self.arm = str(self.first('plant.arm'))
        self.period = 1.0 / float(self.first('loop.rate'))
        self.substeps = int(self.first('loop.substeps'))
        self.model = _model(self.arm)
        self.n = self.model.n_joints

    def get(self, key) -> np.ndarray:
        """Return the runs' values of ``key``."""
        return self.study.setting(key, self.ids, self.values)

    def floats(self, key) -> np.ndarray:
        """Return the runs' values of a numeric key as floats."""
        return np.asarray(self.get(key), dtype=float)

    def first(self, key):
        """Return the first run's value of ``key`` (a group's common value)."""
        return _scalar(self.get(key)[0])

    def controller_settings(self) -> ControllerSettings:
        """Return the group's controller settings (eps and alpha: the first run's)."""
        changes = {}
        for key in ControllerSettings.specs():
            if key in self.values:
                value = self.first(key)
                spec = ControllerSettings.specs()[key]
                changes[key] = (value,) if spec.kind in ('floats', 'ints') and not isinstance(
                    value, (list, tuple)) else value
        return ControllerSettings.default().with_values(changes)

    def controller(self):
        """Return the batch's law: one for all, or the FLMA with per-run gains."""
        settings = self.controller_settings()
        law_period = None if (self.method == FLMA
                              and settings.discretization == 'continuous') else self.period
        if self.method != FLMA:
            return make_controller(settings, self.model, law_period), settings
        eps, alpha = self.floats('controller.eps'), self._alpha()
        laws = {}
        per_run = []
        for e, a in zip(eps.tolist(), alpha.tolist()):
            if (e, a) not in laws:
                laws[e, a] = make_controller(settings.with_values(
                    {'controller.eps': e, 'controller.alpha': (a,)}), self.model, law_period)
            per_run.append(laws[e, a])
        return PerRunGains.from_controllers(per_run), settings

    def _alpha(self) -> np.ndarray:
        alpha = self.get('controller.alpha')
        return np.array([a[0] if isinstance(a, (tuple, list)) and len(a) == 1 else
                         float(np.min(a)) if isinstance(a, (tuple, list)) else a
                         for a in alpha], dtype=float)

    def disturbance(self):
        """Return the batch's disturbance template (channels, phase), or None."""
        if str(self.first('disturbance.type')) == 'none':
            return None
        settings = DisturbanceSettings.default().replace(
            type='paper', phase=float(self.first('disturbance.phase')))
        return Disturbance.from_settings(settings, self.n)

    def plant(self, disturbance):
        """Return the plant: a (per-run) model, or one MuJoCo engine per run."""
        factors = [self.floats(key) for key in FACTORS]
        if self.engine == 'mujoco':
            return self._engines(factors, disturbance)
        if self.arm:
            model = self.model
            mass = float(factors[0][0])
            if mass != 1.0:
                model = model.scaled(mass - 1.0)
            return model.frozen() if hasattr(model, 'frozen') else model
        cache = {}
        models = []
        for row in zip(*(f.tolist() for f in factors)):
            if row not in cache:
                cache[row] = ArmModel(plant_parameters(self.model.params, *row))
            models.append(cache[row])
        return BatchArmModel(models) if len(cache) > 1 else models[0]

    def _engines(self, factors, disturbance):
        from flma_ros.sim.mujoco_engine import MujocoEngine
        description = _description(self.arm)
        damping, friction, armature = (self.floats(f'plant.{k}')
                                       for k in ('damping', 'friction', 'armature'))
        amplitude, frequency = self.floats('disturbance.amplitude'), \
            self.floats('disturbance.frequency')
        engines = []
        for i in range(self.ids.size):
            own = None if disturbance is None or amplitude[i] == 0.0 else Disturbance(
                amplitude[i], frequency[i], disturbance.phase, disturbance.channels, self.n)
            engines.append(MujocoEngine(
                description, gravity=ArmSettings.default().gravity, period=self.period,
                substeps=self.substeps, integrator='RK4', joint_limits=False,
                damping=damping[i], friction=friction[i], armature=armature[i],
                uncertainty=float(factors[0][i]) - 1.0, disturbance=own))
        return engines

    def effects(self) -> LoopEffects:
        """Return the runs' sensor and delays, on their own random streams."""
        return LoopEffects(run_keys(self.study.seed, self.ids), self.n,
                           self.get('loop.delay').astype(np.int64),
                           self.get('loop.jitter').astype(np.int64),
                           str(self.first('loop.jitter_distribution')),
                           self.floats('loop.jitter_probability'),
                           self.floats('loop.position_noise'), self.floats('loop.velocity_noise'),
                           self.floats('loop.position_step'), self.floats('loop.velocity_step'))

    def radius(self, disturbance) -> np.ndarray:
        """Return the attractor radius of each run: the theorem's, at least the tolerance."""
        tolerance = self.study.converged['output_error']
        if self.method != FLMA or self.arm or 'attractor_entry' not in self.study.metrics:
            return np.full(self.ids.size, tolerance)
        from flma_ros.theory.theorem1 import attractor_radius
        rows = zip(self.floats('controller.eps').tolist(), self._alpha().tolist(),
                   self.floats('controller.k_gain').tolist(),
                   self.floats('disturbance.amplitude').tolist(),
                   self.floats('disturbance.frequency').tolist())
        cache = {}
        out = []
        for row in rows:
            if row not in cache:
                eps, alpha, k_gain, amplitude, frequency = row
                noise = None if disturbance is None else Disturbance(
                    amplitude, frequency, disturbance.phase, disturbance.channels, self.n)
                radius, _ = attractor_radius(eps, alpha, k_gain, noise)
                cache[row] = metric_functions.membership_radius(radius, tolerance)
            out.append(cache[row])
        return np.array(out)

    def runs(self, disturbance) -> BatchRuns:
        """Return the per-run arrays of the batch simulator."""
        q0, qd0 = self.study.initial(self.ids, self.n)
        limit = self.floats('loop.effort_limit')
        engines = self.engine == 'mujoco'
        return BatchRuns(q0, qd0, self.effects(), np.where(limit > 0.0, limit, math.inf),
                         None if engines or not self.floats('plant.damping').any()
                         else self.floats('plant.damping'),
                         None if engines else self.floats('disturbance.amplitude'),
                         None if engines else self.floats('disturbance.frequency'),
                         self.radius(disturbance))


def check_group(study: Study, run_ids) -> None:
    """Build one run of a group (law, plant, effects) and raise StudyError if it cannot."""
    batch = _Batch(study, run_ids[:1])
    where = ', '.join(f'{key} = {_scalar(batch.get(key)[0])!r}' for key in study.varying) \
        or 'the fixed settings'
    try:
        if batch.engine == 'model' and batch.floats('plant.friction').any():
            raise ValueError('plant.friction needs plant.engine mujoco (the model engine has '
                             'viscous damping only)')
        if batch.engine == 'model' and batch.floats('plant.armature').any():
            raise ValueError('plant.armature needs plant.engine mujoco')
        _, inertia, com = (float(batch.floats(k)[0]) for k in FACTORS)
        if (batch.engine == 'mujoco' or batch.arm) and (inertia != 1.0 or com != 1.0):
            raise ValueError('on a URDF arm or MuJoCo, plant.mass_factor scales masses and '
                             'inertias together: plant.inertia_factor and plant.com_factor '
                             "need the FLMA's closed form")
        if batch.engine == 'mujoco' and not batch.arm and ArmSettings.default() != \
                batch.model.params:
            raise ValueError('engine mujoco simulates urdf/flma.urdf')
        disturbance = batch.disturbance()
        batch.controller()
        batch.plant(disturbance)
        batch.runs(disturbance)
    except (ValueError, OSError) as exc:
        raise StudyError(f'runs with {where}: {exc}') from None


def simulate_runs(study: Study, run_ids, record: bool = False):
    """Simulate one batch (runs of one group); return ({column: (N,) array}, BatchResult)."""
    batch = _Batch(study, run_ids)
    disturbance = batch.disturbance()
    controller, settings = batch.controller()
    reference = make_reference(settings.reference, batch.n)
    names = tuple(dict.fromkeys(study.metrics + NEEDED))
    result = simulate_batch(controller, reference, batch.plant(disturbance),
                            batch.runs(disturbance), study.duration, batch.period,
                            batch.substeps, None if batch.engine == 'mujoco' else disturbance,
                            names, study.late, record=record)
    out = {'run_id': batch.ids}
    for key in study.varying:
        column = batch.get(key)
        out[key] = column.astype(str) if column.dtype == object else column
    if study.states.count > 1:
        out['initial_state'] = batch.ids % study.states.count
    for name in study.metrics:
        out[name] = result.metrics[name]
    m = result.metrics
    with np.errstate(invalid='ignore'):
        out['converged'] = (~result.diverged
                            & (m['output_error_final'] < study.converged['output_error'])
                            & (m['position_error_final'] < study.converged['position_error']))
    out['diverged'] = result.diverged
    out['diverged_at'] = result.diverged_at
    return out, result


def rerun(study: Study, run_id: int):
    """Simulate run ``run_id`` alone with its trajectories; return (row, SimulationResult)."""
    if not 0 <= int(run_id) < study.n_runs:
        raise StudyError(f'--rerun: run {run_id} is not in the study (0..{study.n_runs - 1})')
    row, result = simulate_runs(study, [int(run_id)], record=True)
    return {key: _scalar(value[0]) for key, value in row.items()}, result.run(0)


def check_study(study: Study) -> Plan:
    """Return the study's plan after building one run of every group (StudyError if not)."""
    for key in study.varying + list(study.fixed):
        if key in KEYS or key in ControllerSettings.specs():
            continue
    order = plan(study)
    for g in range(len(order.starts) - 1):
        check_group(study, order.order[order.starts[g]:order.starts[g + 1]])
    return order
