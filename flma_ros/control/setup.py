"""
The controller a run uses, built from its settings, and what it runs as plain data.

One place builds it for every runner: the controller node, ``control_node``
and the offline tools. ``controller_setup`` takes any settings with the
groups ``robot``, ``loop``, ``arm``, ``disturbance``, ``controller`` and
``commanding``. ``describe`` is what the controller publishes, latched, on
/flma/controller_settings: every setting, Theorem 1's rate, radius and
verdict for it, and ``max_delay_periods``, the largest delay the sampled law
tolerates (``Controller.delay_limit``; None: it has no such criterion),
beyond which the plant refuses a command as too old.
"""

from typing import NamedTuple, Optional

from flma_ros.arm import arm_description, arm_model
from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.arm.friction import JointFriction
from flma_ros.arm.limits import check_positions
from flma_ros.control.base import Controller
from flma_ros.control.factory import make_controller
from flma_ros.control.reference import make_reference
from flma_ros.params.checks import per_joint
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.engine import loop_effort_limits
from flma_ros.theory.theorem1 import attractor_radius, flma_theorem
import numpy as np


class ControllerSetup(NamedTuple):
    """What the controller runs, built from its settings."""

    joint_names: tuple
    locked_joint_names: tuple               # followed in the model from the joint states
    model: ArmDynamics
    controller: Controller
    reference: object
    effort_limit: Optional[np.ndarray]      # per joint, inf where unlimited; None: no limit
    safe_torque: Optional[np.ndarray]       # None: watchdog_action stop
    description: dict                       # published on /flma/controller_settings
    arm: object = None                      # the ArmDescription (its joint limits)


def describe(settings, controller: Controller, reference, joint_names) -> dict:
    """Return what the controller runs, with Theorem 1's verdict for it, as plain data."""
    law = settings.controller
    n = len(joint_names)
    disturbance = Disturbance.from_settings(settings.disturbance, n)
    alpha = per_joint('alpha', law.alpha, n_joints=n)
    out = {'eps': law.eps, 'alpha': alpha.tolist(),
           'k_gain': law.k_gain, 'discretization': law.discretization, 'target': law.target}
    out.update(controller.describe())
    out.update({'reference': reference.describe(), 'rate': settings.loop.rate,
                'max_delay_periods': controller.delay_limit(1.0 / settings.loop.rate),
                'joint_names': list(joint_names),
                'disturbance': None if disturbance is None else disturbance.describe(),
                'radius': None, 'radius_source': f'not applicable to method {law.method}',
                'theorem_rate': None, 'conditions_met': None, 'verdict': None,
                'settings': settings.as_dict()})
    if law.method == 'feedback_linearization':
        theorem = flma_theorem(law.eps, alpha, law.k_gain, disturbance, n_joints=n)
        radius, source = attractor_radius(law.eps, alpha, law.k_gain, disturbance, n_joints=n)
        out.update(radius=radius, radius_source=source, theorem_rate=theorem.rate,
                   conditions_met=theorem.conditions_met, verdict=theorem.verdict)
    return out


def controller_setup(settings) -> ControllerSetup:
    """
    Return the controller, reference and limits that ``settings`` describe.

    Raises
    ------
    ValueError
        One line naming what the settings cannot give (a gain the rate cannot sustain, ...).

    """
    description = arm_description(settings.robot)
    names, n = description.joint_names, description.n_joints
    law = settings.controller
    friction = JointFriction.from_description(description, law.model_damping,
                                              law.model_friction, law.friction_smoothing)
    model = arm_model(settings.robot, settings.arm, description, friction)
    period = 1.0 / settings.loop.rate
    commanding = settings.commanding
    caps = loop_effort_limits(description, settings.loop)
    controller = make_controller(law, model, period, commanding.delay, caps)
    reference = make_reference(law.reference, n)
    check_positions(description, reference.position_range(), 'controller.reference')
    safe = per_joint('safe_torque', commanding.safe_torque, n_joints=n) \
        if commanding.watchdog_action == 'safe_torque' else None
    return ControllerSetup(names, description.locked_joint_names, model, controller, reference,
                           caps if np.isfinite(caps).any() else None, safe,
                           describe(settings, controller, reference, names), description)
