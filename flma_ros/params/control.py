"""
The control law's parameters (``controller.*``) and the controller node's own.

The method, eps, alpha, the reference and each baseline's gains; what the
controller node does besides the law (``commanding``: delay, watchdog;
``trajectory``: the start and the tolerances of trajectories; its lifecycle).
"""

from dataclasses import dataclass
from typing import ClassVar

from flma_ros.params.spec import Group, group, param, SettingsError


@dataclass(frozen=True)
class ReferenceSettings(Group):
    """y_track(t), Section 3: a set point, a sinusoid or a sampled trajectory."""

    PREFIX: ClassVar[str] = 'controller.reference.'

    type: str = param(  # noqa: A003 - the parameter's name
        'str', 'constant (value), sinusoid (offset + amplitude sin(frequency t + phase)) or '
        'sampled (cubic spline through times and positions)',
        choices=('constant', 'sinusoid', 'sampled'))
    value: tuple = param('floats', 'set point per joint (one value: every joint)', 'rad')
    amplitude: tuple = param('floats', 'sinusoid amplitude per joint', 'rad')
    frequency: tuple = param('floats', 'sinusoid angular frequency per joint', 'rad/s')
    phase: tuple = param('floats', 'sinusoid phase per joint', 'rad')
    offset: tuple = param('floats', 'sinusoid offset per joint', 'rad')
    times: tuple = param('floats', 'sample times of a sampled reference, increasing', 's')
    positions: tuple = param('floats', 'sampled positions, row by row: len(times) rows of one '
                             'entry per joint', 'rad')


def _resolution(name: str, value: int) -> int:
    if value < 7 or (value - 1) % 6:
        raise SettingsError(f'{name} must be 6 k + 1 (>= 7) so that every set peak lies on the '
                            f'output universe, got {value}')
    return value


@dataclass(frozen=True)
class FuzzySettings(Group):
    """The fuzzy PD baseline (Section 5)."""

    PREFIX: ClassVar[str] = 'controller.fuzzy.'

    error_scale: tuple = param('floats', 'position error mapped to 1 on the input universe, '
                               'per joint', 'rad', minimum=0.0, exclusive_minimum=True)
    rate_scale: tuple = param('floats', 'velocity error mapped to 1, per joint', 'rad/s',
                              minimum=0.0, exclusive_minimum=True)
    torque_scale: tuple = param('floats', 'torque of output 1, per joint', 'N m', minimum=0.0,
                                exclusive_minimum=True)
    gravity_compensation: bool = param('bool', "add g(q) to the fuzzy torque (the package's "
                                       'choice; the paper does not)')
    resolution: int = param('int', 'samples of the output universe', minimum=7,
                            check=_resolution, constraint='6 k + 1')


@dataclass(frozen=True)
class LqrSettings(Group):
    """The LQR baseline, linearised at the reference's initial value."""

    PREFIX: ClassVar[str] = 'controller.lqr.'

    position_weight: float = param('float', 'Q weight of each position error', minimum=0.0,
                                   exclusive_minimum=True)
    velocity_weight: float = param('float', 'Q weight of each velocity error', minimum=0.0,
                                   exclusive_minimum=True)
    effort_weight: float = param('float', 'R weight of each torque', minimum=0.0,
                                 exclusive_minimum=True)


@dataclass(frozen=True)
class PdSettings(Group):
    """The computed-torque PD baseline."""

    PREFIX: ClassVar[str] = 'controller.pd.'

    kp: tuple = param('floats', 'position gain per joint', '1/s^2', minimum=0.0,
                      exclusive_minimum=True)
    kd: tuple = param('floats', 'velocity gain per joint', '1/s', minimum=0.0,
                      exclusive_minimum=True)


@dataclass(frozen=True)
class SlidingModeSettings(Group):
    """The sliding-mode reference for chattering: sign switching on the paper's sigma."""

    PREFIX: ClassVar[str] = 'controller.sliding_mode.'

    gain: tuple = param('floats', 'switching gain K per joint: u_v = y_dot - K sign(sigma - y); '
                        "above the disturbance's bound on sigma_dot", 'rad/s', minimum=0.0,
                        exclusive_minimum=True)
    boundary_layer: float = param('float', '0: the pure sign; phi > 0: sat(e / phi) instead',
                                  'rad', minimum=0.0)


@dataclass(frozen=True)
class IntegralSettings(Group):
    """The offset term: integral action on sigma - y (not in the paper; off by default)."""

    PREFIX: ClassVar[str] = 'controller.integral.'

    rate: float = param('float', 'lambda of u_v = y_dot - K (sigma - y + lambda z), z the '
                        'integral of sigma - y: the rate at which a constant offset dies out '
                        "(0: off, the paper's law)", '1/s', minimum=0.0)
    limit: float = param('float', 'anti-windup: |lambda z| <= limit per joint, the largest '
                         'offset |sigma - y| the term removes (z also holds while the effort '
                         'limits reduce the torque)', 'rad', minimum=0.0, exclusive_minimum=True)


@dataclass(frozen=True)
class PredictionSettings(Group):
    """Prediction over the delay: commands meant for the period they will act in."""

    PREFIX: ClassVar[str] = 'controller.prediction.'

    mode: str = param('str', 'auto: predict over the lag the plant reports (its p99 over the '
                      'last second, plus one period; raised at once by a command that acted '
                      'late; none while every command comes in time, as in lockstep); fixed: '
                      'over max_horizon periods; none: answer each state for its own period',
                      choices=('auto', 'fixed', 'none'))
    max_horizon: int = param('int', 'the largest prediction horizon (auto), or the horizon '
                             '(fixed)', 'periods', minimum=0, maximum=1000)


@dataclass(frozen=True)
class ControllerSettings(Group):
    """The control law: the paper's feedback linearization (eqs. 155-170) or a baseline."""

    PREFIX: ClassVar[str] = 'controller.'

    method: str = param('str', 'control law',
                        choices=('feedback_linearization', 'fuzzy', 'lqr', 'pd', 'sliding_mode'))
    eps: float = param('float', 'epsilon of eq. (161): u_v = y_dot - (alpha / eps) (sigma - y)',
                       minimum=0.0, exclusive_minimum=True)
    alpha: tuple = param('floats', 'Hurwitz gain alpha_1 of eq. (162), per joint (one value: '
                         'every joint)', '1/s', minimum=0.0, exclusive_minimum=True)
    discretization: str = param('str', 'continuous: alpha / eps as printed; exact: the '
                                'sampled-data gain (1 - exp(-alpha T / eps)) / T',
                                choices=('continuous', 'exact'))
    target: str = param('str', 'sigma: sigma = theta + theta_dot tracks y (the paper); '
                        'position: theta tracks y', choices=('sigma', 'position'))
    k_gain: float = param('float', 'k(eps) = k_gain sqrt(eps) of Theorem 1 (eq. 203)',
                          minimum=0.0, exclusive_minimum=True)
    model_damping: bool = param('bool', "the model (every model-based law) has the URDF's "
                                '<dynamics damping> B q_dot, which the law cancels; false: left '
                                'unmodelled')
    model_friction: bool = param('bool', "the model has the URDF's <dynamics friction> as "
                                 'F_c tanh(q_dot / friction_smoothing), which the law cancels; '
                                 'false: left unmodelled')
    friction_smoothing: float = param('float', 'v_s of the smoothed Coulomb friction '
                                      'F_c tanh(q_dot / v_s) (docs/arms.md: why and what it '
                                      'costs)', 'rad/s', minimum=0.0, exclusive_minimum=True)
    saturation: str = param('str', 'feedback linearization at an effort limit: scale: the '
                            'largest s <= 1 with |D (s u_v - q_dot) + h| <= limit on every joint '
                            '(the linearization holds, slowed); clip: clip each torque',
                            choices=('scale', 'clip'))
    integral: IntegralSettings = group(IntegralSettings)
    reference: ReferenceSettings = group(ReferenceSettings)
    fuzzy: FuzzySettings = group(FuzzySettings)
    lqr: LqrSettings = group(LqrSettings)
    pd: PdSettings = group(PdSettings)
    sliding_mode: SlidingModeSettings = group(SlidingModeSettings)
    prediction: PredictionSettings = group(PredictionSettings)


@dataclass(frozen=True)
class TrajectorySettings(Group):
    """Trajectories on ~/joint_trajectory: their start and tolerances (the controller node)."""

    PREFIX: ClassVar[str] = 'trajectory.'

    start_tolerance: float = param('float', 'a trajectory may start this far in the past (it '
                                   'then starts now); further: refused', 's', minimum=0.0)
    path_tolerance: tuple = param('floats', 'largest |theta - y| per joint from the start to '
                                  'the last point, else aborted (0: not checked)', 'rad',
                                  minimum=0.0)
    goal_tolerance: tuple = param('floats', 'the goal is reached when |theta - y_last| is '
                                  'within this on every joint (0: not checked)', 'rad',
                                  minimum=0.0)
    goal_time: float = param('float', 'the goal must be reached within this after the last '
                             "point's time, else late (0: no limit)", 's', minimum=0.0)


@dataclass(frozen=True)
class LifecycleSettings(Group):
    """The controller as a managed (rclpy.lifecycle) node."""

    start_state: str = param('str', 'active: configured and activated at start (commanding at '
                             'once); unconfigured: waiting for configure and activate through '
                             '~/change_state (ros2 lifecycle set)', read_only=True,
                             choices=('active', 'unconfigured'))


@dataclass(frozen=True)
class CommandingSettings(Group):
    """What the controller node does besides the law: limits, watchdog, diagnostics."""

    delay: int = param('int', 'periods of delay between a state and the torque answering it '
                       'that the stability check assumes', minimum=0)
    watchdog_timeout: float = param('float', 'no joint state for this long: the watchdog '
                                    'acts', 's', minimum=0.0, exclusive_minimum=True)
    watchdog_action: str = param('str', 'stop: stop commanding; safe_torque: send safe_torque '
                                 'each watchdog tick', choices=('stop', 'safe_torque'))
    safe_torque: tuple = param('floats', 'torque sent while states are stale with '
                               'watchdog_action safe_torque, per joint', 'N m')
