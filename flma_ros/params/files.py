"""
Parameter files, and a node's settings from them.

Where the packaged files are, reading ``--params-file`` YAML, and a node's
settings from the packaged defaults, files and overrides. The parameter file
is in ROS 2 ``--params-file`` form: ``node_name: ros__parameters:`` blocks,
with ``/**`` holding what every node shares. The packaged
``config/flma.yaml`` holds every default (the single place where the
paper's values are written).
"""

from functools import lru_cache
import os
from pathlib import Path
import sys
from typing import Any, Dict, Mapping, Optional, Union

from flma_ros.params.nodes import check_names, NODES
from flma_ros.params.spec import flatten, SettingsError
import yaml

PACKAGE = 'flma_ros'
CONFIG_NAME = 'flma.yaml'
SHARED_NODE = '/**'


def yaml_problem(exc) -> str:
    """Return a YAML error as one line: what is wrong and where."""
    problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
    mark = getattr(exc, 'problem_mark', None)
    return f'{problem} at line {mark.line + 1}, column {mark.column + 1}' if mark else problem


def share_directory() -> Path:
    """
    Return the package's share directory.

    Looks, in order, in the ament index (a colcon install), in
    ``sys.prefix/share/flma_ros`` (a pip install) and in the source tree.
    """
    if os.environ.get('AMENT_PREFIX_PATH'):
        try:
            from ament_index_python.packages import (PackageNotFoundError,
                                                     get_package_share_directory)
            try:
                return Path(get_package_share_directory(PACKAGE))
            except PackageNotFoundError:
                pass
        except ImportError:
            pass
    installed = Path(sys.prefix) / 'share' / PACKAGE
    if (installed / 'config' / CONFIG_NAME).is_file():
        return installed
    return Path(__file__).resolve().parents[2]


def default_config_path() -> Path:
    """Return the path of the packaged ``config/flma.yaml``."""
    return share_directory() / 'config' / CONFIG_NAME


PathLike = Union[str, Path]


def read_parameter_file(path: PathLike) -> Dict[str, Dict[str, Any]]:
    """
    Read a ``--params-file`` YAML file; return ``{node name: {dotted name: value}}``.

    Raises
    ------
    SettingsError
        If the file is missing, is not YAML, or is not in ``ros__parameters`` form.

    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise SettingsError(f'cannot read parameter file {path}: {err.strerror}') from err
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise SettingsError(f'parameter file {path} is not valid YAML: '
                            f'{yaml_problem(err)}') from err
    if not isinstance(document, dict):
        raise SettingsError(f'parameter file {path} must map node names to ros__parameters')
    nodes = {}
    for node, block in document.items():
        if not isinstance(block, dict) or not isinstance(block.get('ros__parameters'), dict):
            raise SettingsError(f'parameter file {path}: node {node!r} has no ros__parameters '
                                'mapping')
        nodes[str(node).lstrip('/') if node != SHARED_NODE else SHARED_NODE] = \
            flatten(block['ros__parameters'])
    return nodes


def _values_for(node: str, files) -> Dict[str, Any]:
    """Merge the shared and the node's own blocks of each file, later files winning."""
    values: Dict[str, Any] = {}
    for nodes in files:
        values.update(nodes.get(SHARED_NODE, {}))
        values.update(nodes.get(node, {}))
    return values


@lru_cache(maxsize=None)
def _packaged() -> Dict[str, Dict[str, Any]]:
    return read_parameter_file(default_config_path())


@lru_cache(maxsize=None)
def node_defaults(node: str):
    """Return the settings of ``node`` with the defaults of the packaged config/flma.yaml."""
    return node_settings(node)


def node_settings(node: str, *paths: PathLike, overrides: Optional[Mapping[str, Any]] = None):
    """
    Return the settings of ``node``: packaged defaults, then each file, then ``overrides``.

    A file or override may name parameters of other nodes of the package (they
    are ignored here); a name no node has is refused, with a suggestion.

    Raises
    ------
    SettingsError
        An unknown name, a bad value, or a file that cannot be read.

    """
    if node not in NODES:
        raise SettingsError(f'unknown node {node!r}; nodes: {", ".join(NODES)}')
    cls = NODES[node]
    defaults = _values_for(node, [_packaged()])
    files = [read_parameter_file(path) for path in paths]
    given = _values_for(node, files)
    for nodes in files:
        for block in nodes.values():
            check_names(node, block)
    if overrides:
        check_names(node, overrides)
        given.update(overrides)
    own = cls.specs()
    values = {name: value for name, value in defaults.items() if name in own}
    values.update({name: value for name, value in given.items() if name in own})
    return cls.from_flat(values)
