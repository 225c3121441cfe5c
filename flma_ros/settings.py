"""
The settings layer: every parameter of every flma_ros node, declared once.

Each group of settings is a frozen dataclass whose fields are parameter
specifications (``Spec``: kind, description, unit, bounds, choices,
read-only). The defaults are not written here: they are read from the
packaged ``config/flma.yaml``, the single place where the paper's values
are written, and every field must have one there (tested). Values are
validated once, by the field's ``Spec``, whoever builds the settings: a
node from its ROS parameters, ``reproduce`` from a parameter file, a test
from a mapping.

Parameter names are the field paths joined by dots (``controller.eps``),
except for groups declared ``flat``, whose fields are named without their
group's prefix (the plant's ``mode``).
"""

from collections import Counter
from dataclasses import dataclass, field, fields, replace
import difflib
from functools import lru_cache
import math
import os
from pathlib import Path
from typing import Any, Callable, ClassVar, Dict, Mapping, Optional, Tuple, Union

from flma_ros.config import default_config_path, SHARED_NODE, yaml_problem
import yaml

KINDS = ('float', 'int', 'bool', 'str', 'floats', 'ints', 'strs')
ARRAY_KINDS = {'floats': 'float', 'ints': 'int', 'strs': 'str'}
#: parameters that rclpy declares itself on every node
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')
ROS_PARAMETER_PREFIXES = ('qos_overrides.',)


class SettingsError(ValueError):
    """A parameter value, name or file the settings layer refuses; the message says why."""


@dataclass(frozen=True)
class Spec:
    """
    The declaration of one parameter.

    Parameters
    ----------
    kind : str
        One of ``KINDS``: a scalar or an array of floats, ints, bools or strings.
    description : str
        What it is, in one sentence.
    unit : str
        Unit of the value (or of each entry), e.g. ``s``, ``N m``; empty when none.
    minimum, maximum : float, optional
        Bounds of the value (of each entry for arrays).
    exclusive_minimum : bool
        The value must be strictly above ``minimum``.
    choices : tuple of str
        The allowed values of a string.
    read_only : bool
        The value cannot change while a node runs.
    check : callable, optional
        ``check(name, value) -> value``: a further check, raising SettingsError.
    constraint : str
        Words for what ``check`` requires (for descriptors and --help).

    """

    kind: str
    description: str
    unit: str = ''
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    exclusive_minimum: bool = False
    choices: Tuple[str, ...] = ()
    read_only: bool = False
    check: Optional[Callable[[str, Any], Any]] = None
    constraint: str = ''

    def constraints(self) -> str:
        """Return the value's constraints in words."""
        words = []
        each = 'each entry ' if self.kind in ARRAY_KINDS else ''
        if self.choices:
            words.append('one of ' + ', '.join(self.choices))
        if self.minimum is not None:
            words.append(f"{each}{'>' if self.exclusive_minimum else '>='} {self.minimum:g}")
        if self.maximum is not None:
            words.append(f'{each}<= {self.maximum:g}')
        if self.constraint:
            words.append(self.constraint)
        return '; '.join(words)

    def convert(self, name: str, value):
        """
        Return ``value`` as the spec's kind, or raise SettingsError naming ``name``.

        Where a value means the kind unambiguously, it becomes it: an integer
        where a number is expected, a number where a list of numbers is
        expected (one value for every joint), and None, which is how a ROS
        parameter file's empty list arrives. Bounds are not checked here.
        """
        if self.kind not in ARRAY_KINDS:
            return self._scalar(name, self.kind, value)
        if value is None:
            value = ()
        elif self.kind != 'strs' and isinstance(value, (int, float)) \
                and not isinstance(value, bool):
            value = (value,)
        if isinstance(value, (str, bytes)) or not _iterable(value):
            raise SettingsError(f'{name} must be a list of {_plural(ARRAY_KINDS[self.kind])}, '
                                f'got {_show(value)}')
        return tuple(self._scalar(f'{name}[{i}]', ARRAY_KINDS[self.kind], v)
                     for i, v in enumerate(value))

    def validate(self, name: str, value):
        """Return ``value`` converted (``convert``), checked against the bounds and ``check``."""
        value = self.convert(name, value)
        for i, item in enumerate(value if self.kind in ARRAY_KINDS else (value,)):
            self._bounds(f'{name}[{i}]' if self.kind in ARRAY_KINDS else name, item)
        if self.check is not None:
            value = self.check(name, value)
        return value

    def _scalar(self, name: str, kind: str, value):
        if kind == 'str':
            if not isinstance(value, str):
                raise SettingsError(f'{name} must be a string, got {_show(value)}')
            return value
        if kind == 'bool':
            if not isinstance(value, bool):
                raise SettingsError(f'{name} must be true or false, got {_show(value)}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            what = 'a whole number' if kind == 'int' else 'a number'
            raise SettingsError(f'{name} must be {what}, got {_show(value)}')
        if kind == 'int':
            if isinstance(value, float) and not value.is_integer():
                raise SettingsError(f'{name} must be a whole number, got {value!r}')
            return int(value)
        value = float(value)
        if not math.isfinite(value):
            raise SettingsError(f'{name} must be finite, got {value}')
        return value

    def _bounds(self, name: str, value):
        if self.choices and value not in self.choices:
            raise SettingsError(f'{name} must be one of {", ".join(self.choices)}, got {value!r}')
        low, high = self.minimum, self.maximum
        if low is not None and (value < low or (self.exclusive_minimum and value == low)):
            raise SettingsError(f"{name} must be {'>' if self.exclusive_minimum else '>='} "
                                f'{low:g}, got {value:g}')
        if high is not None and value > high:
            raise SettingsError(f'{name} must be <= {high:g}, got {value:g}')


def _iterable(value) -> bool:
    try:
        iter(value)
    except TypeError:
        return False
    return True


def _plural(kind: str) -> str:
    return {'float': 'numbers', 'int': 'whole numbers', 'str': 'strings'}[kind]


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + '...'


def param(kind: str, description: str, unit: str = '', **options):
    """Return a dataclass field holding one parameter (no default: config/flma.yaml has it)."""
    if kind not in KINDS:
        raise ValueError(f'unknown parameter kind {kind!r}')
    return field(metadata={'spec': Spec(kind, description, unit, **options)})


def group(cls):
    """Return a field holding a nested settings group, named by its class's ``PREFIX``."""
    return field(metadata={'group': cls})


# -- checks used by several fields -------------------------------------------------------

def distinct(name: str, value: tuple) -> tuple:
    """Refuse repeated entries (in linear time: values may come from a message)."""
    repeated = [v for v, count in Counter(value).items() if count > 1]
    if repeated:
        shown = ', '.join(map(str, repeated[:5])) + (', ...' if len(repeated) > 5 else '')
        raise SettingsError(f'{name} must not repeat entries: {shown}')
    return value


def not_empty(name: str, value: tuple) -> tuple:
    """Refuse an empty list."""
    if not value:
        raise SettingsError(f'{name} must not be empty')
    return value


def _chain(*checks):
    def check(name, value):
        for one in checks:
            value = one(name, value)
        return value
    return check


# -- groups ---------------------------------------------------------------------------

class Group:
    """
    Behaviour shared by every settings group (a frozen dataclass of params and groups).

    ``PREFIX`` is where the group's parameters sit in the name tree
    (``'arm.'``; ``''`` for flat groups and whole nodes). Building a group
    validates every field, so an instance is always valid.
    """

    PREFIX: ClassVar[str] = ''

    def __post_init__(self):
        """Validate and normalise every field (arrays become tuples), then the whole."""
        for item in fields(self):
            value = getattr(self, item.name)
            if 'group' in item.metadata:
                if not isinstance(value, item.metadata['group']):
                    raise SettingsError(f'{self.PREFIX}{item.name} must be '
                                        f"{item.metadata['group'].__name__}, got {_show(value)}")
            else:
                object.__setattr__(self, item.name, item.metadata['spec'].validate(
                    self.PREFIX + item.name, value))
        self.check_together()

    def check_together(self):
        """Check constraints between fields (none by default); raise SettingsError."""

    @classmethod
    def specs(cls) -> Dict[str, Spec]:
        """Return ``{parameter name: Spec}`` of every parameter in the group."""
        out = {}
        for item in fields(cls):
            if 'group' in item.metadata:
                out.update(item.metadata['group'].specs())
            else:
                out[cls.PREFIX + item.name] = item.metadata['spec']
        return out

    @classmethod
    def from_flat(cls, values: Mapping[str, Any]):
        """
        Build the group from ``{parameter name: value}``, validating every value.

        Raises
        ------
        SettingsError
            If a value is missing or invalid; the message names the parameter.

        """
        kwargs = {}
        for item in fields(cls):
            if 'group' in item.metadata:
                kwargs[item.name] = item.metadata['group'].from_flat(values)
                continue
            name = cls.PREFIX + item.name
            if name not in values:
                raise SettingsError(f'{name} has no value (config/flma.yaml must give every '
                                    'parameter a default)')
            kwargs[item.name] = values[name]
        return cls(**kwargs)

    @classmethod
    def from_mapping(cls, mapping: Mapping):
        """
        Return the defaults updated with a nested mapping (``{'masses': [...]}`` for ``arm``).

        Raises
        ------
        SettingsError
            For a key the group does not have, or a bad value.

        """
        if not isinstance(mapping, Mapping):
            raise SettingsError(f'{cls.PREFIX.rstrip(".") or "settings"} must be a mapping, '
                                f'got {_show(mapping)}')
        return cls.default().with_values({cls.PREFIX + k: v for k, v in flatten(mapping).items()})

    def flat(self) -> Dict[str, Any]:
        """Return ``{parameter name: value}``."""
        out = {}
        for item in fields(self):
            value = getattr(self, item.name)
            if 'group' in item.metadata:
                out.update(value.flat())
            else:
                out[self.PREFIX + item.name] = value
        return out

    def as_dict(self) -> Dict[str, Any]:
        """Return the settings as nested plain data (lists for arrays), JSON-ready."""
        out = {}
        for item in fields(self):
            value = getattr(self, item.name)
            if 'group' in item.metadata:
                if item.metadata['group'].PREFIX == self.PREFIX:
                    out.update(value.as_dict())
                else:
                    out[item.name] = value.as_dict()
            else:
                out[item.name] = list(value) if isinstance(value, tuple) else value
        return out

    def with_values(self, changes: Mapping[str, Any]):
        """Return a copy with ``{parameter name: value}`` changed, validated as a whole."""
        specs = self.specs()
        unknown = sorted(set(changes) - set(specs))
        if unknown:
            raise SettingsError(f'unknown parameter {unknown[0]!r}{suggestion(unknown[0], specs)}')
        values = self.flat()
        values.update(changes)
        return type(self).from_flat(values)

    def replace(self, **changes):
        """Return a copy with fields replaced (dataclasses.replace), validated."""
        return replace(self, **changes)

    @classmethod
    def default(cls):
        """Return the group with the defaults of config/flma.yaml."""
        for name, node in NODES.items():
            found = _find(node_defaults(name), cls)
            if found is not None:
                return found
        raise SettingsError(f'{cls.__name__} belongs to no node')  # pragma: no cover


def _find(settings: Group, cls):
    if isinstance(settings, cls):
        return settings
    for item in fields(settings):
        if 'group' in item.metadata:
            found = _find(getattr(settings, item.name), cls)
            if found is not None:
                return found
    return None


def suggestion(name: str, known) -> str:
    """Return `` (did you mean 'x'?)`` for the nearest known name, or ''."""
    last = name.rsplit('.', 1)[-1]
    close = [k for k in known if k.rsplit('.', 1)[-1] == last] \
        or difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f' (did you mean {close[0]!r}?)' if close else ''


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


@dataclass(frozen=True)
class LoopSettings(Group):
    """The control loop's rate and limits, shared by the plant and the controller."""

    rate: float = param('float', 'control and integration rate; the control period is 1 / rate',
                        'Hz', minimum=0.0, exclusive_minimum=True, read_only=True)
    effort_limit: tuple = param('floats', 'torques are clipped to +-limit, per joint (one value: '
                                "every joint; 0: the URDF's <limit effort> for that joint, "
                                'none if it has none): by the controller before it publishes, '
                                'by the plant before it applies', 'N m', minimum=0.0)
    max_speed: float = param('float', 'a joint speed beyond this is not physical: the '
                             'controller refuses such a state, the plant stops as diverged',
                             'rad/s', minimum=0.0, exclusive_minimum=True)
    max_position: float = param('float', 'a joint position beyond +-this is not physical '
                                '(rad, or m for a prismatic joint): the controller refuses '
                                'such a state, the plant stops as diverged', minimum=0.0,
                                exclusive_minimum=True)


def _cpus(name: str, value: tuple) -> tuple:
    distinct(name, value)
    count = os.cpu_count() or 1
    unknown = [cpu for cpu in value if cpu >= count]
    if unknown:
        raise SettingsError(f'{name}: CPU {unknown[0]} does not exist on this machine '
                            f'(CPUs 0..{count - 1})')
    return value


@dataclass(frozen=True)
class SchedulingSettings(Group):
    """How the operating system runs a loop node (ros2_control's controller_manager: FIFO 50)."""

    realtime_priority: int = param('int', 'SCHED_FIFO priority of every thread of the node (0: '
                                   'the default scheduler)', minimum=0, maximum=99,
                                   read_only=True)
    cpu_affinity: tuple = param('ints', 'CPUs the node may run on (empty: any)', minimum=0,
                                read_only=True, check=_cpus, constraint="this machine's CPUs")


@dataclass(frozen=True)
class StatusSettings(Group):
    """How often every node reports on /diagnostics."""

    diagnostics_period: float = param('float', 'period of /diagnostics (and of the '
                                      "controller's watchdog)", 's', minimum=0.0,
                                      exclusive_minimum=True, read_only=True)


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
                            'indices 0 and 2)', minimum=0, check=_chain(not_empty, distinct),
                            constraint='distinct, not empty, below 2 n')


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
    reference: ReferenceSettings = group(ReferenceSettings)
    fuzzy: FuzzySettings = group(FuzzySettings)
    lqr: LqrSettings = group(LqrSettings)
    pd: PdSettings = group(PdSettings)
    sliding_mode: SlidingModeSettings = group(SlidingModeSettings)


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


@dataclass(frozen=True)
class PlantSettings(Group):
    """The simulated arm: how it runs and what it tolerates."""

    mode: str = param('str', 'realtime: a wall-clock timer at rate; lockstep: publish state k, '
                      'wait for its command, integrate (deterministic; it also waits for a '
                      'monitor more than 500 states behind)',
                      choices=('realtime', 'lockstep'), read_only=True)
    duration: float = param('float', 'stop after this much simulation time (0: run until '
                            'stopped)', 's', minimum=0.0)
    initial_position: tuple = param('floats', 'theta(0) per joint (eq. 160)', 'rad',
                                    read_only=True)
    initial_velocity: tuple = param('floats', 'theta_dot(0) per joint (eq. 160)', 'rad/s',
                                    read_only=True)
    substeps: int = param('int', 'integration steps per control period', minimum=1)
    uncertainty: float = param('float', "theta_un: the plant's masses and inertias are "
                               "(1 + uncertainty) times the controller's", minimum=-1.0,
                               exclusive_minimum=True)
    wait_for_subscribers: int = param('int', 'start once /joint_states has this many readers '
                                      'and a command publisher exists', minimum=0,
                                      read_only=True)
    start_delay: float = param('float', 'then wait this long before state 0', 's',
                               minimum=0.0, read_only=True)
    engine: str = param('str', "model: integrate the controller's own kind of model (the "
                        "FLMA's closed form, or Pinocchio for a URDF); mujoco: the MuJoCo "
                        'physics engine on the same URDF (for the packaged FLMA, '
                        'urdf/flma.urdf: arm.* keep their defaults)', choices=('model', 'mujoco'),
                        read_only=True)
    command_deadline: float = param('float', 'realtime: period k is integrated with the command '
                                    'answering state k when it arrives this long after the '
                                    "state's publication, else with the newest earlier one (a "
                                    'missed deadline); 0: always the newest earlier one (one '
                                    'period late)', 's', minimum=0.0,
                                    constraint='at most the period')
    command_timeout: float = param('float', 'no valid command for this long: timeout_action '
                                   '(realtime), or ERROR and the state sent again (lockstep); '
                                   '0: never', 's', minimum=0.0)
    timeout_action: str = param('str', 'realtime, without commands: brake: the joints stop and '
                                "hold their position (as a robot's brakes do); hold: keep the "
                                "last torque (as ros2_control's forward controllers do: a joint "
                                'without a restoring force then accelerates); zero: no torque '
                                '(the arm falls)', choices=('brake', 'hold', 'zero'))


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


@dataclass(frozen=True)
class MonitorSettings(Group):
    """The monitor: what it records and how it judges the errors."""

    bag_path: str = param('str', 'bag folder (empty: runs/<UTC time>/bag); an existing path is '
                          'never overwritten (_1, _2, ... is appended)', read_only=True)
    storage: str = param('str', 'bag storage', choices=('mcap', 'sqlite3'), read_only=True)
    stale_timeout: float = param('float', 'no joint state for this long: ERROR on /diagnostics',
                                 's', minimum=0.0, exclusive_minimum=True)
    nice: int = param('int', 'the monitor lowers its scheduling priority by this much, so that '
                      'the plant and the controller get the CPU first', minimum=0, maximum=19,
                      read_only=True)
    attractor_tolerance: float = param('float', 'inside the attractor means ||[e; eta]|| <= '
                                       'max(radius, attractor_tolerance)', 'rad', minimum=0.0)
    bag_time: str = param('str', "the bag's log time: stamp (the messages' simulation time, "
                          'so that playback and plots line up) or receive (arrival time)',
                          choices=('stamp', 'receive'), read_only=True)
    record_clock: bool = param('bool', 'record /clock too (the plant publishes it while '
                               'someone listens)', read_only=True)


@dataclass(frozen=True)
class PlantNodeSettings(Group):
    """Every parameter of the ``plant`` node."""

    robot: RobotSettings = group(RobotSettings)
    loop: LoopSettings = group(LoopSettings)
    arm: ArmSettings = group(ArmSettings)
    disturbance: DisturbanceSettings = group(DisturbanceSettings)
    plant: PlantSettings = group(PlantSettings)
    mujoco: MujocoSettings = group(MujocoSettings)
    scheduling: SchedulingSettings = group(SchedulingSettings)
    status: StatusSettings = group(StatusSettings)


@dataclass(frozen=True)
class ControllerNodeSettings(Group):
    """Every parameter of the ``controller`` node."""

    robot: RobotSettings = group(RobotSettings)
    loop: LoopSettings = group(LoopSettings)
    arm: ArmSettings = group(ArmSettings)
    disturbance: DisturbanceSettings = group(DisturbanceSettings)
    controller: ControllerSettings = group(ControllerSettings)
    commanding: CommandingSettings = group(CommandingSettings)
    scheduling: SchedulingSettings = group(SchedulingSettings)
    status: StatusSettings = group(StatusSettings)


@dataclass(frozen=True)
class MonitorNodeSettings(Group):
    """Every parameter of the ``monitor`` node."""

    robot: RobotSettings = group(RobotSettings)
    monitor: MonitorSettings = group(MonitorSettings)
    status: StatusSettings = group(StatusSettings)


#: node name -> the settings of that node
NODES = {'plant': PlantNodeSettings, 'controller': ControllerNodeSettings,
         'monitor': MonitorNodeSettings}
PathLike = Union[str, Path]


def _node_name(cls) -> str:
    return next(name for name, node in NODES.items() if node is cls)


def known_parameters() -> Dict[str, Spec]:
    """Return every parameter of every node of the package."""
    out = {}
    for node in NODES.values():
        out.update(node.specs())
    return out


def is_ros_parameter(name: str) -> bool:
    """Return whether rclpy itself declares ``name`` on every node."""
    return name in ROS_PARAMETERS or name.startswith(ROS_PARAMETER_PREFIXES)


def check_names(node: str, names) -> None:
    """
    Refuse a parameter no node of the package has; accept other nodes' silently.

    Raises
    ------
    SettingsError
        ``unknown parameter 'controller.esp' (did you mean 'controller.eps'?)``.

    """
    own = NODES[node].specs()
    known = known_parameters()
    for name in names:
        if name in known or is_ros_parameter(name):
            continue
        hint = suggestion(name, own) or suggestion(name, known)
        raise SettingsError(f'unknown parameter {name!r}{hint}')


# -- parameter files ---------------------------------------------------------------------

def flatten(mapping: Mapping, prefix: str = '') -> Dict[str, Any]:
    """Return a nested mapping as ``{dotted name: value}``."""
    out = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def read_parameter_file(path: PathLike) -> Dict[str, Dict[str, Any]]:
    """
    Read a ``--params-file`` YAML file; return ``{node name: {dotted name: value}}``.

    Raises
    ------
    SettingsError
        If the file is missing, is not YAML, or is not in ``ros__parameters`` form.

    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise SettingsError(f'cannot read parameter file {path}: {err.strerror}') from err
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise SettingsError(f'parameter file {path} is not valid YAML: '
                            f'{yaml_problem(err)}') from err
    if not isinstance(document, dict):
        raise SettingsError(f'parameter file {path} must map node names to ros__parameters')
    nodes = {}
    for node, block in document.items():
        if not isinstance(block, dict) or not isinstance(block.get('ros__parameters'), dict):
            raise SettingsError(f'parameter file {path}: node {node!r} has no ros__parameters '
                                'mapping')
        nodes[str(node).lstrip('/') if node != SHARED_NODE else SHARED_NODE] = \
            flatten(block['ros__parameters'])
    return nodes


def _values_for(node: str, files) -> Dict[str, Any]:
    """Merge the shared and the node's own blocks of each file, later files winning."""
    values: Dict[str, Any] = {}
    for nodes in files:
        values.update(nodes.get(SHARED_NODE, {}))
        values.update(nodes.get(node, {}))
    return values


@lru_cache(maxsize=None)
def _packaged() -> Dict[str, Dict[str, Any]]:
    return read_parameter_file(default_config_path())


@lru_cache(maxsize=None)
def node_defaults(node: str):
    """Return the settings of ``node`` with the defaults of the packaged config/flma.yaml."""
    return node_settings(node)


def node_settings(node: str, *paths: PathLike, overrides: Optional[Mapping[str, Any]] = None):
    """
    Return the settings of ``node``: packaged defaults, then each file, then ``overrides``.

    A file or override may name parameters of other nodes of the package (they
    are ignored here); a name no node has is refused, with a suggestion.

    Raises
    ------
    SettingsError
        An unknown name, a bad value, or a file that cannot be read.

    """
    if node not in NODES:
        raise SettingsError(f'unknown node {node!r}; nodes: {", ".join(NODES)}')
    cls = NODES[node]
    defaults = _values_for(node, [_packaged()])
    files = [read_parameter_file(path) for path in paths]
    given = _values_for(node, files)
    for nodes in files:
        for block in nodes.values():
            check_names(node, block)
    if overrides:
        check_names(node, overrides)
        given.update(overrides)
    own = cls.specs()
    values = {name: value for name, value in defaults.items() if name in own}
    values.update({name: value for name, value in given.items() if name in own})
    return cls.from_flat(values)


def format_value(value) -> str:
    """Return a parameter value as a ROS user writes it (``[1.0, 2.0]``, ``true``, ``'a'``)."""
    if isinstance(value, tuple):
        return '[' + ', '.join(format_value(v) for v in value) + ']'
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return repr(value)
    return repr(value)


def help_text(*nodes: str) -> str:
    """Return the parameter table of ``--help``: name, kind, default, description."""
    seen, lines = set(), []
    for node in nodes:
        defaults = node_defaults(node).flat()
        for name, spec in NODES[node].specs().items():
            if name in seen:
                continue
            seen.add(name)
            shown = format_value(defaults[name])
            if len(shown) > 40:
                shown = shown[:37] + '...'
            unit = f' [{spec.unit}]' if spec.unit else ''
            extra = spec.constraints()
            lines.append(f'  {name} ({spec.kind}, default {shown}){unit}'
                         + (' read-only' if spec.read_only else ''))
            lines.append(f'      {spec.description}' + (f' ({extra})' if extra else ''))
    return '\n'.join(lines)


TABLE_BEGIN = '<!-- parameters: generated by python -m flma_ros.settings README.md -->'
TABLE_END = '<!-- parameters: end -->'


def parameter_table() -> str:
    """Return every parameter as a markdown table: name, nodes, kind, default, unit, meaning."""
    rows = ['| parameter | nodes | kind | default | unit | meaning |',
            '| --- | --- | --- | --- | --- | --- |']
    users: Dict[str, list] = {}
    for node, cls in NODES.items():
        for name in cls.specs():
            users.setdefault(name, []).append(node)
    for name, spec in known_parameters().items():
        default = format_value(node_defaults(users[name][0]).flat()[name])
        extra = spec.constraints()
        meaning = spec.description + (f' ({extra})' if extra else '') \
            + ('; read-only' if spec.read_only else '')
        rows.append(f"| `{name}` | {', '.join(users[name])} | {spec.kind} | `{default}` | "
                    f"{spec.unit} | {meaning.replace('|', '/').replace('<', '&lt;')} |")
    return '\n'.join(rows)


def write_table(readme: PathLike) -> bool:
    """Rewrite the generated parameter table of ``readme``; return whether it changed."""
    path = Path(readme)
    text = path.read_text()
    start, end = text.index(TABLE_BEGIN) + len(TABLE_BEGIN), text.index(TABLE_END)
    new = text[:start] + '\n' + parameter_table() + '\n' + text[end:]
    path.write_text(new)
    return new != text


def main_help(name: str, description: str, nodes) -> str:
    """Return the whole ``--help`` text of a node executable."""
    return (f'usage: {name} [--ros-args --params-file FILE -p NAME:=VALUE ...]\n\n'
            f'{description.strip()}\n\nparameters (defaults from config/flma.yaml):\n'
            f'{help_text(*nodes)}\n')


if __name__ == '__main__':   # python -m flma_ros.settings README.md: rewrite its table
    import sys
    write_table(sys.argv[1] if len(sys.argv) > 1 else 'README.md')
