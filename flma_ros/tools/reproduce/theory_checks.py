"""
The paper's theory against the runs: Theorem 1, its bounds, sampled data, Example 2.

Theorem 1 from its formulas for a k(eps), the bounds of its proof against the measured
errors, the rate of eq. (260) against the measured one, the Monte Carlo runs over a box
of initial states, where the printed gain is stable under zero-order hold, and Example 2
(Fig. 15) with its eps family.
"""

import math
import time

from flma_ros import metrics
from flma_ros.control.sampling import max_stable_loop_gain, stability_margin
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.simulate import simulate, simulate_continuous
from flma_ros.theory import example2
from flma_ros.theory.theorem1 import (ACCELERATION_CHANNELS, appendix_bounds, BoundConstants,
                                      channel_matrix, flma_lyapunov, flma_theorem,
                                      flma_theorem_channels, K_GAIN_EQ_203, K_GAIN_SECTION_4,
                                      PAPER_SECTION_4)
from flma_ros.tools.reproduce.jobs import Jobs, MC_PART, monte_carlo_part
from flma_ros.tools.reproduce.scenarios import (CONTINUOUS, DURATION, model_error, SCENARIOS,
                                                Setup)
from flma_ros.tools.sweep.study import box_states as sweep_box_states
import numpy as np

#: Monte Carlo box of initial states (uniform).
BOX = {'theta': (-math.pi, math.pi), 'theta_dot': (-5.0, 5.0)}
#: Example 2's eps family (eq. 248 with alpha_1 = alpha_2 = 52; eps = 1 is eq. 266).
EXAMPLE2_EPS = (1.0, 0.1, 0.01)


# -- Theorem 1 and the bounds of its proof -----------------------------------------------------

def theorem_block(setup: Setup, k_gain: float) -> dict:
    """Return Theorem 1 for eps = 0.01 (with and without disturbance) and eps = 1, one k."""
    return {
        'k_gain': k_gain,
        'paper_disturbance': flma_theorem(0.01, setup.alpha, k_gain,
                                          Disturbance.paper()).as_dict(),
        'no_disturbance': flma_theorem(0.01, setup.alpha, k_gain).as_dict(),
        'eps_1_no_disturbance': flma_theorem(1.0, setup.alpha, k_gain).as_dict(),
        'eps_1_paper_disturbance': flma_theorem(1.0, setup.alpha, k_gain,
                                                Disturbance.paper()).as_dict(),
    }


def bounds_check(result, eps: float, setup: Setup, disturbed: bool, theta_un=None) -> dict:
    """
    Compare the measured errors of one run with the bounds of Theorem 1's proof.

    The channels are those of the disturbance (eqs. 111-112) and, with
    ``theta_un`` (K, 4), the acceleration rows of a model error; sup ||theta||
    and int ||theta||^2 are taken along the run. The constants are the
    formulas' when the conditions hold, else Section 4's printed T = 2, T2 = 1
    (for eps = 0.01; for another eps nothing is printed and no bound is given).
    Returns the largest ratio measured / bound over t > 0 of each bound.
    """
    t = result.t
    y = result.reference_position
    e = metrics.output_error(result.q, result.qd, y)
    eta = metrics.position_error(result.q, y)
    channels, theta = [], np.zeros((t.size, 0))
    if disturbed:
        d = Disturbance.paper()
        channels += list(d.channels)
        theta = np.column_stack([theta] + [d.amplitude * np.sin(d.frequency * t + d.phase)]
                                * len(d.channels))
    if theta_un is not None:
        channels += list(ACCELERATION_CHANNELS)
        theta = np.column_stack([theta, theta_un])
    theta_sq = np.sum(np.square(theta), axis=1)
    bound = float(np.sqrt(theta_sq.max())) if theta.shape[1] else 0.0
    q_star = channel_matrix(channels) if channels else np.zeros((8, 1))
    theorem = flma_theorem_channels(q_star, bound, eps, setup.alpha, setup.k_gain)
    if theorem.conditions_met:
        constants = BoundConstants.from_theorem(theorem)
    elif eps == PAPER_SECTION_4['eps']:
        constants = BoundConstants.printed(theorem)
    else:
        return {'conditions_met': False, 'constants': None,
                'note': 'conditions fail and the paper prints no constants for this eps'}
    j = flma_lyapunov(e, eta, constants.k, setup.alpha)
    norm_sq = np.square(metrics.error_norm(e, eta))
    noise = np.concatenate([[0.0], np.cumsum(0.5 * (theta_sq[1:] + theta_sq[:-1])
                                             * np.diff(t))])
    rhs = appendix_bounds(constants, t - t[0], float(j[0]), float(norm_sq[0]), noise)
    integral = np.concatenate([np.zeros((1, 4)), np.cumsum(
        0.5 * (np.square(e[1:]) + np.square(e[:-1])) * np.diff(t)[:, None], axis=0)])
    later = t > t[0]
    measured = {'lyapunov_216': j, 'lyapunov_A19': j,
                'pointwise_A20': np.max(np.abs(e), axis=1),
                'integral_A5': np.max(integral, axis=1), 'norm_A26': norm_sq}
    ratios = {name: float(np.max(measured[name][later] / rhs[name][later])) for name in rhs}
    return {'conditions_met': theorem.conditions_met, 'constants': constants.as_dict(),
            'theta_sup': bound, 'max_ratio': ratios,
            'holds': {name: ratio <= 1.0 for name, ratio in ratios.items()}}


def all_bounds(setup: Setup, scenarios: dict, uncertainty: dict) -> dict:
    """Return ``bounds_check`` for every feedback-linearization run, continuous and sampled."""
    out = {}
    for name, (results, _) in scenarios.items():
        method, eps, disturbed = SCENARIOS[name]
        if method != 'feedback_linearization':
            continue
        out[name] = {block: bounds_check(results[block], eps, setup, disturbed)
                     for block in ('continuous', 'sampled')}
    for factor, (plant, entry) in uncertainty.items():
        for case, (results, _) in entry.items():
            out[f'uncertainty_{factor}_{case}'] = {
                block: bounds_check(results[block], 0.01, setup, case == 'disturbed',
                                    model_error(plant, setup.model, results[block]))
                for block in ('continuous', 'sampled')}
    return out


def convergence(doc: dict) -> dict:
    """Compare the rate of eq. (260) with the measured rate of the error norm."""
    out = {}
    for name, eps in (('fig2', 0.01), ('fig3', 1.0)):
        s = doc['scenarios'][name]
        entry = {'eps': eps, 'measured_norm_rate': {
            block: s[block]['norm_rate_fit'] for block in ('continuous', 'sampled')}}
        for key, k_gain in (('paper_k', K_GAIN_EQ_203), ('section4_k', K_GAIN_SECTION_4)):
            th = flma_theorem(eps, doc['alpha'], k_gain)
            # eq. (260) is the rate of J (A.18); the error norm's is half of it (A.21, A.26)
            entry[key] = {'k_gain': k_gain, 'rate_260': th.rate, 'norm_rate': 0.5 * th.rate,
                          'delta_max': th.delta_max, 'delta_min': th.delta_min}
        out[name] = entry
    return out


# -- Monte Carlo, sampled data, Example 2 --------------------------------------------------------

def box_states(n: int, seed: int):
    """Return n uniform states of the Monte Carlo box; the first m of n are a draw of m."""
    return sweep_box_states(n, seed, BOX['theta'], BOX['theta_dot'], 4)


def monte_carlo_jobs(setup: Setup, jobs, method: str, n: int, seed: int):
    """Queue the sampled Monte Carlo runs of ``method`` in batches of ``MC_PART`` states."""
    q0, qd0 = box_states(n, seed)
    for start in range(0, n, MC_PART):
        part = slice(start, min(n, start + MC_PART))
        jobs.add(('monte_carlo', method, start), monte_carlo_part, setup, method, q0[part],
                 qd0[part], DURATION, cost=20.0 * (part.stop - part.start) / 1000)


def monte_carlo_summary(method: str, n: int, seed: int, runs: dict, tolerance: float = 1e-3):
    """Return the Monte Carlo entry of the JSON document from its batches."""
    parts = [runs['monte_carlo', method, start] for start in range(0, n, MC_PART)]
    e, eta, diverged = (np.concatenate([p[i] for p in parts]) for i in range(3))
    e = np.where(diverged, np.inf, e)
    converged = (e < tolerance) & (eta < 10.0 * tolerance) & ~diverged
    return {'controller': method, 'n': n, 'seed': seed, 'tolerance': tolerance,
            'box': {key: list(value) for key, value in BOX.items()},
            'criterion': f'at 10 s max abs(sigma - y) < {tolerance:g} and max abs(theta - y) '
                         f'< {10 * tolerance:g}',
            'loop': 'sampled', 'converged_fraction': float(np.mean(converged)),
            'diverged': int(np.sum(diverged)),
            'worst_output_error_final': float(np.max(e)) if np.all(np.isfinite(e)) else None,
            'worst_eta_final': float(np.max(eta)),
            'wall_time_s': float(sum(p[3] for p in parts))}


def monte_carlo(setup: Setup, method: str, n: int, seed: int, tolerance: float = 1e-3,
                executor=None):
    """Simulate n initial states of the box theta in [-pi, pi], theta' in [-5, 5] in batches."""
    jobs = Jobs(setup, DURATION)
    monte_carlo_jobs(setup, jobs, method, n, seed)
    return monte_carlo_summary(method, n, seed, jobs.run(executor), tolerance)


def continuous_states(setup: Setup, q0, qd0):
    """Run states through the continuous-time loop; return [(e, eta, ok)] at 10 s."""
    controller = setup.controller_for('feedback_linearization', 0.01, continuous=True)
    out = []
    for q, qd in zip(q0, qd0):
        result = simulate_continuous(controller, setup.reference, q, qd, DURATION,
                                     plant=setup.model, **dict(CONTINUOUS, output_period=0.01))
        y = result.reference_position[-1]
        e = float(np.abs(metrics.output_error(result.q[-1], result.qd[-1], y)).max())
        eta = float(np.abs(metrics.position_error(result.q[-1], y)).max())
        out.append((e, eta, not result.diverged and result.t[-1] >= DURATION - 1e-9))
    return out


def monte_carlo_continuous_jobs(setup: Setup, jobs, n: int, seed: int, per_job: int = 5):
    """Queue the first n states of the Monte Carlo box in continuous time, a few per job."""
    q0, qd0 = box_states(max(n, 1), seed)
    for start in range(0, n, per_job):
        part = slice(start, min(n, start + per_job))
        jobs.add(('monte_carlo_continuous', start), _timed, continuous_states, setup, q0[part],
                 qd0[part], cost=1.0 * (part.stop - part.start))


def _timed(fn, *args):
    started = time.perf_counter()
    return fn(*args), time.perf_counter() - started


def monte_carlo_continuous_summary(n: int, seed: int, runs: dict, tolerance: float = 1e-3):
    """Return the continuous Monte Carlo entry of the JSON document."""
    parts = [runs['monte_carlo_continuous', start] for start in range(0, n, 5)]
    states = [state for part, _ in parts for state in part]
    converged = sum(ok and e < tolerance and eta < 10.0 * tolerance for e, eta, ok in states)
    return {'controller': 'feedback_linearization', 'n': n, 'seed': seed,
            'tolerance': tolerance, 'loop': 'continuous', 'states': 'the first n of the box draws',
            'converged_fraction': converged / n if n else None,
            'diverged': sum(not ok for _, _, ok in states),
            'worst_output_error_final': max([e for e, _, _ in states], default=0.0),
            'worst_eta_final': max([eta for _, eta, _ in states], default=0.0),
            'wall_time_s': float(sum(t for _, t in parts))}


def monte_carlo_continuous(setup: Setup, n: int, seed: int, tolerance: float = 1e-3,
                           executor=None):
    """Run the first n states of the Monte Carlo box through the continuous-time loop."""
    jobs = Jobs(setup, DURATION)
    monte_carlo_continuous_jobs(setup, jobs, n, seed)
    return monte_carlo_continuous_summary(n, seed, jobs.run(executor), tolerance)


def sampled_data_check(setup: Setup) -> dict:
    """State where the printed continuous gain is stable under zero-order hold, and show it."""
    from flma_ros.control.feedback_linearization import FeedbackLinearization
    eps, alpha = 0.01, setup.alpha

    def run(period, duration=0.05):
        naive = FeedbackLinearization(setup.model, eps, alpha, 'continuous')
        result = simulate(naive, setup.reference, setup.q0, setup.qd0, duration, period,
                          plant=setup.model)
        e = np.abs(metrics.output_error(result.q, result.qd,
                                        result.reference_position)).max(axis=1)
        grows = np.nonzero(e > 100.0 * e[0])[0]
        return result, e, (float(result.t[grows[0]]) if grows.size else None)

    result, _, grows = run(setup.period)
    limit = max_stable_loop_gain(0) * eps / alpha                     # T < 2 eps / alpha
    probes = {}
    for factor in (0.9, 1.1):
        _, e, probe_grows = run(factor * limit, 0.2)
        probes[f'{factor:g}'] = {'period': factor * limit, 'error_final': float(e[-1]),
                                 'error_x100_after_s': probe_grows}
    exact = stability_margin(alpha, eps, setup.period, 0, 'exact')
    return {
        'period': setup.period,
        'continuous': stability_margin(alpha, eps, setup.period)._asdict(),
        'exact': exact._asdict(),
        'continuous_diverged': bool(result.diverged),
        'continuous_error_x100_after_s': grows,
        'max_stable_period': limit,
        'max_stable_period_one_delay': max_stable_loop_gain(1) * eps / alpha,
        'probes_at_limit': probes,
        'exact_gain_over_printed': exact.gain / (alpha / eps),
    }


def example2_family_run(eps: float):
    """Return Example 2's run for one eps of eq. (248)'s family (20 s)."""
    gains = (52.0 / eps**2, 52.0 / eps)                          # eq. (248), d = 2
    return example2.simulate(2.0 * DURATION, gains=gains, samples=20001)


def example2_jobs(jobs):
    """Queue Example 2's runs: eq. (266) and the eps family."""
    jobs.add(('example2', None), example2.simulate, DURATION, cost=2.0)
    for eps in EXAMPLE2_EPS:
        jobs.add(('example2', eps), example2_family_run, eps, cost=25.0 * 0.01 / eps)


def example2_summary(runs: dict) -> tuple:
    """Return Example 2's numbers (eq. 266, x(0) = 0), its run and its eps family (eq. 248)."""
    ex2 = runs['example2', None]
    family, family_runs = [], {}
    for eps in EXAMPLE2_EPS:
        run = runs['example2', eps]
        family_runs[eps] = run
        family.append({'eps': eps, 'gains': [52.0 / eps**2, 52.0 / eps],
                       'amplitude_after_10s': metrics.peak_after(
                           run.t, run.tracking_error[:, None], DURATION)})
    doc = {
        'tracking_error_final': float(abs(ex2.tracking_error[-1])),
        'tracking_error_peak_after_5s': metrics.peak_after(ex2.t, ex2.tracking_error[:, None],
                                                           5.0),
        'initial_state': [0.0, 0.0], 'gains': list(example2.GAINS_EQ_266),
        'noise_amplitude': 0.1, 'eps_family': family,
    }
    return doc, ex2, family_runs


def example2_results(executor=None) -> tuple:
    """Return Example 2's numbers (eq. 266, x(0) = 0), its run and its eps family (eq. 248)."""
    jobs = Jobs(None, DURATION)
    example2_jobs(jobs)
    return example2_summary(jobs.run(executor))
