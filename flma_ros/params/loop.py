"""The loop's rate and limits, how the OS runs a loop node, and how often nodes report."""

from dataclasses import dataclass
import os

from flma_ros.params.checks import distinct
from flma_ros.params.spec import Group, param, SettingsError


@dataclass(frozen=True)
class LoopSettings(Group):
    """The control loop's rate and limits, shared by the plant and the controller."""

    rate: float = param('float', 'control and integration rate; the control period is 1 / rate',
                        'Hz', minimum=0.0, exclusive_minimum=True, read_only=True)
    effort_limit: tuple = param('floats', 'torques are clipped to +-limit, per joint (one value: '
                                "every joint; 0: the URDF's <limit effort> for that joint): by "
                                'the controller before it publishes, by the plant before it '
                                'applies', 'N m', minimum=0.0)
    unlimited_effort: bool = param('bool', 'a controlled joint with neither an effort_limit '
                                   'nor a URDF <limit effort> (absent or 0) runs without a '
                                   'torque limit; false: such a joint is refused at start',
                                   read_only=True)
    max_speed: float = param('float', 'a joint speed beyond this is not physical: the '
                             'controller refuses such a state, the plant stops as diverged',
                             'rad/s', minimum=0.0, exclusive_minimum=True)
    max_position: float = param('float', 'a joint position beyond +-this is not physical '
                                '(rad, or m for a prismatic joint): the controller refuses '
                                'such a state, the plant stops as diverged', minimum=0.0,
                                exclusive_minimum=True)


def _cpus(name: str, value: tuple) -> tuple:
    distinct(name, value)
    count = os.cpu_count() or 1
    unknown = [cpu for cpu in value if cpu >= count]
    if unknown:
        raise SettingsError(f'{name}: CPU {unknown[0]} does not exist on this machine '
                            f'(CPUs 0..{count - 1})')
    return value


@dataclass(frozen=True)
class SchedulingSettings(Group):
    """How the operating system runs a loop node (ros2_control's controller_manager: FIFO 50)."""

    realtime_priority: int = param('int', 'SCHED_FIFO priority of every thread of the node (0: '
                                   'the default scheduler)', minimum=0, maximum=99,
                                   read_only=True)
    cpu_affinity: tuple = param('ints', 'CPUs the node may run on (empty: any)', minimum=0,
                                read_only=True, check=_cpus, constraint="this machine's CPUs")


@dataclass(frozen=True)
class StatusSettings(Group):
    """How often every node reports on /diagnostics."""

    diagnostics_period: float = param('float', 'period of /diagnostics (and of the '
                                      "controller's watchdog)", 's', minimum=0.0,
                                      exclusive_minimum=True, read_only=True)
