"""
Benchmark the loop across hosts: plant, controller and monitor in three network namespaces.

Each node runs in its own network namespace, joined to the others by veth
links to a bridge (test/netlab.py), with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
and Fast DDS forced onto UDPv4. Faults on the plant's link, both directions:
packet loss (nftables, ``numgen random``) and, where the kernel has netem,
latency. Every run is compared with the same run on one machine (shared
memory, localhost discovery). The three hosts share this machine's CPUs.

1. Lockstep: steps/s with Fast DDS's defaults and with the package's profile
   (config/fastdds_loop.xml) at 0, 1 and 10 % loss; the plant re-sending the
   pending state sooner (command_timeout); other heartbeat periods; whether
   the recorded states equal the offline simulation (1e-9).
2. Realtime: missed deadlines, the delay commands acted with, tracking
   errors, at 1 kHz and 250 Hz (eps = 1), and the Fig. 2 scenario (eps = 0.01).
3. Which path the data took: packets on the plant's link per step, with UDP
   forced and with Fast DDS's default transports (shared memory).

Needs root (network namespaces) and the nft client (apt-get install nftables).
Usage: python bench/bench_network.py [--repeats N] [--duration S] [--realtime S]
       [--quick] [--only lockstep|realtime] [--match TEXT] [--json FILE]
"""

from datetime import datetime, timezone
import glob
import json
import math
import os
from pathlib import Path
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ElementTree

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'test'))

from flma_ros.tools.cli import ArgumentParser  # noqa: E402
from helpers import offline_fig2, read_bag, stamp  # noqa: E402
import netlab  # noqa: E402
import numpy as np  # noqa: E402

DDS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'
# one machine: localhost discovery on a domain the tests (1-100, test/conftest.py) do not use
DOMAIN = '101'
_OFFLINE = {}


def conditions() -> dict:
    """Return when and where the benchmark ran."""
    libs = sorted(glob.glob(os.path.join(sys.prefix, 'lib', 'libfastrtps.so.*.*.*')))
    nft = subprocess.run(['nft', '--version'], capture_output=True, text=True).stdout.strip() \
        if netlab.nft_unavailable() is None else 'none'
    return {'date': datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC'),
            'kernel': platform.release(), 'cpus': os.cpu_count(),
            'load_average': [round(x, 2) for x in os.getloadavg()],
            'fast_dds': libs[-1].rsplit('.so.', 1)[1] if libs else 'unknown', 'nft': nft}


def profile_variant(heartbeat_s: float, folder: Path) -> Path:
    """Return a copy of the package's profile with another heartbeat period."""
    ElementTree.register_namespace('', DDS[1:-1])     # Fast DDS reads unprefixed names only
    tree = ElementTree.parse(netlab.PROFILE)
    period = tree.getroot().find(f'{DDS}profiles/{DDS}data_writer/{DDS}times/'
                                 f'{DDS}heartbeatPeriod')
    period.find(f'{DDS}sec').text = str(int(heartbeat_s))
    period.find(f'{DDS}nanosec').text = str(int(round((heartbeat_s % 1) * 1e9)))
    path = folder / f'fastdds_hb{heartbeat_s * 1e3:g}ms.xml'
    tree.write(path, xml_declaration=True, encoding='UTF-8')
    return path


def _offline(duration):
    if duration not in _OFFLINE:
        _OFFLINE[duration] = offline_fig2(duration)
    return _OFFLINE[duration]


class OneMachine:
    """The three nodes on this machine's own network (shared memory, localhost discovery)."""

    def __init__(self, env):
        # Fast DDS's defaults: the profile variable set empty (the nodes leave it alone)
        self.env = dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                        FASTRTPS_DEFAULT_PROFILES_FILE='')
        self.env.pop('FASTDDS_BUILTIN_TRANSPORTS', None)

    def popen(self, host, cmd, env, **kwargs):
        """Start ``cmd`` here (``host`` only names the role)."""
        return subprocess.Popen(cmd, env=env, **kwargs)

    def counters(self, host):
        """Return no link counters: there is no link."""
        return {}

    def loss_counts(self, host):
        """Return no drops: nothing is dropped."""
        return {}

    def close(self):
        """Nothing to remove."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_loop(where, loss, profile, plant, controller=(), monitor=(), transports='UDPv4',
             timeout=900.0):
    """Run one loop (``where``: 'hosts' or 'one machine'); return the raw results."""
    base = dict(os.environ, ROS_DOMAIN_ID=DOMAIN)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'bag'
        lab = netlab.Lab(netlab.HOSTS) if where == 'hosts' else OneMachine(base)
        with lab:
            if loss:
                lab.loss('plant', loss)
            env = netlab.loop_environment(base, profile, transports) if where == 'hosts' \
                else lab.env
            before = lab.counters('plant')
            run = netlab.LoopRun(lab, env)
            try:
                outputs = run.run(plant=plant, controller=controller,
                                  monitor=[f'bag_path:={bag}', *monitor], timeout=timeout)
            finally:
                run.close()
            after = lab.counters('plant')
            link = {k: after[k] - before[k] for k in after}
            drops = lab.loss_counts('plant') if loss else {}
        messages = read_bag(bag)[0] if (bag / 'metadata.yaml').is_file() else {}
    plant_stats = netlab.last_json(outputs['plant'][1]).get('plant', {})
    return {'plant': plant_stats, 'code': outputs['plant'][0],
            'monitor': netlab.last_json(outputs['monitor'][1]).get('monitor', {}),
            'link': link, 'drops': drops, 'messages': messages,
            'errors': [line for host, (_, _, err) in outputs.items()
                       for line in err.splitlines() if 'XMLPARSER' in line][:3]}


def _unique_states(messages):
    seen = {}
    for _, msg in messages.get('/joint_states', []):
        seen.setdefault(stamp(msg), msg)
    return [seen[s] for s in sorted(seen)]


def lockstep(where, loss, profile, duration, command_timeout=0.1, transports='UDPv4'):
    """Run lockstep; return steps/s, resends, losses, and the agreement with offline."""
    raw = run_loop(where, loss, profile, ['mode:=lockstep', f'duration:={duration}',
                                          f'command_timeout:={command_timeout}'],
                   transports=transports)
    plant = raw['plant']
    states = _unique_states(raw['messages'])
    offline = _offline(duration)
    k = np.array([stamp(m) // 1_000_000 for m in states], dtype=int)
    gap = float(np.abs(np.array([m.position for m in states]) - offline.q[k]).max()) \
        if len(k) else math.nan
    n = plant.get('states_published', 0)
    return {'steps_per_s': plant.get('steps_per_s'), 'states': n,
            'resent': plant.get('states_resent'), 'timeouts': plant.get('command_timeouts'),
            'latency_p50': plant.get('latency_ms_p50'), 'latency_p99': plant.get('latency_ms_p99'),
            'recorded': len(states), 'monitor_lost': raw['monitor'].get('states_lost'),
            'max_offline_gap': gap, 'finished': plant.get('finished'), 'code': raw['code'],
            'drops': raw['drops'], 'link': raw['link'], 'errors': raw['errors'],
            'packets_per_step': {k: v / max(n, 1) for k, v in raw['link'].items()
                                 if k.endswith('packets')}}


def realtime(where, loss, profile, seconds, eps, rate):
    """Run realtime; return missed deadlines, delays and tracking errors."""
    period = 1.0 / rate
    common = [f'rate:={rate}']
    raw = run_loop(where, loss, profile,
                   [*common, f'duration:={seconds}', f'command_deadline:={0.8 * period:g}'],
                   controller=[*common, f'controller.eps:={eps}'],
                   monitor=[f'controller.eps:={eps}'])
    plant = raw['plant']
    steps = max(plant.get('states_published', 1) - 1, 1)
    delays = {int(d): c for d, c in plant.get('delay_periods', {}).items()}
    ordered = sorted(delays)
    cumulative = np.cumsum([delays[d] for d in ordered]) if ordered else np.array([])

    def delay_quantile(q):
        if not ordered:
            return None
        return ordered[int(np.searchsorted(cumulative, q * cumulative[-1]))]

    states = {stamp(m): m for m in _unique_states(raw['messages'])}
    references = {stamp(m): m for _, m in raw['messages'].get('/flma/reference', [])}
    after = [s for s in states if s >= 1e9 and s in references]
    worst = max((float(np.abs(np.array(states[s].position) + np.array(states[s].velocity)
                              - np.array(references[s].position)).max()) for s in after),
                default=math.nan)
    residuals = [int(d) for d in plant.get('residual_delay_periods', {})]
    return {'steps': steps, 'missed': plant.get('missed_deadlines'),
            'missed_pct': 100.0 * plant.get('missed_deadlines', 0) / steps,
            'braked_pct': 100.0 * plant.get('periods_braked', 0) / steps,
            'lag_p99': plant.get('answer_lag_p99'), 'residual_max': max(residuals, default=None),
            'slipped': plant.get('ticks_slipped'),
            'delay_p50': delay_quantile(0.5), 'delay_p99': delay_quantile(0.99),
            'delay_max': ordered[-1] if ordered else None,
            'latency_p50': plant.get('latency_ms_p50'), 'latency_p99': plant.get('latency_ms_p99'),
            'tick_lateness_p99': plant.get('tick_lateness_ms_p99'),
            'diverged': plant.get('diverged'),
            't_end': (plant.get('states_published', 1) - 1) * period,
            'sigma_error_max_after_1s': worst,
            'sigma_error_final': raw['monitor'].get('output_error_final'),
            'monitor_lost': raw['monitor'].get('states_lost'), 'drops': raw['drops'],
            'code': raw['code'], 'errors': raw['errors']}


def _median_range(values, fmt='{:.0f}'):
    values = [v for v in values if v is not None]
    if not values:
        return 'n/a'
    text = fmt.format(statistics.median(values))
    if len(values) > 1:
        text += f' ({fmt.format(min(values))}-{fmt.format(max(values))})'
    return text


def _drop_rate(runs):
    dropped = sum(d for r in runs for d, _ in r['drops'].values())
    total = sum(d + p for r in runs for d, p in r['drops'].values())
    return f'{100.0 * dropped / total:.1f} % of {total}' if total else '-'


def main(argv=None) -> int:
    """Run the benchmark and print the tables."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeats', type=int, default=3,
                        help='runs of each lockstep configuration, interleaved (default 3)')
    parser.add_argument('--duration', type=float, default=5.0,
                        help='simulated seconds of each lockstep run (default 5)')
    parser.add_argument('--realtime', type=float, default=10.0,
                        help='seconds of each realtime run (default 10)')
    parser.add_argument('--quick', action='store_true',
                        help='1 repeat, 2 s lockstep, 5 s realtime, no heartbeat sweep')
    parser.add_argument('--only', choices=('lockstep', 'realtime'),
                        help='run only the lockstep rows (and the data paths) or the realtime')
    parser.add_argument('--match', default='', metavar='TEXT',
                        help='run only the rows whose name contains TEXT')
    parser.add_argument('--json', metavar='FILE', help='also write every result to FILE')
    args = parser.parse_args(argv)
    for reason in (netlab.namespaces_unavailable(), netlab.nft_unavailable()):
        if reason:
            print(f'bench_network: {reason}', file=sys.stderr)
            return 1
    if args.quick:
        args.repeats, args.duration, args.realtime = 1, 2.0, 5.0
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))    # clean up on SIGTERM too
    netem = netlab.netem_unavailable()
    start = conditions()
    started = time.monotonic()
    profile = netlab.PROFILE
    results = {'conditions': start, 'lockstep': {}, 'realtime': {}, 'paths': {}}
    with tempfile.TemporaryDirectory() as tmp:
        variants = {} if args.quick else {
            f'{hb * 1e3:g} ms': profile_variant(hb, Path(tmp)) for hb in (0.0005, 0.002, 0.005)}
        d = args.duration
        configs = [
            ('one machine (shared memory), Fast DDS defaults', 'one machine', 0, None, d, 0.1),
            ('3 hosts, UDP, Fast DDS defaults', 'hosts', 0, '', d, 0.1),
            ('3 hosts, UDP, profile', 'hosts', 0, profile, d, 0.1),
            ('3 hosts, UDP, profile, 1 % loss', 'hosts', 1, profile, d, 0.1),
            ('3 hosts, UDP, profile, 10 % loss', 'hosts', 10, profile, d, 0.1),
            ("3 hosts, UDP, the nodes' defaults (the profile), 10 % loss", 'hosts', 10, None,
             d, 0.1),
            ('3 hosts, UDP, profile, 10 % loss, command_timeout 0.01 s', 'hosts', 10, profile,
             d, 0.01),
            ('3 hosts, UDP, profile, 10 % loss, command_timeout 0.004 s', 'hosts', 10, profile,
             d, 0.004)]
        configs += [(f'3 hosts, UDP, profile with heartbeat {name}, {loss} % loss', 'hosts',
                     loss, path, d, 0.1) for loss in (1, 10) for name, path in variants.items()]
        # Fast DDS's defaults under loss stall for seconds per lost datagram: short runs, once
        slow = [('3 hosts, UDP, Fast DDS defaults, 1 % loss', 'hosts', 1, '', 0.3, 0.1),
                ('3 hosts, UDP, Fast DDS defaults, 10 % loss', 'hosts', 10, '', 0.1, 0.1)]
        if not netem:
            configs += [(f'3 hosts, UDP, profile, {ms} ms latency', 'hosts-delay', ms, profile,
                         min(d, 1.0), 0.1) for ms in (2, 10)]
        for repeat in range(args.repeats if args.only != 'realtime' else 0):
            batch = [c for c in configs + (slow if repeat == 0 else []) if args.match in c[0]]
            for name, where, loss, prof, duration, timeout in batch:
                print(f'[{time.monotonic() - started:6.0f} s] lockstep {repeat + 1}: {name}',
                      file=sys.stderr, flush=True)
                if where == 'hosts-delay':
                    result = lockstep_delayed(loss, prof, duration)
                else:
                    result = lockstep(where, loss, prof, duration, timeout)
                results['lockstep'].setdefault(name, []).append(result)
        # which path the data took
        for name, transports in (('UDPv4 forced', 'UDPv4'),
                                 ('Fast DDS default transports', 'DEFAULT')) \
                if args.only != 'realtime' and not args.match else ():
            print(f'[{time.monotonic() - started:6.0f} s] path: {name}', file=sys.stderr,
                  flush=True)
            results['paths'][name] = lockstep('hosts', 0, profile, 1.0, transports=transports)
        # realtime
        rt = args.realtime
        rows = []
        for rate in (1000.0, 250.0):
            rows += [(f'{rate:g} Hz, eps 1, one machine (shared memory)', 'one machine', 0,
                      None, 1.0, rate),
                     (f'{rate:g} Hz, eps 1, 3 hosts, profile', 'hosts', 0, profile, 1.0, rate),
                     (f'{rate:g} Hz, eps 1, 3 hosts, profile, 1 % loss', 'hosts', 1, profile,
                      1.0, rate),
                     (f'{rate:g} Hz, eps 1, 3 hosts, profile, 10 % loss', 'hosts', 10, profile,
                      1.0, rate),
                     (f'{rate:g} Hz, eps 1, 3 hosts, Fast DDS defaults, 1 % loss', 'hosts', 1,
                      '', 1.0, rate),
                     (f'{rate:g} Hz, eps 1, 3 hosts, Fast DDS defaults, 10 % loss', 'hosts', 10,
                      '', 1.0, rate)]
        rows += [('1000 Hz, eps 0.01 (Fig. 2), one machine (shared memory)', 'one machine', 0,
                  None, 0.01, 1000.0),
                 ('1000 Hz, eps 0.01 (Fig. 2), 3 hosts, profile', 'hosts', 0, profile, 0.01,
                  1000.0),
                 ('1000 Hz, eps 0.01 (Fig. 2), 3 hosts, profile, 1 % loss', 'hosts', 1, profile,
                  0.01, 1000.0),
                 ('1000 Hz, eps 0.01 (Fig. 2), 3 hosts, profile, 10 % loss', 'hosts', 10,
                  profile, 0.01, 1000.0),
                 ('250 Hz, eps 0.01 (Fig. 2), 3 hosts, profile', 'hosts', 0, profile, 0.01,
                  250.0)]
        for repeat in range(args.repeats if args.only != 'lockstep' else 0):
            for name, where, loss, prof, eps, rate in (r for r in rows if args.match in r[0]):
                print(f'[{time.monotonic() - started:6.0f} s] realtime {repeat + 1}: {name}',
                      file=sys.stderr, flush=True)
                results['realtime'].setdefault(name, []).append(
                    realtime(where, loss, prof, rt, eps, rate))
    results['conditions_end'] = conditions()
    results['wall_time_s'] = time.monotonic() - started
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=str))
    print_tables(results, args, netem)
    return 0


def lockstep_delayed(milliseconds, profile, duration):
    """Run lockstep with ``milliseconds`` of netem delay on the plant's link."""
    base = dict(os.environ, ROS_DOMAIN_ID=DOMAIN)
    with tempfile.TemporaryDirectory() as tmp, netlab.Lab(netlab.HOSTS) as lab:
        lab.delay('plant', milliseconds)
        run = netlab.LoopRun(lab, netlab.loop_environment(base, profile))
        try:
            outputs = run.run(plant=['mode:=lockstep', f'duration:={duration}'],
                              monitor=[f'bag_path:={Path(tmp) / "bag"}'])
        finally:
            run.close()
        states = _unique_states(read_bag(Path(tmp) / 'bag')[0])
    plant = netlab.last_json(outputs['plant'][1]).get('plant', {})
    offline = _offline(duration)
    k = np.array([stamp(m) // 1_000_000 for m in states], dtype=int)
    return {'steps_per_s': plant.get('steps_per_s'), 'states': plant.get('states_published'),
            'resent': plant.get('states_resent'), 'timeouts': plant.get('command_timeouts'),
            'latency_p50': plant.get('latency_ms_p50'), 'latency_p99': plant.get('latency_ms_p99'),
            'recorded': len(states), 'monitor_lost': None, 'drops': {}, 'link': {},
            'max_offline_gap': float(np.abs(np.array([m.position for m in states])
                                            - offline.q[k]).max()),
            'finished': plant.get('finished'), 'code': outputs['plant'][0], 'errors': []}


def print_tables(results, args, netem):
    """Print the conditions and the three tables (markdown)."""
    start, end = results['conditions'], results['conditions_end']
    print(f"Measured {start['date']}, kernel {start['kernel']}, {start['cpus']} CPUs shared "
          f"with other jobs (load average {start['load_average'][0]} at the start, "
          f"{end['load_average'][0]} at the end), Fast DDS {start['fast_dds']}, "
          f"{start['nft']}; {args.repeats} interleaved run(s) per lockstep row of "
          f'{args.duration:g} s simulated, {args.repeats} realtime run(s) of '
          f'{args.realtime:g} s per row (median, range; errors: the worst run); total '
          f"{results['wall_time_s'] / 60:.0f} min.")
    if netem:
        print(f'Latency rows not run: {netem}')
    runs = [r for group in ('lockstep', 'realtime') for rows in results[group].values()
            for r in rows] + list(results['paths'].values())
    broken = [e for r in runs for e in r['errors']]
    if broken:
        print(f'WARNING: Fast DDS could not load a profile in {len(broken)} node(s): {broken[0]}')
    print()
    print("| lockstep | steps/s | dropped on the plant's link | states resent | "
          'command timeouts | state-to-command p50 / p99 [ms] | recorded states = offline '
          '(1e-9) |')
    print('| --- | --- | --- | --- | --- | --- | --- |')
    for name, runs in results['lockstep'].items():
        exact = all(r['max_offline_gap'] <= 1e-9 and r['finished'] for r in runs)
        lost = sum(r['monitor_lost'] or 0 for r in runs)
        print(f"| {name} ({runs[0]['states'] - 1} steps) | "
              f"{_median_range([r['steps_per_s'] for r in runs])} | {_drop_rate(runs)} | "
              f"{sum(r['resent'] or 0 for r in runs)} | "
              f"{sum(r['timeouts'] or 0 for r in runs)} | "
              f"{_median_range([r['latency_p50'] for r in runs], '{:.2f}')} / "
              f"{_median_range([r['latency_p99'] for r in runs], '{:.1f}')} | "
              f"{'yes' if exact else 'NO'}"
              + (f'; the monitor lost {lost} (it fell behind)' if lost else '') + ' |')
    print()
    print('| realtime | periods late | braked | lag p99 [periods] | largest residual delay | '
          'delay [periods] p50 / p99 / max | max abs(sigma - y) after 1 s | at the end | '
          'monitor lost |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- | --- |')
    for name, runs in results['realtime'].items():
        diverged = [r for r in runs if r['diverged'] or r['code']]
        fine = [r for r in runs if r not in diverged]
        errors = ', '.join(f"diverged at t = {r['t_end']:.3f} s" for r in diverged)
        if fine:
            errors = (f"{max(r['sigma_error_max_after_1s'] for r in fine):.1e}"
                      + (f'; {errors}' if errors else ''))
        final = f"{max(r['sigma_error_final'] for r in fine):.1e}" if fine else '-'
        print(f"| {name} | {_median_range([r['missed_pct'] for r in runs], '{:.1f}')} % of "
              f"{runs[0]['steps']} | {_median_range([r['braked_pct'] for r in runs], '{:.1f}')} "
              f"% | {_median_range([r['lag_p99'] for r in runs])} | "
              f"{max((r['residual_max'] or 0) for r in runs)} | "
              f"{_median_range([r['delay_p50'] for r in runs])} / "
              f"{_median_range([r['delay_p99'] for r in runs])} / "
              f"{max((r['delay_max'] or 0) for r in runs)} | {errors} | {final} | "
              f"{_median_range([r['monitor_lost'] for r in runs])} |")
    print()
    print("| data path (lockstep, 3 hosts, lossless) | packets sent / received on the plant's "
          'link per step |')
    print('| --- | --- |')
    for name, r in results['paths'].items():
        per = r['packets_per_step']
        print(f"| {name} | {per.get('tx_packets', 0):.2f} / {per.get('rx_packets', 0):.2f} |")


if __name__ == '__main__':
    sys.exit(main())
