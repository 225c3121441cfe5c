"""
What every flma_ros node does the same way, written once.

``FlmaNode`` takes its parameters from the settings layer: it refuses a
name no node of the package has (with the nearest known name), ignores
those of the package's other nodes, validates every value, declares each
parameter with a descriptor (description and unit, type, range,
read-only), guards run-time changes (refused with the reason, or applied
as a whole; an unknown name with the nearest known one, as at start-up),
and publishes its status on /diagnostics. A node subclass
only says how to build its configuration from its settings and how to
apply it.
"""

from array import array
from copy import copy
import sys
import time
from typing import Any, List

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from flma_ros import params as layer
from flma_ros.ros import compat
from flma_ros.ros.diagnostics import LEVELS
from flma_ros.ros.qos import STATUS_QOS
from flma_ros.ros.topics import DIAGNOSTICS
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

ROS_TYPES = {
    'float': Parameter.Type.DOUBLE, 'int': Parameter.Type.INTEGER, 'bool': Parameter.Type.BOOL,
    'str': Parameter.Type.STRING, 'floats': Parameter.Type.DOUBLE_ARRAY,
    'ints': Parameter.Type.INTEGER_ARRAY, 'strs': Parameter.Type.STRING_ARRAY,
}


class ConfigurationError(ValueError):
    """A bad parameter at start-up: the process ends with this one line and exit code 2."""


#: ``-p [node:]name:=value`` rules of this process's command line: (node, name, value)
COMMAND_LINE: List[tuple] = []


def command_line_parameters(argv) -> List[tuple]:
    """
    Return the ``-p`` rules of a ROS command line as (node or '', name, value).

    rcl drops a ``-p`` whose type differs from a --params-file entry of the same
    name (``-p nice:=abc`` after a file with ``nice: 5``) without a word; the
    nodes read the rules themselves so that such a value is refused instead.
    """
    rules, ros, i = [], False, 0
    while i < len(argv):
        arg = argv[i]
        if arg == '--ros-args':
            ros = True
        elif arg == '--':
            ros = False
        elif ros and arg in ('-p', '--param') and i + 1 < len(argv) and ':=' in argv[i + 1]:
            target, raw = argv[i + 1].split(':=', 1)
            node, _, name = target.rpartition(':')
            try:
                value = yaml.safe_load(raw) if raw else ''
            except yaml.YAMLError:
                value = raw
            rules.append((node.lstrip('/'), name, value))
            i += 1
        i += 1
    return rules


def plain(value) -> Any:
    """Return a parameter value as plain Python (tuples for arrays, None for NOT_SET)."""
    if isinstance(value, (array, list, tuple)):
        return tuple(value.tolist() if isinstance(value, array) else value)
    return value


def descriptor(name: str, spec: layer.Spec) -> ParameterDescriptor:
    """Return the ROS descriptor of one parameter: description, type, range, read-only."""
    unit = f' [{spec.unit}]' if spec.unit else ''
    out = ParameterDescriptor(name=name, type=ROS_TYPES[spec.kind].value,
                              description=spec.description + unit,
                              additional_constraints=spec.constraints(),
                              read_only=spec.read_only)
    if spec.minimum is not None or spec.maximum is not None:
        if spec.kind == 'float':
            out.floating_point_range = [FloatingPointRange(
                from_value=float(spec.minimum if spec.minimum is not None
                                 else -sys.float_info.max),
                to_value=float(spec.maximum if spec.maximum is not None
                               else sys.float_info.max), step=0.0)]
        elif spec.kind == 'int':
            out.integer_range = [IntegerRange(
                from_value=int(spec.minimum if spec.minimum is not None else -sys.maxsize),
                to_value=int(spec.maximum if spec.maximum is not None else sys.maxsize), step=1)]
    return out


def to_ros(name: str, spec: layer.Spec, value) -> Parameter:
    """Return a typed rclpy Parameter (lists for arrays, so that empty ones keep their type)."""
    return Parameter(name, ROS_TYPES[spec.kind], list(value) if isinstance(value, tuple)
                     else value)


class FlmaNode(Node):
    """
    A node whose parameters come from the settings layer.

    Subclasses set ``NODE`` (``plant``, ``controller`` or ``monitor``) and define
    ``build(settings)`` (return the node's configuration, or raise ValueError),
    ``apply(config)`` (switch to it; called at start and after each accepted
    change) and ``status()`` (level name, message, values for /diagnostics).
    """

    NODE = ''
    #: name of the node's /diagnostics status
    STATUS_NAME = ''

    def __init__(self, **kwargs):
        # rclpy refuses an undeclared name before any callback runs, with the reason
        # 'Invalid access to undeclared parameter(s): []'; allowed here, ``_on_set`` refuses
        # it with the nearest known name, as at start-up (nothing undeclared is ever set)
        kwargs.setdefault('allow_undeclared_parameters', True)
        super().__init__(self.NODE, **kwargs)
        self.clock_rejected = 0
        self._ready_since = None
        problem = compat.check()
        if problem:
            self.get_logger().warning(problem)
        compat.guard_clock(self, self._refuse_clock)
        specs = layer.NODES[self.NODE].specs()
        overrides = compat.parameter_overrides(self)
        overrides.update({name: value for node, name, value in COMMAND_LINE
                          if node in ('', self.NODE)})
        try:
            layer.check_names(self.NODE, overrides)
            self.settings = layer.node_defaults(self.NODE).with_values(
                {name: plain(value) for name, value in overrides.items() if name in specs})
            self.config = self.build(self.settings)
        except ValueError as err:
            raise ConfigurationError(str(err)) from err
        self._specs = specs
        for name, value in self.settings.flat().items():
            self._declare(to_ros(name, specs[name], value), descriptor(name, specs[name]))
        self.add_pre_set_parameters_callback(self._coerce_changes)
        self.add_on_set_parameters_callback(self._on_set)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS, STATUS_QOS)
        self.steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.apply(self.config)

    def ready_for(self, ready: bool, seconds: float) -> bool:
        """Return whether ``ready`` has held for ``seconds`` of steady time (reset when not)."""
        if not ready:
            self._ready_since = None
            return False
        now = time.monotonic()
        self._ready_since = self._ready_since or now
        return now - self._ready_since >= seconds

    def _refuse_clock(self, msg) -> bool:
        """Return whether a /clock message holds a time rclpy cannot take (and say so)."""
        if msg.clock.sec >= 0 and msg.clock.nanosec < 1_000_000_000:
            return False
        self.clock_rejected += 1
        self.get_logger().warning(f'rejected a /clock message with time {msg.clock.sec} '
                                  f's {msg.clock.nanosec} ns', throttle_duration_sec=1.0)
        return True

    def _declare(self, parameter: Parameter, desc: ParameterDescriptor) -> None:
        if not (isinstance(parameter.value, list) and not parameter.value):
            self.declare_parameter(parameter.name, parameter.value, desc, ignore_override=True)
            return
        # an empty list has no type to infer: declare the type (writable), set the value, then
        # give the parameter its descriptor (read-only ones too)
        writable = copy(desc)
        writable.read_only = False
        self.declare_parameter(parameter.name, parameter.type_, writable, ignore_override=True)
        self.set_parameters([parameter])
        self.set_descriptor(parameter.name, desc)

    # -- run-time changes -------------------------------------------------------------

    def _coerce_changes(self, parameters: List[Parameter]) -> List[Parameter]:
        """Give a change the parameter's type where its value means it (1 for 1.0, ...)."""
        out = []
        for p in parameters:
            spec = self._specs.get(p.name)
            if spec is not None and p.type_ != ROS_TYPES[spec.kind]:
                try:
                    p = to_ros(p.name, spec, spec.convert(p.name, plain(p.value)))
                except ValueError:
                    pass                # the wrong type stays: rclpy refuses it with the reason
            out.append(p)
        return out

    def _on_set(self, parameters: List[Parameter]) -> SetParametersResult:
        unknown = [p.name for p in parameters if not self.has_parameter(p.name)]
        if unknown:
            return SetParametersResult(successful=False,
                                       reason=layer.unknown_parameter(self.NODE, unknown[0]))
        changes = {p.name: plain(p.value) for p in parameters if p.name in self._specs}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            settings = self.settings.with_values(changes)
            config = self.build(settings)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        except Exception as err:  # noqa: B902 - no parameter call may take the node down
            self.get_logger().error(f'refused a parameter change: {err!r}')
            return SetParametersResult(successful=False, reason=f'internal error: {err!r}')
        self.settings, self.config = settings, config
        self.apply(config)
        return SetParametersResult(successful=True)

    # -- what subclasses define -----------------------------------------------------------

    def build(self, settings):
        """Return the node's configuration from its settings, or raise ValueError."""
        raise NotImplementedError

    def apply(self, config) -> None:
        """Switch to a configuration (at start and after an accepted change)."""

    def status(self):
        """Return (level name, message, {key: value}) for /diagnostics."""
        raise NotImplementedError

    # -- status -------------------------------------------------------------------------

    def start_diagnostics(self, period: float) -> None:
        """Publish ``status()`` on /diagnostics every ``period`` seconds of steady time."""
        self.create_timer(period, self.publish_diagnostics, clock=self.steady_clock)

    def statuses(self) -> List[tuple]:
        """Return (status name, level name, message, values) of each part of the node."""
        return [(self.STATUS_NAME, *self.status())]

    def diagnostics_stamp(self):
        """Return the stamp of a /diagnostics message: now, on the node's clock."""
        return self.get_clock().now().to_msg()

    def diagnostic_array(self) -> DiagnosticArray:
        """Return the status of each part of the node as a DiagnosticArray."""
        msg = DiagnosticArray()
        for name, level, message, values in self.statuses():
            status = DiagnosticStatus(name=name, hardware_id='flma', level=LEVELS[level],
                                      message=message)
            status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
            msg.status.append(status)
        msg.header.stamp = self.diagnostics_stamp()
        return msg

    def publish_diagnostics(self) -> DiagnosticArray:
        """Publish the node's status on /diagnostics; return the message."""
        msg = self.diagnostic_array()
        self.diagnostics_pub.publish(msg)
        return msg
