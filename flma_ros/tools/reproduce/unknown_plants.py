"""
Plants the controller does not know (issue 12): the MuJoCo FLMA and arm7.

The proposed controller's scenarios on the FLMA simulated by MuJoCo with damping,
friction, armature and a torque cap (and each of them alone), the saturation of its
torque requests, and arm7 tracking a sinusoid on MuJoCo and on the controller's own
model; the offset term (integral action on sigma - y, not in the paper) against the
unmodelled effects. Owns results.json's ``mujoco`` entry (``mujoco_block``).
"""

import math

from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.simulate import simulate
from flma_ros.tools.reproduce.jobs import Jobs, mujoco_batch
from flma_ros.tools.reproduce.scenarios import DURATION, scenario_metrics, SCENARIOS, Setup
import numpy as np

# -- a plant the controller does not know: MuJoCo (issue 12) -------------------------------------

#: The proposed controller's scenarios run on MuJoCo (eps = 0.01 and 1, with and without sin t).
MUJOCO_SCENARIOS = ('fig2', 'fig2_disturbed', 'fig3', 'fig3_disturbed')
#: Effects the controller's model lacks, on every joint of the MuJoCo FLMA (issue 12).
MUJOCO_EFFECTS = {'damping': 0.5, 'friction': 0.5, 'armature': 0.05}
#: Effort limit of the MuJoCo FLMA [N m] (issue 12); urdf/flma.urdf's own limits never act.
MUJOCO_EFFORT_LIMIT = 100.0
#: MuJoCo FLMA plants: name -> (label, effects, effort limit). ``effects_limit`` is the plant
#: of issue 12; ``plain`` must equal the model plant (the check); the other two take it apart.
MUJOCO_PLANTS = {
    'plain': ('MuJoCo, no extra effect, no limit', {}, None),
    'limit': ('MuJoCo, 100 N m limit only', {}, MUJOCO_EFFORT_LIMIT),
    'effects': ('MuJoCo, damping + friction + armature', MUJOCO_EFFECTS, None),
    'effects_limit': ('MuJoCo, effects + 100 N m limit', MUJOCO_EFFECTS, MUJOCO_EFFORT_LIMIT),
}
#: arm7 (urdf/arm7.urdf): the controlled joints; the two fingers are locked at these positions.
ARM7_JOINTS = tuple(f'joint{i}' for i in range(1, 8))
ARM7_FINGERS = {'finger_left_joint': 0.0, 'finger_right_joint': 0.0}
#: arm7's reference y_i = offset_i - amplitude_i cos(frequency_i t) (phase -pi/2: it starts at
#: rest, where the arm starts), inside every joint's position and velocity limits.
ARM7_REFERENCE = {'amplitude': (1.0, 0.15, 0.6, 0.6, 1.2, 0.8, 2.0),
                  'frequency': (0.5, 1.0, 0.8, 1.0, 1.2, 1.5, 1.0),
                  'offset': (0.0, 0.2, 0.5, -0.8, 0.0, 0.3, 0.0)}
ARM7_EPS = (0.01, 1.0)
#: arm7's plants: MuJoCo with the URDF's <dynamics> and <limit> (the plant node's defaults for
#: arm7), and the model engine on the controller's own Pinocchio model (no effect, no limit).
ARM7_PLANTS = ('mujoco', 'model')
#: The offset term's run: the MuJoCo FLMA with the effects (no cap, no disturbance: what the
#: unmodelled effects alone leave), the paper's law against the law with the integral on
#: sigma - y at this rate [1/s] (controller.integral.rate).
OFFSET_RATE = 5.0
OFFSET_EPS = (0.01, 1.0)


def _finite_or_none(values) -> list:
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=float)]


def _engine_integrator(engine) -> str:
    return (f'zero-order hold at {engine.period * 1e3:g} ms, MuJoCo {engine.integrator} with '
            f'{engine.substeps} step(s) per period')


def flma_mujoco_engine(setup: Setup, disturbed: bool, effects=None, effort_limit=None):
    """Return the MuJoCo FLMA (urdf/flma.urdf) with the given effects, limit and disturbance."""
    from flma_ros.arm.urdf import ArmDescription
    from flma_ros.sim import MujocoEngine
    effects = effects or {}
    return MujocoEngine(ArmDescription.load(), gravity=setup.model.params.gravity,
                        period=setup.period, substeps=setup.substeps, integrator='RK4',
                        joint_limits=False, damping=effects.get('damping', 0.0),
                        friction=effects.get('friction', 0.0),
                        armature=effects.get('armature', 0.0), effort_limit=effort_limit,
                        disturbance=Disturbance.paper() if disturbed else None)


def saturation(result, limit) -> dict:
    """Return the requested peak torque and how long the request exceeded the limit."""
    limit = np.broadcast_to(np.asarray(limit, dtype=float), result.tau.shape[-1:])
    over = np.any(np.abs(result.tau) > limit, axis=-1)
    return {'requested_torque_peak': float(np.max(np.abs(result.tau))),
            'requested_torque_peak_per_joint': np.max(np.abs(result.tau), axis=0).tolist(),
            'saturated_fraction': float(np.mean(over)),
            'last_saturated_s': float(result.t[over].max()) if over.any() else None}


def capped_result(result, limit):
    """Return ``result`` with the torque the engine applied (the request capped at ``limit``)."""
    from dataclasses import replace
    limit = np.asarray(limit, dtype=float)
    return replace(result, tau=np.clip(result.tau, -limit, limit))


def mujoco_plant_runs(setup: Setup, plant: str, names) -> dict:
    """Run the scenarios ``names`` on one MuJoCo FLMA plant as a batch of engines."""
    _, effects, limit = MUJOCO_PLANTS[plant]
    engines, laws = [], []
    for name in names:
        method, eps, disturbed = SCENARIOS[name]
        engines.append(flma_mujoco_engine(setup, disturbed, effects, limit))
        laws.append(setup.controller_for(method, eps))
    entry = {}
    results = mujoco_batch(setup, engines, laws, DURATION)
    for name, engine, result in zip(names, engines, results):
        _, eps, disturbed = SCENARIOS[name]
        capped = capped_result(result, engine.effort_limit)
        summary = scenario_metrics(capped, eps, disturbed, setup)
        summary.update(saturation(result, engine.effort_limit))
        summary['effort_limit'] = limit
        summary['integrator'] = _engine_integrator(engine)
        entry[name] = (capped, summary)
    return entry


def mujoco_jobs(setup: Setup, jobs, plants=None, names=MUJOCO_SCENARIOS):
    """Queue each MuJoCo plant's scenarios (one batch of engines per plant)."""
    for plant in plants or MUJOCO_PLANTS:
        jobs.add(('mujoco', plant), mujoco_plant_runs, setup, plant, tuple(names),
                 cost=4.0 * len(names))


def run_mujoco_flma(setup: Setup, plants=None, names=MUJOCO_SCENARIOS, executor=None):
    """
    Run the proposed controller's scenarios on the MuJoCo FLMA, sampled at the configured rate.

    The controller is the sampled one of the model plant's runs (exact gain); only the plant
    changes. Returns {plant: {scenario: (result, metrics)}}; each result's ``tau`` is the
    torque the engine applied, the metrics add the requested torque and its saturation.
    """
    jobs = Jobs(setup, DURATION)
    mujoco_jobs(setup, jobs, plants, names)
    runs = jobs.run(executor)
    return {plant: runs['mujoco', plant] for plant in plants or MUJOCO_PLANTS}


def arm7_setup(setup: Setup):
    """Return arm7's description, the controller's Pinocchio model and the reference."""
    from flma_ros.arm.urdf import ArmDescription
    from flma_ros.arm.urdf_model import PinocchioModel
    from flma_ros.control import SinusoidReference
    from flma_ros.params.files import share_directory
    description = ArmDescription.from_file(share_directory() / 'urdf' / 'arm7.urdf',
                                           list(ARM7_JOINTS))
    model = PinocchioModel(description, setup.model.params.gravity, ARM7_FINGERS)
    reference = SinusoidReference(ARM7_REFERENCE['amplitude'], ARM7_REFERENCE['frequency'],
                                  -math.pi / 2, ARM7_REFERENCE['offset'],
                                  n_joints=len(ARM7_JOINTS))
    return description, model, reference


def arm7_engine(setup: Setup, description, model, plant: str):
    """Return arm7's plant: MuJoCo with the URDF's effects and limits, or the model engine."""
    from flma_ros.sim import effort_limits, ModelEngine, MujocoEngine
    if plant == 'model':
        return ModelEngine(model.frozen(), setup.substeps)
    return MujocoEngine(description, gravity=setup.model.params.gravity, period=setup.period,
                        substeps=setup.substeps, integrator='RK4', joint_limits=True,
                        effort_limit=effort_limits(description.n_joints, None,
                                                   description.effort_limits()),
                        locked_positions=ARM7_FINGERS)


def tracking_metrics(result, engine, description, amplitude) -> dict:
    """Return per-joint tracking numbers of a run that tracks theta -> y."""
    eta = result.q - result.reference_position
    sigma_ref = result.reference_position + result.reference_velocity
    lower, upper = description.position_limits()
    margin = np.minimum(result.q - lower, upper - result.q).min(axis=0)
    capped = np.clip(result.tau, -engine.effort_limit, engine.effort_limit)
    eta_max = np.abs(eta).max(axis=0)
    return {
        'eta_max': eta_max.tolist(),
        'eta_max_relative': (eta_max / np.asarray(amplitude)).tolist(),
        'eta_rms': np.sqrt(np.mean(np.square(eta), axis=0)).tolist(),
        'eta_final': np.abs(eta[-1]).tolist(),
        'output_error_max': np.abs(result.q + result.qd - sigma_ref).max(axis=0).tolist(),
        'velocity_peak': np.abs(result.qd).max(axis=0).tolist(),
        'torque_peak': np.abs(capped).max(axis=0).tolist(),
        'effort_limit': _finite_or_none(engine.effort_limit),
        'position_margin_min': _finite_or_none(margin),
        **saturation(result, engine.effort_limit),
        'diverged': bool(result.diverged),
        'samples': int(result.t.size),
        'integrator': (_engine_integrator(engine) if engine.kind == 'mujoco' else
                       f'zero-order hold at {result.settings["period"] * 1e3:g} ms, RK4 with '
                       f'{engine.substeps} substep(s) per period'),
    }


def arm7_run(setup: Setup, plant: str, eps: float):
    """Run the proposed controller on arm7 (one plant, one eps); return (result, metrics)."""
    from flma_ros.control import FeedbackLinearization
    description, model, reference = arm7_setup(setup)
    start = reference.sample(0.0)
    engine = arm7_engine(setup, description, model, plant)
    controller = FeedbackLinearization(model, eps, setup.alpha, 'exact', setup.period,
                                       target='position')
    result = simulate(controller, reference, start.position, start.velocity, DURATION,
                      setup.period, plant=engine)
    return (capped_result(result, engine.effort_limit),
            tracking_metrics(result, engine, description, ARM7_REFERENCE['amplitude']))


def arm7_jobs(setup: Setup, jobs, plants=ARM7_PLANTS, eps_values=ARM7_EPS):
    """Queue arm7's runs, one job per plant and eps."""
    for plant in plants:
        for eps in eps_values:
            jobs.add(('arm7', plant, eps), arm7_run, setup, plant, eps, cost=8.0)


def arm7_summary(setup: Setup, runs: dict, plants=ARM7_PLANTS, eps_values=ARM7_EPS):
    """Return (settings, {plant: {eps: (result, metrics)}}) of arm7's runs."""
    description, model, reference = arm7_setup(setup)
    start = reference.sample(0.0)
    out = {plant: {f'{eps:g}': runs['arm7', plant, eps] for eps in eps_values}
           for plant in plants}
    t = np.linspace(0.0, DURATION, 10001)
    ref = reference.sample(t)
    lower, upper = description.position_limits()
    settings = {
        'urdf': 'urdf/arm7.urdf', 'joint_names': list(ARM7_JOINTS),
        'joint_types': list(description.joint_types()),
        'locked_positions': dict(ARM7_FINGERS),
        'reference': reference.describe(),
        'reference_range': [ref.position.min(axis=0).tolist(), ref.position.max(axis=0).tolist()],
        'reference_velocity_peak': np.abs(ref.velocity).max(axis=0).tolist(),
        'position_limits': [_finite_or_none(lower), _finite_or_none(upper)],
        'velocity_limits': _finite_or_none(description.velocity_limits()),
        'damping': description.damping().tolist(), 'friction': description.friction().tolist(),
        'alpha': setup.alpha, 'period': setup.period, 'target': 'position',
        'discretization': 'exact',
        'inertia_diagonal_at_start': np.diag(model.inertia(start.position)).tolist(),
    }
    return settings, out


def run_offset_term(setup: Setup, eps_values=OFFSET_EPS, rate: float = OFFSET_RATE) -> dict:
    """
    Run the paper's law and the law with the offset term on the MuJoCo FLMA with the effects.

    Returns {eps: {'paper': metrics, 'offset_term': metrics}}: max abs(sigma - y) and
    abs(theta - y) after 5 s and at 10 s (worst joint), sigma - y at 3 and 5 s.
    """
    out = {}
    for eps in eps_values:
        entry = {}
        for label, overrides in (('paper', {}), ('offset_term', {'integral': {'rate': rate}})):
            controller = setup.controller_for('feedback_linearization', eps, overrides=overrides)
            engine = flma_mujoco_engine(setup, False, MUJOCO_EFFECTS, None)
            result = simulate(controller, setup.reference, setup.q0, setup.qd0, DURATION,
                              setup.period, plant=engine)
            e = np.abs(result.output - result.reference_position).max(axis=-1)
            eta = np.abs(result.q - result.reference_position).max(axis=-1)
            late = result.t >= 5.0
            entry[label] = {'output_error_at_3s': float(e[np.argmin(abs(result.t - 3.0))]),
                            'output_error_at_5s': float(e[np.argmin(abs(result.t - 5.0))]),
                            'output_error_peak_after_5s': float(e[late].max()),
                            'output_error_final': float(e[-1]),
                            'eta_peak_after_5s': float(eta[late].max()),
                            'eta_final': float(eta[-1])}
        out[f'{eps:g}'] = entry
    return {'effects': dict(MUJOCO_EFFECTS), 'rate': rate,
            'limit': setup.controller.integral.limit, 'runs': out}


def run_arm7(setup: Setup, plants=ARM7_PLANTS, eps_values=ARM7_EPS, executor=None):
    """
    Run the proposed controller on arm7 tracking ``ARM7_REFERENCE`` from rest on it.

    Feedback linearization with Pinocchio's model of arm7 (fingers locked), the configured
    alpha, the exact gain and target ``position`` (sigma_ref = y + y': theta tracks y).
    Returns (settings, {plant: {eps: (result, metrics)}}).
    """
    jobs = Jobs(setup, DURATION)
    arm7_jobs(setup, jobs, plants, eps_values)
    return arm7_summary(setup, jobs.run(executor), plants, eps_values)


def mujoco_block(setup: Setup, flma: dict, arm7: tuple, offset=None) -> dict:
    """Return the ``mujoco`` entry of the JSON document from the runs."""
    import mujoco
    import pinocchio
    arm7_settings, arm7_runs = arm7
    return {
        'versions': {'mujoco': mujoco.__version__, 'pinocchio': pinocchio.__version__},
        'flma': {
            'urdf': 'urdf/flma.urdf', 'effects': dict(MUJOCO_EFFECTS),
            'effort_limit': MUJOCO_EFFORT_LIMIT,
            'plants': {name: {'label': label, 'effects': dict(effects), 'effort_limit': limit}
                       for name, (label, effects, limit) in MUJOCO_PLANTS.items()},
            'runs': {plant: {name: summary for name, (_, summary) in entry.items()}
                     for plant, entry in flma.items()},
        },
        'arm7': dict(arm7_settings, runs={
            plant: {eps: summary for eps, (_, summary) in entry.items()}
            for plant, entry in arm7_runs.items()}),
        **({} if offset is None else {'offset_term': offset}),
    }
