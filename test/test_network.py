"""
The loop across hosts: plant, controller and monitor in three network namespaces.

Each node runs in its own namespace, joined to the others by veth links to a
bridge (test/netlab.py), with subnet discovery and Fast DDS forced onto UDP
(Fast DDS shares memory between processes it takes for one host; it tells
hosts apart by their IPv4 addresses, which these namespaces have of their
own, but the test does not depend on that). The interface counters show that
the loop's traffic crossed the links. Faults on the plant's link: packet loss
(nftables, both directions) and latency (netem, where the kernel has it).
Lockstep must equal the offline simulation to 1e-9 whatever the network
loses (reliable delivery repairs it); the nodes load the package's Fast DDS
profile (config/fastdds_loop.xml), without which a lost datagram stalls the
loop for Fast DDS's 3 s heartbeat period (bench/bench_network.py measures
both). One more test runs the three nodes in one namespace with subnet
discovery: there the nodes' own transport choice (UDPv4) takes effect, and a
monitor stopped for 3 s costs the loop nothing. Needs root; skips with the
reason where namespaces, nft or netem are missing.
"""

import json
import math
from pathlib import Path
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree

from flma_ros.ros.qos import LOOP_DEPTH
from helpers import check_safe_realtime_run, converged_states, offline_fig2, read_bag, stamp
import netlab
import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
NS_REASON = netlab.namespaces_unavailable()
pytestmark = pytest.mark.skipif(NS_REASON is not None, reason=str(NS_REASON))
NFT_REASON = netlab.nft_unavailable()
NETEM_REASON = netlab.netem_unavailable() if NS_REASON is None else NS_REASON
DDS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'
#: Lockstep runs stay shorter than the loop's keep-last history (LOOP_DEPTH states): the
#: plant waits for the monitor only once it has heard the monitor's progress, which across
#: the hosts can come late, and on this shared 2-core machine the monitor can fall more than
#: a history behind before that. Within one history nothing can be lost that way: what is
#: checked is the network path (the waiting: the last test).
DURATION = 0.9
assert int(round(DURATION * 1e3)) + 1 < LOOP_DEPTH


@pytest.fixture
def lab():
    """Three hosts on one switch; every namespace is deleted at teardown."""
    with netlab.Lab(netlab.HOSTS) as made:
        yield made


@pytest.fixture
def loop(lab, ros_env):
    """Run the nodes in the lab (UDP, subnet discovery, the profile); kill them at teardown."""
    run = netlab.LoopRun(lab, netlab.loop_environment(ros_env))
    yield run
    run.close()


def _unique_states(messages):
    """Return (log time, state) by stamp, once each: a lockstep plant may resend a state."""
    seen = {}
    for logged, msg in messages['/joint_states']:
        seen.setdefault(stamp(msg), (logged, msg))
    return [seen[s] for s in sorted(seen)]


def _check_outputs(outputs):
    """Check that every node ended cleanly and Fast DDS loaded the profile silently."""
    for host, (code, _, err) in outputs.items():
        assert code == 0, f'{host}: exit code {code}\n{err[-3000:]}'
        assert 'XMLPARSER' not in err, f'{host}: Fast DDS could not load the profile\n{err}'


def _check_lockstep(bag, duration, outputs):
    """Check that the bag holds every state, once or more, equal to the offline simulation."""
    messages, _ = read_bag(bag)
    states = _unique_states(messages)
    n = int(round(duration / 1e-3)) + 1
    missing = sorted(set(range(n)) - {stamp(m) // 1_000_000 for _, m in states})
    assert not missing, (f'{len(missing)} states never reached the monitor: {missing[:20]}',
                         outputs['monitor'][1][-2000:])
    assert [stamp(m) for _, m in states] == [k * 1_000_000 for k in range(n)]
    offline = offline_fig2(duration)
    np.testing.assert_allclose([m.position for _, m in states], offline.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose([m.velocity for _, m in states], offline.qd, rtol=0, atol=1e-9)
    plant = netlab.last_json(outputs['plant'][1])['plant']
    monitor = netlab.last_json(outputs['monitor'][1])['monitor']
    assert plant['states_published'] == n and plant['finished']
    assert monitor['states_lost'] == 0
    # every command the controller sent for a new state reached the monitor as well
    assert len({c.layout.dim[0].label for _, c in messages['/effort_controller/commands']}) == n
    return messages, states, plant


def _report(name, plant, lab):
    print(f"{name}: {plant['steps_per_s']:.0f} steps/s, states resent "
          f"{plant['states_resent']}, command timeouts {plant['command_timeouts']}, "
          f"plant link {lab.counters('plant')}")


def test_the_profile_is_a_default_profile_fast_dds_reads_and_repairs_within_a_period():
    # Fast DDS matches unprefixed element names in its own namespace only, and applies a
    # profile to every writer and reader only when it is a default profile; a profile
    # that fails either way is ignored without a word (or with an XMLPARSER line, which
    # the loop tests look for)
    text = netlab.PROFILE.read_text()
    assert '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">' in text
    profiles = ElementTree.parse(netlab.PROFILE).getroot().find(f'{DDS}profiles')
    writer, reader = profiles.find(f'{DDS}data_writer'), profiles.find(f'{DDS}data_reader')
    assert writer.get('is_default_profile') == reader.get('is_default_profile') == 'true'

    def seconds(element, name):
        node = element.find(f'{DDS}times/{DDS}{name}')
        return int(node.find(f'{DDS}sec').text) + int(node.find(f'{DDS}nanosec').text) * 1e-9

    import yaml
    defaults = yaml.safe_load(netlab.CONFIG.read_text())['/**']['ros__parameters']
    # a lost sample is noticed (heartbeat) within one control period and repaired at once,
    # long before the plant's own fallback (it resends the state after command_timeout)
    assert 0 < seconds(writer, 'heartbeatPeriod') <= 1.0 / defaults['rate']
    assert seconds(writer, 'heartbeatPeriod') < defaults['command_timeout'] / 10
    assert seconds(writer, 'nackResponseDelay') == 0.0
    assert seconds(reader, 'heartbeatResponseDelay') == 0.0


def test_lockstep_across_three_hosts_crosses_the_links_and_equals_offline(lab, loop, tmp_path):
    bag, duration = tmp_path / 'bag', DURATION
    before = {host: lab.counters(host) for host in netlab.HOSTS}
    outputs = loop.run(plant=['mode:=lockstep', f'duration:={duration}'],
                       monitor=[f'bag_path:={bag}', 'use_sim_time:=true'])
    _check_outputs(outputs)
    messages, states, plant = _check_lockstep(bag, duration, outputs)
    n = plant['states_published']
    sent = {host: {k: lab.counters(host)[k] - before[host][k] for k in before[host]}
            for host in netlab.HOSTS}
    # each state went to two other hosts (controller, monitor) as its own UDP datagram, each
    # command came back over the plant's link; the controller sent each command to the plant
    # and the monitor, and each reference to the monitor; the monitor took all of them
    assert sent['plant']['tx_packets'] >= 2 * n and sent['plant']['rx_packets'] >= n
    assert sent['controller']['rx_packets'] >= n and sent['controller']['tx_packets'] >= 3 * n
    assert sent['monitor']['rx_packets'] >= 3 * n
    assert sent['plant']['tx_bytes'] >= 2 * n * 100        # a JointState is > 100 bytes
    # the monitor's clock is the plant's /clock across the link (use_sim_time): it logged
    # every state at a simulation time, never at this machine's wall-clock time
    logged = np.array([t for t, _ in states])
    assert logged.min() >= 0 and logged.max() <= duration * 1e9
    assert np.all(np.diff(np.array([t for t, _ in messages['/joint_states']])) >= 0)
    _report('lossless', plant, lab)


@pytest.mark.skipif(NFT_REASON is not None, reason=str(NFT_REASON))
@pytest.mark.parametrize('percent', [1, 10])
def test_lockstep_under_packet_loss_on_the_plants_link_equals_offline(lab, loop, tmp_path,
                                                                      percent):
    bag, duration = tmp_path / 'bag', DURATION
    lab.loss('plant', percent)
    # with Fast DDS's defaults a lost datagram costs 3 s: this run would take many minutes
    outputs = loop.run(plant=['mode:=lockstep', f'duration:={duration}'],
                       monitor=[f'bag_path:={bag}'], timeout=120.0)
    _check_outputs(outputs)
    _, _, plant = _check_lockstep(bag, duration, outputs)
    # datagrams were really lost, in both directions, at about the rate asked for
    counts = lab.loss_counts('plant')
    for direction in ('from', 'to'):
        dropped, passed = counts[direction]
        total = dropped + passed
        assert total > 1000
        # binomial: mean p N, standard deviation sqrt(p (1 - p) N); 6 of them either side
        p = percent / 100.0
        spread = 6 * math.sqrt(p * (1 - p) * total)
        assert p * total - spread < dropped < p * total + spread, (direction, counts)
    _report(f'{percent} % loss', plant, lab)


@pytest.mark.skipif(NETEM_REASON is not None, reason=str(NETEM_REASON))
@pytest.mark.parametrize('milliseconds', [2, 10])
def test_lockstep_with_latency_on_the_plants_link_equals_offline(lab, loop, tmp_path,
                                                                 milliseconds):
    bag, duration = tmp_path / 'bag', 0.3
    lab.delay('plant', milliseconds)
    outputs = loop.run(plant=['mode:=lockstep', f'duration:={duration}'],
                       monitor=[f'bag_path:={bag}'])
    _check_outputs(outputs)
    _, _, plant = _check_lockstep(bag, duration, outputs)
    # a round trip crosses the delayed link twice: the loop cannot beat the delay
    assert plant['latency_ms_p50'] >= 2 * milliseconds
    _report(f'{milliseconds} ms latency', plant, lab)


def test_realtime_across_three_hosts_converges(lab, loop, tmp_path):
    bag = tmp_path / 'bag'
    outputs = loop.run(plant=['duration:=5.0'], controller=['controller.eps:=1.0'],
                       monitor=[f'bag_path:={bag}', 'controller.eps:=1.0'])
    _check_outputs(outputs)
    messages, _ = read_bag(bag)
    states = {stamp(m): m for _, m in messages['/joint_states']}
    references = {stamp(m): m for _, m in messages['/flma/reference']}
    plant = netlab.last_json(outputs['plant'][1])['plant']
    monitor = netlab.last_json(outputs['monitor'][1])['monitor']
    # the last second converged, but for the states just after a braked one (test_nodes.py)
    late = converged_states(states, references, plant, 4_000_000_000)
    assert len(late) > 500
    for s in late:
        q, qd = np.array(states[s].position), np.array(states[s].velocity)
        assert np.abs(q + qd - np.array(references[s].position)).max() < 1e-3
    assert plant['states_published'] == 5001 and not plant['diverged']
    # realtime does not wait for the monitor: whatever it missed, it counted
    assert monitor['states_lost'] == 5001 - len(states)
    print(f"realtime: missed deadlines {plant['missed_deadlines']} of 5000, delays "
          f"{plant['delay_periods']}, plant link {lab.counters('plant')}")


@pytest.mark.parametrize('eps', [0.01, 1.0])
@pytest.mark.parametrize('percent', [0, pytest.param(1, marks=pytest.mark.skipif(
    NFT_REASON is not None, reason=str(NFT_REASON))), pytest.param(10, marks=pytest.mark.skipif(
        NFT_REASON is not None, reason=str(NFT_REASON)))])
def test_realtime_across_three_hosts_under_loss_never_diverges(lab, loop, tmp_path, percent,
                                                               eps):
    # issue 21: across the hosts commands come periods late (and a lost datagram costs a
    # heartbeat more); the plant refuses those beyond the controller's delay limit and the
    # controller predicts over the lag the plant reports
    bag = tmp_path / 'bag'
    if percent:
        lab.loss('plant', percent)
    outputs = loop.run(plant=['duration:=4.0'], controller=[f'controller.eps:={eps}'],
                       monitor=[f'bag_path:={bag}'])
    _check_outputs(outputs)
    plant = netlab.last_json(outputs['plant'][1])['plant']
    monitor = netlab.last_json(outputs['monitor'][1])['monitor']
    states = [m for _, m in read_bag(bag)[0]['/joint_states']]
    check_safe_realtime_run(plant, eps, states=states)
    assert plant['states_published'] == 4001
    assert monitor['states_lost'] == 4001 - len({stamp(m) for m in states})
    print(f"realtime, {percent} % loss, eps {eps}: braked {plant['periods_braked']}, lag p99 "
          f"{plant['answer_lag_p99']}, residual delays {plant['residual_delay_periods']}, "
          f"slips {plant['ticks_slipped']}, final error {monitor.get('output_error_final')}")


def _loopback_packets(lab, host):
    out = subprocess.run(lab.command(host, ['ip', '-s', '-j', 'link', 'show', 'lo']),
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out)[0]['stats64']['rx']['packets']


def _fast_dds_shared_memory(procs):
    """Return {node: Fast DDS shared-memory files it maps} for the nodes that map any."""
    found = {}
    for exe, proc in procs.items():
        with open(f'/proc/{proc.pid}/maps') as maps:
            files = {line.split()[-1] for line in maps if '/dev/shm/fastrtps' in line}
        if files:
            found[exe] = sorted(files)
    return found


def _stop_the_monitor_then_finish(run, seconds):
    """SIGSTOP the monitor for ``seconds``, wait for the plant, then stop the other nodes."""
    run.procs['monitor'].send_signal(signal.SIGSTOP)
    time.sleep(seconds)
    run.procs['monitor'].send_signal(signal.SIGCONT)
    run.end_of_run(120)


def test_on_one_host_the_nodes_keep_off_shared_memory_and_outlast_a_stopped_monitor(
        ros_env, tmp_path):
    # Subnet discovery (ROS 2's default): rmw_fastrtps leaves the transports to Fast DDS,
    # and the nodes choose UDPv4 (common.BUILTIN_TRANSPORTS). Over shared memory Fast DDS
    # marks the port of a reader that waited 1 s without progress as broken, for good, and
    # its writers block re-opening it (README, "Reliability"); over UDP a monitor stopped
    # for 3 s only falls behind, and counts what it lost.
    env = netlab.loop_environment(ros_env, profile=None, transports=None)
    bag = tmp_path / 'bag'
    with netlab.Lab(['arm']) as lab:
        run = netlab.LoopRun(lab, env)              # its handles, stop() and close()
        try:
            for exe, parameters in (('controller', ['controller.eps:=1.0']),
                                    ('monitor', [f'bag_path:={bag}']),
                                    ('plant', ['duration:=12.0', 'wait_for_subscribers:=2'])):
                run.start('arm', exe, *parameters, name=exe)
            end, running, shared = time.monotonic() + 60.0, False, {}
            while not (running or shared) and time.monotonic() < end:
                before = _loopback_packets(lab, 'arm')
                time.sleep(0.5)
                running = _loopback_packets(lab, 'arm') - before > 500   # the loop's datagrams
                shared = _fast_dds_shared_memory(run.procs)
            assert not shared, f'Fast DDS shared memory in use: {shared}'
            assert running, 'the loop did not start'
            _stop_the_monitor_then_finish(run, 3.0)
        finally:
            run.close()
    _check_outputs(run.outputs)
    plant = netlab.last_json(run.outputs['plant'][1])['plant']
    monitor = netlab.last_json(run.outputs['monitor'][1])['monitor']
    published, recorded = plant['states_published'], monitor['messages']['/joint_states']
    assert published == 12001 and not plant['diverged']
    assert recorded < published                                  # it fell behind, and lost
    assert monitor['plant_published'] == published               # the final count arrived
    assert monitor['states_lost'] == published - recorded        # counted exactly
    assert len(read_bag(bag)[0]['/joint_states']) == recorded
    print(f"one host, UDP: monitor stopped 3 s, lost {monitor['states_lost']}, plant tick "
          f"lateness max {plant['tick_lateness_ms_max']:.1f} ms")


# deaf: a monitor that has not (yet) matched the controller's reference judges nothing, and
# records the states all the same: the plant must wait for it too
@pytest.mark.parametrize('remaps', [(), ('/flma/reference:=/flma/not_the_reference',)],
                         ids=['judging', 'deaf'])
def test_on_one_host_lockstep_waits_for_a_monitor_that_falls_behind(ros_env, tmp_path, remaps):
    # Over UDP (subnet discovery, the nodes' own transport). With localhost discovery
    # rmw_fastrtps adds shared memory, and there a SIGSTOPped monitor froze the loop's
    # delivery at once in some runs, before the plant could hold a state for it
    # (README, "Reliability"): that would test Fast DDS, not the plant's waiting.
    env = netlab.loop_environment(ros_env, profile=None, transports=None)
    bag = tmp_path / 'bag'
    with netlab.Lab(['arm']) as lab:
        run = netlab.LoopRun(lab, env)              # its handles, stop() and close()
        try:
            run.procs['watch'] = lab.popen(
                'arm', [sys.executable, str(HERE / 'plant_watch.py')],
                dict(env, FASTDDS_BUILTIN_TRANSPORTS='UDPv4'),
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            run.start('arm', 'controller', 'controller.eps:=1.0', name='controller')
            run.start('arm', 'monitor', f'bag_path:={bag}', name='monitor', remaps=remaps)
            run.start('arm', 'plant', 'mode:=lockstep', 'duration:=10.0',
                      'wait_for_subscribers:=2', name='plant')
            heard = run.procs['watch'].stdout.readline().strip()
            assert heard == 'heard', "the plant never heard the monitor's progress"
            nodes = {exe: run.procs[exe] for exe in ('controller', 'monitor', 'plant')}
            assert not _fast_dds_shared_memory(nodes)
            _stop_the_monitor_then_finish(run, 1.5)     # the plant's lead of 500 is used up
        finally:
            run.close()
    _check_outputs(run.outputs)
    plant = netlab.last_json(run.outputs['plant'][1])['plant']
    assert plant['finished'] and plant['states_published'] == 10001
    assert plant['monitor_waits'] >= 1 and plant['monitor_waits_abandoned'] == 0
    assert netlab.last_json(run.outputs['monitor'][1])['monitor']['states_lost'] == 0
    messages, _ = read_bag(bag)
    assert bool(messages.get('/flma/reference')) == (not remaps)
    assert [stamp(m) for _, m in _unique_states(messages)] == \
        [k * 1_000_000 for k in range(10001)]
