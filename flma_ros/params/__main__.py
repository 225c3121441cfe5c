"""``python -m flma_ros.params FILE``: rewrite the generated parameter table of FILE."""

import sys

from flma_ros.params.docs import write_table

write_table(sys.argv[1] if len(sys.argv) > 1 else 'docs/parameters.md')
