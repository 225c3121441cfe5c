"""
``sweep`` and the batch simulator: equal to ``simulate`` run alone, the dataset, resume, Dask.

The expected values come from ``simulate`` (one run at a time, its own loop: a list of
pending commands, ``integrate_period``) and the functions of ``flma_ros.metrics`` on its
full record, never from the batch code under test.
"""

import io
import math
import os
import signal
import subprocess
import sys
import time

from flma_ros import metrics
from flma_ros.arm.flma import ArmModel
from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.sim.batch_model import DampedArm, PerRunGains, plant_parameters
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.loop_effects import LoopEffects, run_keys, single_run
from flma_ros.sim.simulate import CommandQueue, simulate
from flma_ros.theory.theorem1 import attractor_radius
from flma_ros.tools.sweep import cli, Study
from flma_ros.tools.sweep.dataset import load
from flma_ros.tools.sweep.report import sigma_delay_limit
from flma_ros.tools.sweep.runs import check_study, simulate_runs
import numpy as np
import pytest
import yaml

MODEL = ArmModel.paper()
Y = math.pi / 6
#: a few hundred runs of 0.3 s over everything a batch holds per run
STUDY = {
    'name': 'mixed', 'duration': 0.3, 'seed': 11, 'late': 0.1,
    'grid': {'controller.eps': [0.004, 0.05, 1.0], 'loop.delay': [0, 2],
             'loop.jitter': [0, 2], 'disturbance.amplitude': [0.0, 1.0]},
    'random': {'plant.mass_factor': {'uniform': [0.7, 1.3]},
               'loop.position_noise': {'choice': [0.0, 1e-3]},
               'plant.damping': {'uniform': [0.0, 0.5]},
               'loop.effort_limit': {'choice': [0.0, 300.0]}},
    'draws': 2,
    'fixed': {'disturbance.type': 'paper', 'loop.velocity_noise': 1e-3,
              'loop.position_step': 1e-4, 'loop.jitter_distribution': 'uniform'},
    'initial_states': {'count': 5, 'position': [-2.0, 2.0], 'velocity': [-2.0, 2.0]},
    'metrics': ['output_error_final', 'position_error_final', 'output_error_peak_late',
                'position_error_peak_late', 'iae', 'settling_time', 'torque_peak',
                'torque_total_variation', 'attractor_entry', 'diverged', 'diverged_at'],
}


def _single(study: Study, run_id: int):
    """Return run ``run_id`` simulated alone by ``simulate`` from its settings."""
    values = {k: v[0] for k, v in study.settings([run_id]).items()}
    q0, qd0 = (a[0] for a in study.initial([run_id], 4))
    law = FeedbackLinearization(MODEL, float(values['controller.eps']), 50.0, 'exact', 1e-3)
    mass = float(values['plant.mass_factor'])
    plant = ArmModel(plant_parameters(MODEL.params, mass, 1.0, 1.0))   # masses only
    if values['plant.damping'] > 0:
        plant = DampedArm(plant, float(values['plant.damping']))
    effects = LoopEffects(run_keys(study.seed, [run_id]), 4, int(values['loop.delay']),
                          int(values['loop.jitter']), 'uniform', 0.5,
                          float(values['loop.position_noise']), 1e-3, 1e-4, 0.0)
    sensor, delays = single_run(effects)
    amplitude = float(values['disturbance.amplitude'])
    limit = float(values['loop.effort_limit'])
    disturbance = Disturbance(amplitude, 1.0, 0.0, (0, 2), MODEL.n_joints) if amplitude else None
    return simulate(law, ConstantReference(Y, n_joints=4), q0, qd0, study.duration, 1e-3,
                    plant=plant,
                    disturbance=disturbance, effort_limit=limit or None, sensor=sensor,
                    delays=delays)


def _expected(run, late: float, radius: float) -> dict:
    """Return the metrics of one recorded run from ``flma_ros.metrics``."""
    e = metrics.output_error(run.q, run.qd, run.reference_position)
    eta = metrics.position_error(run.q, run.reference_position)
    return {
        'output_error_final': np.abs(e[-1]).max(), 'position_error_final': np.abs(eta[-1]).max(),
        'output_error_peak_late': metrics.peak_after(run.t, e, late),
        'position_error_peak_late': metrics.peak_after(run.t, eta, late),
        'iae': metrics.integral_abs_error(run.t, e).max(),
        'settling_time': metrics.settling_time(run.t, e).max(),
        'torque_peak': np.abs(run.tau).max(), 'torque_total_variation':
        metrics.total_variation(run.tau),
        'attractor_entry': metrics.entry_time(run.t, metrics.error_norm(e, eta), radius),
    }


@pytest.fixture(scope='module')
def mixed():
    study = Study(STUDY)
    plan = check_study(study)
    columns, _ = simulate_runs(study, plan.order)
    order = np.argsort(columns['run_id'])
    return study, {name: np.asarray(value)[order] for name, value in columns.items()}


def test_a_batch_equals_its_runs_simulated_alone(mixed):
    study, rows = mixed
    assert study.n_runs == 3 * 2 * 2 * 2 * 2 * 5 == rows['run_id'].size
    diverged = np.nonzero(rows['diverged'])[0]
    converged = np.nonzero(~rows['diverged'])[0]
    assert diverged.size > 10 and converged.size > 100      # both kinds are in the sample
    rng = np.random.default_rng(0)
    sample = np.concatenate([rng.choice(converged, 14, replace=False),
                             rng.choice(diverged, 4, replace=False)])
    for i in sample:
        run = _single(study, int(rows['run_id'][i]))
        assert bool(run.diverged) == bool(rows['diverged'][i]), i
        if run.diverged:
            assert rows['diverged_at'][i] == pytest.approx(run.t[-1], rel=1e-12)
            assert all(math.isnan(rows[name][i]) for name in ('iae', 'output_error_final'))
            continue
        amplitude = rows['disturbance.amplitude'][i]
        radius, _ = attractor_radius(rows['controller.eps'][i], 50.0, 20000.0, Disturbance(
            amplitude, 1.0, 0.0, (0, 2), MODEL.n_joints) if amplitude else None)
        expected = _expected(run, study.late, metrics.membership_radius(radius, 1e-3))
        for name, value in expected.items():
            got = rows[name][i]
            assert got == pytest.approx(value, rel=1e-12, abs=1e-15, nan_ok=True), (i, name)


def test_the_law_takes_one_gain_per_run():
    # FeedbackLinearization.torque broadcasts an (N, n) gain: PerRunGains relies on it
    laws = [FeedbackLinearization(MODEL, eps, alpha, 'exact', 1e-3)
            for eps, alpha in ((0.01, 50.0), (0.2, 50.0), (1.0, 7.0))]
    rng = np.random.default_rng(4)
    q, qd = rng.uniform(-2, 2, (3, 4)), rng.uniform(-2, 2, (3, 4))
    ref = ConstantReference(Y, n_joints=4).sample(0.0)
    together = PerRunGains.from_controllers(laws).torque(0.0, q, qd, ref)
    for i, law in enumerate(laws):
        np.testing.assert_allclose(together[i], law.torque(0.0, q[i], qd[i], ref), rtol=1e-13)


def test_a_jittered_command_overtaken_by_a_newer_one_never_acts():
    # command j arrives at j + d_j; the newest arrived acts (loop_effects): by hand
    delays = {0: 3, 1: 1, 2: 0, 3: 2, 4: 0, 5: 0}
    queue = CommandQueue(delays=delays.get)
    acting = [queue.push(k, np.full(1, float(k)))[0] for k in range(6)]
    # k=0,1: nothing yet; k=2: 1 (arrived at 2) and 2 (at 2): 2; k=3: 0 arrives, older: 2;
    # k=4: 4; k=5: 3 arrives at 5 but 4 is newer, 5 arrives: 5
    assert acting == [0.0, 0.0, 2.0, 2.0, 4.0, 5.0]


def test_a_fixed_delay_without_jitter_is_simulates_delay():
    effects = LoopEffects(run_keys(1, [0]), 4, delay=2)
    q0, qd0 = np.ones(4), np.zeros(4)
    law = FeedbackLinearization(MODEL, 1.0, 50.0, 'exact', 1e-3)
    old = simulate(law, ConstantReference(Y, n_joints=4), q0, qd0, 0.05, 1e-3, delay=2)
    new = simulate(law, ConstantReference(Y, n_joints=4), q0, qd0, 0.05, 1e-3,
                   delays=single_run(effects)[1])
    np.testing.assert_array_equal(old.q, new.q)


def _write_study(tmp_path, **changes):
    study = dict(STUDY, **changes)
    path = tmp_path / 'study.yaml'
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    return path


def _main(*args):
    err = io.StringIO()
    old = sys.stderr
    sys.stderr = err
    try:
        code = cli.main([str(a) for a in args])
    finally:
        sys.stderr = old
    return code, err.getvalue()


def test_the_dataset_is_one_parquet_row_per_run_with_provenance(tmp_path, mixed):
    import pyarrow.parquet as pq
    study, rows = mixed
    path = _write_study(tmp_path)
    code, _ = _main(path, '--out', tmp_path / 'out', '--workers', '0', '--batch-size', '60',
                    '--no-report')
    assert code == 0
    files = sorted((tmp_path / 'out' / 'runs').glob('batch-*.parquet'))
    assert len(files) == math.ceil(study.n_runs / 60)
    table = load(tmp_path / 'out')
    schema = table.schema
    assert str(schema.field('run_id').type) == 'int64'
    for name in ('controller.eps', 'plant.mass_factor', 'iae', 'diverged_at'):
        assert str(schema.field(name).type) == 'double', name
    for name in ('loop.delay', 'loop.jitter', 'initial_state'):
        assert str(schema.field(name).type) == 'int64', name
    for name in ('diverged', 'converged'):
        assert str(schema.field(name).type) == 'bool', name
    assert table.column('run_id').to_pylist() == list(range(study.n_runs))
    # batches of 60 and one of 240: equal to the last bits einsum's summation order allows
    np.testing.assert_allclose(table.column('iae').to_numpy(), rows['iae'], rtol=1e-12)
    import json
    meta = json.loads(pq.read_schema(files[0]).metadata[b'flma_ros.sweep'])
    assert meta['digest'] == study.digest() and meta['provenance']['seed'] == 11
    assert 'commit' in meta['provenance'] and meta['provenance']['package'] == 'flma_ros'
    pandas = pytest.importorskip('pandas')
    frame = pandas.read_parquet(tmp_path / 'out' / 'runs').sort_values('run_id')
    np.testing.assert_allclose(frame['iae'].to_numpy(), rows['iae'], rtol=1e-12)


def test_a_study_killed_half_way_resumes_without_rerunning_a_batch(tmp_path):
    path = _write_study(tmp_path, duration=1.0)
    out = tmp_path / 'out'
    command = [sys.executable, '-m', 'flma_ros', 'sweep', str(path), '--out', str(out),
               '--workers', '0', '--batch-size', '20', '--no-report']
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    total = math.ceil(Study(yaml.safe_load(path.read_text())).n_runs / 20)
    deadline = time.monotonic() + 600
    try:
        while len(list((out / 'runs').glob('batch-*.parquet'))) < total // 2:
            assert proc.poll() is None and time.monotonic() < deadline, 'finished too early'
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns)
              for p in (out / 'runs').glob('batch-*.parquet')}
    assert total // 2 <= len(before) < total
    done = proc.returncode
    assert done == -signal.SIGKILL
    resumed = subprocess.run(command + ['--resume'], capture_output=True, text=True,
                             timeout=900)
    assert resumed.returncode == 0, resumed.stderr
    assert f'{20 * len(before)} done, {240 - 20 * len(before)} to run' in resumed.stdout
    after = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns)
             for p in (out / 'runs').glob('batch-*.parquet')}
    assert all(after[name] == stamp for name, stamp in before.items())
    assert len(after) == total
    ids = load(out).column('run_id').to_pylist()
    assert ids == list(range(240))


@pytest.mark.parametrize('changes, message', [
    ({'grid': {'controller.esp': [0.1]}},
     "grid.controller.esp: unknown key (did you mean 'controller.eps'?)"),
    ({'grid': {'loop.dealy': [1]}}, "grid.loop.dealy: unknown key (did you mean 'loop.delay'?)"),
    ({'grid': {'controller.eps': [0.1, -1.0]}},
     'grid.controller.eps[1]: controller.eps must be > 0, got -1'),
    ({'fixed': {'loop.delay': 1.5}}, 'fixed.loop.delay: must be a whole number, got 1.5'),
    ({'random': {'plant.mass_factor': {'uniform': [1.2, 0.8]}}},
     'random.plant.mass_factor.uniform: needs low < high, got [1.2, 0.8]'),
    ({'metrics': ['iea']}, "metrics[0]: unknown metric 'iea' (did you mean 'iae'?)"),
    ({'durations': 1.0}, "durations: unknown key (did you mean 'duration'?)"),
    ({'fixed': {'plant.friction': 0.5}},
     'plant.friction needs plant.engine mujoco'),
    ({'grid': {'controller.method': ['lqr', 'fuzy']}},
     'grid.controller.method[1]: controller.method must be one of'),
])
def test_a_bad_study_gets_one_line_naming_the_key_before_any_run(tmp_path, changes, message):
    study = {'duration': 0.1, **changes}
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    code, err = _main(path, '--out', tmp_path / 'out', '--workers', '0')
    assert code == 2
    assert err.count('\n') == 1 and err.startswith(f'sweep: {path}: ') and message in err, err
    assert not (tmp_path / 'out').exists()


def test_a_study_that_is_no_yaml_or_no_file_gets_one_line(tmp_path):
    path = tmp_path / 'broken.yaml'
    path.write_text('grid: [a\n')
    for target in (path, tmp_path / 'missing.yaml'):
        code, err = _main(target, '--workers', '0')
        assert code == 2 and err.count('\n') == 1 and str(target) in err, err


def _children():
    import psutil
    return {p.pid: p for p in psutil.Process().children(recursive=True)}


def test_a_local_cluster_runs_the_study_and_leaves_no_process(tmp_path, mixed, capsys):
    pytest.importorskip('distributed')
    import psutil
    study, rows = mixed
    small = dict(STUDY, grid=dict(STUDY['grid'], **{'controller.eps': [0.05]}))
    path = tmp_path / 'small.yaml'
    path.write_text(yaml.safe_dump(small, sort_keys=False))
    before = set(_children())
    code, _ = _main(path, '--out', tmp_path / 'dask', '--workers', '2', '--batch-size', '40',
                    '--no-report')
    assert code == 0
    assert 'workers: 2; dashboard: ' in capsys.readouterr().out
    deadline = time.monotonic() + 30
    left = {}
    while time.monotonic() < deadline:
        left = {pid: p for pid, p in _children().items() if pid not in before}
        # multiprocessing's resource tracker serves this process until it exits: not a worker
        left = {pid: p for pid, p in left.items() if p.status() != psutil.STATUS_ZOMBIE
                and 'multiprocessing.resource_tracker' not in ' '.join(p.cmdline())}
        if not left:
            break
        time.sleep(0.2)
    assert not left, [p.cmdline() for p in left.values()]
    dask = load(tmp_path / 'dask')
    ids = np.asarray(dask.column('run_id').to_pylist())
    in_mixed = np.nonzero(rows['controller.eps'] == 0.05)[0]
    # the same runs (by their settings) as the in-process batch of the whole study
    assert ids.size == in_mixed.size
    np.testing.assert_allclose(dask.column('iae').to_numpy(), _rerun_column(small, 'iae'),
                               rtol=1e-12)


def _rerun_column(study_mapping, name):
    study = Study(study_mapping)
    columns, _ = simulate_runs(study, np.arange(study.n_runs))
    return np.asarray(columns[name])


def test_rerun_writes_the_time_series_of_one_run(tmp_path, mixed):
    study, rows = mixed
    path = _write_study(tmp_path)
    run_id = int(np.nonzero(~rows['diverged'])[0][7])
    out = tmp_path / 'one'
    code, _ = _main(path, '--out', out, '--rerun', run_id)
    assert code == 0
    series = np.genfromtxt(out / f'rerun-{run_id}.csv', delimiter=',', names=True)
    assert series['t'][-1] == pytest.approx(study.duration)
    t = series['t']
    q = np.column_stack([series[f'q{j}'] for j in range(1, 5)])
    qd = np.column_stack([series[f'qd{j}'] for j in range(1, 5)])
    y = np.column_stack([series[f'y{j}'] for j in range(1, 5)])
    e = metrics.output_error(q, qd, y)
    assert metrics.integral_abs_error(t, e).max() == pytest.approx(rows['iae'][run_id],
                                                                   rel=1e-12)
    run = _single(study, run_id)
    np.testing.assert_allclose(q, run.q, rtol=0, atol=1e-12)
    import pyarrow.parquet as pq
    assert pq.read_table(out / f'rerun-{run_id}.parquet').num_rows == t.size


def test_the_report_maps_two_axes_with_both_boundaries(tmp_path):
    study = {'name': 'map', 'duration': 0.2, 'grid': {
        'controller.eps': [0.003, 0.01, 0.1], 'loop.delay': [0, 1, 2, 3]},
        'metrics': ['output_error_final', 'diverged']}
    path = tmp_path / 'map.yaml'
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    code, _ = _main(path, '--out', tmp_path / 'out', '--workers', '0')
    assert code == 0
    report = (tmp_path / 'out' / 'report.md').read_text()
    assert '![map](figures/map.png)' in report and '--rerun ID' in report
    assert (tmp_path / 'out' / 'figures' / 'map.png').stat().st_size > 10_000
    # worst runs first: the diverged ones, with their settings
    table = report.split('## Worst runs', 1)[1]
    first = [line for line in table.splitlines()
             if line.startswith('| ') and 'run_id' not in line and '---' not in line]
    assert '| yes |' in first[0] and '| no |' in first[-1]


@pytest.mark.parametrize('eps', [0.003, 0.01, 0.1])
def test_the_theoretical_delay_limit_is_the_sampled_criterion(eps):
    # e[k+1] = e[k] - K T e[k-d] is stable iff K T < 2 sin(pi / (2 (2 d + 1))) (sampling.py)
    loop_gain = -math.expm1(-50.0 * 1e-3 / eps)
    expected = max(d for d in range(200) if loop_gain < 2 * math.sin(math.pi / (2 * (2 * d + 1))))
    assert sigma_delay_limit(50.0, eps, 1e-3, 'exact') == expected


def test_scheduler_sends_the_batches_to_an_existing_cluster(tmp_path, capsys):
    distributed = pytest.importorskip('distributed')
    small = dict(STUDY, grid=dict(STUDY['grid'], **{'controller.eps': [1.0]}), draws=1)
    path = tmp_path / 'small.yaml'
    path.write_text(yaml.safe_dump(small, sort_keys=False))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        code, _ = _main(path, '--out', tmp_path / 'out', '--scheduler', cluster.scheduler_address,
                        '--batch-size', '20', '--no-report')
        assert code == 0
        transitions = cluster.scheduler.transition_counter     # the cluster ran the batches
    assert 'workers: 1; dashboard: ' in capsys.readouterr().out and transitions > 0
    np.testing.assert_allclose(load(tmp_path / 'out').column('iae').to_numpy(),
                               _rerun_column(small, 'iae'), rtol=1e-12)
    code, err = _main(path, '--out', tmp_path / 'other', '--scheduler', 'tcp://127.0.0.1:9')
    assert code == 2 and err.startswith('sweep: --scheduler tcp://127.0.0.1:9: cannot connect')


def test_the_report_maps_categorical_axes(tmp_path):
    study = {'name': 'methods', 'duration': 0.05, 'grid': {
        'controller.method': ['feedback_linearization', 'pd'], 'loop.delay': [0, 1]},
        'metrics': ['output_error_final', 'diverged']}
    path = tmp_path / 'methods.yaml'
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    code, err = _main(path, '--out', tmp_path / 'out', '--workers', '0')
    assert code == 0, err
    assert (tmp_path / 'out' / 'figures' / 'map.png').stat().st_size > 10_000
