"""
Realtime that keeps its deadlines (issue 13): the synchronous cycle, the delay it really has.

The runs are at 200 Hz (a 5 ms period, a 4 ms deadline) with eps = 0.05, so
that alpha T / eps = 5 as at 1 kHz with eps = 0.01: deadlines are then met
even on a loaded test machine, and the tests check the cycle's logic, not
the machine's speed (README, Realtime, has the 1 kHz measurements). The
plant and the controller run SCHED_FIFO where the OS allows it; what the
tests compare is exact up to the first period that ran late, which the
plant reports.
"""

import os

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from helpers import last_json, offline_fig2, read_bag, stamp
import numpy as np
import pytest
from sensor_msgs.msg import JointState

FIFO = 'realtime_priority:=50' if os.geteuid() == 0 else 'realtime_priority:=0'


RATE = ('rate:=200.0', 'controller.eps:=0.05')
PERIOD, EPS = 0.005, 0.05


def _run(processes, bag, plant_parameters, controller_parameters=(), duration=2.0, peer=None):
    controller = processes.start('controller', FIFO, *RATE, *controller_parameters)
    monitor = processes.start('monitor', f'bag_path:={bag}')
    readers = 2
    if peer is not None:              # the plant starts once the peer is a reader too
        if '/joint_states' not in peer.received:       # once, if the run is repeated
            peer.listen('/joint_states', JointState)
        readers = 3
    plant = processes.start('plant', f'duration:={duration}', f'wait_for_subscribers:={readers}',
                            FIFO, *RATE, 'command_deadline:=0.004', *plant_parameters)
    if peer is not None:                      # let it hear /diagnostics while the plant runs
        peer.spin(120, lambda: plant.poll() is not None)
    out, err = plant.communicate(timeout=120)
    assert plant.returncode == 0, err
    for proc in (controller, monitor):
        code, _, err = processes.stop(proc)
        assert code == 0, err
    messages, _ = read_bag(bag)
    return last_json(out)['plant'], [m for _, m in messages['/joint_states']]


def _on_time(stats, states) -> int:
    """Return the number of periods before the first that ran late."""
    late = stats['first_missed_at']
    return len(states) if late is None else int(round(late / PERIOD)) + 1


def _run_on_time(processes, tmp_path, *args, periods=100, attempts=3, **kwargs):
    """Run up to ``attempts`` times until one stays on time for ``periods`` (a stall hits some)."""
    for attempt in range(attempts):
        stats, states = _run(processes, tmp_path / f'bag{attempt}', *args, **kwargs)
        if _on_time(stats, states) >= periods:
            break
    return stats, states


def _compare_until_late(stats, states, offline, periods=100):
    """Compare with ``offline`` up to the first late period; demand at least ``periods``."""
    n = _on_time(stats, states)
    assert n >= periods, f'the loop ran late after {n} periods: {stats}'
    assert [stamp(m) for m in states[:n]] == [k * 5_000_000 for k in range(n)]
    np.testing.assert_allclose([m.position for m in states[:n]], offline.q[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose([m.velocity for m in states[:n]], offline.qd[:n], rtol=0,
                               atol=1e-9)
    return n


def test_realtime_with_its_deadlines_met_equals_lockstep(processes, tmp_path):
    stats, states = _run_on_time(processes, tmp_path, [])
    assert len(states) == stats['states_published'] == 401
    n = _compare_until_late(stats, states, offline_fig2(2.0, PERIOD, eps=EPS))
    # every command that came in time acted in its own period
    assert stats['delay_periods'].get('0', 0) >= n - 1
    assert stats['tick_lateness_ms_p50'] is not None and stats['latency_ms_p50'] is not None


def test_deadline_zero_acts_one_period_late_and_the_plant_says_the_controller_assumed_none(
        processes, peer, tmp_path):
    peer.listen('/diagnostics', DiagnosticArray)
    # the plant's own delay: the controller does not predict over it
    stats, states = _run_on_time(processes, tmp_path, ['command_deadline:=0.0'],
                                 ['controller.prediction.mode:=none'], peer=peer)
    # the result is the offline loop with one period of delay (alpha T / eps = 5 is barely
    # stable there: |z| = 0.997), as far as no command came later still
    n = _compare_until_late(stats, states, offline_fig2(2.0, PERIOD, delay=1, eps=EPS))
    # periods 1.. n - 2 act one period late (period 0 has no earlier command: zero torque)
    assert stats['delay_periods'].get('1', 0) >= n - 2 and stats['delay_periods'].get('0') is None
    assert stats['controller_delay'] == 0 and stats['delay_beyond_assumed'] is True
    warned = [s for m in peer.received['/diagnostics'] for s in m.status
              if s.name == 'flma_ros/plant' and s.level == DiagnosticStatus.WARN]
    assert any('the controller assumes 0' in s.message for s in warned)


def test_a_controller_that_assumes_the_delay_is_not_warned_about(processes, peer, tmp_path):
    peer.listen('/diagnostics', DiagnosticArray)
    stats, _ = _run(processes, tmp_path / 'bag', ['command_deadline:=0.0'], ['delay:=1'],
                    duration=1.0, peer=peer)
    assert stats['controller_delay'] == 1
    statuses = [s for m in peer.received['/diagnostics'] for s in m.status
                if s.name == 'flma_ros/plant']
    assert [s for s in statuses if s.message not in ('waiting for readers', 'finished')], \
        'the peer heard no status of the running plant'
    if stats['first_missed_at'] is None:          # nothing came later than one period
        assert stats['delay_beyond_assumed'] is False
        assert not [s for s in statuses if 'the controller assumes' in s.message]


@pytest.mark.parametrize('parameters, message', [
    (['realtime_priority:=-1'], 'realtime_priority must be >= 0, got -1'),
    (['command_deadline:=-0.1'], 'command_deadline must be >= 0, got -0.1'),
])
def test_bad_scheduling_is_one_line_and_exit_2(in_process, parameters, message):
    code, _, err = in_process.run('plant', *parameters)
    assert code == 2 and len(err.strip().splitlines()) == 1 and message in err


def test_predicted_commands_that_arrive_before_their_period_equal_the_delay_free_loop(
        processes, tmp_path):
    # 100 Hz, eps = 0.1 (alpha T / eps = 5, as the Fig. 2 gain at 1 kHz): the controller
    # predicts 2 periods ahead and every command has 20 ms to arrive; the model engine is
    # the controller's own model, so the prediction is exact and the loop equals the
    # offline one without delay, up to the first period whose command came late
    rate = ('rate:=100.0', 'controller.eps:=0.1')
    bag = tmp_path / 'bag'
    controller = processes.start('controller', FIFO, *rate, 'controller.prediction.mode:=fixed',
                                 'controller.prediction.max_horizon:=2')
    monitor = processes.start('monitor', f'bag_path:={bag}')
    plant = processes.start('plant', 'duration:=2.0', 'wait_for_subscribers:=2', FIFO, *rate,
                            'command_deadline:=0.008')
    out, err = plant.communicate(timeout=120)
    assert plant.returncode == 0, err
    for proc in (controller, monitor):
        code, _, proc_err = processes.stop(proc)
        assert code == 0, proc_err
    stats = last_json(out)['plant']
    states = [m for _, m in read_bag(bag)[0]['/joint_states']]
    assert stats['command_horizon'] == 2 and stats['states_published'] == 201
    late = stats['first_missed_at']
    n = len(states) if late is None else int(round(late / 0.01)) + 1
    assert n >= 100, f'the loop ran late after {n} periods: {stats}'
    assert [stamp(m) for m in states[:n]] == [k * 10_000_000 for k in range(n)]
    offline = offline_fig2(2.0, 0.01, eps=0.1)
    np.testing.assert_allclose([m.position for m in states[:n]], offline.q[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose([m.velocity for m in states[:n]], offline.qd[:n], rtol=0,
                               atol=1e-9)
    assert stats['residual_delay_periods'].get('0', 0) >= n - 1
