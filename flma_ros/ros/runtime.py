"""
The ``main`` every node executable shares: process set-up, the executor, spin, wind down.

Process-wide choices are made here, in ``run``, and nowhere in a library
object: the Fast DDS transport and default profile in the environment, the
garbage collector frozen and switched off after start-up (the nodes collect
at moments of their choosing: ``flma_ros.ros.scheduling.CollectorSchedule``),
stderr held back while rcl parses the command line.
"""

import gc
import math
import os
import re
import signal
import sys
import time
from typing import Callable, List, Optional, Sequence

from flma_ros.params import main_help, share_directory
from flma_ros.ros import node as base
from flma_ros.ros.node import ConfigurationError
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

#: Fast DDS's transport for this package's processes unless FASTDDS_BUILTIN_TRANSPORTS
#: says otherwise: over its shared memory a reader stalled for 1 s is cut off, and its
#: writers block for about 2 s re-opening its port (see README, "Reliability"). rmw_fastrtps
#: takes the variable with subnet discovery only: with LOCALHOST it sets shared memory and
#: UDPv4 itself.
BUILTIN_TRANSPORTS = 'UDPv4'
#: the package's Fast DDS profile (config/, installed to share/flma_ros/config/): a lost
#: sample is noticed and repaired within a control period (docs/network.md)
PROFILE = 'fastdds_loop.xml'
#: where Fast DDS looks for its default profiles: 2.x (Jazzy), then 3.x
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')

#: winding down: a node that received something less than QUIET seconds ago is still busy,
#: and is given up to DRAIN_LIMIT seconds to work off what it had queued
QUIET = 0.3
DRAIN_LIMIT = 10.0
#: winding down: seconds a node waits for its readers to acknowledge what it sent; longer
#: than Fast DDS's heartbeat period (3 s), after which a reader that lost a datagram asks
#: for it again
ACK_WAIT = 4.0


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
            try:
                executor.spin_once(timeout_sec=0.1)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as err:  # noqa: B902 - a peer's fault never takes the loop down
                nodes[0].get_logger().error(f'a callback failed and was skipped: {err!r}'[:300],
                                            throttle_duration_sec=1.0)
        for node in nodes:
            getattr(node, 'stop', lambda: None)()
        # handle what is in flight; a node still receiving (a monitor working off its
        # backlog) is given up to DRAIN_LIMIT seconds, until it has been quiet for QUIET
        start = time.monotonic()
        end = start + max(linger, 0.3)
        while rclpy.ok():
            now = time.monotonic()
            draining = any(getattr(node, 'quiet_for', lambda: math.inf)() < QUIET
                           for node in nodes)
            if now >= end and not (draining and now - start < DRAIN_LIMIT):
                break
            executor.spin_once(timeout_sec=0.02)
        deadline = time.monotonic() + ACK_WAIT
        for node in nodes:
            for publisher in node.publishers:
                try:
                    left = max(deadline - time.monotonic(), 0.0)
                    publisher.wait_for_all_acked(Duration(seconds=left))
                except Exception:  # noqa: B902 - best effort while shutting down
                    pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        executor.shutdown(timeout_sec=0.5)


def ros_argument_problem(err: Exception) -> str:
    """Return rcl's complaint about the command line as one line, without source locations."""
    text = ' '.join(str(err).split())
    text = re.sub(r'^failed to initialize rcl: ', '', text)
    text = re.sub(r',? at /\S+:\d+', '', text).rstrip(' ,.')
    if 'parameter override rule' in text:
        text += ' (write -p name:=value)'
    return text


def set_process_defaults() -> None:
    """
    Make the process-wide choices of a node executable, before rclpy starts.

    Fast DDS's transport is ``BUILTIN_TRANSPORTS`` unless the environment chose
    one (rmw_fastrtps honours it with subnet discovery; with LOCALHOST it
    chooses shared memory and UDPv4 itself). Its default profiles are the
    package's ``config/fastdds_loop.xml`` (``PROFILE``) unless the environment
    names a file: ``FASTRTPS_DEFAULT_PROFILES_FILE`` is what Fast DDS 2.14
    (Jazzy) reads, ``FASTDDS_DEFAULT_PROFILES_FILE`` what Fast DDS 3 reads;
    either set, even empty (Fast DDS's own defaults), leaves the choice alone.
    """
    os.environ.setdefault('FASTDDS_BUILTIN_TRANSPORTS', BUILTIN_TRANSPORTS)
    if not any(name in os.environ for name in PROFILE_VARIABLES):
        profile = share_directory() / 'config' / PROFILE
        if profile.is_file():
            os.environ[PROFILE_VARIABLES[0]] = str(profile)


def init(argv: Sequence[str]) -> Optional[str]:
    """
    Initialise rclpy with ``argv``; return None, or what is wrong with the ROS arguments.

    rcl reports a malformed argument itself on stderr as well; that line is
    held back (file descriptor 2 points to /dev/null meanwhile) so that the
    user reads one line, ours.
    """
    saved = os.dup(2)
    try:
        with open(os.devnull, 'w') as devnull:
            os.dup2(devnull.fileno(), 2)
            try:
                # our own SIGINT/SIGTERM handling (spin_nodes) lets shutdown finish sending
                rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
            except Exception as err:  # noqa: B902 - rcl raises RCLError for any bad argument
                return ros_argument_problem(err)
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return None


def run(name: str, factories: List[Callable[[], object]], args: Optional[Sequence[str]] = None,
        until=None, linger: float = 0.0, after: Callable[[List], None] = None,
        description: str = '', nodes: Sequence[str] = ()) -> int:
    """
    Run nodes as a ``main``: init, build each node, spin, always destroy and shut down.

    ``args`` is the whole command line (``sys.argv`` when None), as rclpy.init
    takes it. ``until(nodes)`` ends the spin; ``after(nodes)`` runs before the
    nodes are destroyed, also after SIGINT or SIGTERM. A bad argument or
    parameter ends the process with one line on stderr and exit code 2;
    ``--help`` lists the parameters of ``nodes`` (settings node names).
    """
    argv = list(sys.argv if args is None else args)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if own and own[0] in ('-h', '--help'):
        print(main_help(name, description, nodes), end='')
        return 0
    if own:
        print(f'{name}: unexpected argument(s) {" ".join(own)}; parameters go after --ros-args '
              '(see --help)', file=sys.stderr)
        return 2
    base.COMMAND_LINE[:] = base.command_line_parameters(argv)
    try:
        return _init_and_spin(name, factories, argv, until, linger, after)
    finally:
        base.COMMAND_LINE.clear()       # this main's rules: a later main in-process starts clean


def _init_and_spin(name, factories, argv, until, linger, after) -> int:
    """Init rclpy, build the nodes, spin them, destroy them and shut down (run's body)."""
    set_process_defaults()
    problem = init(argv)
    if problem is not None:
        print(f'{name}: {problem}', file=sys.stderr)
        return 2
    built: List = []
    code = 0
    try:
        for factory in factories:
            built.append(factory())
        # what start-up allocated lives until the end: keep the collector off it, and run it
        # only where the loops choose (CollectorSchedule), so that its pauses stay short
        gc.collect()
        gc.freeze()
        gc.disable()
        spin_nodes(built, (lambda: until(built)) if until else (lambda: False), linger)
    except ConfigurationError as err:
        print(f'{name}: {err}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if after is not None and code == 0 and built:
            after(built)
        for node in reversed(built):
            node.destroy_node()
        rclpy.try_shutdown()
        gc.enable()
    return code
