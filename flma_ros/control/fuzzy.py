"""
The paper's fuzzy baseline (Section 5): a Mamdani fuzzy PD controller per joint.

Inputs e = theta - y and e' = theta' - y', scaled into [-1, 1]; seven
triangular sets NB, NM, NS, ZE, PS, PM, PB on each universe (Figs. 8-10,
evenly spaced peaks at -1, -2/3, ..., 1); the Mac Vicar-Whelan rule base
(Table 1); min for AND and implication, max for aggregation, and the
centroid of the aggregated set on a sampled output universe (the
piecewise-linear centroid, as scikit-fuzzy's ``defuzz(..., 'centroid')``).
The crisp output in [-1, 1] is scaled to a torque.
"""

from flma_ros.arm.dynamics import ArmDynamics
from flma_ros.control.base import Controller
from flma_ros.control.reference import ReferenceSample
from flma_ros.params.checks import per_joint
import numpy as np

LABELS = ('NB', 'NM', 'NS', 'ZE', 'PS', 'PM', 'PB')
#: Table 1: rows e' = NB..PB, columns e = NB..PB.
RULES = (
    ('PB', 'PB', 'PB', 'PB', 'PM', 'PS', 'ZE'),
    ('PB', 'PB', 'PB', 'PM', 'PS', 'ZE', 'NS'),
    ('PB', 'PB', 'PM', 'PS', 'ZE', 'NS', 'NM'),
    ('PB', 'PM', 'PS', 'ZE', 'NS', 'NM', 'NB'),
    ('PM', 'PS', 'ZE', 'NS', 'NM', 'NB', 'NB'),
    ('PS', 'ZE', 'NS', 'NM', 'NB', 'NB', 'NB'),
    ('ZE', 'NS', 'NM', 'NB', 'NB', 'NB', 'NB'),
)
CENTRES = np.linspace(-1.0, 1.0, len(LABELS))
HALF_WIDTH = CENTRES[1] - CENTRES[0]


def memberships(x: np.ndarray) -> np.ndarray:
    """Return the 7 triangular memberships of x (clipped to [-1, 1]), shape x.shape + (7,)."""
    x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
    return np.maximum(0.0, 1.0 - np.abs(x[..., None] - CENTRES) / HALF_WIDTH)


def centroid(universe: np.ndarray, membership: np.ndarray) -> np.ndarray:
    """Centroid of the piecewise-linear set through (universe, membership), along the last axis."""
    x1, x2 = universe[:-1], universe[1:]
    y1, y2 = membership[..., :-1], membership[..., 1:]
    h = x2 - x1
    area = np.sum(0.5 * h * (y1 + y2), axis=-1)
    moment = np.sum(h / 6.0 * (y1 * (2.0 * x1 + x2) + y2 * (x1 + 2.0 * x2)), axis=-1)
    return moment / np.maximum(area, np.finfo(float).eps)


class FuzzyInference:
    """
    The Mamdani inference of one normalized fuzzy PD rule base, vectorized.

    Parameters
    ----------
    resolution : int
        Number of samples of the output universe [-1, 1], 6 k + 1.

    """

    def __init__(self, resolution: int):
        if int(resolution) != resolution or resolution < 7 or (resolution - 1) % 6:
            raise ValueError(f'resolution must be 6 k + 1 (>= 7) so that every set peak '
                             f'lies on the output universe, got {resolution!r}')
        self.universe = np.linspace(-1.0, 1.0, int(resolution))
        # Rules grouped by their output set, for a max per set with reduceat.
        rule_output = np.array([LABELS.index(out) for row in RULES for out in row])
        self._rule_order = np.argsort(rule_output, kind='stable')
        self._group_starts = np.searchsorted(rule_output[self._rule_order], np.arange(len(LABELS)))
        # Every output sample lies in at most two neighbouring sets: their indices and
        # memberships, so that aggregation is O(resolution), not O(7 resolution).
        sets = memberships(self.universe)                                 # (R, 7)
        lower = np.clip(np.searchsorted(CENTRES, self.universe, side='right') - 1, 0, 5)
        self._lower, self._upper = lower, lower + 1
        rows = np.arange(self.universe.size)
        self._lower_mu, self._upper_mu = sets[rows, lower], sets[rows, lower + 1]

    def __call__(self, error: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Return the crisp output in [-1, 1] for normalized inputs of any matching shape."""
        mu_e, mu_rate = memberships(error), memberships(rate)
        firing = np.minimum(mu_rate[..., :, None], mu_e[..., None, :])      # (..., 7 e', 7 e)
        firing = firing.reshape(firing.shape[:-2] + (-1,))[..., self._rule_order]
        strength = np.maximum.reduceat(firing, self._group_starts, axis=-1)  # (..., 7)
        aggregated = np.maximum(np.minimum(strength[..., self._lower], self._lower_mu),
                                np.minimum(strength[..., self._upper], self._upper_mu))
        return centroid(self.universe, aggregated)


class Fuzzy(Controller):
    """
    Fuzzy PD torque per joint.

    tau_i = torque_scale_i * fuzzy(e_i / error_scale_i, e'_i / rate_scale_i).

    Parameters
    ----------
    error_scale, rate_scale, torque_scale : float or sequence of n float
        Input normalizations [rad], [rad/s] and output scale [N m].
    gravity_model : ArmDynamics or None
        When given, g(theta) is added to the fuzzy torque (the rule base alone
        cannot hold the arm against gravity without a steady error).
    resolution : int
        Samples of the output universe.
    n_joints : int, optional
        Number of joints; the gravity model's by default (required without one).

    """

    method = 'fuzzy'

    def __init__(self, error_scale, rate_scale, torque_scale, gravity_model, resolution: int,
                 n_joints=None):
        if gravity_model is not None and not isinstance(gravity_model, ArmDynamics):
            raise ValueError('gravity_model must be an ArmDynamics or None')
        if n_joints is None:
            if gravity_model is None:
                raise ValueError('n_joints is needed without a gravity model')
            n_joints = gravity_model.n_joints
        elif gravity_model is not None and n_joints != gravity_model.n_joints:
            raise ValueError(f'n_joints {n_joints} differs from the '
                             f'{gravity_model.n_joints} joints of the gravity model')
        self.error_scale = per_joint('error_scale', error_scale, True, n_joints=n_joints)
        self.rate_scale = per_joint('rate_scale', rate_scale, True, n_joints=n_joints)
        self.torque_scale = per_joint('torque_scale', torque_scale, True, n_joints=n_joints)
        self.gravity_model = gravity_model
        self.inference = FuzzyInference(resolution)

    def torque(self, t, q, qd, reference: ReferenceSample) -> np.ndarray:
        """Return the scaled fuzzy output, plus g(q) when gravity compensation is on."""
        error = (np.asarray(q) - reference.position) / self.error_scale
        rate = (np.asarray(qd) - reference.velocity) / self.rate_scale
        tau = self.torque_scale * self.inference(error, rate)
        if self.gravity_model is not None:
            tau = tau + self.gravity_model.gravity(q)
        return tau

    def describe(self) -> dict:
        """Return the settings as plain data."""
        return {'method': self.method, 'error_scale': self.error_scale.tolist(),
                'rate_scale': self.rate_scale.tolist(),
                'torque_scale': self.torque_scale.tolist(),
                'gravity_compensation': self.gravity_model is not None,
                'resolution': int(self.inference.universe.size)}


__all__ = ['Fuzzy', 'FuzzyInference', 'centroid', 'memberships', 'LABELS', 'RULES']
