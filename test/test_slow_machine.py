"""
Realtime on a slow machine (issue 21): the loop never diverges, whatever the lag.

Before, a realtime plant that fell behind ran its overdue periods back to back
and applied any command newer than the last, however old: commands acted
hundreds of periods after the state they answered, and the loop diverged at
eps = 0.01 and eps = 1 (bringup with the defaults in 55 ms on a 2-core
machine slower than the one the nodes were measured on). Now the plant slips
instead of catching up, refuses (brakes for) a command older than the
controller's delay limit, and the controller predicts over the lag the plant
reports. Each test runs the loop as a user on a slow machine would, at both
eps, and checks safety and accounting (``helpers.check_safe_realtime_run``),
not speed.
"""

import json
from pathlib import Path
import signal
import subprocess
import sys

from conftest import wait_until_the_monitor_hears_the_controller
from diagnostic_msgs.msg import DiagnosticArray
from helpers import check_safe_realtime_run, last_json, read_bag
import pytest

EPS = [0.01, 1.0]
HERE = Path(__file__).resolve().parent


def _busy_loops(n):
    """Start n processes that spin a CPU each (the tests kill them by their own handles)."""
    return [subprocess.Popen([sys.executable, '-c', 'while 1: pass']) for _ in range(n)]


def _kill(procs):
    for proc in procs:
        proc.kill()
        proc.wait(timeout=10)


def _states(bag):
    return [m for _, m in read_bag(bag)[0]['/joint_states']]


@pytest.mark.parametrize('eps', EPS)
def test_bringup_with_the_defaults_in_realtime_never_diverges(processes, tmp_path, eps):
    bag = tmp_path / 'bag'
    proc = processes.start('bringup', 'duration:=3.0', f'controller.eps:={eps}',
                           f'bag_path:={bag}')
    out, err = proc.communicate(timeout=300)
    summary = json.loads(out[out.index('{'):])
    check_safe_realtime_run(summary['plant'], eps, states=_states(bag))
    assert proc.returncode == 0, err
    assert summary['plant']['states_published'] == 3001
    # what the monitor did not record, it counted
    assert summary['messages']['/joint_states'] + summary['states_lost'] == 3001


@pytest.mark.parametrize('eps', EPS)
def test_three_processes_beside_two_busy_loops_never_diverge(processes, peer, tmp_path, eps):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray)
    controller = processes.start('controller', f'controller.eps:={eps}')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    wait_until_the_monitor_hears_the_controller(peer)
    busy = _busy_loops(2)
    try:
        plant = processes.start('plant', 'duration:=10.0', 'wait_for_subscribers:=2')
        out, err = plant.communicate(timeout=300)
    finally:
        _kill(busy)
    stats = last_json(out)['plant']
    for proc in (controller, monitor):
        code, _, proc_err = processes.stop(proc)
        assert code == 0, proc_err
    check_safe_realtime_run(stats, eps, states=_states(bag))
    assert plant.returncode == 0, err
    assert stats['states_published'] == 10001


@pytest.mark.parametrize('eps', EPS)
def test_a_third_reader_stopped_then_killed_never_takes_the_loop_down(processes, peer,
                                                                      tmp_path, eps):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray)
    controller = processes.start('controller', f'controller.eps:={eps}')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    reader = processes.start_raw(str(HERE / 'reader.py'))
    assert reader.stdout.readline().strip() == 'ready'
    wait_until_the_monitor_hears_the_controller(peer)
    plant = processes.start('plant', 'duration:=6.0', 'wait_for_subscribers:=3')
    peer.spin(120, lambda: float(peer.status('flma_ros/plant')[1].get('t', 0)) >= 1.0)
    reader.send_signal(signal.SIGSTOP)
    peer.spin(120, lambda: float(peer.status('flma_ros/plant')[1].get('t', 0)) >= 3.0)
    reader.kill()
    out, err = plant.communicate(timeout=300)
    stats = last_json(out)['plant']
    assert controller.poll() is None                          # the controller runs on
    for proc in (controller, monitor):
        code, _, proc_err = processes.stop(proc)
        assert code == 0, proc_err
    check_safe_realtime_run(stats, eps, states=_states(bag))
    assert plant.returncode == 0, err
    assert stats['states_published'] == 6001


@pytest.mark.parametrize('eps', EPS)
def test_a_controller_killed_and_restarted_in_realtime_never_diverges(processes, peer,
                                                                      tmp_path, eps):
    bag = tmp_path / 'bag'
    peer.listen('/diagnostics', DiagnosticArray)
    first = processes.start('controller', f'controller.eps:={eps}')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    wait_until_the_monitor_hears_the_controller(peer)
    plant = processes.start('plant', 'wait_for_subscribers:=2')       # until stopped

    def plant_value(key, default=None):
        return peer.status('flma_ros/plant')[1].get(key, default)

    def plant_message():
        status, _ = peer.status('flma_ros/plant')
        return None if status is None else status.message

    peer.spin(120, lambda: float(plant_value('t', 0)) >= 1.0)
    first.kill()
    first.wait(timeout=10)
    peer.spin(60, lambda: plant_message() == 'command timeout')
    assert plant_message() == 'command timeout'
    second = processes.restart('controller', f'controller.eps:={eps}')
    peer.spin(120, lambda: plant_message() != 'command timeout')
    assert plant_message() != 'command timeout', 'the restarted controller was never heard'
    back = float(plant_value('t'))
    peer.spin(120, lambda: float(plant_value('t', 0)) >= back + 2.0)
    code, out, err = processes.stop(plant)
    assert code == 0, err
    stats = last_json(out)['plant']
    for proc in (second, monitor):
        processes.stop(proc)
    check_safe_realtime_run(stats, eps, states=_states(bag))
    # the timeout braked the arm while no controller answered
    assert stats['command_timeouts'] >= 1 and stats['periods_braked'] >= 100
