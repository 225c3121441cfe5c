"""The ament flake8 linter passes on the package, its tests and benchmarks."""

import json
from pathlib import Path
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parent.parent
PATHS = [str(REPO / p) for p in ('flma_ros', 'test', 'bench', 'examples', 'launch', 'setup.py')]
#: flake8 forks its workers: in a process of its own, not in this one, where earlier tests
#: ran rclpy (a fork beside Fast DDS's threads crashed or hung its workers in gc)
LINT = ('import json, sys\n'
        'from ament_flake8.main import main_with_errors\n'
        'rc, errors = main_with_errors(argv=sys.argv[1:])\n'
        'print(json.dumps([rc, errors]))\n')


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    run = subprocess.run([sys.executable, '-c', LINT, *PATHS], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    rc, errors = json.loads(run.stdout.splitlines()[-1])
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
