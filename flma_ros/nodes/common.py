"""Topic names, QoS profiles and the ``main`` shared by the nodes."""

import gc
import os
import signal
import sys
import time
from typing import Callable, List

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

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
    """
    Spin ``nodes`` on one executor until SIGINT/SIGTERM or ``until()``, then wind down.

    Winding down: every node's ``stop()`` (no new output), ``linger`` more
    seconds of spinning so that what is already in flight is handled, and a
    wait until every reliable publisher's messages are acknowledged. A signal
    therefore loses nothing a publisher had sent.
    """
    stop = []
    previous = {sig: signal.signal(sig, lambda *_: stop.append(True))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    executor = make_executor()
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok() and not stop and not until():
            executor.spin_once(timeout_sec=0.1)
        for node in nodes:
            getattr(node, 'stop', lambda: None)()
        end = time.monotonic() + max(linger, 0.3)
        while rclpy.ok() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
        for node in nodes:
            for publisher in node.publishers:
                try:
                    publisher.wait_for_all_acked(Duration(seconds=1.0))
                except Exception:  # noqa: B902 - best effort while shutting down
                    pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        executor.shutdown(timeout_sec=0.5)


def run(name: str, factories: List[Callable[[], object]], until=None, linger: float = 0.0,
        after: Callable[[List], None] = None, description: str = '') -> int:
    """
    Run nodes as a ``main``: init, build each node, spin, always destroy and shut down.

    ``until(nodes)`` ends the spin; ``after(nodes)`` runs before the nodes are
    destroyed, also after SIGINT or SIGTERM. A ConfigurationError (a bad
    parameter) ends the process with one line on stderr and exit code 2.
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
    # our own SIGINT/SIGTERM handling (spin_nodes), so that shutdown can finish sending
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    nodes: List = []
    code = 0
    try:
        for factory in factories:
            nodes.append(factory())
        # what start-up allocated lives until the end: keep the collector off it, so that
        # its pauses during the loop stay short
        gc.collect()
        gc.freeze()
        spin_nodes(nodes, (lambda: until(nodes)) if until else (lambda: False), linger)
    except ConfigurationError as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if after is not None and code == 0 and nodes:
            after(nodes)
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return code
