"""
The loop a referee asks about: delay, sensor noise, an equal effort limit, best tuning.

Every controller of the report (the proposed law at eps = 0.01 and 1, both fuzzy
controllers, LQR, PD, sliding mode) runs on the model plant at the configured rate
(zero-order hold, the batch simulator of ``flma_ros.sim.batch``) in the cases of
``CASES``: the ideal loop, one period of delay, velocity noise on what the controller
sees, and the same torque limit for every controller. The delay stability boundary of
the proposed law is found per eps both from ``control.sampling`` (theory) and by
running the arm with every delay of a range (measured). Each controller's gain (the
proposed law's eps, one gain per baseline) is swept over the documented range ``TUNING``
under the equal limit and its best run reported.
Owns results.json's ``robustness`` entry.
"""

import math

from flma_ros import metrics
from flma_ros.control.sampling import sigma_loop_delay_limit, stability_margin
from flma_ros.sim.batch import BatchRuns, simulate_batch
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.loop_effects import LoopEffects, run_keys
import numpy as np

#: name -> (method, eps, settings over the controller group)
CONTROLLERS = {
    'proposed_eps0.01': ('feedback_linearization', 0.01, None),
    'proposed_eps1': ('feedback_linearization', 1.0, None),
    'fuzzy_paper': ('fuzzy', None, {'fuzzy': {'gravity_compensation': False}}),
    'fuzzy': ('fuzzy', None, {'fuzzy': {'gravity_compensation': True}}),
    'lqr': ('lqr', None, None),
    'pd': ('pd', None, None),
    'sliding_mode': ('sliding_mode', None, None),
}
#: The equal torque limit of every controller [N m] (the MuJoCo plant's cap, issue 12).
EFFORT_LIMIT = 100.0
#: Velocity noise the controller sees [rad/s] (standard deviation, per period and joint).
VELOCITY_NOISE = 1e-3
#: case -> (delay [periods], velocity noise [rad/s], effort limit [N m] or inf, amplitude of
#: the paper's sin t on x1, x3: 0 none)
CASES = {
    'ideal': (0, 0.0, math.inf, 0.0),
    'delay_1': (1, 0.0, math.inf, 0.0),
    'velocity_noise': (0, VELOCITY_NOISE, math.inf, 0.0),
    'effort_limit': (0, 0.0, EFFORT_LIMIT, 0.0),
    'effort_limit_sin_t': (0, 0.0, EFFORT_LIMIT, 1.0),
}
#: the cases of a tuning run (the equal limit, without and with sin t)
TUNING_CASES = ('effort_limit', 'effort_limit_sin_t')
#: Seed of the sensor noise streams (loop_effects: counter-based, the same in any batch).
NOISE_SEED = 2026
#: eps of the delay stability boundary.
BOUNDARY_EPS = (0.01, 0.03, 0.1, 0.3, 1.0)
#: Duration of a boundary run [s]; a run is unstable when max abs(sigma - y) over its last
#: third exceeds GROWTH times that over its middle third (and 1e-9: above rounding), or it
#: diverges.
BOUNDARY_DURATION = 3.0
GROWTH = 1.5
#: Gains swept under the equal limit: (setting, values, what it means). The proposed law's
#: only gain is alpha / eps (eq. 161), so its sweep is over eps at the configured alpha.
TUNING = {
    'proposed_eps0.01': ('eps', (1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0),
                         "u_v = y' - (alpha / eps)(sigma - y), alpha = 50: alpha / eps is the "
                         "law's one gain"),
    'lqr': ('lqr.position_weight', tuple(10.0 ** k for k in range(11)),
            'Q = diag(w I, 10 I), R = I'),
    'pd': ('pd.kp', (25.0, 100.0, 400.0, 1600.0, 6400.0, 25600.0),
           'kp, with kd = 2 sqrt(kp) (a double pole at -sqrt(kp))'),
    'sliding_mode': ('sliding_mode.gain', (1.0, 2.0, 5.0, 10.0, 20.0, 50.0),
                     "u_v = y' - g sign(sigma - y)"),
    'fuzzy_paper': ('fuzzy.torque_scale', (30.0, 100.0, 300.0, 1000.0, 3000.0, 1e4, 3e4),
                    'the output scale u [N m] of Section 5 (no g(q))'),
}


def _batch(setup, controller, cases, duration: float):
    """Simulate ``controller`` once per case (delay, noise, limit, sin t); return the results."""
    n = len(cases)
    delay, noise, limit, amplitude = (np.array([c[i] for c in cases]) for i in range(4))
    runs = BatchRuns(np.tile(setup.q0, (n, 1)), np.tile(setup.qd0, (n, 1)),
                     LoopEffects(run_keys(NOISE_SEED, range(n)), setup.model.n_joints,
                                 delay=delay.astype(int), velocity_noise=noise),
                     effort_limit=limit, disturbance_amplitude=amplitude)
    result = simulate_batch(controller, setup.reference, setup.model, runs, duration,
                            setup.period, setup.substeps, Disturbance.paper(),
                            metrics=('diverged',), record=True)
    return [result.run(i) for i in range(n)]


def run_summary(result) -> dict:
    """Return a run's tracking, torque and chattering numbers (worst joint)."""
    t, y = result.t, result.reference_position
    e = metrics.output_error(result.q, result.qd, y)
    eta = metrics.position_error(result.q, y)
    ch = metrics.chattering(t, result.tau)
    return {'output_error_peak_after_5s': metrics.peak_after(t, e, 5.0),
            'eta_peak_after_5s': metrics.peak_after(t, eta, 5.0),
            'eta_final': float(np.max(np.abs(eta[-1]))),
            'torque_peak': float(np.max(np.abs(result.tau))),
            'hf_rms': ch['hf_rms'], 'reversals_per_s': ch['reversals_per_s'],
            'diverged': bool(result.diverged)}


def controller_cases(setup, name: str, duration: float) -> dict:
    """Return {case: run summary} of one controller in every case of ``CASES``."""
    method, eps, overrides = CONTROLLERS[name]
    controller = setup.controller_for(method, eps, overrides=overrides)
    results = _batch(setup, controller, list(CASES.values()), duration)
    return {case: run_summary(r) for case, r in zip(CASES, results)}


def _growing(result) -> bool:
    """Return whether abs(sigma - y) grows from the middle to the last third of the run."""
    if result.diverged:
        return True
    e = np.max(np.abs(metrics.output_error(result.q, result.qd, result.reference_position)),
               axis=1)
    third = e.size // 3
    middle, last = float(e[third:2 * third].max()), float(e[2 * third:].max())
    return last > 1e-9 and last > GROWTH * middle


def delay_boundary(setup, eps: float) -> dict:
    """
    Return the largest stable delay of the proposed law at ``eps``: theory and measured.

    Theory: ``sigma_loop_delay_limit`` (e[k+1] = e[k] - K T e[k-d], exact gain). Measured:
    the arm run with every delay 0 .. 2 (theory + 2); the largest d such that every delay
    up to d is stable.
    """
    theory = sigma_loop_delay_limit(setup.alpha, eps, setup.period, 'exact')
    top = 2 * ((theory or 0) + 2)
    controller = setup.controller_for('feedback_linearization', eps)
    delays = list(range(top + 1))
    results = _batch(setup, controller, [(d, 0.0, math.inf, 0.0) for d in delays],
                     BOUNDARY_DURATION)
    unstable = [d for d, r in zip(delays, results) if _growing(r)]
    measured = (unstable[0] - 1) if unstable else None
    radius = {f'{d}': stability_margin(setup.alpha, eps, setup.period, d, 'exact')
              .spectral_radius for d in sorted({max(theory or 0, 0), (theory or 0) + 1})}
    return {'eps': eps, 'theory': theory, 'measured': measured, 'tried': [0, top],
            'unstable_delays': unstable, 'spectral_radius': radius,
            'measured_note': None if unstable else f'stable for every delay up to {top}'}


def ringing(setup, eps: float = 0.01, delay: int = 1) -> dict:
    """Return the dominant root of the delayed sigma loop: radius and frequency [Hz]."""
    margin = stability_margin(setup.alpha, eps, setup.period, delay, 'exact')
    coefficients = np.zeros(delay + 2)
    coefficients[:2] = 1.0, -1.0
    coefficients[-1] += margin.loop_gain
    roots = np.roots(coefficients)
    root = roots[np.argmax(np.abs(roots))]
    return {'eps': eps, 'delay': delay, 'loop_gain': margin.loop_gain,
            'spectral_radius': float(abs(root)),
            'frequency_hz': float(abs(np.angle(root)) / (2.0 * math.pi * setup.period))}


def tuning_run(setup, name: str, value: float, duration: float) -> dict:
    """Return {case: run summary} of one gain under the equal limit (``TUNING_CASES``)."""
    method, eps, changes = CONTROLLERS[name]
    setting = TUNING[name][0]
    if setting == 'eps':
        eps = value
    else:
        group, key = setting.split('.')
        changes = {group: dict((changes or {}).get(group, {}))}
        changes[group][key] = value if key in ('position_weight',) else [value]
        if name == 'pd':
            changes[group]['kd'] = [2.0 * math.sqrt(value)]
    controller = setup.controller_for(method, eps, overrides=changes)
    results = _batch(setup, controller, [CASES[c] for c in TUNING_CASES], duration)
    return {case: run_summary(r) for case, r in zip(TUNING_CASES, results)}


def robustness_jobs(setup, jobs, duration: float):
    """Queue every run of the ``robustness`` entry."""
    for name in CONTROLLERS:
        jobs.add(('robustness', name), controller_cases, setup, name, duration, cost=8.0)
    for eps in BOUNDARY_EPS:
        jobs.add(('delay_boundary', eps), delay_boundary, setup, eps, cost=6.0)
    for name, (_, values, _) in TUNING.items():
        for value in values:
            jobs.add(('tuning', name, value), tuning_run, setup, name, value, duration,
                     cost=2.0)


def _best(runs: list) -> int:
    """
    Return the index of the best run of a sweep.

    The smallest max abs(theta - y) after 5 s under sin t, then without it, then the same
    for sigma - y; a run that diverged in either case comes last.
    """
    def score(r):
        d, n = r['effort_limit_sin_t'], r['effort_limit']
        return (d['diverged'] or n['diverged'], d['eta_peak_after_5s'], n['eta_peak_after_5s'],
                d['output_error_peak_after_5s'], n['output_error_peak_after_5s'])
    return min(range(len(runs)), key=lambda i: score(runs[i]))


def robustness_block(setup, runs: dict) -> dict:
    """Return results.json's ``robustness`` entry from the runs."""
    tuning = {}
    for name, (setting, values, meaning) in TUNING.items():
        sweep = [dict(runs['tuning', name, v], value=v) for v in values]
        tuning[name] = {'setting': setting, 'meaning': meaning, 'values': list(values),
                        'runs': sweep, 'best': sweep[_best(sweep)]}
    return {
        'period': setup.period, 'effort_limit': EFFORT_LIMIT, 'velocity_noise': VELOCITY_NOISE,
        'noise_seed': NOISE_SEED,
        'cases': {case: {'delay': d, 'velocity_noise': v, 'disturbance_amplitude': a,
                         'effort_limit': None if math.isinf(lim) else lim}
                  for case, (d, v, lim, a) in CASES.items()},
        'controllers': {name: runs['robustness', name] for name in CONTROLLERS},
        'ringing': ringing(setup),
        'delay_boundary': [runs['delay_boundary', eps] for eps in BOUNDARY_EPS],
        'tuning': tuning,
    }
