"""The nodes as separate processes over real DDS, each test on its own ROS_DOMAIN_ID."""

import ast
import json
import math
import os
from pathlib import Path
import signal

from conftest import (wait_until_the_monitor_has_the_end,
                      wait_until_the_monitor_hears_the_controller)
from diagnostic_msgs.msg import DiagnosticArray
from flma_ros.executables import EXECUTABLES
from flma_ros.ros.messages import tracking_error_labels
from helpers import (bag_statuses, converged_states, last_json, level, offline_fig2, OK,
                     read_bag, stamp)
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores

REPO = Path(__file__).resolve().parent.parent
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def test_realtime_loop_of_three_processes_converges(processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    controller = processes.start('controller', 'controller.eps:=1.0')
    monitor = processes.start('monitor', f'bag_path:={bag}', 'controller.eps:=1.0')
    plant = processes.start('plant', 'duration:=6.0', 'wait_for_subscribers:=2')
    # a realtime plant slips its ticks on a slow machine: 6 s of arm can take minutes
    plant_out, plant_err = plant.communicate(timeout=300)
    assert plant.returncode == 0, plant_err
    wait_until_the_monitor_has_the_end(peer)        # a monitor short of CPU reads it late
    code, _, err = processes.stop(controller)
    assert code == 0, err
    code, monitor_out, err = processes.stop(monitor)
    assert code == 0, err
    messages, custom = read_bag(bag)
    states = {stamp(m): m for _, m in messages['/joint_states']}
    references = {stamp(m): m for _, m in messages['/flma/reference']}
    # every state of the last second is converged, but for those just after a braked one
    stats = last_json(plant_out)['plant']
    late = converged_states(states, references, stats, 5_000_000_000)
    assert len(late) > 500
    for s in late:
        q, qd = np.array(states[s].position), np.array(states[s].velocity)
        y = np.array(references[s].position)
        assert np.abs(q + qd - y).max() < 1e-3
    assert json.loads(custom['flma_ros'])['eps'] == 1.0
    # realtime does not wait for the monitor (nice 5): on a busy machine it can lose states,
    # and then counts every one (README, Reliability); lockstep tests check a complete bag
    published = stats['states_published']
    summary = last_json(monitor_out)['monitor']
    assert published == 6001 and summary['plant_published'] == published
    assert summary['states_lost'] == published - len(messages['/joint_states'])


def test_lockstep_equals_the_offline_simulation(processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    duration = 2.0
    controller = processes.start('controller')
    monitor = processes.start('monitor', f'bag_path:={bag}', 'storage:=sqlite3')
    wait_until_the_monitor_hears_the_controller(peer)       # it counts the commands too
    plant = processes.start('plant', 'mode:=lockstep', f'duration:={duration}',
                            'wait_for_subscribers:=2')
    plant_out, plant_err = plant.communicate(timeout=120)
    assert plant.returncode == 0, plant_err
    code, controller_out, err = processes.stop(controller)
    assert code == 0, err
    code, monitor_out, err = processes.stop(monitor, signal.SIGTERM)
    assert code == 0, err

    offline = offline_fig2(duration)
    messages, custom = read_bag(bag)
    states = [m for _, m in messages['/joint_states']]
    n = int(round(duration / 1e-3)) + 1
    assert [stamp(m) for m in states] == [k * 1_000_000 for k in range(n)]
    q = np.array([m.position for m in states])
    qd = np.array([m.velocity for m in states])
    np.testing.assert_allclose(q, offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qd, offline.qd, rtol=0, atol=1e-9)
    # effort = the torque applied over the period that ended at the stamp
    effort = np.array([m.effort for m in states])
    np.testing.assert_allclose(effort[1:], offline.tau[:-1], rtol=1e-12, atol=1e-9)

    # every message published is in the bag, once: a state the plant sent again after
    # command_timeout (a loaded machine) and the controller's second answer to it are
    # counted by the monitor, not recorded
    plant_stats = last_json(plant_out)['plant']
    controller_stats = last_json(controller_out)['controller']
    summary = last_json(monitor_out)['monitor']
    assert plant_stats['states_published'] == n == len(states)
    assert summary['states_resent'] <= plant_stats['states_resent']
    assert controller_stats['commands_published'] == \
        n + summary['answers_repeated']['/effort_controller/commands']
    assert len(messages['/effort_controller/commands']) == n
    assert len(messages['/flma/reference']) == n
    assert len(messages['/flma/tracking_error']) == n
    assert messages['/diagnostics']

    # the tracking error message is labelled and consistent with the states
    error = messages['/flma/tracking_error'][-1][1]
    assert error.layout.dim[0].label.split(',') == list(tracking_error_labels(4))
    y = np.pi / 6
    e = q[-1] + qd[-1] - y
    eta = q[-1] - y
    np.testing.assert_allclose(error.data[:4], e, atol=1e-12)
    np.testing.assert_allclose(error.data[8], np.sqrt(np.sum(e**2) + np.sum(eta**2)))
    meta = json.loads(custom['flma_ros'])
    assert meta['method'] == 'feedback_linearization' and meta['alpha'] == [50.0] * 4
    assert meta['reference'] == {'type': 'constant', 'value': [y] * 4}


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_to_the_monitor_leaves_a_complete_bag(processes, tmp_path, sig):
    bag = tmp_path / 'bag'
    controller = processes.start('controller')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    plant = processes.start('plant', 'mode:=lockstep', 'wait_for_subscribers:=2',
                            'duration:=1.5')
    # let the source run to its end, then signal the monitor
    plant_out, err = plant.communicate(timeout=120)
    assert plant.returncode == 0, err
    stats = last_json(plant_out)['plant']
    published = stats['states_published']
    assert published == 1501
    code, monitor_out, err = processes.stop(monitor, sig)
    assert code == 0, err
    assert (bag / 'metadata.yaml').is_file()
    messages, _ = read_bag(bag)
    # every state once, in order, also those the plant sent again (a lockstep stall of
    # command_timeout on a loaded machine: a WARN; the monitor counts the resend)
    states = messages['/joint_states']
    assert [stamp(m) for _, m in states] == [k * 1_000_000 for k in range(published)]
    summary = last_json(monitor_out)['monitor']
    assert summary['messages']['/joint_states'] == len(states)
    assert summary['states_resent'] <= stats['states_resent']
    processes.stop(controller)


def test_bad_parameter_ends_the_node_with_one_line(in_process):
    code, _, err = in_process.run('controller', 'controller.eps:=-1.0')
    assert code == 2
    assert err.splitlines() == ['controller: controller.eps must be > 0, got -1']


def test_a_converged_lockstep_run_reports_ok_and_its_bag_holds_no_warn_or_error(
        processes, peer, tmp_path):
    # x(0) 1 mrad above the reference: sigma - y dies within a few periods, and
    # theta - y = 0.001 exp(-t) on each joint (theta' = sigma - theta, exactly), so the norm
    # ||[e; eta]|| = 0.002 exp(-t) enters the tolerance 1e-3 at t = ln 2 = 0.693 s.
    # A clean run on a busy machine: the timeouts are far above any pause the machine
    # makes (their defaults report a 0.1-0.5 s stall as ERROR, even in lockstep), and the
    # run is shorter than the loop's 1000-message history, so the monitor cannot lose a
    # state by falling behind
    bag = tmp_path / 'bag'
    n = 951
    peer.listen('/diagnostics', DiagnosticArray, 10_000)
    controller = processes.start('controller', 'watchdog_timeout:=10.0')
    monitor = processes.start('monitor', f'bag_path:={bag}', 'stale_timeout:=10.0')
    wait_until_the_monitor_hears_the_controller(peer)
    plant = processes.start('plant', 'mode:=lockstep', f'duration:={(n - 1) * 1e-3}',
                            'wait_for_subscribers:=2', 'command_timeout:=10.0',
                            f'initial_position:=[{math.pi / 6 + 0.001!r}]')
    peer.spin(180, lambda: plant.poll() is not None)
    _, err = plant.communicate(timeout=60)
    assert plant.returncode == 0, err

    def monitor_said(message):
        return any(s.name == 'flma_ros/monitor' and s.message == message
                   for m in peer.received['/diagnostics'] for s in m.status)

    peer.spin(30, lambda: monitor_said('the plant finished its run'))
    assert monitor_said('the plant finished its run')
    results = {}
    for name, proc in (('controller', controller), ('monitor', monitor)):
        code, out, err = processes.stop(proc)
        assert code == 0, err
        results[name] = last_json(out)[name]
    # from the topic: every report of the monitor OK, converging until it entered, then inside
    heard = [s for m in peer.received['/diagnostics'] for s in m.status
             if s.name == 'flma_ros/monitor']
    assert heard and {level(s) for s in heard} == {OK}
    values = [{kv.key: kv.value for kv in s.values} for s in heard]
    for status, value in zip(heard, values):
        if value['inside'] == 'False':
            assert status.message in ('waiting for states', 'converging'), status.message
        else:
            assert status.message in ('inside the attractor', 'the plant finished its run')
    assert values[-1]['inside'] == 'True'
    # from the bag: every node's reports, none WARN or ERROR
    messages, _ = read_bag(bag)
    for topic in ('/joint_states', '/effort_controller/commands', '/flma/reference',
                  '/flma/tracking_error'):
        assert len(messages[topic]) == n, topic
    recorded = bag_statuses(messages)
    nodes = {'flma_ros/plant', 'flma_ros/controller', 'flma_ros/monitor'}
    assert {s.name for _, _, s in recorded} == nodes
    assert [(s.name, s.message) for _, _, s in recorded if level(s) != OK] == []
    assert 'the plant finished its run' in {s.message for _, _, s in recorded
                                            if s.name == 'flma_ros/monitor'}
    # the entry time: the closed form, the bag's tracking errors and the monitor agree
    norms = [(stamp_of_error, msg.data[8]) for stamp_of_error, msg in
             messages['/flma/tracking_error']]
    entry = next(t for t, norm in norms if norm <= 1e-3) * 1e-9
    assert entry == pytest.approx(math.log(2.0), abs=2e-3)
    assert results['monitor']['attractor_entry_time'] == pytest.approx(entry, abs=1e-12)


def test_bringup_runs_the_demo(processes, tmp_path):
    bag = tmp_path / 'bag'
    proc = processes.start('bringup', f'bag_path:={bag}', 'mode:=lockstep', 'duration:=1.0')
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    summary = json.loads(out[out.index('{'):])
    assert summary['bag'] == str(bag)
    # every state once, also one a lockstep stall on a loaded machine sent again
    assert summary['messages']['/joint_states'] == 1001
    assert summary['states_resent'] <= summary['plant']['states_resent']
    assert summary['output_error_final'] < 1e-6
    assert summary['t_final'] == pytest.approx(1.0)


def test_bringup_exits_with_1_when_its_plant_diverges(processes, tmp_path):
    # the plant's masses 10 % of the controller's model: the torques are ten times what the
    # arm needs, clipped at 1e5 N m (scaling the virtual input instead, or clipping at the
    # URDF's 5e4 N m, keeps this arm bounded), and the loop diverges within a few periods
    proc = processes.start('bringup', f'bag_path:={tmp_path / "bag"}', 'mode:=lockstep',
                           'duration:=1.0', 'uncertainty:=-0.9',
                           'controller.saturation:=clip', 'effort_limit:=[100000.0]')
    out, err = proc.communicate(timeout=120)
    summary = json.loads(out[out.index('{'):])
    assert summary['plant']['diverged'] is True
    assert 'integration diverged' in err
    assert proc.returncode == 1


def test_launch_file_references_what_exists():
    # launch and launch_ros are not on PyPI: the file is read, not run (docs/nodes.md says how
    # it was tried by hand)
    source = (REPO / 'launch' / 'flma.launch.py').read_text()
    tree = ast.parse(source)

    def calls(name):
        return [node for node in ast.walk(tree) if isinstance(node, ast.Call)
                and getattr(node.func, 'id', '') == name]

    executables = {call.args[0].value for call in calls('_node')}
    packages = {kw.value.value for call in calls('_node') for kw in call.keywords
                if kw.arg == 'package'} | {'flma_ros'}            # _node's default
    assert executables == {'control_node', 'plant', 'controller', 'monitor',
                           'robot_state_publisher'}
    assert executables <= set(EXECUTABLES) | {'robot_state_publisher'}
    assert packages == {'flma_ros', 'robot_state_publisher'}
    # every node is started by _node, whose end shuts the launch down
    (node,) = calls('Node')
    assert 'Shutdown' in ast.unparse(next(kw.value for kw in node.keywords
                                          if kw.arg == 'on_exit'))

    def literal(node):
        try:
            return ast.literal_eval(node)
        except ValueError:
            return ast.unparse(node)

    arguments = {call.args[0].value: {kw.arg: literal(kw.value) for kw in call.keywords
                                      if kw.arg in ('default_value', 'choices')}
                 for call in calls('DeclareLaunchArgument')}
    assert arguments['loop'] == {'default_value': 'single', 'choices': ['single', 'distributed']}
    assert arguments['rsp'] == {'default_value': 'true', 'choices': ['true', 'false']}
    assert arguments['start_state'] == {'default_value': 'active',
                                        'choices': ['active', 'unconfigured']}
    assert set(arguments) == {'params_file', 'urdf_path', 'loop', 'rsp', 'mode', 'engine',
                              'bag_path', 'start_state'}
    for rel in ('config/flma.yaml', 'urdf/flma.urdf'):
        assert f"'{rel.split('/')[0]}', '{rel.split('/')[1]}'" in source
        assert (REPO / rel).is_file()
    # every parameter name the launch file sets is one the nodes declare
    from flma_ros.params import known_parameters
    set_names = {key.value for node in ast.walk(tree) if isinstance(node, ast.Dict)
                 for key in node.keys if key is not None}
    assert set_names <= set(known_parameters())


def test_the_controller_describes_the_radius_the_monitor_judges_by():
    from flma_ros import metrics
    from flma_ros.params import node_defaults
    from flma_ros.ros.nodes.controller import ControllerNode
    calm = node_defaults('controller')
    node = ControllerNode.__new__(ControllerNode)
    described = node.build(calm).description
    assert described['radius'] == 0.0 and described['conditions_met'] is True
    assert metrics.membership_radius(described['radius'], 1e-3) == 1e-3
    disturbed = calm.with_values({'disturbance.type': 'paper'})
    described = node.build(disturbed).description
    # the conditions fail (H11 < 0): the radius the paper's constants imply, sqrt(T1 / (T T2))
    # with T1 = (m + 1) / 22 * 2 (m = 4 outputs, two unit channels), T = 2, T2 = 1
    assert described['conditions_met'] is False
    assert described['radius'] == pytest.approx(math.sqrt(5 / 11 / 2))
    assert metrics.membership_radius(described['radius'], 1e-3) == described['radius']
    fuzzy = node.build(calm.with_values({'controller.method': 'fuzzy'})).description
    assert fuzzy['radius'] is None and 'not applicable' in fuzzy['radius_source']


@pytest.mark.parametrize('environment, expected', [
    ({}, 'packaged'),
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/my/profile.xml'}, '/my/profile.xml'),
    ({'FASTRTPS_DEFAULT_PROFILES_FILE': ''}, ''),              # Fast DDS's own defaults
    ({'FASTDDS_DEFAULT_PROFILES_FILE': '/my/profile.xml'}, None),
])
def test_the_nodes_load_the_packaged_fast_dds_profile_unless_told_otherwise(
        monkeypatch, environment, expected):
    from flma_ros.ros.runtime import set_process_defaults
    for name in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        monkeypatch.delenv(name, raising=False)
    for name, value in environment.items():
        monkeypatch.setenv(name, value)
    set_process_defaults()
    got = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
    if expected == 'packaged':
        assert Path(got).resolve() == (REPO / 'config' / 'fastdds_loop.xml').resolve()
    else:
        assert got == expected


def test_with_sim_time_the_plants_diagnostics_are_stamped_as_its_states(processes, tmp_path):
    # the launch file sets use_sim_time where the plant publishes /clock: the plant's
    # /diagnostics then carry the simulation time of its newest state, the clock of
    # /joint_states, not its wall clock nor its own /clock as it heard it back
    bag = tmp_path / 'bag'
    controller = processes.start('controller', 'use_sim_time:=true')
    monitor = processes.start('monitor', f'bag_path:={bag}', 'use_sim_time:=true')
    plant = processes.start('plant', 'mode:=lockstep', 'duration:=1.0', 'use_sim_time:=true',
                            'wait_for_subscribers:=2')
    out, err = plant.communicate(timeout=120)
    assert plant.returncode == 0, err
    for proc in (controller, monitor):
        code, _, proc_err = processes.stop(proc)
        assert code == 0, proc_err
    statuses = [(stamp_ns, {kv.key: kv.value for kv in status.values})
                for _, stamp_ns, status in bag_statuses(read_bag(bag)[0], 'flma_ros/plant')]
    running = [(s, v) for s, v in statuses if float(v['t']) > 0]
    assert running, 'no status of the running plant was recorded'
    for stamp_ns, values in running:
        assert stamp_ns == round(float(values['t']) * 1e9)


def test_an_empty_bag_path_records_nothing_and_the_monitor_still_judges(
        peer, tmp_path, monkeypatch):
    """``bag_path:=''``: no bag anywhere, the tracking errors published, the status judged."""
    from flma_ros.ros.messages import joint_state
    from flma_ros.ros.nodes.monitor import MonitorNode
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray, String
    monkeypatch.chdir(tmp_path)                      # the old default wrote runs/<UTC>/bag here
    node = MonitorNode(context=peer.context, parameter_overrides=[Parameter('bag_path',
                                                                            value='')])
    peer.executor.add_node(node)
    peer.listen('/flma/tracking_error', Float64MultiArray)
    peer.listen('/flma/joint_tracking_error', Float64MultiArray)
    errors = peer.received['/flma/tracking_error']
    joint_errors = peer.received['/flma/joint_tracking_error']
    try:
        names = node.config.joint_names
        node.on_raw('/flma/controller_settings', serialize_message(String(
            data=json.dumps({'radius': 0.0, 'rate': 1000.0, 'target': 'sigma'}))))
        for k in range(3):
            stamp = k * 1_000_000
            q = [0.5 + 0.1 * 0.5 ** k] * len(names)
            node.on_raw('/joint_states', serialize_message(
                joint_state(stamp, names, q, [0.0] * len(names))))
            node.on_raw('/flma/reference', serialize_message(
                joint_state(stamp, names, [0.5] * len(names), [0.0] * len(names))))
        peer.spin(10, lambda: len(errors) >= 3 and len(joint_errors) >= 3)
        assert len(errors) == 3
        # per joint, on a type that means errors: rows e, eta, norm share, columns the joints
        layout = joint_errors[-1].layout.dim
        assert [d.label for d in layout] == ['e,eta,norm_share', ','.join(names)]
        assert [d.size for d in layout] == [3, len(names)]
        assert list(joint_errors[-1].data) == pytest.approx(
            [0.025] * len(names) * 2 + [0.025 * math.sqrt(2.0)] * len(names))
        # sigma - y = 0.1 * 0.5**k per joint, by hand
        assert list(errors[-1].data[:len(names)]) == pytest.approx([0.025] * len(names))
        level, message, values = node.status()
        # ||[e; eta]|| with e = eta = 0.025 on every joint
        assert level == 'OK' and values['states'] == 3
        assert values['norm'] == pytest.approx(0.025 * math.sqrt(2 * len(names)))
        summary = node.summary()
        assert summary['bag'] is None and summary['recording'] == 'off (bag_path empty)'
    finally:
        peer.executor.remove_node(node)
        node.destroy_node()
    assert list(tmp_path.iterdir()) == []            # nothing written, not even a folder
