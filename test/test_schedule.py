"""The plant's schedule of commands (flma_ros.loop.schedule) and the command label, without DDS."""

from flma_ros.loop.schedule import (BRAKE, COMMAND, CommandSchedule, LagWindow, NONE,
                                    PeriodCounts)
from flma_ros.ros.messages import command_array, command_label, command_message
import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension


def _tau(value):
    return np.full(4, float(value))


def test_a_command_meant_for_a_period_acts_in_it_and_stands_in_for_the_next_ones():
    schedule = CommandSchedule()
    assert schedule.add(_tau(1), answers=0, acts=2, first=0) == ''
    assert schedule.add(_tau(2), answers=1, acts=3, first=1) == ''
    assert schedule.choose(0).action == NONE                  # nothing meant for 0 or before
    assert schedule.choose(1).action == NONE
    for period, value in ((2, 1), (3, 2)):
        choice = schedule.choose(period)
        assert choice.action == COMMAND and choice.residual == 0
        assert choice.entry.tau[0] == value and choice.entry.acts == period
    # nothing meant for 4, 5: the newest earlier one, with its residual delay
    assert schedule.choose(4, limit=2)[::2] == (COMMAND, 1)
    assert schedule.choose(5, limit=2)[::2] == (COMMAND, 2)
    # beyond the limit it is refused: the plant brakes
    choice = schedule.choose(6, limit=2)
    assert choice.action == BRAKE and choice.residual == 3 and choice.entry.tau[0] == 2
    # without a limit, nothing is refused on age
    assert schedule.choose(7).action == COMMAND


def test_without_acts_a_command_is_meant_for_its_states_period_and_without_answers_for_now():
    schedule = CommandSchedule()
    schedule.add(_tau(1), answers=0, acts=None, first=0)       # answers state 0: for period 0
    assert schedule.choose(0)[::2] == (COMMAND, 0)
    schedule.add(_tau(2), answers=None, acts=None, first=3)    # a ros2_control-style command
    assert schedule.choose(1)[::2] == (COMMAND, 1)              # still the first one
    assert schedule.choose(2)[::2] == (COMMAND, 2)
    choice = schedule.choose(3)
    assert choice.action == COMMAND and choice.residual == 0 and choice.entry.tau[0] == 2


def test_a_command_that_came_after_its_periods_deadline_acts_from_the_next_period_on():
    schedule = CommandSchedule()
    schedule.add(_tau(1), answers=0, acts=0, first=0)
    assert schedule.choose(0).residual == 0
    # the answer to state 1 arrives after period 1's deadline: period 1 runs on the old one
    schedule.add(_tau(2), answers=1, acts=1, first=2)
    assert not schedule.has_own(1)
    choice = schedule.choose(1)
    assert choice.entry.tau[0] == 1 and choice.residual == 1
    # period 2: the late answer to state 1 (one period late), unless state 2's came in time
    choice = schedule.choose(2)
    assert choice.entry.tau[0] == 2 and choice.residual == 1
    schedule.add(_tau(3), answers=2, acts=3, first=2)
    schedule.add(_tau(4), answers=3, acts=3, first=3)          # newest answered wins period 3
    choice = schedule.choose(3)
    assert choice.entry.tau[0] == 4 and choice.residual == 0


def test_stale_duplicate_and_far_commands_are_refused():
    schedule = CommandSchedule(lead=10)
    for acts in (5, 6, 7):                                       # one state, several periods
        assert schedule.add(_tau(acts), answers=5, acts=acts, first=5) == ''
    assert schedule.add(_tau(9), answers=5, acts=6, first=5) == 'stale'     # the same again
    assert schedule.add(_tau(9), answers=4, acts=8, first=5) == 'stale'     # an older state
    assert schedule.add(_tau(9), answers=6, acts=17, first=6) == 'too far'
    assert schedule.add(_tau(9), answers=6, acts=16, first=6) == ''
    assert len(schedule) == 4
    # a late command does not replace the one that came in time for its period
    assert schedule.add(_tau(9), answers=7, acts=7, first=8) == 'stale'
    for period in range(5):
        schedule.choose(period)
    assert [schedule.choose(p).entry.tau[0] for p in (5, 6, 7)] == [5, 6, 7]


def test_periods_are_chosen_in_order():
    schedule = CommandSchedule()
    schedule.choose(0)
    with pytest.raises(ValueError, match='out of order'):
        schedule.choose(2)


def test_the_schedule_stays_small_however_long_the_run():
    schedule = CommandSchedule()
    for k in range(5000):
        schedule.add(_tau(k), answers=k, acts=k + 3, first=k + 1)
        schedule.choose(k, limit=1)
        assert len(schedule) <= 5


def test_the_lag_window_keeps_one_window_and_the_largest_ever():
    window = LagWindow(100)
    assert window.percentile() is None
    for lag in [0] * 98 + [5, 7]:
        window.add(lag)
    assert window.percentile(99) == 5 and window.percentile(50) == 0 and window.largest == 7
    for _ in range(100):                           # the old lags leave the window
        window.add(1)
    assert window.percentile(99) == 1 and window.largest == 7


def test_period_counts_add_up():
    counts = PeriodCounts()
    for action, residual in ((COMMAND, 0), (COMMAND, 0), (COMMAND, 2), (BRAKE, 5), (BRAKE, None),
                             (NONE, None)):
        counts.count(action, residual)
    assert counts.residual_delays == {0: 2, 2: 1}
    assert (counts.braked, counts.too_old, counts.without_command, counts.periods) == (2, 1, 1, 6)


def test_the_label_names_the_state_and_a_later_period_only():
    assert command_label(5_000_000) == 'answers=5000000'
    assert command_label(5_000_000, 5_000_000) == 'answers=5000000'
    assert command_label(5_000_000, 7_000_000) == 'answers=5000000 acts=7000000'
    tau, answers, acts = command_array(command_message([1.0, 2.0, 3.0, 4.0], 5_000_000,
                                                       7_000_000), 4)
    assert tau.tolist() == [1.0, 2.0, 3.0, 4.0] and (answers, acts) == (5_000_000, 7_000_000)
    assert command_array(command_message([0.0] * 4, 3), 4)[1:] == (3, None)


@pytest.mark.parametrize('label, expected', [
    ('answers=12', (12, None)), ('answers=12 acts=15', (12, 15)), ('acts=15', (None, 15)),
    ('answers=abc acts=15', (None, 15)), ('answers=12 acts=x', (12, None)), ('', (None, None)),
    ('joint1,joint2', (None, None)), ('answers=12  acts=15 extra=1', (12, 15)),
])
def test_the_label_parser_takes_what_it_can_read(label, expected):
    msg = Float64MultiArray(data=[0.0] * 4)
    msg.layout.dim = [MultiArrayDimension(label=label, size=4, stride=4)]
    assert command_array(msg, 4)[1:] == expected
