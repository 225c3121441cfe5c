"""Conversions between the standard ROS 2 messages and numpy arrays, with validation."""

from typing import NamedTuple, Optional, Sequence

from builtin_interfaces.msg import Time
from flma_ros.control.trajectory import TrajectoryData, TrajectoryPoint
from flma_ros.ros.topics import JOINT_ERROR_QUANTITIES
import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

#: a JointState with more names is refused before any work (a robot has far fewer)
MAX_JOINT_NAMES = 1000
#: a JointTrajectory with more points is refused before any work
MAX_POINTS = 100_000
#: an effort command's layout label: ``answers=<ns>``, the stamp of the state it answers,
#: and, when it is meant for a later period, `` acts=<ns>``, the stamp of that period
ANSWERS = 'answers='
ACTS = 'acts='


def tracking_error_labels(n_joints: int) -> tuple:
    """Return the /flma/tracking_error entries in order (the message's layout label)."""
    return tuple(f'e{i + 1}' for i in range(n_joints)) \
        + tuple(f'eta{i + 1}' for i in range(n_joints)) + ('norm', 'radius')


def stamp_ns(stamp) -> int:
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def to_stamp(nanoseconds: int) -> Time:
    """Return integer nanoseconds as builtin_interfaces/Time."""
    sec, nanosec = divmod(int(nanoseconds), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def joint_arrays(msg: JointState, joint_names: Sequence[str], need_velocity: bool = True):
    """
    Return (stamp_ns, position, velocity) in ``joint_names`` order, mapping joints by name.

    Joints the message has beyond ``joint_names`` (a gripper's, another arm's)
    are ignored, as a joint_state_broadcaster publishes every joint. The work
    is linear in the message's size, which is bounded.

    Raises
    ------
    ValueError
        Naming the problem: too many names, repeated or missing joint names,
        arrays of the wrong length, a missing velocity, or non-finite values.

    """
    names = msg.name
    if len(names) > MAX_JOINT_NAMES:
        raise ValueError(f'{len(names)} joint names: more than {MAX_JOINT_NAMES}')
    index = {}
    for i, name in enumerate(names):
        if name in index:
            raise ValueError(f'repeated joint name {_short(name)}')
        index[name] = i
    missing = [n for n in joint_names if n not in index]
    if missing:
        raise ValueError(f'missing joint(s): {", ".join(missing)}')
    if len(msg.position) != len(names):
        raise ValueError(f'position has {len(msg.position)} entries for {len(names)} names')
    if need_velocity and len(msg.velocity) != len(names):
        raise ValueError(f'velocity has {len(msg.velocity)} entries for {len(names)} names'
                         if len(msg.velocity) else 'velocity is missing')
    order = [index[n] for n in joint_names]
    position = np.asarray(msg.position, dtype=float)[order]
    velocity = np.asarray(msg.velocity, dtype=float)[order] if len(msg.velocity) \
        else np.full(len(order), np.nan)
    if not np.isfinite(position).all():
        raise ValueError('position contains non-finite values')
    if need_velocity and not np.isfinite(velocity).all():
        raise ValueError('velocity contains non-finite values')
    return stamp_ns(msg.header.stamp), position, velocity


class JointStateReader:
    """
    ``joint_arrays`` for a stream of states: the name order of the last message is kept.

    A robot publishes the same names in the same order in every state, so the
    mapping by name is worked out once, and again only when the names change.
    """

    def __init__(self, joint_names: Sequence[str], need_velocity: bool = True):
        self.joint_names = tuple(joint_names)
        self.need_velocity = need_velocity
        self._names = None               # the names of the last message that mapped
        self._order = None

    def read(self, msg: JointState):
        """Return (stamp_ns, position, velocity), or raise ValueError as ``joint_arrays``."""
        if msg.name != self._names:
            stamp, position, velocity = joint_arrays(msg, self.joint_names, self.need_velocity)
            index = {name: i for i, name in enumerate(msg.name)}
            self._names, self._order = list(msg.name), [index[n] for n in self.joint_names]
            return stamp, position, velocity
        n = len(self._names)
        if len(msg.position) != n or (self.need_velocity and len(msg.velocity) != n):
            return joint_arrays(msg, self.joint_names, self.need_velocity)   # says what is wrong
        position = np.asarray(msg.position, dtype=float)[self._order]
        velocity = np.asarray(msg.velocity, dtype=float)[self._order] if len(msg.velocity) \
            else np.full(len(self._order), np.nan)
        if not np.isfinite(position).all():
            raise ValueError('position contains non-finite values')
        if self.need_velocity and not np.isfinite(velocity).all():
            raise ValueError('velocity contains non-finite values')
        return stamp_ns(msg.header.stamp), position, velocity

    def effort(self, msg: JointState):
        """Return the effort of the last message read, in joint order, or None if it has none."""
        if self._order is None or len(msg.effort) != len(msg.name) or msg.name != self._names:
            return None
        effort = np.asarray(msg.effort, dtype=float)[self._order]
        return effort if np.isfinite(effort).all() else None


class EffortCommand(NamedTuple):
    """An effort command as ``command_array`` reads it."""

    tau: np.ndarray
    answers: Optional[int]          # stamp [ns] of the state it answers (None: not said)
    acts: Optional[int]             # stamp [ns] of the period it is meant for (None: not said)


def command_label(answers: int, acts: Optional[int] = None) -> str:
    """
    Return the layout label of a command answering state ``answers`` meant for ``acts``.

    ``acts`` is written only when it names a later period than the state's
    own: a command without it is meant for the period of the state it
    answers, as before ``acts`` existed.
    """
    label = f'{ANSWERS}{int(answers)}'
    if acts is not None and int(acts) != int(answers):
        label += f' {ACTS}{int(acts)}'
    return label


class CommandWriter:
    """Effort commands (``command_message``) written into one reused message."""

    def __init__(self, n_joints: int):
        self.msg = Float64MultiArray()
        self._dim = MultiArrayDimension(size=n_joints, stride=n_joints)
        self.msg.layout.dim = [self._dim]

    def write(self, tau, answers: int, acts: Optional[int] = None) -> Float64MultiArray:
        """Return the message holding ``tau``, the state it answers and the period it is for."""
        self.msg.data = tau.tolist() if isinstance(tau, np.ndarray) else [float(v) for v in tau]
        self._dim.label = command_label(answers, acts)
        self.msg.layout.dim = [self._dim]
        return self.msg


class JointStateWriter:
    """
    JointStates as the plant publishes them, written into one reused message.

    The controlled joints, then any locked ones at their fixed positions
    (velocity and effort 0); without ``effort`` (a reference) the message has
    position and velocity only.
    """

    def __init__(self, joint_names: Sequence[str], locked_names: Sequence[str] = (),
                 locked_positions: Sequence[float] = ()):
        self.msg = JointState(name=list(joint_names) + list(locked_names))
        self._locked = [float(v) for v in locked_positions]
        self._zeros = [0.0] * len(self._locked)

    def write(self, stamp: int, position: np.ndarray, velocity: np.ndarray,
              effort: Optional[np.ndarray] = None) -> JointState:
        """Return the message stamped ``stamp`` [ns], holding these arrays."""
        msg = self.msg
        msg.header.stamp = to_stamp(stamp)
        msg.position = position.tolist() + self._locked
        msg.velocity = velocity.tolist() + self._zeros
        if effort is not None:
            msg.effort = effort.tolist() + self._zeros
        return msg


def positions_of(msg: JointState, joint_names: Sequence[str]) -> dict:
    """Return {name: position} of those of ``joint_names`` the message has (finite ones)."""
    wanted = set(joint_names)
    out = {}
    if len(msg.position) == len(msg.name):
        for name, value in zip(msg.name, msg.position):
            if name in wanted and np.isfinite(value):
                out[name] = float(value)
    return out


def _short(name: str, limit: int = 40) -> str:
    """Return a name quoted for a log line, cut at ``limit`` characters."""
    return repr(name) if len(name) <= limit else repr(name[:limit]) + '...'


def joint_state(stamp: int, joint_names: Sequence[str], position, velocity=(),
                effort=()) -> JointState:
    """Return a sensor_msgs/JointState stamped with integer nanoseconds."""
    msg = JointState()
    msg.header.stamp = to_stamp(stamp)
    msg.name = list(joint_names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def command_message(tau, answers: int, acts: Optional[int] = None) -> Float64MultiArray:
    """
    Return an effort command: the torques, the state they answer, the period they are for.

    The data are the torques alone, as ros2_control's JointGroupEffortController
    takes them; the stamps (integer nanoseconds) are in the layout's label
    ``answers=<ns>`` or ``answers=<ns> acts=<ns>`` (``command_label``), which
    such a controller ignores.
    """
    msg = float_array(tau)
    msg.layout.dim = [MultiArrayDimension(label=command_label(answers, acts),
                                          size=len(msg.data), stride=len(msg.data))]
    return msg


def _label_stamps(label: str):
    """Return (answers, acts) of a command's layout label; None for what it does not say."""
    fields = {}
    for token in label.split():
        for key in (ANSWERS, ACTS):
            if token.startswith(key):
                try:
                    fields[key] = int(token[len(key):])
                except ValueError:
                    pass
    return fields.get(ANSWERS), fields.get(ACTS)


def command_array(msg: Float64MultiArray, n_joints: int) -> EffortCommand:
    """
    Return (torques, stamp of the state answered, stamp of the period meant) of a command.

    Either stamp is None where the label does not say it (a ros2_control-style
    controller writes no label: its commands act at once).

    Raises
    ------
    ValueError
        Naming the problem: the wrong number of values, non-finite values.

    """
    if len(msg.data) != n_joints:
        raise ValueError(f'command has {len(msg.data)} values, expected {n_joints}')
    values = np.asarray(msg.data, dtype=float)
    if not np.isfinite(values).all():
        raise ValueError('command contains non-finite values')
    answers = acts = None
    if len(msg.layout.dim) == 1:
        answers, acts = _label_stamps(msg.layout.dim[0].label)
    return EffortCommand(values, answers, acts)


def joint_errors(joint_names: Sequence[str], e, eta) -> Float64MultiArray:
    """
    Return /flma/joint_tracking_error: the errors per joint, labelled (topics.py says how).

    Rows ``JOINT_ERROR_QUANTITIES``: e = sigma - y, eta = theta - y and the
    joint's share of the norm, sqrt(e_i^2 + eta_i^2); one column per joint.
    """
    e, eta = np.asarray(e, dtype=float), np.asarray(eta, dtype=float)
    n = len(joint_names)
    msg = Float64MultiArray()
    msg.data = np.concatenate([e, eta, np.hypot(e, eta)]).tolist()
    rows = len(JOINT_ERROR_QUANTITIES)
    msg.layout.dim = [MultiArrayDimension(label=','.join(JOINT_ERROR_QUANTITIES), size=rows,
                                          stride=rows * n),
                      MultiArrayDimension(label=','.join(joint_names), size=n, stride=n)]
    return msg


def float_array(values, labels: Sequence[str] = ()) -> Float64MultiArray:
    """Return a Float64MultiArray; ``labels`` name its entries in the layout."""
    msg = Float64MultiArray()
    msg.data = [float(v) for v in values]
    if labels:
        msg.layout.dim = [MultiArrayDimension(label=','.join(labels), size=len(labels),
                                              stride=len(labels))]
    return msg


def trajectory_data(msg) -> TrajectoryData:
    """
    Return a trajectory_msgs/JointTrajectory as plain data (validated by ``make_trajectory``).

    ``header.stamp`` becomes the start in seconds on the states' clock (0: now);
    each point's ``time_from_start`` seconds after it. A message with more joint
    names or points than ``MAX_JOINT_NAMES`` / ``MAX_POINTS`` is refused before
    any work.
    """
    if len(msg.joint_names) > MAX_JOINT_NAMES or len(msg.points) > MAX_POINTS:
        raise ValueError(f'trajectory has {len(msg.joint_names)} joint names and '
                         f'{len(msg.points)} points: at most {MAX_JOINT_NAMES} and '
                         f'{MAX_POINTS}')
    points = [TrajectoryPoint(p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                              list(p.positions), list(p.velocities), list(p.accelerations))
              for p in msg.points]
    return TrajectoryData(list(msg.joint_names), points, stamp_ns(msg.header.stamp) * 1e-9)
