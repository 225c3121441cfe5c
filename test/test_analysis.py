"""
``analyze``: bags written with rosbags' Writer for trajectories with closed-form metrics.

Every expected value is computed here from the trajectory that was written
(exponentials, sines), never by the code under test.
"""

import atexit
import contextlib
import io
import json
import math
from pathlib import Path
import re
import shutil
import subprocess
import sys
import tempfile

from flma_ros.bag import storage_sqlite3 as bag_sqlite
from flma_ros.bag.cdr import decode_float_arrays, decode_joint_states, Status
from flma_ros.bag.reader import read_contents, read_run, Selection
from flma_ros.bag.writer import BagRecorder, RESERVE_NAME
from flma_ros.tools import analyze as analysis
from flma_ros.tools.analyze import analyze_run, Options, Progress
from helpers import run_analyze
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

TS = get_typestore(Stores.ROS2_JAZZY)
JointState = TS.types['sensor_msgs/msg/JointState']
Header = TS.types['std_msgs/msg/Header']
Time = TS.types['builtin_interfaces/msg/Time']
Float64MultiArray = TS.types['std_msgs/msg/Float64MultiArray']
Layout = TS.types['std_msgs/msg/MultiArrayLayout']
JS, FA = JointState.__msgtype__, Float64MultiArray.__msgtype__
NAMES = ['joint1', 'joint2', 'joint3', 'joint4']
Y = 0.5
A = np.array([0.4, -0.2, 0.3, 0.1])
LAMBDA = 2.0
T_END = 5.0
RATE = 1000
JSON_REL = 5e-6             # the JSON document keeps 6 significant digits
PACKAGE = {'flma_ros': json.dumps({'output': 'sigma', 'joint_names': NAMES})}


def _joint_state(ns, names, position, velocity=(), effort=()):
    return JointState(header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id=''), name=list(names),
                      position=np.asarray(position, float), velocity=np.asarray(velocity, float),
                      effort=np.asarray(effort, float))


def _array(values):
    return Float64MultiArray(layout=Layout(dim=[], data_offset=0),
                             data=np.asarray(values, float))


def _plugin(storage):
    return StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3


#: bags already written in this run, by what was asked: {key: folder}; a test gets a copy of
#: its own at the path it names (writing one costs ~0.6 s, copying it ~2 ms)
_WRITTEN = {}


def _cached(write):
    """Make ``write(path, ...)`` write each distinct bag once and copy it to ``path``."""
    def cached(path, *args, **kwargs):
        # the storage file is named after the bag's folder: the key has that name
        key = (write.__name__, Path(path).name, repr(args), repr(sorted(
            (name, sorted(value) if isinstance(value, (set, frozenset)) else value)
            for name, value in kwargs.items())))
        if key not in _WRITTEN:
            if not _WRITTEN:
                cache = Path(tempfile.mkdtemp(prefix='flma_ros_test_bags_'))
                atexit.register(shutil.rmtree, cache, ignore_errors=True)
                _WRITTEN[None] = cache
            folder = _WRITTEN[None] / str(len(_WRITTEN))
            folder.mkdir()
            _WRITTEN[key] = write(folder / Path(path).name, *args, **kwargs)
        shutil.copytree(_WRITTEN[key], path)
        return path
    cached.__doc__ = write.__doc__
    return cached


@_cached
def write_bag(path, storage='mcap', reference=True, commands=True, states=True, names=NAMES,
              reference_names=NAMES, custom=None, shuffle_names=False, skip=(),
              reversed_stamps=False, reference_skip=(), compression=None):
    """Write theta = y + a exp(-2 t), its rate -2 a exp(-2 t): sigma - y = -a exp(-2 t)."""
    writer = Writer(path, version=9, storage_plugin=_plugin(storage))
    if compression is not None:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        for key, value in (custom or {}).items():
            writer.set_custom_data(key, value)
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        ref = writer.add_connection('/flma/reference', JS, typestore=TS)
        cmd = writer.add_connection('/effort_controller/commands', FA, typestore=TS)
        count = int(T_END * RATE) + 1
        for n in range(count):
            k = count - 1 - n if reversed_stamps else n
            if k in skip:
                continue
            t = k / RATE
            ns = k * 10**9 // RATE
            log = n * 10**9 // RATE                # receive order
            q = Y + A * math.exp(-LAMBDA * t)
            qd = -LAMBDA * A * math.exp(-LAMBDA * t)
            order = np.arange(4)[::-1] if shuffle_names and k % 2 else np.arange(4)
            if states:
                msg = _joint_state(ns, [names[i] for i in order], q[order], qd[order],
                                   np.full(4, math.sin(t))[order])
                writer.write(js, log + 1000, TS.serialize_cdr(msg, JS))
            if reference and k not in reference_skip:
                msg = _joint_state(ns, reference_names, np.full(4, Y), np.zeros(4))
                writer.write(ref, log + 2000, TS.serialize_cdr(msg, JS))
            if commands:
                writer.write(cmd, log + 3000, TS.serialize_cdr(_array(np.full(4, math.sin(t))),
                                                               FA))
    return path


# a robot that is not the FLMA: six joints with long names at 500 Hz, epoch stamps, and a
# gripper publishing its own JointState on the same topic every tenth period
ROBOT = ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
         'wrist_2_joint', 'wrist_3_joint']
GRIPPER = ['gripper_left_finger_joint', 'gripper_right_finger_joint']
ROBOT_A = np.array([0.3, -0.25, 0.2, -0.15, 0.1, 0.05])
ROBOT_Y = 0.2
ROBOT_RATE = 500
ROBOT_END = 4.0
EPOCH_NS = 1_734_000_000_123_456_789


@_cached
def write_robot_bag(path, storage='mcap', topic='/joint_states', gripper=True, custom=None):
    """theta_i = 0.2 + a_i exp(-2 t), effort_i = (i + 1) sin t; the gripper holds 0.04."""
    with Writer(path, version=9, storage_plugin=_plugin(storage)) as writer:
        for key, value in (custom or {}).items():
            writer.set_custom_data(key, value)
        js = writer.add_connection(topic, JS, typestore=TS)
        for k in range(int(ROBOT_END * ROBOT_RATE) + 1):
            t = k / ROBOT_RATE
            ns = EPOCH_NS + k * 10**9 // ROBOT_RATE
            decay = math.exp(-LAMBDA * t)
            msg = _joint_state(ns, ROBOT, ROBOT_Y + ROBOT_A * decay, -LAMBDA * ROBOT_A * decay,
                               (np.arange(6) + 1) * math.sin(t))
            writer.write(js, ns + 200_000, TS.serialize_cdr(msg, JS))
            if gripper and k % 10 == 5:
                msg = _joint_state(ns + 1000, GRIPPER, [0.04, 0.04], [0.0, 0.0])
                writer.write(js, ns + 300_000, TS.serialize_cdr(msg, JS))
    return path


def _analyze(*args, process=False):
    """Run analyze with ``args``: in this process, or as a user does, in its own."""
    if process:
        return subprocess.run([sys.executable, '-m', 'flma_ros', 'analyze', *map(str, args)],
                              capture_output=True, text=True, timeout=120)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = analysis.main([str(a) for a in args])
        except SystemExit as exc:          # argparse's errors
            code = exc.code
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def _doc(capsys, *args):
    code, out, err = run_analyze(capsys, *args, '--json')
    assert code == 0, err
    return json.loads(out)['bags']


def _closed_form_checks(doc, rel=JSON_REL):
    """Check sigma - y = -a (1 - lambda) exp(-lambda t) per joint (the FLMA bag, sigma)."""
    assert doc['output'] == 'sigma'
    for j, joint in enumerate(doc['joints']):
        a = abs(A[j]) * abs(1 - LAMBDA)
        assert joint['name'] == NAMES[j]
        assert joint['output_error_final'] == pytest.approx(a * math.exp(-LAMBDA * T_END),
                                                            rel=rel)
        assert joint['iae'] == pytest.approx(a / LAMBDA * (1 - math.exp(-LAMBDA * T_END)),
                                             rel=1e-5)
        assert joint['ise'] == pytest.approx(a**2 / (2 * LAMBDA)
                                             * (1 - math.exp(-2 * LAMBDA * T_END)), rel=1e-5)
        assert joint['settling_time'] == pytest.approx(math.log(50) / LAMBDA, abs=1e-3)
        assert joint['rate_fit'] == pytest.approx(LAMBDA, rel=1e-3)


# -- the metrics, in closed form ------------------------------------------------------

@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_metrics_in_closed_form(tmp_path, capsys, storage):
    bag = write_bag(tmp_path / 'bag', storage, custom=PACKAGE)
    doc = _doc(capsys, bag, '--radius', '0.1')[0]
    assert doc['path'] == str(bag)
    assert doc['messages'] == {'/joint_states': 5001, '/flma/reference': 5001,
                               '/effort_controller/commands': 5001}
    _closed_form_checks(doc)
    # ||[e; eta]|| = ||a|| sqrt((1 - lambda)^2 + 1) exp(-lambda t) enters r = 0.1 at:
    norm0 = np.linalg.norm(A) * math.sqrt((1 - LAMBDA) ** 2 + 1)
    entry = math.log(norm0 / 0.1) / LAMBDA
    assert doc['attractor']['radius'] == 0.1
    assert doc['attractor']['entry_time'] == pytest.approx(entry, abs=1e-3)
    assert doc['attractor']['inside_fraction'] == pytest.approx(1 - entry / T_END, abs=1e-3)
    # torque sin t on every joint: total variation (1 + 2 + (1 + sin 5)) per joint
    tv = 1 + 2 + (math.sin(T_END) + 1)
    assert doc['torque_total_variation'] == pytest.approx(4 * tv, rel=1e-5)
    assert doc['torque_peak'] == pytest.approx(1.0, rel=1e-6)


def test_python_api_keeps_full_precision_and_does_not_change_the_run(tmp_path):
    run = read_run(write_bag(tmp_path / 'bag', reference_skip={7, 8}, custom=PACKAGE))
    before = (run.damage, run.t.copy())
    result = analyze_run(run)
    assert '2 states without a /flma/reference of the same stamp were left out' in result.damage
    assert result.joints[0].output_error_final == pytest.approx(
        0.4 * math.exp(-LAMBDA * T_END), rel=1e-12)
    assert run.damage == before[0] and np.array_equal(run.t, before[1])
    again = analyze_run(run)
    assert again.damage == result.damage


def test_position_output_norm_is_theta_minus_y(tmp_path, capsys):
    """In position mode e and eta are both theta - y: the norm is ||theta - y||, once."""
    bag = write_bag(tmp_path / 'flma', custom=PACKAGE)
    doc = _doc(capsys, bag, '--output', 'position', '--radius', '0.1', '--csv',
               tmp_path / 'csv')[0]
    for j, joint in enumerate(doc['joints']):
        assert joint['output_error_final'] == pytest.approx(abs(A[j]) * math.exp(-10),
                                                            rel=JSON_REL)
    # by hand: ||theta - y|| = ||a|| exp(-2 t), ||a|| = sqrt(0.16 + 0.04 + 0.09 + 0.01)
    norm0 = math.sqrt(0.16 + 0.04 + 0.09 + 0.01)
    entry = math.log(norm0 / 0.1) / LAMBDA
    assert doc['attractor']['entry_time'] == pytest.approx(entry, abs=1.5e-3)
    assert doc['attractor']['inside_fraction'] == pytest.approx(1 - entry / T_END, abs=1e-3)
    rows = (tmp_path / 'csv' / 'flma.csv').read_text().splitlines()
    header = rows[0].split(',')
    first = dict(zip(header, map(float, rows[1].split(','))))
    assert first['norm'] == pytest.approx(norm0, rel=1e-12)
    assert not any(name.startswith('e_') for name in header)       # e would repeat eta


def test_output_defaults_to_position_without_package_metadata(tmp_path, capsys):
    plain = write_bag(tmp_path / 'plain')
    doc = _doc(capsys, plain)[0]
    assert doc['output'] == 'position'
    assert 'without flma_ros metadata' in doc['output_source']
    package = write_bag(tmp_path / 'package', custom=PACKAGE)
    doc = _doc(capsys, package)[0]
    assert doc['output'] == 'sigma' and doc['output_source'] == \
        "the bag's flma_ros metadata: what the controller tracked"
    tracked = write_bag(tmp_path / 'tracked',
                        custom={'flma_ros': json.dumps({'output': 'position'})})
    assert _doc(capsys, tracked)[0]['output'] == 'position'
    code, out, _ = run_analyze(capsys, plain)
    assert code == 0
    assert 'output position: theta (from the default for a bag without flma_ros metadata)' in out


def test_command_line_reference_wins_over_the_bags(tmp_path, capsys):
    bag = write_bag(tmp_path / 'bag')                 # /flma/reference holds y = 0.5
    doc = _doc(capsys, bag, '--reference', '0.6')[0]
    assert doc['reference_source'].startswith('--reference (command line)')
    assert '/flma/reference is not used' in doc['reference_source']
    for j, joint in enumerate(doc['joints']):
        expected = abs(Y + A[j] * math.exp(-LAMBDA * T_END) - 0.6)
        assert joint['output_error_final'] == pytest.approx(expected, rel=JSON_REL)
    code, out, _ = run_analyze(capsys, bag, '--reference', '0.6')
    assert 'reference from --reference (command line)' in out


def test_reference_from_the_command_line_or_the_bag(tmp_path, capsys):
    bag = write_bag(tmp_path / 'bag', reference=False)
    doc = _doc(capsys, bag, '--reference', str(Y), '--output', 'sigma')[0]
    assert doc['reference_source'] == '--reference (command line)'
    _closed_form_checks(doc)
    custom = {'flma_ros': json.dumps({'reference': {'type': 'constant', 'value': [Y] * 4},
                                      'method': 'pd', 'radius': 0.2, 'output': 'sigma'})}
    bag2 = write_bag(tmp_path / 'bag2', reference=False, custom=custom)
    doc = _doc(capsys, bag2)[0]
    assert doc['reference_source'].startswith("the bag's flma_ros metadata")
    assert doc['attractor']['radius'] == 0.2
    _closed_form_checks(doc)


def test_a_six_joint_bag_takes_its_reference_from_its_metadata(tmp_path, capsys):
    # one value for every joint, as a controller node records it: six joints, not the FLMA's 4
    custom = {'flma_ros': json.dumps({'reference': {'type': 'constant', 'value': [ROBOT_Y]}})}
    doc = _doc(capsys, write_robot_bag(tmp_path / 'ur', custom=custom))[0]
    assert doc['reference_source'].startswith("the bag's flma_ros metadata")
    assert doc['joint_names'] == ROBOT
    for i, joint in enumerate(doc['joints']):
        assert joint['output_error_final'] == pytest.approx(
            abs(ROBOT_A[i]) * math.exp(-LAMBDA * ROBOT_END), rel=JSON_REL)


def test_time_varying_reference_is_paired_by_stamp(tmp_path, capsys):
    """A reference 0.5 + 0.2 sin 2t, shuffled, every 7th missing: eta = a exp(-2 t)."""
    rng = np.random.default_rng(4)
    count = int(T_END * RATE) + 1
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        ref = writer.add_connection('/flma/reference', JS, typestore=TS)
        references = []
        for k in range(count):
            t, ns = k / RATE, k * 10**6
            y, yd = 0.5 + 0.2 * math.sin(2 * t), 0.4 * math.cos(2 * t)
            decay = math.exp(-LAMBDA * t)
            msg = _joint_state(ns, NAMES, y + A * decay, yd - LAMBDA * A * decay)
            writer.write(js, ns + 1000, TS.serialize_cdr(msg, JS))
            if k % 7 != 3:
                references.append(_joint_state(ns, NAMES, np.full(4, y), np.full(4, yd)))
        for n, index in enumerate(rng.permutation(len(references))):
            writer.write(ref, n * 10**6 + 2000, TS.serialize_cdr(references[index], JS))
    doc = _doc(capsys, tmp_path / 'bag', '--output', 'position')[0]
    assert doc['reference_source'] == '/flma/reference (paired by stamp)'
    missing = len([k for k in range(count) if k % 7 == 3])
    assert f'{missing} states without a /flma/reference of the same stamp were left out' \
        in doc['damage']
    assert doc['states'] == count - missing
    last = max(k for k in range(count) if k % 7 != 3) / RATE
    for j, joint in enumerate(doc['joints']):
        assert joint['output_error_final'] == pytest.approx(abs(A[j]) * math.exp(-LAMBDA * last),
                                                            rel=JSON_REL)
        assert joint['iae'] == pytest.approx(abs(A[j]) / LAMBDA * (1 - math.exp(-LAMBDA * last)),
                                             rel=1e-4)


def test_joints_are_mapped_by_name(tmp_path):
    bag = write_bag(tmp_path / 'bag', shuffle_names=True, custom=PACKAGE)
    run = read_run(bag)
    assert run.joint_names == tuple(NAMES)
    _closed_form_checks(analyze_run(run).as_dict())


# -- another robot's bag: one time base, joints selected, other joints counted ----------------

@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_of_a_six_joint_robot_with_a_gripper(tmp_path, capsys, storage):
    bag = write_robot_bag(tmp_path / 'ur', storage)
    docs = _doc(capsys, bag, '--reference', str(ROBOT_Y), '--radius', '0.05', '--csv',
                tmp_path / 'csv')
    doc = docs[0]
    assert doc['joint_names'] == ROBOT
    assert doc['joints_source'] == 'the first /joint_states message'
    assert doc['output'] == 'position'
    assert doc['damage'] == []                                        # a gripper is normal
    assert doc['notes'] == ['200 /joint_states messages carry only other joints '
                            f'({", ".join(GRIPPER)}): counted, not used']
    assert doc['messages']['/joint_states'] == 2001 + 200
    # one time base: seconds from the first state
    assert doc['first_stamp'] == f'{EPOCH_NS // 10**9}.{EPOCH_NS % 10**9:09d}'
    assert doc['duration'] == ROBOT_END and doc['window'] == [0.0, ROBOT_END]
    for i, joint in enumerate(doc['joints']):
        a = abs(ROBOT_A[i])
        assert joint['output_error_final'] == pytest.approx(a * math.exp(-LAMBDA * ROBOT_END),
                                                            rel=JSON_REL)
        assert joint['iae'] == pytest.approx(a / LAMBDA * (1 - math.exp(-LAMBDA * ROBOT_END)),
                                             rel=1e-5)
        assert joint['settling_time'] == pytest.approx(math.log(50) / LAMBDA, abs=2e-3)
        assert joint['rate_fit'] == pytest.approx(LAMBDA, rel=1e-3)
    entry = math.log(np.linalg.norm(ROBOT_A) / 0.05) / LAMBDA
    assert doc['attractor']['entry_time'] == pytest.approx(entry, abs=2e-3)
    # the effort is (i + 1) sin t: peak 6 sin(pi/2)... over 0..4 s, total variation
    # sum_i (i + 1) (1 + 1 - sin 4)
    assert doc['torque_source'] == 'JointState.effort'
    assert doc['torque_peak'] == pytest.approx(6.0, rel=1e-5)
    assert doc['torque_total_variation'] == pytest.approx(21 * (2 - math.sin(ROBOT_END)),
                                                          rel=1e-5)
    rows = (tmp_path / 'csv' / 'ur.csv').read_text().splitlines()
    header = rows[0].split(',')
    assert len(header) == len(set(header))
    assert header[:2] == ['t', f'q_{ROBOT[0]}'] and header[-1] == f'tau_{ROBOT[-1]}'
    times = [float(row.split(',')[0]) for row in rows[1:]]
    assert times[0] == 0.0 and times[-1] == pytest.approx(ROBOT_END, abs=1e-9)
    last = dict(zip(header, map(float, rows[-1].split(','))))
    assert last[f'tau_{ROBOT[2]}'] == pytest.approx(3 * math.sin(ROBOT_END), rel=1e-12)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_joints_option_selects_by_name(tmp_path, capsys, storage):
    bag = write_robot_bag(tmp_path / 'ur', storage)
    chosen = [ROBOT[5], ROBOT[0], ROBOT[2]]
    doc = _doc(capsys, bag, '--joints', ','.join(chosen), '--reference', str(ROBOT_Y),
               '--radius', '0.05')[0]
    assert doc['joint_names'] == chosen and doc['joints_source'] == '--joints'
    assert doc['damage'] == []
    assert doc['notes'] == [f'200 /joint_states messages carry only other joints '
                            f'({", ".join(GRIPPER)}): counted, not used',
                            f'/joint_states also carries the joints {ROBOT[1]}, {ROBOT[3]}, '
                            f'{ROBOT[4]}: not selected (--joints selects)']
    for name, joint in zip(chosen, doc['joints']):
        a = abs(ROBOT_A[ROBOT.index(name)])
        assert joint['output_error_final'] == pytest.approx(a * math.exp(-LAMBDA * ROBOT_END),
                                                            rel=JSON_REL)
    norm0 = np.linalg.norm(ROBOT_A[[5, 0, 2]])
    assert doc['attractor']['entry_time'] == pytest.approx(math.log(norm0 / 0.05) / LAMBDA,
                                                           abs=2e-3)
    gripper = _doc(capsys, bag, '--joints', ','.join(GRIPPER), '--reference', '0.04')[0]
    assert gripper['joint_names'] == GRIPPER
    assert gripper['states'] == 200
    assert '2001 /joint_states messages carry only other joints' in gripper['notes'][0]
    assert all(j['output_error_final'] == 0.0 for j in gripper['joints'])
    assert all(j['rate_fit'] is None and 'no exponential decay' in j['why']['rate_fit']
               for j in gripper['joints'])


def test_joints_that_no_message_has_get_one_line(tmp_path):
    bag = write_robot_bag(tmp_path / 'ur')
    result = _analyze(bag, '--joints', f'{ROBOT[0]},{GRIPPER[0]}', '--reference', '0')
    assert result.returncode == 1
    assert (f'no /joint_states message has all of the joints {ROBOT[0]}, {GRIPPER[0]}'
            in result.stderr)
    assert len(result.stderr.strip().splitlines()) == 1 and 'Traceback' not in result.stderr


def test_every_output_is_on_the_time_base_of_the_first_state(tmp_path, monkeypatch):
    """Every figure's time axis starts at 0 s, for epoch stamps too (not +1.734e9)."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.figure import Figure
    figures = {}
    original = Figure.savefig

    def keep(fig, path, *args, **kwargs):
        figures[Path(path).name] = fig
        return original(fig, path, *args, **kwargs)

    monkeypatch.setattr(Figure, 'savefig', keep)
    monkeypatch.setattr('matplotlib.pyplot.close', lambda fig=None: None)
    robot = analyze_run(read_run(write_robot_bag(tmp_path / 'ur')),
                        Options(reference=np.array([ROBOT_Y]), radius=0.0, tolerance=1e-3))
    flma = analyze_run(read_run(write_bag(tmp_path / 'flma', custom=PACKAGE)),
                       Options(radius=0.2))
    files = analysis.write_plots([robot, flma], tmp_path / 'plots')
    assert {p.name for p in files} >= {'ur_outputs.png', 'ur_errors.png', 'ur_torques.png',
                                       'ur_trajectory.png', 'flma_torques.png'}
    for name, fig in figures.items():
        for ax in fig.axes:
            assert ax.get_xlabel() and '[' in ax.get_xlabel(), (name, ax.get_xlabel())
            assert ax.get_ylabel() and '[' in ax.get_ylabel(), (name, ax.get_ylabel())
            if ax.get_xlabel().startswith('t [s]'):
                series = [line.get_xdata() for line in ax.get_lines() if len(line.get_xdata()) > 2]
                assert series, name
                for x in series:
                    assert x[0] == 0.0, name
                    assert x[-1] <= ROBOT_END + 1e-9 or x[-1] == pytest.approx(T_END), name
    errors = figures['ur_errors.png'].axes[0]
    assert errors.get_yscale() == 'log'
    styles = {(line.get_linestyle(), line.get_marker(), line.get_linewidth())
              for line in errors.get_lines()}
    assert len(styles) == len(ROBOT)              # coinciding joints stay distinguishable
    outputs = figures['ur_outputs.png'].axes[0]
    assert any('reference' in text.get_text() for text in outputs.get_legend().get_texts())
    # the FLMA's torques cover its whole run (paired with the states), not 2.5 of 5 s
    torque_x = figures['flma_torques.png'].axes[0].get_lines()[0].get_xdata()
    assert torque_x[0] == 0.0 and torque_x[-1] == pytest.approx(T_END, abs=1e-9)
    # radius 0: no sphere, no "attractor" in the title; a radius: both
    robot_title = figures['ur_trajectory.png']._suptitle.get_text()
    assert 'attractor' not in robot_title and 'first 3 of 6 joints' in robot_title
    assert figures['ur_trajectory.png'].axes[1].name == '3d'
    assert 'attractor of radius 0.2' in figures['flma_trajectory.png']._suptitle.get_text()


def test_trajectory_panel_for_two_joints(tmp_path, monkeypatch):
    from matplotlib.figure import Figure
    figures = {}
    monkeypatch.setattr(Figure, 'savefig', lambda fig, path, *a, **k: figures.update(
        {Path(path).name: fig}))
    monkeypatch.setattr('matplotlib.pyplot.close', lambda fig=None: None)
    run = read_run(write_robot_bag(tmp_path / 'ur'), Selection(joints=(ROBOT[0], ROBOT[1])))
    analysis.write_plots([analyze_run(run, Options(reference=np.array([ROBOT_Y]),
                                                   radius=0.1))], tmp_path)
    panel = figures['ur_trajectory.png'].axes[1]
    assert panel.name != '3d' and ROBOT[1] in panel.get_ylabel()


def test_table_is_aligned_and_every_na_has_its_reason(tmp_path, capsys):
    bag = write_robot_bag(tmp_path / 'ur')
    code, out, err = run_analyze(capsys, bag, '--joints', f'{ROBOT[0]},{ROBOT[3]}',
                                 '--reference', str(ROBOT_Y))
    assert code == 0, err
    rows = [line for line in out.splitlines() if line.startswith('  joint ')
            or any(line.startswith(f'  {name} ') for name in ROBOT)]
    assert len(rows) == 3 and len({len(row) for row in rows}) == 1
    header = rows[0]
    for row in rows[1:]:
        for column in ('IAE', 'ISE', 'rate 1/s'):
            end = header.index(column) + len(column)
            assert row[end - 1] != ' ' and (end == len(row) or row[end] == ' ')
    # a joint without a fit, and a run without a radius: each n/a says why
    code, out, err = run_analyze(capsys, bag, '--joints', ','.join(GRIPPER), '--reference', '0.04')
    assert code == 0, err
    for line in out.splitlines():
        for match in re.finditer(r'n/a(\S*)', line):
            mark = match.group(1)
            assert mark.startswith('[') or line[match.end():].startswith(' ('), line
            if mark.startswith('['):
                assert re.search(rf'^  {re.escape(mark)} \S', out, re.M), mark


def test_topic_and_time_window(tmp_path, capsys):
    bag = write_robot_bag(tmp_path / 'ur', topic='/arm/joint_states', gripper=False)
    result = _analyze(bag, '--reference', '0.2')
    assert result.returncode == 1
    assert 'its sensor_msgs/msg/JointState topics: /arm/joint_states (--topic)' in result.stderr
    doc = _doc(capsys, bag, '--topic', '/arm/joint_states', '--reference', str(ROBOT_Y),
               '--start', '1', '--end', '3')[0]
    assert doc['topic'] == '/arm/joint_states'
    assert doc['window'] == [1.0, 3.0] and doc['duration'] == 2.0
    assert doc['states'] == 2 * ROBOT_RATE + 1
    for i, joint in enumerate(doc['joints']):
        a = abs(ROBOT_A[i])
        iae = a / LAMBDA * (math.exp(-LAMBDA) - math.exp(-3 * LAMBDA))
        assert joint['iae'] == pytest.approx(iae, rel=1e-5)
        assert joint['output_error_final'] == pytest.approx(a * math.exp(-3 * LAMBDA),
                                                            rel=JSON_REL)
    result = _analyze(bag, '--topic', '/arm/joint_states', '--reference', '0', '--start', '3.9999',
                      '--end', '3.99995')
    assert result.returncode == 1 and 'holds 0 states' in result.stderr


# -- the attractor: the monitor's definition of inside -----------------------------------

def test_radius_zero_counts_inside_within_the_tolerance(tmp_path, capsys):
    """The package's bags without disturbance: radius 0, tolerance 1e-3 (as the monitor)."""
    custom = {'flma_ros': json.dumps({'output': 'sigma', 'radius': 0.0,
                                      'attractor_tolerance': 1e-3, 'disturbance': None,
                                      'radius_source': 'theorem'})}
    bag = write_bag(tmp_path / 'bag', custom=custom)
    doc = _doc(capsys, bag)[0]
    norm0 = np.linalg.norm(A) * math.sqrt((1 - LAMBDA) ** 2 + 1)
    entry = math.log(norm0 / 1e-3) / LAMBDA
    attractor = doc['attractor']
    assert attractor['radius'] == 0.0 and attractor['membership_radius'] == 1e-3
    assert attractor['entry_time'] == pytest.approx(entry, abs=1e-3)
    assert 'the radius is 0 without disturbance (T1 = 0)' in attractor['why']
    code, out, _ = run_analyze(capsys, bag)
    line = re.search(r'attractor: radius 0, inside within 0.001 \(the tolerance\): entered at '
                     r"t = (\S+) s; inside [\d.]+ % of the time; radius from the bag's flma_ros "
                     r'metadata, theorem', out)
    assert line and float(line.group(1)) == pytest.approx(entry, abs=1.5e-3)
    # without a tolerance a radius of 0 is never reached, and the line says why
    doc = _doc(capsys, bag, '--tolerance', '0')[0]
    assert doc['attractor']['entry_time'] is None
    assert 'give --tolerance' in doc['attractor']['why']


def test_no_radius_is_na_with_the_reason(tmp_path, capsys):
    code, out, _ = run_analyze(capsys, write_robot_bag(tmp_path / 'ur'), '--reference', '0.2')
    assert 'attractor: n/a (no radius: the bag has no flma_ros radius; give --radius)' in out
    custom = {'flma_ros': json.dumps({'output': 'sigma', 'radius': None, 'method': 'pd',
                                      'radius_source': 'not applicable to method pd'})}
    code, out, _ = run_analyze(capsys, write_bag(tmp_path / 'pd', custom=custom))
    assert 'attractor: n/a (no radius (not applicable to method pd): give --radius)' in out


def test_theory_rate_and_ultimate_bound_are_reported(tmp_path, capsys):
    custom = {'flma_ros': json.dumps({'output': 'sigma', 'theorem_rate': 1.5, 'radius': 0.2,
                                      'conditions_met': True})}
    bag = write_bag(tmp_path / 'bag', custom=custom)
    doc = _doc(capsys, bag)[0]
    assert doc['theory'] == {'rate': 1.5, 'error_rate': 0.75, 'radius': 0.2,
                             'conditions_met': True}
    # the largest ||[e; eta]|| from mid-run on is its value at T/2 (it decreases)
    bound = np.linalg.norm(A) * math.sqrt((1 - LAMBDA) ** 2 + 1) * math.exp(-LAMBDA * T_END / 2)
    assert doc['measured']['ultimate_bound'] == pytest.approx(bound, rel=JSON_REL)
    assert doc['measured']['ultimate_bound_from'] == T_END / 2
    assert doc['measured']['rate'] == pytest.approx(LAMBDA, rel=1e-3)
    code, out, _ = run_analyze(capsys, bag)
    assert 'theory: error rate 0.75 1/s (J rate 1.5), radius 0.2 (conditions met: True); ' \
           f'measured: error rate 2 1/s, ultimate bound {bound:.4g}' in out


# -- torques: commands paired with the states they answer --------------------------------

def test_commands_are_paired_with_states_on_another_clock(tmp_path, capsys):
    """
    Pair commands with states by log time.

    States stamped in simulation time but logged on receipt (lockstep: 2x faster than the
    wall clock); commands logged on receipt too: each answers the state logged before it.
    """
    wall = 1_734_000_000 * 10**9
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        cmd = writer.add_connection('/effort_controller/commands', FA, typestore=TS)
        for k in range(int(T_END * RATE) + 1):
            t = k / RATE
            q = Y + A * math.exp(-LAMBDA * t)
            writer.write(js, wall + k * 500_000,
                         TS.serialize_cdr(_joint_state(k * 10**6, NAMES, q, -LAMBDA * (q - Y)),
                                          JS))
            writer.write(cmd, wall + k * 500_000 + 200_000,
                         TS.serialize_cdr(_array(np.full(4, math.cos(t))), FA))
    result = analyze_run(read_run(tmp_path / 'bag'), Options(reference=np.array([Y])))
    assert result.torque_pairing == 'each command answers the latest state logged at or ' \
                                    'before it'
    np.testing.assert_array_equal(result.series.torque_t, result.series.t)
    np.testing.assert_allclose(result.series.torque[:, 2], np.cos(result.series.t), rtol=1e-12)
    assert result.series.torque_t[-1] == T_END


def test_commands_logged_on_another_clock_are_paired_by_order(tmp_path):
    """States logged at their stamps, commands at receipt on the wall clock."""
    wall = 1_734_000_000 * 10**9
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        cmd = writer.add_connection('/effort_controller/commands', FA, typestore=TS)
        for k in range(1001):
            t, ns = k / RATE, k * 10**6
            writer.write(js, ns, TS.serialize_cdr(_joint_state(ns, NAMES, np.full(4, t),
                                                               np.ones(4)), JS))
            writer.write(cmd, wall + k * 700_000,
                         TS.serialize_cdr(_array(np.full(4, 2 * t)), FA))
    result = analyze_run(read_run(tmp_path / 'bag'), Options(reference=np.array([0.0])))
    assert result.torque_pairing.startswith('by order')
    np.testing.assert_allclose(result.series.torque[:, 0], 2 * result.series.t, rtol=1e-12)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_command_logged_at_its_state_s_stamp_answers_that_state(tmp_path, storage):
    """
    Pair each command with the state it answers when both share one log time.

    The monitor's default ``bag_time: stamp`` logs a command at the stamp of the state it
    answers: state k and its command have the same log time, and state k must get that
    command's torque (10 k + joint), not the one of the state before.
    """
    with Writer(tmp_path / 'bag', version=9, storage_plugin=_plugin(storage)) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        cmd = writer.add_connection('/effort_controller/commands', FA, typestore=TS)
        for k in range(200):
            ns = k * 10**6
            writer.write(js, ns, TS.serialize_cdr(_joint_state(ns, NAMES, np.full(4, 0.1),
                                                               np.zeros(4)), JS))
            writer.write(cmd, ns, TS.serialize_cdr(_array(10.0 * k + np.arange(4)), FA))
    run = read_run(tmp_path / 'bag')
    assert run.torques.pairing == 'each command answers the latest state logged at or before it'
    expected = 10.0 * np.arange(200)[:, None] + np.arange(4)
    np.testing.assert_array_equal(run.torques.per_state, expected)
    np.testing.assert_array_equal(run.torques.t, np.arange(200) / 1000)
    np.testing.assert_array_equal(run.torques.values, expected)
    assert not any('answered a state another command had answered' in n for n in run.notes)


def test_csv_is_named_after_the_bag_with_torques_and_no_duplicate_columns(tmp_path, capsys):
    first = write_bag(tmp_path / 'a', custom=PACKAGE)
    second = write_bag(tmp_path / 'b', 'sqlite3', custom=PACKAGE)
    code, out, err = run_analyze(capsys, first, second, '--csv', tmp_path / 'csv',
                                 '--plots', tmp_path / 'plots')
    assert code == 0, err
    rows = (tmp_path / 'csv' / 'a.csv').read_text().splitlines()
    header = rows[0].split(',')
    assert len(rows) == 5002 and header[0] == 't'
    assert len(header) == len(set(header)) == 1 + 6 * 4 + 1
    assert [h for h in header if h.startswith('tau_')] == [f'tau_{n}' for n in NAMES]
    middle = dict(zip(header, map(float, rows[2501].split(','))))
    assert middle['t'] == 2.5
    assert middle['tau_joint3'] == pytest.approx(math.sin(2.5), rel=1e-12)
    assert middle['e_joint1'] == pytest.approx(-0.4 * math.exp(-5.0), rel=1e-9)
    assert middle['eta_joint1'] == pytest.approx(0.4 * math.exp(-5.0), rel=1e-9)
    plots = {p.name for p in (tmp_path / 'plots').iterdir()}
    assert {'a_outputs.png', 'a_errors.png', 'a_torques.png', 'a_trajectory.png',
            'b_outputs.png', 'compare_joint1.png'} <= plots


def test_json_numbers_are_rounded(tmp_path, capsys):
    doc = _doc(capsys, write_bag(tmp_path / 'bag', custom=PACKAGE), '--radius', '0.1')[0]
    for joint in doc['joints']:
        for key in ('output_error_final', 'iae', 'ise', 'peak_after_transient'):
            assert float(f'{joint[key]:.6g}') == joint[key]
        assert round(joint['settling_time'], 9) == joint['settling_time']
    assert doc['duration'] == T_END
    assert round(doc['attractor']['inside_fraction'], 4) == doc['attractor']['inside_fraction']


def test_progress_bar_draws_on_a_terminal(capsys):
    bar = Progress('reading')
    bar.enabled = True
    bar(5, 10)
    bar(10, 10)
    err = capsys.readouterr().err
    assert '\rreading [###############...............] 5/10' in err
    assert err.endswith('10/10\n')


# -- ros2 bag info ------------------------------------------------------------------------

@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_info_prints_what_ros2_bag_info_would(tmp_path, storage):
    bag = write_robot_bag(tmp_path / 'ur', storage)
    result = _analyze('--info', bag, process=True)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    first = EPOCH_NS + 200_000
    last = EPOCH_NS + int(ROBOT_END * 10**9) + 200_000
    assert re.search(rf'^Storage id: +{storage}$', out, re.M)
    duration = last - first
    assert f'Duration:          {duration // 10**9}.{duration % 10**9:09d}s' in out
    assert f'({first // 10**9}.{first % 10**9:09d})' in out.split('Start:')[1].splitlines()[0]
    assert f'({last // 10**9}.{last % 10**9:09d})' in out.split('End:')[1].splitlines()[0]
    assert re.search(r'^Messages: +2201$', out, re.M)
    assert re.search(r'Topic: /joint_states \| Type: sensor_msgs/msg/JointState \| Count: 2201 \|'
                     r' Serialization Format: cdr', out)
    (bag / 'metadata.yaml').unlink()                          # a recorder that was killed
    result = _analyze('--info', bag)
    assert result.returncode == 0, result.stderr
    assert 'Count: 2201' in result.stdout and 'no metadata.yaml' in result.stdout
    assert f'({last // 10**9}.{last % 10**9:09d})' in result.stdout


# -- decoding ----------------------------------------------------------------------------

def test_vectorized_decoder_equals_rosbags():
    rng = np.random.default_rng(1)
    msgs = [_joint_state(k * 1000, NAMES, rng.random(4), rng.random(4), rng.random(4))
            for k in range(50)]
    msgs.append(_joint_state(7, ['joint1', 'a_longer_name', 'joint3', 'joint4'], np.ones(4),
                             np.ones(4)))
    msgs += [_joint_state(k, GRIPPER, rng.random(2), rng.random(2)) for k in range(5)]
    msgs += [_joint_state(9, NAMES[::-1] + ['tool'], rng.random(5), rng.random(5))]
    raws = [bytes(TS.serialize_cdr(m, JS)) for m in msgs]
    decoded = decode_joint_states(raws)
    assert decoded.joints == NAMES
    for k, m in enumerate(msgs[:50]):
        assert decoded.stamps[k] == m.header.stamp.nanosec
        np.testing.assert_array_equal(decoded.position[k], m.position)
        np.testing.assert_array_equal(decoded.effort[k], m.effort)
    assert decoded.status[50] == Status.MISSING_JOINTS
    assert np.isnan(decoded.position[50]).all()                # other names: not mixed in
    assert list(decoded.status[51:56]) == [Status.OTHER_JOINTS] * 5
    last = msgs[-1]
    assert decoded.status[-1] == Status.USED                   # a superset, mapped by name
    np.testing.assert_array_equal(decoded.position[-1], last.position[[3, 2, 1, 0]])
    assert np.isnan(decoded.effort[-1]).all()                  # no efforts in that message
    assert decoded.other_names == sorted(GRIPPER) and decoded.unselected_names == ['tool']
    data = [_array(rng.random(4)) for _ in range(5)]
    raws = [bytes(TS.serialize_cdr(m, FA)) for m in data]
    np.testing.assert_array_equal(decode_float_arrays(raws), [m.data for m in data])


@pytest.mark.parametrize('chosen', [3, 33])          # batched, and beyond MAX_LAYOUTS
def test_decoder_with_more_layouts_than_it_batches_equals_rosbags(chosen):
    rng = np.random.default_rng(2)
    msgs = [_joint_state(k, [f'j{k % 40}', f'k{k % 40}'], rng.random(2), rng.random(2))
            for k in range(200)]
    raws = [bytes(TS.serialize_cdr(m, JS)) for m in msgs]
    decoded = decode_joint_states(raws, [f'j{chosen}', f'k{chosen}'])
    for k, m in enumerate(msgs):
        if k % 40 == chosen:
            np.testing.assert_array_equal(decoded.position[k], m.position)
            assert decoded.status[k] == Status.USED
        else:
            assert decoded.status[k] == Status.OTHER_JOINTS


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_reader_equals_rosbags_deserialization(tmp_path, storage):
    bag = write_bag(tmp_path / 'bag', storage)
    run = read_run(bag)
    expected = {}
    with AnyReader([bag], default_typestore=TS) as reader:
        for connection, timestamp, raw in reader.messages():
            expected.setdefault(connection.topic, []).append(
                (timestamp, reader.deserialize(raw, connection.msgtype)))
    states = [m for _, m in expected['/joint_states']]
    np.testing.assert_array_equal(run.q, [m.position for m in states])
    np.testing.assert_array_equal(run.qd, [m.velocity for m in states])
    np.testing.assert_array_equal(run.effort, [m.effort for m in states])
    np.testing.assert_array_equal(run.stamps, [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                                               for m in states])
    assert run.t0 == 0
    np.testing.assert_array_equal(run.reference.position,
                                  [m.position for _, m in expected['/flma/reference']])
    commands = expected['/effort_controller/commands']
    np.testing.assert_array_equal(run.torques.values, [m.data for _, m in commands])


@pytest.mark.parametrize('storage, mode', [('mcap', CompressionMode.FILE),
                                           ('mcap', CompressionMode.MESSAGE),
                                           ('sqlite3', CompressionMode.FILE),
                                           ('sqlite3', CompressionMode.MESSAGE)])
def test_compressed_bags_read_as_the_uncompressed(tmp_path, capsys, storage, mode):
    bag = write_bag(tmp_path / 'bag', storage, custom=PACKAGE, compression=mode)
    doc = _doc(capsys, bag)[0]
    assert doc['messages']['/joint_states'] == 5001 and not doc['damage']
    assert doc['torque_source'] == '/effort_controller/commands'
    _closed_form_checks(doc)


# -- bags the package's recorder writes ----------------------------------------------------

def _record(path, storage, count=2000, close=True):
    """Record ``count`` states, references and commands at 1 kHz; return the recorder."""
    recorder = BagRecorder(path, storage, custom_data=PACKAGE, flush_period=0.0)
    for topic, msgtype in (('/joint_states', JS), ('/flma/reference', JS),
                           ('/effort_controller/commands', FA), ('/flma/unused', FA)):
        recorder.add_topic(topic, msgtype)
    for k in range(count):
        t, ns = k / RATE, k * 10**9 // RATE
        q = Y + A * math.exp(-LAMBDA * t)
        state = _joint_state(ns, NAMES, q, -LAMBDA * A * math.exp(-LAMBDA * t))
        recorder.write('/joint_states', ns + 1000, bytes(TS.serialize_cdr(state, JS)))
        reference = _joint_state(ns, NAMES, np.full(4, Y), np.zeros(4))
        # the reference logged before the state it pairs with: log times not in file order
        recorder.write('/flma/reference', ns + 500, bytes(TS.serialize_cdr(reference, JS)))
        command = bytes(TS.serialize_cdr(_array(np.full(4, math.sin(t))), FA))
        recorder.write('/effort_controller/commands', ns + 3000, command)
        if k == count // 2:
            recorder.flush()
    if close:
        recorder.close()
        recorder.close()                    # idempotent
    return recorder


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_recorded_bags_read_the_same_with_rosbags_and_analyze(tmp_path, storage):
    recorder = _record(tmp_path / 'bag', storage)
    assert recorder.failure is None and recorder.counts == {
        '/joint_states': 2000, '/flma/reference': 2000, '/effort_controller/commands': 2000,
        '/flma/unused': 0}
    suffix = 'mcap' if storage == 'mcap' else 'db3'
    assert sorted(p.name for p in recorder.path.iterdir()) == [f'bag.{suffix}', 'metadata.yaml']
    with AnyReader([recorder.path], default_typestore=TS) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == recorder.counts
        assert reader.duration == 1999 * 10**6 + 3000 - 500 + 1
        rows = [(c.topic, t, TS.deserialize_cdr(raw, c.msgtype))
                for c, t, raw in reader.messages()]
    states = [m for topic, _, m in rows if topic == '/joint_states']
    assert [stamp.header.stamp.nanosec for stamp in states[:3]] == [0, 10**6, 2 * 10**6]
    run = read_run(recorder.path)
    np.testing.assert_array_equal(run.q, [m.position for m in states])
    assert run.settings.get('joint_names') == NAMES and run.storage == storage
    assert run.messages == recorder.counts and not run.damage
    np.testing.assert_array_equal(run.torques.values[:, 0],
                                  [m.data[0] for topic, _, m in rows
                                   if topic == '/effort_controller/commands'])
    # a second recorder at the same path never overwrites the bag; a timestamp that the
    # storage cannot hold is counted as not written, and recording goes on
    again = BagRecorder(tmp_path / 'bag', storage)
    again.add_topic('/joint_states', JS)
    for log_time in (-1, 2**63, 5):
        again.write('/joint_states', log_time, bytes(TS.serialize_cdr(states[0], JS)))
    again.close()
    assert again.path == tmp_path / 'bag_1' and again.failure is None
    assert again.counts == {'/joint_states': 1} and again.not_written == {'/joint_states': 2}
    assert read_contents(again.path).contents.counts == {'/joint_states': 1}


def test_a_recorder_that_never_closed_leaves_its_last_flush(tmp_path):
    """What a SIGKILL leaves: an MCAP without summary or footer, scanned to its last flush."""
    recorder = _record(tmp_path / 'bag', 'mcap', close=False)
    killed = tmp_path / 'killed'
    killed.mkdir()
    for file in recorder.path.iterdir():
        if file.name != RESERVE_NAME:
            (killed / file.name).write_bytes(file.read_bytes())
    recorder.close()
    run = read_run(killed)
    assert run.messages == {'/joint_states': 1001, '/flma/reference': 1001,
                            '/effort_controller/commands': 1001}
    assert run.damage[:2] == ('no metadata.yaml (the recorder did not close the bag): salvaged '
                              'its storage files', 'the MCAP file ends early (no footer): read '
                              'up to its last complete record')
    np.testing.assert_allclose(np.diff(run.t), 1e-3, atol=1e-12)


# -- damaged and hostile bags --------------------------------------------------------------

def test_reversed_stamps_are_sorted_with_a_note(tmp_path, capsys):
    bag = write_bag(tmp_path / 'bag', reversed_stamps=True, reference=False, commands=False)
    doc = _doc(capsys, bag, '--reference', str(Y), '--output', 'sigma')[0]
    assert any('stamps go backwards 5000 times: the states were sorted by stamp' in note
               for note in doc['damage'])
    assert doc['duration'] == T_END
    _closed_form_checks(doc)


def test_repeated_stamps_keep_the_first(tmp_path, capsys):
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        for k in range(101):
            for copy in range(2 if k == 50 else 1):
                msg = _joint_state(k * 10**7, NAMES, np.full(4, 1.0 + copy), np.zeros(4))
                writer.write(js, k * 10**7 + copy, TS.serialize_cdr(msg, JS))
    doc = _doc(capsys, tmp_path / 'bag', '--reference', '1')[0]
    assert '1 states repeat the stamp of the one before with other values: kept the first' \
        in doc['damage']
    assert doc['joints'][0]['iae'] == 0.0 and doc['states'] == 101


def test_a_resent_state_is_dropped_with_a_note_not_damage(tmp_path, capsys):
    """A lockstep resend: the same message again (stamp, positions, velocities, efforts)."""
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        for k in range(101):
            msg = _joint_state(k * 10**7, NAMES, np.full(4, 1.0 + k), np.ones(4), np.ones(4))
            for _ in range(3 if k in (0, 50) else 1):        # state 0 and 50 sent 3 times
                writer.write(js, k * 10**7, TS.serialize_cdr(msg, JS))
    doc = _doc(capsys, tmp_path / 'bag', '--reference', '1')[0]
    assert "4 states repeat the one before, stamp and values (a lockstep plant's resend): " \
        'dropped' in doc['notes']
    assert doc['damage'] == [] and doc['states'] == 101
    run = read_run(tmp_path / 'bag')
    np.testing.assert_array_equal(run.q[:, 0], 1.0 + np.arange(101))


@pytest.mark.parametrize('text, message', [
    ('rosbag2_bagfile_information: [\n', 'metadata.yaml is not valid YAML'),
    ('hello\n', 'metadata.yaml has no rosbag2_bagfile_information mapping'),
    ('rosbag2_bagfile_information:\n  duration: 5\n', 'metadata.yaml is not rosbag2 metadata'),
])
def test_garbage_metadata_is_damage_and_the_storage_is_read(tmp_path, capsys, text, message):
    bag = write_bag(tmp_path / 'bag', custom=PACKAGE)
    (bag / 'metadata.yaml').write_text(text)
    doc = _doc(capsys, bag, '--output', 'sigma')[0]
    assert any(note.startswith(message) and 'read the storage files directly' in note
               for note in doc['damage']), doc['damage']
    _closed_form_checks(doc)


def test_garbage_custom_data_is_damage(tmp_path, capsys):
    bag = write_bag(tmp_path / 'bag', custom={'flma_ros': '{not json'})
    doc = _doc(capsys, bag)[0]
    assert any('flma_ros custom data is not JSON' in note for note in doc['damage'])
    bag = write_bag(tmp_path / 'bag2', custom={'flma_ros': json.dumps(
        {'radius': 'abc', 'output': 'speed', 'joint_names': [1, 2], 'theorem_rate': 2.0})})
    doc = _doc(capsys, bag)[0]
    for key in ('radius', 'output', 'joint_names'):
        assert any(f'invalid {key}' in note for note in doc['damage']), key
    assert doc['theory']['rate'] == 2.0 and doc['attractor']['radius'] is None


def test_gaps_in_the_state_stamps_are_reported(tmp_path, capsys):
    bag = write_bag(tmp_path / 'bag', skip=set(range(2001, 2501)), custom=PACKAGE)
    doc = _doc(capsys, bag)[0]
    assert doc['gaps'] == [{'after': 2.0, 'length': 0.501}]
    assert 'gap of 0.501 s in /joint_states after t = 2 s' in doc['damage']


def _empty_mcap(path):
    (path / 'bag').mkdir()
    (path / 'bag' / 'x.mcap').write_bytes(b'')
    return path / 'bag'


@pytest.mark.parametrize('make, message', [
    (lambda p: p / 'missing', 'no such bag'),
    (_empty_mcap, 'no metadata.yaml (the recorder did not close the bag), and its storage files '
                  'cannot be read either: x.mcap: not an MCAP file'),
    (lambda p: write_bag(p / 'bag', states=False), 'has no /joint_states'),
    (lambda p: write_bag(p / 'bag', reference_names=['a', 'b', 'c', 'd']),
     '/flma/reference names'),
    (lambda p: write_bag(p / 'bag', reference=False), 'give --reference'),
    (lambda p: p, 'has no metadata.yaml and no .mcap or .db3 file: not a rosbag2 bag'),
    (lambda p: (p / 'file').write_text('x') and p / 'file', 'is not a bag folder'),
])
def test_bad_bags_get_one_clear_line(tmp_path, make, message):
    result = _analyze(make(tmp_path))
    assert result.returncode == 1
    assert message in result.stderr
    assert 'Traceback' not in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_sigma_without_velocities_gets_one_clear_line(tmp_path):
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        for k in range(10):
            writer.write(js, k, TS.serialize_cdr(_joint_state(k, NAMES, np.ones(4)), JS))
    result = _analyze(tmp_path / 'bag', '--output', 'sigma', '--reference', '1')
    assert result.returncode == 1
    assert 'has no velocities for every state' in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_truncated_mcap_is_analysed_as_far_as_it_goes(tmp_path, capsys):
    bag = write_bag(tmp_path / 'bag', 'mcap')
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])            # cut the file in the middle
    doc = _doc(capsys, bag)[0]
    assert any('ends early' in note for note in doc['damage'])
    assert 1000 < doc['messages']['/joint_states'] < 5001
    assert doc['joints'][0]['name'] == 'joint1'


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_without_metadata_is_salvaged(tmp_path, capsys, storage):
    bag = write_bag(tmp_path / 'bag', storage)
    (bag / 'metadata.yaml').unlink()
    doc = _doc(capsys, bag, '--output', 'sigma')[0]
    assert any('no metadata.yaml' in note for note in doc['damage'])
    assert doc['messages']['/joint_states'] == 5001
    _closed_form_checks(doc)


def test_zeroed_sqlite_file_gets_one_clear_line(tmp_path):
    bag = write_bag(tmp_path / 'bag', 'sqlite3')
    db = next(bag.glob('*.db3'))
    data = bytearray(db.read_bytes())
    data[len(data) // 2:] = b'\x00' * (len(data) - len(data) // 2)
    db.write_bytes(bytes(data))
    result = _analyze(bag)
    assert result.returncode == 1
    assert 'sqlite3 file is damaged' in result.stderr and 'Traceback' not in result.stderr


def test_sqlite_connection_is_closed_on_errors(tmp_path, monkeypatch):
    opened = []
    connect = bag_sqlite.sqlite3.connect

    class Tracked:
        def __init__(self, *args, **kwargs):
            self.conn = connect(*args, **kwargs)
            self.closed = False
            opened.append(self)

        def execute(self, *args):
            return self.conn.execute(*args)

        def close(self):
            self.closed = True
            self.conn.close()

    monkeypatch.setattr(bag_sqlite.sqlite3, 'connect', Tracked)
    (tmp_path / 'garbage.db3').write_bytes(b'not a database' * 100)
    out = bag_sqlite.StorageContents({}, {}, {})
    bag_sqlite.read_sqlite(tmp_path / 'garbage.db3', None, out)
    assert 'sqlite3 file is damaged' in out.damage[0]
    assert opened and all(c.closed for c in opened)


def test_unwritable_outputs_get_one_clear_line(tmp_path):
    bag = write_bag(tmp_path / 'bag')
    (tmp_path / 'taken').write_text('a file, not a folder')
    result = _analyze(bag, '--csv', tmp_path / 'taken')
    assert result.returncode == 1
    assert f'cannot write the CSV files to {tmp_path / "taken"}: File exists' in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_reference_of_the_wrong_length(tmp_path):
    result = _analyze(write_bag(tmp_path / 'bag', reference=False), '--reference', '1,2')
    assert result.returncode == 1
    assert '--reference has 2 values for 4 joints' in result.stderr


@pytest.mark.parametrize('args, message', [
    (['--reference', 'abc'], '--reference must be one number or one per joint'),
    (['--reference', 'nan'], '--reference must be finite'),
    (['--radius', '-1'], 'expected a number >= 0'),
    (['--tolerance', 'x'], 'expected a number'),
    (['--output', 'speed'], "invalid choice: 'speed'"),
    (['--joints', 'a,,b'], '--joints must be joint names separated by commas'),
    (['--joints', 'a,a'], '--joints names a joint twice'),
    (['--topic', 'joint_states'], '--topic must be a topic name'),
    (['--start', '3', '--end', '1'], '--start 3 must be before --end 1'),
    (['--start', '-1'], 'expected a number >= 0'),
])
def test_bad_arguments(tmp_path, args, message):
    result = _analyze(write_bag(tmp_path / 'bag'), *args)
    assert result.returncode == 2
    assert message in result.stderr and 'Traceback' not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_monitor_bag_is_analysed(tmp_path, ros_env, capsys):
    """A bag the monitor wrote (bringup, lockstep, 0.5 s) analyses with its own settings."""
    bag = tmp_path / 'bag'
    config = Path(__file__).resolve().parent.parent / 'config' / 'flma.yaml'
    run = subprocess.run([sys.executable, '-m', 'flma_ros', 'bringup', '--ros-args',
                          '--params-file', str(config), '-p', 'mode:=lockstep',
                          '-p', 'duration:=0.5', '-p', f'bag_path:={bag}'],
                         capture_output=True, text=True, timeout=120, env=ros_env)
    assert run.returncode == 0, run.stderr
    doc = _doc(capsys, bag)[0]
    assert doc['reference_source'] == '/flma/reference (paired by stamp)'
    assert doc['messages']['/joint_states'] == 501
    assert doc['settings']['method'] == 'feedback_linearization'
    assert doc['output'] == 'sigma' and doc['joints_source'] == "the bag's flma_ros metadata"
    assert max(j['output_error_final'] for j in doc['joints']) < 1e-5
    assert doc['theory']['conditions_met'] is True
    assert doc['first_stamp'] == '0.000000000' and doc['duration'] == 0.5
    assert doc['torque_source'] == '/effort_controller/commands'
