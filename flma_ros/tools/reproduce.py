"""
``reproduce``: regenerate the paper's results and check each of its claims.

Every scenario of Figs. 2-6 and 11-14 (10 s, x(0) of eq. 160) runs twice: the
continuous-time closed loop (the law evaluated inside the integrator, as the
paper states it) and the controller sampled at the configured rate with
zero-order hold (the printed gain in its exact sampled-data form). Also:
Example 2 (Fig. 15) and its eps family, model uncertainty (theta_un), the
bounds of Theorem 1's proof, a sliding-mode chattering reference, Monte Carlo
runs over a box of initial states and Theorem 1 from its formulas for both of
the paper's k(eps). Against plants the controller does not know (MuJoCo): the
FLMA with damping, friction, armature and a 100 N m torque cap (key ``mujoco``
of results.json), and arm7 tracking a sinusoid. Writes PNG figures, REPORT.md
("paper claims vs measured") and results.json to ``--out``; ``--json`` prints
the JSON document to stdout.
"""

import json
import math
from pathlib import Path
import subprocess
import sys
import time

from flma_ros import metrics

from flma_ros.arm.flma import ArmModel
from flma_ros.control import make_controller, make_reference
from flma_ros.control.sampling import max_stable_loop_gain, stability_margin
from flma_ros.params import flatten, node_settings
from flma_ros.sim.disturbance import Disturbance
from flma_ros.sim.simulate import initial_state, simulate, simulate_continuous
from flma_ros.theory import example2
from flma_ros.theory.theorem1 import (ACCELERATION_CHANNELS, appendix_bounds, attractor_radius,
                                      BoundConstants, channel_matrix, flma_lyapunov, flma_theorem,
                                      flma_theorem_channels, K_GAIN_EQ_203, K_GAIN_SECTION_4,
                                      PAPER_SECTION_4)
from flma_ros.tools.cli import ArgumentParser
import numpy as np

DURATION = 10.0
#: name -> (controller method, eps or None, disturbed)
SCENARIOS = {
    'fig2': ('feedback_linearization', 0.01, False),
    'fig2_disturbed': ('feedback_linearization', 0.01, True),
    'fig3': ('feedback_linearization', 1.0, False),
    'fig3_disturbed': ('feedback_linearization', 1.0, True),
    'fuzzy': ('fuzzy', None, False),
    'fuzzy_disturbed': ('fuzzy', None, True),
    'fuzzy_paper': ('fuzzy', None, False),
    'fuzzy_paper_disturbed': ('fuzzy', None, True),
    'lqr': ('lqr', None, False),
    'pd': ('pd', None, False),
    'sliding_mode': ('sliding_mode', None, False),
    'sliding_mode_disturbed': ('sliding_mode', None, True),
}
#: Settings a scenario forces over the parameter file's ``controller`` block.
SCENARIO_SETTINGS = {
    'fuzzy': {'fuzzy': {'gravity_compensation': True}},
    'fuzzy_disturbed': {'fuzzy': {'gravity_compensation': True}},
    'fuzzy_paper': {'fuzzy': {'gravity_compensation': False}},          # Section 5 as printed
    'fuzzy_paper_disturbed': {'fuzzy': {'gravity_compensation': False}},
}
#: Plant masses and inertias as multiples of the controller's (theta_un).
MASS_FACTORS = (0.8, 1.2)
#: The continuous-time runs: LSODA switches between Adams (non-stiff: fuzzy, LQR, PD) and BDF
#: (stiff: the sigma loop at eps = 0.01 has the time constant eps / alpha = 0.2 ms); the tests
#: check it against the closed-form solution of the nominal loop and against Radau IIA.
CONTINUOUS = {'method': 'LSODA', 'rtol': 1e-10, 'atol': 1e-12, 'output_period': 1e-4}
#: Torque increments below this fraction of the window's peak torque are not counted as
#: reversals: the records' rounding and integration noise (the counts are the same for any
#: value between 1e-12 and 1e-8).
CHATTER_RESOLUTION = 1e-9
#: A sign-function law has no classical continuous-time solution (solve_ivp stalls on the
#: switching surface): its "continuous" run is zero-order hold at this period instead.
QUASI_CONTINUOUS_PERIOD = 1e-4
#: Monte Carlo box of initial states (uniform).
BOX = {'theta': (-math.pi, math.pi), 'theta_dot': (-5.0, 5.0)}
#: Example 2's eps family (eq. 248 with alpha_1 = alpha_2 = 52; eps = 1 is eq. 266).
EXAMPLE2_EPS = (1.0, 0.1, 0.01)


class Setup:
    """The configuration every scenario starts from (config/flma.yaml, then ``params_file``)."""

    def __init__(self, params_file=None):
        files = [params_file] if params_file else []
        plant = node_settings('plant', *files)
        controller = node_settings('controller', *files)
        self.model = ArmModel(controller.arm)
        self.controller = controller.controller
        self.period = 1.0 / controller.loop.rate
        self.substeps = plant.plant.substeps
        self.q0, self.qd0 = initial_state(plant.plant.initial_position,
                                          plant.plant.initial_velocity)
        self.reference = make_reference(self.controller.reference)
        self.k_gain = self.controller.k_gain
        self.alpha = float(min(self.controller.alpha))

    def controller_for(self, method, eps=None, continuous=False, overrides=None):
        """
        Return the controller of a scenario.

        ``continuous``: the feedback linearization with the printed gain alpha / eps
        and no sampling period (the continuous-time law of eq. 163). ``overrides``:
        nested settings over the ``controller`` group, ``{'fuzzy': {...}}``.
        """
        changes = {'controller.method': method}
        changes.update({f'controller.{name}': value
                        for name, value in flatten(overrides or {}).items()})
        if eps is not None:
            changes['controller.eps'] = eps
        if continuous and method == 'feedback_linearization':
            changes['controller.discretization'] = 'continuous'
        settings = self.controller.with_values(changes)
        if continuous and method == 'feedback_linearization':
            return make_controller(settings, self.model, None)
        return make_controller(settings, self.model, self.period)


# -- metrics --------------------------------------------------------------------------------

def chattering(result) -> dict:
    """Return the chattering measures of a torque record (``metrics``), over t >= 1 s."""
    hf = metrics.high_frequency_rms(result.t, result.tau, metrics.CHATTER_CUTOFF_HZ,
                                    metrics.CHATTER_START_S)
    peak = float(np.max(np.abs(result.tau[result.t >= metrics.CHATTER_START_S])))
    reversals = metrics.reversals_per_second(result.t, result.tau, metrics.CHATTER_START_S,
                                             CHATTER_RESOLUTION * peak)
    return {'hf_rms': float(np.max(hf)), 'hf_rms_per_joint': hf.tolist(),
            'reversals_per_s': float(np.max(reversals)),
            'reversals_per_joint': reversals.tolist(),
            'cutoff_hz': metrics.CHATTER_CUTOFF_HZ, 'start_s': metrics.CHATTER_START_S,
            'resolution': CHATTER_RESOLUTION * peak}


def scenario_metrics(result, eps_for_radius: float, disturbed: bool, setup: Setup) -> dict:
    """Return the per-scenario numbers of the JSON document for one run."""
    t = result.t
    y = result.reference_position
    e = metrics.output_error(result.q, result.qd, y)
    eta = metrics.position_error(result.q, y)
    norm = metrics.error_norm(e, eta)
    radius, source = attractor_radius(eps_for_radius, setup.alpha, setup.k_gain,
                                      Disturbance.paper() if disturbed else None)
    theorem = flma_theorem(eps_for_radius, setup.alpha, setup.k_gain)
    settling = metrics.settling_time(t, e)
    return {
        'output_error_final': float(np.max(np.abs(e[-1]))),
        'output_error_peak_after_1s': metrics.peak_after(t, e, 1.0),
        'output_error_peak_after_5s': metrics.peak_after(t, e, 5.0),
        'eta_peak_after_5s': metrics.peak_after(t, eta, 5.0),
        'eta_final': float(np.max(np.abs(eta[-1]))),
        'settling_time': float(np.max(settling)) if np.all(np.isfinite(settling)) else None,
        'torque_total_variation': metrics.total_variation(result.tau),
        'torque_peak': float(np.max(np.abs(result.tau))),
        'inside_attractor_fraction_after_5s': metrics.inside_fraction(t, norm, radius, 5.0),
        'attractor_radius': radius,
        'attractor_radius_source': source,
        # eq. (A.26): the ball's radius times sqrt(Dmax / Dmin)
        'attractor_radius_A26': radius * math.sqrt(theorem.delta_max / theorem.delta_min),
        'ultimate_bound_after_5s': metrics.ultimate_bound(t, norm, 5.0),
        'eta_rate_fit': _finite_min(metrics.fitted_rate(t, eta)),
        'norm_rate_fit': _finite_min(metrics.fitted_rate(t, norm[:, None])),
        'chattering': chattering(result),
        'diverged': bool(result.diverged),
        'samples': int(t.size),
    }


def _finite_min(values):
    values = np.asarray(values)[np.isfinite(values)]
    return float(values.min()) if values.size else None


# -- scenarios ------------------------------------------------------------------------------

def run_block(setup: Setup, method: str, eps, disturbed: bool, continuous: bool,
              overrides=None, plant=None):
    """Simulate one scenario either continuous (``continuous``) or sampled; return the result."""
    controller = setup.controller_for(method, eps, continuous, overrides)
    disturbance = Disturbance.paper() if disturbed else None
    plant = plant if plant is not None else setup.model
    if continuous and method == 'sliding_mode':
        return simulate(controller, setup.reference, setup.q0, setup.qd0, DURATION,
                        QUASI_CONTINUOUS_PERIOD, plant=plant, disturbance=disturbance)
    if continuous:
        return simulate_continuous(controller, setup.reference, setup.q0, setup.qd0, DURATION,
                                   plant=plant, disturbance=disturbance, **CONTINUOUS)
    return simulate(controller, setup.reference, setup.q0, setup.qd0, DURATION, setup.period,
                    plant=plant, substeps=setup.substeps, disturbance=disturbance)


def _integrator(method: str, continuous: bool, setup: Setup) -> str:
    if continuous and method == 'sliding_mode':
        return f'zero-order hold at {QUASI_CONTINUOUS_PERIOD * 1e3:g} ms, RK4 (quasi-continuous)'
    if continuous:
        return (f"solve_ivp {CONTINUOUS['method']}, rtol {CONTINUOUS['rtol']:g}, "
                f"atol {CONTINUOUS['atol']:g}")
    return (f'zero-order hold at {setup.period * 1e3:g} ms, RK4 with {setup.substeps} '
            'substep(s) per period')


def run_scenarios(setup: Setup, names=None):
    """
    Simulate every scenario (or those named) continuous and sampled.

    Returns {name: ({'continuous': result, 'sampled': result}, summary)}; the
    summary keeps the sampled numbers at its top level (the document's
    earlier layout) and both blocks under ``continuous`` and ``sampled``.
    """
    out = {}
    for name in (names or SCENARIOS):
        method, eps, disturbed = SCENARIOS[name]
        results, blocks = {}, {}
        for block in ('continuous', 'sampled'):
            result = run_block(setup, method, eps, disturbed, block == 'continuous',
                               SCENARIO_SETTINGS.get(name))
            results[block] = result
            blocks[block] = scenario_metrics(result, eps if eps is not None else 0.01, disturbed,
                                             setup)
            blocks[block]['integrator'] = _integrator(method, block == 'continuous', setup)
        summary = {'controller': method, 'eps': eps, 'disturbance': disturbed,
                   'settings': results['sampled'].settings['controller']}
        summary.update(blocks['sampled'])
        summary.update(blocks)
        out[name] = (results, summary)
    return out


def model_error(plant: ArmModel, model: ArmModel, result) -> np.ndarray:
    """Return theta_un(t) = q''_plant - q''_model under the recorded torque, (K, 4)."""
    return plant.forward_dynamics(result.q, result.qd, result.tau) \
        - model.forward_dynamics(result.q, result.qd, result.tau)


def run_uncertainty(setup: Setup, factors=MASS_FACTORS):
    """Run the proposed controller (eps = 0.01) on plants with scaled masses and inertias."""
    out = {}
    for factor in factors:
        plant = ArmModel(setup.model.params.scaled(factor - 1.0))
        entry = {}
        for disturbed in (False, True):
            results, blocks = {}, {}
            for block in ('continuous', 'sampled'):
                result = run_block(setup, 'feedback_linearization', 0.01, disturbed,
                                   block == 'continuous', plant=plant)
                results[block] = result
                blocks[block] = scenario_metrics(result, 0.01, disturbed, setup)
                theta_un = model_error(plant, setup.model, result)
                blocks[block]['theta_un_sup'] = float(np.max(np.linalg.norm(theta_un, axis=1)))
                blocks[block]['integrator'] = _integrator('feedback_linearization',
                                                          block == 'continuous', setup)
            entry['disturbed' if disturbed else 'nominal'] = (results, blocks)
        out[f'{factor:g}'] = (plant, entry)
    return out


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


def run_mujoco_flma(setup: Setup, plants=None, names=MUJOCO_SCENARIOS):
    """
    Run the proposed controller's scenarios on the MuJoCo FLMA, sampled at the configured rate.

    The controller is the sampled one of the model plant's runs (exact gain); only the plant
    changes. Returns {plant: {scenario: (result, metrics)}}; each result's ``tau`` is the
    torque the engine applied, the metrics add the requested torque and its saturation.
    """
    out = {}
    for plant in plants or MUJOCO_PLANTS:
        _, effects, limit = MUJOCO_PLANTS[plant]
        entry = {}
        for name in names:
            method, eps, disturbed = SCENARIOS[name]
            engine = flma_mujoco_engine(setup, disturbed, effects, limit)
            result = simulate(setup.controller_for(method, eps), setup.reference, setup.q0,
                              setup.qd0, DURATION, setup.period, plant=engine)
            capped = capped_result(result, engine.effort_limit)
            summary = scenario_metrics(capped, eps, disturbed, setup)
            summary.update(saturation(result, engine.effort_limit))
            summary['effort_limit'] = limit
            summary['integrator'] = _engine_integrator(engine)
            entry[name] = (capped, summary)
        out[plant] = entry
    return out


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


def run_arm7(setup: Setup, plants=ARM7_PLANTS, eps_values=ARM7_EPS):
    """
    Run the proposed controller on arm7 tracking ``ARM7_REFERENCE`` from rest on it.

    Feedback linearization with Pinocchio's model of arm7 (fingers locked), the configured
    alpha, the exact gain and target ``position`` (sigma_ref = y + y': theta tracks y).
    Returns (settings, {plant: {eps: (result, metrics)}}).
    """
    from flma_ros.control import FeedbackLinearization
    description, model, reference = arm7_setup(setup)
    start = reference.sample(0.0)
    out = {}
    for plant in plants:
        out[plant] = {}
        for eps in eps_values:
            engine = arm7_engine(setup, description, model, plant)
            controller = FeedbackLinearization(model, eps, setup.alpha, 'exact', setup.period,
                                               target='position')
            result = simulate(controller, reference, start.position, start.velocity, DURATION,
                              setup.period, plant=engine)
            out[plant][f'{eps:g}'] = (capped_result(result, engine.effort_limit), tracking_metrics(
                result, engine, description, ARM7_REFERENCE['amplitude']))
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


def mujoco_block(setup: Setup, flma: dict, arm7: tuple) -> dict:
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
    }


# -- Theorem 1 and the bounds of its proof -----------------------------------------------------

def theorem_block(setup: Setup, k_gain: float) -> dict:
    """Return Theorem 1 for eps = 0.01 (with and without disturbance) and eps = 1, one k."""
    return {
        'k_gain': k_gain,
        'paper_disturbance': flma_theorem(0.01, setup.alpha, k_gain,
                                          Disturbance.paper()).as_dict(),
        'no_disturbance': flma_theorem(0.01, setup.alpha, k_gain).as_dict(),
        'eps_1_no_disturbance': flma_theorem(1.0, setup.alpha, k_gain).as_dict(),
        'eps_1_paper_disturbance': flma_theorem(1.0, setup.alpha, k_gain,
                                                Disturbance.paper()).as_dict(),
    }


def bounds_check(result, eps: float, setup: Setup, disturbed: bool, theta_un=None) -> dict:
    """
    Compare the measured errors of one run with the bounds of Theorem 1's proof.

    The channels are those of the disturbance (eqs. 111-112) and, with
    ``theta_un`` (K, 4), the acceleration rows of a model error; sup ||theta||
    and int ||theta||^2 are taken along the run. The constants are the
    formulas' when the conditions hold, else Section 4's printed T = 2, T2 = 1
    (for eps = 0.01; for another eps nothing is printed and no bound is given).
    Returns the largest ratio measured / bound over t > 0 of each bound.
    """
    t = result.t
    y = result.reference_position
    e = metrics.output_error(result.q, result.qd, y)
    eta = metrics.position_error(result.q, y)
    channels, theta = [], np.zeros((t.size, 0))
    if disturbed:
        d = Disturbance.paper()
        channels += list(d.channels)
        theta = np.column_stack([theta] + [d.amplitude * np.sin(d.frequency * t + d.phase)]
                                * len(d.channels))
    if theta_un is not None:
        channels += list(ACCELERATION_CHANNELS)
        theta = np.column_stack([theta, theta_un])
    theta_sq = np.sum(np.square(theta), axis=1)
    bound = float(np.sqrt(theta_sq.max())) if theta.shape[1] else 0.0
    q_star = channel_matrix(channels) if channels else np.zeros((8, 1))
    theorem = flma_theorem_channels(q_star, bound, eps, setup.alpha, setup.k_gain)
    if theorem.conditions_met:
        constants = BoundConstants.from_theorem(theorem)
    elif eps == PAPER_SECTION_4['eps']:
        constants = BoundConstants.printed(theorem)
    else:
        return {'conditions_met': False, 'constants': None,
                'note': 'conditions fail and the paper prints no constants for this eps'}
    j = flma_lyapunov(e, eta, constants.k, setup.alpha)
    norm_sq = np.square(metrics.error_norm(e, eta))
    noise = np.concatenate([[0.0], np.cumsum(0.5 * (theta_sq[1:] + theta_sq[:-1])
                                             * np.diff(t))])
    rhs = appendix_bounds(constants, t - t[0], float(j[0]), float(norm_sq[0]), noise)
    integral = np.concatenate([np.zeros((1, 4)), np.cumsum(
        0.5 * (np.square(e[1:]) + np.square(e[:-1])) * np.diff(t)[:, None], axis=0)])
    later = t > t[0]
    measured = {'lyapunov_216': j, 'lyapunov_A19': j,
                'pointwise_A20': np.max(np.abs(e), axis=1),
                'integral_A5': np.max(integral, axis=1), 'norm_A26': norm_sq}
    ratios = {name: float(np.max(measured[name][later] / rhs[name][later])) for name in rhs}
    return {'conditions_met': theorem.conditions_met, 'constants': constants.as_dict(),
            'theta_sup': bound, 'max_ratio': ratios,
            'holds': {name: ratio <= 1.0 for name, ratio in ratios.items()}}


def all_bounds(setup: Setup, scenarios: dict, uncertainty: dict) -> dict:
    """Return ``bounds_check`` for every feedback-linearization run, continuous and sampled."""
    out = {}
    for name, (results, _) in scenarios.items():
        method, eps, disturbed = SCENARIOS[name]
        if method != 'feedback_linearization':
            continue
        out[name] = {block: bounds_check(results[block], eps, setup, disturbed)
                     for block in ('continuous', 'sampled')}
    for factor, (plant, entry) in uncertainty.items():
        for case, (results, _) in entry.items():
            out[f'uncertainty_{factor}_{case}'] = {
                block: bounds_check(results[block], 0.01, setup, case == 'disturbed',
                                    model_error(plant, setup.model, results[block]))
                for block in ('continuous', 'sampled')}
    return out


def convergence(doc: dict) -> dict:
    """Compare the rate of eq. (260) with the measured rate of the error norm."""
    out = {}
    for name, eps in (('fig2', 0.01), ('fig3', 1.0)):
        s = doc['scenarios'][name]
        entry = {'eps': eps, 'measured_norm_rate': {
            block: s[block]['norm_rate_fit'] for block in ('continuous', 'sampled')}}
        for key, k_gain in (('paper_k', K_GAIN_EQ_203), ('section4_k', K_GAIN_SECTION_4)):
            th = flma_theorem(eps, doc['alpha'], k_gain)
            # eq. (260) is the rate of J (A.18); the error norm's is half of it (A.21, A.26)
            entry[key] = {'k_gain': k_gain, 'rate_260': th.rate, 'norm_rate': 0.5 * th.rate,
                          'delta_max': th.delta_max, 'delta_min': th.delta_min}
        out[name] = entry
    return out


# -- Monte Carlo, sampled data, Example 2 --------------------------------------------------------

def box_states(n: int, seed: int):
    """Return n uniform states of the Monte Carlo box; the first m of n are a draw of m."""
    rng = np.random.default_rng(seed)
    low = np.array([BOX['theta'][0]] * 4 + [BOX['theta_dot'][0]] * 4)
    high = np.array([BOX['theta'][1]] * 4 + [BOX['theta_dot'][1]] * 4)
    states = low + (high - low) * rng.random((n, 8))
    return states[:, :4], states[:, 4:]


def monte_carlo(setup: Setup, method: str, n: int, seed: int, tolerance: float = 1e-3):
    """Simulate n initial states of the box theta in [-pi, pi], theta' in [-5, 5] at once."""
    q0, qd0 = box_states(n, seed)
    controller = setup.controller_for(method, 0.01 if method == 'feedback_linearization' else None)
    started = time.perf_counter()
    result = simulate(controller, setup.reference, q0, qd0, DURATION, setup.period,
                      plant=setup.model, substeps=setup.substeps,
                      record_every=int(round(DURATION / setup.period)))
    elapsed = time.perf_counter() - started
    y = result.reference_position[-1]
    e = np.abs(metrics.output_error(result.q[-1], result.qd[-1], y)).max(axis=-1)
    eta = np.abs(metrics.position_error(result.q[-1], y)).max(axis=-1)
    e = np.where(result.diverged, np.inf, e)
    converged = (e < tolerance) & (eta < 10.0 * tolerance) & ~result.diverged
    return {'controller': method, 'n': n, 'seed': seed, 'tolerance': tolerance,
            'box': {key: list(value) for key, value in BOX.items()},
            'criterion': f'at 10 s max abs(sigma - y) < {tolerance:g} and max abs(theta - y) '
                         f'< {10 * tolerance:g}',
            'loop': 'sampled', 'converged_fraction': float(np.mean(converged)),
            'diverged': int(np.sum(result.diverged)),
            'worst_output_error_final': float(np.max(e)) if np.all(np.isfinite(e)) else None,
            'worst_eta_final': float(np.max(eta)),
            'wall_time_s': elapsed}


def monte_carlo_continuous(setup: Setup, n: int, seed: int, tolerance: float = 1e-3):
    """Run the first n states of the Monte Carlo box through the continuous-time loop."""
    q0, qd0 = box_states(max(n, 1), seed)
    controller = setup.controller_for('feedback_linearization', 0.01, continuous=True)
    worst_e, worst_eta, converged, diverged = 0.0, 0.0, 0, 0
    started = time.perf_counter()
    for i in range(n):
        result = simulate_continuous(controller, setup.reference, q0[i], qd0[i], DURATION,
                                     plant=setup.model, **dict(CONTINUOUS, output_period=0.01))
        y = result.reference_position[-1]
        e = float(np.abs(metrics.output_error(result.q[-1], result.qd[-1], y)).max())
        eta = float(np.abs(metrics.position_error(result.q[-1], y)).max())
        ok = not result.diverged and result.t[-1] >= DURATION - 1e-9
        diverged += int(not ok)
        converged += int(ok and e < tolerance and eta < 10.0 * tolerance)
        worst_e, worst_eta = max(worst_e, e), max(worst_eta, eta)
    return {'controller': 'feedback_linearization', 'n': n, 'seed': seed,
            'tolerance': tolerance, 'loop': 'continuous', 'states': 'the first n of the box draws',
            'converged_fraction': converged / n if n else None, 'diverged': diverged,
            'worst_output_error_final': worst_e, 'worst_eta_final': worst_eta,
            'wall_time_s': time.perf_counter() - started}


def sampled_data_check(setup: Setup) -> dict:
    """State where the printed continuous gain is stable under zero-order hold, and show it."""
    from flma_ros.control.feedback_linearization import FeedbackLinearization
    eps, alpha = 0.01, setup.alpha

    def run(period, duration=0.05):
        naive = FeedbackLinearization(setup.model, eps, alpha, 'continuous')
        result = simulate(naive, setup.reference, setup.q0, setup.qd0, duration, period,
                          plant=setup.model)
        e = np.abs(metrics.output_error(result.q, result.qd,
                                        result.reference_position)).max(axis=1)
        grows = np.nonzero(e > 100.0 * e[0])[0]
        return result, e, (float(result.t[grows[0]]) if grows.size else None)

    result, _, grows = run(setup.period)
    limit = max_stable_loop_gain(0) * eps / alpha                     # T < 2 eps / alpha
    probes = {}
    for factor in (0.9, 1.1):
        _, e, probe_grows = run(factor * limit, 0.2)
        probes[f'{factor:g}'] = {'period': factor * limit, 'error_final': float(e[-1]),
                                 'error_x100_after_s': probe_grows}
    exact = stability_margin(alpha, eps, setup.period, 0, 'exact')
    return {
        'period': setup.period,
        'continuous': stability_margin(alpha, eps, setup.period)._asdict(),
        'exact': exact._asdict(),
        'continuous_diverged': bool(result.diverged),
        'continuous_error_x100_after_s': grows,
        'max_stable_period': limit,
        'max_stable_period_one_delay': max_stable_loop_gain(1) * eps / alpha,
        'probes_at_limit': probes,
        'exact_gain_over_printed': exact.gain / (alpha / eps),
    }


def example2_results() -> tuple:
    """Return Example 2's numbers (eq. 266, x(0) = 0), its run and its eps family (eq. 248)."""
    ex2 = example2.simulate(DURATION)
    family, runs = [], {}
    for eps in EXAMPLE2_EPS:
        gains = (52.0 / eps**2, 52.0 / eps)                          # eq. (248), d = 2
        run = example2.simulate(2.0 * DURATION, gains=gains, samples=20001)
        runs[eps] = run
        family.append({'eps': eps, 'gains': list(gains),
                       'amplitude_after_10s': metrics.peak_after(
                           run.t, run.tracking_error[:, None], DURATION)})
    doc = {
        'tracking_error_final': float(abs(ex2.tracking_error[-1])),
        'tracking_error_peak_after_5s': metrics.peak_after(ex2.t, ex2.tracking_error[:, None],
                                                           5.0),
        'initial_state': [0.0, 0.0], 'gains': list(example2.GAINS_EQ_266),
        'noise_amplitude': 0.1, 'eps_family': family,
    }
    return doc, ex2, runs


def provenance(n_monte_carlo: int, n_continuous: int, seed: int) -> dict:
    """Return the commit the results are made from, and whether the code differed from it."""
    root = Path(__file__).resolve().parents[2]

    def git(*args):
        try:
            done = subprocess.run(['git', '-C', str(root), *args], capture_output=True,
                                  text=True, timeout=30)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    status = git('status', '--porcelain', '--', 'flma_ros', 'config')
    import scipy
    return {'commit': git('rev-parse', 'HEAD'),
            'code_modified': None if status is None else bool(status),
            'monte_carlo': n_monte_carlo, 'monte_carlo_continuous': n_continuous, 'seed': seed,
            'python': sys.version.split()[0], 'numpy': np.__version__,
            'scipy': scipy.__version__}


def build(setup: Setup, n_monte_carlo: int, seed: int, n_continuous: int = 20):
    """Run everything; return the JSON document and the raw results."""
    scenarios = run_scenarios(setup)
    uncertainty = run_uncertainty(setup)
    ex2_doc, ex2, ex2_family = example2_results()
    paper_k = theorem_block(setup, K_GAIN_EQ_203)
    section4_k = theorem_block(setup, K_GAIN_SECTION_4)
    configured = theorem_block(setup, setup.k_gain)
    doc = {
        'period': setup.period,
        'k_gain': setup.k_gain,
        'alpha': setup.alpha,
        'provenance': provenance(n_monte_carlo, n_continuous, seed),
        'integrators': {'continuous': _integrator('feedback_linearization', True, setup),
                        'sliding_mode_continuous': _integrator('sliding_mode', True, setup),
                        'sampled': _integrator('feedback_linearization', False, setup)},
        'theorem': {
            'paper_disturbance': configured['paper_disturbance'],
            'no_disturbance': configured['no_disturbance'],
            'eps_1_no_disturbance': configured['eps_1_no_disturbance'],
            'paper_k': paper_k,
            'section4_k': section4_k,
            'acceleration_channels': flma_theorem_channels(
                channel_matrix(ACCELERATION_CHANNELS), 1.0, 0.01, setup.alpha,
                setup.k_gain).as_dict(),
        },
        'scenarios': {name: summary for name, (_, summary) in scenarios.items()},
        'uncertainty': {factor: {'mass_factor': float(factor),
                                 **{case: blocks for case, (_, blocks) in entry.items()}}
                        for factor, (_, entry) in uncertainty.items()},
        'bounds': all_bounds(setup, scenarios, uncertainty),
        'monte_carlo': monte_carlo(setup, 'feedback_linearization', n_monte_carlo, seed),
        'monte_carlo_lqr': monte_carlo(setup, 'lqr', n_monte_carlo, seed),
        'monte_carlo_continuous': monte_carlo_continuous(setup, n_continuous, seed),
        'sampled_data': sampled_data_check(setup),
        'example2': ex2_doc,
    }
    doc['uncertainty']['1'] = {'mass_factor': 1.0, 'nominal': {
        block: doc['scenarios']['fig2'][block] for block in ('continuous', 'sampled')},
        'disturbed': {block: doc['scenarios']['fig2_disturbed'][block]
                      for block in ('continuous', 'sampled')}}
    doc['convergence'] = convergence(doc)
    mujoco_flma, arm7 = run_mujoco_flma(setup), run_arm7(setup)
    doc['mujoco'] = mujoco_block(setup, mujoco_flma, arm7)
    raw = {'scenarios': scenarios, 'uncertainty': uncertainty, 'example2': ex2,
           'example2_family': ex2_family, 'mujoco': mujoco_flma, 'arm7': arm7[1]}
    return doc, raw


# -- verdicts -------------------------------------------------------------------------------------

def _verdict(ok):
    return 'holds' if ok else 'does not hold'


def _g(value, digits=3):
    """Format a number with ``digits`` significant digits, None as n/a."""
    if value is None:
        return 'n/a'
    return f'{value:.{digits}g}'


def _e(value, digits=2):
    return 'n/a' if value is None else f'{value:.{digits}e}'


def _ms(value):
    if value is None:
        return 'never'
    return f'{value:.3g} s' if value >= 1.0 else f'{value * 1e3:.3g} ms'


#: Relative agreement of a printed constant with its formula: the paper prints 1-3 digits.
PRINTED_TOLERANCE = 0.01
#: The constants Section 4 prints, compared with the formulas.
PRINTED_KEYS = ('H11', 'H12', 'H22', 'alpha_s', 'T', 'T2')


def printed_differences(theorem: dict) -> list:
    """Return the printed Section 4 constants the formulas do not reproduce (to 1 %)."""
    return [key for key in PRINTED_KEYS
            if abs(theorem[key] - PAPER_SECTION_4[key]) > PRINTED_TOLERANCE
            * abs(PAPER_SECTION_4[key])]


def _converges(block: dict) -> bool:
    """Return whether theta - y and ||[e; eta]|| decay at a fitted exponential rate > 0."""
    rates = (block['eta_rate_fit'], block['norm_rate_fit'])
    return not block['diverged'] and all(r is not None and r > 0.0 for r in rates)


BOUND_LABELS = {'pointwise_A20': 'pointwise (A.20-21)', 'integral_A5': 'integral (A.5-6)',
                'norm_A26': 'norm (A.26)', 'lyapunov_A19': 'J (A.19)', 'lyapunov_216': 'J (216)'}


def _bound_summary(entry: dict, names=('pointwise_A20', 'integral_A5', 'norm_A26',
                                       'lyapunov_A19', 'lyapunov_216')) -> str:
    ratios = entry['max_ratio']
    return ', '.join(f'{BOUND_LABELS[n]} {_g(ratios[n], 2)}' for n in names)


def claims(doc: dict) -> list:
    """Return rows (claim, paper, measured, verdict) for REPORT.md, verdicts from the numbers."""
    s = doc['scenarios']
    th = doc['theorem']
    pk, s4 = th['paper_k'], th['section4_k']
    c, d = 'continuous', 'sampled'
    rows = []

    # Theorem 1 under the disturbance, for both k.
    pkd, s4d = pk['paper_disturbance'], s4['paper_disturbance']
    printed = PAPER_SECTION_4
    rows.append((
        "Theorem 1 holds for eps = 0.01 under the paper's disturbance (Section 4)",
        f"H11 = {printed['H11']:g}, H12 = {printed['H12']:.3g}, H22 = {printed['H22']:g}, "
        f"T = {printed['T']:g}, T2 = {printed['T2']:g}",
        f'eqs. (213)-(220) with phi built from q1*, q2* (eqs. 111-112): ||phi_eta|| = '
        f"{pkd['phi_eta_norm']:g}, so H11 = 2 - (121/22)*4*1 = {pkd['H11']:.3g} for any k; "
        f"k = 20000 sqrt(eps): H12 = {pkd['H12']:.3g}, H22 = {pkd['H22']:.5g}, min eig(H) = "
        f"{pkd['H_min_eigenvalue']:.3g}; k = 2000 sqrt(eps): H12 = {s4d['H12']:.3g}, "
        f"H22 = {s4d['H22']:.5g}",
        f"{_verdict(pkd['conditions_met'] or s4d['conditions_met'])} (for either k)"))

    # The printed constants and k(eps).
    diff_pk, diff_s4 = (printed_differences(pk['no_disturbance']),
                        printed_differences(s4['no_disturbance']))
    p0 = pk['no_disturbance']
    rows.append((
        'The printed constants follow from the formulas (no disturbance)',
        'as above, with "k(eps) = 2000 sqrt(eps)"',
        f"k = 20000 sqrt(eps) (eq. 203): H11 = {p0['H11']:.4g}, H12 = {p0['H12']:.4g}, "
        f"H22 = {p0['H22']:.5g}, alpha_s = {p0['alpha_s']:.4g}, T = {p0['T']:.4g}, "
        f"T2 = {p0['T2']:.4g}: "
        + ('all agree' if not diff_pk else f"{', '.join(diff_pk)} differ")
        + "; k = 2000 sqrt(eps) (Section 4's text): "
        + ('all agree' if not diff_s4 else ', '.join(
            f"{key} = {s4['no_disturbance'][key]:.4g}" for key in diff_s4)),
        ("holds with eq. (203)'s k = 20000 sqrt(eps)" if not diff_pk else
         f"does not hold with k = 20000 sqrt(eps) ({', '.join(diff_pk)})")
        + ('' if not diff_s4 else f"; not with 2000 sqrt(eps) ({', '.join(diff_s4)})")))
    rows.append((
        'k(eps)', 'eq. (203): 20000 sqrt(eps); Section 4: 2000 sqrt(eps)',
        'eq. (214): H12 = -omega3 M / sqrt(2 k omega1 gamma) = -2 / sqrt(0.02 K) eps^(-1/4) '
        'for k = K sqrt(eps), which is the printed -0.1 eps^(-1/4) only for K = 20000; '
        f"used: k_gain = {doc['k_gain']:g} (config/flma.yaml)",
        "the paper prints two values; Section 4's 2000 is the typo"))
    s40 = s4['no_disturbance']
    rows.append((
        "Theorem 1 with Section 4's k = 2000 sqrt(eps) (the other k)", 'as above',
        f"no disturbance: H12 = {s40['H12']:.3g}, Dmax = {s40['delta_max']:g}, rate (260) = "
        f"{s40['rate']:.3g} (k = 20000 sqrt(eps): Dmax = {p0['delta_max']:g}, rate "
        f"{p0['rate']:.3g}); under sin t: H11 = {s4d['H11']:.3g}",
        f"conditions {'hold' if s40['conditions_met'] else 'fail'} without disturbance, "
        f"{'hold' if s4d['conditions_met'] else 'fail'} with it; H12 not reproduced"))

    # Tracking (Fig. 2).
    f2 = s['fig2']
    rows.append((
        'Outputs track pi/6 (Fig. 2, eps = 0.01)', 'errors converge',
        f"continuous: abs(sigma - y) at 10 s = {_e(f2[c]['output_error_final'])}, theta - y "
        f"decays at rate {_g(f2[c]['eta_rate_fit'])} 1/s (eta' = -eta), "
        f"{_e(f2[c]['eta_peak_after_5s'])} after 5 s; 1 kHz: {_e(f2[d]['output_error_final'])}, "
        f"rate {_g(f2[d]['eta_rate_fit'])} 1/s",
        _verdict(_converges(f2[c]) and _converges(f2[d])) + ' (continuous and sampled)'))

    # Smaller eps faster.
    f3 = s['fig3']
    cv = doc['convergence']
    sigma_faster = all(f2[b]['settling_time'] < f3[b]['settling_time'] for b in (c, d))
    # faster at the reported precision (3 significant digits)
    norm_faster = float(_g(f2[c]['norm_rate_fit'])) > float(_g(f3[c]['norm_rate_fit']))
    rows.append((
        'Smaller eps converges faster (Figs. 2-3, eqs. 260-261)', 'eps = 0.01 faster than eps = 1',
        f"2 % settling of sigma: {_ms(f2[c]['settling_time'])} vs {_ms(f3[c]['settling_time'])} "
        f"(continuous), {_ms(f2[d]['settling_time'])} vs {_ms(f3[d]['settling_time'])} (1 kHz); "
        f"rate of ||[e; eta]||: {_g(f2[c]['norm_rate_fit'])} vs {_g(f3[c]['norm_rate_fit'])} 1/s "
        f"(eq. 260 predicts {_g(cv['fig2']['paper_k']['rate_260'], 2)} vs "
        f"{_g(cv['fig3']['paper_k']['rate_260'], 2)} for J)",
        f'{_verdict(sigma_faster)} for sigma, {_verdict(norm_faster)} for theta and the error '
        'norm'))

    # Rate formula.
    r2 = cv['fig2']
    lower = all(r2['measured_norm_rate'][b] >= r2['paper_k']['norm_rate'] for b in (c, d))
    rows.append((
        'Convergence rate formula T T2 / Dmax (eq. 260)',
        'the rate of the tracking errors',
        f"eq. (260) is the rate of J (A.18-A.19); the error norm's is half of it (A.26): "
        f"k = 20000 sqrt(eps): {_g(r2['paper_k']['rate_260'], 2)} for J, "
        f"{_g(r2['paper_k']['norm_rate'], 2)} for the norm; k = 2000 sqrt(eps): "
        f"{_g(r2['section4_k']['rate_260'], 2)}, {_g(r2['section4_k']['norm_rate'], 2)}; "
        f"measured rate of ||[e; eta]||: {_g(r2['measured_norm_rate'][c])} (continuous), "
        f"{_g(r2['measured_norm_rate'][d])} (1 kHz), the rate of eta' = -eta for every eps",
        f"{'holds' if lower else 'does not hold'} as a lower bound "
        f"({_g(r2['measured_norm_rate'][c] / r2['paper_k']['norm_rate'], 2)} times below the "
        'measured rate with k = 20000 sqrt(eps)); not a prediction'))

    # Almost disturbance decoupling.
    f2d, f3d = s['fig2_disturbed'], s['fig3_disturbed']
    sig_ratio = f2d[c]['output_error_peak_after_5s'] / f3d[c]['output_error_peak_after_5s']
    eta_ratio = f2d[c]['eta_peak_after_5s'] / f3d[c]['eta_peak_after_5s']
    eps_ratio = 0.01 / 1.0
    # the effect scales as eps^p; "almost" decoupled (it vanishes as eps -> 0) iff p > 0 at the
    # reported precision (2 decimals)
    p_sig, p_eta = (math.log(r) / math.log(eps_ratio) for r in (sig_ratio, eta_ratio))
    floor = doc['period'] / (1.0 - math.exp(-doc['alpha'] * doc['period'] / 0.01))
    rows.append((
        'Almost disturbance decoupling under sin t (eqs. 111-112, Definition 2)',
        "the noise's effect on the outputs vanishes as eps -> 0",
        f"max abs(sigma - y) after 5 s: {_e(f3d[c]['output_error_peak_after_5s'])} (eps = 1) -> "
        f"{_e(f2d[c]['output_error_peak_after_5s'])} (eps = 0.01) in continuous time: "
        f'proportional to eps^{p_sig:.2f}; at 1 kHz '
        f"{_e(f3d[d]['output_error_peak_after_5s'])} -> {_e(f2d[d]['output_error_peak_after_5s'])}"
        f' (the sampling floor T / (1 - exp(-alpha T / eps)) = {_e(floor)}); max abs(theta - y) '
        f"after 5 s: {_g(f3d[c]['eta_peak_after_5s'])} -> {_g(f2d[c]['eta_peak_after_5s'])} rad,"
        f" eps^{p_eta:.2f} (eta' = -eta + e + sin t: 1/sqrt(2) as eps -> 0)",
        f'{_verdict(round(p_sig, 2) > 0.0)} for sigma, {_verdict(round(p_eta, 2) > 0.0)} for '
        'theta'))

    # Bounds.
    b = doc['bounds']
    undisturbed = [b[n][blk] for n in ('fig2', 'fig3') for blk in (c, d)]
    ok0 = all(all(x['holds'].values()) for x in undisturbed)
    bd = b['fig2_disturbed']
    failing = sorted({name for blk in (c, d) for name, ok in bd[blk]['holds'].items() if not ok})
    rows.append((
        "Bounds of Theorem 1's proof (eqs. 186-187 via A.5-A.6, A.19-A.21, A.26; eq. 216)",
        'the measured errors stay below them at all times',
        f'largest measured/bound over t > 0, eps = 0.01 without disturbance (constants from the '
        f"formulas): {_bound_summary(b['fig2'][c])} (continuous); under sin t with the printed "
        f'T = 2, T2 = 1 (the conditions fail): {_bound_summary(bd[c])} (continuous), '
        f'{_bound_summary(bd[d])} (1 kHz)',
        f"{'hold' if ok0 else 'do not all hold'} without disturbance (eps = 0.01 and 1, "
        'continuous and sampled); under sin t '
        + ('all hold' if not failing else
           f"all hold except {', '.join(BOUND_LABELS[n] for n in failing)}")))

    # Attractor.
    rows.append((
        'Errors enter the global attractor and stay (Figs. 4-6, eq. 262)',
        f"radius z = sqrt(T1 / (T T2)) = {f2d[d]['attractor_radius']:.3f} (printed T = 2, T2 = 1)",
        f"ultimate bound of ||[e; eta]|| after 5 s: {f2d[c]['ultimate_bound_after_5s']:.4f} "
        f"(continuous), {f2d[d]['ultimate_bound_after_5s']:.4f} (1 kHz); inside z "
        f"{f2d[c]['inside_attractor_fraction_after_5s'] * 100:.0f} % of the time after 5 s; "
        f"eq. (A.26) gives the radius z sqrt(Dmax / Dmin) = {f2d[c]['attractor_radius_A26']:.3f}"
        ' (the level set of J that the proof makes invariant); the conditions fail '
        f"(H11 = {pkd['H11']:.3g}), so neither radius is guaranteed",
        f"{_verdict(f2d[c]['ultimate_bound_after_5s'] <= f2d[c]['attractor_radius'])} for "
        f"eq. (262)'s radius, "
        f"{_verdict(f2d[c]['ultimate_bound_after_5s'] <= f2d[c]['attractor_radius_A26'])} for "
        "eq. (A.26)'s"))

    # Model uncertainty.
    u = doc['uncertainty']
    lo, hi = u['0.8'], u['1.2']
    ub = b['uncertainty_1.2_nominal'][c]
    th_un = th['acceleration_channels']
    bounded = all(not u[f][case][blk]['diverged'] for f in ('0.8', '1.2')
                  for case in ('nominal', 'disturbed') for blk in (c, d))
    rows.append((
        'Robust to model uncertainty theta_un (plant masses and inertias 20 % off)',
        'tracking errors stay small',
        f'continuous: sigma - y and theta - y settle to an offset of '
        f"{_e(lo['nominal'][c]['output_error_final'])} (x0.8) and "
        f"{_e(hi['nominal'][c]['output_error_final'])} (x1.2); 1 kHz: "
        f"{_e(lo['nominal'][d]['output_error_final'])}, "
        f"{_e(hi['nominal'][d]['output_error_final'])} (equilibrium (c - 1) D^-1 g / K, K the "
        f"sigma gain); with sin t: sigma {_e(hi['disturbed'][c]['output_error_peak_after_5s'])},"
        f" theta {_g(hi['disturbed'][c]['eta_peak_after_5s'])} rad (x1.2). Theorem 1 with "
        f"theta_un on the acceleration rows: conditions hold (H11 = {th_un['H11']:g}, H22 = "
        f"{th_un['H22']:.4g}), but sup ||theta_un|| = {_g(ub['theta_sup'], 4)} along the run "
        f"(the initial torque meets the inertia error): T1 = {ub['constants']['T1']:.3g}, the "
        'bounds hold and are vacuous',
        f"{'holds' if bounded else 'does not hold'}: bounded offset proportional to eps / alpha;"
        " the theorem's bound says nothing here"))

    # Almost disturbance decoupling against a plant the controller does not know (issue 12).
    mj = doc['mujoco']['flma']
    ml = mj['runs']['effects_limit']

    def exponent(runs, name_small, name_large, key):
        """Return p of amplitude ~ eps^p from eps = 1 (name_large) to eps = 0.01 (name_small)."""
        return math.log(runs[name_small][key] / runs[name_large][key]) / math.log(eps_ratio)

    model_d = {name: s[name][d] for name in MUJOCO_SCENARIOS}
    sig_key, eta_key = 'output_error_peak_after_5s', 'eta_peak_after_5s'
    p_mj_sig, p_mj_eta, p_mj_free = (
        exponent(ml, 'fig2_disturbed', 'fig3_disturbed', sig_key),
        exponent(ml, 'fig2_disturbed', 'fig3_disturbed', eta_key),
        exponent(ml, 'fig2', 'fig3', sig_key))
    p_md_sig, p_md_eta = (exponent(model_d, 'fig2_disturbed', 'fig3_disturbed', sig_key),
                          exponent(model_d, 'fig2_disturbed', 'fig3_disturbed', eta_key))
    survives = (round(p_mj_sig, 2) > 0.0, round(p_mj_eta, 2) > 0.0)
    on_model = (round(p_md_sig, 2) > 0.0, round(p_md_eta, 2) > 0.0)
    s2, s1 = ml['fig2'], ml['fig3']
    rows.append((
        'Unmodelled dynamics: almost disturbance decoupling survives them (MuJoCo FLMA: damping'
        f" {mj['effects']['damping']:g} N m s/rad, friction {mj['effects']['friction']:g} N m, "
        f"armature {mj['effects']['armature']:g} kg m^2, torques capped at "
        f"{mj['effort_limit']:g} N m)",
        "the noise's effect on the outputs vanishes as eps -> 0 (Definition 2; the paper "
        'derives it on its own model)',
        f'the model-plant measure on the 1 kHz loop (MuJoCo steps under zero-order hold): max '
        f"abs(sigma - y) after 5 s under sin t: {_e(ml['fig3_disturbed'][sig_key])} (eps = 1) "
        f"-> {_e(ml['fig2_disturbed'][sig_key])} (eps = 0.01), proportional to "
        f"eps^{p_mj_sig:.2f}; model plant at 1 kHz {_e(model_d['fig3_disturbed'][sig_key])} -> "
        f"{_e(model_d['fig2_disturbed'][sig_key])}, eps^{p_md_sig:.2f}; without sin t the "
        f'unmodelled effects alone leave {_e(s1[sig_key])} -> {_e(s2[sig_key])} '
        f"(eps^{p_mj_free:.2f}; model plant {_e(model_d['fig3'][sig_key])}, "
        f"{_e(model_d['fig2'][sig_key])}); max abs(theta - y) after 5 s: "
        f"{_g(ml['fig3_disturbed'][eta_key])} -> {_g(ml['fig2_disturbed'][eta_key])} rad, "
        f'eps^{p_mj_eta:.2f} (model plant eps^{p_md_eta:.2f}). Saturation is part of the run: '
        f"eps = 0.01 asks {s2['requested_torque_peak']:.4g} N m at t = 0, capped at "
        f"{mj['effort_limit']:g} N m until t = {_ms(s2['last_saturated_s'])} "
        f"({s2['saturated_fraction'] * 100:.2g} % of the run); eps = 1 asks "
        f"{s1['requested_torque_peak']:.4g} N m, capped until {_ms(s1['last_saturated_s'])}",
        f'{_verdict(survives[0])} for sigma, {_verdict(survives[1])} for theta'
        + (' (as on the model plant)' if survives == on_model else
           f' (model plant at 1 kHz: {_verdict(on_model[0])} for sigma, '
           f'{_verdict(on_model[1])} for theta)')))

    # Fuzzy.
    fp, fg = s['fuzzy_paper'], s['fuzzy']
    faster = (fp[c]['settling_time'] is None
              or f2[c]['settling_time'] < fp[c]['settling_time'])
    rows.append((
        'Proposed converges faster than fuzzy (Figs. 11-14; fuzzy as in Section 5)', 'faster',
        f"2 % settling of sigma: {_ms(f2[c]['settling_time'])} (proposed, continuous) vs "
        f"{_ms(fp[c]['settling_time'])} for the Section 5 fuzzy controller (it keeps "
        f"abs(theta - y) = {_g(fp[c]['eta_final'])} rad at 10 s: no gravity term); fuzzy + g(q) "
        f"(the package's addition): {_ms(fg[c]['settling_time'])}; max abs(theta - y) after 5 s:"
        f" {_e(f2[c]['eta_peak_after_5s'])} vs {_e(fp[c]['eta_peak_after_5s'])} vs "
        f"{_e(fg[c]['eta_peak_after_5s'])} (fuzzy + g(q))",
        f'{_verdict(faster)} against the Section 5 fuzzy; against fuzzy + g(q): '
        f"{_verdict(f2[c]['settling_time'] < fg[c]['settling_time'])} for sigma, "
        f"{_verdict(f2[c]['eta_peak_after_5s'] < fg[c]['eta_peak_after_5s'])} for theta"))

    # Chattering.
    sm = s['sliding_mode']
    proposed = ('fig2', 'fig2_disturbed')
    quieter = all(s[n][blk]['chattering']['hf_rms'] < sm[blk]['chattering']['hf_rms']
                  and s[n][blk]['chattering']['reversals_per_s']
                  < sm[blk]['chattering']['reversals_per_s'] for n in proposed for blk in (c, d))
    ch = {(n, blk): s[n][blk]['chattering'] for n in proposed + ('sliding_mode',)
          for blk in (c, d)}
    rows.append((
        'Avoids torque chattering', 'smooth torques',
        f'torque content above {metrics.CHATTER_CUTOFF_HZ:g} Hz after 1 s (RMS, worst joint): '
        f"proposed {_e(ch['fig2', c]['hf_rms'])} N m (continuous), {_e(ch['fig2', d]['hf_rms'])}"
        f' (1 kHz): integration and rounding noise; under sin t '
        f"{_e(ch['fig2_disturbed', c]['hf_rms'])}, "
        f"{_e(ch['fig2_disturbed', d]['hf_rms'])}; the sliding-mode reference "
        f"{_g(ch['sliding_mode', c]['hf_rms'])} N m (ZOH 0.1 ms), "
        f"{_g(ch['sliding_mode', d]['hf_rms'])} N m (1 kHz). Torque reversals per second: "
        f"proposed {_g(ch['fig2', c]['reversals_per_s'])}, {_g(ch['fig2', d]['reversals_per_s'])}"
        f" ({_g(ch['fig2_disturbed', c]['reversals_per_s'], 2)} under sin t: its extrema), "
        f"sliding mode {_g(ch['sliding_mode', c]['reversals_per_s'], 4)}, "
        f"{_g(ch['sliding_mode', d]['reversals_per_s'], 4)}. Peak torque: proposed "
        f"{f2[c]['torque_peak']:.5g} N m (continuous), {f2[d]['torque_peak']:.4g} N m (1 kHz); "
        f"sliding mode {sm[d]['torque_peak']:.3g} N m",
        f'{_verdict(quieter)}: below the sliding-mode reference on both measures, continuous '
        'and sampled'))

    # Globally.
    mc, mcl, mcc = doc['monte_carlo'], doc['monte_carlo_lqr'], doc['monte_carlo_continuous']
    box = mc['box']
    rows.append((
        '"Globally" valid (abstract, Theorem 1)', 'global',
        f"{mc['converged_fraction'] * 100:.1f} % of {mc['n']} uniform initial states in the box "
        f"theta in [{box['theta'][0]:.3g}, {box['theta'][1]:.3g}]^4 rad, theta' in "
        f"[{box['theta_dot'][0]:g}, {box['theta_dot'][1]:g}]^4 rad/s converged at 1 kHz "
        f"({mc['criterion']}; {mc['diverged']} diverged), "
        f"{_g((mcc['converged_fraction'] or 0) * 100)} % of the first {mcc['n']} in continuous "
        f"time; LQR: {mcl['converged_fraction'] * 100:.1f} %. For the nominal model the "
        "continuous loop gives e' = -(alpha/eps) e and eta' = -eta + e at every state (D(q) is "
        'nonsingular everywhere), so it converges from every state; model error, torque limits '
        'and sampling are outside that argument',
        ('every sampled state in the box converged' if mc['converged_fraction'] == 1.0
         and mcc['converged_fraction'] == 1.0 else 'not every sampled state converged')
        + ' (a box, not "global")'))

    # Sampled data.
    sd = doc['sampled_data']
    probes = sd['probes_at_limit']
    rows.append((
        'eps = 0.01 with the printed gain alpha/eps under zero-order hold',
        'no sampling rate named',
        f"stable only for T < 2 eps / alpha = {sd['max_stable_period'] * 1e3:.3g} ms "
        f"({sd['max_stable_period_one_delay'] * 1e3:.3g} ms with one period of delay); simulated:"
        f" bounded at T = {probes['0.9']['period'] * 1e3:.3g} ms, x100 within "
        f"{_ms(probes['1.1']['error_x100_after_s'])} at {probes['1.1']['period'] * 1e3:.3g} ms "
        f"and within {_ms(sd['continuous_error_x100_after_s'])} at "
        f"{sd['period'] * 1e3:g} ms. The exact gain (1 - exp(-alpha T / eps)) / T = "
        f"{sd['exact']['gain']:.4g} 1/s ({sd['exact_gain_over_printed']:.3g} alpha/eps) gives "
        f"the sampled pole exp(-alpha T / eps) = {sd['exact']['spectral_radius']:.3g}, the "
        'continuous decay at the sampling instants; it lowers the peak torque to '
        f"{f2[d]['torque_peak']:.4g} N m (continuous {f2[c]['torque_peak']:.5g}) and raises the "
        f"sigma floor under sin t to {_e(f2d[d]['output_error_peak_after_5s'])} (continuous "
        f"{_e(f2d[c]['output_error_peak_after_5s'])})",
        f"fact: as printed the law needs a rate above {1e-3 / sd['max_stable_period']:.3g} kHz"))

    # Example 2.
    ex2 = doc['example2']
    fam = {f"{x['eps']:g}": x['amplitude_after_10s'] for x in ex2['eps_family']}
    p_ex2 = math.log(fam['0.01'] / fam['1']) / math.log(0.01)
    passed = ex2['tracking_error_peak_after_5s'] / ex2['noise_amplitude'] * 100
    rows.append((
        'Example 2: y tracks sin t with almost disturbance decoupling (Fig. 15)',
        'tracks, w = 0.1 sin t decoupled',
        f'eq. (266) (= eq. 248 with eps = 1, alpha1 = alpha2 = 52), x(0) = 0: abs(x1 - sin t) '
        f"peak after 5 s = {ex2['tracking_error_peak_after_5s']:.3g} "
        f"({ex2['tracking_error_peak_after_5s'] / ex2['noise_amplitude'] * 100:.0f} % of w's "
        f"amplitude); eq. (248)'s family: {_g(fam['0.1'])} (eps = 0.1), {_g(fam['0.01'])} "
        f'(eps = 0.01): proportional to eps^{p_ex2:.2f}',
        f"tracks: {_verdict(ex2['tracking_error_peak_after_5s'] < ex2['noise_amplitude'])}; "
        f'eq. (266) alone passes {passed:.0f} % of w (one eps cannot show "almost"); the eps '
        f'family: decoupling {_verdict(round(p_ex2, 2) > 0.0)}'))

    # The abstract's comparisons.
    rows.append((
        'Superior to the singular perturbation approach (abstract, Section 5)', 'superior',
        'the paper gives no singular-perturbation controller for either example, only the '
        'statement that the sufficient condition of its refs. [37, 38] fails for eq. (263); '
        'there is nothing to simulate against',
        'out of reach'))
    lq = s['lqr']
    rows.append((
        'Takes the place of LQR "without trial and error" (abstract)', 'no trial and error',
        'a statement about the design process, not a measurable property; the proposed design '
        'has free parameters too (eps, alpha, k) for which the paper states no procedure. For '
        "reference, the LQR baseline (Q = diag(100 I, 10 I), R = I: the package's choice): max "
        f"abs(theta - y) after 5 s = {_e(lq[c]['eta_peak_after_5s'])}, "
        f"{mcl['converged_fraction'] * 100:.1f} % of the Monte Carlo box",
        'cannot be tested'))
    rows.append((
        'Takes the place of the posture-energy approach in the swing-up space (abstract)',
        'replaces it',
        'the FLMA is fully actuated (4 torques, 4 joints): swing-up is a problem of '
        'underactuated arms; the paper runs no swing-up scenario and gives no posture-energy '
        'controller. (The Monte Carlo box includes hanging configurations.)',
        'out of reach'))
    return rows


# -- report ---------------------------------------------------------------------------------------

#: Scenario names as the report labels them.
SCENARIO_LABELS = {
    'fig2': 'proposed (eq. 163), eps = 0.01',
    'fig2_disturbed': 'proposed, eps = 0.01, sin t',
    'fig3': 'proposed, eps = 1',
    'fig3_disturbed': 'proposed, eps = 1, sin t',
    'fuzzy_paper': 'fuzzy, Section 5 (no g(q))',
    'fuzzy_paper_disturbed': 'fuzzy, Section 5, sin t',
    'fuzzy': 'fuzzy + g(q) (package)',
    'fuzzy_disturbed': 'fuzzy + g(q), sin t',
    'lqr': 'LQR (package)',
    'pd': 'computed-torque PD (package)',
    'sliding_mode': 'sliding mode, sign(sigma - y)',
    'sliding_mode_disturbed': 'sliding mode, sin t',
}

#: Where the package chooses what the paper leaves open (listed in REPORT.md).
CHOICES = (
    ('sampling', "The paper's law (eq. 163) is continuous-time and the paper names no sampling "
                 'rate. Every scenario runs twice: the continuous-time loop (the law evaluated '
                 'inside the integrator) and zero-order hold at the configured rate with the '
                 'exact sampled-data gain (1 - exp(-alpha T / eps)) / T.'),
    ('integrators', 'continuous: scipy solve_ivp LSODA (BDF when stiff: the sigma loop at eps = '
                    '0.01 has the time constant eps / alpha = 0.2 ms), rtol 1e-10, atol 1e-12, '
                    'samples every 0.1 ms (tested against the closed-form solution of the nominal'
                    ' loop and against Radau IIA); sampled: RK4 over each held period. The '
                    'sign-function law has no classical continuous-time solution (the integrator'
                    ' stalls on the switching surface): its "continuous" run is zero-order hold '
                    'at 0.1 ms.'),
    ('k(eps)', 'k = 20000 sqrt(eps) (eq. 203): the only value that reproduces the printed H12; '
               'Section 4 says 2000, whose constants are reported alongside.'),
    ('model', 'the dynamics are derived from the kinematics, not copied from eqs. (26)-(96), '
              'which carry typos (docs/model.md); I_i is isotropic.'),
    ('disturbance', 'sin t on the position rows x1, x3, as eqs. (111)-(112) print it.'),
    ('fuzzy', "Table 1's rules, min-max Mamdani, centroid (Section 5); seven triangular sets "
              'evenly spaced on [-1, 1] and the input/output scales e: 1 rad, de/dt: 2 rad/s, '
              'u: 100 N m are the package\'s (Figs. 8-10 give shapes, not ranges). "fuzzy_paper"'
              ' is Section 5 as printed; "fuzzy" adds g(q), the package\'s addition, because the'
              ' rule base alone cannot hold the arm against gravity.'),
    ('baselines', 'LQR (Q = diag(100 I, 10 I), R = I, linearized at the set point), computed-'
                  "torque PD (poles at -10) and a sliding-mode controller (u_v = y' - 5 sign("
                  "sigma - y): the paper's sigma and linearization with a sign switch; gain 5 "
                  "rad/s above the bound 1 of sin t on sigma') are not in the paper."),
    ('chattering', 'two measures, for every run: the RMS of the torque above 50 Hz (zero-phase '
                   '4th-order Butterworth high-pass; the averaged power of chattering of Boiko '
                   'and Fridman, IEEE TAC 2005, applied to the torque) and torque reversals per '
                   'second (sign changes of its increments), both over t >= 1 s. 50 Hz lies '
                   'above every closed-loop mode except the sigma loop at eps = 0.01 (5000 1/s),'
                   ' whose transient is over long before 1 s, and a decade below the 500 Hz '
                   'Nyquist frequency of the 1 kHz loop. Verdicts compare with the sliding-mode'
                   ' reference; no threshold decides them.'),
    ('uncertainty', "theta_un as plant masses and inertias 0.8 and 1.2 times the controller's "
                    '(lengths and centres of mass exact).'),
    ('Monte Carlo', "uniform states in theta in [-pi, pi]^4, theta' in [-5, 5]^4, nominal plant,"
                    ' no torque limit; converged: max abs(sigma - y) < 1e-3 and max abs(theta - '
                    'y) < 1e-2 at 10 s.'),
    ('settling', 'the time after which abs(sigma_i - y_i) stays within 2 % of its initial value.'),
    ('bounds', "the formulas' constants where Theorem 1's conditions hold, the printed T = 2, "
               'T2 = 1 where they fail (the paper prints constants for eps = 0.01 only); sup '
               'and integral of ||theta|| are taken along the run; ratios over t > 0 (at t0 the'
               ' Lyapunov bounds equal J(t0) by construction).'),
    ('MuJoCo FLMA', 'issue 12 names the plant (damping 0.5 N m s/rad, friction 0.5 N m, armature '
                    '0.05 kg m^2 on every joint, torques capped at 100 N m); the package runs it '
                    'on urdf/flma.urdf (the Section 2 arm; contacts off, its placeholder '
                    'position limits off) with MuJoCo RK4 at the control period, one step per '
                    "period, against the sampled controller of the model plant's runs (exact "
                    'gain, 1 kHz): an engine steps under zero-order hold, so MuJoCo has no '
                    'continuous-time run and is compared with the sampled loop. The torque in '
                    'the metrics is the applied one (the request capped); the request is '
                    'reported beside it. The effects and the limit are also run one at a time, '
                    'to tell their parts apart. "Survives" is the model-plant verdict\'s own '
                    'measure (the exponent p of max abs(sigma - y) after 5 s under sin t ~ eps^p'
                    ' from eps = 1 to 0.01, p > 0 at 2 decimals), computed on MuJoCo.'),
    ('arm7', 'the second arm tracks y_i = offset_i - amplitude_i cos(frequency_i t) (chosen by the'
             ' package inside every position and velocity limit; it starts at rest on y(0)) with'
             " the same law on Pinocchio's model of arm7 (fingers locked at 0 in the model and in"
             ' MuJoCo), alpha = 50, the exact gain at 1 kHz and target position (sigma_ref = y + '
             "y': the paper's sigma target would make theta a first-order lag of y, not track "
             "it). The MuJoCo plant has the URDF's <dynamics damping friction> (not in the "
             "controller's model), its effort limits and position limits; the model engine on the"
             " controller's own model is the reference without unmodelled effects."),
)


def _cell(value) -> str:
    return str(value).replace('|', '\\|')        # a norm's bars must not split the cell


def _table(header, rows) -> list:
    return (['| ' + ' | '.join(header) + ' |', '|' + ' --- |' * len(header)]
            + ['| ' + ' | '.join(_cell(x) for x in row) + ' |' for row in rows])


def scenario_rows(doc: dict) -> list:
    """Return the side-by-side scenario table (continuous and sampled)."""
    rows = []
    for name, s in doc['scenarios'].items():
        for block, loop in (('continuous', 'continuous'),
                            ('sampled', f"{1e-3 / doc['period']:g} kHz")):
            m = s[block]
            if name.startswith('sliding_mode') and block == 'continuous':
                loop = 'ZOH 0.1 ms'
            rows.append((SCENARIO_LABELS.get(name, name) if block == 'continuous' else '',
                         loop, _e(m['output_error_final']), _e(m['output_error_peak_after_5s']),
                         _e(m['eta_peak_after_5s']), _ms(m['settling_time']),
                         _g(m['norm_rate_fit']), f"{m['torque_peak']:.4g}",
                         _e(m['chattering']['hf_rms']),
                         _g(m['chattering']['reversals_per_s'], 4)))
    return _table(('scenario', 'loop', 'abs(sigma - y) at 10 s', 'after 5 s',
                   'abs(theta - y) after 5 s', 'sigma settling', 'rate of norm [1/s]',
                   'peak torque [N m]', 'torque > 50 Hz [N m RMS]', 'reversals [1/s]'), rows)


def uncertainty_rows(doc: dict) -> list:
    """Return the model-uncertainty table."""
    rows = []
    for factor, entry in sorted(doc['uncertainty'].items(), key=lambda kv: float(kv[0])):
        for case in ('nominal', 'disturbed'):
            for block in ('continuous', 'sampled'):
                m = entry[case][block]
                rows.append((f'{float(factor):g}', 'sin t' if case == 'disturbed' else 'none',
                             block, _e(m['output_error_final']),
                             _e(m['output_error_peak_after_5s']), _e(m['eta_peak_after_5s']),
                             _e(m['eta_final']), _g(m.get('theta_un_sup'), 4)))
    return _table(('mass factor', 'disturbance', 'loop', 'abs(sigma - y) at 10 s', 'after 5 s',
                   'abs(theta - y) after 5 s', 'at 10 s', 'sup ||theta_un||'), rows)


def bounds_rows(doc: dict) -> list:
    """Return the table of the largest measured/bound ratios."""
    rows = []
    for name, entry in doc['bounds'].items():
        for block in ('continuous', 'sampled'):
            x = entry[block]
            if x['constants'] is None:
                rows.append((name, block, x['note'], '', '', '', '', ''))
                continue
            r = x['max_ratio']
            rows.append((name, block, f"{x['constants']['source']}, T1 = "
                         f"{x['constants']['T1']:.3g}", _g(r['pointwise_A20'], 2),
                         _g(r['integral_A5'], 2), _g(r['norm_A26'], 2),
                         _g(r['lyapunov_A19'], 2), _g(r['lyapunov_216'], 2)))
    return _table(('run', 'loop', 'constants', 'pointwise A.20-21', 'integral A.5-6',
                   'norm A.26', 'J A.19', 'J (216)'), rows)


def theorem_rows(doc: dict) -> list:
    """Return Theorem 1's quantities for both k(eps)."""
    rows = []
    for key, label in (('paper_k', '20000 sqrt(eps)'), ('section4_k', '2000 sqrt(eps)')):
        block = doc['theorem'][key]
        for case in ('no_disturbance', 'paper_disturbance', 'eps_1_no_disturbance',
                     'eps_1_paper_disturbance'):
            t = block[case]
            rows.append((label, case.replace('_', ' '), f"{t['eps']:g}", f"{t['k']:g}",
                         f"{t['H11']:.4g}", f"{t['H12']:.4g}", f"{t['H22']:.5g}",
                         f"{t['T']:.4g}", f"{t['T1']:.3g}", f"{t['T2']:.3g}",
                         f"{t['delta_max']:g}", f"{t['rate']:.3g}", _g(t['radius']),
                         'hold' if t['conditions_met'] else 'fail'))
    return _table(('k', 'case', 'eps', 'k', 'H11', 'H12', 'H22', 'T', 'T1', 'T2', 'Dmax',
                   'rate (260)', 'radius (262)', 'conditions'), rows)


def _pct(fraction) -> str:
    if not fraction:
        return '0'
    return f'{fraction * 100:.2g} %' if fraction < 0.1 else f'{fraction * 100:.0f} %'


def mujoco_rows(doc: dict) -> list:
    """Return the MuJoCo FLMA runs beside the model plant's sampled runs, scenario by scenario."""
    mj = doc['mujoco']['flma']
    rows = []
    for name in MUJOCO_SCENARIOS:
        runs = [('model plant (1 kHz)', doc['scenarios'][name]['sampled'])]
        runs += [(mj['plants'][plant]['label'], entry[name])
                 for plant, entry in mj['runs'].items()]
        for i, (label, m) in enumerate(runs):
            requested = m.get('requested_torque_peak', m['torque_peak'])
            rows.append((SCENARIO_LABELS[name] if i == 0 else '', label,
                         _e(m['output_error_final']), _e(m['output_error_peak_after_5s']),
                         _e(m['eta_peak_after_5s']), _e(m['eta_final']),
                         _ms(m['settling_time']), _g(m['norm_rate_fit']),
                         f'{requested:.4g}', f"{m['torque_peak']:.4g}",
                         _pct(m.get('saturated_fraction')) + (
                             f" (until {_ms(m['last_saturated_s'])})"
                             if m.get('last_saturated_s') is not None else ''),
                         _e(m['chattering']['hf_rms']),
                         _g(m['chattering']['reversals_per_s'], 4)))
    return _table(('scenario', 'plant', 'abs(sigma - y) at 10 s', 'after 5 s',
                   'abs(theta - y) after 5 s', 'at 10 s', 'sigma settling', 'rate of norm [1/s]',
                   'requested peak torque [N m]', 'applied peak [N m]', 'capped',
                   'torque > 50 Hz [N m RMS]', 'reversals [1/s]'), rows)


def decoupling_rows(doc: dict) -> list:
    """Return the exponents of eps of the sigma and theta amplitudes on every plant."""
    mj = doc['mujoco']['flma']
    s = doc['scenarios']
    plants = [('model plant, continuous', {n: s[n]['continuous'] for n in MUJOCO_SCENARIOS}),
              ('model plant, 1 kHz', {n: s[n]['sampled'] for n in MUJOCO_SCENARIOS})]
    plants += [(mj['plants'][p]['label'], entry) for p, entry in mj['runs'].items()]
    sigma = 'output_error_peak_after_5s'
    rows = []
    for label, runs in plants:
        cells = [label]
        for small, large, key in (('fig2_disturbed', 'fig3_disturbed', sigma),
                                  ('fig2_disturbed', 'fig3_disturbed', 'eta_peak_after_5s'),
                                  ('fig2', 'fig3', sigma)):
            a, b = runs[large][key], runs[small][key]
            cells += [_e(a), _e(b), f'{math.log(b / a) / math.log(0.01):.2f}']
        if label == plants[0][0]:
            cells[-1] = 'noise (*)'      # e0 exp(-alpha t / eps) is below 1e-100 after 5 s
        rows.append(tuple(cells))
    return _table(('plant', 'sigma, sin t: eps = 1', 'eps = 0.01', 'p',
                   'theta, sin t: eps = 1', 'eps = 0.01', 'p',
                   'sigma, no disturbance: eps = 1', 'eps = 0.01', 'p'), rows)


def arm7_rows(doc: dict) -> list:
    """Return arm7's reference, limits and tracking errors, joint by joint."""
    a = doc['mujoco']['arm7']
    ref = a['reference']
    runs = a['runs']
    lower, upper = a['position_limits']
    rows = []
    for i, name in enumerate(a['joint_names']):
        limits = ('none' if lower[i] is None else f'{lower[i]:g} .. {upper[i]:g}')
        mj, mj1, mo = runs['mujoco']['0.01'], runs['mujoco']['1'], runs['model']['0.01']
        rows.append((
            name, a['joint_types'][i], limits,
            f"{ref['offset'][i]:g} - {ref['amplitude'][i]:g} cos({ref['frequency'][i]:g} t)",
            f"{a['reference_velocity_peak'][i]:.3g} / {a['velocity_limits'][i]:g}",
            f"{a['damping'][i]:g}, {a['friction'][i]:g}",
            f"{a['inertia_diagonal_at_start'][i]:.3g}",
            f"{mj['eta_max'][i]:.3g} ({_pct(mj['eta_max_relative'][i])})",
            f"{mj['eta_rms'][i]:.3g}", f"{mj['torque_peak'][i]:.3g} / {mj['effort_limit'][i]:g}",
            f"{mj1['eta_max'][i]:.3g} ({_pct(mj1['eta_max_relative'][i])})",
            f"{mo['eta_max'][i]:.2e}"))
    return _table(('joint', 'type', 'limits [rad or m]', 'reference y(t)',
                   "peak abs(y') / velocity limit", 'URDF damping, friction',
                   'D_ii at y(0) [kg m^2, kg]',
                   'MuJoCo eps = 0.01: max abs(theta - y) (of amplitude)', 'RMS',
                   'peak torque / limit', 'MuJoCo eps = 1: max abs(theta - y)',
                   'model engine eps = 0.01: max abs(theta - y)'), rows)


def mujoco_section(doc: dict) -> list:
    """Return REPORT.md's section on the MuJoCo plants (issue 12, part 3)."""
    mj, a = doc['mujoco']['flma'], doc['mujoco']['arm7']
    fx = mj['effects']
    lines = ['## Against a plant it does not know: MuJoCo (issue 12)', '',
             "The proposed controller of the sampled scenarios (its model the FLMA's closed "
             f"form, exact gain at {1e-3 / doc['period']:g} kHz) drives the FLMA simulated by "
             f"MuJoCo {doc['mujoco']['versions']['mujoco']} from {mj['urdf']}: the plant of issue "
             f"12 (damping {fx['damping']:g} N m s/rad, friction {fx['friction']:g} N m, armature "
             f"{fx['armature']:g} kg m^2 on every joint, torques capped at "
             f"{mj['effort_limit']:g} N m), and for comparison the same engine without them "
             '(it must equal the model plant), with the limit only and with the effects only. '
             "The metrics are the model plant's; the torque is the one MuJoCo applied, the "
             "request (the controller's torque before the cap) beside it. Saturation is part "
             'of what is measured.', '']
    lines += mujoco_rows(doc)
    lines += ['', '### Almost disturbance decoupling, measured as on the model plant', '']
    lines += decoupling_rows(doc)
    lines += ['', 'Max abs(sigma - y) and abs(theta - y) after 5 s (worst joint); p: the '
              'amplitude scales as eps^p from eps = 1 to 0.01 (p > 0: it vanishes as eps -> 0, '
              "the verdict's criterion). At 1 kHz the sampling floor T / (1 - exp(-alpha T / "
              'eps)) caps the sigma amplitude at eps = 0.01, on either plant. (*) The nominal '
              'continuous loop without disturbance has sigma - y = e0 exp(-alpha t / eps), below '
              '1e-100 after 5 s: its numbers are integration noise.', '']
    ref_runs = a['runs']
    worst = sorted(range(len(a['joint_names'])),
                   key=lambda i: -ref_runs['mujoco']['0.01']['eta_max_relative'][i])[:2]
    mj1 = ref_runs['mujoco']['0.01']
    gains = [(1.0 - math.exp(-a['alpha'] * a['period'] / eps)) / a['period'] for eps in (0.01, 1)]
    margins = [(v, i) for i, v in enumerate(mj1['position_margin_min']) if v is not None]
    closest = min(margins)
    lines += ['### arm7 tracking a sinusoid on MuJoCo', '',
              f"{a['urdf']}: {len(a['joint_names'])} controlled joints "
              f"({', '.join(sorted(set(a['joint_types'])))}), fingers locked at "
              f"{', '.join(f'{v:g}' for v in a['locked_positions'].values())} m. The same law "
              "(eq. 163) on Pinocchio's model of arm7, alpha = "
              f"{a['alpha']:g}, exact gain at {1e-3 / a['period']:g} kHz, target position; "
              "MuJoCo with the URDF's damping, friction, effort and position limits. 10 s from "
              'rest on y(0).', '']
    lines += arm7_rows(doc)
    lines += ['', 'On MuJoCo at eps = 0.01 the largest errors relative to the amplitude are on '
              + ' and '.join(f"{a['joint_names'][i]} ({_pct(mj1['eta_max_relative'][i])}, "
                             f"D_ii = {a['inertia_diagonal_at_start'][i]:.2g} "
                             f"{'kg' if a['joint_types'][i] == 'prismatic' else 'kg m^2'})"
                             for i in worst)
              + ": the law's restoring torque per unit of sigma error is D K (K the sigma gain),"
              ' so unmodelled damping and friction of a given size move a joint of small '
              "inertia furthest. The model engine (the controller's own model) shows what "
              f'sampling alone leaves; eps = 1 what a {gains[0] / gains[1]:.3g} times smaller '
              f'gain (K = {gains[1]:.3g} instead of {gains[0]:.4g} 1/s) leaves. '
              + ('No torque request reached an effort limit'
                 if not mj1['saturated_fraction'] else
                 f"Torque requests exceeded an effort limit {_pct(mj1['saturated_fraction'])} "
                 'of the time')
              + f'; the closest approach to a position limit: {closest[0]:.3g} '
              f"({a['joint_names'][closest[1]]}).", '']
    return lines


def write_report(out: Path, doc: dict, files: list):
    """Write REPORT.md (a function of ``doc`` and the figure names only)."""
    prov = doc.get('provenance', {})
    lines = ["# flma_ros: the paper's claims, measured", '',
             'Generated by `python -m flma_ros reproduce` (`make reproduce`) from commit '
             f"`{prov.get('commit')}`"
             + (' with uncommitted changes' if prov.get('code_modified') else '')
             + f"; Monte Carlo: {prov.get('monte_carlo')} states (sampled), "
             f"{prov.get('monte_carlo_continuous')} (continuous), seed {prov.get('seed')}. "
             'Scenarios: 10 s from x(0) of eq. (160), reference pi/6 for every joint, each '
             'run twice: **continuous** (the law of eq. 163 evaluated inside the integrator, '
             f"{doc['integrators']['continuous']}) and **sampled** "
             f"({doc['integrators']['sampled']}, the exact sampled-data gain; the printed gain "
             'diverges at this rate, see the sampled-data row). Every verdict below is computed '
             'from the numbers in results.json.', '',
             '## Verdicts', '']
    lines += _table(('claim', 'paper', 'measured', 'verdict'), claims(doc))
    lines += ['', '## What the package chooses where the paper is silent', '']
    lines += _table(('topic', 'choice'), CHOICES)
    lines += ['', '## Scenarios, continuous and sampled side by side', '']
    lines += scenario_rows(doc)
    lines += ['', 'Rate of norm: the fitted exponential rate of ||[e; eta]||, e = sigma - y, '
              "eta = theta - y (n/a when it does not decay). Without disturbance the theorem's "
              'radius is 0 (T1 = 0); under sin t the inside fraction uses the radius of the '
              'printed constants, 0.477.', '',
              '## Model uncertainty (proposed controller, eps = 0.01)', '']
    lines += uncertainty_rows(doc)
    lines += ['', 'Mass factor 1 is the nominal plant (scenarios fig2, fig2_disturbed). '
              "theta_un = plant q'' - model q'' under the applied torque.", '']
    lines += mujoco_section(doc)
    lines += ["## Bounds of Theorem 1's proof: largest measured / bound over t > 0", '']
    lines += bounds_rows(doc)
    lines += ['', 'Pointwise: abs(sigma_i - y_i) against eqs. (A.20)-(A.21); integral: '
              'int (sigma_i - y_i)^2 against eqs. (A.5)-(A.6); norm: ||[e; eta]||^2 against '
              'eq. (A.26); J: J_lin+non = sum eta^2 + k sum P e^2 / 2 against (A.19) and against'
              ' eq. (216) integrated (J(t) <= J0 exp(-T t) + T1 (1 - exp(-T t)) / T). A ratio '
              'above 1 is a violation.', '',
              '## Theorem 1 from its formulas, for both k(eps)', '']
    lines += theorem_rows(doc)
    sd = doc['sampled_data']
    ex2 = doc['example2']
    lines += ['', '## Sampled data', '',
              f"- printed gain alpha/eps = {sd['continuous']['gain']:g} 1/s at T = "
              f"{sd['period'] * 1e3:g} ms: K T = {sd['continuous']['loop_gain']:g}, spectral "
              f"radius {sd['continuous']['spectral_radius']:g}: diverged "
              f"(x100 after {_ms(sd['continuous_error_x100_after_s'])})",
              f"- stable below T = 2 eps/alpha = {sd['max_stable_period'] * 1e3:g} ms "
              f"(one period of delay: {sd['max_stable_period_one_delay'] * 1e3:g} ms); at 0.9 "
              'and 1.1 times the limit: final error '
              f"{_e(sd['probes_at_limit']['0.9']['error_final'])}"
              f" and {_e(sd['probes_at_limit']['1.1']['error_final'])} after 0.2 s",
              f"- exact gain {sd['exact']['gain']:.5g} 1/s, K T = {sd['exact']['loop_gain']:.4g},"
              f" pole {sd['exact']['spectral_radius']:.4g} = exp(-alpha T / eps)", '',
              '## Example 2 (eqs. 263-266) and its eps family (eq. 248)', '',
              *_table(('eps', 'gains k1, k2', 'abs(x1 - sin t), peak over 10-20 s'),
                      [(f"{x['eps']:g}", ', '.join(f'{g:g}' for g in x['gains']),
                        _e(x['amplitude_after_10s'], 3)) for x in ex2['eps_family']]),
              '', 'eps = 1 is eq. (266). Linear error dynamics predict 0.1 |(k2 + j) / (k1 - 1 + '
              'k2 j)|: 0.0714, 0.00995, 0.00100.', '',
              '## Figures', ''] + [f'![{f}]({f})' for f in files]
    (out / 'REPORT.md').write_text('\n'.join(lines) + '\n')


README_BEGIN = '<!-- reproduce:begin (generated from docs/results/results.json) -->'
README_END = '<!-- reproduce:end -->'


def readme_table(doc: dict) -> str:
    """Return the README's results block: the verdict table, generated from ``doc``."""
    rows = [(claim, measured, f'**{verdict}**') for claim, _, measured, verdict in claims(doc)]
    return '\n'.join([README_BEGIN, *_table(('claim of the paper', 'measured', 'verdict'), rows),
                      README_END])


def update_readme(path: Path, doc: dict) -> bool:
    """Replace the README's results block; return whether the file changed."""
    text = path.read_text()
    start, end = text.find(README_BEGIN), text.find(README_END)
    if start < 0 or end < start:
        raise ValueError(f'{path} has no {README_BEGIN!r} ... {README_END!r} block')
    new = text[:start] + readme_table(doc) + text[end + len(README_END):]
    if new != text:
        path.write_text(new)
    return new != text


# -- figures --------------------------------------------------------------------------------------

#: Line styles that keep coinciding joints visible: wide translucent under narrow dashed.
JOINT_STYLES = ({'ls': '-', 'lw': 3.2, 'alpha': 0.45}, {'ls': '--', 'lw': 2.0},
                {'ls': '-.', 'lw': 1.4}, {'ls': ':', 'lw': 1.4})
JOINT_COLORS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:red')


def _coincide_note(values) -> str:
    """Return which joints' curves coincide (to 1e-9), for a title."""
    groups, seen = [], set()
    for i in range(values.shape[1]):
        if i in seen:
            continue
        same = [j for j in range(values.shape[1])
                if np.max(np.abs(values[:, j] - values[:, i])) < 1e-9]
        seen.update(same)
        if len(same) > 1:
            groups.append(', '.join(str(j + 1) for j in same))
    return f"joints {'; '.join(groups)} coincide" if groups else ''


def write_figures(out: Path, scenarios: dict, ex2, radius_name='fig2_disturbed', doc=None,
                  uncertainty=None, ex2_family=None, mujoco=None, arm7=None):
    """Write the PNG figures of the scenarios given; return their file names."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    files = []

    def save(fig, name, **kwargs):
        fig.savefig(out / name, dpi=110, bbox_inches='tight', **kwargs)
        plt.close(fig)
        files.append(name)

    def have(*names):
        return all(n in scenarios for n in names)

    y_label = r'$y_{track} = \pi/6$'
    for fig_name, names, early in (('fig2_outputs_eps0.01.png', ('fig2', 'fig2_disturbed'), 0.02),
                                   ('fig3_outputs_eps1.png', ('fig3', 'fig3_disturbed'), 0.5)):
        if not have(*names):
            continue
        eps = SCENARIOS[names[0]][1]
        fig, axes = plt.subplots(2, 2, figsize=(12, 7.5))
        for row, name in enumerate(names):
            res_c, res_s = scenarios[name][0]['continuous'], scenarios[name][0]['sampled']
            ax_q, ax_s = axes[row]
            for j in range(4):
                style = dict(JOINT_STYLES[j], color=JOINT_COLORS[j])
                ax_q.plot(res_c.t, res_c.q[:, j], label=fr'$\theta_{j + 1}$, continuous', **style)
                ax_q.plot(res_s.t, res_s.q[:, j], color='k', lw=0.6, ls=(0, (1, 3)),
                          label='1 kHz (all joints)' if j == 0 else None)
                window = res_c.t <= early
                ax_s.plot(res_c.t[window] * 1e3, res_c.output[window, j],
                          label=fr'$\sigma_{j + 1}$, continuous', **style)
                window = res_s.t <= early
                every = max(1, int(window.sum()) // 25)
                shown = f' (every {every}th shown)' if every > 1 else ''
                ax_s.plot(res_s.t[window] * 1e3, res_s.output[window, j], 'k.', ms=3,
                          markevery=every, label=None if j else '1 kHz samples' + shown)
            for ax in (ax_q, ax_s):
                ax.axhline(math.pi / 6, color='k', ls='-.', lw=0.8, label=y_label)
                ax.set_ylabel('[rad]' if ax is ax_q else r'$\sigma = \theta + \dot\theta$ '
                              '[rad + rad/s]')
                ax.grid(alpha=0.3)
            ax_q.set_xlabel('t [s]')
            ax_s.set_xlabel('t [ms]')
            tag = 'under sin t (eqs. 111-112)' if SCENARIOS[name][2] else 'no disturbance'
            ax_q.set_title(f'joint angles, eps = {eps:g}, {tag}\n({_coincide_note(res_c.q)})',
                           fontsize=9)
            ax_s.set_title(f'outputs sigma_i, first {early * 1e3:g} ms, eps = {eps:g}, {tag}\n'
                           f'({_coincide_note(res_c.output[res_c.t <= early])})', fontsize=9)
        legend = {}
        for ax in axes[0]:
            for handle, label in zip(*ax.get_legend_handles_labels()):
                legend.setdefault(label, handle)
        fig.legend(legend.values(), legend.keys(), loc='lower center', ncol=6, fontsize=8,
                   bbox_to_anchor=(0.5, -0.05))
        fig.suptitle(f'Fig. {2 if eps == 0.01 else 3} reproduced: outputs of the proposed '
                     f'controller (eq. 163), eps = {eps:g}, x(0) of eq. (160)')
        fig.tight_layout()
        save(fig, fig_name)

    if have('fig2', radius_name) and doc is not None:
        s = doc['scenarios'][radius_name]
        r262, r26 = s['attractor_radius'], s['attractor_radius_A26']
        res = scenarios[radius_name][0]['continuous']
        e = metrics.output_error(res.q, res.qd, res.reference_position)
        eta = metrics.position_error(res.q, res.reference_position)
        ne, neta = np.linalg.norm(e, axis=1), np.linalg.norm(eta, axis=1)
        enter = metrics.entry_time(res.t, np.hypot(ne, neta), r262)
        enter = enter if math.isfinite(enter) else 1.0
        phases = ((res.t < enter, f'before entering (t < {enter:.2f} s)', 'tab:red'),
                  ((res.t >= enter) & (res.t < enter + 0.5), 'on entering (next 0.5 s)',
                   'tab:orange'),
                  (res.t >= enter + 0.5, 'after entering', 'tab:blue'))
        fig, axes = plt.subplots(1, 2, figsize=(13, 5.8))
        for ax, log in zip(axes, (False, True)):
            x = np.geomspace(1e-6, 1.0, 400) if log else np.linspace(0.0, 1.0, 400)
            for radius, label, ls in ((r262, f'ball of eq. (262), r = {r262:.3f}', '--'),
                                      (r26, 'ball of eq. (A.26), r sqrt(Dmax/Dmin) = '
                                            f'{r26:.3f}', ':')):
                ax.plot(radius * x, radius * np.sqrt(1.0 - x * x), 'k', ls=ls, label=label)
            for mask, label, color in phases:
                ax.plot(np.maximum(ne[mask], 1e-6), neta[mask], '.', ms=2, color=color,
                        label=label)
            ax.plot(ne[0], neta[0], 'ks', ms=6, label='x(0) of eq. (160)')
            ax.set_xlabel(r'$\|\bar e_{track}\| = \|\sigma - y\|$ [rad + rad/s]'
                          + (' (log scale)' if log else ''))
            ax.set_ylabel(r'$\|\eta\| = \|\theta - y\|$ [rad]')
            ax.set_ylim(0.0, 1.7)
            ax.grid(alpha=0.3, which='both')
            if log:
                ax.set_xscale('log')
                ax.set_xlim(1e-6, 2.0)
                ax.set_title('the same with a log scale on ||e||, to show the motion\n'
                             'after the 1 ms sigma transient (same ball boundaries)', fontsize=9)
            else:
                ax.set_aspect('equal')
                ax.set_xlim(0.0, 1.7)
                ax.set_title("Figs. 4-6 in the attractor's space (eq. A.23): balls\n"
                             '||e||^2 + ||eta||^2 <= r^2; eps = 0.01, sin t, continuous',
                             fontsize=9)
        legend = axes[1].legend(fontsize=8, loc='center left', bbox_to_anchor=(1.01, 0.5))
        for handle in getattr(legend, 'legend_handles', None) or legend.legendHandles:
            if hasattr(handle, 'set_markersize'):
                handle.set_markersize(6)
        fig.tight_layout()
        save(fig, 'fig4_6_attractor.png')

        fig, ax = plt.subplots(figsize=(8, 4.5))
        for name, color in (('fig2', 'tab:green'), (radius_name, 'tab:blue')):
            for block, style in (('sampled', {'lw': 4.0, 'alpha': 0.35}),
                                 ('continuous', {'lw': 1.2})):
                res = scenarios[name][0][block]
                norm = metrics.error_norm(
                    metrics.output_error(res.q, res.qd, res.reference_position),
                    metrics.position_error(res.q, res.reference_position))
                ax.semilogy(res.t, norm, color=color, **style,
                            label=f'{SCENARIO_LABELS[name]}, '
                                  f"{'continuous' if block == 'continuous' else '1 kHz (wide)'}")
        ax.axhline(r262, color='k', ls='--', lw=0.8, label=f'radius of eq. (262): {r262:.3f}')
        ax.axhline(r26, color='k', ls=':', lw=0.8, label=f'radius of eq. (A.26): {r26:.3f}')
        ax.set_xlabel('t [s]')
        ax.set_ylabel(r'$\|[\sigma - y;\ \theta - y]\|$ (rad and rad/s, mixed as in eq. A.23)',
                      fontsize=8)
        ax.set_title('Distance to the attractor centre (eq. A.23), eps = 0.01\n'
                     '(continuous and 1 kHz coincide at this scale)', fontsize=10)
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=7, loc='center left', bbox_to_anchor=(1.01, 0.5))
        save(fig, 'attractor_norm.png')

    compare = [('fig2', 'continuous', 'proposed (eq. 163), continuous', 'k', '-', 1.2),
               ('fig2', 'sampled', 'proposed (eq. 163), 1 kHz', 'tab:gray', '--', 1.5),
               ('fuzzy_paper', 'continuous', 'fuzzy, Section 5 (no g(q))', 'tab:red', '-', 1.5),
               ('fuzzy', 'continuous', 'fuzzy + g(q) (package)', 'tab:orange', '-.', 1.2),
               ('lqr', 'continuous', 'LQR (package)', 'tab:green', '-', 1.0),
               ('pd', 'continuous', 'computed-torque PD (package)', 'tab:purple', ':', 1.2),
               ('sliding_mode', 'sampled', 'sliding mode, 1 kHz', 'tab:cyan', '-', 0.6)]
    compare = [c for c in compare if c[0] in scenarios]
    if have('fig2'):
        for j in range(4):
            fig, ax = plt.subplots(figsize=(9, 4.5))
            for name, block, label, color, ls, lw in compare:
                res = scenarios[name][0][block]
                err = np.abs(res.output[:, j] - res.reference_position[:, j])
                ax.semilogy(res.t, np.maximum(err, 1e-17), color=color, ls=ls, lw=lw,
                            label=label)
            ax.set_ylim(1e-17, 10.0)
            ax.set_xlabel('t [s]')
            ax.set_ylabel(fr'$|\sigma_{j + 1} - y_{j + 1}|$ [rad + rad/s] (floor 1e-17)')
            ax.set_title(f'Fig. {11 + j} reproduced: output tracking error of output {j + 1}, no '
                         "disturbance\n(the continuous proposed loop reaches the integrator's "
                         'noise floor, 1e-16 to 1e-12, within 10 ms)', fontsize=9)
            ax.grid(alpha=0.3, which='both')
            ax.legend(fontsize=7, loc='center left', bbox_to_anchor=(1.01, 0.5))
            save(fig, f'fig{11 + j}_error_output{j + 1}.png')

    if have('fig2', 'sliding_mode') and doc is not None:
        fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
        ax = axes[0]
        for name, block, label, color in (
                ('sliding_mode', 'continuous', 'sliding mode, ZOH 0.1 ms', 'tab:cyan'),
                ('sliding_mode', 'sampled', 'sliding mode, 1 kHz', 'tab:blue'),
                ('fig2', 'continuous', 'proposed, continuous', 'k'),
                ('fig2', 'sampled', 'proposed, 1 kHz (coincides)', 'tab:gray')):
            res = scenarios[name][0][block]
            window = (res.t >= 5.0) & (res.t <= 5.02)
            ax.step(res.t[window] * 1e3 - 5000.0, res.tau[window, 1], where='post', color=color,
                    lw=2.5 if label.endswith('continuous') else 0.9,
                    ls='--' if 'coincides' in label else '-', label=label)
        ax.set_xlabel('t - 5 s [ms]')
        ax.set_ylabel(r'$\tau_2$ [N m]')
        ax.set_title('joint-2 torque over 20 ms (no disturbance)', fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        names = [n for n in SCENARIOS if n in doc['scenarios']]
        x = np.arange(len(names))
        for ax, key, ylabel in ((axes[1], 'hf_rms', 'torque above 50 Hz after 1 s [N m RMS]'),
                                (axes[2], 'reversals_per_s', 'torque reversals after 1 s [1/s]')):
            for offset, block, color in ((-0.2, 'continuous', 'tab:blue'),
                                         (0.2, 'sampled', 'tab:orange')):
                values = [max(doc['scenarios'][n][block]['chattering'][key], 1e-14)
                          for n in names]
                ax.bar(x + offset, values, width=0.4, color=color,
                       label='continuous (sliding mode: ZOH 0.1 ms)' if block == 'continuous'
                       else '1 kHz')
            ax.set_yscale('log')
            ax.set_xticks(x)
            ax.set_xticklabels([SCENARIO_LABELS[n] for n in names], rotation=70, ha='right',
                               fontsize=7)
            ax.set_ylabel(ylabel, fontsize=8)
            ax.grid(alpha=0.3, axis='y')
            ax.legend(fontsize=7)
        axes[1].set_title('chattering: high-frequency torque (worst joint; 1e-14 = none)',
                          fontsize=9)
        axes[2].set_title('chattering: sign changes of the torque increments', fontsize=9)
        fig.tight_layout()
        save(fig, 'chattering.png')

    if uncertainty is not None and have('fig2'):
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
        runs = [('1', scenarios['fig2'][0])]
        runs += [(f, entry['nominal'][0]) for f, (_, entry) in uncertainty.items()]
        colors = {'1': 'k', '0.8': 'tab:green', '1.2': 'tab:purple'}
        widths = {'1': 1.0, '0.8': 3.5, '1.2': 1.2}
        for factor, results in runs:
            for block, ls in (('continuous', '-'), ('sampled', '--')):
                res = results[block]
                e = np.abs(res.output - res.reference_position).max(axis=1)
                eta = np.abs(res.q - res.reference_position).max(axis=1)
                label = f"masses x{float(factor):g}, {'continuous' if ls == '-' else '1 kHz'}"
                style = {'ls': ls, 'color': colors[factor], 'lw': widths[factor],
                         'alpha': 0.5 if factor == '0.8' else 1.0, 'label': label}
                axes[0].semilogy(res.t, np.maximum(e, 1e-17), **style)
                axes[1].semilogy(res.t, np.maximum(eta, 1e-17), **style)
        for ax, what in ((axes[0], r'$\max_i |\sigma_i - y_i|$ [rad + rad/s]'),
                         (axes[1], r'$\max_i |\theta_i - y_i|$ [rad]')):
            ax.set_xlabel('t [s]')
            ax.set_ylabel(what)
            ax.grid(alpha=0.3, which='both')
        axes[0].set_ylim(1e-17, 10.0)
        axes[1].legend(fontsize=7, loc='center left', bbox_to_anchor=(1.01, 0.5))
        fig.suptitle('Model uncertainty theta_un: plant masses and inertias scaled, controller '
                     'nominal (eps = 0.01, no disturbance)\nx0.8 (wide) and x1.2 nearly '
                     'coincide: offsets of equal size and opposite sign', fontsize=10)
        fig.tight_layout()
        save(fig, 'uncertainty.png')

    if have('fig2', 'fig2_disturbed') and doc is not None:
        from flma_ros.theory.theorem1 import BoundConstants as _BC
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
        for ax, name in zip(axes, ('fig2', 'fig2_disturbed')):
            res = scenarios[name][0]['continuous']
            entry = doc['bounds'][name]['continuous']
            c = _BC(**entry['constants'])
            e = metrics.output_error(res.q, res.qd, res.reference_position)
            eta = metrics.position_error(res.q, res.reference_position)
            j = flma_lyapunov(e, eta, c.k, doc['alpha'])
            noise = (res.t - 0.5 * np.sin(2.0 * res.t)) if SCENARIOS[name][2] else None
            rhs = appendix_bounds(c, res.t, float(j[0]),
                                  float(np.square(metrics.error_norm(e, eta))[0]), noise)
            ax.semilogy(res.t, np.abs(e).max(axis=1), 'k',
                        label=r'measured $\max_i|\sigma_i - y_i|$')
            ax.semilogy(res.t, rhs['pointwise_A20'], 'k--', label='its bound (A.20)-(A.21)')
            ax.semilogy(res.t, j, 'tab:blue', label=r'measured $J_{lin+non}$')
            ax.semilogy(res.t, rhs['lyapunov_A19'], color='tab:blue', ls='--', label='(A.19)')
            ax.semilogy(res.t, rhs['lyapunov_216'], color='tab:blue', ls=':',
                        label='(216) integrated')
            ax.set_xlabel('t [s]')
            ax.set_ylabel('error [rad + rad/s]; J')
            ax.set_ylim(1e-18, 100.0)
            ax.grid(alpha=0.3, which='both')
            ax.set_title(f'{SCENARIO_LABELS[name]}, continuous\nconstants: {c.source}',
                         fontsize=9)
        axes[1].legend(fontsize=7, loc='center left', bbox_to_anchor=(1.01, 0.5))
        fig.tight_layout()
        save(fig, 'bounds.png')

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    axes[0].plot(ex2.t, ex2.x[:, 0], label=r'$y = x_1$, eq. (266)')
    axes[0].plot(ex2.t, ex2.reference, 'k--', label=r'$y_{track} = \sin t$')
    axes[0].set_xlabel('t [s]')
    axes[0].set_ylabel('[rad]')
    axes[0].set_title('Fig. 15 reproduced: Example 2, w = 0.1 sin t, x(0) = 0', fontsize=9)
    axes[0].legend(fontsize=8)
    axes[0].grid(alpha=0.3)
    for eps, run in (ex2_family or {}).items():
        axes[1].semilogy(run.t, np.maximum(np.abs(run.tracking_error), 1e-17),
                         label=f'eps = {eps:g}' + (' (eq. 266)' if eps == 1.0 else ''))
    axes[1].set_xlabel('t [s]')
    axes[1].set_ylabel(r'$|x_1 - \sin t|$')
    axes[1].set_title("tracking error of eq. (248)'s family, k1 = 52/eps^2, k2 = 52/eps",
                      fontsize=9)
    axes[1].grid(alpha=0.3, which='both')
    if ex2_family:
        axes[1].legend(fontsize=8)
    fig.tight_layout()
    save(fig, 'fig15_example2.png')
    if mujoco:
        styles = {'model': ('model plant (1 kHz)', 'k', '-', 4.0, 0.3),
                  'plain': (MUJOCO_PLANTS['plain'][0] + ' (coincides)', 'tab:gray', '--', 1.2, 1),
                  'limit': (MUJOCO_PLANTS['limit'][0], 'tab:blue', '-', 1.0, 1),
                  'effects': (MUJOCO_PLANTS['effects'][0], 'tab:orange', '-', 2.5, 0.6),
                  'effects_limit': (MUJOCO_PLANTS['effects_limit'][0], 'tab:red', ':', 1.6, 1)}
        runs = {plant: {name: res for name, (res, _) in entry.items()}
                for plant, entry in mujoco.items()}
        runs['model'] = {name: entry[0]['sampled'] for name, entry in scenarios.items()
                         if name in MUJOCO_SCENARIOS}
        fig, axes = plt.subplots(2, 2, figsize=(13, 8), sharex=True)
        for ax, name in zip(axes.flat, MUJOCO_SCENARIOS):
            for plant in ('model', *MUJOCO_PLANTS):
                res = runs.get(plant, {}).get(name)
                if res is None:
                    continue
                label, color, ls, lw, alpha = styles[plant]
                err = np.abs(res.output - res.reference_position).max(axis=1)
                ax.semilogy(res.t, np.maximum(err, 1e-17), color=color, ls=ls, lw=lw,
                            alpha=alpha, label=label)
            ax.set_ylim(1e-13, 10.0)
            ax.set_title(SCENARIO_LABELS[name], fontsize=9)
            ax.set_ylabel(r'$\max_i |\sigma_i - y_i|$ [rad + rad/s]', fontsize=8)
            ax.grid(alpha=0.3, which='both')
        for ax in axes[1]:
            ax.set_xlabel('t [s]')
        handles, labels = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, labels, loc='lower center', ncol=3, fontsize=8,
                   bbox_to_anchor=(0.5, -0.04))
        fig.suptitle('The proposed controller (exact gain, 1 kHz) against MuJoCo: damping 0.5, '
                     'friction 0.5 N m, armature 0.05, torques capped at 100 N m', fontsize=10)
        fig.tight_layout()
        save(fig, 'mujoco_flma.png')

        fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
        for ax, name in zip(axes[:2], ('fig2', 'fig3')):
            res = runs.get('effects_limit', {}).get(name)
            if res is None:
                continue
            window = res.t <= (0.1 if name == 'fig2' else 0.2)
            summary = mujoco['effects_limit'][name][1]
            for j in range(4):
                ax.step(res.t[window] * 1e3, res.tau[window, j], where='post',
                        color=JOINT_COLORS[j], label=fr'$\tau_{j + 1}$ applied (requested peak '
                        f"{summary['requested_torque_peak_per_joint'][j]:.4g})")
            ax.axhline(MUJOCO_EFFORT_LIMIT, color='k', ls='--', lw=0.8, label='limit')
            ax.axhline(-MUJOCO_EFFORT_LIMIT, color='k', ls='--', lw=0.8)
            ax.set_xlabel('t [ms]')
            ax.set_ylabel('[N m]')
            ax.set_title(f'{SCENARIO_LABELS[name]}: applied torque, effects + limit', fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc='center right')
        ax = axes[2]
        for plant in ('model', 'effects', 'effects_limit'):
            for name, ls in (('fig2', '-'), ('fig3', '--')):
                res = runs.get(plant, {}).get(name)
                if res is None:
                    continue
                label, color, _, lw, alpha = styles[plant]
                eta = np.abs(res.q - res.reference_position).max(axis=1)
                ax.semilogy(res.t, np.maximum(eta, 1e-17), color=color, ls=ls,
                            lw=min(lw, 2.0), alpha=alpha,
                            label=f'{label}, eps = {SCENARIOS[name][1]:g}')
        ax.set_xlabel('t [s]')
        ax.set_ylabel(r'$\max_i |\theta_i - y_i|$ [rad]')
        ax.set_title('no disturbance: friction holds theta off y (eps = 1 most)', fontsize=9)
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=6)
        fig.tight_layout()
        save(fig, 'mujoco_flma_torque.png')

    if arm7:
        names = ARM7_JOINTS
        fig, axes = plt.subplots(2, 4, figsize=(16, 7.5))
        lines = (('mujoco', '0.01', 'MuJoCo, eps = 0.01', 'tab:red', '-', 1.4),
                 ('mujoco', '1', 'MuJoCo, eps = 1', 'tab:blue', '-', 1.0),
                 ('model', '0.01', 'model engine, eps = 0.01', 'tab:gray', '--', 1.0))
        for j, ax in enumerate(axes.flat[:len(names)]):
            shown = False
            for plant, eps, label, color, ls, lw in lines:
                if eps not in arm7.get(plant, {}):
                    continue
                res = arm7[plant][eps][0]
                if not shown:
                    ax.plot(res.t, res.reference_position[:, j], 'k', lw=3.5, alpha=0.25,
                            label='reference y')
                    shown = True
                ax.plot(res.t, res.q[:, j], color=color, ls=ls, lw=lw, label=label)
            ax.set_title(names[j], fontsize=9)
            ax.set_xlabel('t [s]')
            ax.set_ylabel('[m]' if j == 1 else '[rad]')
            ax.grid(alpha=0.3)
        ax = axes.flat[len(names)]
        if '0.01' in arm7.get('mujoco', {}):
            res = arm7['mujoco']['0.01'][0]
            for j in range(len(names)):
                ax.semilogy(res.t, np.maximum(np.abs(res.q[:, j] - res.reference_position[:, j]),
                                              1e-12), lw=0.9, label=names[j])
            ax.set_ylim(1e-7, 1.0)
            ax.set_title('MuJoCo, eps = 0.01: abs(theta - y)', fontsize=9)
            ax.set_xlabel('t [s]')
            ax.grid(alpha=0.3, which='both')
            ax.legend(fontsize=6, ncol=2)
        handles, labels = axes.flat[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc='lower center', ncol=4, fontsize=8,
                   bbox_to_anchor=(0.5, -0.03))
        fig.suptitle("arm7 (7 joints, fingers locked) on MuJoCo with the URDF's damping and "
                     "friction: the proposed law on Pinocchio's model, target position, exact "
                     'gain at 1 kHz', fontsize=10)
        fig.tight_layout()
        save(fig, 'mujoco_arm7.png')
    return files


# -- command line ---------------------------------------------------------------------------------

def _parser():
    parser = ArgumentParser(prog='reproduce', description=__doc__.strip().splitlines()[0])
    parser.add_argument('--json', action='store_true', help='print one JSON document to stdout')
    parser.add_argument('--out', default='reproduce_out',
                        help='folder for the figures and REPORT.md (default: reproduce_out)')
    parser.add_argument('--params-file', default=None, help='parameter file (default: packaged)')
    parser.add_argument('--monte-carlo', type=int, default=1000, metavar='N',
                        help='initial states for the sampled Monte Carlo test (default: 1000)')
    parser.add_argument('--monte-carlo-continuous', type=int, default=20, metavar='N',
                        help='initial states run in continuous time (default: 20)')
    parser.add_argument('--seed', type=int, default=2026, help='Monte Carlo seed (default: 2026)')
    parser.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    parser.add_argument('--readme', default=None, metavar='FILE',
                        help='also rewrite the results block of this README')
    return parser


def main(argv=None) -> int:
    """Run ``reproduce``."""
    args = _parser().parse_args(argv)
    try:
        if args.monte_carlo < 1:
            raise ValueError(f'--monte-carlo must be at least 1, got {args.monte_carlo}')
        if args.monte_carlo_continuous < 0:
            raise ValueError('--monte-carlo-continuous must be at least 0, got '
                             f'{args.monte_carlo_continuous}')
        if args.readme is not None:
            text = Path(args.readme).read_text()
            if README_BEGIN not in text or README_END not in text:
                raise ValueError(f'{args.readme} has no results block ({README_BEGIN})')
        setup = Setup(args.params_file)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f'reproduce: {exc}', file=sys.stderr)
        return 2
    doc, raw = build(setup, args.monte_carlo, args.seed, args.monte_carlo_continuous)
    files = [] if args.no_figures else write_figures(
        out, raw['scenarios'], raw['example2'], doc=doc, uncertainty=raw['uncertainty'],
        ex2_family=raw['example2_family'], mujoco=raw['mujoco'], arm7=raw['arm7'])
    write_report(out, doc, files)
    (out / 'results.json').write_text(json.dumps(doc, indent=2) + '\n')
    if args.readme is not None:
        update_readme(Path(args.readme), doc)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        for claim, _, measured, verdict in claims(doc):
            print(f'- {claim}: {verdict}')
        print(f'report: {out / "REPORT.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
