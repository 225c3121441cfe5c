"""
Theorem 1 (eqs. 212-262), evaluated from its formulas.

``theorem1`` takes the ingredients of the theorem for a general system:
relative degrees and Hurwitz coefficients per output (eq. 162), the
gradients of the normal-form coordinates along the disturbance channels
(phi_xi, eq. 194; phi_eta, eq. 195), the constants of the chosen J_non
(eqs. 198-200, Assumption 1), eps, k(eps) and the disturbance bound.
``flma_theorem`` builds them for the FLMA (Sections 3-4). Nothing is copied
from the numbers printed in Section 4; where the paper's claims do not follow
from its own formulas, ``conditions_met`` is False and the report says so.
"""

from dataclasses import asdict, dataclass
import math
from typing import Optional, Sequence

from flma_ros.params.checks import per_joint, positive
from flma_ros.sim.disturbance import Disturbance
import numpy as np
from scipy.linalg import solve_continuous_lyapunov

#: Section 4's text says k(eps) = 2000 sqrt(eps); eq. (203) prints 20000 sqrt(eps).
K_GAIN_SECTION_4 = 2000.0
K_GAIN_EQ_203 = 20000.0
#: The default: Section 4's printed H12 = -0.1 eps^(-1/4) follows from eq. (214) only with
#: k = 20000 sqrt(eps) (H12 = -omega3 M / sqrt(2 k omega1 gamma) = -2 / sqrt(400 sqrt(eps))),
#: so "2000" in Section 4 is the typo (docs/model.md).
K_GAIN_PAPER = K_GAIN_EQ_203


@dataclass(frozen=True)
class LyapunovConstants:
    """
    Constants of J_non: eqs. (198)-(200) and Assumption 1 (eq. 184).

    The FLMA's J_non = sum eta_k^2 with rho_non(eta, 0) = -eta (eqs. 205-210)
    gives omega_1 = omega_2 = 1, omega_3 = 2, 16 alpha_x = 2 and M_non = 1.
    """

    omega1: float = 1.0
    omega2: float = 1.0
    omega3: float = 2.0
    alpha_x: float = 0.125
    m_non: float = 1.0


@dataclass(frozen=True)
class TheoremResult:
    """Every quantity of Theorem 1 for one configuration."""

    eps: float
    k: float
    H11: float
    H12: float
    H22: float
    H_min_eigenvalue: float
    alpha_s: float
    T: float
    T1: float
    T2: float
    delta_max: float
    delta_min: float
    rate: float
    radius: float
    gamma_max: float
    gamma_min: float
    phi_eta_norm: float
    phi_xi_norms: tuple
    H_positive_definite: bool
    conditions_met: bool
    verdict: str

    def as_dict(self) -> dict:
        """Return the result as plain data (JSON-ready)."""
        data = asdict(self)
        data['phi_xi_norms'] = list(self.phi_xi_norms)
        return {key: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for key, v in data.items()}


def companion(coefficients: Sequence[float]) -> np.ndarray:
    """Return A_c of eq. (162) for [alpha_1, ..., alpha_d] (last row -alpha)."""
    alphas = np.asarray(coefficients, dtype=float)
    d = alphas.size
    a = np.zeros((d, d))
    a[:-1, 1:] = np.eye(d - 1)
    a[-1, :] = -alphas
    return a


def lyapunov_matrix(coefficients: Sequence[float]) -> np.ndarray:
    """Solve (A_c)^T P + P A_c = -I (eq. 178); raise ValueError if A_c is not Hurwitz."""
    a = companion(coefficients)
    if np.max(np.linalg.eigvals(a).real) >= 0.0:
        raise ValueError(f'A_c for alpha = {list(coefficients)} is not Hurwitz')
    p = solve_continuous_lyapunov(a.T, -np.eye(a.shape[0]))
    return 0.5 * (p + p.T)


def theorem1(eps: float, k: float, hurwitz: Sequence[Sequence[float]],
             phi_xi: Sequence[np.ndarray], phi_eta: Optional[np.ndarray],
             disturbance_bound: float, constants: LyapunovConstants = LyapunovConstants()
             ) -> TheoremResult:
    """
    Evaluate Theorem 1.

    Parameters
    ----------
    eps : float
        epsilon of eq. (248).
    k : float
        k(eps) of eq. (239).
    hurwitz : sequence of sequences
        Per output i, the coefficients [alpha_1^i, ..., alpha_d^i] of A_c^i (eq. 162).
    phi_xi : sequence of arrays
        Per output i, the d_oi x p matrix of eq. (194)/(257), eps powers included.
    phi_eta : array or None
        The (n - d_o) x p matrix of eq. (195)/(258); None when d_o = n.
    disturbance_bound : float
        sup_t ||theta_un + theta_noise||, for T1 (eq. 255).
    constants : LyapunovConstants
        omega_1..3, alpha_x, M_non of the chosen J_non.

    """
    eps, k = positive('eps', eps), positive('k', k)
    bound = float(disturbance_bound)
    if not (math.isfinite(bound) and bound >= 0.0):
        raise ValueError(f'disturbance bound must be >= 0, got {disturbance_bound}')
    if len(hurwitz) != len(phi_xi):
        raise ValueError('hurwitz and phi_xi need one entry per output')
    c = constants
    m = len(hurwitz)
    lyapunov = [lyapunov_matrix(a) for a in hurwitz]
    eig = [np.linalg.eigvalsh(p) for p in lyapunov]
    gamma_max = max(float(e[-1]) for e in eig)                      # eq. (181)
    gamma_min = min(float(e[0]) for e in eig)                       # eq. (182)
    phi_xi_norms = tuple(float(np.linalg.norm(np.atleast_2d(f), 2)) for f in phi_xi)
    phi_eta_norm = 0.0 if phi_eta is None else float(np.linalg.norm(np.atleast_2d(phi_eta), 2))
    h11 = 16.0 * c.alpha_x - (121.0 / 22.0) * c.omega3**2 / c.omega1 * phi_eta_norm**2  # (213)
    h12 = -c.omega3 * c.m_non / math.sqrt(2.0 * k * c.omega1 * gamma_min)             # (214)
    h22 = 1.0 / (eps * gamma_max) - float(sum(                                       # (215)
        (121.0 / 22.0) * k * f**2 * np.linalg.norm(p, 2)**2 / (0.5 * eps**2 * e[0])
        for f, p, e in zip(phi_xi_norms, lyapunov, eig)))
    h_matrix = np.array([[h11, h12], [h12, h22]])
    h_min = float(np.linalg.eigvalsh(h_matrix)[0])
    alpha_s = (h11 + h22 - math.sqrt((h11 - h22)**2 + 4.0 * h12**2)) / 4.0         # (217)
    big_t = 2.0 * alpha_s                                                             # (218)
    t1 = (m + 1) / 22.0 * bound**2                                                    # (255)
    t2 = min(c.omega1, 0.5 * k * gamma_min)                                           # (220)
    delta_max = max(c.omega2, 0.5 * k * gamma_max)                                    # (261)
    delta_min = min(c.omega1, 0.5 * k * gamma_min)
    positive_definite = bool(h11 > 0.0 and h_min > 0.0)
    rate_product = big_t * t2
    met = bool(positive_definite and rate_product > 1.0)
    rate = rate_product / delta_max                                                   # (260)
    radius = math.sqrt(t1 / rate_product) if rate_product > 0.0 else math.nan       # (262)
    if met:
        verdict = (f'conditions hold: H is positive definite and T*T2 = {rate_product:.4g} > 1; '
                   f'rate {rate:.4g}, radius {radius:.4g}')
    else:
        reasons = []
        if not positive_definite:
            reasons.append(f'H is not positive definite (H11 = {h11:.4g}, '
                           f'min eigenvalue {h_min:.4g})')
        if not rate_product > 1.0:
            reasons.append(f'T*T2 = {rate_product:.4g} is not > 1')
        verdict = 'conditions fail: ' + '; '.join(reasons) + \
            '. The theorem then guarantees neither the rate nor the radius.'
    return TheoremResult(eps, k, h11, h12, h22, h_min, alpha_s, big_t, t1, t2, delta_max,
                         delta_min, rate, radius, gamma_max, gamma_min, phi_eta_norm,
                         phi_xi_norms, positive_definite, met, verdict)


def flma_theorem(eps: float, alpha: float, k_gain: float,
                 disturbance: Optional[Disturbance] = None,
                 uncertainty_bound: float = 0.0, n_joints: int = 4) -> TheoremResult:
    """
    Theorem 1 for the FLMA with outputs sigma_i = x_(2i-1) + x_(2i) (d_oi = 1).

    phi_xi^i = eps (d sigma_i / dX) q_j* and phi_eta = (d eta_k / dX) q_j* with
    eta_k = x_(2k-1) - y_k (eqs. 135-138), built from the disturbance channels;
    k = k_gain sqrt(eps) (eq. 203: k_gain = 20000). The same holds for any
    arm of ``n_joints`` joints with the same outputs (docs/arms.md): the
    arm's D, C, g are cancelled and enter no constant. ``alpha`` may be one
    value or one per joint.
    """
    eps = positive('eps', eps)
    n = int(n_joints)
    alphas = (np.full(n, positive('alpha', alpha)) if np.ndim(alpha) == 0
              else per_joint('alpha', alpha, require_positive=True, n_joints=n))
    k = positive('k_gain', k_gain) * math.sqrt(eps)
    sigma_gradient = np.zeros((n, 2 * n))
    eta_gradient = np.zeros((n, 2 * n))
    for i in range(n):
        sigma_gradient[i, 2 * i:2 * i + 2] = 1.0
        eta_gradient[i, 2 * i] = 1.0
    if disturbance is None:
        q_star, bound = np.zeros((2 * n, 1)), 0.0
    else:
        if disturbance.n_states != 2 * n:
            raise ValueError(f'the disturbance acts on {disturbance.n_states} states, '
                             f'the arm has {2 * n}')
        q_star, bound = disturbance.q_star, disturbance.sup_norm()
    bound += float(uncertainty_bound)
    phi_xi = [eps * sigma_gradient[i:i + 1] @ q_star for i in range(n)]     # eq. (194)
    phi_eta = eta_gradient @ q_star                                         # eq. (195)
    return theorem1(eps, k, [[a] for a in alphas], phi_xi, phi_eta, bound)


def attractor_radius(eps: float, alpha: float, k_gain: float,
                     disturbance: Optional[Disturbance] = None, n_joints: int = 4):
    """
    Return (radius, source) of the attractor to test membership against.

    The theorem's radius (eq. 262) when its conditions hold; otherwise the
    radius sqrt(T1 / (T T2)) with the constants Section 4 prints (T = 2,
    T2 = 1), the ball the paper claims.
    """
    theorem = flma_theorem(eps, alpha, k_gain, disturbance, n_joints=n_joints)
    if theorem.conditions_met:
        return theorem.radius, 'theorem'
    return (math.sqrt(theorem.T1 / (PAPER_SECTION_4['T'] * PAPER_SECTION_4['T2'])),
            'paper constants T = 2, T2 = 1 (conditions fail)')


#: The constants Section 4 prints for eps = 0.01, to compare with the formulas.
PAPER_SECTION_4 = {'eps': 0.01, 'k': 2000.0 * math.sqrt(0.01), 'alpha_s': 1.0, 'H11': 2.0,
                   'T': 2.0, 'T2': 1.0, 'H22': 100.0 / 0.01, 'H12': -0.1 * 0.01**-0.25}

#: State indices of the FLMA's acceleration rows x2, x4, x6, x8 (eq. 97): the channels
#: through which a model error (theta_un: masses and inertias) enters.
ACCELERATION_CHANNELS = (1, 3, 5, 7)


def channel_matrix(channels: Sequence[int]) -> np.ndarray:
    """Return q_j* as columns (8, p): unit vectors on the given state indices."""
    q_star = np.zeros((8, len(channels)))
    q_star[list(channels), range(len(channels))] = 1.0
    return q_star


def flma_theorem_channels(q_star: np.ndarray, bound: float, eps: float = 0.01,
                          alpha: float = 50.0, k_gain: float = K_GAIN_PAPER) -> TheoremResult:
    """
    Theorem 1 for the FLMA with arbitrary channels q_j* and sup ||theta|| = ``bound``.

    As ``flma_theorem``, with phi_xi (eq. 194) and phi_eta (eq. 195) built from
    the given q_j* (columns, shape (8, p)): for a model error on the
    acceleration rows (``ACCELERATION_CHANNELS``), d sigma_i / dX q_j* = delta_ij
    and d eta / dX q_j* = 0.
    """
    eps, alpha = positive('eps', eps), positive('alpha', alpha)
    k = positive('k_gain', k_gain) * math.sqrt(eps)
    q_star = np.asarray(q_star, dtype=float).reshape(8, -1)
    sigma_gradient = np.zeros((4, 8))
    eta_gradient = np.zeros((4, 8))
    for i in range(4):
        sigma_gradient[i, 2 * i:2 * i + 2] = 1.0                            # eqs. (131)-(134)
        eta_gradient[i, 2 * i] = 1.0                                        # eqs. (135)-(138)
    phi_xi = [eps * sigma_gradient[i:i + 1] @ q_star for i in range(4)]     # eq. (194)
    return theorem1(eps, k, [[alpha]] * 4, phi_xi, eta_gradient @ q_star, bound)  # eq. (195)


def flma_lyapunov(e, eta, k: float, alpha: float = 50.0) -> np.ndarray:
    """
    Return J_lin+non = J_non + k W_lin (eqs. 201, 204, 205) for the FLMA.

    J_non = sum eta_k^2 and W_lin^i = P e_i^2 / 2 with P = 1 / (2 alpha) (eq. 178
    for d_oi = 1; 0.01 for alpha = 50, eq. 183), e = sigma - y (eq. 173 with j = 1).
    """
    p = 1.0 / (2.0 * positive('alpha', alpha))
    return (np.sum(np.square(eta), axis=-1)
            + positive('k', k) * 0.5 * p * np.sum(np.square(e), axis=-1))


@dataclass(frozen=True)
class BoundConstants:
    """
    The constants the bounds of Appendix A need (eqs. 218-220, 255, 261, A.15-A.16).

    ``source`` says where they come from: the formulas (when the theorem's
    conditions hold) or the constants Section 4 prints (when they fail).
    """

    T: float
    T2: float
    T1: float
    delta_max: float
    delta_min: float
    k: float
    gamma_min: float
    outputs: int
    source: str

    @classmethod
    def from_theorem(cls, theorem: TheoremResult, outputs: int = 4) -> 'BoundConstants':
        """Return the constants of a theorem evaluation whose conditions hold."""
        if not theorem.conditions_met:
            raise ValueError('the theorem conditions fail: its bounds do not apply')
        return cls(theorem.T, theorem.T2, theorem.T1, theorem.delta_max, theorem.delta_min,
                   theorem.k, theorem.gamma_min, outputs, 'formulas (conditions hold)')

    @classmethod
    def printed(cls, theorem: TheoremResult, outputs: int = 4) -> 'BoundConstants':
        """Return Section 4's printed T = 2, T2 = 1 with the other constants of ``theorem``."""
        return cls(PAPER_SECTION_4['T'], PAPER_SECTION_4['T2'], theorem.T1, theorem.delta_max,
                   theorem.delta_min, theorem.k, theorem.gamma_min, outputs,
                   'printed T = 2, T2 = 1 (conditions fail)')

    def as_dict(self) -> dict:
        """Return the constants as plain data."""
        return asdict(self)


def appendix_bounds(c: BoundConstants, t, j0: float, norm0_sq: float,
                    noise_sq_integral=None) -> dict:
    """
    Return the right-hand sides of the bounds of Theorem 1's proof along the times t.

    Parameters
    ----------
    c : BoundConstants
        T, T2, T1, Dmax, Dmin, k, gamma_min and the number of outputs m.
    t : array_like, shape (K,)
        Times since t0 [s].
    j0 : float
        J_lin+non(t0) (``flma_lyapunov`` of the initial errors).
    norm0_sq : float
        ||[e(t0); eta(t0)]||^2.
    noise_sq_integral : array_like, shape (K,), optional
        int_t0^t ||theta_un + theta_noise||^2 dtau (0 without disturbance).

    Returns
    -------
    dict of arrays, shape (K,)
        ``lyapunov_216``: J(t) <= J0 e^(-T t) + T1 (1 - e^(-T t)) / T, from
        eq. (216) with gamma_min(H) = T (eq. 221) and (m+1)/22 sup||theta||^2 = T1;
        ``lyapunov_A19``: J(t) <= J0 e^(-T T2 t / Dmax) + Dmax T1 / (T T2);
        ``pointwise_A20``: |y_oi - y_track^i| <= sqrt(2 J0 / (k gamma)) e^(-T T2 t / (2 Dmax))
        + sqrt(2 Dmax T1 / (k gamma T T2)) (eqs. A.20-A.21, Definition 2's eq. 186);
        ``integral_A5``: int (y_oi - y_track^i)^2 <= J0 / (T T2) + (m+1) / (22 T T2)
        int ||theta||^2 (eqs. A.5-A.6, Definition 2's eq. 187);
        ``norm_A26``: ||[e; eta]||^2 <= (Dmax / Dmin) ||.(t0)||^2 e^(-T T2 t / Dmax)
        + (T1 / (T T2)) (Dmax / Dmin) (eq. A.26).

    """
    t = np.asarray(t, dtype=float)
    tt2 = c.T * c.T2
    rate = tt2 / c.delta_max                                                   # eq. (260)
    noise = np.zeros_like(t) if noise_sq_integral is None else np.asarray(noise_sq_integral)
    ratio = c.delta_max / c.delta_min
    return {
        'lyapunov_216': j0 * np.exp(-c.T * t) + c.T1 * -np.expm1(-c.T * t) / c.T,
        'lyapunov_A19': j0 * np.exp(-rate * t) + c.delta_max * c.T1 / tt2,
        'pointwise_A20': (math.sqrt(2.0 * j0 / (c.k * c.gamma_min)) * np.exp(-0.5 * rate * t)
                          + math.sqrt(2.0 * c.delta_max * c.T1 / (c.k * c.gamma_min * tt2))),
        'integral_A5': j0 / tt2 + (c.outputs + 1) / (22.0 * tt2) * noise,
        'norm_A26': ratio * norm0_sq * np.exp(-rate * t) + c.T1 / tt2 * ratio,
    }
