"""
REPORT.md's sections of the third audit (issue 26), from the JSON document only.

Theorem 1's noise terms over eps, the bounds of its proof as functions of time, every
controller with delay, sensor noise and the equal effort limit, the delay stability
boundary per eps, the baselines' gain sweeps, and the open questions left.
"""

from flma_ros.tools.reproduce.claims import _e, _g
from flma_ros.tools.reproduce.claims_audit import CONTROLLER_LABELS, SWEEP_LABELS
from flma_ros.tools.reproduce.printed_model import TYPO_EQUATIONS

#: What this audit leaves open (issue 26, items 5 and 6 and parts of others).
OPEN_QUESTIONS = (
    "Item 6 in part: theta_un in the paper's channel is one constant (0.2 rad/s on x1, x3); "
    'no state-dependent theta_un on those channels is run.',
    'Item 4 in part: each controller is tuned over one gain (documented ranges, the equal '
    '100 N m limit, the nominal plant at 1 kHz, the same gain on every joint); no '
    'joint-by-joint gains and no second gain of a baseline (LQR R, PD kd apart from '
    '2 sqrt(kp)) are tried.',
    'The ISS row (Definition 2 (i)) is measured from one initial state over five amplitudes '
    "of the paper's sin t: evidence of a class-K gain there, not a proof of ISS.",
)


def _table(header, rows) -> list:
    from flma_ros.tools.reproduce.report import _table as table
    return table(header, rows)


def noise_term_rows(doc: dict) -> list:
    """Return the table of Theorem 1's noise terms over eps."""
    rows = [(f"{x['eps']:g}", f"{x['k']:.4g}", f"{x['T']:.4g}", f"{x['T2']:.4g}",
             f"{x['delta_max']:.4g}", f"{x['T1']:.4g}", f"{x['pointwise_A20']:.3g}",
             f"{x['integral_A5_factor']:.3g}", f"{x['radius_262']:.3g}",
             f"{x['H11_disturbed']:.3g}") for x in doc['guarantees']['noise_terms']]
    return _table(('eps', 'k', 'T', 'T2', 'Dmax', 'T1 (sin t)', 'A.20 noise term [rad]',
                   'A.5 factor', 'radius (262)', 'H11 under sin t'), rows)


def bound_curve_rows(doc: dict) -> list:
    """Return the bounds of the proof against the measured errors at a few times."""
    rows = []
    for name, entry in doc['guarantees']['bound_curves'].items():
        for block, c in entry.items():
            if 't' not in c:
                continue
            for i, t in enumerate(c['t']):
                rows.append((name if (block, i) == ('continuous', 0) else '',
                             block if i == 0 else '', f'{t:g}',
                             _e(c['pointwise_measured'][i]), _e(c['pointwise_bound'][i]),
                             _e(c['norm_measured'][i]), _e(c['norm_bound'][i])))
    return _table(('run', 'loop', 't [s]', 'max abs(sigma_i - y_i) [rad]', 'bound A.20-21 [rad]',
                   '||[e; eta]||', 'bound sqrt(A.26)'), rows)


def robustness_rows(doc: dict) -> list:
    """Return every controller in every case of the robustness runs."""
    rb = doc['robustness']
    rows = []
    for name, cases in rb['controllers'].items():
        for i, (case, m) in enumerate(cases.items()):
            rows.append((CONTROLLER_LABELS[name] if i == 0 else '', case,
                         _e(m['output_error_peak_after_5s']), _e(m['eta_peak_after_5s']),
                         f"{m['torque_peak']:.4g}", _e(m['hf_rms']),
                         _g(m['reversals_per_s'], 4), 'yes' if m['diverged'] else 'no'))
    return _table(('controller', 'case', 'abs(sigma - y) after 5 s', 'abs(theta - y) after 5 s',
                   'peak torque [N m]', 'torque > 50 Hz [N m RMS]', 'reversals [1/s]',
                   'diverged'), rows)


def boundary_rows(doc: dict) -> list:
    """Return the delay stability boundary per eps: theory and measured."""
    rows = [(f"{x['eps']:g}", str(x['theory']),
             str(x['measured']) if x['measured'] is not None else x['measured_note'],
             ', '.join(f'd = {d}: {r:.5g}' for d, r in x['spectral_radius'].items()),
             f"{x['tried'][0]}..{x['tried'][1]}") for x in doc['robustness']['delay_boundary']]
    return _table(('eps', 'theory [periods]', 'measured [periods]',
                   'spectral radius of z^(d+1) - z^d + K T', 'delays run'), rows)


def tuning_rows(doc: dict) -> list:
    """Return the baselines' gain sweeps under the equal effort limit."""
    rows = []
    for name, t in doc['robustness']['tuning'].items():
        for i, r in enumerate(t['runs']):
            n, d = r['effort_limit'], r['effort_limit_sin_t']
            rows.append((SWEEP_LABELS[name] if i == 0 else '',
                         t['setting'] if i == 0 else '', f"{r['value']:g}"
                         + (' (best)' if r['value'] == t['best']['value'] else ''),
                         _e(n['output_error_peak_after_5s']), _e(n['eta_peak_after_5s']),
                         _e(d['output_error_peak_after_5s']), _e(d['eta_peak_after_5s']),
                         f"{max(n['torque_peak'], d['torque_peak']):.4g}",
                         'yes' if n['diverged'] or d['diverged'] else 'no'))
    return _table(('controller', 'setting', 'value', 'sigma after 5 s', 'theta after 5 s',
                   'sigma, sin t', 'theta, sin t', 'peak torque [N m]', 'diverged'), rows)


#: A best gain at an end of its range is flagged when it beats its neighbour by more than this
#: (relative, on theta - y under sin t): the trend goes on past the range.
EDGE_MARGIN = 0.01


def _edges(tuning: dict) -> str:
    """Return a sentence naming the sweeps whose best gain is an end of a still-falling range."""
    edge = []
    for name, t in tuning.items():
        runs = t['runs']
        i = t['values'].index(t['best']['value'])
        if i in (0, len(runs) - 1):
            best = runs[i]['effort_limit_sin_t']['eta_peak_after_5s']
            neighbour = runs[1 if i == 0 else -2]['effort_limit_sin_t']['eta_peak_after_5s']
            if neighbour > best * (1.0 + EDGE_MARGIN):
                edge.append(SWEEP_LABELS[name])
    return (f" At an end of its range (a wider range might do better): {', '.join(edge)}."
            if edge else ' No best gain is at an end of a range that still improves there.')


def _printed_row(label, eps, case, r) -> tuple:
    first = r['printed_delta1_first_nonpositive_t']
    return (label, f'{eps:g}', case, _e(r['output_error_peak_after_5s']),
            _e(r['eta_peak_after_5s']), _e(r['torque_peak']), 'yes' if r['diverged'] else 'no',
            f"{100 * r['printed_delta1_nonpositive_fraction']:.1f} %"
            + (f' (from t = {first:.3g} s)' if first is not None else ''))


def printed_model_rows(doc: dict) -> list:
    """Return the law on the printed model against the true arm: whole, then typo by typo."""
    pm = doc['printed_model']
    rows = []
    for eps, cases in pm['whole'].items():
        for case, models in cases.items():
            for model, r in models.items():
                rows.append(_printed_row(f'{model} model', float(eps), case, r))
    for typo, kinds in pm['typos'].items():
        for kind, label in (('only', 'only {} printed'), ('corrected', 'all but {}')):
            for case, r in kinds[kind].items():
                rows.append(_printed_row(label.format(TYPO_EQUATIONS[typo]), pm['typo_eps'],
                                         case, r))
    return _table(("controller's model", 'eps', 'case', 'abs(sigma - y) after 5 s',
                   'abs(theta - y) after 5 s', 'peak torque [N m]', 'diverged',
                   'printed Delta1 <= 0 on the run'), rows)


def printed_model_section(doc: dict) -> list:
    """Return REPORT.md's section on the printed model as the controller's model."""
    pm = doc['printed_model']
    d = pm['definiteness']
    rescue = ', '.join(TYPO_EQUATIONS[t] for t in pm['rescued_by_correcting']) or 'none'
    return [
        "## The printed model (eqs. 35-96, typos included) as the controller's model", '',
        *printed_model_rows(doc), '',
        'The proposed law (eqs. 163-165, exact sampled gain, 1 kHz, x(0) of eq. (160), 10 s) '
        'built on flma_ros.arm.flma_printed.PrintedArmModel (the equations as printed) drives '
        'the true arm (the derived model, verified against Pinocchio). As printed, the law '
        'takes A^-1 = D of eq. (35) (eq. 164) and u_b from the state-space form (eqs. '
        '100-106), which reaches f through D^-1 with I11 = 1 / Delta1 (eq. 65) and D_g1 = I11 '
        '(eq. 88): joint 1 is driven with the gain D11 of eq. (36) and the bias D11 / Delta1 '
        '(C11 theta1\' + C12 theta2\' + 1). "only X printed": X as printed, every other typo '
        'corrected; "all but X": X corrected, the others as printed. The printed pitch block '
        'of D (eq. 37 with eqs. 38-42) is not positive definite on '
        f"{100 * d['pitch_not_positive_definite_fraction']:.1f} % of {d['configurations']} "
        'configurations drawn uniformly from [-pi, pi)^4 (seed '
        f"{d['seed']}; smallest eigenvalue {d['smallest_eigenvalue']:.3g}): there Delta1 "
        '<= 0, and D11 / Delta1 grows without bound as Delta1 crosses zero. The last column: '
        'the fraction of the run at '
        'configurations where the printed Delta1 <= 0. A single correction that makes every '
        f"run track (abs(sigma - y) < {pm['tracking']:g} after 5 s, with and without sin t): "
        f'{rescue}.', '']


def audit_sections(doc: dict) -> list:
    """Return the lines of the audit's sections of REPORT.md."""
    rb = doc['robustness']
    meanings = '; '.join(f"{SWEEP_LABELS[n]}: {t['setting']} ({t['meaning']})"
                         for n, t in rb['tuning'].items())
    return [
        "## What Theorem 1 guarantees over eps (k = 20000 sqrt(eps), sin t's T1)", '',
        *noise_term_rows(doc), '',
        'T, T2, Dmax from the formulas without disturbance (the most the theorem can give: a '
        'disturbance only lowers H11); T1 = (m + 1) / 22 sup ||theta||^2 of sin t. Below eps = '
        '1e-4, k gamma / 2 < omega_1 = 1, so T2 = k gamma / 2 and Dmax = 1: the noise term grows'
        ' as eps^(-1/2). Under sin t itself H11 < 0 and none of these is a guarantee.', '',
        "## Bounds of Theorem 1's proof as functions of time (eps = 0.01)", '',
        *bound_curve_rows(doc), '',
        'The largest ratio over t > 0 (the bounds table above) is reached at the first sample, '
        'so it depends on the grid; the values here are the bounds themselves. Constants as in '
        'the bounds table (the formulas without disturbance, printed T = 2, T2 = 1 under sin '
        't). Ratio at t = 0 of the pointwise bound: '
        + ', '.join(f"{n} {b}: {_g(c['pointwise_ratio_t0'], 3)}"
                    for n, e in doc['guarantees']['bound_curves'].items()
                    for b, c in e.items() if 'pointwise_ratio_t0' in c) + '.', '',
        '## Every controller with delay, sensor noise and an equal effort limit '
        f"({1e-3 / rb['period']:g} kHz)", '',
        *robustness_rows(doc), '',
        'Cases: ideal; delay_1: one period between sampling and acting; velocity_noise: '
        f"N(0, {rb['velocity_noise']:g}^2) rad/s on theta' as the controller sees it (seed "
        f"{rb['noise_seed']}); effort_limit: torques clipped at {rb['effort_limit']:g} N m by "
        "the loop; effort_limit_sin_t: the same with the paper's sin t. The batch simulator "
        '(flma_ros.sim.batch), the model plant, x(0) of eq. (160), 10 s.', '',
        '## Delay stability boundary of the proposed law', '', *boundary_rows(doc), '',
        'Theory: control.sampling.sigma_loop_delay_limit (exact gain). Measured: the arm run '
        'with every delay of the range for 3 s; a delay is unstable when max abs(sigma - y) over'
        ' the last third exceeds 1.5 times that over the middle third (and 1e-9), or the run '
        'diverges.', '',
        f"## Every controller's gain at the equal effort limit ({rb['effort_limit']:g} N m)", '',
        *tuning_rows(doc), '',
        f'Ranges: {meanings}. Best: the smallest max abs(theta - y) after 5 s under sin t, '
        'then without it, then sigma.' + _edges(rb['tuning']) + ' No eps brings the proposed '
        "law's theta - y under sin t below 1/sqrt(2): with sigma = theta + theta' its zero "
        "dynamics eta' = -eta + e + sin t pass sin t with the amplitude |j + K + 1| / (|j + 1| "
        '|j + K|) >= 0.707 (K the sigma gain), whatever the torque.', '',
        *printed_model_section(doc),
        '## Open questions', '', *[f'- {q}' for q in OPEN_QUESTIONS]]
