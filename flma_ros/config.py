"""
Locate and read flma_ros parameter files (``config/flma.yaml``).

The file is in ROS 2 ``--params-file`` form: ``node_name: ros__parameters:``
blocks, with ``/**`` holding what every node shares.
"""

import os
from pathlib import Path
import sys
from typing import Optional, Union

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
    return Path(__file__).resolve().parent.parent


def default_config_path() -> Path:
    """Return the path of the packaged ``config/flma.yaml``."""
    return share_directory() / 'config' / CONFIG_NAME


def load_parameters(path: Optional[Union[str, Path]] = None) -> dict:
    """
    Read a parameter file and return ``{node_name: parameters}``.

    Raises
    ------
    ValueError
        If the file is missing, is not YAML, or is not in ``ros__parameters`` form.

    """
    path = Path(path) if path is not None else default_config_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f'cannot read parameter file {path}: {exc.strerror}') from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'parameter file {path} is not valid YAML: {yaml_problem(exc)}') from None
    if not isinstance(document, dict):
        raise ValueError(f'parameter file {path} must map node names to ros__parameters')
    nodes = {}
    for node, block in document.items():
        if not isinstance(block, dict) or not isinstance(block.get('ros__parameters'), dict):
            raise ValueError(f'parameter file {path}: node {node!r} '
                             'has no ros__parameters mapping')
        nodes[str(node)] = block['ros__parameters']
    return nodes


def load_section(name: str, path: Optional[Union[str, Path]] = None,
                 node: str = SHARED_NODE) -> dict:
    """Return one nested parameter group (e.g. ``arm``) of one node's block."""
    nodes = load_parameters(path)
    section = nodes.get(node, {}).get(name)
    if not isinstance(section, dict):
        where = path if path is not None else default_config_path()
        raise ValueError(f'parameter file {where}: no {name!r} group under {node!r}')
    return section
