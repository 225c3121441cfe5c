"""Run ``analyze`` as ``python -m flma_ros.tools.analyze``."""

import sys

from flma_ros.tools.analyze.cli import main

sys.exit(main())
