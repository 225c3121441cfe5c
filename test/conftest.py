"""Shared fixtures: an isolated DDS domain per test, and processes that are always stopped."""

from contextlib import suppress
import fcntl
import gc
import itertools
import os
from pathlib import Path
import resource
import signal
import subprocess
import sys
import tempfile
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config' / 'flma.yaml'
# Each test that talks DDS gets its own domain (1..100), offset by the process id so
# that concurrent test runs on one machine are unlikely to share one.
_DOMAINS = itertools.count(os.getpid() % 50)
# rclpy used inside the test process itself stays on this machine too.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


#: modules whose every test takes minutes (the reproduction re-run)
SLOW_MODULES = ('test_reproduce',)
#: single tests of other modules that take more than ~5 s of CPU on this kind of machine
#: (test_package's colcon builds and its run of every installed console script)
SLOW_TESTS = ('test_package.py::test_colcon', 'test_package.py::test_ros2_run',
              'test_package.py::test_installed_', 'test_package.py::test_console_script',
              'test_package.py::test_the_installed_console_scripts',
              'test_design.py::test_flma_', 'test_n_joints.py::test_lqr_linearization_of_arm7',
              'test_control.py::test_computed_torque_tracks_a_sinusoid',
              'test_control.py::test_fuzzy_without_gravity_compensation',
              'test_control.py::test_baselines_reach_the_set_point[fuzzy]',
              'test_n_joints.py::test_computed_torque_pd_on_arm7',
              'test_engines.py::test_mujoco_disturbance_injection_is_second_order',
              'test_analysis.py::test_csv_is_named_after_the_bag',
              'test_analysis.py::test_every_output_is_on_the_time_base',
              'test_sweep.py::test_a_study_killed_half_way',
              'test_sweep.py::test_a_local_cluster_runs_the_study',
              'test_sweep.py::test_scheduler_sends',
              # more than 5 s in make check on the loaded machine (issue 20), and the linters
              # (make lint runs them alone)
              'test_control.py::test_closed_loop_drives_sigma_to_the_reference',
              'test_control.py::test_baselines_reach_the_set_point[lqr]',
              'test_control.py::test_baselines_reach_the_set_point[pd]',
              'test_control.py::test_sliding_mode_reaches_in_finite_time',
              'test_prediction.py::test_an_inexact_model_is_corrected_by_the_innovation',
              'test_prediction.py::test_predicting_over_the_transport_delay_equals_the_delay_'
              'free_loop[12]',
              'test_simulation.py::test_continuous_loop_under_the_disturbance',
              'test_simulation.py::test_model_uncertainty_and_effort_limit',
              'test_analysis.py::test_info_prints_what_ros2_bag_info_would',
              'test_flake8.py::', 'test_pep257.py::')


#: modules whose tests share one costly run or build (a module-scoped fixture, a cache of
#: written bags): ``make test`` keeps each on one worker (``--dist loadgroup``), so that
#: it is made once, not once per worker
SHARED_RUN_MODULES = ('test_reproduce', 'test_design', 'test_package', 'test_analysis',
                      'test_sweep', 'test_model', 'test_n_joints', 'test_pinocchio_model')
#: fixtures shared by the tests of one module that use them (test_faults' refusing nodes)
SHARED_RUN_FIXTURES = ('refusing', 'module_env')
#: tests whose nodes run at SCHED_FIFO ``realtime_priority``: one at a time (one xdist group),
#: since two such loops on a 2-core machine leave the other processes, theirs included, too
#: little CPU (a plant that had ended its run did not exit in 120 s beside another)
SCHED_FIFO_TESTS = ('test_realtime.py::', 'test_control_node.py::',
                    'test_faults.py::test_a_monitor_that_falls_behind')


def pytest_collection_modifyitems(config, items):
    """
    Mark tests by what they need: ``dds``, ``network``, ``realtime``, ``slow``.

    Tests that share a module's run also get an ``xdist_group`` (the module's name); those
    at SCHED_FIFO all get one group, ``sched_fifo``.
    """
    for item in items:
        module = item.module.__name__
        fixtures = getattr(item, 'fixturenames', ())
        if any(name in item.nodeid for name in SCHED_FIFO_TESTS):
            item.add_marker(pytest.mark.xdist_group('sched_fifo'))
        elif module in SHARED_RUN_MODULES or any(name in fixtures
                                                 for name in SHARED_RUN_FIXTURES):
            item.add_marker(pytest.mark.xdist_group(module))
        if any(name in fixtures for name in DDS_FIXTURES) or module == 'test_network':
            item.add_marker(pytest.mark.dds)
        if module == 'test_network':
            item.add_marker(pytest.mark.network)
        if 'realtime' in item.nodeid:
            item.add_marker(pytest.mark.realtime)
        if module in SLOW_MODULES or any(name in item.nodeid for name in SLOW_TESTS):
            item.add_marker(pytest.mark.slow)


#: fixtures whose tests talk DDS (a module-scoped run claims its domain with ``module_env``)
DDS_FIXTURES = ('ros_env', 'module_env')


def claim_domain():
    """
    Return (domain, lock): a ROS_DOMAIN_ID in 1..100 no other test run on this machine holds.

    Every test run on the machine (other worktrees, other engineers) cycles through the
    same 100 domains; two runs that meet on one domain see each other's plants and
    controllers (foreign states, commands and publishers). The claim is an exclusive
    lock on a file per domain, held until ``lock`` is closed (or the process ends; the
    nodes it starts do not inherit it).
    """
    start = next(_DOMAINS)
    for i in range(100):
        domain = 1 + (start + i) % 100
        lock = open(Path(tempfile.gettempdir()) / f'flma_ros_test_domain_{domain}.lock', 'w')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        return domain, lock
    raise RuntimeError('every ROS_DOMAIN_ID 1..100 is in use by a test run on this machine')


def _domain_env():
    """Yield this process's environment on a claimed ROS_DOMAIN_ID, localhost discovery only."""
    domain, lock = claim_domain()
    # PYTHONFAULTHANDLER: a node that has to be aborted at teardown prints its threads' stacks
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONFAULTHANDLER='1')
    env.pop('ROS_STATIC_PEERS', None)
    yield env
    lock.close()


@pytest.fixture
def ros_env():
    """Return an environment with a fresh ROS_DOMAIN_ID and localhost-only discovery."""
    yield from _domain_env()


@pytest.fixture(scope='module')
def module_env():
    """
    Return ros_env's environment for a whole module: one run that serves several tests.

    Its domain is claimed for the module's lifetime (tests that use it share that run's
    nodes, and nothing else meets them there).
    """
    yield from _domain_env()


def ros_args(parameters, params_file=CONFIG) -> list:
    """Return ``--ros-args``, the parameter file (unless None) and ``-p`` for each parameter."""
    args = ['--ros-args'] + (['--params-file', str(params_file)] if params_file is not None
                             else [])
    for parameter in parameters:
        args += ['-p', parameter]
    return args


class InProcess:
    """Call an executable's ``main`` in the test process; return (exit code, stdout, stderr)."""

    def __init__(self, capfd):
        self.capfd = capfd

    def run(self, exe, *parameters, params_file=CONFIG):
        """Run ``exe`` as Processes.start starts it: the packaged parameters, ``-p`` for each."""
        return self.run_raw(exe, *ros_args(parameters, params_file))

    def run_raw(self, exe, *args):
        """Run ``python -m flma_ros exe args`` as a call (argparse's exit is its code)."""
        from flma_ros.__main__ import main
        # a node refused earlier in this process is freed first: rcl warns of a second node
        # of the same name ('Publisher already registered') while the first is alive
        gc.collect()
        self.capfd.readouterr()
        try:
            code = main([exe, *args])
        except SystemExit as exit_:
            code = exit_.code
        out, err = self.capfd.readouterr()
        return code, out, err


@pytest.fixture
def in_process(monkeypatch, capfd):
    """
    Return an InProcess caller on a domain of its own, the process restored afterwards.

    For refusals at start-up ("exit code 2, one line"): rclpy initialises and shuts down
    in this process, and a node may be created (on the claimed domain) before its
    settings are refused. Tests that start the real process keep one per executable.
    """
    from flma_ros.ros import node as base
    domain, lock = claim_domain()
    environ = dict(os.environ)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setattr(sys, 'argv', list(sys.argv))
    command_line = list(base.COMMAND_LINE)
    affinity, nice = os.sched_getaffinity(0), os.nice(0)
    scheduler = os.sched_getscheduler(0)
    yield InProcess(capfd)
    base.COMMAND_LINE[:] = command_line
    os.environ.clear()
    os.environ.update(environ)
    lock.close()
    # an executable refused in-process must not have changed how this process is scheduled
    assert (os.sched_getaffinity(0), os.nice(0), os.sched_getscheduler(0)) == \
        (affinity, nice, scheduler)


#: the DDS participant ids restarted nodes take, in turn (localhost discovery finds ids 0-31
#: only: rmw_fastrtps' maxInitialPeersRange); the first nodes of a test take 0, 1, ...
RESTART_PARTICIPANT_IDS = range(31, 23, -1)
PARTICIPANT_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
  <participant profile_name="restarted" is_default_profile="true">
    <rtps><participantID>{participant_id}</participantID></rtps>
  </participant>
</profiles></dds>
"""


class Processes:
    """Start flma_ros executables; stop every one of them at teardown."""

    def __init__(self, env):
        self.env = env
        self.started = []
        self._restart_ids = iter(RESTART_PARTICIPANT_IDS)
        self._profiles = tempfile.TemporaryDirectory(prefix='flma_ros_test_participants_')

    def start(self, exe, *parameters, params_file=CONFIG):
        """Start ``exe`` with the packaged parameter file and ``-p`` for each parameter."""
        return self.start_raw(exe, *ros_args(parameters, params_file))

    def restart(self, exe, *parameters, params_file=CONFIG):
        """
        Start ``exe`` again after a kill, as its own DDS participant: an id no node had.

        Fast DDS (2.14) gives a new participant the lowest free id, so a node started after
        one was killed takes the killed one's shared-memory ports, and a peer that still holds
        the old port (its check never marks a listener killed between two messages broken)
        writes into a segment nobody reads: docs/reliability.md, A restarted node over
        shared memory.
        """
        participant_id = next(self._restart_ids)
        profile = Path(self._profiles.name) / f'participant_{participant_id}.xml'
        profile.write_text(PARTICIPANT_PROFILE.format(participant_id=participant_id))
        env = dict(self.env, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
        return self.start_raw(exe, *ros_args(parameters, params_file), env=env)

    def start_raw(self, exe, *args, env=None):
        """Start ``exe`` (or a script path) with exactly these arguments."""
        cmd = [sys.executable] + ([exe] if exe.endswith('.py') else ['-m', 'flma_ros', exe])
        proc = subprocess.Popen(cmd + list(args), env=env or self.env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        self.started.append(proc)
        return proc

    @staticmethod
    def stop(proc, sig=signal.SIGINT, timeout=60.0):
        """
        Signal a process and return (returncode, stdout, stderr).

        The bound is for a node that never stops, not for a slow stop: within a killed
        peer's DDS lease a node's exit waits on Fast DDS (2 s per attempt at the dead
        peer's shared-memory port; up to 6.6 s measured on an idle machine), the likeliest
        cause of the two stops that took longer than 20 s on the loaded one
        (docs/reliability.md, A killed node over shared memory).
        """
        if proc.poll() is None:
            proc.send_signal(sig)
        out, err = proc.communicate(timeout=timeout)
        return proc.returncode, out, err

    def close(self):
        """
        Abort every process still running; print the end of its stderr and its stacks.

        pytest shows what a fixture's teardown printed with a failed test's report only:
        the nodes a failed test left running say what they were doing, down to the line
        each thread was in (SIGABRT makes Python's faulthandler print every thread's stack:
        ``PYTHONFAULTHANDLER`` is set in the nodes' environment).
        """
        for proc in self.started:
            running = proc.poll() is None
            if running:
                with suppress(ProcessLookupError):          # no core file in the clone
                    resource.prlimit(proc.pid, resource.RLIMIT_CORE, (0, 0))
                proc.send_signal(signal.SIGCONT)
                proc.send_signal(signal.SIGABRT)
            try:
                _, err = proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                _, err = proc.communicate()
            except ValueError:                                  # its output was read already
                continue
            if running:
                print(f'--- aborted at teardown: {" ".join(proc.args[1:])}\n'
                      f'{_last_lines_and_stacks(err or "")}')
        self._profiles.cleanup()


def _last_lines_and_stacks(err: str, lines: int = 12) -> str:
    """Return the last ``lines`` lines of a stderr before faulthandler's dump, and the dump."""
    before, dump_mark, dump = err.partition('Fatal Python error: Aborted')
    return '\n'.join(before.splitlines()[-lines:]) + ('\n' + dump_mark + dump if dump_mark else '')


@pytest.fixture
def processes(ros_env):
    procs = Processes(ros_env)
    yield procs
    procs.close()


class Peer:
    """An rclpy node in the test process, on the test's own domain and context."""

    def __init__(self, env):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(env['ROS_DOMAIN_ID']))
        self.node = rclpy.create_node('test_peer', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received = {}

    def listen(self, topic, msg_type, qos=100):
        self.received[topic] = []
        return self.node.create_subscription(msg_type, topic, self.received[topic].append, qos)

    def status(self, name):
        """Return the newest /diagnostics status called ``name`` and its values (or None, {})."""
        for msg in reversed(self.received.get('/diagnostics', [])):
            for status in msg.status:
                if status.name == name:
                    return status, {kv.key: kv.value for kv in status.values}
        return None, {}

    def spin(self, seconds, until=lambda: False):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            self.executor.spin_once(timeout_sec=0.02)

    def call(self, service_type, name, request, timeout=10.0, attempt=2.0):
        """
        Call a service; return its response, or None after ``timeout``.

        A request sent just after discovery can go before the server's reader has
        matched the client (DDS does not keep it): unanswered, it is sent again
        every ``attempt`` seconds.
        """
        client = self.node.create_client(service_type, name)
        assert client.wait_for_service(timeout_sec=timeout), name
        end = time.monotonic() + timeout
        while True:
            future = client.call_async(request)
            self.spin(min(attempt, max(end - time.monotonic(), 0.0)), future.done)
            if future.done() or time.monotonic() >= end:
                return future.result() if future.done() else None
            client.remove_pending_request(future)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def peer(ros_env):
    p = Peer(ros_env)
    yield p
    p.close()


@pytest.fixture(scope='module')
def module_processes(module_env):
    """Return Processes on the module's domain: started once, stopped after the module."""
    procs = Processes(module_env)
    yield procs
    procs.close()


@pytest.fixture(scope='module')
def module_peer(module_env):
    """Return a Peer on the module's domain, for the tests that share a module's run."""
    p = Peer(module_env)
    yield p
    p.close()


def controller_and_states(processes, peer, *params):
    """
    Start a controller; return it and a /joint_states publisher, matched both ways.

    The controller's commands and /diagnostics are volatile: what it sends before the
    peer's readers have matched its writers is lost, so the peer waits for those matches
    too, not only for the controller's reader of its states.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    controller = processes.start('controller', *params)
    readers = (peer.listen('/effort_controller/commands', Float64MultiArray),
               peer.listen('/diagnostics', DiagnosticArray))
    pub = peer.node.create_publisher(JointState, '/joint_states', 100)

    def matched():
        return pub.get_subscription_count() > 0 and all(r.get_publisher_count() > 0
                                                        for r in readers)

    peer.spin(30, matched)
    assert matched(), 'the controller and the test peer never matched'
    peer.spin(1.0)
    return controller, pub


def wait_until_the_monitor_hears_the_controller(peer, deadline=60.0):
    """
    Wait until the monitor's /diagnostics show the controller's settings (it has matched it).

    The plant starts once /joint_states has its readers and a command publisher exists;
    it cannot see whether the monitor has matched the controller's publishers yet, and on
    a loaded machine that match can come seconds later (the monitor then misses the
    first references and commands: see the report on issue 16). Tests that count what
    a separately started monitor records start the plant after this.
    """
    _wait_for_status_value(peer, 'flma_ros/monitor', 'method', deadline,
                           'the monitor never received the controller settings')


def wait_until_the_plant_hears_the_monitor(peer, deadline=60.0):
    """
    Wait until the plant's /diagnostics show the monitor's progress.

    A lockstep plant waits only for a monitor it has heard: on a loaded machine the
    progress publisher can match seconds after the monitor's reader of /joint_states.
    """
    _wait_for_status_value(peer, 'flma_ros/plant', 'monitor_progress', deadline,
                           "the plant never heard the monitor's progress")


def wait_until_the_monitor_has_the_end(peer, deadline=120.0):
    """
    Wait until the monitor's /diagnostics show the plant's final count (it has the end).

    A monitor short of CPU works off its backlog after the run; stopped before it has
    read the plant's announcement of the end, it cannot count the states it lost there.
    """
    _wait_for_status_value(peer, 'flma_ros/monitor', 'plant_published', deadline,
                           "the monitor never received the plant's final count")


def _wait_for_status_value(peer, name, key, deadline, failure):
    """Spin until the newest status ``name`` on /diagnostics has a ``key`` other than None."""
    from diagnostic_msgs.msg import DiagnosticArray
    if '/diagnostics' not in peer.received:
        peer.listen('/diagnostics', DiagnosticArray, 10_000)

    def heard():
        return peer.status(name)[1].get(key, 'None') != 'None'

    peer.spin(deadline, heard)
    assert heard(), failure
