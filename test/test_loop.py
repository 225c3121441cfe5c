"""The loop: ticks that slip, never catch up; the control cycle, its records, its gate."""

import math
import time

from flma_ros.loop.timing import Histogram, Ticker
import numpy as np
import pytest


class FakeClock:
    """A monotonic clock that moves only when the loop sleeps or the test says so."""

    def __init__(self):
        self.now = 1_000_000_000

    def __call__(self) -> int:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += int(round(seconds * 1e9))


def test_ticks_are_due_at_absolute_times_without_drift():
    clock = FakeClock()
    ticker = Ticker(1_000_000, clock, clock.sleep)
    ticker.start()
    start = clock.now
    for k in range(1, 101):
        clock.now += 300_000                  # the cycle's work: 0.3 ms of each 1 ms period
        assert ticker.wait() == 0
        assert clock.now == start + k * 1_000_000
    assert ticker.slips == 0


def test_a_late_tick_within_a_period_keeps_the_schedule():
    clock = FakeClock()
    ticker = Ticker(1_000_000, clock, clock.sleep)
    ticker.start()
    start = clock.now
    clock.now += 1_700_000                    # tick 1 (due at 1 ms) runs 0.7 ms late
    assert ticker.wait() == 700_000
    ticker.wait()                             # tick 2 still due at 2 ms
    assert clock.now == start + 2_000_000 and ticker.slips == 0


def test_a_tick_more_than_a_period_late_slips_instead_of_catching_up():
    clock = FakeClock()
    ticker = Ticker(1_000_000, clock, clock.sleep)
    ticker.start()
    start = clock.now
    clock.now += 50_000_000                   # a 50 ms stall: 49 ticks overdue
    assert ticker.wait() == 49_000_000
    woke = clock.now
    ticker.wait()                             # the next tick one period after, not at once
    assert clock.now == woke + 1_000_000
    assert ticker.slips == 1 and ticker.slipped_ns == 49_000_000
    ticks = 0
    while clock.now < start + 60_000_000:      # over the next 9 ms: 9 ticks, not 58
        ticker.wait()
        ticks += 1
    assert ticks == 9


def test_the_period_must_be_positive():
    with pytest.raises(ValueError, match='positive'):
        Ticker(0)


def test_the_histogram_counts_in_bins_and_keeps_the_maximum():
    hist = Histogram()
    for us in (5, 15, 15, 25, 1000):
        hist.add(us * 1000)
    assert hist.count == 5 and hist.max_ns == 1_000_000
    assert hist.percentile(50) == pytest.approx(0.02)      # the bin of 15 us: [10, 20) us
    assert hist.summary('x')['x_ms_max'] == 1.0


# -- the control cycle (flma_ros.loop.cycle, records, hardware, setup) ------------------------

def _settings(**values):
    from flma_ros.params import node_defaults
    return node_defaults('control_node').with_values(values)


def _cycle(settings, capacity=8192, clock=None):
    """Return (cycle, records, hardware) built from control_node settings, as the child does."""
    from flma_ros.loop.cycle import ControlCycle
    from flma_ros.loop.hardware import SimulatedHardware
    from flma_ros.loop.records import Records
    from flma_ros.loop.setup import control_setup
    setup = control_setup(settings)
    plant = setup.plant
    hardware = SimulatedHardware(plant.engine, plant.period, plant.initial_position,
                                 plant.initial_velocity)
    if clock is not None:                     # each read takes 0.2 ms of the fake clock
        read = hardware.read

        def slow_read():
            clock.now += 200_000
            return read()
        hardware.read = slow_read
    records = Records(capacity, len(plant.joint_names))
    return ControlCycle(hardware, setup.law, records, int(round(plant.period * 1e9))), records


def _taken(records):
    """Return every record of the ring as arrays: stamp, q, qd, effort, command, y, y_dot."""
    out, rows = records.record(), []
    while records.take(out):
        rows.append((out.stamp, out.position.copy(), out.velocity.copy(), out.effort.copy(),
                     out.command.copy(), out.reference.copy(), out.reference_velocity.copy()))
    return [np.array(column) for column in zip(*rows)]


def _assert_is_the_offline_run(records, offline, n):
    stamps, q, qd, effort, command, y, y_dot = _taken(records)
    assert stamps.tolist() == [k * 1_000_000 for k in range(n)]
    np.testing.assert_allclose(q, offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qd, offline.qd, rtol=0, atol=1e-9)
    # effort: the torque applied over the period that ended at the stamp (0 before the first)
    np.testing.assert_allclose(effort[0], 0.0)
    np.testing.assert_allclose(effort[1:], offline.tau[:-1], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(command[:-1], offline.tau[:-1], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(y, offline.reference_position, atol=0)
    np.testing.assert_allclose(y_dot, offline.reference_velocity, atol=0)


def test_the_cycle_in_lockstep_is_the_offline_simulation():
    from helpers import offline_fig2
    cycle, records = _cycle(_settings(duration=0.5))
    cycle.run_lockstep()
    assert cycle.counters.finished and cycle.counters.cycles == 501 and not cycle.problem
    _assert_is_the_offline_run(records, offline_fig2(0.5), 501)


def test_the_cycle_in_realtime_is_the_offline_simulation_however_late_it_runs():
    from helpers import offline_fig2
    clock = FakeClock()
    cycle, records = _cycle(_settings(duration=0.5), clock=clock)
    late = {100: 600_000, 200: 3_000_000}      # cycle 100 wakes 0.6 ms late, 200 3 ms (a slip)
    sleep = clock.sleep

    def late_sleep(seconds):
        sleep(seconds)
        clock.now += late.get(cycle.k, 0)
    cycle.run_realtime(clock, late_sleep)
    _assert_is_the_offline_run(records, offline_fig2(0.5), 501)
    counters = cycle.counters
    # each cycle takes 0.2 ms: 0.6 + 0.2 ends within its period, 3 + 0.2 does not
    assert counters.over_budget == 1 and counters.slips == 1
    assert counters.slipped_ns == 3_000_000
    assert cycle.cycle_time.count == 501 and cycle.cycle_time.percentile(50) == 0.21
    assert cycle.lateness.max_ns == 3_000_000


def test_the_cycle_on_mujoco_is_the_offline_simulation_on_mujoco():
    from flma_ros.loop.setup import control_setup
    from flma_ros.sim.simulate import simulate
    settings = _settings(duration=0.3, engine='mujoco')
    cycle, records = _cycle(settings)
    cycle.run_lockstep()
    other = control_setup(settings)            # a second engine of its own for simulate
    offline = simulate(other.control.controller, other.control.reference,
                       other.plant.initial_position, other.plant.initial_velocity, 0.3, 1e-3,
                       plant=other.plant.engine)
    _assert_is_the_offline_run(records, offline, 301)


def test_a_switched_law_acts_from_the_next_cycle_on():
    from flma_ros.loop.setup import control_setup
    from helpers import pinocchio_arm, pinocchio_fl_torque
    settings = _settings(duration=0.2)
    cycle, records = _cycle(settings)
    for _ in range(50):
        cycle.step()
    changed = control_setup(settings.with_values({'controller.eps': 0.05}))
    cycle.switch(changed.law)
    cycle.run_lockstep()
    stamps, q, qd, _, command, _, _ = _taken(records)
    arm = pinocchio_arm()
    gains = [(1 - math.exp(-50.0 * 1e-3 / eps)) / 1e-3 for eps in (0.01, 0.05)]
    for k in range(len(stamps)):
        expected = pinocchio_fl_torque(arm, q[k], qd[k], math.pi / 6, gain=gains[k >= 50])
        np.testing.assert_allclose(command[k], expected, rtol=1e-9, atol=1e-6)


def test_a_switched_plant_goes_on_from_the_state_it_reached():
    from flma_ros.arm.flma import ArmModel
    from flma_ros.control import ConstantReference, FeedbackLinearization
    from flma_ros.loop.setup import control_setup
    from flma_ros.sim.simulate import initial_state, simulate
    settings = _settings(duration=0.2)
    cycle, records = _cycle(settings)
    for _ in range(50):
        cycle.step()
    changed = control_setup(settings.with_values({'substeps': 3, 'uncertainty': 0.2}))
    cycle.switch(changed.law, lambda: cycle.hardware.use_engine(changed.plant.engine))
    cycle.run_lockstep()
    q = _taken(records)[1]
    # offline: 50 periods as before (cycles 0-49 wrote them), then from state 50 on the
    # heavier plant, 3 RK4 steps a period
    model = ArmModel.paper()
    controller = FeedbackLinearization(model, 0.01, 50.0, 'exact', period=1e-3)
    reference = ConstantReference(math.pi / 6, n_joints=4)
    first = simulate(controller, reference, *initial_state(n_joints=model.n_joints), 0.05, 1e-3)
    rest = simulate(controller, reference, first.q[-1], first.qd[-1], 0.15, 1e-3,
                    plant=model.scaled(0.2), substeps=3)
    np.testing.assert_allclose(q, np.concatenate([first.q, rest.q[1:]]), rtol=0, atol=1e-9)


def test_a_diverging_run_stops_before_the_unphysical_state_and_says_why():
    # the plant's masses 10 % of the controller's model: torques ten times too large, clipped
    # at 1e5 N m (scaling the virtual input instead, or clipping at the FLMA URDF's 5e4 N m,
    # keeps this arm bounded)
    cycle, records = _cycle(_settings(**{'duration': 1.0, 'uncertainty': -0.9,
                                         'controller.saturation': 'clip',
                                         'effort_limit': [1e5]}))
    cycle.run_lockstep()
    counters = cycle.counters
    assert counters.diverged and not counters.finished
    assert cycle.problem.startswith('the integration diverged at t = ')
    assert 'beyond max_speed 1000' in cycle.problem or 'non-finite' in cycle.problem
    stamps, q, qd = _taken(records)[:3]
    assert 1 < len(stamps) == counters.cycles < 20
    assert np.abs(qd).max() <= 1000.0 and np.isfinite(q).all()


def test_a_non_finite_torque_is_never_written():
    from flma_ros.loop.cycle import ControlCycle, CycleLaw
    from flma_ros.loop.records import Records

    class Hardware:
        joint_names = ('a',)
        written = []

        def read(self):
            return np.zeros(1), np.zeros(1), np.zeros(1)

        def write(self, tau):
            self.written.append(tau)

    class Nan:
        def torque(self, t, q, qd, reference):
            return np.full(1, np.nan if t > 0.0015 else 1.0)

    class Zero:
        def sample(self, t):
            return type('R', (), {'position': np.zeros(1), 'velocity': np.zeros(1)})

    hardware = Hardware()
    cycle = ControlCycle(hardware, CycleLaw(Nan(), Zero(), None, None, 1e3, 1e3),
                         Records(4, 1), 1_000_000)
    cycle.run_lockstep()
    assert cycle.counters.diverged and 'non-finite torque at t = 0.002 s' in cycle.problem
    assert [t.tolist() for t in hardware.written] == [[1.0], [1.0]]


def test_a_reader_that_falls_behind_loses_the_oldest_records_counted_exactly():
    from flma_ros.loop.records import Records
    records = Records(8, 2)
    for k in range(20):                         # the writer never waits for the reader
        records.put(k, *([np.full(2, float(k))] * 6))
    out, taken = records.record(), []
    while records.take(out):
        taken.append(out.stamp)
        assert out.position.tolist() == [out.stamp] * 2 == out.reference_velocity.tolist()
    # slot 20 % 8 is the one the writer overwrites next: the reader keeps clear of it
    assert taken == list(range(13, 20)) and records.dropped == 13
    assert len(taken) + records.dropped == records.written == 20


def test_a_record_overwritten_while_it_is_copied_is_dropped_not_torn():
    from flma_ros.loop.records import Record, Records
    records = Records(4, 1)
    for k in range(3):
        records.put(k, *([np.full(1, float(k))] * 6))

    class Interrupted(Record):
        """A copy during which the writer laps the ring once."""

        lapped = False

        def __getattribute__(self, name):
            if name == 'velocity' and not Record.__getattribute__(self, 'lapped'):
                self.lapped = True
                for k in range(3, 7):
                    records.put(k, *([np.full(1, float(k))] * 6))
            return Record.__getattribute__(self, name)

    out = Interrupted(1)
    assert records.take(out)
    # record 0 was torn (its velocity copied after record 4 took its slot): dropped; then the
    # oldest record clear of the writer's next slot, 4
    assert out.stamp == 4 and out.position.tolist() == out.velocity.tolist() == [4.0]
    assert records.dropped == 4 and records.taken == 5


def test_lockstep_waits_for_room_and_loses_nothing():
    import threading
    from flma_ros.loop.records import Records
    records = Records(4, 1)
    got = []

    def reader():
        out = records.record()
        while len(got) < 50:
            if records.take(out):
                got.append(out.stamp)
            else:
                time.sleep(0.001)
    thread = threading.Thread(target=reader)
    thread.start()
    for k in range(50):
        records.wait_for_room()
        records.put(k, *([np.zeros(1)] * 6))
    thread.join(10)
    assert got == list(range(50)) and records.dropped == 0


def test_the_monitor_gate_holds_resumes_and_gives_up_as_the_lockstep_plant():
    from flma_ros.loop.cycle import MonitorGate
    clock = FakeClock()
    now = [100.0]
    progress = []                               # (at time, stamp) the monitor reports

    def sleep(seconds):
        now[0] += seconds
        while progress and progress[0][0] <= now[0]:
            gate.progress(progress.pop(0)[1])
    gate = MonitorGate(500, 5.0, 1_000_000, clock=lambda: now[0], sleep=sleep)
    gate.hold(10_000 * 1_000_000)               # nothing reported yet: no hold
    assert gate.waits == 0
    gate.progress(0)
    gate.hold(500 * 1_000_000)                  # 500 ahead: goes on
    assert gate.waits == 0
    # 501 ahead: held until the monitor is within 250, which it reports after 1 s
    progress[:] = [(now[0] + 0.5, 200 * 1_000_000), (now[0] + 1.0, 251 * 1_000_000)]
    start = now[0]
    gate.hold(501 * 1_000_000)
    assert gate.waits == 1 and now[0] - start == pytest.approx(1.0, abs=0.002)
    # a monitor that reports nothing more: given up after 5 s, counted, not waited for again
    start = now[0]
    gate.hold(2000 * 1_000_000)
    assert gate.abandoned == 1 and now[0] - start == pytest.approx(5.0, abs=0.002)
    gate.hold(3000 * 1_000_000)
    assert gate.waits == 2 and clock.now == 1_000_000_000


def test_the_monitor_gate_gives_up_at_once_on_a_monitor_silent_and_behind():
    # on a loaded machine the plant can take longer than the patience to get a lead ahead
    # of a monitor that died: it is then given up (counted) at once, not silently passed
    from flma_ros.loop.cycle import MonitorGate
    now = [100.0]

    def sleep(seconds):
        now[0] += seconds
    gate = MonitorGate(500, 5.0, 1_000_000, clock=lambda: now[0], sleep=sleep)
    gate.progress(0)
    now[0] += 5.5                               # silent for longer than the patience
    gate.hold(400 * 1_000_000)                  # within the lead: nothing to wait for
    assert (gate.waits, gate.abandoned) == (0, 0)
    start = now[0]
    gate.hold(501 * 1_000_000)                  # more than the lead behind, and silent
    assert (gate.waits, gate.abandoned) == (0, 1) and now[0] == start
    gate.hold(2000 * 1_000_000)                 # not waited for again
    assert (gate.waits, gate.abandoned) == (0, 1)
