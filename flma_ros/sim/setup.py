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
    initial_position = per_joint('initial_position', plant.initial_position, n_joints=n)
    check_positions(description, initial_position, 'initial_position')
    return PlantSetup(
        description.joint_names, description.locked_joint_names,
        np.asarray(description.lock_positions(None), dtype=float), period,
        int(round(plant.duration / period)) if plant.duration > 0.0 else None, engine,
        initial_position, per_joint('initial_velocity', plant.initial_velocity, n_joints=n))
