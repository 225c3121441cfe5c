"""
Realtime at 1 kHz on a slow machine: three processes with busy loops beside them (issue 21).

Plant, controller and monitor as three processes (localhost discovery, the
packaged defaults: realtime, 1 kHz, prediction auto), ``--busy`` processes
spinning a CPU each beside them, for each eps: whether the loop diverged, how
many periods it braked (commands too old for the law, command timeouts), the
ticks the plant slipped and the time lost, the lag the plant measured (p99
over the last second at the end, and the largest), the controller's horizon
at the end, the residual delays applied, and the final errors the monitor
saw. Not in CI; the machine's load is part of the result (say it).
Usage: python bench/bench_slow_machine.py [--seconds S] [--busy N] [--eps 0.01,1]
       [--repeats N] [--json FILE]
"""

from datetime import datetime, timezone
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from flma_ros.tools.cli import ArgumentParser  # noqa: E402

#: a ROS_DOMAIN_ID the tests (1-100) and bench_network (101) do not use
DOMAIN = '102'


def _node(exe, *parameters):
    cmd = [sys.executable, '-m', 'flma_ros', exe, '--ros-args']
    for parameter in parameters:
        cmd += ['-p', parameter]
    return cmd


def _last_json(text):
    lines = [line for line in text.splitlines() if line.startswith('{')]
    return json.loads(lines[-1]) if lines else {}


def run(eps: float, seconds: float, busy: int) -> dict:
    """Run the loop once; return what the plant, the controller and the monitor reported."""
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        spinners = [subprocess.Popen([sys.executable, '-c', 'while 1: pass'])
                    for _ in range(busy)]
        pipes = {'stdout': subprocess.PIPE, 'stderr': subprocess.PIPE, 'text': True, 'env': env}
        controller = subprocess.Popen(_node('controller', f'controller.eps:={eps}'), **pipes)
        monitor = subprocess.Popen(_node('monitor', f'bag_path:={tmp}/bag'), **pipes)
        try:
            plant = subprocess.run(_node('plant', f'duration:={seconds}',
                                         'wait_for_subscribers:=2'),
                                   capture_output=True, text=True, env=env,
                                   timeout=20 * seconds + 120)
        finally:
            for proc in spinners:
                proc.kill()
                proc.wait()
            outputs = {}
            for name, proc in (('controller', controller), ('monitor', monitor)):
                proc.send_signal(2)
                outputs[name] = proc.communicate(timeout=60)[0]
    stats = _last_json(plant.stdout).get('plant', {})
    return {'eps': eps, 'busy': busy, 'load_before': load, 'code': plant.returncode,
            'plant': stats, 'controller': _last_json(outputs['controller']).get('controller', {}),
            'monitor': _last_json(outputs['monitor']).get('monitor', {})}


def row(result: dict) -> str:
    """Return one markdown row."""
    plant, monitor, ctrl = result['plant'], result['monitor'], result['controller']
    periods = max(plant.get('states_published', 1) - 1, 1)
    residuals = {int(k): v for k, v in plant.get('residual_delay_periods', {}).items()}
    late = sum(v for k, v in residuals.items() if k > 0)
    diverged = 'yes' if plant.get('diverged') else 'no'
    return (f"| {result['eps']:g} | {result['busy']} | {result['load_before']:.1f} | "
            f"{diverged} (exit {result['code']}) | "
            f"{100 * plant.get('periods_braked', 0) / periods:.1f} % "
            f"({plant.get('commands_too_old', 0)} too old) | "
            f'{100 * late / periods:.1f} % (max {max(residuals, default=0)}) | '
            f"{plant.get('ticks_slipped')} ({plant.get('slipped_s', 0):.1f} s) | "
            f"{plant.get('answer_lag_p99')} / {plant.get('answer_lag_max')} | "
            f"{ctrl.get('horizon')} | {monitor.get('output_error_final', float('nan')):.1e} / "
            f"{monitor.get('eta_final', float('nan')):.1e} | {monitor.get('states_lost')} |")


def main(argv=None) -> int:
    """Run every eps (repeats interleaved) and print the table."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=30.0, help='simulated seconds (30)')
    parser.add_argument('--busy', type=int, default=1, help='busy loops beside the loop (1)')
    parser.add_argument('--eps', default='0.01,1', help='eps values, comma-separated')
    parser.add_argument('--repeats', type=int, default=1, help='runs per eps (1)')
    parser.add_argument('--json', metavar='FILE', help='also write every result to FILE')
    args = parser.parse_args(argv)
    print(f'{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} CPUs, '
          f'{args.seconds:g} s at 1 kHz per run', flush=True)
    results = []
    for _ in range(args.repeats):
        for eps in (float(e) for e in args.eps.split(',')):
            results.append(run(eps, args.seconds, args.busy))
            print(row(results[-1]), file=sys.stderr, flush=True)
    print('| eps | busy loops | load before | diverged | braked (refused) | periods on an older '
          'command (largest residual delay) | ticks slipped (time lost) | lag p99 / max '
          '[periods] | horizon at the end | final max abs(sigma - y) / abs(theta - y) | '
          'monitor lost |')
    print('| --- |' + ' --- |' * 10)
    for result in results:
        print(row(result))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
