"""
``analyze`` on the runs of issue 24: switched settings, residual oscillations, windows, references.

Bags are written with rosbags' Writer; every expected value is computed here
from the trajectory written, never by the code under test.
"""

import json
import math
import warnings

from flma_ros import metrics
from flma_ros.bag.reader import read_run
from flma_ros.tools import analyze as analysis
from helpers import run_analyze
import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

TS = get_typestore(Stores.ROS2_JAZZY)
JointState = TS.types['sensor_msgs/msg/JointState']
Header = TS.types['std_msgs/msg/Header']
Time = TS.types['builtin_interfaces/msg/Time']
String = TS.types['std_msgs/msg/String']
JS, STR = JointState.__msgtype__, String.__msgtype__
NAMES = ['joint1', 'joint2']
RATE = 1000


def _state(ns, names, position, velocity):
    return TS.serialize_cdr(JointState(
        header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=''),
        name=list(names), position=np.asarray(position, float),
        velocity=np.asarray(velocity, float), effort=np.zeros(0)), JS)


def _doc(capsys, *args):
    code, out, err = run_analyze(capsys, *args, '--json')
    assert code == 0, err
    return json.loads(out)['bags'][0]


def write_switched_bag(path, versions, end=4.0, t0_ns=0):
    """Write q = 0.1 exp(-t) on both joints, reference 0; each version (t, settings) at t."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        ref = writer.add_connection('/flma/reference', JS, typestore=TS)
        settings = writer.add_connection('/flma/controller_settings', STR, typestore=TS)
        writer.set_custom_data('flma_ros', json.dumps(dict(versions[-1][1], output='position',
                                                           attractor_tolerance=1e-3)))
        for t, values in versions:      # the monitor logs them at the newest state's stamp
            writer.write(settings, t0_ns + round(t * 1e9),
                         TS.serialize_cdr(String(data=json.dumps(values)), STR))
        for k in range(int(end * RATE) + 1):
            ns = t0_ns + k * 10**9 // RATE
            q = 0.1 * math.exp(-k / RATE)
            writer.write(js, ns, _state(ns, NAMES, [q, q], [-q, -q]))
            writer.write(ref, ns, _state(ns, NAMES, [0.0, 0.0], [0.0, 0.0]))
    return path


FL = {'method': 'feedback_linearization', 'eps': 0.01, 'radius': 0.0, 'theorem_rate': 3.0,
      'conditions_met': True, 'target': 'position'}
PD = {'method': 'pd', 'radius': None, 'radius_source': 'not applicable to pd',
      'target': 'position'}
DIVERGED = dict(FL, eps=1.0, conditions_met=False, radius=0.67, theorem_rate=-1.0)


def test_a_switched_run_is_split_into_segments_with_their_own_label_and_theorem(
        tmp_path, capsys):
    bag = write_switched_bag(tmp_path / 'switched', [(0.0, FL), (1.5, PD), (3.0, DIVERGED)])
    doc = _doc(capsys, bag)
    segments = doc['segments']
    # a version logged at the stamp of state k acts from state k + 1 (1 ms later)
    assert [(s['start'], s['end']) for s in segments] == [(0.0, 1.5), (1.501, 3.0),
                                                          (3.001, 4.0)]
    assert [s['label'] for s in segments] == [
        'feedback_linearization eps=0.01 (switched)', 'pd (switched)',
        'feedback_linearization eps=1 (switched)']
    assert [s['theory']['conditions_met'] for s in segments] == [True, None, False]
    assert [s['theory']['rate'] for s in segments] == [3.0, None, -1.0]
    assert segments[1]['attractor']['radius'] is None
    assert [s['states'] for s in segments] == [1501, 1500, 1000]
    # each segment's own final error: 0.1 exp(-t_end)
    assert segments[0]['joints'][0]['output_error_final'] == pytest.approx(
        0.1 * math.exp(-1.5), rel=1e-5)
    # the run as a whole is not judged as one converged run
    assert doc['theory']['rate'] is None and 'segment' in doc['theory']['why']
    assert doc['attractor']['entry_time'] is None and 'segment' in doc['attractor']['why']
    assert '3 controller settings versions' in doc['label']
    code, out, _ = run_analyze(capsys, bag)
    assert code == 0
    rows = [line for line in out.splitlines() if line.lstrip().startswith(('1 ', '2 ', '3 '))]
    assert len(rows) == 3 and 'pd (switched)' in rows[1] and 'False' in rows[2]


def test_a_run_with_one_settings_version_has_no_segments(tmp_path, capsys):
    doc = _doc(capsys, write_switched_bag(tmp_path / 'one', [(0.0, FL)]))
    assert doc['segments'] == [] and doc['label'] == 'feedback_linearization eps=0.01 (one)'
    assert doc['theory']['conditions_met'] is True


def test_the_rate_of_a_decay_with_a_residual_oscillation():
    """A true 1.5 1/s decay plus a 2 mrad oscillation: within 10 % (was 0.36-0.51)."""
    t = np.arange(0, 10001) / 1000.0
    for frequency in (1.0, 3.0, 7.0):
        error = 0.5 * np.exp(-1.5 * t) + 0.002 * np.sin(2 * math.pi * frequency * t)
        rate = metrics.fitted_rate(t, error[:, None], robust=True)[0]
        assert rate == pytest.approx(1.5, rel=0.10), frequency
        # the line through log |e| (reproduce's fit, the default) is what misled analyze
        assert abs(metrics.fitted_rate(t, error[:, None])[0] - 1.5) > 0.3, frequency


def test_settling_is_na_when_the_error_is_outside_the_band_near_the_window_end():
    """An oscillation that never stays in the band: n/a, not the window's last sample."""
    t = np.arange(2000, 6000) / 1000.0
    error = 0.01 * np.sin(2 * math.pi * 1.0 * t) + 0.002
    # the last sample is inside the band (2 % of e(t0) = 4e-5 about 0), the one before not
    assert abs(error[-1]) > 0.02 * abs(error[0]) or abs(error[-2]) > 0.02 * abs(error[0])
    settled = metrics.settling_time(t, error[:, None], hold=0.1)
    assert math.isnan(settled[0])
    # a decay that stays inside for the last part of the window still settles
    decay = np.exp(-3.0 * (t - 2.0))
    expected = 2.0 + math.log(50) / 3.0
    assert metrics.settling_time(t, decay[:, None], hold=0.1)[0] == pytest.approx(
        expected, abs=2e-3)


def test_settling_in_a_window_that_ends_outside_the_band_is_na(tmp_path, capsys):
    """--start 2 --end 6 on a decay with a residual oscillation."""
    bag = tmp_path / 'osc'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        for k in range(8001):
            ns, t = k * 10**6, k / 1000.0
            q = 0.5 * math.exp(-1.5 * t) + 0.002 * math.sin(2 * math.pi * 3.0 * t)
            writer.write(js, ns, _state(ns, NAMES, [q, q], [0.0, 0.0]))
    doc = _doc(capsys, bag, '--reference', '0', '--start', '2', '--end', '6')
    for joint in doc['joints']:
        assert joint['settling_time'] is None and 'band' in joint['why']['settling_time']
    # the whole record: the rate of the decay under the oscillation, within 10 %
    for joint in _doc(capsys, bag, '--reference', '0')['joints']:
        assert joint['rate_fit'] == pytest.approx(1.5, rel=0.10)


EPOCH_NS = 1_734_450_000_000_000_000


def test_the_window_in_the_bags_own_stamps(tmp_path, capsys):
    bag = write_switched_bag(tmp_path / 'epoch', [(0.0, FL)], t0_ns=EPOCH_NS)
    start, end = EPOCH_NS / 1e9 + 1.0, EPOCH_NS / 1e9 + 3.0
    doc = _doc(capsys, bag, '--time-base', 'stamp', '--start', repr(start), '--end', repr(end))
    assert doc['window'] == pytest.approx([1.0, 3.0], abs=1e-6)
    assert doc['states'] == 2001
    code, _, err = run_analyze(capsys, bag, '--start', repr(start))
    assert code == 1 and 'holds 0 states' in err and '--time-base stamp' in err


def test_no_numpy_warning_reaches_the_output(tmp_path, capsys):
    """An encoder's quantized error through exactly 0 (log of 0 in the fit): no warning."""
    bag = tmp_path / 'zero'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        for k in range(3001):
            ns, t = k * 10**6, k / 1000.0
            q = round((0.3 * math.exp(-2.0 * t) + 0.002 * math.sin(20.0 * t)) / 1e-4) * 1e-4
            writer.write(js, ns, _state(ns, NAMES, [q, 0.0], [0.0, 0.0]))
    with warnings.catch_warnings():
        warnings.simplefilter('error')              # any warning fails the run
        code, out, err = run_analyze(capsys, bag, '--reference', '0', '--json')
    assert code == 0, err
    assert 'Warning' not in err and 'Warning' not in out


def write_trajectory_bag(path, extra_joint=True):
    """Desired x_d = 0.5 sin t on /arm/desired; the arm lags: q = x_d + 0.2 exp(-2 t)."""
    names = NAMES + (['gripper'] if extra_joint else [])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        desired = writer.add_connection('/arm/desired', JS, typestore=TS)
        for k in range(3001):
            ns, t = k * 10**6, k / 1000.0
            xd = 0.5 * math.sin(t)
            q = xd + 0.2 * math.exp(-2.0 * t)
            writer.write(js, ns, _state(ns, names, [q, q] + [0.04] * extra_joint,
                                        [0.0] * len(names)))
            # the desired positions in another order than the states
            writer.write(desired, ns, _state(ns, NAMES[::-1], [xd, xd], [0.0, 0.0]))
    return path


def test_a_trajectory_bag_is_judged_against_its_reference_topic(tmp_path, capsys):
    bag = write_trajectory_bag(tmp_path / 'traj')
    doc = _doc(capsys, bag, '--reference-topic', '/arm/desired')
    assert doc['joint_names'] == NAMES               # the joints the reference names
    assert doc['reference_source'].startswith('/arm/desired')
    for joint in doc['joints']:
        assert joint['output_error_final'] == pytest.approx(0.2 * math.exp(-6.0), rel=1e-5)
        assert joint['rate_fit'] == pytest.approx(2.0, rel=1e-3)
    code, _, err = run_analyze(capsys, bag, '--reference-topic', '/arm/nothing')
    assert code == 1 and '/arm/nothing' in err


def test_a_reference_with_fewer_values_than_the_topic_is_matched_by_name(tmp_path, capsys):
    bag = write_trajectory_bag(tmp_path / 'gripper')
    # 2 values for the topic's 3 joints, matched to --joints by name
    doc = _doc(capsys, bag, '--joints', 'joint2,joint1', '--reference', '0.1,0.2')
    assert doc['joint_names'] == ['joint2', 'joint1']
    final = 0.5 * math.sin(3.0) + 0.2 * math.exp(-6.0)
    assert doc['joints'][0]['output_error_final'] == pytest.approx(abs(final - 0.1), rel=1e-5)
    assert doc['joints'][1]['output_error_final'] == pytest.approx(abs(final - 0.2), rel=1e-5)
    # by name without --joints: the named joints are the ones analysed
    doc = _doc(capsys, bag, '--reference', 'joint1=0.2,joint2=0.1')
    assert doc['joint_names'] == ['joint1', 'joint2']
    assert doc['joints'][0]['output_error_final'] == pytest.approx(abs(final - 0.2), rel=1e-5)
    code, _, err = run_analyze(capsys, bag, '--reference', '0.1,0.2')
    assert code == 1 and '2 values for 3 joints' in err and '--joints' in err


def _figures(monkeypatch):
    from matplotlib.figure import Figure
    figures = {}
    monkeypatch.setattr(Figure, 'savefig', lambda fig, path, *a, **k: figures.update(
        {path.name: fig}))
    monkeypatch.setattr('matplotlib.pyplot.close', lambda fig=None: None)
    return figures


def write_spike_bag(path):
    """Sigma tracked; the command spikes to -6000 N m in the first ms, then is about 1 N m."""
    Float64MultiArray = TS.types['std_msgs/msg/Float64MultiArray']
    Layout = TS.types['std_msgs/msg/MultiArrayLayout']
    FA = Float64MultiArray.__msgtype__
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.set_custom_data('flma_ros', json.dumps({'output': 'sigma', 'joint_names': NAMES}))
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        cmd = writer.add_connection('/effort_controller/commands', FA, typestore=TS)
        for k in range(2001):
            ns, t = k * 10**6, k / 1000.0
            q = 0.2 * math.exp(-2.0 * t)
            writer.write(js, ns, _state(ns, NAMES, [q, q], [-2 * q, -2 * q]))
            tau = -6000.0 if k == 0 else math.sin(t)
            writer.write(cmd, ns + 1, TS.serialize_cdr(Float64MultiArray(
                layout=Layout(dim=[], data_offset=0), data=np.array([tau, 0.5 * tau])), FA))
    return path


def test_figures_one_panel_per_joint_torque_on_symlog_and_sigmas_unit(tmp_path, monkeypatch):
    figures = _figures(monkeypatch)
    bag = write_spike_bag(tmp_path / 'spike')
    result = analysis.analyze_run(read_run(bag), analysis.Options(reference=np.array([0.0])))
    analysis.write_plots([result], tmp_path / 'plots')
    torques = figures['spike_torques.png'].axes
    assert len(torques) == len(NAMES)
    for ax, name in zip(torques, NAMES):
        assert ax.get_yscale() == 'symlog' and name in ax.get_title() + ax.get_ylabel()
        # the spike and the steady torque both visible: the axis reaches -6000 and the
        # linear part covers the steady ~1 N m
        low, _ = ax.get_ylim()
        assert low <= -6000.0 * (0.5 if name == NAMES[1] else 1.0)
    outputs = figures['spike_outputs.png'].axes
    assert len(outputs) == len(NAMES)
    for ax in outputs:
        assert ax.get_ylabel().endswith('[rad + rad/s]') and 'x 1 s' not in ax.get_ylabel()
        assert any('reference' in t.get_text() for t in ax.get_legend().get_texts())


def test_every_csv_column_is_named_with_its_unit_in_a_sidecar(tmp_path, capsys):
    bag = write_spike_bag(tmp_path / 'spike')
    code, _, err = run_analyze(capsys, bag, '--reference', '0', '--csv', tmp_path / 'csv')
    assert code == 0, err
    header = (tmp_path / 'csv' / 'spike.csv').read_text().splitlines()[0].split(',')
    legend = json.loads((tmp_path / 'csv' / 'spike.columns.json').read_text())
    assert list(legend['columns']) == header
    for column, described in legend['columns'].items():
        assert described['meaning'] and 'unit' in described, column
    assert legend['columns']['e_joint1']['meaning'].startswith('sigma - y')
    assert legend['columns']['tau_joint2']['unit'] == 'N m'
    assert legend['columns']['qd_joint1']['unit'] == 'rad/s'


@pytest.mark.parametrize('form', ['labelled', 'jointstate'])
def test_the_monitors_joint_errors_are_read_in_the_old_and_the_new_form(tmp_path, capsys, form):
    """/flma/joint_tracking_error: Float64MultiArray now, JointState in older bags."""
    Float64MultiArray = TS.types['std_msgs/msg/Float64MultiArray']
    Layout = TS.types['std_msgs/msg/MultiArrayLayout']
    Dim = TS.types['std_msgs/msg/MultiArrayDimension']
    FA = Float64MultiArray.__msgtype__
    bag = tmp_path / form
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        errors = writer.add_connection('/flma/joint_tracking_error',
                                       FA if form == 'labelled' else JS, typestore=TS)
        for k in range(1001):
            ns, t = k * 10**6, k / 1000.0
            q = 0.1 * math.exp(-t)
            writer.write(js, ns, _state(ns, NAMES, [q, 2 * q], [-q, -2 * q]))
            # reference 0: e = sigma - y = q + qd = 0, eta = q; the monitor's errors a bit off
            e, eta = [1e-7, 2e-7], [q, 2 * q + 3e-6]
            if form == 'labelled':         # joints in another order than the states
                dims = [Dim(label='e,eta,norm_share', size=3, stride=6),
                        Dim(label='joint2,joint1', size=2, stride=2)]
                data = [e[1], e[0], eta[1], eta[0], 0.0, 0.0]
                raw = TS.serialize_cdr(Float64MultiArray(layout=Layout(dim=dims, data_offset=0),
                                                         data=np.array(data)), FA)
            else:
                raw = _state(ns, NAMES, e, eta)        # position = e, velocity = eta
            writer.write(errors, ns, raw)
    doc = _doc(capsys, bag, '--reference', '0', '--output', 'sigma')
    monitor = doc['monitor_errors']
    assert monitor['paired'] == 1001 and monitor['messages'] == 1001
    assert monitor['form'].startswith('std_msgs/msg/Float64MultiArray' if form == 'labelled'
                                      else 'sensor_msgs/JointState')
    assert monitor['max_difference'] == pytest.approx(3e-6, rel=1e-3)


def test_a_trajectory_controllers_points_are_interpolated_at_the_states(tmp_path, capsys):
    """trajectory_msgs/JointTrajectory: x_d = 0.1 t in points every 0.1 s, then replaced."""
    Trajectory = TS.types['trajectory_msgs/msg/JointTrajectory']
    Point = TS.types['trajectory_msgs/msg/JointTrajectoryPoint']
    Duration = TS.types['builtin_interfaces/msg/Duration']
    TR = Trajectory.__msgtype__

    def trajectory(start_ns, slope, offset):
        points = [Point(positions=np.array([offset + slope * k / 10] * 2),
                        velocities=np.zeros(0), accelerations=np.zeros(0), effort=np.zeros(0),
                        time_from_start=Duration(sec=k // 10, nanosec=(k % 10) * 10**8))
                  for k in range(31)]
        return TS.serialize_cdr(Trajectory(header=Header(stamp=Time(
            sec=start_ns // 10**9, nanosec=start_ns % 10**9), frame_id=''),
            joint_names=['joint1', 'joint2'], points=points), TR)

    bag = tmp_path / 'jtc'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection('/joint_states', JS, typestore=TS)
        cmd = writer.add_connection('/arm_controller/joint_trajectory', TR, typestore=TS)
        writer.write(cmd, 0, trajectory(0, 0.1, 0.0))                  # x_d = 0.1 t
        writer.write(cmd, 2 * 10**9, trajectory(2 * 10**9, -0.1, 0.2))  # from 2 s: 0.2 - 0.1 t'
        for k in range(3001):
            ns, t = k * 10**6, k / 1000.0
            xd = 0.1 * t if t < 2.0 else 0.2 - 0.1 * (t - 2.0)
            q = xd + 0.2 * math.exp(-2.0 * t)
            writer.write(js, ns, _state(ns, NAMES + ['gripper'], [q, q, 0.04], [0.0] * 3))
    doc = _doc(capsys, bag, '--reference-topic', '/arm_controller/joint_trajectory')
    assert doc['joint_names'] == NAMES
    assert 'interpolated' in doc['reference_source']
    assert doc['states'] == 3001
    for joint in doc['joints']:
        assert joint['output_error_final'] == pytest.approx(0.2 * math.exp(-6.0), rel=1e-5)
