"""
Where flma_ros's installed files are (``config/flma.yaml``, ``urdf/``), on any install route.

The parameter file is in ROS 2 ``--params-file`` form: ``node_name:
ros__parameters:`` blocks, with ``/**`` holding what every node shares;
``flma_ros.settings`` reads it.
"""

import os
from pathlib import Path
import sys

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
