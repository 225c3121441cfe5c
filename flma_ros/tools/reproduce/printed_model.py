"""
The paper's printed model as the controller's model (issue 26, item 5): what the typos cost.

The proposed law (eq. 163) built on ``PrintedArmModel`` (eqs. 35-96 as printed) drives
the true arm (the derived ``ArmModel``) at the configured rate, beside the same law
built on the true model; then each typo alone (the others corrected) and each typo
corrected alone (the others as printed), so that each one's cost and the rescue each
correction brings are both measured. Also: on how much of the configuration space the
printed pitch block of D (eq. 37 with eqs. 38-42) is not positive definite, so that
Delta1 of eq. (64) crosses zero and the law's joint-1 terms D11 I11 = D11 / Delta1
(eqs. 65, 88, 100, 164) grow without bound and change sign. Owns results.json's
``printed_model`` entry.
"""

import math

from flma_ros import metrics
from flma_ros.arm.flma_printed import PrintedArmModel, TYPOS
from flma_ros.control.setup import make_controller
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.simulate import simulate
import numpy as np

#: eps and sin t of the runs with the whole printed model (and with the true one)
WHOLE_CASES = ((0.01, False), (0.01, True), (1.0, False), (1.0, True))
#: eps of the runs that take the typos one by one
TYPO_EPS = 0.01
#: Configurations drawn uniformly from [-pi, pi)^4 for the definiteness fraction, and the seed.
CONFIGURATIONS = 100_000
SEED = 2026
#: A run tracks when it does not diverge and max abs(sigma - y) after 5 s is below this [rad].
TRACKING = 1e-2
#: The equations of each typo (``flma_ros.arm.flma_printed.TYPOS``), as the report names them.
TYPO_EQUATIONS = {'D11': 'eq. (36)', 'D22': 'eq. (37)', 'C': 'eqs. (44)-(57)',
                  'I11': 'eq. (65)', 'Dg1': 'eq. (88)'}


def _number(value):
    """Return ``value`` as a float, None where it is not finite (a run that diverged)."""
    value = float(value)
    return value if math.isfinite(value) else None


def tracks(run: dict) -> bool:
    """Return whether a run of the entry tracks: no divergence, sigma below ``TRACKING``."""
    sigma = run['output_error_peak_after_5s']
    return not run['diverged'] and sigma is not None and sigma < TRACKING


def printed_run(setup, corrected, eps: float, disturbed: bool, duration: float) -> dict:
    """
    Return one run of the law on the printed model (``corrected`` typos replaced), true arm.

    ``corrected`` None: the law on the true model (the comparison run).
    """
    model = setup.model if corrected is None else PrintedArmModel(setup.model.params,
                                                                  corrected)
    settings = setup.controller.with_values({'controller.method': 'feedback_linearization',
                                             'controller.eps': eps})
    law = make_controller(settings, model, setup.period)
    result = simulate(law, setup.reference, setup.q0, setup.qd0, duration, setup.period,
                      plant=setup.model, substeps=setup.substeps,
                      disturbance=Disturbance.paper() if disturbed else None)
    t, y = result.t, result.reference_position
    sigma = metrics.output_error(result.q, result.qd, y)
    eta = metrics.position_error(result.q, y)
    # Delta1 (eq. 64) of the printed pitch block along the run, whichever model the law uses
    delta1 = PrintedArmModel(setup.model.params).delta1(result.q)
    singular = delta1 <= 0.0
    return {'corrected': None if corrected is None else sorted(corrected),
            'eps': eps, 'disturbance': disturbed,
            'output_error_peak_after_5s': _number(metrics.peak_after(t, sigma, 5.0)),
            'eta_peak_after_5s': _number(metrics.peak_after(t, eta, 5.0)),
            'torque_peak': _number(np.max(np.abs(result.tau))),
            'diverged': bool(result.diverged),
            'printed_delta1_nonpositive_fraction': float(np.mean(singular)),
            'printed_delta1_first_nonpositive_t': float(t[np.argmax(singular)])
            if singular.any() else None}


def definiteness(setup, n: int = CONFIGURATIONS, seed: int = SEED) -> dict:
    """Return how often the printed pitch block is not positive definite (uniform q)."""
    q = np.random.default_rng(seed).uniform(-np.pi, np.pi, (n, 4))
    printed = PrintedArmModel(setup.model.params)
    eig = np.linalg.eigvalsh(printed.inertia(q)[:, 1:, 1:])
    return {'configurations': n, 'seed': seed,
            'pitch_not_positive_definite_fraction': float(np.mean(eig[:, 0] <= 0.0)),
            'delta1_nonpositive_fraction': float(np.mean(printed.delta1(q) <= 0.0)),
            'smallest_eigenvalue': float(eig[:, 0].min())}


def _cases():
    """Yield (key, corrected, eps, disturbed) of every run."""
    for eps, disturbed in WHOLE_CASES:
        yield ('true', eps, disturbed), None, eps, disturbed
        yield ('printed', eps, disturbed), (), eps, disturbed
    for typo in TYPOS:
        for disturbed in (False, True):
            others = tuple(t for t in TYPOS if t != typo)
            yield ('only', typo, disturbed), others, TYPO_EPS, disturbed
            yield ('corrected', typo, disturbed), (typo,), TYPO_EPS, disturbed


def printed_jobs(setup, jobs, duration: float):
    """Queue every run of the ``printed_model`` entry."""
    for key, corrected, eps, disturbed in _cases():
        jobs.add(('printed_model',) + key, printed_run, setup, corrected, eps, disturbed,
                 duration, cost=2.0)
    jobs.add(('printed_model', 'definiteness'), definiteness, setup, cost=1.0)


def printed_block(runs: dict) -> dict:
    """Return results.json's ``printed_model`` entry from the runs."""
    def case(disturbed):
        return 'disturbed' if disturbed else 'nominal'
    whole = {}
    for eps, disturbed in WHOLE_CASES:
        entry = whole.setdefault(f'{eps:g}', {})
        entry[case(disturbed)] = {model: runs['printed_model', model, eps, disturbed]
                                  for model in ('true', 'printed')}
    typos = {typo: {kind: {case(d): runs['printed_model', kind, typo, d]
                           for d in (False, True)} for kind in ('only', 'corrected')}
             for typo in TYPOS}
    rescue = [typo for typo in TYPOS if all(map(tracks, typos[typo]['corrected'].values()))]
    return {'whole': whole, 'typo_eps': TYPO_EPS, 'typos': typos, 'tracking': TRACKING,
            'rescued_by_correcting': rescue,
            'definiteness': runs['printed_model', 'definiteness']}
