"""
Desired positions from trajectory_msgs/JointTrajectory messages, as one timeline of points.

A trajectory controller's command topic (``.../joint_trajectory``) carries
whole trajectories: points with ``time_from_start`` after the message's
stamp (its log time when the stamp is 0, "start now"). ``trajectory_points``
puts every message's points on one timeline in ns, a newer message
replacing the points of older ones from its own start on (as a
JointTrajectoryController does), with the selected joints' positions in
their order; ``analyze`` interpolates them linearly at the state stamps.
"""

from typing import List, NamedTuple, Optional, Sequence

from flma_ros.bag.typestore import TYPESTORE
import numpy as np

TRAJECTORY_TYPE = 'trajectory_msgs/msg/JointTrajectory'


class TrajectoryPoints(NamedTuple):
    """Points on one timeline: stamps [ns], positions (points, joints), names of the first."""

    stamps: np.ndarray
    position: np.ndarray
    names: List[str]
    messages: int


def _stamp(time) -> int:
    return int(time.sec) * 1_000_000_000 + int(time.nanosec)


def trajectory_points(raws: Sequence[bytes], log_times: Sequence[int],
                      joints: Sequence[str]) -> Optional[TrajectoryPoints]:
    """Return the points of every message with all of ``joints``, or None if there are none."""
    segments, first_names = [], []
    for raw, log_time in zip(raws, log_times):
        try:
            msg = TYPESTORE.deserialize_cdr(raw, TRAJECTORY_TYPE)
            names = list(msg.joint_names)
            at = [names.index(name) for name in joints]
        except Exception:  # noqa: B902 - another robot's joints, or a corrupt message
            continue
        first_names = first_names or names
        start = _stamp(msg.header.stamp) or int(log_time)
        times, rows = [], []
        for point in msg.points:
            values = np.asarray(point.positions, dtype=float)
            if values.size != len(names) or not np.isfinite(values[at]).all():
                continue
            times.append(start + _stamp(point.time_from_start))
            rows.append(values[at])
        if times:
            segments.append((start, np.asarray(times, dtype=np.int64), np.asarray(rows)))
    if not segments:
        return None
    segments.sort(key=lambda s: s[0])
    stamps, position = [], []
    for n, (start, times, rows) in enumerate(segments):
        end = segments[n + 1][0] if n + 1 < len(segments) else None
        keep = times < end if end is not None else np.ones(times.size, dtype=bool)
        stamps.append(times[keep])
        position.append(rows[keep])
    stamps, position = np.concatenate(stamps), np.concatenate(position)
    order = np.argsort(stamps, kind='stable')
    return TrajectoryPoints(stamps[order], position[order], first_names, len(raws))
