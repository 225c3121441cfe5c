"""Both install routes work: colcon (``ros2 run flma_ros <exe>``) and pip (the README's .venv)."""

import importlib
from importlib import metadata
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys

from flma_ros.executables import EXECUTABLES
import pytest

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
#: the executables of the README's table, as a user types them (not read from setup.py)
README_EXECUTABLES = ('model_demo', 'plant', 'controller', 'monitor', 'bringup', 'control_node',
                      'analyze', 'design', 'reproduce', 'sweep')


def _run(cmd, **kwargs):
    env = dict(os.environ, PATH=f'{BIN}{os.pathsep}{os.environ.get("PATH", "")}')
    env.update(kwargs.pop('env', {}))
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, **kwargs)


@pytest.fixture(scope='module')
def colcon_workspace(tmp_path_factory):
    if shutil.which('colcon', path=str(BIN)) is None:
        pytest.fail('colcon is not installed in this environment (requirements-test.txt)')
    ws = tmp_path_factory.mktemp('colcon_ws')
    build = _run([str(BIN / 'colcon'), 'build', '--base-paths', str(REPO),
                  '--build-base', str(ws / 'build'), '--install-base', str(ws / 'install'),
                  '--packages-select', 'flma_ros'], cwd=ws)
    assert build.returncode == 0, build.stdout + build.stderr
    return ws


def _in_workspace(ws: Path, script: str):
    """Run a bash script after sourcing the workspace's setup.bash, as a ROS user would."""
    return _run(['bash', '-c', f'source {ws}/install/setup.bash && {script}'], cwd=ws)


def test_colcon_sees_an_ament_python_package():
    listing = _run([str(BIN / 'colcon'), 'list', '--base-paths', str(REPO)])
    assert listing.returncode == 0, listing.stderr
    assert listing.stdout.split()[:3] == ['flma_ros', str(REPO), '(ros.ament_python)']


def test_ros2_run_finds_every_executable(colcon_workspace):
    # ros2 run resolves <prefix>/lib/<package>/<exe> with get_package_prefix.
    probe = (
        'import os, sys\n'
        'from ament_index_python.packages import get_package_prefix, get_package_share_directory\n'
        'prefix = get_package_prefix("flma_ros")\n'
        f'for exe in {sorted(README_EXECUTABLES)!r}:\n'
        '    path = os.path.join(prefix, "lib", "flma_ros", exe)\n'
        '    assert os.path.isfile(path) and os.access(path, os.X_OK), path\n'
        'share = get_package_share_directory("flma_ros")\n'
        'for rel in ("package.xml", "config/flma.yaml", "config/fastdds_loop.xml",\n'
        '            "urdf/flma.urdf"):\n'
        '    assert os.path.isfile(os.path.join(share, rel)), rel\n'
        'print(prefix)\n'
    )
    script = colcon_workspace / 'probe.py'
    script.write_text(probe)
    result = _in_workspace(colcon_workspace, f'{sys.executable} {script}')
    assert result.returncode == 0, result.stdout + result.stderr
    assert Path(result.stdout.strip()) == colcon_workspace / 'install' / 'flma_ros'
    # and each one is that executable: it prints its own usage. The first as a process of its
    # own (the scripts' shebang, the same in each); all of them run as scripts in one
    # interpreter of the workspace (test_the_installed_console_scripts_are_the_executables
    # keeps a process per executable)
    lib = colcon_workspace / 'install' / 'flma_ros' / 'lib' / 'flma_ros'
    assert sorted(p.name for p in lib.iterdir()) == sorted(README_EXECUTABLES)
    first = README_EXECUTABLES[0]
    run = _in_workspace(colcon_workspace, f'{lib / first} --help')
    assert run.returncode == 0, (first, run.stderr)
    assert run.stdout.startswith(f'usage: {first} '), (first, run.stdout[:200])
    script = colcon_workspace / 'helps.py'
    script.write_text(HELPS)
    paths = ' '.join(str(lib / exe) for exe in README_EXECUTABLES)
    run = _in_workspace(colcon_workspace, f'{sys.executable} {script} {paths}')
    assert run.returncode == 0, run.stderr
    helps = [json.loads(line) for line in run.stdout.splitlines()]
    assert [Path(path).name for path, _, _ in helps] == list(README_EXECUTABLES)
    for path, code, text in helps:
        exe = Path(path).name
        assert code == 0, (exe, text)
        assert text.startswith(f'usage: {exe} '), (exe, text[:200])


#: run each script given as ``script --help`` in this interpreter; print [path, exit code, stdout]
HELPS = '\n'.join([
    'import contextlib, io, json, runpy, sys',
    'for path in sys.argv[1:]:',
    '    out, code = io.StringIO(), 0',
    '    sys.argv = [path, "--help"]',
    '    with contextlib.redirect_stdout(out):',
    '        try:',
    '            runpy.run_path(path, run_name="__main__")',
    '        except SystemExit as exit_:',
    '            code = exit_.code or 0',
    '    print(json.dumps([path, code, out.getvalue()]))',
    ''])


def test_installed_executable_runs_from_the_install(colcon_workspace):
    prefix = colcon_workspace / 'install' / 'flma_ros'
    where = _in_workspace(colcon_workspace, f'{sys.executable} -c "import flma_ros.params.files '
                          'as c; print(c.__file__); print(c.default_config_path())"')
    assert where.returncode == 0, where.stderr
    module_file, config_file = where.stdout.split()
    assert Path(module_file).is_relative_to(prefix), module_file
    assert Path(config_file) == prefix / 'share' / 'flma_ros' / 'config' / 'flma.yaml'
    run = _in_workspace(colcon_workspace, f'{prefix}/lib/flma_ros/model_demo --duration 0.2')
    assert run.returncode == 0, run.stderr
    assert 'max relative energy drift' in run.stdout


def test_the_readme_lists_these_executables():
    text = (REPO / 'README.md').read_text()
    table = text[text.index('## Executables'):].split('\n\n')[2]
    listed = [row.split('|')[1].strip().strip('`') for row in table.splitlines()[2:]]
    assert listed == list(README_EXECUTABLES)


def test_the_installed_console_scripts_are_the_executables():
    # the files pip installed in the environment's bin/, one per executable, each one that
    # executable (its own usage), and no other console script of the distribution
    entry_points = metadata.distribution('flma_ros').entry_points
    assert sorted(ep.name for ep in entry_points if ep.group == 'console_scripts') == \
        sorted(README_EXECUTABLES)
    for exe in README_EXECUTABLES:
        script = BIN / exe
        assert script.is_file() and os.access(script, os.X_OK), script
        result = _run([str(script), '--help'])
        assert result.returncode == 0, (exe, result.stderr)
        assert result.stdout.startswith(f'usage: {exe} '), (exe, result.stdout[:200])


@pytest.mark.parametrize('exe', README_EXECUTABLES)
def test_every_executable_is_reachable_with_python_m(in_process, exe):
    # python -m flma_ros's dispatch, called in this process (the installed console scripts
    # above and the colcon install run each executable as its own process)
    code, out, err = in_process.run_raw(exe, '--help')
    assert code == 0, err
    assert out.startswith(f'usage: {exe} ')


def test_console_script_in_the_environment():
    result = _run([str(BIN / 'model_demo'), '--duration', '0.2'])
    assert result.returncode == 0, result.stderr
    assert 'max relative energy drift' in result.stdout


@pytest.mark.parametrize('args, message', [
    (['no_such_exe'], "unknown executable 'no_such_exe'"),
    (['model_demo', '--duration', '-1'], '--duration must be a positive number'),
    (['model_demo', '--duration', 'soon'], "invalid float value: 'soon'"),
    (['model_demo', '--params-file', '/nonexistent.yaml'], 'cannot read parameter file'),
])
def test_bad_arguments_get_one_clear_line(in_process, args, message):
    code, _, err = in_process.run_raw(*args)
    assert code == 2
    assert message in err
    assert 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1


def test_python_m_runs_the_executable_in_its_own_process():
    # the one real process of the dispatch: its exit code and its one line
    result = _run([sys.executable, '-m', 'flma_ros', 'model_demo', '--duration', '-1'])
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]
    assert '--duration must be a positive number' in result.stderr


def test_a_tool_whose_reader_closed_the_pipe_ends_quietly_with_exit_1():
    # ``model_demo | head -1``, without the race: the pipe's read end is closed before the
    # tool writes, so its first print fails with EPIPE (Python ignores SIGPIPE)
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        result = subprocess.run([sys.executable, '-m', 'flma_ros', 'model_demo',
                                 '--duration', '0.1'], stdout=write_end,
                                stderr=subprocess.PIPE, text=True, timeout=600)
    finally:
        os.close(write_end)
    assert (result.returncode, result.stderr) == (1, '')


@pytest.mark.parametrize('name', ['model_demo', 'reproduce', 'analyze', 'design', 'sweep'])
def test_every_tool_ends_quietly_on_a_closed_pipe(name):
    module, function = EXECUTABLES[name].split(':')
    wrapped = getattr(getattr(importlib.import_module(module), function), '__wrapped__', None)
    assert wrapped is not None and wrapped.__qualname__ == 'main', f'{name} is not wrapped'


def _requirements(name):
    """Return the distribution names a requirements file lists (``name[extra]==version``)."""
    names = []
    for line in (REPO / name).read_text().splitlines():
        line = line.split('#')[0].strip()
        if line:
            names.append(re.split(r'[\[=<>!~ ;]', line, maxsplit=1)[0])
    return names


def _missing(names):
    out = []
    for name in names:
        try:
            metadata.version(name)
        except metadata.PackageNotFoundError:
            out.append(name)
    return out


def test_every_run_time_requirement_is_installed():
    names = _requirements('requirements.txt')
    assert {'pin', 'mujoco', 'rosbags'} <= set(names)
    assert _missing(names) == []


def test_every_test_requirement_is_installed():
    # on CI (CI set) a missing test dependency fails here, instead of a test skipping
    # silently; elsewhere this test is skipped, naming what is missing
    names = _requirements('requirements-test.txt')
    assert {'scikit-fuzzy', 'hypothesis', 'pytest'} <= set(names)
    missing = _missing(names)
    if missing and not os.environ.get('CI'):
        pytest.skip(f'test dependencies not installed: {", ".join(missing)}')
    assert missing == []
