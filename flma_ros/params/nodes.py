"""
The plant's and the monitor's own groups, and every node's whole settings.

``NODES`` says which names each node declares; ``check_names`` refuses a
name no node has, with the nearest known one.
"""

from dataclasses import dataclass
from typing import Dict

from flma_ros.params.arm import ArmSettings, DisturbanceSettings, MujocoSettings, RobotSettings
from flma_ros.params.control import (CommandingSettings, ControllerSettings, LifecycleSettings,
                                     TrajectorySettings)
from flma_ros.params.loop import LoopSettings, SchedulingSettings, StatusSettings
from flma_ros.params.spec import Group, group, param, SettingsError, Spec, suggestion

#: parameters that rclpy declares itself on every node
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')
ROS_PARAMETER_PREFIXES = ('qos_overrides.',)


@dataclass(frozen=True)
class PlantSettings(Group):
    """The simulated arm: how it runs and what it tolerates."""

    mode: str = param('str', 'realtime: a wall-clock timer at rate; lockstep: publish state k, '
                      'wait for its command, integrate (deterministic; it also waits for a '
                      'monitor more than 500 states behind)',
                      choices=('realtime', 'lockstep'), read_only=True)
    duration: float = param('float', 'stop after this much simulation time (0: run until '
                            'stopped)', 's', minimum=0.0)
    initial_position: tuple = param('floats', 'theta(0) per joint (eq. 160)', 'rad',
                                    read_only=True)
    initial_velocity: tuple = param('floats', 'theta_dot(0) per joint (eq. 160)', 'rad/s',
                                    read_only=True)
    substeps: int = param('int', 'integration steps per control period', minimum=1)
    uncertainty: float = param('float', "theta_un: the plant's masses and inertias are "
                               "(1 + uncertainty) times the controller's", minimum=-1.0,
                               exclusive_minimum=True)
    wait_for_subscribers: int = param('int', 'start once /joint_states has this many readers '
                                      'and a command publisher exists', minimum=0,
                                      read_only=True)
    start_delay: float = param('float', 'then wait this long before state 0', 's',
                               minimum=0.0, read_only=True)
    engine: str = param('str', "model: integrate the controller's own kind of model (the "
                        "FLMA's closed form, or Pinocchio for a URDF); mujoco: the MuJoCo "
                        'physics engine on the same URDF (for the packaged FLMA, '
                        'urdf/flma.urdf: arm.* keep their defaults)', choices=('model', 'mujoco'),
                        read_only=True)
    command_deadline: float = param('float', 'realtime: period k is integrated with the command '
                                    'answering state k when it arrives this long after the '
                                    "state's publication, else with the newest earlier one (a "
                                    'missed deadline); 0: always the newest earlier one (one '
                                    'period late)', 's', minimum=0.0,
                                    constraint='at most the period')
    command_timeout: float = param('float', 'no valid command for this long: timeout_action '
                                   '(realtime), or ERROR and the state sent again (lockstep); '
                                   '0: never', 's', minimum=0.0)
    timeout_action: str = param('str', 'realtime, without commands: brake: the joints stop and '
                                "hold their position (as a robot's brakes do); hold: keep the "
                                "last torque (as ros2_control's forward controllers do: a joint "
                                'without a restoring force then accelerates); zero: no torque '
                                '(the arm falls)', choices=('brake', 'hold', 'zero'))


@dataclass(frozen=True)
class MonitorSettings(Group):
    """The monitor: what it records and how it judges the errors."""

    bag_path: str = param('str', 'bag folder ({utc} is replaced by the start time, '
                          '20261217T233046Z); an existing path is never overwritten (_1, _2, '
                          '... is appended); empty: record nothing (the monitor still judges '
                          'and publishes)', read_only=True)
    storage: str = param('str', 'bag storage', choices=('mcap', 'sqlite3'), read_only=True)
    stale_timeout: float = param('float', 'no joint state for this long: ERROR on /diagnostics',
                                 's', minimum=0.0, exclusive_minimum=True)
    nice: int = param('int', 'the monitor lowers its scheduling priority by this much, so that '
                      'the plant and the controller get the CPU first', minimum=0, maximum=19,
                      read_only=True)
    attractor_tolerance: float = param('float', 'inside the attractor means ||[e; eta]|| <= '
                                       'max(radius, attractor_tolerance)', 'rad', minimum=0.0)
    bag_time: str = param('str', "the bag's log time: stamp (the messages' simulation time, "
                          'so that playback and plots line up) or receive (arrival time)',
                          choices=('stamp', 'receive'), read_only=True)
    record_clock: bool = param('bool', 'record /clock too (the plant publishes it while '
                               'someone listens)', read_only=True)


@dataclass(frozen=True)
class PlantNodeSettings(Group):
    """Every parameter of the ``plant`` node."""

    robot: RobotSettings = group(RobotSettings)
    loop: LoopSettings = group(LoopSettings)
    arm: ArmSettings = group(ArmSettings)
    disturbance: DisturbanceSettings = group(DisturbanceSettings)
    plant: PlantSettings = group(PlantSettings)
    mujoco: MujocoSettings = group(MujocoSettings)
    scheduling: SchedulingSettings = group(SchedulingSettings)
    status: StatusSettings = group(StatusSettings)


@dataclass(frozen=True)
class ControllerNodeSettings(Group):
    """Every parameter of the ``controller`` node."""

    robot: RobotSettings = group(RobotSettings)
    loop: LoopSettings = group(LoopSettings)
    arm: ArmSettings = group(ArmSettings)
    disturbance: DisturbanceSettings = group(DisturbanceSettings)
    controller: ControllerSettings = group(ControllerSettings)
    commanding: CommandingSettings = group(CommandingSettings)
    trajectory: TrajectorySettings = group(TrajectorySettings)
    lifecycle: LifecycleSettings = group(LifecycleSettings)
    scheduling: SchedulingSettings = group(SchedulingSettings)
    status: StatusSettings = group(StatusSettings)


@dataclass(frozen=True)
class MonitorNodeSettings(Group):
    """Every parameter of the ``monitor`` node."""

    robot: RobotSettings = group(RobotSettings)
    monitor: MonitorSettings = group(MonitorSettings)
    status: StatusSettings = group(StatusSettings)


@dataclass(frozen=True)
class ControlNodeSettings(Group):
    """Every parameter of ``control_node``: the plant's and the controller's, in one cycle."""

    robot: RobotSettings = group(RobotSettings)
    loop: LoopSettings = group(LoopSettings)
    arm: ArmSettings = group(ArmSettings)
    disturbance: DisturbanceSettings = group(DisturbanceSettings)
    plant: PlantSettings = group(PlantSettings)
    mujoco: MujocoSettings = group(MujocoSettings)
    controller: ControllerSettings = group(ControllerSettings)
    commanding: CommandingSettings = group(CommandingSettings)
    scheduling: SchedulingSettings = group(SchedulingSettings)
    status: StatusSettings = group(StatusSettings)


#: node name -> the settings of that node
NODES = {'plant': PlantNodeSettings, 'controller': ControllerNodeSettings,
         'monitor': MonitorNodeSettings, 'control_node': ControlNodeSettings}


def known_parameters() -> Dict[str, Spec]:
    """Return every parameter of every node of the package."""
    out = {}
    for node in NODES.values():
        out.update(node.specs())
    return out


def is_ros_parameter(name: str) -> bool:
    """Return whether rclpy itself declares ``name`` on every node."""
    return name in ROS_PARAMETERS or name.startswith(ROS_PARAMETER_PREFIXES)


def unknown_parameter(node: str, name: str) -> str:
    """
    Return why ``node`` has no parameter ``name``, with the nearest known name.

    ``unknown parameter 'controller.esp' (did you mean 'controller.eps'?)``, or
    ``parameter 'bag_path' is the monitor's, not the controller's`` for a name
    that only other nodes of the package have.
    """
    owners = [other for other, settings in NODES.items()
              if other != node and name in settings.specs()]
    if owners:
        return f"parameter {name!r} is the {' and the '.join(owners)}'s, not the {node}'s"
    hint = suggestion(name, NODES[node].specs()) or suggestion(name, known_parameters())
    return f'unknown parameter {name!r}{hint}'


def check_names(node: str, names) -> None:
    """
    Refuse a parameter no node of the package has; accept other nodes' silently.

    Raises
    ------
    SettingsError
        ``unknown parameter 'controller.esp' (did you mean 'controller.eps'?)``.

    """
    known = known_parameters()
    for name in names:
        if name in known or is_ros_parameter(name):
            continue
        raise SettingsError(unknown_parameter(node, name))
