"""
Run everything into the JSON document (results.json), with its provenance.

The provenance names the git commit the results are made from and whether the code
differed from it; ``build`` runs every scenario and check of the other modules.
"""

from flma_ros.theory.theorem1 import (ACCELERATION_CHANNELS, channel_matrix,
                                      flma_theorem_channels, K_GAIN_EQ_203, K_GAIN_SECTION_4)
from flma_ros.tools.provenance import git_state, versions
from flma_ros.tools.reproduce.scenarios import (_integrator, run_scenarios, run_uncertainty,
                                                Setup)
from flma_ros.tools.reproduce.theory_checks import (all_bounds, convergence, example2_results,
                                                    monte_carlo, monte_carlo_continuous,
                                                    sampled_data_check, theorem_block)
from flma_ros.tools.reproduce.unknown_plants import mujoco_block, run_arm7, run_mujoco_flma


def provenance(n_monte_carlo: int, n_continuous: int, seed: int) -> dict:
    """Return the commit the results are made from, and whether the code differed from it."""
    commit, modified = git_state()
    return {'commit': commit, 'code_modified': modified,
            'monte_carlo': n_monte_carlo, 'monte_carlo_continuous': n_continuous, 'seed': seed,
            **versions()}


def build(setup: Setup, n_monte_carlo: int, seed: int, n_continuous: int = 20):
    """Run everything; return the JSON document and the raw results."""
    scenarios = run_scenarios(setup)
    uncertainty = run_uncertainty(setup)
    ex2_doc, ex2, ex2_family = example2_results()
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
        'monte_carlo': monte_carlo(setup, 'feedback_linearization', n_monte_carlo, seed),
        'monte_carlo_lqr': monte_carlo(setup, 'lqr', n_monte_carlo, seed),
        'monte_carlo_continuous': monte_carlo_continuous(setup, n_continuous, seed),
        'sampled_data': sampled_data_check(setup),
        'example2': ex2_doc,
    }
    doc['uncertainty']['1'] = {'mass_factor': 1.0, 'nominal': {
        block: doc['scenarios']['fig2'][block] for block in ('continuous', 'sampled')},
        'disturbed': {block: doc['scenarios']['fig2_disturbed'][block]
                      for block in ('continuous', 'sampled')}}
    doc['convergence'] = convergence(doc)
    mujoco_flma, arm7 = run_mujoco_flma(setup), run_arm7(setup)
    doc['mujoco'] = mujoco_block(setup, mujoco_flma, arm7)
    raw = {'scenarios': scenarios, 'uncertainty': uncertainty, 'example2': ex2,
           'example2_family': ex2_family, 'mujoco': mujoco_flma, 'arm7': arm7[1]}
    return doc, raw
