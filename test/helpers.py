"""Helpers the node tests share: reading bags and outputs, the offline reference run."""

import json
import math
from pathlib import Path

from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.model import ArmModel
from flma_ros.simulation import initial_state, simulate
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
import yaml

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def read_bag(path):
    """Return {topic: [(receive_ns, message), ...]} and the bag's custom data."""
    out = {}
    with AnyReader([Path(path)], default_typestore=TYPESTORE) as reader:
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (timestamp, reader.deserialize(raw, connection.msgtype)))
    info = yaml.safe_load((Path(path) / 'metadata.yaml').read_text())
    return out, info['rosbag2_bagfile_information'].get('custom_data') or {}


def stamp(msg) -> int:
    """Return a message's header stamp in nanoseconds."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def last_json(text: str) -> dict:
    """Return the last JSON line a node printed."""
    lines = [line for line in text.splitlines() if line.startswith('{')]
    return json.loads(lines[-1])


def offline_fig2(duration: float, period: float = 1e-3, delay: int = 0, eps: float = 0.01):
    """Return the Fig. 2 scenario simulated offline (eps = 0.01, exact gain, x(0) of eq. 160)."""
    model = ArmModel.paper()
    q0, qd0 = initial_state()
    controller = FeedbackLinearization(model, eps, 50.0, 'exact', period=period, delay=delay)
    return simulate(controller, ConstantReference(math.pi / 6), q0, qd0, duration, period,
                    delay=delay)
