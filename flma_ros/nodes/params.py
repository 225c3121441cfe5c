"""Declare node parameters with their defaults from config/flma.yaml, and read them back."""

from array import array
from typing import Any, Dict

from flma_ros.config import load_parameters, SHARED_NODE
from rcl_interfaces.msg import ParameterDescriptor


def _flatten(mapping: Dict, prefix: str = '') -> Dict[str, Any]:
    flat = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def defaults(node_name: str) -> Dict[str, Any]:
    """Return the packaged defaults of one node: the shared block and its own, flattened."""
    nodes = load_parameters()
    values = _flatten(nodes.get(SHARED_NODE, {}))
    values.update(_flatten(nodes.get(node_name, {})))
    return values


def declare_defaults(node, node_name: str, extra: Dict[str, Any] = None):
    """
    Declare every default not already declared from an override.

    The node must be created with ``automatically_declare_parameters_from_overrides``
    so that --params-file and -p values (of any name) are declared first.
    """
    values = defaults(node_name)
    values.update(extra or {})
    for name, value in values.items():
        if not node.has_parameter(name):
            node.declare_parameter(name, value, ParameterDescriptor(dynamic_typing=True))


def _plain(value):
    if isinstance(value, array):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def value(node, name: str):
    """Return one parameter's value as plain Python data."""
    return _plain(node.get_parameter(name).value)


def group(node, prefix: str) -> Dict[str, Any]:
    """Return the parameters under ``prefix.`` as a nested dict."""
    out: Dict[str, Any] = {}
    for name, parameter in node.get_parameters_by_prefix(prefix).items():
        keys = name.split('.')
        target = out
        for key in keys[:-1]:
            target = target.setdefault(key, {})
        target[keys[-1]] = _plain(parameter.value)
    return out
