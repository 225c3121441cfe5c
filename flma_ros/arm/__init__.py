"""
The arm a node runs, from its settings: the URDF's description and the dynamics model.

Both ``robot_description`` and ``urdf_path`` empty mean the packaged FLMA,
whose model is the closed form (``ArmModel``: the default and fast path);
any URDF, the FLMA's included, gets Pinocchio (``PinocchioModel``).
"""

from typing import Optional

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.arm.flma import ArmModel
from flma_ros.arm.friction import JointFriction
from flma_ros.arm.urdf import ArmDescription
from flma_ros.params import ArmSettings, RobotSettings


def packaged_flma(robot: RobotSettings) -> bool:
    """Return whether the settings name no URDF: the packaged FLMA and its closed form."""
    return not robot.robot_description and not robot.urdf_path


def arm_description(robot: RobotSettings) -> ArmDescription:
    """Return the arm's description and controlled joints, or raise a one-line ValueError."""
    return ArmDescription.load(robot.robot_description, robot.urdf_path,
                               robot.joint_names or None)


def arm_model(robot: RobotSettings, arm: ArmSettings, description: ArmDescription,
              friction: Optional[JointFriction] = None) -> ArmDynamics:
    """
    Return the model of the arm: the FLMA's closed form, or Pinocchio.

    ``friction``: the joint friction the model adds (``JointFriction.from_description``
    gives the URDF's); none by default, as the plant's ``model`` engine integrates it.
    """
    if packaged_flma(robot):
        if description.joint_names != ArmModel.joint_names:
            raise ValueError(f"the FLMA's closed form controls {', '.join(ArmModel.joint_names)}"
                             f' in that order, got joint_names {list(description.joint_names)}')
        return ArmModel(arm, friction)
    from flma_ros.arm.urdf_model import PinocchioModel
    return PinocchioModel(description, arm.gravity, friction=friction)
