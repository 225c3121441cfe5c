"""
A small network lab: hosts in network namespaces joined by veth links to one switch.

Each host is a network namespace with one veth interface; the other end of
every link sits in a switch namespace, enslaved to a Linux bridge, so the
hosts share one subnet (DDS discovery by multicast works across it, as it
does across a real switch). Faults are applied on a host's link, in both
directions, inside the switch namespace:

- ``loss(host, percent)``: nftables (bridge family, forward hook) drops that
  share of the UDP datagrams entering and leaving the host's switch port,
  at random (``numgen random``), and counts them;
- ``delay(host, ms)``: netem on the host's interface and on its switch port
  (needs the kernel's sch_netem).

Nothing leaves the machine: the namespaces have no route out, and
``close()`` deletes them (which deletes their links, the bridge and the
rules). Used by test/test_network.py and bench/bench_network.py; needs root.
"""

import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid

from flma_ros.ros.nodes.monitor import PLANT_ENDED_LOG

SUBNET = '10.213.0'
REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config' / 'flma.yaml'
#: the Fast DDS profile the package ships for loops across a network
PROFILE = REPO / 'config' / 'fastdds_loop.xml'
#: the loop's nodes, one host each
HOSTS = ('plant', 'controller', 'monitor')


def _run(*cmd, check=True, input_text=None):
    """Run a command; return its stdout; raise RuntimeError with its stderr on failure."""
    proc = subprocess.run(list(cmd), capture_output=True, text=True, input=input_text)
    if check and proc.returncode != 0:
        raise RuntimeError(f'{" ".join(cmd)}: {(proc.stderr or proc.stdout).strip()}')
    return proc.stdout


def namespaces_unavailable():
    """Return why network namespaces with veth links cannot be made here, or None."""
    if shutil.which('ip') is None:
        return 'the ip command (iproute2) is not installed'
    if os.geteuid() != 0:
        return 'network namespaces need root'
    name = f'flmaprobe{uuid.uuid4().hex[:6]}'
    try:
        _run('ip', 'netns', 'add', name)
    except RuntimeError as err:
        return f'cannot create a network namespace: {err}'
    try:
        _run('ip', '-n', name, 'link', 'add', 'p0', 'type', 'veth', 'peer', 'name', 'p1')
    except RuntimeError as err:
        return f'cannot create a veth pair: {err}'
    finally:
        _run('ip', 'netns', 'del', name, check=False)
    return None


def nft_unavailable():
    """Return why nftables loss rules cannot be used here, or None."""
    if shutil.which('nft') is None:
        return 'the nft client is not installed (apt-get install nftables)'
    return None


def netem_unavailable():
    """Return why netem delays cannot be applied here, or None."""
    if shutil.which('tc') is None:
        return 'the tc command is not installed'
    name = f'flmaprobe{uuid.uuid4().hex[:6]}'
    try:
        _run('ip', 'netns', 'add', name)
        _run('ip', '-n', name, 'link', 'add', 'p0', 'type', 'veth', 'peer', 'name', 'p1')
        _run('tc', '-n', name, 'qdisc', 'add', 'dev', 'p0', 'root', 'netem', 'delay', '1ms')
    except RuntimeError as err:
        return f'this kernel has no netem (sch_netem): {err}'
    finally:
        _run('ip', 'netns', 'del', name, check=False)
    return None


class Lab:
    """Hosts (network namespaces) on one switch; ``close()`` removes everything."""

    def __init__(self, hosts, prefix=None):
        self.prefix = prefix or f'flma{uuid.uuid4().hex[:5]}'
        self.switch = f'{self.prefix}sw'
        self.hosts = {}                  # host -> (namespace, interface, address)
        self.ports = {}                  # host -> its link's interface in the switch namespace
        self.namespaces = []
        try:
            self._add_namespace(self.switch)
            _run('ip', '-n', self.switch, 'link', 'add', 'br0', 'type', 'bridge')
            _run('ip', '-n', self.switch, 'link', 'set', 'br0', 'up')
            for index, host in enumerate(hosts):
                self._add_host(index, host)
        except Exception:
            self.close()
            raise

    def _add_namespace(self, name):
        _run('ip', 'netns', 'add', name)
        self.namespaces.append(name)
        _run('ip', '-n', name, 'link', 'set', 'lo', 'up')

    def _add_host(self, index, host):
        namespace, interface, port = f'{self.prefix}{host[:3]}', 'eth0', f'port{index}'
        address = f'{SUBNET}.{index + 1}'
        self._add_namespace(namespace)
        _run('ip', 'link', 'add', interface, 'netns', namespace, 'type', 'veth',
             'peer', 'name', port, 'netns', self.switch)
        _run('ip', '-n', self.switch, 'link', 'set', port, 'master', 'br0')
        _run('ip', '-n', self.switch, 'link', 'set', port, 'up')
        _run('ip', '-n', namespace, 'addr', 'add', f'{address}/24', 'dev', interface)
        _run('ip', '-n', namespace, 'link', 'set', interface, 'up')
        # multicast (DDS discovery) leaves through the link; there is no other route
        _run('ip', '-n', namespace, 'route', 'add', '224.0.0.0/4', 'dev', interface)
        self.hosts[host] = (namespace, interface, address)
        self.ports[host] = port

    # -- processes -------------------------------------------------------------------

    def command(self, host, cmd):
        """Return ``cmd`` wrapped to run in the host's namespace (``ip netns exec`` execs it)."""
        return ['ip', 'netns', 'exec', self.hosts[host][0]] + list(cmd)

    def popen(self, host, cmd, env, **kwargs):
        """Start ``cmd`` in the host's namespace; the Popen's pid is the command's own."""
        return subprocess.Popen(self.command(host, cmd), env=env, **kwargs)

    # -- faults ------------------------------------------------------------------------

    def loss(self, host, percent):
        """Drop ``percent`` % of the UDP datagrams to and from ``host``, at random, counted."""
        port = self.ports[host]
        per_mille = int(round(percent * 10))
        rules = f"""
table bridge flma_loss_{port} {{
  chain forward {{
    type filter hook forward priority 0; policy accept;
    iifname "{port}" meta l4proto udp numgen random mod 1000 < {per_mille} counter drop
    oifname "{port}" meta l4proto udp numgen random mod 1000 < {per_mille} counter drop
    iifname "{port}" meta l4proto udp counter
    oifname "{port}" meta l4proto udp counter
  }}
}}
"""
        _run('ip', 'netns', 'exec', self.switch, 'nft', '-f', '-', input_text=rules)

    def loss_counts(self, host):
        """Return {'from': (dropped, passed), 'to': (dropped, passed)} for the host's link."""
        port = self.ports[host]
        out = json.loads(_run('ip', 'netns', 'exec', self.switch, 'nft', '-j', 'list', 'table',
                              'bridge', f'flma_loss_{port}'))
        counts = {}
        for item in out['nftables']:
            rule = item.get('rule')
            if not rule:
                continue
            direction = next(('from' if m['match']['left']['meta']['key'] == 'iifname' else 'to'
                              for m in rule['expr'] if 'match' in m
                              and m['match']['left'].get('meta', {}).get('key')
                              in ('iifname', 'oifname')), None)
            packets = next(e['counter']['packets'] for e in rule['expr'] if 'counter' in e)
            dropped = any('drop' in e for e in rule['expr'])
            counts.setdefault(direction, [0, 0])[0 if dropped else 1] += packets
        return {k: tuple(v) for k, v in counts.items()}

    def delay(self, host, milliseconds):
        """Delay every packet to and from ``host`` by ``milliseconds`` (netem, both ends)."""
        namespace, interface, _ = self.hosts[host]
        for ns, dev in ((namespace, interface), (self.switch, self.ports[host])):
            _run('tc', '-n', ns, 'qdisc', 'add', 'dev', dev, 'root', 'netem', 'delay',
                 f'{milliseconds}ms', 'limit', '100000')

    # -- counters ------------------------------------------------------------------------

    def counters(self, host):
        """Return the host interface's counters: {'rx_packets', 'tx_packets', 'rx_bytes', ...}."""
        namespace, interface, _ = self.hosts[host]
        info = json.loads(_run('ip', '-j', '-s', '-n', namespace, 'link', 'show', 'dev',
                               interface))[0]
        stats = info.get('stats64') or info['stats']
        return {f'{d}_{k}': stats[d][k] for d in ('rx', 'tx') for k in ('packets', 'bytes')}

    def close(self):
        """Delete every namespace (their links, the bridge and the rules go with them)."""
        for name in reversed(self.namespaces):
            _run('ip', 'netns', 'del', name, check=False)
        self.namespaces = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def loop_environment(env, profile=PROFILE, transports='UDPv4'):
    """
    Return ``env`` for nodes on separate hosts: subnet discovery, the transports, the profile.

    ``transports``: FASTDDS_BUILTIN_TRANSPORTS for the nodes: 'UDPv4' (forced),
    'DEFAULT' (Fast DDS's own choice: shared memory between processes it takes
    for one host, even across namespaces), or None (the nodes' own default,
    UDPv4: flma_ros.ros.runtime.BUILTIN_TRANSPORTS).
    ``profile``: the Fast DDS XML profile to load; None: the nodes' own default
    (the package's profile: flma_ros.ros.runtime.PROFILE); '': Fast DDS's defaults
    (the variable set empty, which the nodes leave alone).
    """
    env = dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    for name in ('ROS_STATIC_PEERS', 'FASTRTPS_DEFAULT_PROFILES_FILE',
                 'FASTDDS_DEFAULT_PROFILES_FILE', 'FASTDDS_BUILTIN_TRANSPORTS',
                 'RMW_FASTRTPS_USE_QOS_FROM_XML'):
        env.pop(name, None)
    if transports is not None:
        env['FASTDDS_BUILTIN_TRANSPORTS'] = transports
    if profile is not None:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    return env


def node_command(exe, *parameters, remaps=()):
    """Return the command line of a flma_ros node with the packaged parameters (and remaps)."""
    cmd = [sys.executable, '-m', 'flma_ros', exe, '--ros-args', '--params-file', str(CONFIG)]
    for parameter in parameters:
        cmd += ['-p', parameter]
    for remap in remaps:
        cmd += ['-r', remap]
    return cmd


def last_json(text):
    """Return the last JSON line of a node's output (or {})."""
    lines = [line for line in text.splitlines() if line.startswith('{')]
    return json.loads(lines[-1]) if lines else {}


#: seconds the plant of a LoopRun waits once it could start (discovery across the hosts)
START_DELAY = 3.0


class LoopRun:
    """Plant, controller and monitor, one per host of a lab; ``close()`` kills what runs."""

    def __init__(self, lab, env):
        self.lab = lab
        self.env = env
        self.procs = {}
        self.outputs = {}                # host -> (returncode, stdout, stderr)
        self._stderr = {}                # name -> the file its stderr goes to

    def start(self, host, exe, *parameters, name=None, remaps=()):
        """Start ``exe`` on ``host``, known as ``name`` (default: the host) in ``procs``."""
        name = name or host
        # stderr goes to a file, which can be read while the node runs (``wait_for_log``)
        self._stderr[name] = tempfile.TemporaryFile('w+')
        self.procs[name] = self.lab.popen(host, node_command(exe, *parameters, remaps=remaps),
                                          self.env, stdout=subprocess.PIPE,
                                          stderr=self._stderr[name], text=True)
        return self.procs[name]

    def stderr(self, name) -> str:
        """Return what the node ``name`` wrote to stderr so far."""
        stream = self._stderr[name]
        stream.seek(0)
        return stream.read()

    def wait_for_log(self, name, text, deadline=120.0) -> bool:
        """Wait until node ``name`` logs ``text`` (or ends, or ``deadline`` passes)."""
        end = time.monotonic() + deadline
        while time.monotonic() < end and self.procs[name].poll() is None:
            if text in self.stderr(name):
                return True
            time.sleep(0.2)
        return text in self.stderr(name)

    def finish(self, name, timeout):
        """Wait for node ``name`` to end (killed after ``timeout`` s); keep its output."""
        proc = self.procs[name]
        try:
            out, _ = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        self.outputs[name] = (proc.returncode, out, self.stderr(name))
        return self.outputs[name]

    def run(self, plant=(), controller=(), monitor=(), timeout=300.0):
        """
        Start controller, monitor and plant; wait for the plant; stop the others (SIGINT).

        Returns {host: (returncode, stdout, stderr)}; the plant gets ``timeout``
        seconds (then it is killed: returncode -9). The plant waits ``START_DELAY``
        after its readers and a command publisher appear: it cannot see whether the
        monitor has matched the controller yet (a fresh-clone run once recorded no
        command of a 1.5 s run). The monitor is stopped once it has read the plant's
        end: a monitor short of CPU, stopped before, cannot count the states it lost at
        the end of the run (a loaded run once counted 1215 of 1754).
        """
        self.start('controller', 'controller', *controller)
        self.start('monitor', 'monitor', *monitor)
        self.start('plant', 'plant', 'wait_for_subscribers:=2', f'start_delay:={START_DELAY}',
                   *plant)
        return self.end_of_run(timeout)

    def end_of_run(self, timeout):
        """Wait for the plant (``timeout`` s), then for the monitor to read its end; stop both."""
        self.finish('plant', timeout)
        self.wait_for_log('monitor', PLANT_ENDED_LOG)
        for host in ('controller', 'monitor'):
            self.stop(host)
        return self.outputs

    def stop(self, host, sig=signal.SIGINT, timeout=60.0):
        """Signal one node and collect its output."""
        proc = self.procs[host]
        if proc.poll() is None:
            proc.send_signal(sig)
        return self.finish(host, timeout)

    def close(self):
        """Kill every node still running (each by its own handle)."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
            try:
                proc.communicate(timeout=10)
            except (subprocess.TimeoutExpired, ValueError):
                pass
        for stream in self._stderr.values():
            stream.close()
