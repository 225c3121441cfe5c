"""
Benchmark control_node: its realtime cycle at 1 kHz with the monitor recording.

1. Baseline: the bare rclpy ping-pong of bench_nodes.py (round trips/s).
2. control_node, realtime at 1 kHz for ``--seconds`` (default 60), Fig. 2's
   law (eps = 0.01), the cycle on SCHED_FIFO 50, the monitor recording a
   bag: cycles over budget (ended more than a period after they were due),
   cycle time p50/p99/max, tick lateness, slips, and the states in the bag
   against those published; then the same beside one busy loop
   (``python -c 'while 1: pass'``); and once with ``engine: mujoco`` (its
   period is integrated in C: the cycle's own cost without Python's RK4),
   once with the monitor at ``nice: 0`` (its default 5 gives the loop the CPU
   first, and loses states when the machine is short of it).
3. Why the cycle has a process of its own: the same cycle with the thread
   that publishes in one interpreter (``--in-one-process``), and the cycle
   alone, for ``--gil-seconds`` each, the monitor recording.

Targets (issue 21): < 0.1 % over budget, cycle time p99 < 0.3 ms, every
state in the bag; beside a busy loop < 1 % over budget and no divergence.
Run as root for SCHED_FIFO. Usage: python bench/bench_control_node.py
[--seconds S] [--gil-seconds S]
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time

from bench_nodes import _env, _last_json, _node, _start, _stop, pingpong
from flma_ros.tools.cli import ArgumentParser

PERIOD_NS = 1_000_000


def control_node(seconds, env, bag, engine='model', nice=5):
    """Run the node (realtime, 1 kHz, FIFO 50) and a monitor; return both summaries."""
    monitor = _start(_node('monitor', f'bag_path:={bag}', f'nice:={nice}'), env)
    node = _start(_node('control_node', f'duration:={seconds}', 'realtime_priority:=50',
                        'wait_for_subscribers:=1', 'start_delay:=2.0', f'engine:={engine}'),
                  env)
    out, err = node.communicate(timeout=seconds * 5 + 180)
    _until_quiet(bag)                      # the monitor works off what it still holds
    monitor.send_signal(2)
    monitor_out, _ = monitor.communicate(timeout=120)
    if node.returncode not in (0, 1):
        raise RuntimeError(err)
    return _last_json(out)['control_node'], _last_json(monitor_out)['monitor']


def _until_quiet(bag, quiet=3.0, limit=120.0):
    """Wait until the bag has not grown for ``quiet`` seconds (at most ``limit``)."""
    end, last, since = time.monotonic() + limit, -1, time.monotonic()
    while time.monotonic() < end and time.monotonic() - since < quiet:
        size = sum(f.stat().st_size for f in Path(bag).rglob('*') if f.is_file())
        if size != last:
            last, since = size, time.monotonic()
        time.sleep(0.5)


def in_one_process(seconds, alone):
    """
    Run the cycle at 1 kHz (FIFO 50) in this process, with the publishing thread beside it.

    What control_node would be without a process of its own: the cycle, a
    RecordPublisher on a thread of the same interpreter, and an executor.
    ``alone``: the cycle without the other threads. Prints the statistics.
    """
    from flma_ros.loop.cycle import ControlCycle
    from flma_ros.loop.hardware import SimulatedHardware
    from flma_ros.loop.records import Records
    from flma_ros.loop.setup import control_setup
    from flma_ros.params import node_defaults
    setup = control_setup(node_defaults('control_node').with_values({'duration': seconds}))
    plant = setup.plant
    hardware = SimulatedHardware(plant.engine, plant.period, plant.initial_position,
                                 plant.initial_velocity)
    available = threading.Event()
    records = Records(4096, len(plant.joint_names), notify=available.set)
    cycle = ControlCycle(hardware, setup.law, records, PERIOD_NS)
    done = []
    if not alone:
        import rclpy
        from flma_ros.ros.record_publisher import RecordPublisher
        from flma_ros.ros.runtime import make_executor
        rclpy.init()
        node = rclpy.create_node('control_node')
        node.create_timer(0.2, lambda: None)

        def wait(timeout):
            available.wait(timeout)
            available.clear()
        output = RecordPublisher(node, records, wait, lambda: bool(done), plant.joint_names)
        executor = make_executor()
        executor.add_node(node)
        threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.1)
                                         for _ in iter(lambda: bool(done), True)],
                         daemon=True).start()
        while output.state_pub.get_subscription_count() < 1:
            time.sleep(0.05)
        time.sleep(2.0)
        output.start()
    thread = threading.Thread(target=cycle.run_realtime)
    thread.start()
    os.sched_setscheduler(thread.native_id, os.SCHED_FIFO, os.sched_param(50))
    thread.join()
    done.append(True)
    stats = {'cycles': cycle.counters.cycles, 'over_budget': cycle.counters.over_budget,
             'slips': cycle.counters.slips}
    stats.update(cycle.cycle_time.summary('cycle_time'))
    stats.update(cycle.lateness.summary('tick_lateness'))
    print(json.dumps(stats), flush=True)
    os._exit(0)


def one_process(seconds, env, bag, alone):
    """Run ``in_one_process`` as a process, the monitor recording; return its statistics."""
    monitor = _start(_node('monitor', f'bag_path:={bag}'), env)
    proc = _start([__file__, '--in-one-process', str(seconds)] + (['--alone'] if alone else []),
                  env)
    out, err = proc.communicate(timeout=seconds * 5 + 180)
    _stop([monitor])
    if proc.returncode != 0:
        raise RuntimeError(err)
    return _last_json(out)


def busy_loop():
    """Start one busy loop beside the run; the caller stops it by its pid."""
    return subprocess.Popen([sys.executable, '-c', 'while 1: pass'])


def _row(name, load, stats, summary=None):
    cycles = max(stats['cycles'], 1)
    over = 100.0 * stats['over_budget'] / cycles
    row = (f"| {name} | {load:.1f} | {stats['over_budget']} of {cycles} ({over:.3f} %) | "
           f"{stats['cycle_time_ms_p50']:.2f} / {stats['cycle_time_ms_p99']:.2f} / "
           f"{stats['cycle_time_ms_max']:.2f} ms | {stats['tick_lateness_ms_p99']:.2f} / "
           f"{stats['tick_lateness_ms_max']:.2f} ms | {stats['slips']} |")
    if summary is None:
        return row + ' - | - |'
    published, recorded = stats['states_published'], summary['messages']['/joint_states']
    return row + (f" {recorded} of {published} (lost {summary['states_lost']}, dropped "
                  f"{stats['states_dropped']}) | {'yes' if stats['diverged'] else 'no'} |")


def main(argv=None) -> int:
    """Run the benchmark and print the tables."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=60.0,
                        help='seconds of each control_node run (default 60)')
    parser.add_argument('--gil-seconds', type=float, default=20.0,
                        help='seconds of each run of the cycle in one process (default 20)')
    parser.add_argument('--in-one-process', type=float, help=argparse.SUPPRESS)
    parser.add_argument('--alone', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.in_one_process:
        return in_one_process(args.in_one_process, args.alone)
    env = _env()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        baseline = pingpong(5.0, env)
        for busy in (False, True):
            beside = busy_loop() if busy else None
            try:
                where = ', one busy loop beside' if busy else ''
                runs = [(f'control_node{where}', {})]
                if not busy:
                    runs += [('control_node, engine mujoco', {'engine': 'mujoco'}),
                             ('control_node, the monitor at nice 0', {'nice': 0})]
                for i, (name, options) in enumerate(runs):
                    load = os.getloadavg()[0]
                    stats, summary = control_node(args.seconds, env, Path(tmp) / f'a{busy}{i}',
                                                  **options)
                    rows.append(_row(name, load, stats, summary))
                for alone in (False, True):
                    name = 'the cycle alone in a process' if alone else \
                        'the cycle and the publishing thread in one process'
                    load = os.getloadavg()[0]
                    rows.append(_row(f'{name}{where}', load, one_process(
                        args.gil_seconds, env, Path(tmp) / f'b{busy}{alone}', alone)))
            finally:
                if beside is not None:
                    beside.kill()
                    beside.wait()
    print(f'bare rclpy ping-pong, 2 processes: {baseline:.0f} round trips/s (baseline); '
          f'load average {os.getloadavg()[0]:.1f} at the end')
    print()
    print('| run (1 kHz, FIFO 50, monitor recording) | load average | cycles over budget | '
          'cycle time p50 / p99 / max | tick lateness p99 / max | slips | states in the bag | '
          'diverged |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    print('\n'.join(rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
