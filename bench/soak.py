"""
Soak: the loop at 1 kHz in realtime with the monitor recording, for ``--minutes``.

Prints the resident memory of each process at the start and the end, the
state-to-command latency p99 per minute, and whether every state the plant
published is in the bag. Targets: memory growth < 5 MB, no growth in
latency, no message lost. With ``--faults``, every minute a third reader of
/joint_states is killed (SIGKILL) and the controller is restarted (SIGKILL,
then started again), as issue 11 asks.

Usage: python bench/soak.py [--minutes 10] [--faults]
"""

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


def rss_mb(pid: int) -> float:
    """Return the resident set size of a process in MB."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def _start(exe, *params, env):
    args = [sys.executable, '-m', 'flma_ros', exe, '--ros-args', '--params-file', str(CONFIG)]
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def main(argv=None) -> int:
    """Run the soak and print the figures."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--faults', action='store_true',
                        help='every minute, kill a third reader and restart the controller')
    args = parser.parse_args(argv)
    seconds = args.minutes * 60.0
    env = dict(os.environ, ROS_DOMAIN_ID=str(180 + os.getpid() % 10),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    from flma_ros.bag.reader import read_run
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'bag'
        procs = {'controller': _start('controller', 'controller.eps:=1.0', env=env),
                 'monitor': _start('monitor', f'bag_path:={bag}', env=env),
                 'plant': _start('plant', f'duration:={seconds}', 'wait_for_subscribers:=2',
                                 env=env)}
        time.sleep(30.0)                       # after start-up and imports settle
        start = {name: rss_mb(p.pid) for name, p in procs.items()}
        reader, faults, next_fault = None, 0, time.monotonic() + 30.0
        while procs['plant'].poll() is None:
            end = {name: rss_mb(p.pid) for name, p in procs.items() if p.poll() is None}
            if args.faults and reader is None:
                reader = subprocess.Popen([sys.executable, str(REPO / 'test' / 'reader.py')],
                                          env=env, stdout=subprocess.DEVNULL)
            if args.faults and time.monotonic() >= next_fault:
                reader.kill()
                reader.wait()
                reader = None
                procs['controller'].kill()
                procs['controller'].wait()
                procs['controller'] = _start('controller', 'controller.eps:=1.0', env=env)
                faults += 1
                next_fault += 60.0
            time.sleep(5.0)
        if reader is not None:
            reader.kill()
            reader.wait()
        out, _ = procs['plant'].communicate()
        stats = json.loads([x for x in out.splitlines() if x.startswith('{')][-1])['plant']
        for name in ('controller', 'monitor'):
            procs[name].send_signal(2)
            procs[name].communicate(timeout=60)
        recorded = read_run(bag).t.size
    print('| process | RSS after 30 s | RSS at the end | growth |')
    print('| --- | --- | --- | --- |')
    for name in procs:
        if name in end:
            print(f'| {name} | {start[name]:.1f} MB | {end[name]:.1f} MB | '
                  f'{end[name] - start[name]:+.1f} MB |')
    print()
    p99 = ', '.join(f'{v:.2f}' for v in stats['latency_ms_p99_per_minute'])
    print(f'latency p99 per minute [ms]: {p99}')
    late = sum(v for k, v in stats['delay_periods'].items() if int(k) > 0)
    print(f"states published {stats['states_published']}, in the bag {recorded}, "
          f"lost {stats['states_published'] - recorded}; missed deadlines "
          f"{stats['missed_deadlines']}, periods acting late {late}, diverged "
          f"{stats['diverged']}; faults injected {faults} (reader killed and controller "
          'restarted each time)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
