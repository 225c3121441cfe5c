"""``analyze``: bags written with rosbags' Writer for trajectories with closed-form metrics."""

import json
import math
from pathlib import Path
import subprocess
import sys

from flma_ros.analysis import analyze_run, Progress
from flma_ros.bag_reader import decode_float_arrays, decode_joint_states, read_run
import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

TS = get_typestore(Stores.ROS2_JAZZY)
JointState = TS.types['sensor_msgs/msg/JointState']
Header = TS.types['std_msgs/msg/Header']
Time = TS.types['builtin_interfaces/msg/Time']
Float64MultiArray = TS.types['std_msgs/msg/Float64MultiArray']
Layout = TS.types['std_msgs/msg/MultiArrayLayout']
NAMES = ['joint1', 'joint2', 'joint3', 'joint4']
Y = 0.5
A = np.array([0.4, -0.2, 0.3, 0.1])
LAMBDA = 2.0
T_END = 5.0
RATE = 1000


def _joint_state(ns, names, position, velocity=(), effort=()):
    return JointState(header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9),
                                    frame_id=''), name=list(names),
                      position=np.asarray(position, float), velocity=np.asarray(velocity, float),
                      effort=np.asarray(effort, float))


def write_bag(path, storage='mcap', reference=True, commands=True, states=True, names=NAMES,
              reference_names=NAMES, custom=None, shuffle_names=False):
    """Write theta = y + a exp(-2 t), its rate -2 a exp(-2 t): sigma - y = -a exp(-2 t)."""
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        for key, value in (custom or {}).items():
            writer.set_custom_data(key, value)
        js = writer.add_connection('/joint_states', JointState.__msgtype__, typestore=TS)
        ref = writer.add_connection('/flma/reference', JointState.__msgtype__, typestore=TS)
        cmd = writer.add_connection('/effort_controller/commands',
                                    Float64MultiArray.__msgtype__, typestore=TS)
        for k in range(int(T_END * RATE) + 1):
            t = k / RATE
            ns = k * 10**9 // RATE
            q = Y + A * math.exp(-LAMBDA * t)
            qd = -LAMBDA * A * math.exp(-LAMBDA * t)
            order = np.arange(4)[::-1] if shuffle_names and k % 2 else np.arange(4)
            if states:
                msg = _joint_state(ns, [names[i] for i in order], q[order], qd[order],
                                   np.full(4, math.sin(t))[order])
                writer.write(js, ns + 1000, TS.serialize_cdr(msg, JointState.__msgtype__))
            if reference:
                msg = _joint_state(ns, reference_names, np.full(4, Y), np.zeros(4))
                writer.write(ref, ns + 2000, TS.serialize_cdr(msg, JointState.__msgtype__))
            if commands:
                msg = Float64MultiArray(layout=Layout(dim=[], data_offset=0),
                                        data=np.full(4, math.sin(t)))
                writer.write(cmd, ns + 3000, TS.serialize_cdr(msg, Float64MultiArray.__msgtype__))
    return path


def _analyze(*args):
    result = subprocess.run([sys.executable, '-m', 'flma_ros', 'analyze', *map(str, args)],
                            capture_output=True, text=True, timeout=120)
    return result


def _closed_form_checks(doc):
    joints = doc['joints']
    for j, joint in enumerate(joints):
        a = abs(A[j]) * abs(1 - LAMBDA)
        assert joint['name'] == NAMES[j]
        assert joint['output_error_final'] == pytest.approx(a * math.exp(-LAMBDA * T_END),
                                                            rel=1e-9)
        assert joint['iae'] == pytest.approx(a / LAMBDA * (1 - math.exp(-LAMBDA * T_END)),
                                             rel=1e-5)
        assert joint['ise'] == pytest.approx(a**2 / (2 * LAMBDA)
                                             * (1 - math.exp(-2 * LAMBDA * T_END)), rel=1e-5)
        assert joint['settling_time'] == pytest.approx(math.log(50) / LAMBDA, abs=1e-3)
        assert joint['rate_fit'] == pytest.approx(LAMBDA, rel=1e-6)


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_metrics_in_closed_form(tmp_path, storage):
    bag = write_bag(tmp_path / 'bag', storage)
    result = _analyze(bag, '--json', '--radius', '0.1')
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)['bags'][0]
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
    # torque sin t on every joint: total variation 4 (1 + 2 + (1 + sin 5)) ... per joint
    tv = 1 + 2 + (math.sin(T_END) + 1)
    assert doc['torque_total_variation'] == pytest.approx(4 * tv, rel=1e-5)
    assert doc['torque_peak'] == pytest.approx(1.0, rel=1e-6)


def test_reference_from_the_command_line_or_the_bag(tmp_path):
    bag = write_bag(tmp_path / 'bag', reference=False)
    result = _analyze(bag, '--json', '--reference', str(Y))
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)['bags'][0]
    assert doc['reference_source'] == '--reference'
    _closed_form_checks(doc)
    custom = {'flma_ros': json.dumps({'reference': {'type': 'constant', 'value': [Y] * 4},
                                      'method': 'pd', 'radius': 0.2})}
    bag2 = write_bag(tmp_path / 'bag2', reference=False, custom=custom)
    doc = json.loads(_analyze(bag2, '--json').stdout)['bags'][0]
    assert doc['reference_source'] == 'bag custom data'
    assert doc['attractor']['radius'] == 0.2
    _closed_form_checks(doc)


def test_position_output(tmp_path):
    bag = write_bag(tmp_path / 'bag')
    doc = json.loads(_analyze(bag, '--json', '--output', 'position').stdout)['bags'][0]
    for j, joint in enumerate(doc['joints']):
        assert joint['output_error_final'] == pytest.approx(abs(A[j]) * math.exp(-10), rel=1e-9)


def test_joints_are_mapped_by_name(tmp_path):
    bag = write_bag(tmp_path / 'bag', shuffle_names=True)
    run = read_run(bag)
    assert run.joint_names == NAMES
    doc = analyze_run(run)
    doc.pop('_series')
    _closed_form_checks(doc)


def test_table_csv_plots_and_comparison(tmp_path):
    first, second = write_bag(tmp_path / 'a'), write_bag(tmp_path / 'b', 'sqlite3')
    result = _analyze(first, second, '--csv', tmp_path / 'csv', '--plots', tmp_path / 'plots')
    assert result.returncode == 0, result.stderr
    assert 'joint1' in result.stdout and 'IAE' in result.stdout
    assert '\r' not in result.stderr           # no progress bar when stdout is not a terminal
    rows = (tmp_path / 'csv' / '0_a.csv').read_text().splitlines()
    assert len(rows) == 5002 and rows[0].startswith('t,q_joint1')
    plots = {p.name for p in (tmp_path / 'plots').iterdir()}
    assert {'0_outputs.png', '0_errors.png', '0_torques.png', '0_attractor.png',
            'compare_joint1.png'} <= plots


def test_progress_bar_draws_on_a_terminal(capsys):
    bar = Progress('reading')
    bar.enabled = True
    bar(5, 10)
    bar(10, 10)
    err = capsys.readouterr().err
    assert '\rreading [###############...............] 5/10' in err
    assert err.endswith('10/10\n')


def test_vectorized_decoder_equals_rosbags():
    msgs = [_joint_state(k * 1000, NAMES, np.random.rand(4), np.random.rand(4), np.random.rand(4))
            for k in range(50)]
    msgs.append(_joint_state(7, ['joint1', 'a_longer_name', 'joint3', 'joint4'], np.ones(4),
                             np.ones(4)))
    raws = [bytes(TS.serialize_cdr(m, JointState.__msgtype__)) for m in msgs]
    stamps, names, arrays = decode_joint_states(raws)
    assert names == NAMES
    for k, m in enumerate(msgs[:50]):
        assert stamps[k] == m.header.stamp.nanosec
        np.testing.assert_array_equal(arrays['position'][k], m.position)
        np.testing.assert_array_equal(arrays['effort'][k], m.effort)
    assert np.isnan(arrays['position'][50]).all()     # other names: not mixed in
    data = [Float64MultiArray(layout=Layout(dim=[], data_offset=0), data=np.random.rand(4))
            for _ in range(5)]
    raws = [bytes(TS.serialize_cdr(m, Float64MultiArray.__msgtype__)) for m in data]
    np.testing.assert_array_equal(decode_float_arrays(raws), [m.data for m in data])


@pytest.mark.parametrize('make, message', [
    (lambda p: p / 'missing', 'no such bag'),
    (lambda p: write_bag(p / 'bag', states=False), 'has no /joint_states'),
    (lambda p: write_bag(p / 'bag', reference_names=['a', 'b', 'c', 'd']),
     '/flma/reference names'),
    (lambda p: write_bag(p / 'bag', reference=False), 'give --reference'),
    (lambda p: p, 'has no metadata.yaml and no .mcap or .db3 file: not a rosbag2 bag'),
    (lambda p: (p / 'file').write_text('x') and p / 'file', 'is not a bag folder'),
])
def test_bad_bags_get_one_clear_line(tmp_path, make, message):
    bag = make(tmp_path)
    result = _analyze(bag)
    assert result.returncode != 0
    assert message in result.stderr
    assert 'Traceback' not in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_truncated_mcap_is_analysed_as_far_as_it_goes(tmp_path):
    bag = write_bag(tmp_path / 'bag', 'mcap')
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])            # cut the file in the middle
    result = _analyze(bag, '--json')
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)['bags'][0]
    assert any('ends early' in note for note in doc['damage'])
    assert 1000 < doc['messages']['/joint_states'] < 5001
    assert doc['joints'][0]['name'] == 'joint1'


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_without_metadata_is_salvaged(tmp_path, storage):
    bag = write_bag(tmp_path / 'bag', storage)
    (bag / 'metadata.yaml').unlink()
    result = _analyze(bag, '--json')
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)['bags'][0]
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


def test_reference_of_the_wrong_length(tmp_path):
    result = _analyze(write_bag(tmp_path / 'bag', reference=False), '--reference', '1,2')
    assert result.returncode == 1
    assert '--reference has 2 values for 4 joints' in result.stderr


def test_bag_of_a_six_joint_robot(tmp_path):
    """A bag as ros2 bag record writes it on another arm: 6 joints, no flma_ros topics."""
    names = [f'j{i}' for i in range(6)]
    with Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JointState.__msgtype__, typestore=TS)
        for k in range(2001):
            t = k / RATE
            q = 0.2 + np.arange(6) * 0.1 * math.exp(-t)
            msg = _joint_state(k * 10**6, names, q, -np.arange(6) * 0.1 * math.exp(-t))
            writer.write(js, k * 10**6, TS.serialize_cdr(msg, JointState.__msgtype__))
    result = _analyze(tmp_path / 'bag', '--json', '--output', 'position', '--reference', '0.2',
                      '--plots', tmp_path / 'plots')
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)['bags'][0]
    assert [j['name'] for j in doc['joints']] == names
    for i, joint in enumerate(doc['joints'][1:], start=1):
        assert joint['output_error_final'] == pytest.approx(0.1 * i * math.exp(-2.0), rel=1e-9)
        assert joint['rate_fit'] == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize('args, message', [
    (['--reference', 'abc'], '--reference must be one number or one per joint'),
    (['--reference', 'nan'], '--reference must be finite'),
    (['--radius', '-1'], 'expected a number >= 0'),
    (['--output', 'speed'], "invalid choice: 'speed'"),
])
def test_bad_arguments(tmp_path, args, message):
    result = _analyze(write_bag(tmp_path / 'bag'), *args)
    assert result.returncode == 2
    assert message in result.stderr and 'Traceback' not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_monitor_bag_is_analysed(tmp_path):
    """A bag the monitor wrote (bringup, lockstep, 0.5 s) analyses with its own settings."""
    import os
    env = dict(os.environ, ROS_DOMAIN_ID=str(101 + os.getpid() % 40),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    bag = tmp_path / 'bag'
    config = Path(__file__).resolve().parent.parent / 'config' / 'flma.yaml'
    run = subprocess.run([sys.executable, '-m', 'flma_ros', 'bringup', '--ros-args',
                          '--params-file', str(config), '-p', 'mode:=lockstep',
                          '-p', 'duration:=0.5', '-p', f'bag_path:={bag}'],
                         capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 0, run.stderr
    doc = json.loads(_analyze(bag, '--json').stdout)['bags'][0]
    assert doc['reference_source'] == '/flma/reference'
    assert doc['messages']['/joint_states'] == 501
    assert doc['settings']['method'] == 'feedback_linearization'
    assert max(j['output_error_final'] for j in doc['joints']) < 1e-5
    assert doc['theory']['conditions_met'] is True


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_reader_equals_rosbags_deserialization(tmp_path, storage):
    from rosbags.highlevel import AnyReader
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
    np.testing.assert_array_equal(np.round(run.t * 1e9),
                                  [m.header.stamp.sec * 1e9 + m.header.stamp.nanosec
                                   for m in states])
    np.testing.assert_array_equal(run.reference,
                                  [m.position for _, m in expected['/flma/reference']])
    commands = expected['/effort_controller/commands']
    np.testing.assert_array_equal(run.command, [m.data for _, m in commands])
    np.testing.assert_array_equal(np.round(run.command_t * 1e9), [t for t, _ in commands])
