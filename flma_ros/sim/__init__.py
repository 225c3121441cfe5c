"""
Plant engines: the simulated arm behind one small interface.

``reset(q, qd)``, then ``step(t, tau, period)`` once per control period
returns the new state and the torque actually applied (capped at the effort
limit). ``ModelEngine`` integrates a dynamics model (the FLMA closed form or
Pinocchio); ``MujocoEngine`` runs MuJoCo on the URDF.
"""

from flma_ros.sim.engine import effort_limits, EngineStep, PlantEngine
from flma_ros.sim.model_engine import model_engine, ModelEngine
from flma_ros.sim.mujoco_engine import INTEGRATORS as MUJOCO_INTEGRATORS, MujocoEngine

ENGINES = ('model', 'mujoco')

__all__ = ['EngineStep', 'PlantEngine', 'ModelEngine', 'MujocoEngine', 'model_engine',
           'effort_limits', 'ENGINES', 'MUJOCO_INTEGRATORS']
