"""
Benchmark the nodes over DDS (separate processes, localhost, a private domain).

1. Baseline: a bare rclpy ping-pong between two processes (round trips/s).
2. Lockstep: plant, controller and monitor (recording a bag) as three
   processes, and as ``bringup`` in one process: steps/s.
3. Realtime at 1 kHz for ``--realtime`` seconds, three processes with the
   monitor recording, side by side: the first version's settings (every
   command one period late, the default scheduler) and the new ones (the
   synchronous cycle with ``command_deadline`` 0.8 ms, SCHED_FIFO 50 for the
   plant and the controller): state-to-command latency (from the publication
   of a state to the arrival of the command that answers it) p50/p99, tick
   lateness, and the periods whose command acted later than the mode's own
   delay (0 with a deadline, 1 without).

The runs use localhost discovery, with which rmw_fastrtps (Jazzy) sets Fast
DDS's transports itself, shared memory and UDPv4, whatever
FASTDDS_BUILTIN_TRANSPORTS says.

Usage: python bench/bench_nodes.py [--lockstep-seconds S] [--realtime S]
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

from flma_ros.tools.cli import ArgumentParser

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config' / 'flma.yaml'


def _pingpong(role: str, seconds: float) -> int:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    node = rclpy.create_node(f'bench_{role}')
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    out_topic, in_topic = ('/bench/ping', '/bench/pong') if role == 'ping' else \
        ('/bench/pong', '/bench/ping')
    pub = node.create_publisher(Float64MultiArray, out_topic, qos)
    count = [0]
    msg = Float64MultiArray(data=[0.0] * 4)

    def echo(_):
        count[0] += 1
        pub.publish(msg)

    node.create_subscription(Float64MultiArray, in_topic, echo, qos)
    try:
        if role == 'ping':
            while pub.get_subscription_count() == 0 or node.count_publishers(in_topic) == 0:
                rclpy.spin_once(node, timeout_sec=0.05)
            time.sleep(0.5)
            start = time.monotonic()
            pub.publish(msg)
            while time.monotonic() - start < seconds:
                rclpy.spin_once(node, timeout_sec=0.1)
            print(json.dumps({'round_trips_per_s': count[0] / (time.monotonic() - start)}))
        else:
            end = time.monotonic() + seconds + 30
            while time.monotonic() < end and rclpy.ok():
                rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _env():
    """Return the runs' environment: a private domain, localhost discovery."""
    return dict(os.environ, ROS_DOMAIN_ID=str(190 + os.getpid() % 10),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def _start(args, env):
    return subprocess.Popen([sys.executable, *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _node(exe, *params):
    args = ['-m', 'flma_ros', exe, '--ros-args', '--params-file', str(CONFIG)]
    for p in params:
        args += ['-p', p]
    return args


def _last_json(text):
    return json.loads([line for line in text.splitlines() if line.startswith('{')][-1])


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(2)
    for p in procs:
        try:
            p.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()


def pingpong(seconds, env):
    """Return round trips per second between two bare rclpy processes."""
    pong = _start([__file__, '--role', 'pong', '--seconds', str(seconds)], env)
    ping = _start([__file__, '--role', 'ping', '--seconds', str(seconds)], env)
    out, _ = ping.communicate(timeout=seconds + 60)
    _stop([pong])
    return _last_json(out)['round_trips_per_s']


#: the realtime settings compared: (name, parameters of the plant and the controller)
REALTIME = (
    ('first version: one period late, default scheduler', ('command_deadline:=0.0',)),
    ('synchronous cycle, deadline 0.8 ms, default scheduler', ()),
    ('synchronous cycle, deadline 0.8 ms, SCHED_FIFO 50', ('realtime_priority:=50',)),
)


def three_processes(mode, seconds, env, bag, loop=()):
    """Run plant, controller and monitor; return the plant's statistics."""
    controller = _start(_node('controller', 'controller.eps:=1.0' if mode == 'realtime'
                              else 'controller.eps:=0.01', *loop), env)
    monitor = _start(_node('monitor', f'bag_path:={bag}'), env)
    plant = _start(_node('plant', f'mode:={mode}', f'duration:={seconds}',
                         'wait_for_subscribers:=2', *loop), env)
    out, err = plant.communicate(timeout=seconds * 5 + 120)
    _stop([controller, monitor])
    if plant.returncode != 0:
        raise RuntimeError(err)
    return _last_json(out)['plant']


def bringup(seconds, env, bag):
    """Run bringup in lockstep; return the plant's statistics."""
    proc = _start(_node('bringup', 'mode:=lockstep', f'duration:={seconds}',
                        f'bag_path:={bag}'), env)
    out, err = proc.communicate(timeout=seconds * 5 + 120)
    if proc.returncode != 0:
        raise RuntimeError(err)
    return json.loads(out[out.index('{'):])['plant']


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--role', choices=('ping', 'pong'), help=argparse.SUPPRESS)
    parser.add_argument('--seconds', type=float, default=5.0, help=argparse.SUPPRESS)
    parser.add_argument('--lockstep-seconds', type=float, default=10.0,
                        help='simulated seconds of the lockstep runs (default 10)')
    parser.add_argument('--realtime', type=float, default=60.0,
                        help='seconds of the realtime run (default 60)')
    args = parser.parse_args(argv)
    if args.role:
        return _pingpong(args.role, args.seconds)
    env = _env()
    with tempfile.TemporaryDirectory() as tmp:
        baseline = pingpong(5.0, env)
        lock3 = three_processes('lockstep', args.lockstep_seconds, env, Path(tmp) / 'a')
        lock1 = bringup(args.lockstep_seconds, env, Path(tmp) / 'b')
        real = [three_processes('realtime', args.realtime, env, Path(tmp) / f'c{i}', loop)
                for i, (_, loop) in enumerate(REALTIME)]
    print('Fast DDS transports: shared memory and UDPv4 (rmw_fastrtps, localhost discovery)')
    print()
    print('| run | result | target |')
    print('| --- | --- | --- |')
    print(f'| bare rclpy ping-pong, 2 processes | {baseline:.0f} round trips/s | (baseline) |')
    for name, stats in (('lockstep, 3 processes, monitor recording', lock3),
                        ('lockstep, bringup (1 process), monitor recording', lock1)):
        rate = stats['steps_per_s']
        print(f'| {name} | {rate:.0f} steps/s = {rate / 1000:.2f}x real time, '
              f'{rate / baseline:.2f}x the ping-pong | >= 1500 steps/s |')
    print()
    print(f'Realtime at 1 kHz, {args.realtime:g} s, three processes, the monitor recording '
          '(eps = 1):')
    print()
    print('| settings | latency p50 / p99 | tick lateness p50 / p99 / max | periods acting '
          'late | targets |')
    print('| --- | --- | --- | --- | --- |')
    for (name, loop), stats in zip(REALTIME, real):
        nominal = 1 if 'command_deadline:=0.0' in loop else 0
        periods = max(sum(stats['delay_periods'].values()), 1)
        late = sum(v for k, v in stats['delay_periods'].items() if int(k) > nominal)
        print(f"| {name} | {stats['latency_ms_p50']:.2f} / {stats['latency_ms_p99']:.2f} ms | "
              f"{stats['tick_lateness_ms_p50']:.2f} / {stats['tick_lateness_ms_p99']:.2f} / "
              f"{stats['tick_lateness_ms_max']:.1f} ms | {late} of {periods} "
              f'({100.0 * late / periods:.2f} %) | p99 < 0.7 ms, < 0.1 % |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
