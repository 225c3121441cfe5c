"""
``analyze``: metrics, figures and comparisons from recorded bags.

Reads any rosbag2 bag (mcap or sqlite3) with sensor_msgs/JointState states
(``--topic``, default /joint_states); /flma/reference and
/effort_controller/commands are used when present. One time base throughout:
seconds from the run's first state, from the message stamps. All metrics are
``flma_ros.metrics``, the same functions the monitor and ``reproduce`` use.

Modules, by what they own:

- ``compute``: the analysis of one run (``analyze_run``, ``Options``,
  ``Analysis`` with its ``Series``, ``JointMetrics`` and ``Attractor``), and
  the rounding of the JSON document (``Analysis.as_dict``);
- ``report``: the metrics table (``print_table``, ``attractor_line``) and the
  CSV time series (``write_csv``);
- ``plots``: the figures (``write_plots``);
- ``cli``: the command line (``main``) and the reading progress bar
  (``Progress``).

The names below are re-exported for Python callers, the tests and the
benchmarks.
"""

from flma_ros.tools.analyze.cli import main, Progress
from flma_ros.tools.analyze.compute import (Analysis, analyze_run, Attractor, choose_output,
                                            JointMetrics, Options, reference_for, Series)
from flma_ros.tools.analyze.plots import write_plots
from flma_ros.tools.analyze.report import attractor_line, print_table, write_csv

__all__ = ['Analysis', 'analyze_run', 'Attractor', 'attractor_line', 'choose_output',
           'JointMetrics', 'main', 'Options', 'print_table', 'Progress', 'reference_for',
           'Series', 'write_csv', 'write_plots']
