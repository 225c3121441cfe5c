"""
``bringup``: the plant, the controller and the monitor in one process on one executor.

Takes the same --ros-args as the three nodes (one parameter file serves all).
Ends when the plant's ``duration`` is over (or on Ctrl-C / SIGTERM), closes
the bag and prints a summary: final errors, time of entry into the
attractor, message counts and the bag's path. Exits with 1 when the plant
diverged (or, in lockstep, stalled without a command), as the plant does.
"""

import json

from flma_ros import metrics
from flma_ros.ros.nodes.controller import ControllerNode
from flma_ros.ros.nodes.monitor import MonitorNode
from flma_ros.ros.nodes.plant import PlantNode
from flma_ros.ros.runtime import run


def print_summary(nodes) -> None:
    """Print the plant's and the monitor's summary as one JSON object."""
    plant = next((n for n in nodes if isinstance(n, PlantNode)), None)
    monitor = next((n for n in nodes if isinstance(n, MonitorNode)), None)
    summary = {}
    if monitor is not None:
        monitor.recorder.close()
        summary.update(monitor.summary())
    if plant is not None:
        summary['plant'] = plant.statistics()
    if 'output_error_final' in summary:
        membership = 'no attractor (the theorem does not apply to this method)' \
            if summary['radius'] is None else metrics.membership_report(
                summary['radius'], summary['attractor_tolerance'],
                summary['attractor_entry_time'])
        print(f"t = {summary['t_final']:.3f} s: max |sigma - y| = "
              f"{summary['output_error_final']:.3g}, max |theta - y| = {summary['eta_final']:.3g};"
              f' attractor {membership}')
    if monitor is not None:
        print(f"bag: {summary['bag'] or 'none (bag_path empty: nothing recorded)'}", flush=True)
    print(json.dumps(summary, indent=2), flush=True)


def main(args=None) -> int:
    """Run the closed loop in one process; 1 when the plant diverged or stalled, as ``plant``."""
    nodes = []

    def summary(built):
        nodes.extend(built)
        print_summary(built)

    code = run('bringup', [lambda: PlantNode(readers=2), ControllerNode, MonitorNode], args,
               until=lambda built: built[0].finished, linger=0.5, after=summary,
               description=__doc__, nodes=['plant', 'controller', 'monitor'])
    if code == 0 and nodes and (nodes[0].diverged or nodes[0].stalled):
        return 1
    return code


if __name__ == '__main__':
    raise SystemExit(main())
