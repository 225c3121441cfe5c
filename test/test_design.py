"""``design``: the six-step algorithm on the FLMA and on Example 2, and its failures."""

import json
import math
from pathlib import Path
import subprocess
import sys

from flma_ros import example2
from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.design import design, DesignError, load_spec
from flma_ros.disturbance import Disturbance
from flma_ros.model import ArmModel
from flma_ros.theory import flma_theorem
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
    reference = ConstantReference(math.pi / 6).sample(0.0)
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


def test_cli_json_and_errors(tmp_path):
    result = subprocess.run([sys.executable, '-m', 'flma_ros', 'design',
                             str(EXAMPLES / 'example2.yaml'), '--json'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc['step1']['relative_degrees'] == [2]
    assert doc['step5']['conditions_met'] is False and 'verdict' in doc['step5']
    bad = tmp_path / 'bad.yaml'
    bad.write_text('states: [x1\n')
    for path, message in ((bad, 'is not valid YAML'), (tmp_path / 'none.yaml', 'no such file')):
        result = subprocess.run([sys.executable, '-m', 'flma_ros', 'design', str(path)],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 1
        assert message in result.stderr and 'Traceback' not in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
