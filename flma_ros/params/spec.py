"""
Parameter declarations: ``Spec`` (kind, unit, bounds, choices, read-only) and ``Group``.

A settings group is a frozen dataclass whose fields are ``param(...)`` specs
or nested ``group(...)``s; building one validates every field, so an
instance is always valid. The groups themselves are in ``flma_ros.params``'
``arm``, ``control``, ``loop`` and ``nodes`` modules; their defaults in the
packaged ``config/flma.yaml`` (``flma_ros.params.files``).
"""

from dataclasses import dataclass, field, fields, replace
import difflib
import math
from typing import Any, Callable, ClassVar, Dict, Mapping, Optional, Tuple

KINDS = ('float', 'int', 'bool', 'str', 'floats', 'ints', 'strs')
ARRAY_KINDS = {'floats': 'float', 'ints': 'int', 'strs': 'str'}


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
        from flma_ros.params.files import node_defaults
        from flma_ros.params.nodes import NODES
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
