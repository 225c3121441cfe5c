"""Prediction over the delay (flma_ros.control.prediction) and the delayed loop offline."""

import math

from flma_ros.arm.flma import ArmModel
from flma_ros.control import ConstantReference, FeedbackLinearization, SinusoidReference
from flma_ros.control.prediction import Horizon, Predictor
from flma_ros.control.sampling import sigma_loop_delay_limit
from flma_ros.loop.delayed import run_delayed_loop
from flma_ros.sim.model_engine import integrate_period
from flma_ros.sim.simulate import initial_state, simulate
import numpy as np
import pytest

MODEL = ArmModel.paper()
PERIOD = 1e-3


def _controller(eps):
    return FeedbackLinearization(MODEL, eps, 50.0, 'exact', period=PERIOD)


def _law(eps=0.01, reference=ConstantReference(math.pi / 6, n_joints=4)):
    controller = _controller(eps)

    def law(j, q, qd):
        t = j * PERIOD
        return controller.torque(t, q, qd, reference.sample(t))
    return law


# -- the loop offline ---------------------------------------------------------------------

@pytest.mark.parametrize('delay', [2, 5, 12])
def test_predicting_over_the_transport_delay_equals_the_delay_free_loop(delay):
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    reference = ConstantReference(math.pi / 6, n_joints=4)
    free = simulate(_controller(0.01), reference, q0, qd0, 1.0, PERIOD, delay=0)
    run = run_delayed_loop(_controller(0.01), reference, q0, qd0, 1.0, PERIOD, lags=delay,
                           horizon=delay, limit=1)
    assert not run.result.diverged
    # every period had the command meant for it, in time
    assert run.counts.residual_delays == {0: 1000} and run.counts.braked == 0
    np.testing.assert_allclose(run.result.q, free.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.result.qd, free.qd, rtol=0, atol=1e-9)


def test_a_sinusoid_is_predicted_at_the_reference_of_the_period_the_command_acts_in():
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    reference = SinusoidReference(0.5, 2.0, 0.0, 0.3, n_joints=4)
    free = simulate(_controller(0.01), reference, q0, qd0, 0.5, PERIOD, delay=0)
    run = run_delayed_loop(_controller(0.01), reference, q0, qd0, 0.5, PERIOD, lags=4,
                           horizon=4)
    np.testing.assert_allclose(run.result.q, free.q, rtol=0, atol=1e-9)


@pytest.mark.parametrize('delay', [2, 3, 8])
def test_the_same_delay_without_prediction_diverges_at_eps_0_01(delay):
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    reference = ConstantReference(math.pi / 6, n_joints=4)
    # the classic delayed loop, and the realtime loop without the plant's refusal
    assert simulate(_controller(0.01), reference, q0, qd0, 1.0, PERIOD, delay=delay).diverged
    run = run_delayed_loop(_controller(0.01), reference, q0, qd0, 1.0, PERIOD, lags=delay)
    assert run.result.diverged
    assert max(run.counts.residual_delays) == delay


def test_the_plants_refusal_brakes_instead_of_diverging():
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    reference = ConstantReference(math.pi / 6, n_joints=4)
    limit = sigma_loop_delay_limit(50.0, 0.01, PERIOD, 'exact')
    assert limit == 1
    run = run_delayed_loop(_controller(0.01), reference, q0, qd0, 0.5, PERIOD, lags=3,
                           limit=limit)
    assert not run.result.diverged
    # period 0 (the answer to state 0 starts the clock) and 1, 2: within 1... no: the answer
    # to state 0 stands in with residual 1, then 2 (refused); from period 3 on every
    # command is 3 periods old
    counts = run.counts
    assert counts.periods == 500 and max(counts.residual_delays) <= limit
    assert counts.too_old == counts.braked == 500 - sum(counts.residual_delays.values())
    assert counts.braked >= 490
    # braked, the arm holds where it was
    assert np.abs(run.result.qd[-1]).max() == 0.0


def test_an_inexact_model_is_corrected_by_the_innovation():
    # the plant's masses and inertias 20 % off the controller's: predicted over 10 periods,
    # the loop at eps = 1 settles as the delay-free loop does (a bounded offset)
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    reference = ConstantReference(math.pi / 6, n_joints=4)
    plant = MODEL.scaled(0.2)
    free = simulate(_controller(1.0), reference, q0, qd0, 8.0, PERIOD, plant=plant)
    run = run_delayed_loop(_controller(1.0), reference, q0, qd0, 8.0, PERIOD, lags=10,
                           horizon=10, limit=31, plant=plant)
    assert not run.result.diverged and run.counts.braked == 0
    sigma = run.result.output - run.result.reference_position
    free_sigma = free.output - free.reference_position
    offset = np.abs(free_sigma[-1]).max()
    assert offset > 1e-4                                     # the model error shows
    assert np.abs(sigma[-1]).max() < 2 * offset
    # without the correction (rebuilding from each state costs h steps a state) it would be
    # the same prediction: the corrected window stays close to it
    assert np.abs(sigma[-1000:]).max() < 2 * np.abs(free_sigma[-1000:]).max()


# -- the predictor ----------------------------------------------------------------------------

def test_the_first_state_is_answered_for_every_period_of_the_horizon():
    law = _law()
    predictor = Predictor(law, MODEL, PERIOD)
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    sent = predictor.answer(0, q0, qd0, 3)
    assert [period for period, _ in sent] == [0, 1, 2, 3]
    # each is the law at the state the model reaches under the commands before it
    q, qd = q0, qd0
    for j, (_, tau) in enumerate(sent):
        np.testing.assert_array_equal(tau, law(j, q, qd))
        q, qd = integrate_period(MODEL, j * PERIOD, q, qd, tau, PERIOD)
    assert predictor.model_steps == 3 and predictor.rebuilds == 1


def test_each_later_state_costs_one_model_step_and_answers_one_period():
    predictor = Predictor(_law(), MODEL, PERIOD)
    q, qd = initial_state(n_joints=MODEL.n_joints)
    predictor.answer(0, q, qd, 4)
    steps = predictor.model_steps
    for k in range(1, 50):
        q, qd = q + 1e-4, qd - 1e-4                 # any state: the innovation is corrected
        sent = predictor.answer(k, q, qd, 4)
        assert [period for period, _ in sent] == [k + 4]
    assert predictor.model_steps == steps + 49 and predictor.rebuilds == 1


def test_a_growing_horizon_answers_the_new_periods_and_a_shrinking_one_the_last():
    predictor = Predictor(_law(), MODEL, PERIOD)
    q, qd = initial_state(n_joints=MODEL.n_joints)
    predictor.answer(0, q, qd, 2)
    assert [p for p, _ in predictor.answer(1, q, qd, 5)] == [3, 4, 5, 6]
    assert predictor.rebuilds == 1 and predictor.horizon == 5
    assert [p for p, _ in predictor.answer(2, q, qd, 2)] == [4]
    assert [p for p, _ in predictor.answer(3, q, qd, 2)] == [5]
    assert predictor.horizon == 2


def test_lost_states_within_the_window_are_skipped_and_a_longer_gap_rebuilds():
    law = _law()
    every, skipping = Predictor(law, MODEL, PERIOD), Predictor(law, MODEL, PERIOD)
    q, qd = initial_state(n_joints=MODEL.n_joints)
    sent = dict(every.answer(0, q, qd, 4))
    skipping.answer(0, q, qd, 4)                               # window: periods 1-4
    for k in (1, 2, 3):                                        # states as predicted
        q_k, qd_k = every._q[0].copy(), every._qd[0].copy()
        sent.update(every.answer(k, q_k, qd_k, 4))
    steps = skipping.model_steps
    # states 1 and 2 lost: state 3 is in the window, and periods 5, 6 never had a command
    later = skipping.answer(3, q_k, qd_k, 4)
    assert [p for p, _ in later] == [5, 6, 7]
    assert skipping.rebuilds == 1 and skipping.model_steps == steps + 3
    for period, tau in later:                                 # as if they had come
        np.testing.assert_allclose(tau, sent[period], rtol=1e-12, atol=1e-9)
    assert [p for p, _ in skipping.answer(20, q, qd, 4)] == [20, 21, 22, 23, 24]   # beyond
    assert skipping.rebuilds == 2


def test_horizon_zero_is_the_law_itself():
    law = _law()
    predictor = Predictor(law, MODEL, PERIOD)
    q, qd = initial_state(n_joints=MODEL.n_joints)
    predictor.answer(0, q, qd, 2)
    predictor.answer(5, q, qd, 2)
    [(period, tau)] = predictor.answer(6, q, qd, 0)
    assert period == 6 and np.array_equal(tau, law(6, q, qd))
    assert predictor.horizon == 0 and predictor.answer(7, q, qd, 3)[0][0] == 7   # rebuilt


def test_a_model_plant_is_predicted_exactly():
    # the predicted states are the plant's own when every command acts where it was meant
    law = _law()
    predictor = Predictor(law, MODEL, PERIOD)
    q, qd = initial_state(n_joints=MODEL.n_joints)
    applied = dict(predictor.answer(0, q, qd, 3))
    for k in range(1, 200):
        q, qd = integrate_period(MODEL, (k - 1) * PERIOD, q, qd, applied.pop(k - 1), PERIOD)
        applied.update(predictor.answer(k, q, qd, 3))
        assert np.array_equal(predictor._q[0], integrate_period(
            MODEL, k * PERIOD, q, qd, applied[k], PERIOD)[0])


# -- the horizon ------------------------------------------------------------------------------

def test_the_auto_horizon_follows_the_reported_lag_with_a_margin_and_shrinks_slowly():
    horizon = Horizon('auto', 20, hold=1.0)
    assert horizon.update(None, 0.0) == 0             # before any report
    assert horizon.update(0, 0.2) == 0                # every command in time: none
    assert horizon.update(3, 0.4) == 4                # grows at once: lag + 1
    assert horizon.update(40, 0.6) == 20              # at most max_horizon
    assert horizon.update(2, 0.8) == 20               # lower: held ...
    assert horizon.update(2, 1.6) == 20
    assert horizon.update(2, 1.9) == 3                # ... for a second
    assert horizon.update(5, 2.0) == 6


@pytest.mark.parametrize('mode, expected', [('fixed', 7), ('none', 0)])
def test_fixed_and_no_horizons_ignore_the_lag(mode, expected):
    horizon = Horizon(mode, 7)
    assert [horizon.update(lag, t) for t, lag in enumerate((None, 0, 9, 3))] == [expected] * 4


def test_an_unknown_mode_is_named():
    with pytest.raises(ValueError, match="unknown prediction mode 'sometimes'"):
        Horizon('sometimes', 3)


def test_the_predictor_tells_which_of_its_commands_the_plant_applied():
    predictor = Predictor(_law(), MODEL, PERIOD)
    q, qd = initial_state(n_joints=MODEL.n_joints)
    sent = dict(predictor.answer(0, q, qd, 2))
    for k in range(1, 6):
        sent.update(predictor.answer(k, q, qd, 2))
    assert predictor.late_delay(5, sent[5]) is None            # in time: not late
    # the command for period 4 answered state 2: acting in 6 it is 4 periods after it
    assert predictor.late_delay(6, sent[4]) == 4
    assert predictor.late_delay(6, np.zeros(4)) is None        # a brake: none of them
    assert predictor.late_delay(3, sent[7]) is None            # meant for a later period


def test_a_late_command_raises_the_auto_horizon_at_once():
    horizon = Horizon('auto', 10)
    horizon.update(2, 0.0)
    assert horizon.value == 3
    assert horizon.raise_for(None) == 3 and horizon.raise_for(2) == 3   # in time: no change
    assert horizon.raise_for(3) == 4                  # one period late: the delay plus one
    assert horizon.raise_for(3) == 4                  # the same delay again: no more
    assert horizon.raise_for(9) == 10 and horizon.raise_for(30) == 10
    assert Horizon('fixed', 4).raise_for(8) == 4


@pytest.mark.parametrize('eps, limit', [(0.01, 1), (1.0, 31)])
def test_a_lag_that_steps_up_by_one_period_more_than_the_horizon_does_not_diverge(eps, limit):
    # the lag steps from 2 to 4 periods at t = 0.6 s: with the horizon of the lag report
    # alone (3), every command acts one period late until the next report, and the predicted
    # loop at eps = 0.01 diverges with a persistent residual delay of 1; the applied torques
    # raise the horizon at once
    q0, qd0 = initial_state(n_joints=MODEL.n_joints)
    lags = np.r_[np.full(600, 2), np.full(1000, 4)]
    reference = ConstantReference(math.pi / 6, n_joints=4)
    run = run_delayed_loop(_controller(eps), reference, q0, qd0, 1.5, PERIOD, lags=lags,
                           horizon=Horizon('auto', 50), limit=limit, report=200)
    assert not run.result.diverged
    assert run.counts.periods == 1500
    assert max(run.counts.residual_delays) <= limit
    # the lag report made it 3 (lag 2, plus one); the late commands 5 within a few periods
    assert run.horizons[599] == 3 and run.horizons[610:].min() == 5
    e = run.result.output - run.result.reference_position
    assert np.abs(e[-100:]).max() < 1e-3
