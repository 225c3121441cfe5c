"""
``mujoco``: the arm simulated by the MuJoCo physics engine from the same URDF.

The URDF is loaded as MuJoCo loads a URDF, with its compiler settings made
explicit (``fusestatic``: links fixed to each other become one body;
``discardvisual``; ``inertiafromgeom`` false: only ``<inertial>`` gives mass;
``balanceinertia`` false: an inertia that violates the triangle inequality
is an error, not silently changed). Before loading, locked joints (those not
controlled) become fixed joints at their lock positions, and every
``<visual>`` and ``<collision>`` is removed: MuJoCo gets the kinematic and
inertial tree only, loads no mesh, and simulates no contact.

Per period: the capped torque is written to ``qfrc_applied`` (a generalised
force on each controlled joint), then ``substeps`` calls of ``mj_step`` with
timestep = period / substeps, integrator RK4 or implicitfast. Effects the
controller's model lacks are zero unless given: joint damping, friction
(MuJoCo ``frictionloss``) and armature; damping and friction default to the
URDF's ``<dynamics damping friction>``. Position limits are MuJoCo limit
constraints when ``joint_limits`` is true.

A ``<mimic>`` joint whose leader is controlled stays a joint of its own,
held to q = multiplier q_leader + offset by the equality constraint MuJoCo's
importer makes of ``<mimic>`` (its coefficients set here from the URDF, its
time constant 2 timesteps, the stiffest MuJoCo advises, impedance 0.99-0.999);
it gets no torque and is not part of the state; its damping and friction are
the URDF's, or 0 when ``damping`` / ``friction`` are given (the leader's
values then stand for both, as in the model). A mimic of a locked joint is
fixed with it.

The disturbance of eqs. (111)-(112) adds theta_noise to state *rates*
(x1' = x2 + sin t: a velocity injection into the position rate; channels on
velocity states would be an acceleration). MuJoCo integrates
qpos' = qvel only, so the injection is applied by Strang splitting: half
the integral of the rate over the substep before ``mj_step``, half after.
The injected rate depends on time only, so each half is exact, and the
splitting is second-order accurate: over the Fig. 2 scenario with the
paper's disturbance the positions agree with the model engine's RK4 to
about 4e-7 rad at 1 kHz (test_engines.py), and the difference falls as h^2.
"""

import math

from flma_ros.arm.urdf import ArmDescription
from flma_ros.params.checks import per_joint
from flma_ros.sim.engine import EngineStep, PlantEngine
import numpy as np

INTEGRATORS = ('RK4', 'implicitfast')


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise ValueError('engine mujoco needs the mujoco package: pip install mujoco '
                         '(rosdep key python3-mujoco-pip)') from None
    return mujoco


class MujocoEngine(PlantEngine):
    """
    The arm of ``description`` on MuJoCo.

    Parameters
    ----------
    description : ArmDescription
        The arm; its locked joints are fixed at ``locked_positions``.
    gravity : float
        g [m/s^2] along -z.
    period : float
        Control period [s]; the timestep is period / substeps.
    substeps : int
        MuJoCo steps per period.
    integrator : {'RK4', 'implicitfast'}
    joint_limits : bool
        Enforce the URDF's position limits (MuJoCo limit constraints).
    damping, friction : float or sequence, optional
        Per joint [N m s/rad], [N m] (frictionloss); the URDF's
        ``<dynamics>`` (0 where absent) by default.
    armature : float or sequence
        Reflected rotor inertia per joint [kg m^2].
    effort_limit : float or sequence, optional
        Torque cap per joint (inf: none); none by default.
    uncertainty : float
        Every body's mass and inertia multiplied by 1 + uncertainty.
    disturbance : flma_ros.sim.disturbance.Disturbance, optional
        theta_noise added to the state rates (Strang splitting, see above).
    locked_positions : mapping or sequence, optional
        Positions of the joints that are not controlled; zero by default.

    """

    kind = 'mujoco'

    def __init__(self, description: ArmDescription, *, gravity: float, period: float,
                 substeps: int, integrator: str, joint_limits: bool, damping=None,
                 friction=None, armature=0.0, effort_limit=None, uncertainty: float = 0.0,
                 disturbance=None, locked_positions=None):
        mujoco = _mujoco()
        if not isinstance(description, ArmDescription):
            raise ValueError(f'description must be an ArmDescription, '
                             f'got {type(description).__name__}')
        super().__init__(description.n_joints, description.joint_names, effort_limit)
        if integrator not in INTEGRATORS:
            raise ValueError(f'unknown mujoco integrator {integrator!r}; use one of '
                             f'{", ".join(INTEGRATORS)}')
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f'substeps must be a whole number >= 1, got {substeps!r}')
        if not isinstance(joint_limits, bool):
            raise ValueError(f'joint_limits must be true or false, got {joint_limits!r}')
        period, gravity, uncertainty = float(period), float(gravity), float(uncertainty)
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f'period must be a positive number, got {period}')
        if not math.isfinite(gravity):
            raise ValueError(f'gravity must be finite, got {gravity}')
        if not (math.isfinite(uncertainty) and uncertainty > -1.0):
            raise ValueError(f'uncertainty must be a number > -1, got {uncertainty}')
        n = self.n_joints
        self.description = description
        self.integrator, self.substeps = integrator, int(substeps)
        self.joint_limits, self.uncertainty, self.gravity = joint_limits, uncertainty, gravity
        self.damping = per_joint('mujoco.damping', description.damping()
                                 if damping is None else damping, n_joints=n, minimum=0.0)
        self.friction = per_joint('mujoco.friction', description.friction()
                                  if friction is None else friction, n_joints=n, minimum=0.0)
        self.armature = per_joint('mujoco.armature', armature, n_joints=n, minimum=0.0)
        if disturbance is not None and disturbance.state_rate(0.0).shape != (2 * n,):
            raise ValueError(f'the disturbance acts on {disturbance.state_rate(0.0).size} '
                             f'states, the arm has {2 * n}')
        self.disturbance = disturbance
        self.locked_joint_names = description.locked_joint_names
        self.locked_positions = description.lock_positions(locked_positions)
        self._mujoco = mujoco
        self.model = self._compile(description.to_xml(self.locked_positions, geometry=False))
        m = self.model
        joint_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
                     for name in self.joint_names]
        self.mimic_joint_names = tuple(j for j in description.mimic_joint_names
                                       if description.joint(j).mimic in self.joint_names)
        if min(joint_ids) < 0 or m.nv != n + len(self.mimic_joint_names):
            raise ValueError(f'MuJoCo built {m.nv} degrees of freedom from '
                             f'{description.source}, expected the {n} controlled joints'
                             + (f' and {len(self.mimic_joint_names)} mimic joint(s)'
                                if self.mimic_joint_names else ''))
        self._qpos = np.array([m.jnt_qposadr[j] for j in joint_ids], dtype=int)
        self._dof = np.array([m.jnt_dofadr[j] for j in joint_ids], dtype=int)
        m.opt.gravity[:] = (0.0, 0.0, -gravity)
        m.opt.integrator = (mujoco.mjtIntegrator.mjINT_RK4 if integrator == 'RK4'
                            else mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        m.dof_damping[self._dof] = self.damping
        m.dof_frictionloss[self._dof] = self.friction
        for name, given in (('damping', damping), ('frictionloss', friction)):
            if given is not None:       # the leaders' values stand for their mimics too
                for j in self.mimic_joint_names:
                    getattr(m, f'dof_{name}')[m.jnt_dofadr[mujoco.mj_name2id(
                        m, mujoco.mjtObj.mjOBJ_JOINT, j)]] = 0.0
        m.dof_armature[self._dof] = self.armature
        if not joint_limits:
            m.jnt_limited[:] = 0
        if uncertainty:
            m.body_mass[:] *= 1.0 + uncertainty
            m.body_inertia[:] *= 1.0 + uncertainty
        self._mimic = self._mimic_joints()
        self.data = mujoco.MjData(m)
        mujoco.mj_setConst(m, self.data)     # derived constants after the edits above
        self._set_period(period)
        self.reset(np.zeros(n), np.zeros(n))

    def _compile(self, xml: str):
        mujoco = self._mujoco
        try:
            spec = mujoco.MjSpec.from_string(xml)
            compiler = spec.compiler
            compiler.fusestatic = True
            compiler.discardvisual = True
            compiler.balanceinertia = False
            compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
            compiler.autolimits = True
            compiler.degree = False
            return spec.compile()
        except ValueError as exc:
            raise ValueError(f'MuJoCo cannot load {self.description.source}: '
                             f'{" ".join(str(exc).split())}') from None

    def _mimic_joints(self) -> list:
        """Return (qpos, dof, leader qpos, leader dof, multiplier, offset) of each mimic joint."""
        mujoco, m = self._mujoco, self.model
        out = []
        for name in self.mimic_joint_names:
            info = self.description.joint(name)
            follower = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            leader = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, info.mimic)
            for i in range(m.neq):
                if m.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT and m.eq_obj1id[i] == follower:
                    m.eq_data[i, :5] = (info.mimic_offset, info.mimic_multiplier, 0.0, 0.0, 0.0)
                    break
            else:
                raise ValueError(f'MuJoCo made no equality constraint of the <mimic> of '
                                 f'joint {name!r}')
            out.append((m.jnt_qposadr[follower], m.jnt_dofadr[follower], m.jnt_qposadr[leader],
                        m.jnt_dofadr[leader], info.mimic_multiplier, info.mimic_offset))
        return out

    def _set_period(self, period: float):
        self.period = period
        self.model.opt.timestep = period / self.substeps
        for i in range(self.model.neq):        # the mimic constraints, as stiff as advised
            self.model.eq_solref[i] = (2.0 * self.model.opt.timestep, 1.0)
            self.model.eq_solimp[i, :3] = (0.99, 0.999, 0.001)

    def reset(self, q, qd) -> None:
        """Set the state (MuJoCo's data reset, then qpos, qvel)."""
        q, qd = self._vector('q', q), self._vector('qd', qd)
        self._mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qpos] = q
        self.data.qvel[self._dof] = qd
        for qpos, dof, leader_qpos, leader_dof, multiplier, offset in self._mimic:
            self.data.qpos[qpos] = multiplier * self.data.qpos[leader_qpos] + offset
            self.data.qvel[dof] = multiplier * self.data.qvel[leader_dof]
        self._mujoco.mj_forward(self.model, self.data)

    @property
    def state(self):
        """Return (q, qd), copies."""
        return self.data.qpos[self._qpos].copy(), self.data.qvel[self._dof].copy()

    def _inject(self, t0: float, t1: float):
        w = self.disturbance.integral(t0, t1)
        self.data.qpos[self._qpos] += w[0::2]
        self.data.qvel[self._dof] += w[1::2]

    def step(self, t: float, tau, period: float) -> EngineStep:
        """Apply the capped torque as qfrc_applied and advance ``substeps`` MuJoCo steps."""
        applied = self.applied_torque(tau)
        if period != self.period:
            self._set_period(float(period))
        m, d, mj_step = self.model, self.data, self._mujoco.mj_step
        d.qfrc_applied[self._dof] = applied
        d.time = t
        if self.disturbance is None:
            for _ in range(self.substeps):
                mj_step(m, d)
        else:
            h = m.opt.timestep
            for s in range(self.substeps):
                start = t + s * h
                self._inject(start, start + 0.5 * h)
                mj_step(m, d)
                self._inject(start + 0.5 * h, start + h)
        q, qd = self.state
        return EngineStep(q, qd, applied)

    def describe(self) -> dict:
        """Return the settings as plain data."""
        out = super().describe()
        out.update(substeps=self.substeps, integrator=self.integrator,
                   timestep=self.model.opt.timestep, gravity=self.gravity,
                   damping=self.damping.tolist(), friction=self.friction.tolist(),
                   armature=self.armature.tolist(), joint_limits=self.joint_limits,
                   uncertainty=self.uncertainty,
                   locked_joint_names=list(self.locked_joint_names),
                   locked_positions=self.locked_positions.tolist(),
                   mimic_joint_names=list(self.mimic_joint_names),
                   disturbance=None if self.disturbance is None else self.disturbance.describe(),
                   mujoco_version=self._mujoco.__version__)
        return out
