"""Declare node parameters with their defaults from config/flma.yaml, and read them back."""

from array import array
from typing import Any, Callable, Dict, Sequence

from flma_ros.config import load_parameters, SHARED_NODE
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult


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


def snapshot(node, changes=()) -> Dict[str, Any]:
    """Return every parameter as plain data, with ``changes`` (rclpy Parameters) applied."""
    values = {name: _plain(p.value) for name, p in node.get_parameters_by_prefix('').items()}
    values.update({p.name: _plain(p.value) for p in changes})
    return values


def nested(values: Dict[str, Any], prefix: str) -> Dict[str, Any]:
    """Return the flat ``values`` under ``prefix.`` as a nested dict."""
    out: Dict[str, Any] = {}
    start = prefix + '.'
    for name, item in values.items():
        if not name.startswith(start):
            continue
        keys = name[len(start):].split('.')
        target = out
        for key in keys[:-1]:
            target = target.setdefault(key, {})
        target[keys[-1]] = item
    return out


def guard(node, build: Callable[[Dict[str, Any]], Any], apply: Callable[[Any], None],
          frozen: Sequence[str] = ()) -> None:
    """
    Validate parameter changes at run time by rebuilding the node's configuration.

    A change that ``build`` rejects (ValueError), or one to a ``frozen``
    parameter, is refused with the reason in the result; the node keeps
    running on its old values. An accepted change is applied.
    """
    def on_set(changes):
        for change in changes:
            if change.name in frozen:
                return SetParametersResult(successful=False,
                                           reason=f'{change.name} cannot change while the '
                                                  'node runs')
        try:
            config = build(snapshot(node, changes))
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        apply(config)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
