"""
Benchmark bag decoding and analysis.

Writes a bag of ``--messages`` /joint_states messages (1 kHz stamps) and
measures, side by side in one run: flma_ros's reader (numpy views over the
shared CDR layouts) against a plain loop of rosbags' ``deserialize_cdr`` per
message; the same for a bag where a gripper publishes its own JointState on
the topic every tenth period (two layouts); then the full ``analyze`` of the
first bag. Then a ``--seconds`` (60) 1 kHz bag with /joint_states,
/flma/reference and /effort_controller/commands: reading its storage, then
decoding its messages with ``flma_ros.bag.cdr`` and with a
``deserialize_cdr`` loop, and its whole analysis. ``--hour`` also writes and
analyses a one-hour 1 kHz bag of those three topics (10.8 million messages,
about 2.2 GB).

Usage: python bench/bench_analysis.py [--messages N] [--seconds S] [--hour]
"""

from pathlib import Path
import sys
import tempfile
import time

from flma_ros.bag.cdr import (decode_float_arrays, decode_joint_states, float_array_layout,
                              joint_state_layout)
from flma_ros.bag.reader import read_run
from flma_ros.bag.storage import read_storage
from flma_ros.bag.typestore import TYPESTORE as TS
from flma_ros.tools.analyze import analyze_run, Options
from flma_ros.tools.cli import ArgumentParser
import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

LOOP = {'/joint_states': 'sensor_msgs/msg/JointState',
        '/flma/reference': 'sensor_msgs/msg/JointState',
        '/effort_controller/commands': 'std_msgs/msg/Float64MultiArray'}
NAMES = ['joint1', 'joint2', 'joint3', 'joint4']
GRIPPER = ['gripper_left', 'gripper_right']


def _template(msgtype, names=NAMES):
    if msgtype == 'std_msgs/msg/Float64MultiArray':
        cls, layout = TS.types[msgtype], TS.types['std_msgs/msg/MultiArrayLayout']
        raw = bytearray(TS.serialize_cdr(cls(layout=layout(dim=[], data_offset=0),
                                             data=np.zeros(4)), msgtype))
        return raw, None, float_array_layout(bytes(raw)).data.offset
    js = TS.types['sensor_msgs/msg/JointState']
    header = TS.types['std_msgs/msg/Header']
    stamp = TS.types['builtin_interfaces/msg/Time']
    zeros = np.zeros(len(names))
    msg = js(header=header(stamp=stamp(sec=0, nanosec=0), frame_id=''),
             name=list(names), position=zeros, velocity=zeros, effort=zeros)
    raw = bytearray(TS.serialize_cdr(msg, msgtype))
    return raw, 4, joint_state_layout(bytes(raw)).position.offset


def _stamp(buf, ns):
    buf[4:8] = (ns // 1_000_000_000).to_bytes(4, 'little')
    buf[8:12] = (ns % 1_000_000_000).to_bytes(4, 'little')


def write_bag(path: Path, n: int, topics, gripper: bool = False):
    """Write n messages per topic with 1 kHz stamps and a decaying trajectory."""
    templates = {topic: _template(msgtype) for topic, msgtype in topics.items()}
    other = _template('sensor_msgs/msg/JointState', GRIPPER)[0]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {topic: writer.add_connection(topic, msgtype, typestore=TS)
                       for topic, msgtype in topics.items()}
        for k in range(n):
            ns = k * 1_000_000
            value = np.full(4, 0.5 + 0.5 * np.exp(-k * 1e-3)).tobytes()
            for topic, (buf, stamp_at, values_at) in templates.items():
                if stamp_at is not None:
                    _stamp(buf, ns)
                buf[values_at:values_at + 32] = value
                writer.write(connections[topic], ns + 1, bytes(buf))
            if gripper and k % 10 == 5:
                _stamp(other, ns)
                writer.write(connections['/joint_states'], ns + 2, bytes(other))


def plain_loop(path: Path) -> float:
    """Deserialize every /joint_states message with rosbags, keep the arm's; return seconds."""
    start = time.perf_counter()
    positions = []
    with AnyReader([path], default_typestore=TS) as reader:
        wanted = [c for c in reader.connections if c.topic == '/joint_states']
        for connection, _, raw in reader.messages(connections=wanted):
            msg = TS.deserialize_cdr(raw, connection.msgtype)
            if list(msg.name) == NAMES:
                positions.append(msg.position)
    np.array(positions)
    return time.perf_counter() - start


def _timed(function, *args):
    start = time.perf_counter()
    result = function(*args)
    return result, time.perf_counter() - start


def loop_bag_rows(path: Path, seconds: float):
    """Return the rows of a ``seconds`` long 1 kHz bag of the loop's three topics."""
    n = int(seconds * 1000)
    write_bag(path, n, LOOP)
    contents, read = _timed(read_storage, path)
    states = contents.topics['/joint_states'].raws + contents.topics['/flma/reference'].raws
    commands = contents.topics['/effort_controller/commands'].raws
    _, ours = _timed(lambda: (decode_joint_states(states), decode_float_arrays(commands)))

    def plain():
        for raw in states:
            np.asarray(TS.deserialize_cdr(raw, 'sensor_msgs/msg/JointState').position)
        for raw in commands:
            np.asarray(TS.deserialize_cdr(raw, 'std_msgs/msg/Float64MultiArray').data)

    _, loop = _timed(plain)
    run, reading = _timed(read_run, path)
    _, metrics = _timed(analyze_run, run, Options(output='sigma'))
    label = f'{seconds:g} s 1 kHz bag (3 topics, {3 * n} messages)'
    return [(f'{label}: read the storage (mcap package)', f'{read:.2f} s', ''),
            (f'{label}: decode, rosbags deserialize_cdr loop', f'{loop:.2f} s', '1x'),
            (f'{label}: decode, flma_ros.bag.cdr', f'{ours:.2f} s', f'{loop / ours:.1f}x'),
            ('analyze that bag: read_run + analyze_run', f'{reading + metrics:.2f} s',
             f'read_run {reading:.2f} s')]


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--messages', type=int, default=1_000_000)
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--hour', action='store_true')
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, gripper in (('', False), (' with a gripper every 10th', True)):
            bag = Path(tmp) / f'states{label.strip()[:4]}'
            write_bag(bag, args.messages, {'/joint_states': 'sensor_msgs/msg/JointState'},
                      gripper)
            plain = plain_loop(bag)
            start = time.perf_counter()
            run = read_run(bag)
            ours = time.perf_counter() - start
            assert run.q.shape == (args.messages, 4)
            assert abs(run.q[-1, 0] - (0.5 + 0.5 * np.exp(-(args.messages - 1) * 1e-3))) < 1e-12
            total = args.messages + (args.messages + 4) // 10 * gripper
            rows.append((f'decode {total} /joint_states{label}: rosbags deserialize_cdr loop',
                         f'{plain:.2f} s', '1x'))
            rows.append((f'decode {total} /joint_states{label}: flma_ros reader',
                         f'{ours:.2f} s', f'{plain / ours:.1f}x (target >= 3x)'))
            if not gripper:
                start = time.perf_counter()
                analyze_run(run, Options(reference=np.full(4, 0.5)))
                rows.append(('metrics of that run', f'{time.perf_counter() - start:.2f} s', ''))
        rows += loop_bag_rows(Path(tmp) / 'loop', args.seconds)
        if args.hour:
            hour = Path(tmp) / 'hour'
            write_bag(hour, 3_600_000, LOOP)
            start = time.perf_counter()
            analyze_run(read_run(hour), Options(output='sigma'))
            rows.append(('analyze a one-hour 1 kHz bag (3 topics, 10.8 M messages)',
                         f'{time.perf_counter() - start:.1f} s', 'target < 60 s'))
    print('| task | time | ratio / target |')
    print('| --- | --- | --- |')
    for row in rows:
        print('| ' + ' | '.join(row) + ' |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
