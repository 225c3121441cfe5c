"""
Run everything into the JSON document (results.json), with its provenance.

The provenance names the git commit the results are made from and whether the code
differed from it; ``build`` runs every scenario and check of the other modules.
"""

from flma_ros.theory.theorem1 import (ACCELERATION_CHANNELS, channel_matrix,
                                      flma_theorem_channels, K_GAIN_EQ_203, K_GAIN_SECTION_4)
from flma_ros.tools.provenance import git_state, versions
from flma_ros.tools.reproduce.guarantees import (bound_curves, channel_uncertainty, iss_runs,
                                                 noise_terms, rate_ceiling)
from flma_ros.tools.reproduce.jobs import Jobs
from flma_ros.tools.reproduce.printed_model import printed_block, printed_jobs
from flma_ros.tools.reproduce.robustness import robustness_block, robustness_jobs
from flma_ros.tools.reproduce.scenarios import (_integrator, DURATION, MASS_FACTORS,
                                                scenario_jobs, scenario_summaries, SCENARIOS,
                                                Setup, uncertainty_jobs, uncertainty_summaries)
from flma_ros.tools.reproduce.theory_checks import (
    all_bounds, convergence, example2_jobs, example2_summary, monte_carlo_continuous_jobs,
    monte_carlo_continuous_summary, monte_carlo_jobs, monte_carlo_summary, sampled_data_check,
    theorem_block)
from flma_ros.tools.reproduce.unknown_plants import (arm7_jobs, arm7_summary, mujoco_block,
                                                     mujoco_jobs, MUJOCO_PLANTS,
                                                     run_offset_term)


def provenance(n_monte_carlo: int, n_continuous: int, seed: int) -> dict:
    """Return the commit the results are made from, and whether the code differed from it."""
    commit, modified = git_state()
    return {'commit': commit, 'code_modified': modified,
            'monte_carlo': n_monte_carlo, 'monte_carlo_continuous': n_continuous, 'seed': seed,
            **versions()}


def _jobs(setup: Setup, n_monte_carlo: int, seed: int, n_continuous: int) -> Jobs:
    """Return every run of the document as one set of independent jobs."""
    jobs = Jobs(setup, DURATION)
    scenario_jobs(setup, jobs, list(SCENARIOS))
    uncertainty_jobs(setup, jobs)
    for method in ('feedback_linearization', 'lqr'):
        monte_carlo_jobs(setup, jobs, method, n_monte_carlo, seed)
    monte_carlo_continuous_jobs(setup, jobs, n_continuous, seed)
    example2_jobs(jobs)
    jobs.add('sampled_data', sampled_data_check, setup, cost=2.0)
    mujoco_jobs(setup, jobs)
    arm7_jobs(setup, jobs)
    robustness_jobs(setup, jobs, DURATION)
    jobs.add('iss', iss_runs, setup, cost=3.0)
    jobs.add('channel_uncertainty', channel_uncertainty, setup, cost=2.0)
    printed_jobs(setup, jobs, DURATION)
    return jobs


def build(setup: Setup, n_monte_carlo: int, seed: int, n_continuous: int = 20,
          executor=None):
    """Run everything (on ``executor``: ``sweep.cluster``; here by default); return the doc."""
    runs = _jobs(setup, n_monte_carlo, seed, n_continuous).run(executor)
    scenarios = scenario_summaries(setup, list(SCENARIOS), runs)
    uncertainty = uncertainty_summaries(setup, MASS_FACTORS, runs)
    ex2_doc, ex2, ex2_family = example2_summary(runs)
    paper_k = theorem_block(setup, K_GAIN_EQ_203)
    section4_k = theorem_block(setup, K_GAIN_SECTION_4)
    configured = theorem_block(setup, setup.k_gain)
    doc = {
        'period': setup.period,
        'k_gain': setup.k_gain,
        'alpha': setup.alpha,
        'provenance': provenance(n_monte_carlo, n_continuous, seed),
        'integrators': {'continuous': _integrator('feedback_linearization', True, setup),
                        'sliding_mode_continuous': _integrator('sliding_mode', True, setup),
                        'sampled': _integrator('feedback_linearization', False, setup)},
        'theorem': {
            'paper_disturbance': configured['paper_disturbance'],
            'no_disturbance': configured['no_disturbance'],
            'eps_1_no_disturbance': configured['eps_1_no_disturbance'],
            'paper_k': paper_k,
            'section4_k': section4_k,
            'acceleration_channels': flma_theorem_channels(
                channel_matrix(ACCELERATION_CHANNELS), 1.0, 0.01, setup.alpha,
                setup.k_gain).as_dict(),
        },
        'scenarios': {name: summary for name, (_, summary) in scenarios.items()},
        'uncertainty': {factor: {'mass_factor': float(factor),
                                 **{case: blocks for case, (_, blocks) in entry.items()}}
                        for factor, (_, entry) in uncertainty.items()},
        'bounds': all_bounds(setup, scenarios, uncertainty),
        'monte_carlo': monte_carlo_summary('feedback_linearization', n_monte_carlo, seed, runs),
        'monte_carlo_lqr': monte_carlo_summary('lqr', n_monte_carlo, seed, runs),
        'monte_carlo_continuous': monte_carlo_continuous_summary(n_continuous, seed, runs),
        'sampled_data': runs['sampled_data'],
        'example2': ex2_doc,
    }
    doc['uncertainty']['1'] = {'mass_factor': 1.0, 'nominal': {
        block: doc['scenarios']['fig2'][block] for block in ('continuous', 'sampled')},
        'disturbed': {block: doc['scenarios']['fig2_disturbed'][block]
                      for block in ('continuous', 'sampled')}}
    doc['convergence'] = convergence(doc)
    doc['robustness'] = robustness_block(setup, runs)
    doc['printed_model'] = printed_block(runs)
    doc['guarantees'] = {
        'noise_terms': noise_terms(setup.alpha, setup.k_gain),
        'rate_ceiling': rate_ceiling(setup.alpha),
        'iss': runs['iss'],
        'channel_uncertainty': runs['channel_uncertainty'],
        'bound_curves': {name: {block: bound_curves(scenarios[name][0][block],
                                                    doc['bounds'][name][block], setup)
                                for block in ('continuous', 'sampled')}
                         for name in ('fig2', 'fig2_disturbed')}}
    mujoco_flma = {plant: runs['mujoco', plant] for plant in MUJOCO_PLANTS}
    arm7 = arm7_summary(setup, runs)
    doc['mujoco'] = mujoco_block(setup, mujoco_flma, arm7, run_offset_term(setup))
    raw = {'scenarios': scenarios, 'uncertainty': uncertainty, 'example2': ex2,
           'example2_family': ex2_family, 'mujoco': mujoco_flma, 'arm7': arm7[1]}
    return doc, raw
