"""Shared fixtures: an isolated DDS domain per test, and processes that are always stopped."""

import itertools
import os
from pathlib import Path
import signal
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config' / 'flma.yaml'
# Each test that talks DDS gets its own domain (1..100), offset by the process id so
# that concurrent test runs on one machine are unlikely to share one.
_DOMAINS = itertools.count(os.getpid() % 50)
# rclpy used inside the test process itself stays on this machine too.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


@pytest.fixture
def ros_env():
    """Return an environment with a fresh ROS_DOMAIN_ID and localhost-only discovery."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(1 + next(_DOMAINS) % 100)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    return env


class Processes:
    """Start flma_ros executables; stop every one of them at teardown."""

    def __init__(self, env):
        self.env = env
        self.started = []

    def start(self, exe, *ros_args, params_file=CONFIG):
        cmd = [sys.executable, '-m', 'flma_ros', exe, '--ros-args']
        if params_file is not None:
            cmd += ['--params-file', str(params_file)]
        for arg in ros_args:
            cmd += ['-p', arg]
        proc = subprocess.Popen(cmd, env=self.env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        self.started.append(proc)
        return proc

    @staticmethod
    def stop(proc, sig=signal.SIGINT, timeout=20.0):
        """Signal a process and return (returncode, stdout, stderr)."""
        if proc.poll() is None:
            proc.send_signal(sig)
        out, err = proc.communicate(timeout=timeout)
        return proc.returncode, out, err

    def close(self):
        for proc in self.started:
            if proc.poll() is None:
                proc.kill()
            try:
                proc.communicate(timeout=10)
            except (subprocess.TimeoutExpired, ValueError):
                pass


@pytest.fixture
def processes(ros_env):
    procs = Processes(ros_env)
    yield procs
    procs.close()
