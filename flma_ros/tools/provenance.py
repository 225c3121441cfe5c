"""
Where results come from: the git commit of the code and whether it differed, the versions.

``reproduce`` (results.json) and ``sweep`` (its datasets) record the same provenance.
"""

from pathlib import Path
import subprocess
import sys
from typing import Optional, Tuple

#: the tree above flma_ros/ (a git checkout, or an installed package's site directory)
ROOT = Path(__file__).resolve().parents[2]


def git(*args) -> Optional[str]:
    """Return the output of ``git -C ROOT args``, or None where git or the checkout is absent."""
    try:
        done = subprocess.run(['git', '-C', str(ROOT), *args], capture_output=True, text=True,
                              timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_state() -> Tuple[Optional[str], Optional[bool]]:
    """Return (commit, whether flma_ros/ or config/ differ from it); None where unknown."""
    status = git('status', '--porcelain', '--', 'flma_ros', 'config')
    return git('rev-parse', 'HEAD'), None if status is None else bool(status)


def package_version() -> Optional[str]:
    """Return the installed flma_ros version, or None."""
    from importlib import metadata
    try:
        return metadata.version('flma_ros')
    except metadata.PackageNotFoundError:
        return None


def versions() -> dict:
    """Return the versions of Python and the numerical libraries."""
    import numpy
    import scipy
    return {'python': sys.version.split()[0], 'numpy': numpy.__version__,
            'scipy': scipy.__version__}
