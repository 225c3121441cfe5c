"""
The simulated arm a run starts from, built from its settings: the engine and the run's constants.

One place builds it for every runner: the plant node, ``control_node`` and
the offline tools. ``plant_setup`` takes any settings with the groups
``robot``, ``loop``, ``arm``, ``disturbance``, ``plant`` and ``mujoco``
(the plant's, or ``control_node``'s).
"""

from typing import NamedTuple, Optional

from flma_ros.arm import arm_description, arm_model, packaged_flma
from flma_ros.arm.limits import check_positions
from flma_ros.params import ArmSettings
from flma_ros.params.checks import per_joint
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.engine import loop_effort_limits, PlantEngine
from flma_ros.sim.model_engine import model_engine
from flma_ros.sim.mujoco_engine import MujocoEngine
import numpy as np


class PlantSetup(NamedTuple):
    """What a simulated run integrates, built from its settings."""

    joint_names: tuple
    locked_joint_names: tuple               # published at their (fixed) positions
    locked_positions: np.ndarray
    period: float                           # [s]
    n_steps: Optional[int]                  # None: run until stopped
    engine: PlantEngine
    initial_position: np.ndarray
    initial_velocity: np.ndarray
    warning: str = ''                       # one line the node logs as a WARN at start


def unsimulated_dynamics(description) -> str:
    """
    Return a one-line warning when engine ``model`` leaves out a URDF's ``<dynamics>``, or ''.

    The model engine integrates the rigid-body model only (docs/arms.md: a smoothed
    Coulomb term, and the damping of a light joint, are stiff beyond RK4 at the loop's
    period), while the controller cancels the URDF's damping and friction by default.
    """
    terms = zip(description.joint_names, description.damping(), description.friction())
    stated = [name for name, b, f in terms if b or f]
    if not stated:
        return ''
    return (f"engine model does not simulate the URDF's <dynamics> damping and friction "
            f"({', '.join(stated)}); MuJoCo does. A controller that cancels them "
            '(controller.model_damping, controller.model_friction: on by default) leaves '
            'an offset here: set them false with engine model, or use engine mujoco')


def plant_setup(settings) -> PlantSetup:
    """
    Return the plant engine and the run's constants that ``settings`` describe.

    Raises
    ------
    ValueError
        One line naming what the settings cannot give (a URDF, a limit, an engine).

    """
    plant = settings.plant
    period = 1.0 / settings.loop.rate
    description = arm_description(settings.robot)
    n = description.n_joints
    caps = loop_effort_limits(description, settings.loop)
    disturbance = Disturbance.from_settings(settings.disturbance, n)
    if plant.engine == 'model':
        model = arm_model(settings.robot, settings.arm, description)
        if hasattr(model, 'frozen'):
            model = model.frozen()           # the plant's locked joints stay where they are
        engine = model_engine(model, plant.substeps, plant.uncertainty, disturbance, caps)
        warning = unsimulated_dynamics(description)
    else:
        flma = ArmSettings.default()
        if packaged_flma(settings.robot) and settings.arm.replace(gravity=flma.gravity) != flma:
            raise ValueError('engine mujoco simulates urdf/flma.urdf, not the arm.* '
                             'parameters: give the changed arm as a URDF (urdf_path)')
        mujoco = settings.mujoco
        engine = MujocoEngine(description, gravity=settings.arm.gravity, period=period,
                              substeps=plant.substeps, integrator=mujoco.integrator,
                              joint_limits=mujoco.joint_limits, damping=mujoco.damping or None,
                              friction=mujoco.friction or None, armature=mujoco.armature,
                              effort_limit=caps, uncertainty=plant.uncertainty,
                              disturbance=disturbance)
        warning = ''
    initial_position = per_joint('initial_position', plant.initial_position, n_joints=n)
    check_positions(description, initial_position, 'initial_position')
    return PlantSetup(
        description.joint_names, description.locked_joint_names,
        np.asarray(description.lock_positions(None), dtype=float), period,
        int(round(plant.duration / period)) if plant.duration > 0.0 else None, engine,
        initial_position, per_joint('initial_velocity', plant.initial_velocity, n_joints=n),
        warning)
