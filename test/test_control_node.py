"""
``control_node``: the plant and the controller in one cycle, and a separate monitor (issue 21).

The node's outputs are the plant's and the controller's topics, so the
monitor judges and records the run as it does the three-process loop. In
every run here the node starts once it has two readers of /joint_states:
the monitor and the test peer, which subscribes only after the monitor has
matched the node's writers (it has received the latched settings), so that
the monitor misses nothing from state 0 on. What is compared is exact
(1e-9 against the offline simulation) or an accounting identity: nothing
depends on how fast this machine is.
"""

import json
import math
import os
import signal
import time

from conftest import (wait_until_the_monitor_has_the_end,
                      wait_until_the_monitor_hears_the_controller)
from diagnostic_msgs.msg import DiagnosticArray
from flma_ros.ros import node as base
from flma_ros.ros.nodes.control_node import main
from flma_ros.ros.qos import LATCHED_QOS
from helpers import (ERROR, last_json, level, offline_fig2, pinocchio_arm, pinocchio_fl_torque,
                     read_bag, stamp)
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String

FIFO = 'realtime_priority:=50' if os.geteuid() == 0 else 'realtime_priority:=0'


def _start(processes, peer, bag, *parameters):
    """Start a monitor and control_node; let the node start once the monitor hears it."""
    monitor = processes.start('monitor', f'bag_path:={bag}')
    node = processes.start('control_node', 'wait_for_subscribers:=2', *parameters)
    wait_until_the_monitor_hears_the_controller(peer)
    peer.listen('/joint_states', JointState)          # the second reader: the node starts
    return monitor, node


def _finish(processes, peer, node, monitor, bag, code=0):
    """Wait for the node's end and the monitor's; return the node's and the monitor's outputs."""
    peer.spin(180, lambda: node.poll() is not None)
    out, err = node.communicate(timeout=60)
    assert node.returncode == code, err
    wait_until_the_monitor_has_the_end(peer)
    monitor_code, monitor_out, monitor_err = processes.stop(monitor, signal.SIGTERM)
    assert monitor_code == 0, monitor_err
    messages, custom = read_bag(bag)
    return last_json(out)['control_node'], last_json(monitor_out)['monitor'], messages, custom


def _by_stamp(messages, topic):
    """Return {stamp: message} of a topic, checking that no stamp comes twice."""
    stamps = [stamp(m) if hasattr(m, 'header') else _answers(m) for _, m in messages[topic]]
    assert len(stamps) == len(set(stamps)), f'{topic}: a stamp recorded twice'
    return dict(zip(stamps, (m for _, m in messages[topic])))


def _answers(command) -> int:
    label = command.layout.dim[0].label
    assert label.startswith('answers=')
    return int(label[len('answers='):])


def test_lockstep_control_node_is_the_offline_simulation_on_every_recorded_state(
        processes, peer, tmp_path):
    bag, duration = tmp_path / 'bag', 2.0
    monitor, node = _start(processes, peer, bag, 'mode:=lockstep', f'duration:={duration}')
    stats, summary, messages, custom = _finish(processes, peer, node, monitor, bag)
    n = int(round(duration / 1e-3)) + 1
    states = [m for _, m in messages['/joint_states']]
    assert [stamp(m) for m in states] == [k * 1_000_000 for k in range(n)]   # each once
    offline = offline_fig2(duration)
    np.testing.assert_allclose([m.position for m in states], offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose([m.velocity for m in states], offline.qd, rtol=0, atol=1e-9)
    effort = np.array([m.effort for m in states])
    np.testing.assert_allclose(effort[1:], offline.tau[:-1], rtol=1e-12, atol=1e-9)
    commands = _by_stamp(messages, '/effort_controller/commands')
    assert sorted(commands) == [k * 1_000_000 for k in range(n)]
    np.testing.assert_allclose([commands[k * 1_000_000].data for k in range(n - 1)],
                               offline.tau[:-1], rtol=1e-12, atol=1e-9)
    references = _by_stamp(messages, '/flma/reference')
    assert sorted(references) == sorted(commands)
    assert all(list(m.position) == [math.pi / 6] * 4 for m in references.values())
    assert len(messages['/flma/tracking_error']) == n
    # the accounting of both sides, and the end announced as the plant announces it
    assert stats['cycles'] == stats['states_published'] == n and stats['states_dropped'] == 0
    assert stats['finished'] and not stats['diverged']
    assert summary['plant_published'] == n and summary['states_lost'] == 0
    assert json.loads(custom['flma_ros'])['method'] == 'feedback_linearization'
    assert 'the plant finished its run' in {s.message for _, m in messages['/diagnostics']
                                            for s in m.status if s.name == 'flma_ros/monitor'}


def test_realtime_control_node_is_the_offline_simulation_and_the_monitor_counts_exactly(
        processes, peer, tmp_path):
    # 200 Hz, eps = 0.05: alpha T / eps = 5, the exact gain of Fig. 2's 1 kHz and eps = 0.01
    bag, duration = tmp_path / 'bag', 3.0
    monitor, node = _start(processes, peer, bag, f'duration:={duration}', 'rate:=200.0',
                           'controller.eps:=0.05', FIFO)
    stats, summary, messages, _ = _finish(processes, peer, node, monitor, bag)
    n = int(round(duration / 0.005)) + 1
    offline = offline_fig2(duration, period=0.005, eps=0.05)
    states = _by_stamp(messages, '/joint_states')
    assert states and set(states) <= {k * 5_000_000 for k in range(n)}
    for s, msg in states.items():               # the arm is stepped by the cycle, not the clock
        np.testing.assert_allclose(msg.position, offline.q[s // 5_000_000], rtol=0, atol=1e-9)
        np.testing.assert_allclose(msg.velocity, offline.qd[s // 5_000_000], rtol=0, atol=1e-9)
    assert stats['cycles'] == n and stats['finished']
    assert stats['states_published'] + stats['states_dropped'] == n
    assert summary['plant_published'] == n                               # the end arrived
    assert summary['states_lost'] == n - len(states)                     # counted exactly
    assert summary['messages']['/joint_states'] == len(states)


def test_a_run_time_eps_change_acts_at_the_next_cycle_and_reaches_the_monitor(
        processes, peer, tmp_path):
    bag, period = tmp_path / 'bag', 0.005
    peer.listen('/flma/controller_settings', String, LATCHED_QOS)
    monitor, node = _start(processes, peer, bag, 'duration:=4.0', 'rate:=200.0',
                           'controller.eps:=0.05', FIFO)
    peer.spin(60, lambda: int(peer.status('flma_ros/monitor')[1].get('states', 0)) >= 100)
    service = '/control_node/set_parameters'
    bad = peer.call(SetParameters, service, SetParameters.Request(
        parameters=[Parameter('controller.eps', value=0.0).to_parameter_msg()])).results[0]
    assert not bad.successful and bad.reason == 'controller.eps must be > 0, got 0'
    good = peer.call(SetParameters, service, SetParameters.Request(
        parameters=[Parameter('controller.eps', value=0.1).to_parameter_msg()])).results[0]
    assert good.successful, good.reason
    _, _, messages, custom = _finish(processes, peer, node, monitor, bag)
    # every command is the law's torque at the state it answers (Pinocchio's RNEA, exact
    # sampled gains): the old law's up to one cycle, the new law's from it on; nothing else
    states = _by_stamp(messages, '/joint_states')
    commands = _by_stamp(messages, '/effort_controller/commands')
    arm = pinocchio_arm()
    laws = []
    for s in sorted(set(commands) & set(states)):
        state = states[s]
        torques = [pinocchio_fl_torque(arm, state.position, state.velocity, math.pi / 6,
                                       gain=(1 - math.exp(-50.0 * period / eps)) / period)
                   for eps in (0.05, 0.1)]
        law = [i for i, tau in enumerate(torques)
               if np.allclose(commands[s].data, tau, rtol=1e-9, atol=1e-6)]
        assert law, f'the command answering t = {s * 1e-9} s is neither law'
        laws.append(law[0])
    switch = laws.index(1)
    assert 0 < switch and laws == [0] * switch + [1] * (len(laws) - switch)
    # the monitor follows the latched settings, and its bag says which law ran last
    recorded = [json.loads(m.data)['eps'] for _, m in messages['/flma/controller_settings']]
    assert recorded == [0.05, 0.1]
    assert json.loads(custom['flma_ros'])['eps'] == 0.1


def test_a_change_before_the_start_is_the_law_of_the_whole_run(processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    monitor = processes.start('monitor', f'bag_path:={bag}')
    node = processes.start('control_node', 'wait_for_subscribers:=2', 'mode:=lockstep',
                           'duration:=0.5')
    wait_until_the_monitor_hears_the_controller(peer)       # the node waits for a reader
    result = peer.call(SetParameters, '/control_node/set_parameters', SetParameters.Request(
        parameters=[Parameter('controller.eps', value=0.05).to_parameter_msg()])).results[0]
    assert result.successful, result.reason
    peer.listen('/joint_states', JointState)                # now it starts
    stats, _, messages, custom = _finish(processes, peer, node, monitor, bag)
    assert stats['finished'] and stats['states_published'] == 501
    offline = offline_fig2(0.5, eps=0.05)
    states = [m for _, m in messages['/joint_states']]
    np.testing.assert_allclose([m.position for m in states], offline.q, rtol=0, atol=1e-9)
    assert json.loads(custom['flma_ros'])['eps'] == 0.05


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_a_diverging_run_stops_reports_error_and_exits_1(processes, peer, tmp_path, mode):
    # the plant's masses 10 % of what the controller's model says: torques ten times too large,
    # clipped at 1e5 N m (scaling the virtual input, or clipping at the URDF's 5e4 N m, would
    # keep this arm bounded)
    peer.listen('/diagnostics', DiagnosticArray, 1000)
    peer.listen('/joint_states', JointState, 1000)
    node = processes.start('control_node', f'mode:={mode}', 'duration:=2.0', 'uncertainty:=-0.9',
                           'controller.saturation:=clip', 'effort_limit:=[100000.0]',
                           'wait_for_subscribers:=1', FIFO)
    peer.spin(120, lambda: node.poll() is not None)
    out, err = node.communicate(timeout=60)
    assert node.returncode == 1, err
    stats = last_json(out)['control_node']
    assert stats['diverged'] and not stats['finished'] and stats['cycles'] < 20
    assert 'the integration diverged at t = ' in err and 'Traceback' not in err
    peer.spin(5, lambda: peer.status('flma_ros/plant')[0] is not None
              and level(peer.status('flma_ros/plant')[0]) == ERROR)
    status, values = peer.status('flma_ros/plant')
    assert level(status) == ERROR and status.message == 'integration diverged: stopped'
    assert values['diverged'] == 'True'
    received = peer.received['/joint_states']
    assert len(received) <= stats['states_published'] == stats['cycles']
    assert all(max(map(abs, m.velocity)) <= 1000.0 for m in received)  # none beyond max_speed


def test_a_stopped_monitor_never_stalls_the_cycle_and_every_state_is_counted(
        processes, peer, tmp_path):
    bag, duration = tmp_path / 'bag', 6.0
    monitor, node = _start(processes, peer, bag, f'duration:={duration}', 'controller.eps:=1.0',
                           FIFO)
    peer.spin(60, lambda: int(peer.status('flma_ros/monitor')[1].get('states', 0)) >= 500)
    # 2.8 s in all at 1 kHz, more than the monitor's history, in stops shorter than 1 s (with
    # localhost discovery Fast DDS uses shared memory, which breaks for good the port of a
    # reader stopped 1 s: test_faults.py)
    for _ in range(4):
        monitor.send_signal(signal.SIGSTOP)
        time.sleep(0.7)
        monitor.send_signal(signal.SIGCONT)
        time.sleep(0.02)
    stats, summary, messages, _ = _finish(processes, peer, node, monitor, bag)
    n = int(round(duration / 1e-3)) + 1
    recorded = len(_by_stamp(messages, '/joint_states'))
    assert stats['cycles'] == n and stats['finished']                # every cycle ran
    assert stats['states_published'] + stats['states_dropped'] == n   # and is accounted for
    assert summary['plant_published'] == n            # published, and dropped by the node
    assert summary['states_lost'] == n - recorded > 0                # lost, counted exactly
    # a cycle held by the stopped reader would have been late by a stop (0.7 s)
    assert stats['tick_lateness_ms_max'] < 700.0


@pytest.mark.parametrize('parameters, message', [
    (['controller.eps:=-1.0'], 'controller.eps must be > 0, got -1'),
    (['controller.esp:=1.0'], "unknown parameter 'controller.esp' (did you mean "
                              "'controller.eps'?)"),
    (['substeps:=[1,2]'], 'substeps must be a whole number, got (1, 2)'),
    (['mode:=fast'], 'mode must be one of'),
    (['engine:=mujoco', 'arm.masses:=[2.0,1.0,1.0,1.0]'], 'engine mujoco simulates'),
])
def test_bad_parameters_are_one_line_and_exit_2(ros_env, monkeypatch, capfd, parameters,
                                                message):
    monkeypatch.setenv('ROS_DOMAIN_ID', ros_env['ROS_DOMAIN_ID'])
    args = ['control_node', '--ros-args']
    for parameter in parameters:
        args += ['-p', parameter]
    assert main(args) == 2
    out, err = capfd.readouterr()
    assert err.splitlines() == [err.strip()] and err.startswith(f'control_node: {message}')
    assert out == ''
    # the refused command line is not left for the next node built in this process
    assert base.COMMAND_LINE == []


def test_help_lists_the_parameters_of_the_plant_and_the_controller(capsys):
    assert main(['control_node', '--help']) == 0
    text = capsys.readouterr().out
    assert text.startswith('usage: control_node ')
    for name in ('controller.eps', 'engine', 'mode', 'realtime_priority', 'watchdog_timeout',
                 'mujoco.integrator', 'disturbance.type'):
        assert f'\n  {name} (' in text, name


def test_the_monitor_counts_the_states_control_node_dropped_as_states_of_the_run():
    # the monitor's lost = the gaps + the states after the last it received, up to the
    # run's final count: for control_node that count is published + dropped (bench run 4:
    # 744 states at the end went uncounted while it was the published count alone)
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from flma_ros.ros.diagnostics import plant_published

    def announcement(**values):
        return DiagnosticArray(status=[DiagnosticStatus(
            name='flma_ros/plant', message='finished',
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])])

    assert plant_published(announcement(states_published=51975, states_dropped=8026)) == 60001
    assert plant_published(announcement(states_published=6001)) == 6001        # a plant
