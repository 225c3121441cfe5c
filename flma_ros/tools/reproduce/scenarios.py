"""
The scenarios: the configuration they start from, their runs and their metrics.

Every scenario of Figs. 2-6 and 11-14 (10 s, x(0) of eq. 160) runs continuous (the law
evaluated inside the integrator) and sampled (zero-order hold at the configured rate);
also the proposed controller on plants with scaled masses and inertias (theta_un). Owns
the scenario table (``SCENARIOS``), the integrator settings and ``Setup``.
"""

import math

from flma_ros import metrics
from flma_ros.arm.flma import ArmModel
from flma_ros.control import make_controller, make_reference
from flma_ros.params import flatten, node_settings
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.simulate import initial_state, simulate, simulate_continuous
from flma_ros.theory.theorem1 import attractor_radius, flma_theorem
from flma_ros.tools.reproduce.jobs import Jobs
import numpy as np

DURATION = 10.0
#: name -> (controller method, eps or None, disturbed)
SCENARIOS = {
    'fig2': ('feedback_linearization', 0.01, False),
    'fig2_disturbed': ('feedback_linearization', 0.01, True),
    'fig3': ('feedback_linearization', 1.0, False),
    'fig3_disturbed': ('feedback_linearization', 1.0, True),
    'fuzzy': ('fuzzy', None, False),
    'fuzzy_disturbed': ('fuzzy', None, True),
    'fuzzy_paper': ('fuzzy', None, False),
    'fuzzy_paper_disturbed': ('fuzzy', None, True),
    'lqr': ('lqr', None, False),
    'pd': ('pd', None, False),
    'sliding_mode': ('sliding_mode', None, False),
    'sliding_mode_disturbed': ('sliding_mode', None, True),
}
#: Settings a scenario forces over the parameter file's ``controller`` block.
SCENARIO_SETTINGS = {
    'fuzzy': {'fuzzy': {'gravity_compensation': True}},
    'fuzzy_disturbed': {'fuzzy': {'gravity_compensation': True}},
    'fuzzy_paper': {'fuzzy': {'gravity_compensation': False}},          # Section 5 as printed
    'fuzzy_paper_disturbed': {'fuzzy': {'gravity_compensation': False}},
}
#: Plant masses and inertias as multiples of the controller's (theta_un).
MASS_FACTORS = (0.8, 1.2)
#: The continuous-time runs: LSODA switches between Adams (non-stiff: fuzzy, LQR, PD) and BDF
#: (stiff: the sigma loop at eps = 0.01 has the time constant eps / alpha = 0.2 ms); the tests
#: check it against the closed-form solution of the nominal loop and against Radau IIA.
CONTINUOUS = {'method': 'LSODA', 'rtol': 1e-10, 'atol': 1e-12, 'output_period': 1e-4}
#: (the chattering measures and their resolution live in ``flma_ros.metrics``)
CHATTER_RESOLUTION = metrics.CHATTER_RESOLUTION
#: A sign-function law has no classical continuous-time solution (solve_ivp stalls on the
#: switching surface): its "continuous" run is zero-order hold at this period instead.
QUASI_CONTINUOUS_PERIOD = 1e-4


class Setup:
    """The configuration every scenario starts from (config/flma.yaml, then ``params_file``)."""

    def __init__(self, params_file=None):
        files = [params_file] if params_file else []
        plant = node_settings('plant', *files)
        controller = node_settings('controller', *files)
        self.model = ArmModel(controller.arm)
        self.controller = controller.controller
        self.period = 1.0 / controller.loop.rate
        self.substeps = plant.plant.substeps
        self.q0, self.qd0 = initial_state(plant.plant.initial_position,
                                          plant.plant.initial_velocity,
                                          n_joints=self.model.n_joints)
        self.reference = make_reference(self.controller.reference, self.model.n_joints)
        self.k_gain = self.controller.k_gain
        self.alpha = float(min(self.controller.alpha))

    def controller_for(self, method, eps=None, continuous=False, overrides=None):
        """
        Return the controller of a scenario.

        ``continuous``: the feedback linearization with the printed gain alpha / eps
        and no sampling period (the continuous-time law of eq. 163). ``overrides``:
        nested settings over the ``controller`` group, ``{'fuzzy': {...}}``.
        """
        changes = {'controller.method': method}
        changes.update({f'controller.{name}': value
                        for name, value in flatten(overrides or {}).items()})
        if eps is not None:
            changes['controller.eps'] = eps
        if continuous and method == 'feedback_linearization':
            changes['controller.discretization'] = 'continuous'
        settings = self.controller.with_values(changes)
        if continuous and method == 'feedback_linearization':
            return make_controller(settings, self.model, None)
        return make_controller(settings, self.model, self.period)


# -- metrics --------------------------------------------------------------------------------

def chattering(result) -> dict:
    """Return the chattering measures of a torque record (``metrics.chattering``), t >= 1 s."""
    return metrics.chattering(result.t, result.tau)


def scenario_metrics(result, eps_for_radius: float, disturbed: bool, setup: Setup) -> dict:
    """Return the per-scenario numbers of the JSON document for one run."""
    t = result.t
    y = result.reference_position
    e = metrics.output_error(result.q, result.qd, y)
    eta = metrics.position_error(result.q, y)
    norm = metrics.error_norm(e, eta)
    radius, source = attractor_radius(eps_for_radius, setup.alpha, setup.k_gain,
                                      Disturbance.paper() if disturbed else None)
    theorem = flma_theorem(eps_for_radius, setup.alpha, setup.k_gain)
    settling = metrics.settling_time(t, e)
    return {
        'output_error_final': float(np.max(np.abs(e[-1]))),
        'output_error_peak_after_1s': metrics.peak_after(t, e, 1.0),
        'output_error_peak_after_5s': metrics.peak_after(t, e, 5.0),
        'eta_peak_after_5s': metrics.peak_after(t, eta, 5.0),
        'eta_final': float(np.max(np.abs(eta[-1]))),
        'settling_time': float(np.max(settling)) if np.all(np.isfinite(settling)) else None,
        'torque_total_variation': metrics.total_variation(result.tau),
        'torque_peak': float(np.max(np.abs(result.tau))),
        'inside_attractor_fraction_after_5s': metrics.inside_fraction(t, norm, radius, 5.0),
        'attractor_radius': radius,
        'attractor_radius_source': source,
        # eq. (A.26): the ball's radius times sqrt(Dmax / Dmin)
        'attractor_radius_A26': radius * math.sqrt(theorem.delta_max / theorem.delta_min),
        'ultimate_bound_after_5s': metrics.ultimate_bound(t, norm, 5.0),
        'eta_rate_fit': _finite_min(metrics.fitted_rate(t, eta)),
        'norm_rate_fit': _finite_min(metrics.fitted_rate(t, norm[:, None])),
        'chattering': chattering(result),
        'diverged': bool(result.diverged),
        'samples': int(t.size),
    }


def _finite_min(values):
    values = np.asarray(values)[np.isfinite(values)]
    return float(values.min()) if values.size else None


# -- scenarios ------------------------------------------------------------------------------

def run_block(setup: Setup, method: str, eps, disturbed: bool, continuous: bool,
              overrides=None, plant=None):
    """Simulate one scenario either continuous (``continuous``) or sampled; return the result."""
    controller = setup.controller_for(method, eps, continuous, overrides)
    disturbance = Disturbance.paper() if disturbed else None
    plant = plant if plant is not None else setup.model
    if continuous and method == 'sliding_mode':
        return simulate(controller, setup.reference, setup.q0, setup.qd0, DURATION,
                        QUASI_CONTINUOUS_PERIOD, plant=plant, disturbance=disturbance)
    if continuous:
        return simulate_continuous(controller, setup.reference, setup.q0, setup.qd0, DURATION,
                                   plant=plant, disturbance=disturbance, **CONTINUOUS)
    return simulate(controller, setup.reference, setup.q0, setup.qd0, DURATION, setup.period,
                    plant=plant, substeps=setup.substeps, disturbance=disturbance)


def _integrator(method: str, continuous: bool, setup: Setup) -> str:
    if continuous and method == 'sliding_mode':
        return f'zero-order hold at {QUASI_CONTINUOUS_PERIOD * 1e3:g} ms, RK4 (quasi-continuous)'
    if continuous:
        return (f"solve_ivp {CONTINUOUS['method']}, rtol {CONTINUOUS['rtol']:g}, "
                f"atol {CONTINUOUS['atol']:g}")
    return (f'zero-order hold at {setup.period * 1e3:g} ms, RK4 with {setup.substeps} '
            'substep(s) per period')


#: relative cost of a job (largest first keeps the workers busy to the end)
COST = {'continuous': 6.0, 'sliding_mode_continuous': 30.0, 'fuzzy_continuous': 12.0,
        'sampled': 3.0}


def scenario_jobs(setup: Setup, jobs, names):
    """Queue the continuous and sampled runs of the scenarios ``names`` on ``jobs``."""
    for name in names:
        method, eps, disturbed = SCENARIOS[name]
        overrides = SCENARIO_SETTINGS.get(name)
        jobs.add((name, 'continuous'), run_block, setup, method, eps, disturbed, True,
                 overrides, cost=COST.get(f'{method}_continuous', COST['continuous']))
        if method == 'feedback_linearization' and not overrides:
            jobs.flma((name, 'sampled'), eps, disturbed)
        else:
            jobs.add((name, 'sampled'), run_block, setup, method, eps, disturbed, False,
                     overrides, cost=COST['sampled'])


def scenario_summaries(setup: Setup, names, runs: dict) -> dict:
    """Return {name: ({'continuous': result, 'sampled': result}, summary)} from the runs."""
    out = {}
    for name in names:
        method, eps, disturbed = SCENARIOS[name]
        results = {block: runs[name, block] for block in ('continuous', 'sampled')}
        blocks = {}
        for block, result in results.items():
            blocks[block] = scenario_metrics(result, eps if eps is not None else 0.01, disturbed,
                                             setup)
            blocks[block]['integrator'] = _integrator(method, block == 'continuous', setup)
        summary = {'controller': method, 'eps': eps, 'disturbance': disturbed,
                   'settings': results['sampled'].settings['controller']}
        summary.update(blocks['sampled'])
        summary.update(blocks)
        out[name] = (results, summary)
    return out


def run_scenarios(setup: Setup, names=None, executor=None):
    """
    Simulate every scenario (or those named) continuous and sampled.

    Returns {name: ({'continuous': result, 'sampled': result}, summary)}; the
    summary keeps the sampled numbers at its top level (the document's
    earlier layout) and both blocks under ``continuous`` and ``sampled``.
    ``executor``: where the runs go (``jobs.Jobs``); this process by default.
    """
    names = list(names or SCENARIOS)
    jobs = Jobs(setup, DURATION)
    scenario_jobs(setup, jobs, names)
    return scenario_summaries(setup, names, jobs.run(executor))


def model_error(plant: ArmModel, model: ArmModel, result) -> np.ndarray:
    """Return theta_un(t) = q''_plant - q''_model under the recorded torque, (K, 4)."""
    return plant.forward_dynamics(result.q, result.qd, result.tau) \
        - model.forward_dynamics(result.q, result.qd, result.tau)


def uncertainty_plant(setup: Setup, factor: float) -> ArmModel:
    """Return the plant with masses and inertias ``factor`` times the model's (theta_un)."""
    return ArmModel(setup.model.params.scaled(factor - 1.0))


def uncertainty_jobs(setup: Setup, jobs, factors=MASS_FACTORS):
    """Queue the proposed controller's runs on the plants with scaled masses and inertias."""
    for factor in factors:
        plant = uncertainty_plant(setup, factor)
        for disturbed in (False, True):
            jobs.add(('uncertainty', factor, disturbed, 'continuous'), run_block, setup,
                     'feedback_linearization', 0.01, disturbed, True, None, plant,
                     cost=COST['continuous'])
            jobs.flma(('uncertainty', factor, disturbed, 'sampled'), 0.01, disturbed, factor)


def uncertainty_summaries(setup: Setup, factors, runs: dict) -> dict:
    """Return {factor: (plant, {case: (results, blocks)})} from the runs."""
    out = {}
    for factor in factors:
        plant = uncertainty_plant(setup, factor)
        entry = {}
        for disturbed in (False, True):
            results, blocks = {}, {}
            for block in ('continuous', 'sampled'):
                result = runs['uncertainty', factor, disturbed, block]
                results[block] = result
                blocks[block] = scenario_metrics(result, 0.01, disturbed, setup)
                theta_un = model_error(plant, setup.model, result)
                blocks[block]['theta_un_sup'] = float(np.max(np.linalg.norm(theta_un, axis=1)))
                blocks[block]['integrator'] = _integrator('feedback_linearization',
                                                          block == 'continuous', setup)
            entry['disturbed' if disturbed else 'nominal'] = (results, blocks)
        out[f'{factor:g}'] = (plant, entry)
    return out


def run_uncertainty(setup: Setup, factors=MASS_FACTORS, executor=None):
    """Run the proposed controller (eps = 0.01) on plants with scaled masses and inertias."""
    jobs = Jobs(setup, DURATION)
    uncertainty_jobs(setup, jobs, factors)
    return uncertainty_summaries(setup, factors, jobs.run(executor))
