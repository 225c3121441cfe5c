"""
What Theorem 1 guarantees, apart from what the runs show: its bounds over eps and k.

The noise terms of the bounds (A.20 pointwise, A.5 integral, eq. 262 radius) over eps
with k = k_gain sqrt(eps) (eq. 203); the ceiling on the rate product T T2 over a grid
of eps and k (T = gamma_min(H) <= H11 = 16 alpha_x, T2 <= omega_1); the bounds of the
proof as functions of time for the committed runs (``bound_curves``); and the runs of
Definition 2's ISS property (i): the ultimate error against the disturbance's size; and
theta_un entering through the paper's own channel q_j* (eq. 139).
Owns results.json's ``guarantees`` entry.
"""

import math

from flma_ros import metrics
from flma_ros.sim.batch import BatchRuns, simulate_batch
from flma_ros.sim.batch_model import PerRunGains
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.loop_effects import LoopEffects, run_keys
from flma_ros.theory.theorem1 import (channel_matrix, flma_theorem, flma_theorem_channels,
                                      LyapunovConstants)
import numpy as np

#: eps of the noise-term table (Section 4's k = 20000 sqrt(eps) throughout).
NOISE_EPS = (1.0, 0.1, 0.01, 1e-3, 1e-4, 1e-5, 1e-6)
#: the grid of the rate ceiling: eps and k_gain (k = k_gain sqrt(eps)).
RATE_EPS = tuple(float(10.0 ** p) for p in np.arange(-6.0, 0.5, 0.5))
RATE_K_GAIN = (20.0, 200.0, 2000.0, 20000.0, 2e5, 2e6)
#: disturbance amplitudes of the ISS runs (the paper's sin t scaled) and their duration [s]
ISS_AMPLITUDES = (0.0, 0.1, 0.3, 1.0, 3.0)
ISS_DURATION = 10.0
#: times at which the bounds are tabulated as functions of time [s]
BOUND_TIMES = (1e-4, 1e-3, 1e-2, 0.1, 1.0, 5.0, 10.0)


def noise_terms(alpha: float, k_gain: float, outputs: int = 4) -> list:
    """
    Return, per eps of ``NOISE_EPS``, the noise terms of Theorem 1's bounds under sin t.

    T, T2 and Dmax are the formulas' without disturbance (the most the theorem can give:
    a disturbance only lowers H11), T1 = (m + 1) / 22 sup ||theta||^2 that of the paper's
    sin t (eq. 255); k = k_gain sqrt(eps), gamma = P = 1 / (2 alpha). A.20's noise term
    sqrt(2 Dmax T1 / (k gamma T T2)), A.5's factor (m + 1) / (22 T T2) of
    int ||theta||^2, and eq. (262)'s radius sqrt(T1 / (T T2)); with sin t itself the
    conditions fail (H11, reported) and none of them is a guarantee.
    """
    out = []
    for eps in NOISE_EPS:
        free = flma_theorem(eps, alpha, k_gain)
        disturbed = flma_theorem(eps, alpha, k_gain, Disturbance.paper())
        tt2 = free.T * free.T2
        t1 = disturbed.T1
        out.append({
            'eps': eps, 'k': free.k, 'gamma': free.gamma_min, 'T': free.T, 'T2': free.T2,
            'delta_max': free.delta_max, 'T1': t1,
            'pointwise_A20': math.sqrt(2.0 * free.delta_max * t1
                                       / (free.k * free.gamma_min * tt2)),
            'integral_A5_factor': (outputs + 1) / (22.0 * tt2),
            'radius_262': math.sqrt(t1 / tt2),
            'H11_disturbed': disturbed.H11, 'conditions_met_disturbed':
                disturbed.conditions_met})
    return out


def rate_ceiling(alpha: float) -> dict:
    """
    Return the largest T T2 and rate (260) over the grid of eps and k, without disturbance.

    T = 2 alpha_s = lambda_min(H) <= H11 = 16 alpha_x - ... <= 16 alpha_x, and
    T2 = min(omega_1, k gamma / 2) <= omega_1, so T T2 <= 16 alpha_x omega_1 = 2 for
    every eps and k: Step 5's "the larger T T2, the faster" has no room.
    """
    c = LyapunovConstants()
    grid = [flma_theorem(eps, alpha, k_gain) for eps in RATE_EPS for k_gain in RATE_K_GAIN]
    best = max(grid, key=lambda th: th.T * th.T2)
    fastest = max(grid, key=lambda th: th.rate)
    return {'H11': 16.0 * c.alpha_x, 'omega1': c.omega1,
            'ceiling': 16.0 * c.alpha_x * c.omega1,
            'eps': list(RATE_EPS), 'k_gain': list(RATE_K_GAIN),
            'max_TT2': best.T * best.T2, 'max_TT2_at': {'eps': best.eps, 'k': best.k},
            'max_rate_260': fastest.rate,
            'max_rate_at': {'eps': fastest.eps, 'k': fastest.k}}


def bound_curves(run, check: dict, setup) -> dict:
    """
    Return the measured errors and the bounds of Theorem 1's proof at ``BOUND_TIMES``.

    ``check``: ``theory_checks.bounds_check`` of the run (its constants); the curves are
    the pointwise bound (A.20-21) on max abs(sigma_i - y_i) and the norm bound (A.26)
    on ||[e; eta]|| (both in their own units: rad for the output errors, the norm's
    square root), each next to the measured value; the supremum of the first ratio as
    t -> 0+ (the initial error against the bound's first term) is reported beside them.
    """
    from flma_ros.theory.theorem1 import appendix_bounds, BoundConstants, flma_lyapunov
    if not check.get('constants'):
        return {'note': check.get('note')}
    c = BoundConstants(**check['constants'])
    t, y = run.t - run.t[0], run.reference_position
    e, eta = metrics.output_error(run.q, run.qd, y), metrics.position_error(run.q, y)
    j = flma_lyapunov(e, eta, c.k, setup.alpha)
    norm = metrics.error_norm(e, eta)
    rhs = appendix_bounds(c, t, float(j[0]), float(norm[0] ** 2))
    index = sorted({int(np.searchsorted(t, x)) for x in BOUND_TIMES if x <= t[-1]})
    point = np.max(np.abs(e), axis=1)
    return {'t': [float(t[i]) for i in index],
            'pointwise_measured': [float(point[i]) for i in index],
            'pointwise_bound': [float(rhs['pointwise_A20'][i]) for i in index],
            'norm_measured': [float(norm[i]) for i in index],
            'norm_bound': [float(math.sqrt(rhs['norm_A26'][i])) for i in index],
            'pointwise_ratio_t0': float(point[0] / rhs['pointwise_A20'][0])}


def iss_runs(setup) -> dict:
    """
    Return the ultimate bound of ||[e; eta]|| after 5 s against the amplitude of sin t.

    Definition 2 (i), eq. (185): ISS asks the ultimate error to be bounded by a class-K
    function of sup ||theta||; measured at eps = 0.01 on the 1 kHz loop from x(0) of
    eq. (160). For eta' = -eta + e + a sin t with e -> 0 the closed form is a / sqrt(2)
    per disturbed joint, a for the norm of the two.
    """
    amplitudes = np.array(ISS_AMPLITUDES)
    n = amplitudes.size
    controller = setup.controller_for('feedback_linearization', 0.01)
    runs = BatchRuns(np.tile(setup.q0, (n, 1)), np.tile(setup.qd0, (n, 1)),
                     LoopEffects(run_keys(0, range(n)), setup.model.n_joints),
                     disturbance_amplitude=amplitudes)
    result = simulate_batch(controller, setup.reference, setup.model, runs, ISS_DURATION,
                            setup.period, setup.substeps, Disturbance.paper(),
                            metrics=('diverged',), record=True)
    out = []
    for i, a in enumerate(amplitudes):
        r = result.run(i)
        y = r.reference_position
        norm = metrics.error_norm(metrics.output_error(r.q, r.qd, y),
                                  metrics.position_error(r.q, y))
        out.append({'amplitude': float(a), 'diverged': bool(r.diverged),
                    'ultimate_bound_after_5s': metrics.ultimate_bound(r.t, norm, 5.0)})
    return {'eps': 0.01, 'duration': ISS_DURATION, 'runs': out}


#: theta_un in the paper's own channel (eq. 139): a constant model error of this size
#: [rad/s] on the rows x1, x3 of q1*, q2* (the rows of eqs. 111-112), eps of the runs
CHANNEL_UNCERTAINTY = 0.2
CHANNEL_EPS = (0.01, 1.0)


def channel_uncertainty(setup) -> dict:
    """
    Return theta_un entering through q1*, q2* (eq. 139): the theorem and the 1 kHz runs.

    The paper lets theta_un share the noise channels; with a constant theta_un = d on x1,
    x3, e' = -K e + d and eta' = -eta + e + d settle at e = d / K and eta = d + e. The
    theorem's H11 = 16 alpha_x - (121/22) omega3^2 ||phi_eta||^2 / omega1 does not depend
    on the size of theta_un, only on its channel: -20 here for any d, 2 on the
    acceleration rows where the package's scaled masses enter.
    """
    d = CHANNEL_UNCERTAINTY
    channel = Disturbance(d, 0.0, 0.5 * math.pi, (0, 2), setup.model.n_joints)   # constant
    theorem = {f'{size:g}': flma_theorem_channels(channel_matrix((0, 2)), size * math.sqrt(2.0),
                                                  0.01, setup.alpha, setup.k_gain).H11
               for size in (1e-6, d, 10.0)}
    n = len(CHANNEL_EPS)
    laws = [setup.controller_for('feedback_linearization', eps) for eps in CHANNEL_EPS]
    runs = BatchRuns(np.tile(setup.q0, (n, 1)), np.tile(setup.qd0, (n, 1)),
                     LoopEffects(run_keys(0, range(n)), setup.model.n_joints),
                     disturbance_amplitude=np.full(n, d))
    result = simulate_batch(PerRunGains.from_controllers(laws), setup.reference, setup.model,
                            runs, ISS_DURATION, setup.period, setup.substeps, channel,
                            metrics=('diverged',), record=True)
    out = []
    for i, (eps, law) in enumerate(zip(CHANNEL_EPS, laws)):
        r = result.run(i)
        y = r.reference_position
        e = metrics.output_error(r.q, r.qd, y)
        eta = metrics.position_error(r.q, y)
        out.append({'eps': eps, 'gain': float(law.describe()['gain'][0]),
                    'diverged': bool(r.diverged),
                    'sigma_final': float(np.abs(e[-1]).max()),
                    'eta_final': float(np.abs(eta[-1]).max()),
                    'theta_un_sup': d * math.sqrt(2.0)})
    return {'theta_un': d, 'channels': [0, 2], 'H11_by_size': theorem,
            'H11_acceleration_rows': flma_theorem_channels(
                channel_matrix((1, 3, 5, 7)), d, 0.01, setup.alpha, setup.k_gain).H11,
            'runs': out}
