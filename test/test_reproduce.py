"""``reproduce``: the JSON document, the report, the figures, and bad arguments."""

import json
import subprocess
import sys

import pytest

KEYS_THEOREM = ('H11', 'H12', 'H22', 'alpha_s', 'T', 'T1', 'T2', 'rate', 'radius',
                'conditions_met')
KEYS_SCENARIO = ('controller', 'eps', 'disturbance', 'output_error_final',
                 'output_error_peak_after_1s', 'eta_peak_after_5s', 'settling_time',
                 'torque_total_variation', 'inside_attractor_fraction_after_5s')
SCENARIOS = ('fig2', 'fig2_disturbed', 'fig3', 'fig3_disturbed', 'fuzzy', 'fuzzy_disturbed',
             'lqr', 'pd')


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp('reproduce')
    result = subprocess.run([sys.executable, '-m', 'flma_ros', 'reproduce', '--json',
                             '--out', str(out), '--monte-carlo', '40'],
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout), out


def test_json_document_has_every_key(run):
    doc, _ = run
    for case in ('paper_disturbance', 'no_disturbance'):
        assert set(KEYS_THEOREM) <= set(doc['theorem'][case])
    for name in SCENARIOS:
        assert set(KEYS_SCENARIO) <= set(doc['scenarios'][name]), name
    assert {'n', 'converged_fraction', 'worst_output_error_final'} <= set(doc['monte_carlo'])
    assert doc['monte_carlo']['n'] == 40
    assert 'tracking_error_final' in doc['example2']


def test_measured_results(run):
    doc, _ = run
    s = doc['scenarios']
    assert doc['theorem']['no_disturbance']['conditions_met'] is True
    assert doc['theorem']['paper_disturbance']['conditions_met'] is False
    assert s['fig2']['output_error_final'] < 1e-6
    assert s['fig2']['settling_time'] < s['fig3']['settling_time']
    assert s['fig2_disturbed']['eta_peak_after_5s'] > 0.5       # theta is not decoupled
    assert s['fig2_disturbed']['output_error_peak_after_1s'] < 1e-2
    assert s['fig2']['disturbance'] is False and s['fig2_disturbed']['disturbance'] is True
    assert doc['sampled_data']['continuous_diverged'] is True
    assert doc['monte_carlo']['converged_fraction'] == 1.0


def test_report_and_figures_are_written(run):
    _, out = run
    report = (out / 'REPORT.md').read_text()
    assert '| claim | paper | measured | verdict |' in report
    assert 'does not hold' in report
    for name in ('fig2_outputs_eps0.01.png', 'fig3_outputs_eps1.png', 'fig4_6_attractor.png',
                 'fig11_error_output1.png', 'fig14_error_output4.png', 'fig15_example2.png'):
        assert (out / name).stat().st_size > 10_000, name
        assert f'({name})' in report


@pytest.mark.parametrize('args, message', [
    (['--monte-carlo', '0'], '--monte-carlo must be at least 1'),
    (['--params-file', '/nonexistent.yaml'], 'cannot read parameter file'),
    (['--seed', 'x'], "invalid int value: 'x'"),
])
def test_bad_arguments_get_one_clear_line(args, message):
    result = subprocess.run([sys.executable, '-m', 'flma_ros', 'reproduce', *args],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert message in result.stderr and 'Traceback' not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
