"""
The settings layer: every parameter of every flma_ros node, declared once.

Each group of settings is a frozen dataclass whose fields are parameter
specifications (``Spec``: kind, description, unit, bounds, choices,
read-only). The defaults are not written in code: they are read from the
packaged ``config/flma.yaml``, the single place where the paper's values
are written, and every field must have one there (tested). Values are
validated once, by the field's ``Spec``, whoever builds the settings: a
node from its ROS parameters, ``reproduce`` from a parameter file, a test
from a mapping.

Parameter names are the field paths joined by dots (``controller.eps``);
groups without a ``PREFIX`` (the plant's ``mode``) are named without one.

Modules: ``spec`` (Spec, Group), ``checks`` (argument and value checks),
``arm``, ``control``, ``loop``, ``nodes`` (the groups), ``files``
(parameter files, a node's settings), ``docs`` (--help, the parameter
reference).
"""

from flma_ros.params.arm import ArmSettings, DisturbanceSettings, MujocoSettings, RobotSettings
from flma_ros.params.checks import distinct, not_empty
from flma_ros.params.control import (CommandingSettings, ControllerSettings, FuzzySettings,
                                     LqrSettings, PdSettings, PredictionSettings,
                                     ReferenceSettings, SlidingModeSettings)
from flma_ros.params.docs import (format_value, help_text, main_help, parameter_table, TABLE_BEGIN,
                                  TABLE_END, write_table)
from flma_ros.params.files import (default_config_path, node_defaults, node_settings,
                                   read_parameter_file, share_directory, SHARED_NODE, yaml_problem)
from flma_ros.params.loop import LoopSettings, SchedulingSettings, StatusSettings
from flma_ros.params.nodes import (check_names, ControllerNodeSettings, ControlNodeSettings,
                                   is_ros_parameter,
                                   known_parameters, MonitorNodeSettings, MonitorSettings, NODES,
                                   PlantNodeSettings, PlantSettings, ROS_PARAMETERS,
                                   unknown_parameter)
from flma_ros.params.spec import (ARRAY_KINDS, flatten, Group, group, KINDS, param, SettingsError,
                                  Spec, suggestion)

__all__ = [
    'ArmSettings', 'DisturbanceSettings', 'MujocoSettings', 'RobotSettings', 'distinct',
    'not_empty', 'CommandingSettings', 'ControllerSettings', 'FuzzySettings', 'LqrSettings',
    'PdSettings', 'PredictionSettings', 'ReferenceSettings', 'SlidingModeSettings',
    'format_value', 'help_text',
    'main_help', 'parameter_table', 'TABLE_BEGIN', 'TABLE_END', 'write_table',
    'default_config_path', 'node_defaults', 'node_settings', 'read_parameter_file',
    'share_directory', 'SHARED_NODE', 'yaml_problem', 'LoopSettings', 'SchedulingSettings',
    'StatusSettings', 'check_names', 'ControllerNodeSettings', 'ControlNodeSettings',
    'is_ros_parameter',
    'known_parameters', 'MonitorNodeSettings', 'MonitorSettings', 'NODES',
    'PlantNodeSettings', 'PlantSettings', 'ROS_PARAMETERS', 'unknown_parameter',
    'ARRAY_KINDS', 'flatten', 'Group',
    'group', 'KINDS', 'param', 'SettingsError', 'Spec', 'suggestion',
]
