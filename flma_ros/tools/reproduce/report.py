"""
REPORT.md and the README's results block, generated from the JSON document only.

Owns the report's tables (verdicts, the package's choices, scenarios, model uncertainty,
MuJoCo, bounds, Theorem 1), the scenario labels and the README block's markers.
"""

import math
from pathlib import Path

from flma_ros.tools.reproduce.claims import _e, _g, _ms
from flma_ros.tools.reproduce.claims_audit import verdict_rows
from flma_ros.tools.reproduce.report_audit import audit_sections
from flma_ros.tools.reproduce.unknown_plants import MUJOCO_SCENARIOS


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
    if 'offset_term' in doc['mujoco']:
        lines += offset_term_section(doc['mujoco']['offset_term'])
    return lines


def offset_term_section(block: dict) -> list:
    """Return the rows of the paper's law and the law with the offset term (not the paper's)."""
    fx = block['effects']
    rows = []
    for eps, entry in block['runs'].items():
        for label, name in (("the paper's law (eq. 163)", 'paper'),
                            (f"with the offset term (lambda = {block['rate']:g} 1/s)",
                             'offset_term')):
            m = entry[name]
            rows.append((eps if name == 'paper' else '', label, _e(m['output_error_at_3s']),
                         _e(m['output_error_at_5s']), _e(m['output_error_peak_after_5s']),
                         _e(m['output_error_final']), _e(m['eta_final'])))
    return ['### The offset term against the unmodelled effects (not in the paper)', '',
            f"MuJoCo FLMA with damping {fx['damping']:g} N m s/rad, friction "
            f"{fx['friction']:g} N m and armature {fx['armature']:g} kg m^2 on every joint, "
            "which the controller's model (the closed form) lacks; no cap, no disturbance. The "
            "paper's law against the same law with integral action on sigma - y "
            '(controller.integral.rate, anti-windup limit '
            f"{block['limit']:g} rad; docs/control.md): u_v = y' - K (sigma - y + lambda z).",
            ''] + _table(('eps', 'law', 'abs(sigma - y) at 3 s', 'at 5 s', 'max after 5 s',
                          'at 10 s', 'abs(theta - y) at 10 s'), rows) + [
        '', 'Worst joint. After the offset is gone the joints stick and slip in the friction '
        'band (integral action against Coulomb friction): the maximum after 5 s is that '
        'hunting, not the offset.'
        + (f" Added to the results of commit {block['provenance']['results_commit'][:7]} by "
           f"commit {block['provenance']['commit'][:7]} ({block['provenance']['note']})."
           if 'provenance' in block else ''), '']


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
    lines += _table(('claim', 'paper', 'observed', 'guaranteed by Theorem 1', 'verdict'),
                    verdict_rows(doc))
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
    lines += [''] + audit_sections(doc)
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
    rows = [(claim, measured, guaranteed, f'**{verdict}**')
            for claim, _, measured, guaranteed, verdict in verdict_rows(doc)]
    header = ('claim of the paper', 'observed', 'guaranteed by Theorem 1', 'verdict')
    return '\n'.join([README_BEGIN, *_table(header, rows), README_END])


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
