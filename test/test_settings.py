"""One settings layer: every parameter declared once, described, checked, and shared."""

import dataclasses
import json
import math
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from flma_ros import params as layer
from flma_ros.params import node_defaults, node_settings, NODES, SettingsError
from flma_ros.params.files import default_config_path
from flma_ros.ros.qos import LATCHED_QOS
import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
from std_msgs.msg import String
import yaml

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _packaged():
    """Return the packaged file's parameters as {dotted name: value}, read with plain YAML."""
    document = yaml.safe_load(default_config_path().read_text())
    assert set(document) == {'/**'}, 'every default sits in the shared block'
    return layer.flatten(document['/**']['ros__parameters'])


def test_every_parameter_has_its_one_default_in_config_flma_yaml():
    packaged = _packaged()
    known = layer.known_parameters()
    assert set(packaged) == set(known), (set(packaged) ^ set(known))
    # no default is written in code: the dataclass fields have none
    for node in NODES.values():
        stack = [node]
        while stack:
            cls = stack.pop()
            for item in dataclasses.fields(cls):
                assert item.default is dataclasses.MISSING, f'{cls.__name__}.{item.name}'
                assert item.default_factory is dataclasses.MISSING
                if 'group' in item.metadata:
                    stack.append(item.metadata['group'])
    # and what the layer builds is the file's values, converted to their kinds
    for name in NODES:
        for key, value in node_defaults(name).flat().items():
            expected = packaged[key]
            if isinstance(value, tuple):
                assert list(value) == list(expected or []), key
            else:
                assert value == expected and type(value) is type(expected), key


def test_every_parameter_is_described():
    for name, spec in layer.known_parameters().items():
        assert len(spec.description) > 10, name
        assert spec.kind in layer.KINDS


@pytest.mark.parametrize('name, hint', [
    ('controller.esp', "'controller.eps'"),
    ('eps', "'controller.eps'"),
    ('arm.mass', "'arm.masses'"),
    ('duraton', "'duration'"),
])
def test_unknown_names_are_refused_with_the_nearest(name, hint):
    with pytest.raises(SettingsError, match=f"unknown parameter '{name}' \\(did you mean {hint}"):
        layer.check_names('controller', [name])


def test_other_nodes_and_ros_parameters_pass():
    layer.check_names('plant', ['controller.eps', 'bag_path', 'use_sim_time',
                                'qos_overrides./joint_states.publisher.depth'])


@pytest.mark.parametrize('changes, message', [
    ({'controller.eps': 'abc'}, "controller.eps must be a number, got 'abc'"),
    ({'controller.eps': math.inf}, 'controller.eps must be finite'),
    ({'controller.alpha': [1.0, 'x']}, r"controller.alpha\[1\] must be a number, got 'x'"),
    ({'joint_names': 'abcd'}, "joint_names must be a list of strings, got 'abcd'"),
    ({'joint_names': ['a', 'b', 'a']}, 'joint_names must not repeat entries: a'),
    ({'delay': -1}, 'delay must be >= 0, got -1'),
    ({'delay': 1.5}, 'delay must be a whole number, got 1.5'),
    ({'watchdog_action': 'panic'}, 'watchdog_action must be one of stop, safe_torque'),
    ({'safe_torque': 'abc'}, "safe_torque must be a list of numbers, got 'abc'"),
    ({'controller.fuzzy.gravity_compensation': 1}, 'must be true or false, got 1'),
])
def test_bad_values_are_named(changes, message):
    with pytest.raises(SettingsError, match=message):
        node_defaults('controller').with_values(changes)


def test_kinds_are_converted_where_the_meaning_is_plain():
    settings = node_defaults('controller').with_values(
        {'controller.eps': 1, 'controller.alpha': 60, 'safe_torque': [1, 2, 3, 4]})
    assert settings.controller.eps == 1.0 and isinstance(settings.controller.eps, float)
    assert settings.controller.alpha == (60.0,)
    assert settings.commanding.safe_torque == (1.0, 2.0, 3.0, 4.0)


def test_a_parameter_file_overrides_the_defaults(tmp_path: Path):
    mine = tmp_path / 'mine.yaml'
    mine.write_text('/**:\n  ros__parameters:\n    controller:\n      eps: 1.0\n'
                    'controller:\n  ros__parameters:\n    delay: 1\n')
    settings = node_settings('controller', mine)
    assert settings.controller.eps == 1.0 and settings.commanding.delay == 1
    assert node_settings('plant', mine).plant == node_defaults('plant').plant


def test_help_lists_the_parameters_with_defaults_and_units(in_process):
    code, out, err = in_process.run_raw('plant', '--help')
    assert code == 0, err
    assert 'rate (float, default 1000.0) [Hz] read-only' in out
    assert 'initial_position (floats, default [1.0]) [rad] read-only' in out
    assert 'controller.eps' not in out         # the plant does not use it
    code, out, err = in_process.run_raw('bringup', '--help')
    assert code == 0, err
    assert 'controller.eps (float, default 0.01)' in out and 'bag_path' in out


def test_a_typo_at_start_up_exits_2_with_the_suggestion(in_process):
    code, _, err = in_process.run('controller', 'controller.esp:=0.1')
    assert code == 2
    assert err.strip() == ("controller: unknown parameter 'controller.esp' "
                           "(did you mean 'controller.eps'?)")


def test_another_nodes_parameter_is_accepted_and_not_declared(processes, peer):
    controller = processes.start('controller', 'bag_path:=/tmp/not_mine', 'mode:=lockstep')
    listed = peer.call(ListParameters, '/controller/list_parameters',
                       ListParameters.Request(), timeout=30).result.names
    assert 'controller.eps' in listed and 'effort_limit' in listed
    assert 'bag_path' not in listed and 'mode' not in listed          # not declared here
    code, _, err = processes.stop(controller)
    assert code == 0, err


def test_descriptors_carry_units_ranges_and_read_only(processes, peer):
    controller = processes.start('controller')
    names = ['controller.eps', 'rate', 'delay', 'controller.alpha', 'controller.method',
             'diagnostics_period']
    described = peer.call(DescribeParameters, '/controller/describe_parameters',
                          DescribeParameters.Request(names=names), timeout=30).descriptors
    d = dict(zip(names, described))
    assert d['controller.eps'].type == ParameterType.PARAMETER_DOUBLE
    assert d['controller.eps'].floating_point_range[0].from_value == 0.0
    assert 'eq. (161)' in d['controller.eps'].description
    assert d['controller.eps'].additional_constraints == '> 0'
    assert d['controller.eps'].read_only is False
    assert d['rate'].read_only is True and d['rate'].description.endswith('[Hz]')
    assert d['delay'].type == ParameterType.PARAMETER_INTEGER
    assert d['delay'].integer_range[0].from_value == 0
    assert d['controller.alpha'].type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert d['controller.method'].additional_constraints.startswith(
        'one of feedback_linearization')
    assert d['diagnostics_period'].read_only is True
    # a read-only parameter is refused at run time, as such
    result = peer.call(SetParameters, '/controller/set_parameters', SetParameters.Request(
        parameters=[Parameter('rate', value=500.0).to_parameter_msg()])).results[0]
    assert not result.successful and 'read-only' in result.reason
    processes.stop(controller)


def _radius(eps, alpha=50.0, k_gain=20000.0):
    """
    Theorem 1's radius by hand (eqs. 213-220, 255, 262) for sin t on x2' and x4'.

    There phi_eta = 0 (eta depends on positions only), so H11 = 16 alpha_x = 2;
    phi_xi is eps for outputs 1 and 2; P = gamma = 1 / (2 alpha). When the
    conditions fail the monitor judges by the paper's printed T = 2, T2 = 1.
    """
    gamma = 1.0 / (2.0 * alpha)
    k = k_gain * math.sqrt(eps)
    t1 = 5.0 / 22.0 * 2.0                            # (m + 1) / 22 * (sqrt(2))^2
    h11 = 2.0
    h22 = 1.0 / (eps * gamma) - 2 * (121.0 / 22.0) * k * eps ** 2 * gamma ** 2 \
        / (0.5 * eps ** 2 * gamma)
    h12 = -2.0 / math.sqrt(2.0 * k * gamma)
    alpha_s = (h11 + h22 - math.sqrt((h11 - h22) ** 2 + 4.0 * h12 ** 2)) / 4.0
    t, t2 = 2.0 * alpha_s, min(1.0, 0.5 * k * gamma)
    holds = h11 > 0 and h11 * h22 > h12 ** 2 and t * t2 > 1.0
    return (math.sqrt(t1 / (t * t2)) if holds else math.sqrt(t1 / 2.0)), holds


def test_a_run_time_eps_change_reaches_the_monitor_and_the_bag(processes, peer, tmp_path):
    bag = tmp_path / 'bag'
    disturbance = ('disturbance.type:=paper', 'disturbance.channels:=[1,3]')
    controller = processes.start('controller', *disturbance)
    # no plant runs, so no simulation time: log the arrival time
    monitor = processes.start('monitor', f'bag_path:={bag}', 'bag_time:=receive')
    peer.listen('/diagnostics', DiagnosticArray)
    peer.listen('/flma/controller_settings', String, LATCHED_QOS)

    def monitor_says(key, value):
        return lambda: peer.status('flma_ros/monitor')[1].get(key) == value

    def the_peer_has_the_latched_settings():
        return bool(peer.received['/flma/controller_settings'])

    # the peer's own match with the controller can come after the monitor's: a
    # change before it would leave the peer only the newest latched message
    peer.spin(30, lambda: monitor_says('eps', '0.01')() and the_peer_has_the_latched_settings())
    _, values = peer.status('flma_ros/monitor')
    radius, holds = _radius(0.01)
    assert holds and values['theorem_conditions_met'] == 'True'
    assert float(values['radius']) == pytest.approx(radius, rel=1e-12)
    bad = peer.call(SetParameters, '/controller/set_parameters', SetParameters.Request(
        parameters=[Parameter('controller.eps', value=0.0).to_parameter_msg()])).results[0]
    assert not bad.successful and bad.reason == 'controller.eps must be > 0, got 0'
    good = peer.call(SetParameters, '/controller/set_parameters', SetParameters.Request(
        parameters=[Parameter('controller.eps', value=1.0).to_parameter_msg()])).results[0]
    assert good.successful, good.reason
    peer.spin(10, monitor_says('eps', '1.0'))
    _, values = peer.status('flma_ros/monitor')
    new_radius, holds = _radius(1.0)
    assert not holds and values['theorem_conditions_met'] == 'False'
    assert float(values['radius']) == pytest.approx(new_radius, rel=1e-12) != radius
    assert [json.loads(m.data)['eps'] for m in peer.received['/flma/controller_settings']] \
        == [0.01, 1.0]
    code, _, err = processes.stop(monitor)
    assert code == 0, err
    processes.stop(controller)
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        recorded = [(t, json.loads(reader.deserialize(raw, c.msgtype).data)['eps'])
                    for c, t, raw in reader.messages()
                    if c.topic == '/flma/controller_settings']
    assert [eps for _, eps in recorded] == [0.01, 1.0] and recorded[0][0] < recorded[1][0]
    custom = yaml.safe_load((bag / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']
    meta = json.loads(custom['flma_ros'])
    assert meta['eps'] == 1.0 and meta['settings_versions'] == 2
    assert meta['radius'] == pytest.approx(new_radius, rel=1e-12)


def test_the_docs_parameter_table_is_the_settings_layer():
    page = (Path(__file__).resolve().parent.parent / 'docs' / 'parameters.md').read_text()
    start = page.index(layer.TABLE_BEGIN) + len(layer.TABLE_BEGIN)
    assert page[start:page.index(layer.TABLE_END)].strip() == layer.parameter_table()
    assert page.count('| `') >= len(layer.known_parameters())


def test_a_run_time_typo_is_answered_with_the_nearest_name(peer):
    """``ros2 param set /controller controller.esp 0.05``: the start-up check's answer."""
    from flma_ros.ros.nodes.controller import ControllerNode
    node = ControllerNode(context=peer.context)
    peer.executor.add_node(node)
    try:
        # in-process, as a node's code would
        result = node.set_parameters([Parameter('controller.esp', value=0.05)])[0]
        assert not result.successful
        assert result.reason == ("unknown parameter 'controller.esp' "
                                 "(did you mean 'controller.eps'?)")
        assert not node.has_parameter('controller.esp')
        # over the parameter service, as ros2 param set does
        answer = peer.call(SetParameters, '/controller/set_parameters', SetParameters.Request(
            parameters=[Parameter('controller.esp', value=0.05).to_parameter_msg(),
                        Parameter('bag_path', value='/tmp/x').to_parameter_msg()]),
            timeout=30).results
        assert [r.successful for r in answer] == [False, False]
        assert answer[0].reason == ("unknown parameter 'controller.esp' "
                                    "(did you mean 'controller.eps'?)")
        assert answer[1].reason == "parameter 'bag_path' is the monitor's, not the controller's"
        assert not node.has_parameter('bag_path')
        # the right name still goes through
        good = node.set_parameters([Parameter('controller.eps', value=0.05)])[0]
        assert good.successful, good.reason
        assert node.settings.controller.eps == 0.05
    finally:
        peer.executor.remove_node(node)
        node.destroy_node()
