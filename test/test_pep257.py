"""The ament pep257 linter passes on the package, its tests and benchmarks."""

from pathlib import Path

from ament_pep257.main import main
import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=[str(REPO / p) for p in ('flma_ros', 'test', 'bench', 'examples', 'launch')])
    assert rc == 0, 'Found code style errors / warnings'
