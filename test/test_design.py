"""``design``: the six-step algorithm on the FLMA and on Example 2, and its failures."""

import json
import math
from pathlib import Path
import subprocess
import sys

from flma_ros.arm.flma import ArmModel
from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.sim.disturbance import Disturbance
from flma_ros.theory import example2
from flma_ros.theory.design import design, DesignError, load_spec
from flma_ros.theory.theorem1 import flma_theorem
import numpy as np
import pytest
from scipy.integrate import solve_ivp

EXAMPLES = Path(__file__).resolve().parent.parent / 'examples'


@pytest.fixture(scope='module')
def flma():
    return design(load_spec(EXAMPLES / 'flma_spec.py'))


@pytest.fixture(scope='module')
def ex2():
    return design(load_spec(EXAMPLES / 'example2.yaml'))


def test_flma_spec_gives_the_hand_written_controller(flma):
    assert flma.relative_degrees == [1, 1, 1, 1]
    controller = FeedbackLinearization(ArmModel.paper(), 0.01, 50.0, 'continuous')
    reference = ConstantReference(math.pi / 6, n_joints=4).sample(0.0)
    rng = np.random.default_rng(7)
    for _ in range(30):
        q, qd = rng.uniform(-3, 3, 4), rng.uniform(-3, 3, 4)
        x = np.empty(8)
        x[0::2], x[1::2] = q, qd
        expected = controller.torque(0.0, q, qd, reference)
        np.testing.assert_allclose(flma.control(0.0, x), expected, rtol=1e-9,
                                   atol=1e-9 * np.abs(expected).max())


def test_flma_spec_gives_the_same_theory(flma):
    expected = flma_theorem(0.01, 50.0, 2000.0, Disturbance.paper())
    for key in ('H11', 'H12', 'H22', 'T', 'T1', 'T2', 'rate', 'conditions_met'):
        assert getattr(flma.theorem, key) == pytest.approx(getattr(expected, key)), key
    assert all(flma.j_non['holds'].values())
    assert flma.involutive.startswith('every')


def test_example2_spec_gives_controller_266(ex2):
    assert ex2.relative_degrees == [2]
    rng = np.random.default_rng(3)
    for t, x1, x2 in rng.uniform(-3, 3, (50, 3)):
        assert ex2.control(t, [x1, x2])[0] == pytest.approx(example2.control(t, (x1, x2)),
                                                            rel=1e-12, abs=1e-12)
    assert ex2.law[0].startswith('u = ')


def test_example2_spec_reproduces_fig15(ex2):
    sol = solve_ivp(lambda t, x: example2.dynamics(t, x, ex2.control(t, x)[0]), (0.0, 10.0),
                    [0.0, 0.0], method='DOP853', rtol=1e-10, atol=1e-12,
                    t_eval=np.linspace(0.0, 10.0, 2001))
    reference = example2.simulate(10.0)
    np.testing.assert_allclose(sol.y[0], reference.x[:, 0], atol=1e-7)


@pytest.mark.parametrize('spec, message', [
    ({'states': ['x1', 'x2'], 'f': ['x2', 0], 'g': [[0, 0]], 'outputs': ['x1']},
     'Step 1: the relative degree of output 1 (x1) is not defined'),
    ({'states': ['x1', 'x2'], 'f': [0, 0], 'g': [[1, 0], [1, 0]], 'outputs': ['x1', 'x1']},
     'Step 1: the decoupling matrix'),
    ({'states': ['x1', 'x2'], 'f': [0, 0], 'g': [[1, 0]], 'outputs': ['x1'],
      'alpha': [[1.0]]}, 'Step 2: d_o = 1 < n = 2: give 1 eta'),
    ({'states': ['x1', 'x2'], 'g': [[0, 1]], 'outputs': ['x1']}, "SPEC: missing 'f'"),
    ({'states': ['x1', 'x2'], 'f': ['x2 +', 0], 'g': [[0, 1]], 'outputs': ['x1']},
     'SPEC: cannot parse f'),
    ({'states': ['x1', 'x2'], 'f': ['x2'], 'g': [[0, 1]], 'outputs': ['x1']},
     'SPEC: f has 1 entries for 2 states'),
    ({'states': ['x1', 'x2'], 'f': ['x2', 0], 'g': [[0, 1]], 'outputs': ['x1'],
      'alpha': [[1.0]]}, 'Step 3: alpha needs [2] coefficients'),
    ({'states': ['x1', 'x2'], 'f': ['x2', 0], 'g': [[0, 1]], 'outputs': ['x1'],
      'alpha': [[-1.0, 1.0]]}, 'Step 3: A_c for alpha = [-1.0, 1.0] is not Hurwitz'),
])
def test_failures_name_the_step(spec, message):
    with pytest.raises(DesignError, match=message.replace('(', r'\(').replace(')', r'\)')
                       .replace('[', r'\[').replace(']', r'\]')):
        design(spec)


def test_cli_json_and_errors(in_process, tmp_path):
    code, out, err = in_process.run_raw('design', str(EXAMPLES / 'example2.yaml'), '--json')
    assert code == 0, err
    doc = json.loads(out)
    assert doc['step1']['relative_degrees'] == [2]
    assert doc['step5']['conditions_met'] is False and 'verdict' in doc['step5']
    bad = tmp_path / 'bad.yaml'
    bad.write_text('states: [x1\n')
    for path, message in ((bad, 'is not valid YAML'), (tmp_path / 'none.yaml', 'no such file')):
        code, _, err = in_process.run_raw('design', str(path))
        assert code == 1
        assert message in err and 'Traceback' not in err
        assert len(err.strip().splitlines()) == 1


def test_flma_report_summarizes_long_expressions_and_writes_them_out(flma, tmp_path):
    from io import StringIO
    import re
    from flma_ros.tools.design import print_report
    out = StringIO()
    path = print_report('flma_spec.py', flma, out, expressions=tmp_path / 'full.txt')
    text = out.getvalue()
    assert path == tmp_path / 'full.txt'
    assert max(len(line) for line in text.splitlines()) < 300     # not a 66,473-character line
    assert re.search(r'u_b = <4 expressions: [\d,]+ characters, [\d,]+ operations; in the '
                     r'expressions file>', text)
    assert f'full expressions: {path}' in text
    full = path.read_text()
    for expression in flma.u_b:
        assert str(expression) in full
    # Step 4 is a sentence per condition, not a dict
    assert "{'checked'" not in text
    for condition in ('(a) omega1 |eta|^2 <= J_non <= omega2 |eta|^2 (eq. 242): holds',
                      '(b) dJ_non/deta . rho_non(t, eta, 0) <= -16 alpha_x J_non (eq. 243): '
                      'holds', '(c) |dJ_non/deta| <= omega3 |eta| (eq. 244): holds'):
        assert condition in text


def test_example2_report_prints_its_law_in_full(ex2, tmp_path):
    from io import StringIO
    from flma_ros.tools.design import print_report
    out = StringIO()
    assert print_report('example2.yaml', ex2, out, tmp_path / 'x.txt') is None
    assert 'u = (-x2**2 - 1)*(52.0*x1 - 51.0*sin(t) - 52.0*cos(t) + 52.0*atan(x2))' \
        in out.getvalue()
    assert 'Step 4: omitted (d_o = n: no internal dynamics)' in out.getvalue()
    assert not (tmp_path / 'x.txt').exists()


def _held_map(gains, period):
    """Return the one-period map of e^(d) = -K x under a held input, by integration."""
    order = len(gains)
    columns = []
    for k in range(order):
        x0 = np.eye(order)[k]
        v = -float(np.dot(gains, x0))

        def chain(t, x):
            return np.concatenate([x[1:], [v]])

        columns.append(solve_ivp(chain, (0.0, period), x0, rtol=1e-12, atol=1e-14).y[:, -1])
    return np.column_stack(columns)


def test_sampled_gain_of_a_first_order_output_is_the_exact_discretization():
    import math
    from flma_ros.control.sampling import sigma_gain, stability_margin
    from flma_ros.theory.design import sampled_gains
    gain = sampled_gains([50.0], 0.01, 1e-3)
    assert gain.continuous_gains == (5000.0,)
    assert not gain.stable and gain.continuous_radius == pytest.approx(4.0)     # |1 - 5|
    assert gain.exact_gains[0] == pytest.approx((1 - math.exp(-5.0)) / 1e-3, rel=1e-12)
    assert gain.exact_gains[0] == pytest.approx(sigma_gain(50.0, 0.01, 1e-3, 'exact'),
                                                rel=1e-12)
    assert stability_margin(50.0, 0.01, 1e-3).stable is False


@pytest.mark.parametrize('period', [1e-3, 0.05])
def test_sampled_gains_of_a_second_order_output(period):
    """Example 2: s^2 + 52 s + 52; the exact gains give the held loop poles exp(lambda T)."""
    import math
    from flma_ros.theory.design import sampled_gains
    gain = sampled_gains([52.0, 52.0], 1.0, period)
    assert gain.continuous_gains == (52.0, 52.0)
    poles = np.array([-26 + math.sqrt(26**2 - 52), -26 - math.sqrt(26**2 - 52)])
    held = _held_map(np.array(gain.continuous_gains), period)
    radius = max(abs(np.linalg.eigvals(held)))
    assert gain.continuous_radius == pytest.approx(radius, rel=1e-8)
    assert gain.stable == bool(radius < 1)
    exact = np.sort(np.linalg.eigvals(_held_map(np.array(gain.exact_gains), period)).real)
    np.testing.assert_allclose(exact, np.sort(np.exp(poles * period)), rtol=1e-8)
    assert (period == 0.05) is (not gain.stable)         # 52 1/s at 20 Hz is too fast


@pytest.mark.parametrize('alpha', [[1.0, 2.0], [1.0, 3.0, 3.0]])
@pytest.mark.parametrize('period', [1e-3, 0.05])
def test_sampled_gains_of_repeated_poles(alpha, period):
    """
    (s + 1)^2 and (s + 1)^3, whose poles place_poles cannot place: the held loop's are e^-T.

    Its characteristic polynomial is compared in w = z - 1, (w + 1 - e^-T)^d,
    whose coefficients are T^k small: in z they would hide the gains' errors.
    """
    import math
    from flma_ros.theory.design import sampled_gains
    gain = sampled_gains(alpha, 1.0, period)
    order = len(alpha)
    held = _held_map(np.array(gain.exact_gains), period)
    expected = np.poly(np.full(order, math.expm1(-period)))
    np.testing.assert_allclose(np.poly(held - np.eye(order)), expected, rtol=1e-9)


def test_cli_rate_and_the_unstable_gain(in_process, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    code, out, err = in_process.run_raw('design', str(EXAMPLES / 'example2.yaml'), '--rate', '20')
    assert code == 0, err
    assert 'sampled every T = 0.05 s (20 Hz, --rate)' in out
    assert 'are UNSTABLE at this rate' in out
    for args, message in ((['--rate', 'abc'], 'expected a number of Hz'),
                          (['--rate', '-5'], 'expected a positive number of Hz')):
        code, _, err = in_process.run_raw('design', str(EXAMPLES / 'example2.yaml'), *args)
        assert code == 2 and message in err
        assert len(err.strip().splitlines()) == 1
    with pytest.raises(DesignError, match='Step 6: rate must be a positive number of Hz'):
        design({**load_spec(EXAMPLES / 'example2.yaml'), 'rate': 'fast'})


PENDULUM = {'states': ['q', 'qd'], 'f': ['qd', '-9.81*sin(qq)'], 'g': [[0, 1]],
            'outputs': ['q'], 'alpha': [[1.0, 2.0]]}


@pytest.mark.parametrize('change, message', [
    # a symbol that is no state: refused with the nearest known name (was a law in qq)
    ({}, "SPEC: f[1] uses 'qq', which is no state, parameter or t (did you mean 'q'?)"),
    ({'f': ['qd', '-g0*sin(q)']}, "SPEC: f[1] uses 'g0', which is no state, parameter or t"),
    ({'f': ['qd', '-sin(q)'], 'outputs': ['q + foo(q)']},
     "SPEC: outputs[0] uses the function 'foo', which sympy does not know"),
    ({'f': ['qd', '-sin(q)'], 'j_non': {'expression': 'etta1**2'}, 'eta': []},
     "SPEC: j_non expression uses 'etta1', which is no eta_k (no eta given)"),
    ({'f': ['qd', '-sin(q)'], 'extra_key': 1},
     "SPEC: unknown key 'extra_key' (the keys are states, f, g, outputs"),
    ({'f': ['qd', '-sin(q)'], 'alhpa': [[1.0, 2.0]]},
     "SPEC: unknown key 'alhpa' (did you mean 'alpha'?)"),
    ({'f': ['qd', '-sin(q)'], 'j_non': {'omega_1': 1}},
     "SPEC: unknown j_non key 'omega_1' (did you mean 'omega1'?)"),
])
def test_a_symbol_or_key_design_cannot_use_is_refused_with_the_nearest_name(change, message):
    with pytest.raises(DesignError) as raised:
        design(dict(PENDULUM, **change))
    assert str(raised.value).startswith(message)
    assert '\n' not in str(raised.value)


def test_declared_parameters_are_substituted_and_the_law_runs():
    spec = dict(PENDULUM, f=['qd', '-g0*sin(q) - c*qd'], parameters={'g0': 9.81, 'c': 0.5})
    result = design(spec)
    # u = qd' + alpha terms: with y = 0, sigma = q, the law cancels -g0 sin q - c qd exactly
    x = np.array([0.3, -0.2])
    u = float(np.ravel(result.control(0.0, x))[0])
    # Step 6 by hand (eq. 245): u = -f2 - alpha1 x2 / eps - alpha2 x1 / eps^2 ... checked
    # against the same law written with the numbers
    numeric = design(dict(PENDULUM, f=['qd', '-9.81*sin(q) - 0.5*qd']))
    assert u == pytest.approx(float(np.ravel(numeric.control(0.0, x))[0]), rel=1e-12)
    bad = dict(spec, parameters={'g0': 'heavy', 'c': 0.5})
    with pytest.raises(DesignError, match="SPEC: parameter 'g0' must be a finite number"):
        design(bad)


def test_cli_refuses_an_unknown_symbol_with_one_line_and_exit_1(tmp_path):
    # the real process (design's one): its exit code and its stderr
    path = tmp_path / 'pendulum.yaml'
    path.write_text('states: [q, qd]\nf: [qd, -9.81*sin(qq)]\ng: [[0, 1]]\noutputs: [q]\n'
                    'alpha: [[1.0, 2.0]]\n')
    result = subprocess.run([sys.executable, '-m', 'flma_ros', 'design', str(path)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 1
    assert result.stderr.strip() == ("design: SPEC: f[1] uses 'qq', which is no state, "
                                     "parameter or t (did you mean 'q'?)")
