"""
The private rclpy members flma_ros uses, in one place, for the rclpy it was written for.

rclpy 7.1 (Jazzy) offers no public way to do two things the nodes need:

- read a node's **parameter overrides** (``--params-file`` entries and ``-p`` rules
  that rcl resolved for this node, with its name and namespace): the settings layer
  validates them all before anything is declared, and refuses a name no node of the
  package has; rclpy keeps them in ``Node._parameter_overrides``;
- refuse a **/clock message rclpy cannot take** (a negative time makes
  ``TimeSource.clock_callback`` raise inside the executor): the callback is
  ``Node._time_source.clock_callback``, subscribed as ``_clock_sub``.

``check()`` says, in one line, when the installed rclpy is not one these were
checked against (``TESTED``); ``test/test_compat.py`` fails when rclpy changes them.
"""

from importlib import metadata
from pathlib import Path
import re
from typing import Callable, Dict, Optional

#: rclpy major.minor versions whose private members below were checked (Jazzy)
TESTED = ('7.1',)


def rclpy_version() -> Optional[str]:
    """Return the installed rclpy's version (a pip or an apt install), or None."""
    for distribution in ('rclpy', 'ros-jazzy-rclpy'):
        try:
            return metadata.version(distribution)
        except metadata.PackageNotFoundError:
            continue
    try:                                          # an apt install: rclpy's package.xml
        import rclpy
        xml = Path(rclpy.__file__).resolve().parents[3] / 'share' / 'rclpy' / 'package.xml'
        found = re.search(r'<version>([^<]+)</version>', xml.read_text())
        return found.group(1) if found else None
    except (ImportError, OSError, IndexError):
        return None


def check() -> Optional[str]:
    """Return None for a tested rclpy, else one line saying which version this is."""
    version = rclpy_version()
    if version is not None and '.'.join(version.split('.')[:2]) in TESTED:
        return None
    return (f'rclpy {version or "(version unknown)"} is not one flma_ros was checked against '
            f'({", ".join(TESTED)}.x): see flma_ros/ros/compat.py')


def parameter_overrides(node) -> Dict[str, object]:
    """Return ``{name: value}`` of the parameter overrides rcl resolved for ``node``."""
    overrides = getattr(node, '_parameter_overrides', None)
    if not isinstance(overrides, dict):
        raise RuntimeError(check() or 'rclpy has no Node._parameter_overrides: see '
                           'flma_ros/ros/compat.py')
    return {name: parameter.value for name, parameter in overrides.items()}


def guard_clock(node, refuse: Callable[[object], bool]) -> bool:
    """
    Make ``node``'s time source skip /clock messages for which ``refuse(msg)`` is true.

    Return whether the guard is in place (False: this rclpy has no such time
    source, and a bad /clock then fails its callback, which the executor loop skips).
    """
    source = getattr(node, '_time_source', None)
    take = getattr(source, 'clock_callback', None)
    if take is None:
        return False

    def guarded(msg):
        if not refuse(msg):
            take(msg)

    source.clock_callback = guarded
    # use_sim_time given at start-up: the subscription exists already, with the old callback
    if getattr(source, '_clock_sub', None) is not None:
        node.destroy_subscription(source._clock_sub)
        source._clock_sub = None
        source._subscribe_to_clock_topic()
    return True
