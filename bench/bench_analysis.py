"""
Benchmark bag decoding and analysis.

Writes a bag of ``--messages`` /joint_states messages (1 kHz stamps) and
measures, side by side in one run: flma_ros's reader (numpy views over the
shared CDR layout) against a plain loop of rosbags' ``deserialize_cdr`` per
message; then the full ``analyze`` of the bag. ``--hour`` also writes and
analyses a one-hour 1 kHz bag with /joint_states, /flma/reference and
/effort_controller/commands (10.8 million messages, about 2.2 GB).

Usage: python bench/bench_analysis.py [--messages N] [--hour]
"""

from pathlib import Path
import sys
import tempfile
import time

from flma_ros.analysis import analyze_run
from flma_ros.bag_reader import float_array_layout, joint_state_layout, read_run
from flma_ros.cli import ArgumentParser
import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

TS = get_typestore(Stores.ROS2_JAZZY)


def _template(msgtype):
    if msgtype == 'std_msgs/msg/Float64MultiArray':
        cls, layout = TS.types[msgtype], TS.types['std_msgs/msg/MultiArrayLayout']
        raw = bytearray(TS.serialize_cdr(cls(layout=layout(dim=[], data_offset=0),
                                             data=np.zeros(4)), msgtype))
        return raw, None, float_array_layout(bytes(raw))[0]['data'][0]
    js = TS.types['sensor_msgs/msg/JointState']
    header = TS.types['std_msgs/msg/Header']
    stamp = TS.types['builtin_interfaces/msg/Time']
    msg = js(header=header(stamp=stamp(sec=0, nanosec=0), frame_id=''),
             name=['joint1', 'joint2', 'joint3', 'joint4'], position=np.zeros(4),
             velocity=np.zeros(4), effort=np.zeros(4))
    raw = bytearray(TS.serialize_cdr(msg, msgtype))
    return raw, 4, joint_state_layout(bytes(raw))[1]['position'][0]


def write_bag(path: Path, n: int, topics):
    """Write n messages per topic with 1 kHz stamps and a decaying trajectory."""
    templates = {topic: _template(msgtype) for topic, msgtype in topics.items()}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {topic: writer.add_connection(topic, msgtype, typestore=TS)
                       for topic, msgtype in topics.items()}
        for k in range(n):
            ns = k * 1_000_000
            value = np.full(4, 0.5 + 0.5 * np.exp(-k * 1e-3)).tobytes()
            for topic, (buf, stamp_at, values_at) in templates.items():
                if stamp_at is not None:
                    buf[4:8] = (ns // 1_000_000_000).to_bytes(4, 'little')
                    buf[8:12] = (ns % 1_000_000_000).to_bytes(4, 'little')
                buf[values_at:values_at + 32] = value
                writer.write(connections[topic], ns + 1, bytes(buf))


def plain_loop(path: Path) -> float:
    """Read and deserialize every /joint_states message with rosbags; return seconds."""
    start = time.perf_counter()
    positions = []
    with AnyReader([path], default_typestore=TS) as reader:
        wanted = [c for c in reader.connections if c.topic == '/joint_states']
        for connection, _, raw in reader.messages(connections=wanted):
            positions.append(TS.deserialize_cdr(raw, connection.msgtype).position)
    np.array(positions)
    return time.perf_counter() - start


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--messages', type=int, default=1_000_000)
    parser.add_argument('--hour', action='store_true')
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'states'
        write_bag(bag, args.messages, {'/joint_states': 'sensor_msgs/msg/JointState'})
        plain = plain_loop(bag)
        start = time.perf_counter()
        run = read_run(bag)
        ours = time.perf_counter() - start
        assert run.q.shape == (args.messages, 4)
        assert abs(run.q[-1, 0] - (0.5 + 0.5 * np.exp(-(args.messages - 1) * 1e-3))) < 1e-12
        start = time.perf_counter()
        analyze_run(run, reference=np.full(4, 0.5))
        analysis = time.perf_counter() - start
        rows.append((f'decode {args.messages} /joint_states: rosbags deserialize_cdr loop',
                     f'{plain:.2f} s', '1x'))
        rows.append((f'decode {args.messages} /joint_states: flma_ros reader', f'{ours:.2f} s',
                     f'{plain / ours:.1f}x (target >= 3x)'))
        rows.append(('metrics of that run', f'{analysis:.2f} s', ''))
        if args.hour:
            hour = Path(tmp) / 'hour'
            write_bag(hour, 3_600_000, {'/joint_states': 'sensor_msgs/msg/JointState',
                                        '/flma/reference': 'sensor_msgs/msg/JointState',
                                        '/effort_controller/commands':
                                        'std_msgs/msg/Float64MultiArray'})
            start = time.perf_counter()
            analyze_run(read_run(hour))
            rows.append(('analyze a one-hour 1 kHz bag (3 topics, 10.8 M messages)',
                         f'{time.perf_counter() - start:.1f} s', 'target < 60 s'))
    print('| task | time | ratio / target |')
    print('| --- | --- | --- |')
    for row in rows:
        print('| ' + ' | '.join(row) + ' |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
