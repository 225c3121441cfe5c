"""The layout keeps its promise: a core without rclpy, small modules and functions, docstrings."""

import ast
from pathlib import Path
import subprocess
import sys

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / 'flma_ros'
#: the ROS layer: the only place where rclpy may be imported
ROS = PACKAGE / 'ros'
MODULES = sorted(p for p in PACKAGE.rglob('*.py'))
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _dotted(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _core_modules():
    return [_dotted(p) for p in MODULES
            if ROS not in p.parents and p.name != '__main__.py']


def test_every_module_imports_and_none_below_ros_imports_rclpy():
    """
    Import every module in a fresh interpreter: the core first, rclpy must not be loaded.

    Then the ROS layer's modules: every module of the package imports without error (one
    interpreter serves both checks; the core is imported before anything of the ROS layer).
    """
    core = _core_modules()
    rest = [_dotted(p) for p in MODULES if p.name != '__main__.py' and _dotted(p) not in core]
    code = ('import importlib, sys\n'
            f'for name in {core!r}:\n'
            '    importlib.import_module(name)\n'
            '    assert "rclpy" not in sys.modules, name\n'
            f'for name in {rest!r}:\n'
            '    importlib.import_module(name)\n'
            'assert "rclpy" in sys.modules\n'
            'print("ok")\n')
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0 and run.stdout.strip() == 'ok', run.stderr[-2000:]
    assert core and rest


@pytest.mark.parametrize('path', MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_a_module_is_small_says_what_it_owns_and_has_small_functions(path):
    text = path.read_text()
    assert len(text.splitlines()) <= MAX_MODULE_LINES, f'{path.name}: over {MAX_MODULE_LINES}'
    tree = ast.parse(text)
    assert ast.get_docstring(tree), f'{path.name} has no module docstring'
    long = [f'{node.name} ({node.end_lineno - node.lineno + 1} lines)'
            for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, f'{path.name}: functions over {MAX_FUNCTION_LINES} lines: {long}'


def test_the_loop_nodes_start_without_the_libraries_only_some_laws_use():
    """
    A plant, controller or monitor process imports neither scipy.signal nor scipy.integrate.

    Both come with LQR (the ZOH of its delay limit) or the solve_ivp integrator only, and
    cost every node process that imported them at start-up 0.7-1.2 s of CPU.
    """
    code = ('import sys\n'
            'import flma_ros.ros.nodes.plant, flma_ros.ros.nodes.controller\n'
            'import flma_ros.ros.nodes.monitor, flma_ros.ros.nodes.control_node\n'
            'print(sorted(m for m in ("scipy.signal", "scipy.integrate") if m in sys.modules))\n')
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == '[]'
