"""
The arm described by a URDF: its tree, the controlled joints and their URDF data.

``ArmDescription.load(robot_description, urdf_path, joint_names)`` reads the
URDF as ROS passes it (an XML string, the parameter robot_state_publisher
takes) or from a file; with both empty it reads the packaged
``urdf/flma.urdf``. The controlled joints are ``joint_names``, by default
every movable joint (revolute, continuous, prismatic) in tree order
(depth-first from the root link, siblings in the order the file lists their
joints) except ``<mimic>`` joints. Fixed joints are ignored. Movable joints
that are not controlled (a gripper's fingers) are *locked*: the dynamics
models hold them at given positions. A ``<mimic>`` joint is neither
controlled nor locked: it *follows* its leader, q = multiplier q_leader +
offset (the leader controlled or locked), in the models and in MuJoCo.

The controlled joints may form any kinematic tree, not only a serial chain:
the rigid-body algorithms (Pinocchio, MuJoCo) and every controller need only
an invertible inertia matrix, which a tree of massive links has. What must
hold is that the URDF *is* a tree: one root link, every other link the child
of exactly one joint, every link reachable from the root.

Every problem raises a ``URDFError`` (a ``ValueError``) subclass whose message
is one line naming it.
"""

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Mapping, Optional, Sequence, Tuple, Union
import warnings
import xml.etree.ElementTree as ElementTree

import numpy as np

MOVABLE_TYPES = ('revolute', 'continuous', 'prismatic')
SUPPORTED_TYPES = MOVABLE_TYPES + ('fixed',)
FLOATING_TYPES = ('floating', 'planar')


class URDFError(ValueError):
    """A URDF that cannot describe the arm; the message is one line naming the problem."""


class URDFParseError(URDFError):
    """The text is not XML, or not a ``<robot>``, or a number in it is not a number."""


class NoMovableJointError(URDFError):
    """The URDF has no revolute, continuous or prismatic joint."""


class FloatingBaseError(URDFError):
    """A floating or planar joint: only fixed-base arms are supported."""


class UnsupportedJointError(URDFError):
    """A joint type other than revolute, continuous, prismatic and fixed, or a bad joint."""


class MissingInertialError(URDFError):
    """A movable joint moves a link (with the links fixed to it) that has no mass."""


class NotATreeError(URDFError):
    """Several root links, a link with two parents, a missing link, or unreachable links."""


class DuplicateNameError(URDFError):
    """Two links or two joints with one name, or a name repeated in ``joint_names``."""


class JointNameError(URDFError):
    """A name in ``joint_names`` that is not a movable joint of the URDF."""


@dataclass(frozen=True)
class JointInfo:
    """
    One joint of the URDF, with what its ``<limit>`` and ``<dynamics>`` say.

    Missing values are ``None``: a continuous joint has no position limits,
    a joint without ``<dynamics>`` no damping or friction.
    """

    name: str
    joint_type: str
    parent: str
    child: str
    origin_xyz: Tuple[float, float, float]
    origin_rpy: Tuple[float, float, float]
    axis: Tuple[float, float, float]
    lower: Optional[float] = None
    upper: Optional[float] = None
    effort: Optional[float] = None
    velocity: Optional[float] = None
    damping: Optional[float] = None
    friction: Optional[float] = None
    mimic: Optional[str] = None
    mimic_multiplier: float = 1.0
    mimic_offset: float = 0.0

    @property
    def movable(self) -> bool:
        """Return True for revolute, continuous and prismatic joints."""
        return self.joint_type in MOVABLE_TYPES


def _one_line(text: str) -> str:
    return ' '.join(str(text).split())


def _floats(element, attribute: str, count: int, default, where: str):
    text = element.get(attribute) if element is not None else None
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise URDFParseError(f'{where}: {attribute}="{_one_line(text)}" is not '
                             f'{count} number(s)') from None
    if len(values) != count or not all(map(math.isfinite, values)):
        raise URDFParseError(f'{where}: {attribute}="{_one_line(text)}" must be '
                             f'{count} finite number(s)')
    return values


def _number(element, attribute: str, where: str) -> Optional[float]:
    value = _floats(element, attribute, 1, None, where)
    return None if value is None else value[0]


def _parse_joint(element) -> JointInfo:
    name = element.get('name')
    kind = element.get('type')
    where = f'joint {name!r}'
    if not name:
        raise URDFParseError('a <joint> has no name')
    if kind in FLOATING_TYPES:
        raise FloatingBaseError(f'{where} is {kind}: only fixed-base arms are supported '
                                '(revolute, continuous, prismatic and fixed joints)')
    if kind not in SUPPORTED_TYPES:
        raise UnsupportedJointError(f'{where} has type {kind!r}; supported: '
                                    f'{", ".join(SUPPORTED_TYPES)}')
    parent, child = element.find('parent'), element.find('child')
    if parent is None or child is None or not parent.get('link') or not child.get('link'):
        raise URDFParseError(f'{where} needs <parent link=...> and <child link=...>')
    origin = element.find('origin')
    xyz = _floats(origin, 'xyz', 3, (0.0, 0.0, 0.0), where)
    rpy = _floats(origin, 'rpy', 3, (0.0, 0.0, 0.0), where)
    axis = _floats(element.find('axis'), 'xyz', 3, (1.0, 0.0, 0.0), where)
    if kind in MOVABLE_TYPES:
        norm = math.sqrt(sum(a * a for a in axis))
        if norm == 0.0:
            raise UnsupportedJointError(f'{where} has a zero axis')
        axis = tuple(a / norm for a in axis)
    limit = element.find('limit')
    if kind in ('revolute', 'prismatic') and limit is None:
        raise UnsupportedJointError(f'{where} is {kind} without <limit> (URDF requires '
                                    'lower, upper, effort and velocity)')
    lower = upper = None
    if kind != 'continuous' and limit is not None:
        lower, upper = _number(limit, 'lower', where), _number(limit, 'upper', where)
        lower = 0.0 if lower is None and kind != 'fixed' else lower
        upper = 0.0 if upper is None and kind != 'fixed' else upper
        if kind != 'fixed' and lower > upper:
            raise UnsupportedJointError(f'{where}: lower limit {lower} is above upper {upper}')
    dynamics = element.find('dynamics')
    mimic = element.find('mimic')
    multiplier = _number(mimic, 'multiplier', where)
    offset = _number(mimic, 'offset', where)
    return JointInfo(name, kind, parent.get('link'), child.get('link'), xyz, rpy, axis,
                     lower, upper, _number(limit, 'effort', where),
                     _number(limit, 'velocity', where),
                     _number(dynamics, 'damping', where), _number(dynamics, 'friction', where),
                     None if mimic is None else mimic.get('joint', ''),
                     1.0 if multiplier is None else multiplier, offset or 0.0)


def _link_mass(element) -> float:
    inertial = element.find('inertial')
    if inertial is None:
        return 0.0
    mass = _number(inertial.find('mass'), 'value', f'link {element.get("name")!r}')
    return 0.0 if mass is None else mass


def _rotation(rpy) -> np.ndarray:
    """Return R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention."""
    roll, pitch, yaw = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _axis_rotation(axis, angle: float) -> np.ndarray:
    """Return the rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def _rpy(rotation: np.ndarray) -> Tuple[float, float, float]:
    """Return URDF roll, pitch, yaw of a rotation matrix."""
    from scipy.spatial.transform import Rotation
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')      # gimbal lock still gives a valid decomposition
        return tuple(float(a) for a in Rotation.from_matrix(rotation).as_euler('xyz'))


class ArmDescription:
    """
    A fixed-base arm from its URDF.

    Parameters
    ----------
    xml : str
        The URDF text.
    joint_names : sequence of str, optional
        The controlled joints, in the order commands and states use; every
        movable joint in tree order by default.
    source : str
        Where the text came from, for messages.

    Attributes
    ----------
    name : str
        The robot's name.
    joint_names : tuple of str
        The controlled joints.
    locked_joint_names : tuple of str
        The movable joints that are not controlled, in tree order.
    movable_joint_names : tuple of str
        Every movable joint, in tree order.
    mimic_joint_names : tuple of str
        The ``<mimic>`` joints, which follow their leaders, in tree order.

    """

    def __init__(self, xml: str, joint_names: Optional[Sequence[str]] = None,
                 source: str = 'robot_description'):
        if not isinstance(xml, str) or not xml.strip():
            raise URDFParseError(f'{source}: the URDF is empty')
        self.xml = xml
        self.source = source
        try:
            self._root = ElementTree.fromstring(xml)
        except ElementTree.ParseError as exc:
            raise URDFParseError(f'{source} is not valid XML: {_one_line(exc)}') from None
        if self._root.tag != 'robot':
            raise URDFParseError(f'{source}: the root element is <{self._root.tag}>, '
                                 'not <robot>')
        self.name = self._root.get('name', '')
        self._links = {}
        for element in self._root.findall('link'):
            link = element.get('name')
            if not link:
                raise URDFParseError(f'{source}: a <link> has no name')
            if link in self._links:
                raise DuplicateNameError(f'{source}: two links are named {link!r}')
            self._links[link] = element
        if not self._links:
            raise URDFParseError(f'{source}: the URDF has no <link>')
        self._joints = {}
        for element in self._root.findall('joint'):
            joint = _parse_joint(element)
            if joint.name in self._joints:
                raise DuplicateNameError(f'{source}: two joints are named {joint.name!r}')
            self._joints[joint.name] = joint
        self.root_link = self._check_tree()
        self.movable_joint_names = tuple(j for j in self._tree_order()
                                         if self._joints[j].movable)
        if not self.movable_joint_names:
            raise NoMovableJointError(f'{source} has no movable joint (revolute, continuous '
                                      'or prismatic)')
        self._check_masses()
        self.mimic_joint_names = tuple(j for j in self.movable_joint_names
                                       if self._joints[j].mimic is not None)
        self.joint_names = self._controlled(joint_names)
        self._check_mimic()
        self.locked_joint_names = tuple(j for j in self.movable_joint_names
                                        if j not in self.joint_names
                                        and j not in self.mimic_joint_names)

    # -- construction ---------------------------------------------------

    @classmethod
    def from_file(cls, path: Union[str, Path],
                  joint_names: Optional[Sequence[str]] = None) -> 'ArmDescription':
        """Read the URDF from a file."""
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise URDFError(f'cannot read urdf_path {path}: {exc.strerror}') from None
        return cls(text, joint_names, source=str(path))

    @classmethod
    def load(cls, robot_description: str = '', urdf_path: str = '',
             joint_names: Optional[Sequence[str]] = None) -> 'ArmDescription':
        """
        Return the arm from ``robot_description``, else from ``urdf_path``.

        ``robot_description`` wins when both are given (a launch file passes it
        to every node); both empty: the packaged ``urdf/flma.urdf``. An empty
        ``joint_names`` means every movable joint.
        """
        names = joint_names if isinstance(joint_names, str) else (
            list(joint_names) if joint_names else None)
        if robot_description:
            return cls(robot_description, names)
        if urdf_path:
            return cls.from_file(urdf_path, names)
        from flma_ros.params.files import share_directory
        return cls.from_file(share_directory() / 'urdf' / 'flma.urdf', names)

    # -- checks ---------------------------------------------------------

    def _check_tree(self) -> str:
        parent_of = {}
        for joint in self._joints.values():
            for link in (joint.parent, joint.child):
                if link not in self._links:
                    raise NotATreeError(f'{self.source}: joint {joint.name!r} refers to link '
                                        f'{link!r}, which is not defined')
            if joint.child in parent_of:
                raise NotATreeError(f'{self.source}: link {joint.child!r} is the child of '
                                    f'joints {parent_of[joint.child]!r} and {joint.name!r}: '
                                    'a URDF must be a tree')
            parent_of[joint.child] = joint.name
        roots = [link for link in self._links if link not in parent_of]
        if len(roots) != 1:
            raise NotATreeError(f'{self.source}: a URDF needs exactly one root link, found '
                                f'{len(roots)}' + (f': {", ".join(roots)}' if roots else ''))
        self._children = {link: [] for link in self._links}
        for joint in self._joints.values():
            self._children[joint.parent].append(joint.name)
        reached, stack = {roots[0]}, [roots[0]]
        while stack:
            for joint in self._children[stack.pop()]:
                child = self._joints[joint].child
                reached.add(child)
                stack.append(child)
        missing = [link for link in self._links if link not in reached]
        if missing:
            raise NotATreeError(f'{self.source}: links {", ".join(missing)} are not connected '
                                f'to the root link {roots[0]!r} (a cycle)')
        return roots[0]

    def _tree_order(self) -> list:
        order, stack = [], list(reversed(self._children[self.root_link]))
        while stack:
            joint = stack.pop()
            order.append(joint)
            stack.extend(reversed(self._children[self._joints[joint].child]))
        return order

    def _rigid_links(self, link: str) -> list:
        """Return ``link`` and every link attached to it through fixed joints."""
        links, stack = [], [link]
        while stack:
            current = stack.pop()
            links.append(current)
            stack.extend(self._joints[j].child for j in self._children[current]
                         if self._joints[j].joint_type == 'fixed')
        return links

    def _check_masses(self):
        for name in self.movable_joint_names:
            child = self._joints[name].child
            if not any(_link_mass(self._links[link]) > 0.0 for link in self._rigid_links(child)):
                raise MissingInertialError(
                    f'{self.source}: link {child!r} (moved by joint {name!r}) has no '
                    '<inertial> with a positive mass, nor has any link fixed to it')

    def _controlled(self, joint_names) -> tuple:
        leaders = tuple(j for j in self.movable_joint_names if j not in self.mimic_joint_names)
        if joint_names is None:
            return leaders
        if isinstance(joint_names, str):
            raise JointNameError(f'joint_names must be a list of names, got {joint_names!r}')
        names = [str(n) for n in joint_names]
        if not names:
            return leaders
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise DuplicateNameError(f'joint_names repeats {", ".join(repeated)}')
        unknown = [n for n in names if n not in self._joints]
        if unknown:
            raise JointNameError(f'joint_names {", ".join(unknown)} not in {self.source} '
                                 f'(movable joints: {", ".join(self.movable_joint_names)})')
        fixed = [n for n in names if not self._joints[n].movable]
        if fixed:
            raise JointNameError(f'joint_names {", ".join(fixed)}: fixed joints cannot be '
                                 'controlled')
        return tuple(names)

    def _check_mimic(self):
        for name in self.mimic_joint_names:
            joint = self._joints[name]
            leader = self._joints.get(joint.mimic)
            if leader is None or not leader.movable or leader.mimic is not None:
                raise UnsupportedJointError(
                    f'{self.source}: joint {name!r} mimics {joint.mimic!r}, which is not a '
                    'movable joint without <mimic> of its own')
        mimics = [n for n in self.joint_names if self._joints[n].mimic is not None]
        if mimics:
            raise UnsupportedJointError(
                f'{self.source}: joint {mimics[0]!r} mimics {self._joints[mimics[0]].mimic!r}: '
                'a <mimic> joint follows its leader and cannot be controlled; leave it out of '
                'joint_names (the default does)')

    # -- per-joint data -------------------------------------------------

    @property
    def n_joints(self) -> int:
        """Return the number of controlled joints."""
        return len(self.joint_names)

    def joint(self, name: str) -> JointInfo:
        """Return the URDF data of the joint called ``name``, movable or fixed."""
        try:
            return self._joints[name]
        except KeyError:
            raise JointNameError(f'no joint {name!r} in {self.source}') from None

    def _per_joint(self, field: str, missing: float, names=None) -> np.ndarray:
        values = [getattr(self._joints[n], field) for n in (names or self.joint_names)]
        return np.array([missing if v is None else v for v in values], dtype=float)

    def effort_limits(self) -> np.ndarray:
        """Return ``<limit effort>`` per controlled joint; inf where absent or not positive."""
        limits = self._per_joint('effort', math.inf)
        return np.where(limits > 0.0, limits, math.inf)

    def position_limits(self) -> Tuple[np.ndarray, np.ndarray]:
        """Return (lower, upper) per controlled joint; -inf, inf for continuous joints."""
        return self._per_joint('lower', -math.inf), self._per_joint('upper', math.inf)

    def velocity_limits(self) -> np.ndarray:
        """Return ``<limit velocity>`` per controlled joint; inf where absent or not positive."""
        limits = self._per_joint('velocity', math.inf)
        return np.where(limits > 0.0, limits, math.inf)

    def damping(self) -> np.ndarray:
        """Return ``<dynamics damping>`` per controlled joint [N m s/rad]; 0 where absent."""
        return self._per_joint('damping', 0.0)

    def friction(self) -> np.ndarray:
        """Return ``<dynamics friction>`` per controlled joint [N m]; 0 where absent."""
        return self._per_joint('friction', 0.0)

    def joint_types(self) -> Tuple[str, ...]:
        """Return the type of each controlled joint."""
        return tuple(self._joints[n].joint_type for n in self.joint_names)

    def lock_positions(self, positions=None) -> np.ndarray:
        """
        Return the positions of the locked joints, in ``locked_joint_names`` order.

        ``positions``: None (all zero), a mapping name -> position (others
        zero), or a sequence with one entry per locked joint.
        """
        n = len(self.locked_joint_names)
        if positions is None:
            return np.zeros(n)
        if isinstance(positions, Mapping):
            unknown = sorted(set(positions) - set(self.locked_joint_names))
            if unknown:
                raise JointNameError(f'locked positions name {", ".join(unknown)}, which are '
                                     'not locked joints')
            values = np.array([float(positions.get(j, 0.0)) for j in self.locked_joint_names])
        else:
            values = np.array(positions, dtype=float).reshape(-1)
            if values.shape != (n,):
                raise ValueError(f'locked positions must have {n} entries '
                                 f'({", ".join(self.locked_joint_names)}), got {values.size}')
        if not np.isfinite(values).all():
            raise ValueError(f'locked positions must be finite, got {values.tolist()}')
        return values

    # -- derived URDFs --------------------------------------------------

    def to_xml(self, locked_positions=None, geometry: bool = True) -> str:
        """
        Return the URDF with every locked joint turned fixed at its position.

        The fixed joint's origin is the joint's origin composed with its motion
        (a rotation about the axis, or a translation along it), so the links
        sit where the locked joint holds them. ``geometry=False`` drops every
        ``<visual>`` and ``<collision>`` (for engines that should load no
        meshes and simulate no contact).
        """
        positions = dict(zip(self.locked_joint_names, self.lock_positions(locked_positions)))
        for name in self.mimic_joint_names:          # a mimic of a locked leader is locked too
            joint = self._joints[name]
            if joint.mimic in positions:
                positions[name] = (joint.mimic_multiplier * positions[joint.mimic]
                                   + joint.mimic_offset)
        root = ElementTree.fromstring(self.xml)
        if not geometry:
            for link in root.findall('link'):
                for tag in ('visual', 'collision'):
                    for element in link.findall(tag):
                        link.remove(element)
        for element in root.findall('joint'):
            name = element.get('name')
            if name not in positions:
                continue
            joint = self._joints[name]
            rotation = _rotation(joint.origin_rpy)
            xyz = np.array(joint.origin_xyz)
            if joint.joint_type == 'prismatic':
                xyz = xyz + rotation @ (positions[name] * np.array(joint.axis))
            else:
                rotation = rotation @ _axis_rotation(joint.axis, positions[name])
            for tag in ('origin', 'axis', 'limit', 'dynamics', 'mimic', 'calibration',
                        'safety_controller'):
                for child in element.findall(tag):
                    element.remove(child)
            element.set('type', 'fixed')
            origin = ElementTree.SubElement(element, 'origin')
            origin.set('xyz', ' '.join(repr(float(v)) for v in xyz))
            origin.set('rpy', ' '.join(repr(v) for v in _rpy(rotation)))
        return ElementTree.tostring(root, encoding='unicode')
