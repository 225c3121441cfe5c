"""
``reproduce``: docs/results is what the current code produces, and every verdict holds up.

The committed docs/results/results.json is checked three ways: REPORT.md and the
README's results block must be generated from it; the cheap part of it is re-run
with the current code and must agree; and each verdict row of REPORT.md is checked
against numbers derived here independently of the code under test: closed-form
solutions of the error dynamics, hand derivations from the paper's formulas, a
Mamdani inference written from the paper's Table 1, and linear ODEs integrated on
their own.
"""

import functools
import json
import math
from pathlib import Path
import re
import subprocess
import sys

from flma_ros.arm.flma import ArmModel
from flma_ros.tools import reproduce
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve
import yaml

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / 'docs' / 'results'
E0 = 1.0 - math.pi / 6               # sigma - y = theta - y at x(0) of eq. (160)
Y = math.pi / 6
T = 1e-3                              # the configured period
ALPHA = 50.0
MODEL = ArmModel.paper()
#: the scenarios re-run by the tests (the rest, fuzzy + g(q) and the 10 s sliding-mode run at
#: 0.1 ms, cost more; they are compared through REPORT.md, which is generated from results.json)
RERUN = ('fig2', 'fig2_disturbed', 'fig3', 'fig3_disturbed', 'fuzzy_paper', 'pd')
#: the MuJoCo FLMA runs re-run: the plant of issue 12 in every scenario, and the plain engine in
#: two (the rest are compared through REPORT.md)
RERUN_MUJOCO = {'effects_limit': ('fig2', 'fig2_disturbed', 'fig3', 'fig3_disturbed'),
                'plain': ('fig2', 'fig3_disturbed')}


@pytest.fixture(scope='module')
def doc():
    return json.loads((RESULTS / 'results.json').read_text())


@pytest.fixture(scope='module')
def report():
    return (RESULTS / 'REPORT.md').read_text()


@pytest.fixture(scope='module')
def rows(report):
    """Return {claim: (paper, observed, guaranteed, verdict)} from REPORT.md's verdict table."""
    table = report.split('## Verdicts', 1)[1].split('\n## ', 1)[0]
    out = {}
    for line in table.splitlines()[4:]:
        if line.startswith('| '):
            cells = [c.strip() for c in line.strip('|').split(' | ')]
            out[cells[0]] = tuple(cells[1:])
    return out


def verdict(rows, start):
    (claim,) = [c for c in rows if c.startswith(start)]
    return rows[claim][3]


# -- docs/results is generated, current, and from a known commit -----------------------------

def test_report_is_generated_from_the_committed_results(doc, report, tmp_path):
    files = re.findall(r'!\[([^\]]+)\]\(\1\)', report)
    reproduce.write_report(tmp_path, doc, files)
    assert (tmp_path / 'REPORT.md').read_text() == report
    assert len(files) >= 12
    for name in files:
        assert (RESULTS / name).stat().st_size > 10_000, name


def test_readme_block_is_generated_from_the_committed_results(doc):
    readme = (REPO / 'README.md').read_text()
    assert reproduce.readme_table(doc) in readme, \
        'README results block is stale: run make reproduce'


def test_results_record_the_commit_they_were_made_from(doc):
    prov = doc['provenance']
    assert re.fullmatch(r'[0-9a-f]{40}', prov['commit'])
    assert prov['code_modified'] is False
    assert prov['monte_carlo'] == doc['monte_carlo']['n'] == 1000
    try:
        done = subprocess.run(['git', '-C', str(REPO), 'merge-base', '--is-ancestor',
                               prov['commit'], 'HEAD'], capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        pytest.skip('git is not available')
    if done.returncode == 128:
        pytest.skip('not a git checkout')
    assert done.returncode == 0, f"results were made from {prov['commit']}, not in HEAD's history"


@pytest.fixture(scope='module')
def rerun():
    setup = reproduce.Setup()
    scenarios = reproduce.run_scenarios(setup, RERUN)
    uncertainty = reproduce.run_uncertainty(setup, (1.2,))
    ex2_doc, ex2, family = reproduce.example2_results()
    mujoco = {}
    for plant, names in RERUN_MUJOCO.items():
        mujoco.update(reproduce.run_mujoco_flma(setup, (plant,), names))
    arm7 = reproduce.run_arm7(setup, ('mujoco',), (0.01,))
    return setup, scenarios, uncertainty, ex2_doc, ex2, family, mujoco, arm7


def _compare(new, old, where):
    if isinstance(old, dict):
        assert set(new) == set(old), where
        for key in old:
            if key != 'wall_time_s':
                _compare(new[key], old[key], f'{where}.{key}')
    elif isinstance(old, list):
        assert len(new) == len(old), where
        for i, (a, b) in enumerate(zip(new, old)):
            _compare(a, b, f'{where}[{i}]')
    elif isinstance(old, float) and not isinstance(old, bool):
        # deterministic runs; numerical-noise values (below 1e-6) agree to 1e-6 absolute
        assert new == pytest.approx(old, rel=1e-6, abs=1e-9 if abs(old) > 1e-6 else 1e-6), where
    else:
        assert new == old, where


def test_the_current_code_reproduces_the_committed_results(doc, rerun):
    setup, scenarios, uncertainty, ex2_doc, _, _, mujoco, arm7 = rerun
    new = json.loads(json.dumps({name: s for name, (_, s) in scenarios.items()}))
    for name in RERUN:
        _compare(new[name], doc['scenarios'][name], name)
    _compare(json.loads(json.dumps(reproduce.theorem_block(setup, 20000.0))),
             doc['theorem']['paper_k'], 'theorem.paper_k')
    _compare(json.loads(json.dumps(reproduce.theorem_block(setup, 2000.0))),
             doc['theorem']['section4_k'], 'theorem.section4_k')
    _compare(json.loads(json.dumps(reproduce.sampled_data_check(setup))), doc['sampled_data'],
             'sampled_data')
    _compare(json.loads(json.dumps(ex2_doc)), doc['example2'], 'example2')
    _, entry = uncertainty['1.2']
    for case in ('nominal', 'disturbed'):
        _compare(json.loads(json.dumps(entry[case][1])), doc['uncertainty']['1.2'][case],
                 f'uncertainty.1.2.{case}')
    for name in ('fig2', 'fig2_disturbed', 'fig3'):
        for block in ('continuous', 'sampled'):
            _, eps, disturbed = reproduce.SCENARIOS[name]
            check = reproduce.bounds_check(scenarios[name][0][block], eps, setup, disturbed)
            _compare(json.loads(json.dumps(check)), doc['bounds'][name][block],
                     f'bounds.{name}.{block}')
    for plant, entry in mujoco.items():
        for name, (_, summary) in entry.items():
            _compare(json.loads(json.dumps(summary)), doc['mujoco']['flma']['runs'][plant][name],
                     f'mujoco.flma.{plant}.{name}')
    settings, runs = arm7
    committed = doc['mujoco']['arm7']
    _compare(json.loads(json.dumps(dict(settings, runs=committed['runs']))), committed,
             'mujoco.arm7')
    _compare(json.loads(json.dumps(runs['mujoco']['0.01'][1])),
             committed['runs']['mujoco']['0.01'], 'mujoco.arm7.runs.mujoco.0.01')
    # the first 20 states of the committed Monte Carlo draw
    first = reproduce.monte_carlo(setup, 'feedback_linearization', 20, doc['monte_carlo']['seed'])
    assert first['converged_fraction'] == 1.0
    assert first['worst_output_error_final'] <= doc['monte_carlo']['worst_output_error_final']


def test_figures_are_written_with_labels(doc, rerun, tmp_path):
    _, scenarios, uncertainty, _, ex2, family, mujoco, arm7 = rerun
    files = reproduce.write_figures(tmp_path, scenarios, ex2, doc=doc, uncertainty=uncertainty,
                                    ex2_family=family, mujoco=mujoco, arm7=arm7[1])
    assert {'fig2_outputs_eps0.01.png', 'fig3_outputs_eps1.png', 'fig4_6_attractor.png',
            'attractor_norm.png', 'fig11_error_output1.png', 'fig14_error_output4.png',
            'uncertainty.png', 'bounds.png', 'fig15_example2.png', 'mujoco_flma.png',
            'mujoco_flma_torque.png', 'mujoco_arm7.png'} <= set(files)
    for name in files:
        assert (tmp_path / name).stat().st_size > 10_000, name


def test_every_verdict_row_is_checked_here(rows):
    checked = ('Theorem 1 holds', 'The printed constants', 'k(eps)', "Theorem 1 with Section 4's",
               'Outputs track', 'Smaller eps', 'Convergence rate formula', 'Almost disturbance',
               "Bounds of Theorem 1's proof", 'Errors enter', 'Robust to model uncertainty',
               'Unmodelled dynamics',
               'Proposed converges faster', 'Avoids torque chattering', '"Globally"',
               'eps = 0.01 with the printed gain', 'Example 2', 'Superior to the singular',
               'Takes the place of LQR', 'Takes the place of the posture-energy',
               'The noise term of the bound', 'The convergence rate is adjustable',
               'Avoids chattering with one period', 'Avoids chattering with sensor noise',
               'Delay the proposed law tolerates', 'Superior at equal effort',
               'Contribution (iii)', 'Contribution (iv)', 'Definition 2 (i)',
               "Model uncertainty in the paper's own channel", 'The model of eqs. (26)-(96)')
    assert len(rows) == len(checked)
    for claim in rows:
        assert sum(claim.startswith(c) for c in checked) == 1, claim


# -- each verdict against independent numbers --------------------------------------------------

def test_theorem_1_under_the_disturbance(doc, rows):
    # phi_eta = [[1, 0], [0, 1], 0, 0] (eqs. 111-112, 135-138): H11 = 2 - (121/22) 4 = -20;
    # H22 = 1e4 - 2 (121/22) k eps^2 P^2 / (eps^2 P / 2) = 1e4 - 22 k P
    for key, k in (('paper_k', 2000.0), ('section4_k', 200.0)):
        th = doc['theorem'][key]['paper_disturbance']
        assert th['H11'] == pytest.approx(-20.0)
        assert th['H12'] == pytest.approx(-2.0 / math.sqrt(2.0 * k * 0.01))
        assert th['H22'] == pytest.approx(1e4 - 22.0 * k * 0.01)
        assert th['conditions_met'] is False
    assert verdict(rows, 'Theorem 1 holds') == 'does not hold (for either k)'


def test_printed_constants_need_k_of_eq_203(doc, rows):
    config = yaml.safe_load((REPO / 'config' / 'flma.yaml').read_text())
    assert config['/**']['ros__parameters']['controller']['k_gain'] == 20000.0 == doc['k_gain']
    printed_h12 = -0.1 * 0.01 ** -0.25                      # Section 4
    paper, section4 = doc['theorem']['paper_k'], doc['theorem']['section4_k']
    assert paper['no_disturbance']['H12'] == pytest.approx(printed_h12, rel=1e-9)
    assert section4['no_disturbance']['H12'] == pytest.approx(-1.0)
    alpha_s = (2.0 + 1e4 - math.sqrt((1e4 - 2.0) ** 2 + 4.0 * 0.1)) / 4.0   # eq. (217)
    assert paper['no_disturbance']['alpha_s'] == pytest.approx(alpha_s, rel=1e-12)
    assert paper['no_disturbance']['delta_max'] == 10.0 and section4['no_disturbance'][
        'delta_max'] == 1.0                                      # eq. (261)
    assert verdict(rows, 'The printed constants') == \
        "holds with eq. (203)'s k = 20000 sqrt(eps); not with 2000 sqrt(eps) (H12)"
    assert verdict(rows, 'k(eps)') == "the paper prints two values; Section 4's 2000 is the typo"
    assert verdict(rows, "Theorem 1 with Section 4's") == \
        'conditions hold without disturbance, fail with it; H12 not reproduced'


def _eta_nominal(t, gain):
    """Return theta - y of the nominal continuous loop: eta' = -eta + e, e = e0 exp(-K t)."""
    return E0 * math.exp(-t) + E0 * (math.exp(-t) - math.exp(-gain * t)) / (gain - 1.0)


def test_outputs_track(doc, rows):
    f2 = doc['scenarios']['fig2']
    c, s = f2['continuous'], f2['sampled']
    assert c['eta_peak_after_5s'] == pytest.approx(_eta_nominal(5.0, 5000.0), rel=1e-6)
    # sampled: over the first period the held torque gives e = e0 (1 - K T t / T), so theta
    # gains e0 T (1 - K T / 2) before sigma is at y: eta(5) = (e0 + e0 T (1 - K T / 2)) e^-5
    k_exact = (1.0 - math.exp(-ALPHA * T / 0.01)) / T
    assert s['eta_peak_after_5s'] == pytest.approx(
        E0 * (1.0 + T * (1.0 - k_exact * T / 2.0)) * math.exp(-5.0), rel=1e-4)
    for block in (c, s):
        assert block['eta_rate_fit'] == pytest.approx(1.0, rel=1e-3)     # eta' = -eta
        assert block['norm_rate_fit'] == pytest.approx(1.0, rel=1e-3)
        assert block['output_error_final'] < 1e-9
    assert verdict(rows, 'Outputs track') == 'holds (continuous and sampled)'


def test_smaller_eps_is_faster_for_sigma_only(doc, rows):
    s = doc['scenarios']
    # continuous: |e| = e0 exp(-alpha t / eps) leaves 2 % at ln(50) eps / alpha (0.1 ms samples)
    assert s['fig2']['continuous']['settling_time'] == pytest.approx(math.log(50) / 5000, abs=1e-4)
    assert s['fig3']['continuous']['settling_time'] == pytest.approx(math.log(50) / 50, abs=1e-4)
    # sampled with the exact gain: e[k] = exp(-alpha T k / eps) e0, the first k below 2 %
    assert s['fig2']['sampled']['settling_time'] == pytest.approx(T)
    assert s['fig3']['sampled']['settling_time'] == pytest.approx(
        math.ceil(math.log(50) / (ALPHA * T)) * T)
    # the error norm decays at eta's rate 1 for both eps; eq. (260): T T2 / Dmax with
    # Dmax = k gamma / 2 = 10 (eps = 0.01) and 100 (eps = 1), T ~ 2, T2 = 1
    conv = doc['convergence']
    assert conv['fig2']['paper_k']['rate_260'] == pytest.approx(0.2, rel=1e-4)
    assert conv['fig3']['paper_k']['rate_260'] == pytest.approx(0.02, rel=1e-4)
    for name in ('fig2', 'fig3'):
        for block in ('continuous', 'sampled'):
            assert conv[name]['measured_norm_rate'][block] == pytest.approx(1.0, rel=1e-3)
    assert verdict(rows, 'Smaller eps') == \
        'holds for sigma, does not hold for theta and the error norm'
    assert verdict(rows, 'Convergence rate formula') == \
        'holds as a lower bound (10 times below the measured rate with k = 20000 sqrt(eps)); ' \
        'not a prediction'


@functools.lru_cache(maxsize=None)
def _disturbed_joint(gain, t_end=10.0):
    """Solve e' = -K e + sin t, eta' = -eta + e + sin t, e = eta = e0 at 0 (joints 1, 2)."""
    # solved once per gain (~2 s) for the tests that use it: read-only arrays
    t = np.arange(0.0, t_end + 1e-12, 1e-4)
    sol = solve_ivp(lambda s, z: [-gain * z[0] + math.sin(s), -z[1] + z[0] + math.sin(s)],
                    (0.0, t_end), [E0, E0], method='Radau', rtol=1e-12, atol=1e-14, t_eval=t)
    arrays = t, sol.y[0].copy(), sol.y[1].copy()
    for array in arrays:
        array.setflags(write=False)
    return arrays


def test_almost_disturbance_decoupling_holds_for_sigma_not_theta(doc, rows):
    s = doc['scenarios']
    for name, gain in (('fig2_disturbed', 5000.0), ('fig3_disturbed', 50.0)):
        t, e, eta = _disturbed_joint(gain)
        late = t >= 5.0
        block = s[name]['continuous']
        # the forced response of e' = -K e + sin t has the amplitude 1 / sqrt(K^2 + 1)
        assert block['output_error_peak_after_5s'] == pytest.approx(1 / math.hypot(gain, 1),
                                                                    rel=1e-4)
        assert block['eta_peak_after_5s'] == pytest.approx(np.abs(eta[late]).max(), rel=1e-5)
    # sampled: each period adds int sin ~ T sin t and the exact gain removes 1 - exp(-5) of it
    floor = T / (1.0 - math.exp(-ALPHA * T / 0.01))
    assert s['fig2_disturbed']['sampled']['output_error_peak_after_5s'] == pytest.approx(
        floor, rel=0.01)
    # the effect scales as eps^p: p = log(amplitude ratio) / log(eps ratio); for sigma
    # sqrt(K1^2 + 1) / sqrt(K2^2 + 1) with K = 50, 5000 gives p = 1.00
    _, measured, _, result = rows[[c for c in rows if c.startswith('Almost disturbance')][0]]
    p_sigma = math.log(math.hypot(50, 1) / math.hypot(5000, 1)) / math.log(0.01)
    assert f'eps^{p_sigma:.2f}' in measured and p_sigma == pytest.approx(1.0, abs=1e-3)
    assert result == 'holds for sigma, does not hold for theta'


def test_bounds_of_the_proof(doc, rows):
    b = doc['bounds']
    # continuous, no disturbance: J0 = 4 e0^2 (1 + k / (4 alpha)) = 44 e0^2; at the first sample
    # t1 = 0.1 ms the pointwise ratio is e0 e^(-K t1) / (sqrt(2 J0 / (k gamma)) e^(-0.1 t1))
    t1 = 1e-4
    pointwise = math.exp(-0.5) / math.sqrt(4.4) * math.exp(0.1 * t1)
    ratios = b['fig2']['continuous']['max_ratio']
    assert ratios['pointwise_A20'] == pytest.approx(pointwise, rel=1e-4)
    j1 = 4 * E0 ** 2 * (_eta_nominal(t1, 5000.0) ** 2 / E0 ** 2 + 10.0 * math.exp(-1.0))
    assert b['fig2']['continuous']['max_ratio']['lyapunov_216'] == pytest.approx(
        j1 / (44 * E0 ** 2 * math.exp(-b['fig2']['continuous']['constants']['T'] * t1)),
        rel=1e-4)
    # under sin t with the printed constants: J -> 2 eta1^2 with amplitude ~1/sqrt(2), i.e. 1,
    # against T1 / T = (5/22) 2 / 2 = 0.227 in eq. (216): a ratio of about 4.4
    assert b['fig2_disturbed']['continuous']['max_ratio']['lyapunov_216'] == pytest.approx(
        4.4, rel=0.005)
    for name in ('fig2', 'fig3'):
        for block in ('continuous', 'sampled'):
            assert all(b[name][block]['holds'].values())
    assert verdict(rows, "Bounds of Theorem 1's proof") == \
        'hold without disturbance (eps = 0.01 and 1, continuous and sampled); under sin t all ' \
        'hold except J (216)'


def test_attractor(doc, rows):
    d = doc['scenarios']['fig2_disturbed']['continuous']
    r = math.sqrt(5.0 / 22.0 * 2.0 / 2.0)             # eq. (262) with T = 2, T2 = 1
    assert d['attractor_radius'] == pytest.approx(r)
    assert d['attractor_radius_A26'] == pytest.approx(r * math.sqrt(10.0))
    t, e, eta = _disturbed_joint(5000.0)
    late = t >= 5.0
    quiet = np.array([_eta_nominal(x, 5000.0) for x in t[late]])     # joints 3, 4
    norm = np.sqrt(2 * e[late] ** 2 + 2 * eta[late] ** 2 + 2 * quiet ** 2)
    assert d['ultimate_bound_after_5s'] == pytest.approx(norm.max(), rel=1e-5)
    assert verdict(rows, 'Errors enter') == \
        "does not hold for eq. (262)'s radius, holds for eq. (A.26)'s"


def test_model_uncertainty(doc, rows):
    y = np.full(4, Y)
    for factor in (0.8, 1.2):
        entry = doc['uncertainty'][f'{factor:g}']['nominal']
        for block, gain in (('continuous', 5000.0),
                            ('sampled', (1.0 - math.exp(-ALPHA * T / 0.01)) / T)):
            e = np.zeros(4)
            for _ in range(20):       # rest: D(q) (-K e) + g(q) = c g(q), q = y + e
                e = -(factor - 1.0) * np.linalg.solve(MODEL.inertia(y + e),
                                                      MODEL.gravity(y + e)) / gain
            assert entry[block]['output_error_final'] == pytest.approx(np.abs(e).max(), rel=2e-3)
            # theta_un = (1/c - 1) D^-1 tau, largest at t = 0: D^-1 tau0 = -K e0 + D^-1 g(q0)
            q0 = np.ones(4)
            free = np.linalg.solve(MODEL.inertia(q0), MODEL.gravity(q0))
            theta0 = (1.0 / factor - 1.0) * (-gain * E0 + free)
            assert entry[block]['theta_un_sup'] == pytest.approx(np.linalg.norm(theta0),
                                                                 rel=1e-6)
    assert doc['theorem']['acceleration_channels']['H22'] == pytest.approx(1e4 - 880.0)
    assert verdict(rows, 'Robust to model uncertainty') == \
        "holds: bounded offset proportional to eps / alpha; the theorem's bound says nothing here"


# -- the MuJoCo plants (issue 12, part 3) -----------------------------------------------------

#: metrics that are physics, not integration noise, in every scenario on the plain engine
SAME_AS_MODEL = ('output_error_final', 'output_error_peak_after_5s', 'eta_peak_after_5s',
                 'eta_final', 'settling_time', 'torque_peak', 'torque_total_variation',
                 'ultimate_bound_after_5s', 'norm_rate_fit')


def test_mujoco_without_effects_is_the_model_plant(doc):
    # the same arm on another integrator: the RK4 of MuJoCo and of the model engine agree to
    # 1e-16 rad without disturbance, 4e-7 rad with it (Strang splitting): so do the metrics
    runs = doc['mujoco']['flma']['runs']['plain']
    for name in reproduce.MUJOCO_SCENARIOS:
        model = doc['scenarios'][name]['sampled']
        for key in SAME_AS_MODEL:
            if model[key] is None:
                assert runs[name][key] is None, (name, key)
            else:
                assert runs[name][key] == pytest.approx(model[key], rel=1e-4), (name, key)
        assert runs[name]['saturated_fraction'] == 0.0


def _tau0(eps):
    """Return the torque eq. (163) asks at x(0) = [1 0 1 0 1 0 1 0] (exact gain, 1 kHz)."""
    gain = (1.0 - math.exp(-ALPHA * T / eps)) / T
    q0 = np.ones(4)
    return MODEL.inertia(q0) @ (-gain * (q0 - Y)) + MODEL.gravity(q0)     # q' = 0: no C q'


def test_mujoco_saturation_is_measured(doc):
    mj = doc['mujoco']['flma']
    assert mj['effort_limit'] == 100.0
    assert mj['effects'] == {'damping': 0.5, 'friction': 0.5, 'armature': 0.05}
    for plant, entry in mj['runs'].items():
        limit = mj['plants'][plant]['effort_limit']
        for name in reproduce.MUJOCO_SCENARIOS:
            m = entry[name]
            tau0 = np.abs(_tau0(reproduce.SCENARIOS[name][1]))
            # the first sample: the controller sees x(0) whatever the plant
            np.testing.assert_allclose(m['requested_torque_peak_per_joint'], tau0, rtol=1e-9)
            assert m['requested_torque_peak'] == pytest.approx(tau0.max(), rel=1e-9)
            if limit is None:
                assert m['torque_peak'] == m['requested_torque_peak']
                assert m['last_saturated_s'] is None
            else:
                assert m['torque_peak'] == limit                 # the cap acted, exactly
                assert 0.0 < m['saturated_fraction'] < 0.01
                assert m['last_saturated_s'] < 0.1
    # eps = 0.01 asks about 6000 N m, eps = 1 about 290
    assert 5900 < mj['runs']['effects_limit']['fig2']['requested_torque_peak'] < 6100
    assert 280 < mj['runs']['effects_limit']['fig3']['requested_torque_peak'] < 300


def test_mujoco_friction_holds_the_arm_within_its_band(doc):
    # at rest the law's torque is D (-K e) + g, the plant's friction holds up to F per joint:
    # D K e = f with |f_i| <= F, so |e| <= max_i sum_j |D^-1_ij| F / K (D at q = y)
    runs = doc['mujoco']['flma']['runs']
    band = np.abs(np.linalg.inv(MODEL.inertia(np.full(4, Y)))).sum(axis=1).max() * 0.5
    for name, eps in (('fig2', 0.01), ('fig3', 1.0)):
        gain = (1.0 - math.exp(-ALPHA * T / eps)) / T
        for plant in ('effects', 'effects_limit'):
            final = runs[plant][name]['output_error_final']
            assert 1e-6 < final <= band / gain, (plant, name)
            # and far above the model plant's: the friction offset is not a transient
            assert final > 1e3 * doc['scenarios'][name]['sampled']['output_error_final']


def test_decoupling_survives_is_the_model_plant_measure(doc, rows):
    ml = doc['mujoco']['flma']['runs']['effects_limit']
    model = {name: doc['scenarios'][name]['sampled'] for name in reproduce.MUJOCO_SCENARIOS}

    def p(runs, key):
        return math.log(runs['fig2_disturbed'][key] / runs['fig3_disturbed'][key]) / math.log(0.01)

    p_sigma, p_theta = p(ml, 'output_error_peak_after_5s'), p(ml, 'eta_peak_after_5s')
    _, measured, _, result = rows[[c for c in rows if c.startswith('Unmodelled dynamics')][0]]
    assert f'eps^{p_sigma:.2f}' in measured and f'eps^{p_theta:.2f}' in measured
    assert f"eps^{p(model, 'output_error_peak_after_5s'):.2f}" in measured
    # sigma's amplitude shrinks with eps on MuJoCo (p > 0); theta's does not (1/sqrt(2) limit)
    assert round(p_sigma, 2) > 0.0 and round(p_theta, 2) == 0.0
    # at eps = 0.01 the 1 kHz floor T / (1 - exp(-alpha T / eps)) binds on the model plant;
    # the unmodelled effects add to it
    floor = T / (1.0 - math.exp(-ALPHA * T / 0.01))
    assert ml['fig2_disturbed']['output_error_peak_after_5s'] > floor
    assert result == 'holds for sigma, does not hold for theta (as on the model plant)'


def _urdf_joints():
    """Return {joint: (type, lower, upper, velocity)} read from urdf/arm7.urdf here."""
    import xml.etree.ElementTree as ET
    out = {}
    for joint in ET.parse(REPO / 'urdf' / 'arm7.urdf').getroot().iter('joint'):
        limit = joint.find('limit')
        attributes = {} if limit is None else limit.attrib
        out[joint.get('name')] = (joint.get('type'),
                                  float(attributes.get('lower', -math.inf)),
                                  float(attributes.get('upper', math.inf)),
                                  float(attributes.get('velocity', math.inf)))
    return out


def test_arm7_tracks_a_sinusoid_inside_its_limits(doc):
    a = doc['mujoco']['arm7']
    urdf = _urdf_joints()
    ref = a['reference']
    assert a['joint_names'] == [f'joint{i}' for i in range(1, 8)]
    types = [urdf[n][0] for n in a['joint_names']]
    assert 'prismatic' in types and 'continuous' in types and len(types) >= 5
    assert a['joint_types'] == types
    assert set(a['locked_positions']) == {'finger_left_joint', 'finger_right_joint'}
    runs = a['runs']
    for i, name in enumerate(a['joint_names']):
        kind, lower, upper, velocity = urdf[name]
        amp, w, off = ref['amplitude'][i], ref['frequency'][i], ref['offset'][i]
        if kind != 'continuous':
            assert lower < off - amp and off + amp < upper, name
        assert amp * w < velocity, name
        # y = off - amp cos(w t): the arm starts at rest on y(0)
        assert ref['phase'][i] == pytest.approx(-math.pi / 2)
        model, mj, mj1 = runs['model']['0.01'], runs['mujoco']['0.01'], runs['mujoco']['1']
        # the controller's own model leaves sampling errors only; MuJoCo's damping and
        # friction (not in the model) leave more, and more with the 20 times smaller gain
        assert model['eta_max'][i] < 1e-3
        assert model['eta_max'][i] < mj['eta_max'][i] < mj1['eta_max'][i]
        assert mj['eta_max_relative'][i] == pytest.approx(mj['eta_max'][i] / amp)
        assert mj['torque_peak'][i] < mj['effort_limit'][i]
        assert mj['position_margin_min'][i] is None or mj['position_margin_min'][i] > 0.0
    for entry in (runs['mujoco']['0.01'], runs['mujoco']['1'], runs['model']['0.01']):
        assert entry['diverged'] is False and entry['saturated_fraction'] == 0.0


def _fuzzy(error, points=20001):
    """Return u_fuzzy at de/dt = 0 from Table 1's ZE row PB PM PS ZE NS NM NB (centroid)."""
    u = np.linspace(-1.0, 1.0, points)
    centres = np.linspace(-1.0, 1.0, 7)
    row = (6, 5, 4, 3, 2, 1, 0)         # the output set of each error set on the ZE row
    error = min(max(error, -1.0), 1.0)
    aggregated = np.zeros_like(u)
    for j in range(7):
        strength = max(0.0, 1.0 - 3.0 * abs(error - centres[j]))
        if strength > 0.0:
            shape = np.maximum(0.0, 1.0 - 3.0 * np.abs(u - centres[row[j]]))
            aggregated = np.maximum(aggregated, np.minimum(strength, shape))
    return float(np.sum(u * aggregated) / np.sum(aggregated))


def test_faster_than_the_section_5_fuzzy(doc, rows):
    # at rest the Section 5 fuzzy controller (no gravity term, scales 1 rad and 100 N m)
    # balances gravity with its error: 100 u_fuzzy(e_j) = g_j(y + e)
    def residual(e):
        return [100.0 * _fuzzy(e[j]) - MODEL.gravity(np.full(4, Y) + e)[j] for j in range(4)]

    e = fsolve(residual, np.full(4, -0.2), xtol=1e-12)
    s = doc['scenarios']
    assert s['fuzzy_paper']['continuous']['eta_final'] == pytest.approx(np.abs(e).max(), rel=2e-3)
    assert s['fuzzy_paper']['continuous']['settling_time'] is None
    assert s['fig2']['continuous']['settling_time'] < s['fuzzy']['continuous']['settling_time']
    assert verdict(rows, 'Proposed converges faster') == \
        'holds against the Section 5 fuzzy; against fuzzy + g(q): holds for sigma, does not ' \
        'hold for theta'


def test_chattering(doc, rows):
    s = doc['scenarios']
    # in the band |e| <= K T the switching term -K D sign(e) changes at every period: the
    # torque reverses about 1/T times a second; its switching part is at most
    # K max_i sum_j |D_ij| (u_v = -K sign e), which bounds its RMS above 50 Hz
    assert s['sliding_mode']['sampled']['chattering']['reversals_per_s'] == pytest.approx(
        1000.0, rel=0.01)
    assert s['sliding_mode']['continuous']['chattering']['reversals_per_s'] == pytest.approx(
        10000.0, rel=0.01)
    switching = 5.0 * np.abs(MODEL.inertia(np.full(4, Y))).sum(axis=1).max()
    for block in ('continuous', 'sampled'):
        assert 0.1 * switching < s['sliding_mode'][block]['chattering']['hf_rms'] < switching
    # the proposed torque: no reversal without disturbance; under sin t only at the extrema of
    # sin t in [1, 10] s (pi/2, 3 pi/2, 5 pi/2): 3 in 9 s
    for block in ('continuous', 'sampled'):
        assert s['fig2'][block]['chattering']['reversals_per_s'] == 0.0
        assert s['fig2_disturbed'][block]['chattering']['reversals_per_s'] == pytest.approx(3 / 9)
        assert s['fig2_disturbed'][block]['chattering']['hf_rms'] < 1e-5
    assert verdict(rows, 'Avoids torque chattering') == \
        'holds: below the sliding-mode reference on both measures, continuous and sampled'


def test_globally_means_the_box(doc, rows):
    mc = doc['monte_carlo']
    assert mc['box'] == {'theta': [-math.pi, math.pi], 'theta_dot': [-5.0, 5.0]}
    assert mc['n'] == 1000 and mc['converged_fraction'] == 1.0 and mc['diverged'] == 0
    assert doc['monte_carlo_continuous']['n'] == 20
    assert doc['monte_carlo_continuous']['converged_fraction'] == 1.0
    assert verdict(rows, '"Globally"') == \
        'the nominal continuous loop: global (proven, see guaranteed); the sampled loop: ' \
        'every sampled state in the box converged (a box, not "global")'
    (claim,) = [c for c in rows if c.startswith('"Globally"')]
    assert rows[claim][2].startswith('for the nominal continuous loop, global convergence')


def test_printed_gain_under_zero_order_hold(doc, rows):
    sd = doc['sampled_data']
    # e[k+1] = (1 - K T) e[k] is stable iff K T < 2: T < 2 eps / alpha; with one period of
    # delay z^2 - z + K T needs K T < 1
    assert sd['max_stable_period'] == pytest.approx(2 * 0.01 / ALPHA)
    assert sd['max_stable_period_one_delay'] == pytest.approx(0.01 / ALPHA)
    assert sd['continuous']['spectral_radius'] == pytest.approx(abs(1.0 - 5.0))
    assert sd['exact']['gain'] == pytest.approx((1.0 - math.exp(-5.0)) / T)
    assert sd['probes_at_limit']['0.9']['error_x100_after_s'] is None
    assert sd['probes_at_limit']['1.1']['error_x100_after_s'] is not None
    assert sd['continuous_diverged'] is True
    assert verdict(rows, 'eps = 0.01 with the printed gain') == \
        'fact: as printed the law needs a rate above 2.5 kHz'


def test_example_2_and_its_eps_family(doc, rows):
    # e1' = e2 + w, e2' = -k1 e1 - k2 e2: |E1 / W| at 1 rad/s = |(k2 + j) / (k1 - 1 + k2 j)|
    for entry in doc['example2']['eps_family']:
        k1, k2 = 52.0 / entry['eps'] ** 2, 52.0 / entry['eps']
        assert entry['amplitude_after_10s'] == pytest.approx(
            0.1 * abs((k2 + 1j) / (k1 - 1.0 + k2 * 1j)), rel=1e-3)
    assert verdict(rows, 'Example 2') == \
        'tracks: holds; eq. (266) alone passes 71 % of w (one eps cannot show "almost"); the ' \
        'eps family: decoupling holds'


def test_claims_out_of_reach_say_so(rows):
    assert verdict(rows, 'Superior to the singular') == 'out of reach'
    assert verdict(rows, 'Takes the place of LQR') == 'cannot be tested'
    assert verdict(rows, 'Takes the place of the posture-energy') == 'out of reach'


@pytest.mark.parametrize('args, message, process', [
    (['--monte-carlo', '0'], '--monte-carlo must be at least 1', True),
    (['--monte-carlo-continuous', '-1'], '--monte-carlo-continuous must be at least 0', False),
    (['--params-file', '/nonexistent.yaml'], 'cannot read parameter file', False),
    (['--readme', str(REPO / 'package.xml')], 'has no results block', False),
    (['--seed', 'x'], "invalid int value: 'x'", False),
])
def test_bad_arguments_get_one_clear_line(in_process, args, message, process):
    # one real process of the executable; the other refusals in this one (main([...]))
    if process:
        result = subprocess.run([sys.executable, '-m', 'flma_ros', 'reproduce', *args],
                                capture_output=True, text=True, timeout=60)
        code, err = result.returncode, result.stderr
    else:
        code, _, err = in_process.run_raw('reproduce', *args)
    assert code == 2
    assert message in err and 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1


def test_the_offset_term_row_removes_what_the_paper_law_leaves(doc):
    block = doc['mujoco']['offset_term']
    effects = doc['mujoco']['flma']['runs']['effects']
    for eps, scenario in (('0.01', 'fig2'), ('1', 'fig3')):
        paper, offset = block['runs'][eps]['paper'], block['runs'][eps]['offset_term']
        # the paper's law here is the 'effects' plant's run of the MuJoCo table, measured apart
        assert paper['output_error_peak_after_5s'] == pytest.approx(
            effects[scenario]['output_error_peak_after_5s'], rel=1e-9)
        assert paper['output_error_final'] == pytest.approx(
            effects[scenario]['output_error_final'], rel=1e-9)
        assert offset['output_error_at_5s'] < 0.01 * paper['output_error_at_5s']
        assert offset['output_error_final'] < 0.2 * paper['output_error_final']
    setup = reproduce.Setup()
    rerun = reproduce.run_offset_term(setup, (0.01,))
    _compare(json.loads(json.dumps(rerun['runs']['0.01'])), block['runs']['0.01'],
             'mujoco.offset_term.runs.0.01')
    assert block['rate'] == rerun['rate'] and doc['scenarios']['fig2']['settings'].get(
        'integral') is None                    # the paper's scenarios run without the term


# -- issue 26: observed against guaranteed, delay, noise, equal effort, tuning ------------------

def _row(rows, start):
    (claim,) = [c for c in rows if c.startswith(start)]
    return rows[claim]


def test_noise_term_of_the_bound_does_not_vanish_with_eps(doc, rows):
    # sin t on x1, x3: sup ||theta||^2 = 2, T1 = (m + 1) / 22 * 2 (eq. 255); gamma = P =
    # 1 / (2 alpha) = 0.01 and k = 20000 sqrt(eps): k gamma / 2 = 100 sqrt(eps). For eps >= 1e-4
    # Dmax = k gamma / 2, T2 = 1 and T = 2 (H11 = 16 alpha_x = 2, H22 = 1 / (eps gamma) large):
    # the noise term sqrt(2 Dmax T1 / (k gamma T T2)) = sqrt(T1 / 2); below, Dmax = 1,
    # T2 = k gamma / 2: sqrt(T1 / (20000 eps))
    t1 = 5.0 / 22.0 * 2.0
    for x in doc['guarantees']['noise_terms']:
        eps = x['eps']
        half_k_gamma = 100.0 * math.sqrt(eps)
        t2, dmax = min(1.0, half_k_gamma), max(1.0, half_k_gamma)
        expected = math.sqrt(2.0 * dmax * t1 / (2.0 * half_k_gamma * 2.0 * t2))
        assert x['T1'] == pytest.approx(t1, rel=1e-12)
        assert x['pointwise_A20'] == pytest.approx(expected, rel=1e-3), eps
        assert x['radius_262'] == pytest.approx(math.sqrt(t1 / (2.0 * t2)), rel=1e-3)
        assert x['integral_A5_factor'] == pytest.approx(5.0 / (22.0 * 2.0 * t2), rel=1e-3)
        # phi_eta = [e1, e2] (eqs. 111-112, 135-138): H11 = 2 - (121/22) 4 ||phi_eta||^2 = -20
        assert x['H11_disturbed'] == pytest.approx(-20.0) and not x['conditions_met_disturbed']
    flat = [x['pointwise_A20'] for x in doc['guarantees']['noise_terms'] if x['eps'] >= 1e-4]
    assert max(flat) == pytest.approx(math.sqrt(t1 / 2.0), rel=1e-3)     # 0.477
    assert math.sqrt(t1 / 2.0) == pytest.approx(0.4767, abs=1e-4)
    assert math.sqrt(t1 / (20000.0 * 1e-5)) == pytest.approx(1.5076, abs=1e-4)
    _, observed, guaranteed, result = _row(rows, 'The noise term of the bound')
    assert '0.477 for 1e-4 <= eps <= 1, 1.51 at 1e-5, 4.77 at 1e-6' in guaranteed
    assert 'H11 = -20' in guaranteed
    # the observed amplitude is e' = -(alpha/eps) e + sin t's, 1 / hypot(alpha/eps, 1)
    assert f'{1.0 / math.hypot(5000.0, 1.0):.2e}' in observed
    assert result.startswith('does not hold: the guaranteed noise term grows')
    assert '0.477' in _row(rows, 'Almost disturbance')[2]


def _lambda_min(a, b, c):
    return 0.5 * (a + c) - math.sqrt(0.25 * (a - c) ** 2 + b * b)


def test_the_rate_product_is_at_most_2_for_every_eps_and_k(doc, rows):
    rc = doc['guarantees']['rate_ceiling']
    best = 0.0
    for eps in rc['eps']:
        for k_gain in rc['k_gain']:
            k, gamma = k_gain * math.sqrt(eps), 0.01
            # no disturbance: H11 = 16 alpha_x = 2, H12 = -omega3 M / sqrt(2 k omega1 gamma)
            # (eq. 214), H22 = 1 / (eps gamma_max) (eq. 215 with phi_xi = 0)
            big_t = _lambda_min(2.0, -2.0 / math.sqrt(2.0 * k * gamma), 1.0 / (eps * gamma))
            product = big_t * min(1.0, 0.5 * k * gamma)
            assert product <= 2.0 + 1e-12
            best = max(best, product)
    assert rc['max_TT2'] == pytest.approx(best, rel=1e-9) and rc['ceiling'] == 2.0
    assert rc['max_rate_260'] <= 2.0
    _, observed, guaranteed, result = _row(rows, 'The convergence rate is adjustable')
    assert 'T T2 <= 2' in guaranteed
    assert result.startswith('does not hold: T T2 cannot exceed 2')
    assert observed.replace('\\|', '|').startswith(
        'measured rate of ||[e; eta]||: 1 (eps = 0.01), 1 (eps = 1)')


def test_one_period_of_delay_rings_at_the_root_of_z2_z_kt(doc, rows):
    rb = doc['robustness']
    kt = 1.0 - math.exp(-ALPHA * T / 0.01)                 # the exact gain times T
    # z^2 - z + K T = 0 with K T > 1/4: |z| = sqrt(K T), cos(angle) = 1 / (2 sqrt(K T))
    assert rb['ringing']['spectral_radius'] == pytest.approx(math.sqrt(kt), rel=1e-9)
    freq = math.acos(0.5 / math.sqrt(kt)) / (2.0 * math.pi * T)
    assert rb['ringing']['frequency_hz'] == pytest.approx(freq, rel=1e-9)
    assert round(freq) == 166 and round(math.sqrt(kt), 4) == 0.9966
    ctl = rb['controllers']
    for name, cases in ctl.items():
        assert set(cases) == set(rb['cases']), name
        assert not any(c['diverged'] for c in cases.values()), name
    prop, sm = ctl['proposed_eps0.01'], ctl['sliding_mode']
    assert prop['delay_1']['hf_rms'] > sm['ideal']['hf_rms'] > 1e3 * prop['ideal']['hf_rms']
    _, observed, _, result = _row(rows, 'Avoids chattering with one period')
    assert f"proposed eps = 0.01 {prop['delay_1']['hf_rms']:.3g}" in observed
    assert result.startswith('does not hold against the smooth baselines, holds against '
                             'sliding mode')


def test_velocity_noise_reaches_the_torque_through_the_sigma_gain(doc, rows):
    # seen sigma = q + q' + n: the command changes by -K D(q) n, and the held period leaves
    # e[k] = -K T n[k-1] + ...: tau_i ~ K sum_j D_ij (n_j[k] - n_j[k-1]) (K T = 1 - exp(-5)).
    # Differenced white noise of variance 2 s^2 has the share
    # int_50^500 sin^2(pi f T) df / int_0^500 sin^2(pi f T) df of its power above 50 Hz.
    rb = doc['robustness']
    s = rb['velocity_noise']
    k = (1.0 - math.exp(-ALPHA * T / 0.01)) / T
    d = MODEL.inertia(np.full(4, Y))
    f = np.linspace(0.0, 500.0, 200001)
    power = np.sin(np.pi * f * T) ** 2
    share = power[f >= 50.0].sum() / power.sum()
    expected = k * s * math.sqrt(2.0 * share) * np.sqrt((d ** 2).sum(axis=1)).max()
    measured = rb['controllers']['proposed_eps0.01']['velocity_noise']['hf_rms']
    assert measured == pytest.approx(expected, rel=0.15)
    _, observed, _, result = _row(rows, 'Avoids chattering with sensor noise')
    assert f'proposed eps = 0.01 {measured:.3g}' in observed
    assert result.startswith('does not hold against the smooth baselines')


def test_delay_boundary_theory_and_measured(doc, rows):
    b = doc['robustness']['delay_boundary']
    assert [x['eps'] for x in b] == [0.01, 0.03, 0.1, 0.3, 1.0]
    for x in b:
        kt = 1.0 - math.exp(-ALPHA * T / x['eps'])
        # e[k+1] = e[k] - K T e[k-d] is stable iff K T < 2 sin(pi / (2 (2d + 1)))
        d = 0
        while kt < 2.0 * math.sin(math.pi / (2.0 * (2 * (d + 1) + 1))):
            d += 1
        assert x['theory'] == d and x['measured'] == d, x
        # the arm diverges (or grows) at every delay above it that was run
        assert x['unstable_delays'] == list(range(d + 1, x['tried'][1] + 1))
    assert (b[0]['theory'], b[-1]['theory']) == (1, 31)
    assert _row(rows, 'Delay the proposed law tolerates')[3] == \
        'fact: theory and measurement agree'


def test_equal_effort_and_the_baselines_best_tuning(doc, rows):
    rb = doc['robustness']
    lim = rb['effort_limit']
    for name, cases in rb['controllers'].items():
        for case in ('effort_limit', 'effort_limit_sin_t'):
            assert cases[case]['torque_peak'] <= lim * (1 + 1e-12), (name, case)
    for name, t in rb['tuning'].items():
        assert [r['value'] for r in t['runs']] == t['values']

        def score(r):
            d, n = r['effort_limit_sin_t'], r['effort_limit']
            return (d['diverged'] or n['diverged'], d['eta_peak_after_5s'],
                    n['eta_peak_after_5s'])
        assert t['best']['value'] == min(t['runs'], key=score)['value'], name
        for r in t['runs']:
            assert max(r['effort_limit']['torque_peak'],
                       r['effort_limit_sin_t']['torque_peak']) <= lim * (1 + 1e-12)
    # computed-torque PD under sin t on x1: e'' + kd e' + kp e = cos t + kd sin t, so the late
    # amplitude of theta - y is sqrt(1 + kd^2) / |kp - 1 + j kd| (kd = 2 sqrt(kp)), where the
    # limit no longer acts
    for r in rb['tuning']['pd']['runs']:
        kp = r['value']
        kd = 2.0 * math.sqrt(kp)
        if kp <= 6400.0:
            assert r['effort_limit_sin_t']['eta_peak_after_5s'] == pytest.approx(
                math.hypot(1.0, kd) / math.hypot(kp - 1.0, kd), rel=0.02), kp
    # the proposed law under sin t on x1: e' = -K e + sin t, eta' = -eta + e + sin t, so theta - y
    # has the late amplitude |j + K + 1| / (|j + 1| |j + K|) whatever the torque limit did
    # before (K the exact gain of eps); 1/sqrt(2) as K grows: eps cannot lower it
    for r in rb['tuning']['proposed_eps0.01']['runs']:
        k = (1.0 - math.exp(-ALPHA * T / r['value'])) / T
        amplitude = abs(complex(k + 1.0, 1.0)) / (abs(complex(1.0, 1.0)) * abs(complex(k, 1.0)))
        assert r['effort_limit_sin_t']['eta_peak_after_5s'] == pytest.approx(amplitude, rel=0.01)
        assert amplitude >= 1.0 / math.sqrt(2.0)
    prop = rb['tuning']['proposed_eps0.01']['best']['effort_limit_sin_t']['eta_peak_after_5s']
    beaten = [n for n, t in rb['tuning'].items() if n != 'proposed_eps0.01'
              and t['best']['effort_limit_sin_t']['eta_peak_after_5s'] < prop]
    result = _row(rows, 'Superior at equal effort')[3]
    assert ('PD' in result) == ('pd' in beaten) and result.startswith('does not hold') == \
        bool(beaten)


def test_contribution_rows_and_iss(doc, rows):
    assert _row(rows, 'Contribution (iii)')[3] == \
        'holds for "no HJ equation" (by construction); stability: see "Globally"'
    assert _row(rows, 'Contribution (iv)')[3] == 'cannot be tested'
    iss = doc['guarantees']['iss']['runs']
    # eta' = -eta + e + a sin t on joints 1 and 2 with e -> 0: each a / sqrt(2) sin(t - pi/4)
    # in phase, so ||[e; eta]|| peaks at a
    for r in iss:
        assert not r['diverged']
        if r['amplitude'] > 0:
            assert r['ultimate_bound_after_5s'] == pytest.approx(r['amplitude'], rel=0.01)
    assert _row(rows, 'Definition 2 (i)')[3].startswith('holds on the tested amplitudes')


def test_bounds_as_functions_of_time(doc):
    c = doc['guarantees']['bound_curves']['fig2']['continuous']
    # J0 = 4 E0^2 + k P 4 E0^2 / 2 with k = 2000, P = 0.01: 44 E0^2; the pointwise bound
    # sqrt(2 J0 / (k gamma)) exp(-rate t / 2), rate = T T2 / Dmax = 2 / 10 (T1 = 0 here)
    first = math.sqrt(2.0 * 44.0 * E0 ** 2 / 20.0)
    for t, bound in zip(c['t'], c['pointwise_bound']):
        assert bound == pytest.approx(first * math.exp(-0.1 * t), rel=1e-4), t
    for key in ('pointwise', 'norm'):
        assert all(m <= b for m, b in zip(c[f'{key}_measured'], c[f'{key}_bound']))
    # the supremum of the ratio as t -> 0+: E0 over the bound's first term, 0.477
    assert c['pointwise_ratio_t0'] == pytest.approx(E0 / first, rel=1e-6)
    assert E0 / first == pytest.approx(0.477, abs=1e-3)


def test_the_current_code_reproduces_the_audit_entries(doc):
    from flma_ros.tools.reproduce import guarantees, robustness
    setup = reproduce.Setup()
    _compare(json.loads(json.dumps(guarantees.noise_terms(setup.alpha, setup.k_gain))),
             doc['guarantees']['noise_terms'], 'guarantees.noise_terms')
    _compare(json.loads(json.dumps(guarantees.rate_ceiling(setup.alpha))),
             doc['guarantees']['rate_ceiling'], 'guarantees.rate_ceiling')
    _compare(json.loads(json.dumps(robustness.delay_boundary(setup, 0.01))),
             doc['robustness']['delay_boundary'][0], 'robustness.delay_boundary[0]')
    _compare(json.loads(json.dumps(robustness.ringing(setup))), doc['robustness']['ringing'],
             'robustness.ringing')


def test_uncertainty_in_the_papers_own_channel(doc, rows):
    cu = doc['guarantees']['channel_uncertainty']
    d = cu['theta_un']
    # H11 = 2 - (121/22) omega3^2 ||phi_eta||^2 with phi_eta = [e1, e2] for q1*, q2* (x1, x3):
    # -20 whatever the size of theta_un; 2 on the acceleration rows (phi_eta = 0)
    assert all(h == pytest.approx(2.0 - 121.0 / 22.0 * 4.0) for h in cu['H11_by_size'].values())
    assert cu['H11_acceleration_rows'] == pytest.approx(2.0)
    for r in cu['runs']:
        k = (1.0 - math.exp(-ALPHA * T / r['eps'])) / T        # the exact gain
        # held period: e[k+1] = e[k] - K T e[k] + d T settles at d / K; eta' = -eta + e + d
        assert r['gain'] == pytest.approx(k, rel=1e-12)
        assert r['sigma_final'] == pytest.approx(d / k, rel=1e-3), r['eps']
        assert r['eta_final'] == pytest.approx(d + d / k, rel=2e-3), r['eps']
    result = _row(rows, "Model uncertainty in the paper's own channel")[3]
    assert result == 'holds for sigma (offset proportional to 1 / K), not for theta (offset d)'


def test_the_printed_model_as_the_controllers_model(doc, rows):
    from flma_ros.tools.reproduce.printed_model import printed_run
    pm = doc['printed_model']
    d = pm['definiteness']
    # the printed pitch block, written here: eq. (37)'s D22 is the derived one with m2 r3^2 for
    # m3 r3^2 and m4 c1^2 (l2 s2 + l3 s23 + r4 s234)^2 for the planar arm's m4 terms (all
    # parameters 1 and 0.25); eqs. (38)-(42) are the derived ones
    q = np.random.default_rng(d['seed']).uniform(-math.pi, math.pi, (d['configurations'], 4))
    q1, q2, q3, q4 = q.T
    block = MODEL.inertia(q)[:, 1:, 1:]
    planar_m4 = 2.0625 + 2 * (np.cos(q3) + 0.25 * np.cos(q3 + q4) + 0.25 * np.cos(q4))
    printed_m4 = np.cos(q1)**2 * (np.sin(q2) + np.sin(q2 + q3) + 0.25 * np.sin(q2 + q3 + q4))**2
    block[:, 0, 0] += printed_m4 - planar_m4
    fraction = np.mean(np.linalg.eigvalsh(block)[:, 0] <= 0.0)
    assert d['pitch_not_positive_definite_fraction'] == pytest.approx(fraction, abs=1e-4)
    assert d['delta1_nonpositive_fraction'] == pytest.approx(np.mean(np.linalg.det(block) <= 0),
                                                             abs=1e-4)
    # only D_g1 printed: the law adds 1 N m on joint 1, so sigma_1 - y_1 holds at
    # 1 / (K D11(q)) with K the exact gain, and 4 <= D11 <= 4 + 0.0625 + 1.5625 + 5.0625
    k = (1.0 - math.exp(-ALPHA * T / 0.01)) / T
    offset = pm['typos']['Dg1']['only']['nominal']['output_error_peak_after_5s']
    assert 1.0 / (k * 10.6875) <= offset <= 1.0 / (k * 4.0) * 1.01
    # the whole printed model loses the arm in every case; the true one tracks
    for eps, cases in pm['whole'].items():
        for case, m in cases.items():
            printed = m['printed']
            assert printed['diverged'] or printed['output_error_peak_after_5s'] > 1.0, \
                (eps, case)
            assert m['true']['output_error_peak_after_5s'] < 0.05, (eps, case)
    assert pm['rescued_by_correcting'] == ['D22']
    assert _row(rows, 'The model of eqs. (26)-(96)')[3] == (
        'does not hold as printed: the controller built on it loses the arm; eq. (37) is the '
        'typo that matters')
    setup = reproduce.Setup()
    for key, corrected in ((('corrected', 'D22'), ('D22',)),
                           (('only', 'Dg1'), ('D11', 'D22', 'C', 'I11'))):
        new = json.loads(json.dumps(printed_run(setup, corrected, 0.01, False, 10.0)))
        _compare(new, pm['typos'][key[1]][key[0]]['nominal'], f'printed_model.{key}')
