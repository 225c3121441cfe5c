"""
Which arm, and its physics.

``robot_description`` / ``urdf_path`` / ``joint_names``, the FLMA's Section 2
parameters (``arm.*``), theta_noise (``disturbance.*``) and the MuJoCo engine
(``mujoco.*``).
"""

from dataclasses import dataclass
from typing import ClassVar

from flma_ros.params.checks import chain, distinct, not_empty
from flma_ros.params.spec import Group, param, SettingsError


@dataclass(frozen=True)
class RobotSettings(Group):
    """Which arm: the packaged FLMA, or any serial arm from its URDF."""

    robot_description: str = param(
        'str', "the arm's URDF as an XML string (what robot_state_publisher takes; any "
        'fixed-base tree of revolute, continuous and prismatic joints); empty: urdf_path',
        read_only=True)
    urdf_path: str = param(
        'str', 'URDF file of the arm when robot_description is empty; both empty: the '
        'packaged FLMA and its closed-form model', read_only=True)
    joint_names: tuple = param(
        'strs', 'controlled joints in command order; empty: every movable joint of the URDF in '
        'tree order (the FLMA: joint1..joint4)', read_only=True, check=distinct)


def _four(name: str, value: tuple) -> tuple:
    if len(value) != 4:
        raise SettingsError(f'{name} must have 4 entries (one per link of the FLMA), '
                            f'got {len(value)}')
    return value


@dataclass(frozen=True)
class ArmSettings(Group):
    """Physical parameters of the FLMA (Section 2) and gravity for any arm."""

    PREFIX: ClassVar[str] = 'arm.'

    link_lengths: tuple = param('floats', 'l_i, link lengths of the FLMA (l1: height of joint 2)',
                                'm', minimum=0.0, exclusive_minimum=True, check=_four,
                                constraint='4 entries')
    com_distances: tuple = param('floats', 'r_i, centre of mass of link i from its proximal '
                                 'joint (FLMA)', 'm', minimum=0.0, check=_four,
                                 constraint='4 entries')
    masses: tuple = param('floats', 'm_i, link masses (FLMA)', 'kg', minimum=0.0,
                          exclusive_minimum=True, check=_four, constraint='4 entries')
    inertias: tuple = param('floats', 'I_i, isotropic moment of inertia of link i about its '
                            'centre of mass (FLMA)', 'kg m^2', minimum=0.0,
                            exclusive_minimum=True, check=_four, constraint='4 entries')
    gravity: float = param('float', 'g, acceleration of gravity along -z (eq. 58)', 'm/s^2')

    def scaled(self, fraction: float) -> 'ArmSettings':
        """Return the parameters with masses and inertias multiplied by ``1 + fraction``."""
        factor = 1.0 + float(fraction)
        return self.replace(masses=tuple(m * factor for m in self.masses),
                            inertias=tuple(i * factor for i in self.inertias))


@dataclass(frozen=True)
class DisturbanceSettings(Group):
    """theta_noise of eqs. (111)-(112): what the plant applies and the theorem assumes."""

    PREFIX: ClassVar[str] = 'disturbance.'

    type: str = param(  # noqa: A003 - the parameter's name
        'str', 'none, or paper: amplitude sin(frequency t + phase) added to the state rates '
        'named by channels', choices=('none', 'paper'))
    amplitude: float = param('float', 'amplitude of theta_noise', 'rad/s')
    frequency: float = param('float', 'angular frequency of theta_noise', 'rad/s')
    phase: float = param('float', 'phase of theta_noise', 'rad')
    channels: tuple = param('ints', "indices of the disturbed rates in the paper's state "
                            "x = [th1, th1', th2, th2', ...] (eqs. 111-112: x1' and x3', "
                            'indices 0 and 2)', minimum=0, check=chain(not_empty, distinct),
                            constraint='distinct, not empty, below 2 n')


@dataclass(frozen=True)
class MujocoSettings(Group):
    """The MuJoCo plant engine: its integrator, and effects the controller's model lacks."""

    PREFIX: ClassVar[str] = 'mujoco.'

    integrator: str = param('str', 'RK4 (for comparisons with the model engine) or '
                            'implicitfast', choices=('RK4', 'implicitfast'), read_only=True)
    damping: tuple = param('floats', "joint damping per joint (empty: the URDF's <dynamics "
                           'damping>, 0 where it has none)', 'N m s/rad', minimum=0.0,
                           read_only=True)
    friction: tuple = param('floats', 'joint friction (MuJoCo frictionloss) per joint (empty: '
                            "the URDF's <dynamics friction>)", 'N m', minimum=0.0,
                            read_only=True)
    armature: tuple = param('floats', 'reflected rotor inertia per joint', 'kg m^2',
                            minimum=0.0, read_only=True)
    joint_limits: bool = param('bool', "enforce the URDF's position limits (MuJoCo limit "
                               'constraints)', read_only=True)
