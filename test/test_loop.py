"""The loop's timing: ticks on an absolute schedule that slip, never catch up."""

from flma_ros.loop.timing import Histogram, Ticker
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
