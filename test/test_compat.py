"""The private rclpy members of flma_ros.ros.compat still behave as that module assumes."""

from builtin_interfaces.msg import Time
from flma_ros.ros import compat
from flma_ros.ros.node import FlmaNode
import pytest
from rcl_interfaces.msg import ParameterType
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock


@pytest.fixture
def context(request):
    """Return an rclpy context whose command line holds the test's ``-p`` rules."""
    rules = getattr(request, 'param', ('from_rule:=3',))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=0,
               args=['--ros-args'] + [arg for rule in rules for arg in ('-p', rule)])
    yield ctx
    rclpy.shutdown(context=ctx)


def test_this_rclpy_is_one_the_compat_module_was_checked_against():
    assert compat.check() is None, compat.check()
    assert compat.rclpy_version().startswith(compat.TESTED)


def test_parameter_overrides_are_those_rcl_resolved_for_the_node(context):
    node = Node('compat_probe', context=context, parameter_overrides=[
        Parameter('given', Parameter.Type.DOUBLE, 1.5)])
    try:
        overrides = compat.parameter_overrides(node)
        assert overrides['from_rule'] == 3 and overrides['given'] == 1.5
        assert not node.has_parameter('from_rule')      # read, not declared
    finally:
        node.destroy_node()


def test_the_clock_guard_sees_every_message_before_the_time_source(context):
    node = Node('compat_clock', context=context, parameter_overrides=[
        Parameter('use_sim_time', Parameter.Type.BOOL, True)])
    seen = []
    try:
        assert compat.guard_clock(node, lambda msg: seen.append(msg.clock.sec) or
                                  msg.clock.sec < 0)
        source = node._time_source                       # what guard_clock replaced
        source.clock_callback(Clock(clock=Time(sec=-5)))  # refused: no exception
        source.clock_callback(Clock(clock=Time(sec=7)))
        assert seen == [-5, 7]
        assert node.get_clock().now().nanoseconds == 7_000_000_000
        # the subscription made at start-up (use_sim_time) was remade with the guard
        assert source._clock_sub is not None
    finally:
        node.destroy_node()


@pytest.mark.parametrize('context', [('controller.eps:=0.5',)], indirect=True)
def test_an_empty_read_only_list_is_declared_with_its_type(context):
    class Probe(FlmaNode):
        NODE = 'controller'
        STATUS_NAME = 'probe'

        def build(self, settings):
            return None

    node = Probe(context=context)
    try:
        assert node.settings.controller.eps == 0.5       # the -p rule, through the overrides
        joint_names = node.describe_parameter('joint_names')
        assert joint_names.type == ParameterType.PARAMETER_STRING_ARRAY
        assert joint_names.read_only
        assert node.get_parameter('joint_names').value == []
        assert not node.set_parameters([Parameter('joint_names', Parameter.Type.STRING_ARRAY,
                                                  ['a'])])[0].successful
    finally:
        node.destroy_node()
