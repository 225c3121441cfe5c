"""Topic names, QoS profiles and the ``main`` shared by the nodes."""

import os
import sys
import time
from typing import Callable, List

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

JOINT_STATES = '/joint_states'
COMMANDS = '/effort_controller/commands'
REFERENCE = '/flma/reference'
TRACKING_ERROR = '/flma/tracking_error'
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'

#: The closed loop's topics lose nothing: reliable, keep all (a slow reader slows the loop).
LOOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
#: Outputs for people and tools.
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE)


class ConfigurationError(ValueError):
    """A bad parameter value at start-up."""


def make_executor():
    """
    Return rclpy's EventsExecutor where available, else a SingleThreadedExecutor.

    The EventsExecutor (rclpy.experimental) more than doubles the lockstep
    rate here; FLMA_EXECUTOR=single forces the classic executor.
    """
    if os.environ.get('FLMA_EXECUTOR', 'events') != 'single':
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


def spin_nodes(nodes: List, until: Callable[[], bool] = lambda: False,
               linger: float = 0.0) -> None:
    """Spin ``nodes`` on one executor until shutdown or ``until()``, then ``linger`` s more."""
    executor = make_executor()
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok() and not until():
            executor.spin_once(timeout_sec=0.1)
        if linger > 0.0 and rclpy.ok():
            end = time.monotonic() + linger
            while rclpy.ok() and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.02)
    finally:
        executor.shutdown(timeout_sec=0.5)


def run(name: str, factories: List[Callable[[], object]], until=None, linger: float = 0.0,
        after: Callable[[List], None] = None, description: str = '') -> int:
    """
    Run nodes as a ``main``: init, build each node, spin, always destroy and shut down.

    ``until(nodes)`` ends the spin; ``after(nodes)`` runs before the nodes are
    destroyed, also after Ctrl-C. A ConfigurationError (a bad parameter) ends
    the process with one line on stderr and exit code 2.
    """
    own_args = sys.argv[1:sys.argv.index('--ros-args')] if '--ros-args' in sys.argv \
        else sys.argv[1:]
    if own_args and own_args[0] in ('-h', '--help'):
        print(f'usage: {name} [--ros-args --params-file FILE -p NAME:=VALUE ...]\n\n'
              f'{description.strip()}')
        return 0
    if own_args:
        print(f'{name}: unexpected argument(s) {" ".join(own_args)}; '
              'parameters go after --ros-args', file=sys.stderr)
        return 2
    rclpy.init(args=sys.argv)
    nodes: List = []
    code = 0
    try:
        for factory in factories:
            nodes.append(factory())
        spin_nodes(nodes, (lambda: until(nodes)) if until else (lambda: False), linger)
    except ConfigurationError as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: B902
        # A callback that was publishing when SIGINT/SIGTERM shut the context down
        # fails with "context is invalid": that is the requested shutdown, not an error.
        if rclpy.ok():
            raise
    finally:
        if after is not None and code == 0 and nodes:
            after(nodes)
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return code
