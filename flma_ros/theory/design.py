"""
``design``: the paper's six-step algorithm (Theorem 1, eqs. 225-262) for any input-affine system.

A SPEC (YAML, or a Python file defining ``SPEC``) describes
x' = f(x) + sum_j g_j(x) u_j + sum_j q_j* theta_noise_j with outputs sigma_i(x):

.. code-block:: yaml

    states: [x1, x2]
    f: [atan(x2), 0]
    g: [[0, 1]]                # one n-vector per input
    outputs: [x1]
    reference: [sin(t)]        # y_track^i(t), differentiated symbolically
    disturbance: [[1, 0]]      # q_j*, one n-vector per channel
    disturbance_bound: 0.1     # sup ||theta_un + theta_noise||
    eps: 1.0
    alpha: [[52, 52]]          # Hurwitz coefficients alpha_1..alpha_d per output
    k_gain: 2000               # k(eps) = k_gain sqrt(eps)
    eta: []                    # phi_non (eq. 237) when d_o < n
    j_non: {omega1: 1, omega2: 1, omega3: 2, alpha_x: 0.125, m_non: 1}

``design(spec)`` runs Steps 1-6 and returns a Design: the relative degrees
and decoupling matrix (Step 1), the normal form and involutivity (Step 2),
the Lyapunov matrices (Step 3), the J_non checks (Step 4), Theorem 1 (Step 5,
``flma_ros.theory.theorem1``) and the controller of eq. (245) as a numpy function
(Step 6), with its sampled-data check at a control rate (SampledGain). A
failed step raises DesignError naming it.

This module is the computation only; the readable report, the expressions
file and the ``design`` command line are ``flma_ros.tools.design``.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
import runpy
from typing import Callable, List, NamedTuple, Optional, Tuple

from flma_ros.params.spec import suggestion
from flma_ros.theory.theorem1 import lyapunov_matrix, LyapunovConstants, theorem1
import numpy as np

SAMPLES = 200
SYMBOLIC_LIMIT = 400        # count_ops above which a check is done on samples instead
CLUSTER = 1e-4              # held-loop poles closer than this are placed as repeated ones


class DesignError(ValueError):
    """A SPEC that fails a step; the message names the step."""


@dataclass
class Design:
    """Everything the six steps derive."""

    states: list
    relative_degrees: List[int]
    decoupling_matrix: object               # sympy Matrix A(x) (eq. 233)
    nonsingular: str                        # how A was found nonsingular
    xi: list                                # eq. (236): L_f^k sigma_i
    eta: list                               # eq. (237)
    involutive: str
    lyapunov: List[np.ndarray]              # P^i (eq. 178)
    j_non: dict
    theorem: object                         # theory.TheoremResult
    control: Callable                       # u = control(t, x)
    law: List[str] = field(default_factory=list)
    u_b: list = field(default_factory=list)  # eq. (246), sympy
    u_v: list = field(default_factory=list)  # eq. (248), sympy
    sampled: List['SampledGain'] = field(default_factory=list)   # Step 6 at a control rate

    def report(self) -> dict:
        """Return the derived quantities and each step's verdict as plain data."""
        return {
            'step1': {'relative_degrees': self.relative_degrees,
                      'decoupling_matrix': [[str(e) for e in row]
                                            for row in self.decoupling_matrix.tolist()],
                      'nonsingular': self.nonsingular},
            'step2': {'xi': [[str(e) for e in group] for group in self.xi],
                      'eta': [str(e) for e in self.eta], 'involutive': self.involutive},
            'step3': {'lyapunov': [p.tolist() for p in self.lyapunov]},
            'step4': self.j_non,
            'step5': self.theorem.as_dict(),
            'step6': {'control_law': self.law,
                      'sampled': [g.as_dict() for g in self.sampled]},
        }


def _sympy():
    import sympy
    return sympy


def load_spec(path) -> dict:
    """Read a SPEC file (YAML, or Python defining ``SPEC``); raise DesignError if malformed."""
    path = Path(path)
    if not path.is_file():
        raise DesignError(f'SPEC: no such file {path}')
    if path.suffix == '.py':
        try:
            spec = runpy.run_path(str(path)).get('SPEC')
        except Exception as exc:  # noqa: B902 - a user's Python file
            raise DesignError(f'SPEC: {path} failed to run: {exc}') from None
    else:
        import yaml
        from flma_ros.params.files import yaml_problem
        try:
            spec = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            raise DesignError(f'SPEC: {path} is not valid YAML: {yaml_problem(exc)}') from None
    if not isinstance(spec, dict):
        raise DesignError(f'SPEC: {path} must define a mapping (YAML) or SPEC = {{...}} (Python)')
    return spec


class _System(NamedTuple):
    """A parsed SPEC: sympy, the states, t, n and the expressions of the system."""

    sp: object
    states: list
    t: object
    n: int
    f: object                   # sympy Matrix
    g: list                     # one sympy Matrix per input
    outputs: list
    references: list
    disturbance: list           # q_j*, one sympy Matrix per channel
    eta: list


#: the keys of a SPEC (docs/design.md describes each), and of its j_non mapping
KEYS = ('states', 'f', 'g', 'outputs', 'reference', 'disturbance', 'disturbance_bound', 'eps',
        'alpha', 'k_gain', 'eta', 'j_non', 'rate', 'parameters')
J_NON_KEYS = ('omega1', 'omega2', 'omega3', 'alpha_x', 'm_non', 'expression')


def _check_keys(mapping, known, what: str) -> None:
    """Refuse a key design does not use, with the nearest known one (or the list)."""
    for key in mapping:
        if key not in known:
            hint = suggestion(str(key), known) or f" (the keys are {', '.join(known)})"
            raise DesignError(f'SPEC: unknown {what}key {key!r}{hint}')


def _parameters(spec: dict, sp, taken) -> dict:
    """Return the SPEC's ``parameters`` as {name: sympy number}, checked."""
    parameters = spec.get('parameters') or {}
    if not isinstance(parameters, dict):
        raise DesignError('SPEC: parameters must be a mapping of names to numbers')
    out = {}
    for name, value in parameters.items():
        if not (isinstance(name, str) and name.isidentifier()) or name in taken:
            raise DesignError(f'SPEC: parameter {name!r} must be a name that is no state or t')
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value):
            raise DesignError(f'SPEC: parameter {name!r} must be a finite number, got '
                              f'{value!r}')
        out[name] = sp.Float(value)
    return out


def _unknown_symbols(sp, e, known: dict, what: str, kind: str) -> None:
    """Refuse an expression with a symbol (or function) that is none of ``known``."""
    functions = sorted(str(f.func) for f in e.atoms(sp.core.function.AppliedUndef))
    if functions:
        raise DesignError(f'SPEC: {what} uses the function {functions[0]!r}, which sympy does '
                          'not know')
    unknown = sorted(str(s) for s in e.free_symbols if str(s) not in known)
    if unknown:
        raise DesignError(f'SPEC: {what} uses {unknown[0]!r}, which is no {kind}'
                          f'{suggestion(unknown[0], known)}')


def _parse(spec: dict) -> _System:
    sp = _sympy()
    _check_keys(spec, KEYS, '')
    _check_keys(spec.get('j_non') or {}, J_NON_KEYS, 'j_non ')
    for key in ('states', 'f', 'g', 'outputs'):
        if key not in spec:
            raise DesignError(f'SPEC: missing {key!r}')
    states = sp.symbols(list(spec['states'])) if not all(
        isinstance(s, sp.Symbol) for s in spec['states']) else list(spec['states'])
    states = list(states) if isinstance(states, (list, tuple)) else [states]
    t = sp.Symbol('t')
    names = {str(s): s for s in states}
    names['t'] = t
    names.update(_parameters(spec, sp, names))    # declared parameters: their numbers

    def expr(value, what):
        try:
            e = value if isinstance(value, sp.Basic) else sp.sympify(value, locals=names)
        except (sp.SympifyError, TypeError, SyntaxError) as exc:
            raise DesignError(f'SPEC: cannot parse {what} {value!r}: {exc}') from None
        if isinstance(e, sp.Basic):
            _unknown_symbols(sp, e, names, what, 'state, parameter or t')
        return e

    def vector(values, what):
        if len(values) != len(states):
            raise DesignError(f'SPEC: {what} has {len(values)} entries for {len(states)} states')
        return sp.Matrix([expr(v, f'{what}[{i}]') for i, v in enumerate(values)])

    n = len(states)
    f = vector(spec['f'], 'f')
    g = [vector(column, f'g[{j}]') for j, column in enumerate(spec['g'])]
    outputs = [expr(v, f'outputs[{i}]') for i, v in enumerate(spec['outputs'])]
    if len(g) != len(outputs):
        raise DesignError(f'SPEC: {len(g)} inputs for {len(outputs)} outputs: the decoupling '
                          'matrix must be square')
    references = [expr(v, f'reference[{i}]') for i, v in
                  enumerate(spec.get('reference', [0] * len(outputs)))]
    if len(references) != len(outputs):
        raise DesignError('SPEC: one reference per output')
    disturbance = [vector(q, f'disturbance[{j}]') for j, q in
                   enumerate(spec.get('disturbance', []))]
    eta = [expr(v, f'eta[{i}]') for i, v in enumerate(spec.get('eta', []))]
    expression = (spec.get('j_non') or {}).get('expression')
    if expression:                          # checked even where Step 4 has nothing to check
        _j_non_expression(sp, expression, sp.symbols(f'eta1:{len(eta) + 1}'))
    for e in [*f, *outputs, *eta] + [x for col in g for x in col]:
        if t in e.free_symbols:
            raise DesignError('SPEC: f, g, outputs and eta must not depend on t')
    return _System(sp, states, t, n, f, g, outputs, references, disturbance, eta)


def _lie(expr, field_, states):
    sp = _sympy()
    return sp.expand(sum(sp.diff(expr, x) * fx for x, fx in zip(states, field_)))


def _is_zero(expr, states, rng):
    sp = _sympy()
    if expr == 0:
        return True
    if sp.count_ops(expr) <= SYMBOLIC_LIMIT:
        return sp.simplify(expr) == 0
    fn = sp.lambdify(states, expr, 'numpy')
    return all(abs(fn(*x)) < 1e-9 for x in rng.uniform(-2, 2, (20, len(states))))


def _samples(states, rng):
    return rng.uniform(-2.0, 2.0, (SAMPLES, len(states)))


def design(spec: dict, seed: int = 0, rate: Optional[float] = None) -> Design:
    """
    Run Steps 1-6 on a SPEC mapping; raise DesignError naming the step that fails.

    ``rate`` [Hz] (else the SPEC's ``rate``, else none) is the control rate
    at which Step 6 checks the sampled-data loop.
    """
    system = _parse(spec)
    rate = _control_rate(spec.get('rate') if rate is None else rate)
    rng = np.random.default_rng(seed)
    degrees, chains, a_matrix, nonsingular = _step1(system, rng)
    involutive = _step2(system, degrees, chains, rng)
    alpha, lyapunov, eps = _step3(spec, degrees)
    # Step 4: the J_non conditions (eqs. 242-244) for the given constants
    constants = LyapunovConstants(**{k: float(v) for k, v in
                                     (spec.get('j_non') or {}).items() if k != 'expression'})
    j_non = {'checked': False, 'reason': 'd_o = n: no internal dynamics, Step 4 omitted'}
    if system.eta:
        j_non = _check_j_non(spec, system.sp, system.states, system.f, system.g, chains,
                             system.eta, system.references, system.t, constants, rng)
    theorem = _step5(spec, system, degrees, chains, alpha, eps, constants, rng)
    # Step 6: the controller (eqs. 245-248) as a numpy function
    control, law, u_b, u_v = _controller(system.sp, system.states, system.t, system.f, a_matrix,
                                         chains, degrees, system.references, alpha, eps)
    sampled = [] if rate is None else [sampled_gains([float(v) for v in a], eps, 1.0 / rate)
                                       for a in alpha]
    return Design(system.states, degrees, a_matrix, nonsingular, chains, system.eta,
                  involutive, lyapunov, j_non, theorem, control, law, u_b, u_v, sampled)


def _control_rate(rate):
    """Return the control rate [Hz] or None; raise DesignError if it is not a positive number."""
    if rate is not None:
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or \
                not (math.isfinite(rate) and rate > 0):
            raise DesignError(f'Step 6: rate must be a positive number of Hz, got {rate!r}')
    return rate


def _step1(system: _System, rng):
    """Return the relative degrees, the chains L_f^k sigma_i, A(x) and how A is nonsingular."""
    sp, states, f, g, n = system.sp, system.states, system.f, system.g, system.n
    # Step 1: vector relative degree (eq. 232) and decoupling matrix (eq. 233)
    degrees, lie_chains, rows = [], [], []
    for i, sigma in enumerate(system.outputs):
        chain = [sigma]
        for d in range(1, n + 1):
            lg = [_lie(chain[-1], gj, states) for gj in g]
            if not all(_is_zero(e, states, rng) for e in lg):
                degrees.append(d)
                rows.append(lg)
                lie_chains.append(chain)
                break
            chain.append(_lie(chain[-1], f, states))
        else:
            raise DesignError(f'Step 1: the relative degree of output {i + 1} ({sigma}) is not '
                              f'defined: L_g L_f^k sigma = 0 for every k < n = {n}')
    a_matrix = sp.Matrix(rows)
    return degrees, lie_chains, a_matrix, _nonsingular(sp, states, a_matrix, rng)


def _nonsingular(sp, states, a_matrix, rng) -> str:
    """Return how the decoupling matrix was found nonsingular; raise DesignError if it is not."""
    det = a_matrix.det() if sum(sp.count_ops(e) for e in a_matrix) <= SYMBOLIC_LIMIT else None
    if det is not None and sp.simplify(det).is_number:
        if abs(float(det)) < 1e-12:
            raise DesignError(f'Step 1: the decoupling matrix A = {a_matrix.tolist()} is '
                              'singular (det A = 0)')
        return f'symbolically: det A = {sp.simplify(det)}'
    a_fn = sp.lambdify(states, a_matrix, 'numpy')
    dets = [abs(np.linalg.det(np.asarray(a_fn(*x), dtype=float)))
            for x in _samples(states, rng)]
    if min(dets) < 1e-9:
        raise DesignError('Step 1: the decoupling matrix is singular at a sampled state '
                          f'(min |det A| = {min(dets):.3g})')
    nonsingular = f'on {SAMPLES} sampled states: min |det A| = {min(dets):.4g}'
    if det is not None:
        nonsingular = f'det A = {sp.simplify(det)}; ' + nonsingular
    return nonsingular


def _step2(system: _System, degrees, lie_chains, rng) -> str:
    """Check the normal form (xi, eta); return how G was found involutive (eq. 235)."""
    sp, states, g, eta, n = system.sp, system.states, system.g, system.eta, system.n
    d_total = sum(degrees)
    # Step 2: normal form (eqs. 236-238) and involutivity of G (eq. 235)
    if d_total < n and len(eta) != n - d_total:
        raise DesignError(f'Step 2: d_o = {d_total} < n = {n}: give {n - d_total} eta '
                          f'coordinates (phi_non, eq. 237), got {len(eta)}')
    for k, phi in enumerate(eta):
        for j, gj in enumerate(g):
            if not _is_zero(_lie(phi, gj, states), states, rng):
                raise DesignError(f'Step 2: L_g{j + 1} eta{k + 1} != 0 (eq. 238) for '
                                  f'eta{k + 1} = {phi}')
    jac = sp.Matrix([e for chain in lie_chains for e in chain] + eta).jacobian(states)
    jac_fn = sp.lambdify(states, jac, 'numpy')
    ranks = [np.linalg.matrix_rank(np.asarray(jac_fn(*x), dtype=float))
             for x in _samples(states, rng)[:50]]
    if min(ranks) < n:
        raise DesignError('Step 2: the coordinates (xi, eta) are not a change of coordinates '
                          '(their Jacobian is singular at a sampled state)')
    return _involutive(sp, states, g, rng)


def _involutive(sp, states, g, rng) -> str:
    """Return how G = span{g_j} was found involutive (eq. 235); raise DesignError if not."""
    g_matrix = sp.Matrix.hstack(*g)
    brackets = [g[b].jacobian(states) * g[a] - g[a].jacobian(states) * g[b]
                for a in range(len(g)) for b in range(a + 1, len(g))]
    involutive = 'one input: trivially involutive' if len(g) == 1 else ''
    if brackets:
        both = sp.lambdify(states, [g_matrix, *brackets], 'numpy')
        for x in _samples(states, rng)[:50]:
            mats = [np.asarray(mat, dtype=float) for mat in both(*x)]
            base = np.linalg.matrix_rank(mats[0])
            if np.linalg.matrix_rank(np.hstack(mats)) > base:
                raise DesignError('Step 2: the distribution G = span{g_j} is not involutive '
                                  '(eq. 235)')
        involutive = 'every [g_a, g_b] lies in G on 50 sampled states'
    return involutive


def _step3(spec: dict, degrees):
    """Return (alpha, the Lyapunov matrices P^i, eps); raise DesignError if unusable."""
    # Step 3: Hurwitz gains and Lyapunov matrices (eqs. 162, 178)
    alpha = spec.get('alpha')
    if alpha is None or len(alpha) != len(degrees) or \
            any(len(a) != d for a, d in zip(alpha, degrees)):
        raise DesignError(f'Step 3: alpha needs {degrees} coefficients per output, got {alpha}')
    try:
        lyapunov = [lyapunov_matrix([float(v) for v in a]) for a in alpha]
    except ValueError as exc:
        raise DesignError(f'Step 3: {exc}') from None
    eps = float(spec.get('eps', 0.01))
    if not (eps > 0 and math.isfinite(eps)):
        raise DesignError(f'Step 3: eps must be positive, got {eps}')
    return alpha, lyapunov, eps


def _step5(spec: dict, system: _System, degrees, lie_chains, alpha, eps, constants, rng):
    """Return Theorem 1's result with phi_xi and phi_eta from the disturbance channels."""
    sp, states, eta, q_star = system.sp, system.states, system.eta, system.disturbance
    # Step 5: Theorem 1 with phi from the disturbance channels (eqs. 257-258)
    phi_xi, phi_eta = [], None
    points = _samples(states, rng)
    if q_star:
        for i, chain in enumerate(lie_chains):
            rows_fn = sp.lambdify(states, sp.Matrix(
                [[eps ** (k + 1) * (sp.Matrix([e]).jacobian(states) * q)[0] for q in q_star]
                 for k, e in enumerate(chain)]), 'numpy')
            phi_xi.append(max((np.asarray(rows_fn(*x), dtype=float) for x in points),
                              key=lambda mat: np.linalg.norm(mat, 2)))
        if eta:
            eta_fn = sp.lambdify(states, sp.Matrix(
                [[(sp.Matrix([e]).jacobian(states) * q)[0] for q in q_star] for e in eta]),
                'numpy')
            phi_eta = max((np.asarray(eta_fn(*x), dtype=float) for x in points),
                          key=lambda mat: np.linalg.norm(mat, 2))
    else:
        phi_xi = [np.zeros((d, 1)) for d in degrees]
    k = float(spec.get('k_gain', 2000.0)) * math.sqrt(eps)
    return theorem1(eps, k, [[float(v) for v in a] for a in alpha], phi_xi, phi_eta,
                    float(spec.get('disturbance_bound', 0.0)), constants)


class SampledGain(NamedTuple):
    """
    One output's error loop e^(d) = -sum_k K_k e^(k) sampled every T under zero-order hold.

    The continuous gains are eq. (248)'s K_k = eps^(k-d) alpha_(k+1); the
    exact ones place the held loop's poles at exp(lambda_i T), the images of
    the continuous poles lambda_i, so that the samples decay as the
    continuous loop does. For d = 1: K = (1 - exp(-alpha T / eps)) / T.
    """

    period: float
    continuous_gains: Tuple[float, ...]
    continuous_radius: float            # largest |z| of the held loop with those gains
    stable: bool                        # continuous_radius < 1
    exact_gains: Tuple[float, ...]
    exact_poles: Tuple[complex, ...]    # exp(lambda_i T)

    def as_dict(self) -> dict:
        """Return the fields as plain data."""
        return {'period': self.period, 'continuous_gains': list(self.continuous_gains),
                'continuous_spectral_radius': self.continuous_radius,
                'continuous_stable': self.stable, 'exact_gains': list(self.exact_gains),
                'exact_poles': [str(complex(p)) if abs(complex(p).imag) > 0 else float(p.real)
                                for p in self.exact_poles]}


def held_chain(order: int, period: float):
    """Return (Ad, Bd) of d integrators x = [e, e', ..., e^(d-1)] under zero-order hold."""
    from scipy.signal import cont2discrete
    a = np.eye(order, k=1)                                          # x_k' = x_(k+1)
    b = np.eye(order)[:, -1:]                                       # x_(d-1)' = v
    ad, bd, _, _, _ = cont2discrete((a, b, np.eye(order), np.zeros((order, 1))), period,
                                    method='zoh')
    return ad, bd[:, 0]


def sampled_gains(alpha, eps: float, period: float) -> SampledGain:
    """Return the sampled-data check of one output (alpha_1..alpha_d of eq. 162)."""
    order = len(alpha)
    gains = np.array([eps ** (k - order) * alpha[k] for k in range(order)])
    ad, bd = held_chain(order, period)
    radius = float(np.max(np.abs(np.linalg.eigvals(ad - np.outer(bd, gains)))))
    poles = np.roots(np.concatenate([[1.0], gains[::-1]]))          # s^d + sum K_k s^k
    images = np.exp(poles * period)
    exact = _placed_gains(ad, bd, images) if _distinct(images) else \
        _repeated_gains(poles, period)
    return SampledGain(float(period), tuple(gains.tolist()), radius, radius < 1.0,
                       tuple(float(v) for v in exact), tuple(images.tolist()))


def _distinct(images) -> bool:
    """
    Tell whether no two held-loop poles are closer than CLUSTER.

    place_poles rejects a pole repeated more than rank(Bd) = 1 times, and
    loses digits as poles merge (the single input's gain comes from the
    closed loop's eigenvectors, which turn parallel); np.roots splits a root
    of multiplicity m into a cluster about 1e-16^(1/m) wide, so exact
    repetition alone does not find them.
    """
    gaps = np.abs(images[:, None] - images[None, :])[np.triu_indices(images.size, 1)]
    return not (gaps.size and gaps.min() < CLUSTER)


def _placed_gains(ad, bd, images) -> np.ndarray:
    """Return K with eig(Ad - Bd K) = images (scipy.signal.place_poles)."""
    from scipy.signal import place_poles
    return place_poles(ad, bd[:, None], images).gain_matrix[0]


def _repeated_gains(poles, period: float) -> np.ndarray:
    """
    Return K with eig(Ad - Bd K) = exp(poles T) from the held chain's characteristic polynomial.

    For repeated (or clustered) poles. With M = Ad - I (nilpotent, M^d = 0),
    det(w I - M + Bd K) = w^d + sum_j (K M^j Bd) w^(d-1-j) in w = z - 1
    (matrix determinant lemma), so K M^j Bd must be the coefficients c_j of
    prod_i (w - (exp(lambda_i T) - 1)). With S = diag(1, T, ..., T^(d-1)),
    M = S^-1 M1 S and Bd = T^d S^-1 b1, where M1[i, j] = 1/(j-i)! (j > i)
    and b1[i] = 1/(d-i)! do not depend on T: K_k = T^(k-d) (c W1^-1)_k with
    W1 = [b1, M1 b1, ..., M1^(d-1) b1], small and well conditioned.
    """
    order = len(poles)
    c = np.real(np.poly(np.expm1(poles * period)))[1:]
    m1 = np.array([[1.0 / math.factorial(j - i) if j > i else 0.0 for j in range(order)]
                   for i in range(order)])
    b1 = np.array([1.0 / math.factorial(order - i) for i in range(order)])
    w1 = np.column_stack([np.linalg.matrix_power(m1, j) @ b1 for j in range(order)])
    return np.linalg.solve(w1.T, c) * period ** (np.arange(order) - order)


def _controller(sp, states, t, f, a_matrix, chains, degrees, references, alpha, eps):
    u_b = [_lie(chain[-1], f, states) for chain in chains]              # eq. (246)
    u_v = []
    for i, (chain, d, y) in enumerate(zip(chains, degrees, references)):
        term = sp.diff(y, t, d)                                          # eq. (248)
        for kk in range(d):
            term -= eps ** (kk - d) * float(alpha[i][kk]) * (chain[kk] - sp.diff(y, t, kk))
        u_v.append(term)
    args = [t, *states]
    a_fn = sp.lambdify(args, a_matrix, 'numpy', cse=True)
    rhs_fn = sp.lambdify(args, sp.Matrix([v - b for v, b in zip(u_v, u_b)]), 'numpy', cse=True)

    def control(time, x):
        """Return u = A(x)^-1 (-u_b(x) + u_v(t, x)) (eq. 245)."""
        values = (float(time), *np.asarray(x, dtype=float))
        a = np.asarray(a_fn(*values), dtype=float)
        rhs = np.asarray(rhs_fn(*values), dtype=float).reshape(-1)
        return np.linalg.solve(a, rhs)

    law = ['u = A(x)^-1 (-u_b + u_v)', f'A = {a_matrix.tolist()}',
           f'u_b = {[str(b) for b in u_b]}', f'u_v = {[str(v) for v in u_v]}']
    if a_matrix.shape == (1, 1):
        law.insert(0, f'u = {sp.simplify((u_v[0] - u_b[0]) / a_matrix[0, 0])}')
    return control, law, u_b, u_v


def _j_non_expression(sp, expression, etas):
    """Return J_non parsed in eta1..etaN; refuse any other symbol with the nearest."""
    names = {str(e): e for e in etas}
    try:
        j = sp.sympify(expression, locals=names)
    except (sp.SympifyError, TypeError, SyntaxError) as exc:
        raise DesignError(f'SPEC: cannot parse the j_non expression {expression!r}: '
                          f'{exc}') from None
    _unknown_symbols(sp, j, names, 'j_non expression',
                     f"eta_k ({', '.join(names) or 'no eta given'})")
    return j


def _check_j_non(spec, sp, states, f, g, chains, eta, references, t, constants, rng):
    """Check eqs. (242)-(244) on sampled eta for J_non = sum eta_k^2 or a given expression."""
    etas = sp.symbols(f'eta1:{len(eta) + 1}')
    expression = (spec.get('j_non') or {}).get('expression')
    j = _j_non_expression(sp, expression, etas) if expression else sum(e ** 2 for e in etas)
    grad = [sp.diff(j, e) for e in etas]
    # rho_non(t, eta, 0): the drift of eta on the states where every xi equals its
    # reference (e = 0, eq. 184), at t = 0; such states are found by least squares
    from scipy.optimize import least_squares
    rho = [_lie(phi, f, states) for phi in eta]
    j_fn = sp.lambdify(etas, j, 'numpy')
    grad_fn = sp.lambdify(etas, grad, 'numpy')
    rho_fn = sp.lambdify(states, rho, 'numpy')
    eta_fn = sp.lambdify(states, eta, 'numpy')
    xi = [e for chain in chains for e in chain]
    xi_ref = [float(sp.diff(y, t, k).subs(t, 0)) for chain, y in zip(chains, references)
              for k in range(len(chain))]
    xi_fn = sp.lambdify(states, xi, 'numpy')
    worst = {'a': 0.0, 'b': 0.0, 'c': 0.0}
    c = constants
    used = 0
    for x0 in rng.uniform(-2, 2, (SAMPLES, len(states))):
        target = np.asarray(eta_fn(*x0), dtype=float)
        fit = least_squares(lambda z: np.concatenate([np.asarray(xi_fn(*z), float) - xi_ref,
                                                      np.asarray(eta_fn(*z), float) - target]),
                            x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
        if np.max(np.abs(fit.fun)) > 1e-8:
            continue
        x = fit.x
        used += 1
        e = np.asarray(eta_fn(*x), dtype=float)
        jv = float(j_fn(*e))
        gv = np.asarray(grad_fn(*e), dtype=float)
        r2 = float(e @ e)
        worst['a'] = max(worst['a'], c.omega1 * r2 - jv, jv - c.omega2 * r2)
        worst['b'] = max(worst['b'], float(gv @ np.asarray(rho_fn(*x), dtype=float))
                         + 16 * c.alpha_x * jv)
        worst['c'] = max(worst['c'], float(np.linalg.norm(gv)) - c.omega3 * math.sqrt(r2))
    ok = {key: value <= 1e-9 for key, value in worst.items()}
    if used == 0:
        raise DesignError('Step 4: found no state with the outputs on their references '
                          'to check J_non on')
    return {'checked': True, 'J_non': str(j), 'worst_violation': worst, 'holds': ok,
            'note': f'(a)-(c) checked on {used} sampled states with e = 0'}
