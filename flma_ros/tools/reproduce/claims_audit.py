"""
The verdict table with observed and guaranteed apart, and the rows of the third audit.

``verdict_rows`` returns (claim, paper, observed, guaranteed by Theorem 1, verdict) for
every row of REPORT.md: the rows of ``claims`` with the theorem's own statement for each
(``GUARANTEED``, from results.json's ``theorem`` and ``guarantees`` entries), then the
rows of issue 26: the noise term of the bound over eps, the rate ceiling, delay and
sensor noise for every controller, the delay boundary, the equal effort limit with the
baselines' best tuning, contributions (iii) and (iv) and Definition 2's ISS property.
"""

from flma_ros.tools.reproduce.claims import _e, _g, claims

#: controllers of the robustness rows as the report names them
CONTROLLER_LABELS = {'proposed_eps0.01': 'proposed eps = 0.01',
                     'proposed_eps1': 'proposed eps = 1',
                     'fuzzy_paper': 'fuzzy (Section 5)', 'fuzzy': 'fuzzy + g(q)', 'lqr': 'LQR',
                     'pd': 'PD', 'sliding_mode': 'sliding mode'}
#: the gain sweeps as the report names them (the proposed law's sweep is over eps)
SWEEP_LABELS = {**CONTROLLER_LABELS, 'proposed_eps0.01': 'proposed (alpha = 50)'}
NOT_THEOREM = 'not a statement of Theorem 1'
#: the proposed law's entry in the robustness runs and the gain sweeps
PROPOSED = 'proposed_eps0.01'


def _noise_row(doc, eps):
    return next(x for x in doc['guarantees']['noise_terms'] if x['eps'] == eps)


def _noise_summary(doc) -> str:
    flat = [x for x in doc['guarantees']['noise_terms'] if x['eps'] >= 1e-4]
    lo, hi = min(x['pointwise_A20'] for x in flat), max(x['pointwise_A20'] for x in flat)
    return (f"A.20's noise term sqrt(2 Dmax T1 / (k gamma T T2)) = {lo:.3g}"
            + ('' if f'{lo:.3g}' == f'{hi:.3g}' else f'..{hi:.3g}')
            + f" for 1e-4 <= eps <= 1, {_noise_row(doc, 1e-5)['pointwise_A20']:.3g} at 1e-5, "
            f"{_noise_row(doc, 1e-6)['pointwise_A20']:.3g} at 1e-6 (k = 20000 sqrt(eps) -> 0)")


def _guaranteed(doc) -> dict:
    """Return {claim prefix: what Theorem 1 guarantees} for the rows of ``claims``."""
    th = doc['theorem']['paper_k']
    h11 = th['paper_disturbance']['H11']
    rc = doc['guarantees']['rate_ceiling']
    cv = doc['convergence']
    ub = doc['bounds']['uncertainty_1.2_nominal']['continuous']['constants']
    none = f'nothing under sin t: H11 = {h11:.3g} < 0, the conditions fail'
    return {
        'Outputs track': 'without disturbance (conditions hold): J decays at least at '
                         f"{_g(cv['fig2']['paper_k']['rate_260'], 2)} 1/s, the error norm at "
                         f"{_g(cv['fig2']['paper_k']['norm_rate'], 2)} 1/s",
        'Smaller eps': 'a guaranteed rate T T2 / Dmax of '
                       f"{_g(cv['fig2']['paper_k']['rate_260'], 2)}"
                       f" (eps = 0.01) vs {_g(cv['fig3']['paper_k']['rate_260'], 2)} (eps = 1) for"
                       f" J; T T2 <= {rc['ceiling']:g} for every eps and k",
        'Convergence rate formula': f"a lower bound T T2 / Dmax <= {rc['ceiling']:g} / Dmax",
        'Almost disturbance decoupling': f'{none}; were they to hold: {_noise_summary(doc)}, '
                                         'a bound that does not vanish as eps -> 0',
        "Bounds of Theorem 1's proof": 'without disturbance: every bound (conditions hold); '
                                       f'{none}',
        'Errors enter': f'{none}; the radius sqrt(T1 / (T T2)) = '
                        f"{_noise_row(doc, 0.01)['radius_262']:.3g} would not shrink with eps",
        'Robust to model uncertainty': f"bounds that hold but say nothing (T1 = {ub['T1']:.3g})",
        'Unmodelled dynamics': 'nothing: the theorem assumes the model is the plant',
        '"Globally"': "for the nominal continuous loop, global convergence (e' = -(alpha/eps) e,"
                      " eta' = -eta + e at every state: proven, not sampled); for the sampled "
                      'loop nothing (the box is measured)',
        'eps = 0.01 with the printed gain': 'nothing: Theorem 1 is continuous-time',
    }


def _row_noise_term(doc) -> tuple:
    f2d, f3d = doc['scenarios']['fig2_disturbed'], doc['scenarios']['fig3_disturbed']
    c = 'continuous'
    k = doc['guarantees']['noise_terms']
    grows = k[-1]['pointwise_A20'] > k[0]['pointwise_A20']
    return ('The noise term of the bound vanishes as eps -> 0 (eq. A.20, A.5, eq. 262, Section'
            " 4's k = 20000 sqrt(eps))", "the noise's effect on the outputs vanishes",
            f"max abs(sigma - y) after 5 s: {_e(f3d[c]['output_error_peak_after_5s'])} (eps = 1)"
            f" -> {_e(f2d[c]['output_error_peak_after_5s'])} (eps = 0.01), the amplitude "
            "1 / sqrt((alpha/eps)^2 + 1) of e' = -(alpha/eps) e + sin t: the loop's, not the "
            "theorem's", f"{_noise_summary(doc)}; A.5's factor of int ||theta||^2: "
            f"{_noise_row(doc, 0.01)['integral_A5_factor']:.3g} (eps = 0.01), "
            f"{_noise_row(doc, 1e-6)['integral_A5_factor']:.3g} (1e-6); radius (262): "
            f"{_noise_row(doc, 0.01)['radius_262']:.3g}, {_noise_row(doc, 1e-6)['radius_262']:.3g}"
            f"; and under sin t H11 = {k[0]['H11_disturbed']:.3g} for every eps",
            'does not hold: the guaranteed noise term ' + ('grows' if grows else 'does not shrink')
            + ' as eps -> 0; the observed decoupling is not guaranteed')


def _row_rate(doc) -> tuple:
    rc = doc['guarantees']['rate_ceiling']
    cv = doc['convergence']
    return ('The convergence rate is adjustable (Step 5: the larger T T2, the faster)',
            'larger T T2 converges faster',
            f"measured rate of ||[e; eta]||: {_g(cv['fig2']['measured_norm_rate']['continuous'])}"
            f" (eps = 0.01), {_g(cv['fig3']['measured_norm_rate']['continuous'])} (eps = 1): the "
            "zero dynamics eta' = -eta fix it at 1 1/s",
            f"T = gamma_min(H) <= H11 = 16 alpha_x = {rc['H11']:g} and T2 <= omega_1 = "
            f"{rc['omega1']:g}, so T T2 <= {rc['ceiling']:g}; over eps in [1e-6, 1] and k_gain in "
            f"[{min(rc['k_gain']):g}, {max(rc['k_gain']):g}]: max T T2 = {rc['max_TT2']:.4g}, max "
            f"rate (260) = {rc['max_rate_260']:.4g}",
            "does not hold: T T2 cannot exceed 2 for any eps or k; Step 5's claim is empty")


def _hf(block, case):
    return block[case]['hf_rms']


def _row_delay_noise(doc) -> list:
    rb = doc['robustness']
    ctl = rb['controllers']
    ring = rb['ringing']
    sm = ctl['sliding_mode']

    def listing(case):
        return ', '.join(f'{CONTROLLER_LABELS[n]} {_g(_hf(ctl[n], case), 3)}' for n in ctl)
    prop = ctl['proposed_eps0.01']
    smooth = [n for n in ctl if not n.startswith(('proposed', 'sliding_mode'))]

    def verdict(case):
        worst = max(smooth, key=lambda n: _hf(ctl[n], case))
        p = _hf(prop, case)
        return (f"{'does not hold' if p > _hf(ctl[worst], case) else 'holds'} against the "
                f"smooth baselines, {'holds' if p < _hf(sm, case) else 'does not hold'} against"
                f' sliding mode: eps = 0.01 {_g(p, 3)} N m, '
                f"{'above' if p > _hf(sm, 'ideal') else 'below'} "
                f"the sliding-mode reference on the ideal loop ({_g(_hf(sm, 'ideal'), 3)}), "
                f"{'below' if p < _hf(sm, case) else 'above'} sliding mode in the same case "
                f'({_g(_hf(sm, case), 3)}), {p / _hf(ctl[worst], case):.3g} times the largest '
                f'of the smooth baselines ({CONTROLLER_LABELS[worst]}, '
                f'{_g(_hf(ctl[worst], case), 3)})')
    return [(
        'Avoids chattering with one period of delay (every controller, 1 kHz)', 'smooth torques',
        f"torque above 50 Hz after 1 s [N m RMS]: {listing('delay_1')} (ideal loop: "
        f"{listing('ideal')}); proposed eps = 0.01 rings: spectral radius "
        f"{ring['spectral_radius']:.4g}, {ring['frequency_hz']:.0f} Hz (z^2 - z + K T, K T = "
        f"{ring['loop_gain']:.4g})", NOT_THEOREM + ' (continuous time, no delay)',
        verdict('delay_1')), (
        f"Avoids chattering with sensor noise ({rb['velocity_noise']:g} rad/s on theta', every "
        'controller)', 'smooth torques',
        f"torque above 50 Hz after 1 s [N m RMS]: {listing('velocity_noise')}; the noise enters"
        ' as -K D(q) n (K the sigma gain)', NOT_THEOREM + ' (the state is measured exactly)',
        verdict('velocity_noise'))]


def _row_boundary(doc) -> tuple:
    b = doc['robustness']['delay_boundary']
    agree = all(x['theory'] == x['measured'] for x in b)
    text = ', '.join(f"eps = {x['eps']:g}: {x['theory']} / {x['measured']}" for x in b)
    return ('Delay the proposed law tolerates (periods at 1 kHz, exact gain)',
            'no delay considered', f'largest stable delay, theory (e[k+1] = e[k] - K T e[k-d]) /'
            f' measured on the arm: {text}', NOT_THEOREM,
            'fact: theory and measurement agree' if agree else 'theory and measurement differ')


def _row_effort(doc) -> tuple:
    rb = doc['robustness']
    ctl, tun = rb['controllers'], rb['tuning']
    lim = rb['effort_limit']

    def cell(block):
        return (f"{_e(block['output_error_peak_after_5s'])} / "
                f"{_e(block['eta_peak_after_5s'])}")
    cases = '; '.join(f"{CONTROLLER_LABELS[n]} {cell(ctl[n]['effort_limit'])}, sin t "
                      f"{cell(ctl[n]['effort_limit_sin_t'])}" for n in ctl)
    best = '; '.join(f"{SWEEP_LABELS[n]}: {t['setting']} = {t['best']['value']:g} "
                     f"({cell(t['best']['effort_limit'])}, sin t "
                     f"{cell(t['best']['effort_limit_sin_t'])})" for n, t in tun.items())
    prop = tun[PROPOSED]['best']['effort_limit_sin_t']['eta_peak_after_5s']
    beaten = [CONTROLLER_LABELS[n] for n, t in tun.items()
              if n != PROPOSED and t['best']['effort_limit_sin_t']['eta_peak_after_5s'] < prop]
    return (f'Superior at equal effort ({lim:g} N m for every controller) and best tuning',
            'superior to the fuzzy approach', f'max abs(sigma - y) / abs(theta - y) after 5 s '
            f'at {lim:g} N m: {cases}. Best tuning over each documented range: {best}',
            NOT_THEOREM,
            'does not hold on theta under sin t: ' + ', '.join(beaten) + ' do better than the '
            'proposed law at its best eps' if beaten else
            'holds on theta under sin t against every tuned baseline')


def _rows_contributions(doc) -> list:
    iss = doc['guarantees']['iss']['runs']
    gains = [r['ultimate_bound_after_5s'] / r['amplitude'] for r in iss if r['amplitude'] > 0]
    monotone = all(a['ultimate_bound_after_5s'] < b['ultimate_bound_after_5s']
                   for a, b in zip(iss, iss[1:]))
    return [(
        'Contribution (iii): global exponential stability without solving a Hamilton-Jacobi '
        'equation', 'no HJ equation',
        'the design solves only the scalar Lyapunov equation (178), P = 1 / (2 alpha) = '
        f"{1 / (2 * doc['alpha']):g}: no HJ equation, by construction; the stability part is "
        'the "Globally" row', 'the stability part: nothing under sin t (H11 < 0)',
        'holds for "no HJ equation" (by construction); stability: see "Globally"'), (
        'Contribution (iv): no fuzzy design experience needed', 'without many design '
        'experiences', 'cannot be tested, because it is a statement about the designer, not the'
        ' loop; the proposed law has free parameters (eps, alpha, k) with no stated procedure, '
        "and the fuzzy baseline's offset depends on its unprinted output scale (the tuning row)",
        NOT_THEOREM, 'cannot be tested'), (
        'Definition 2 (i): input-to-state stable for the noise input', 'ISS (eq. 185)',
        'ultimate bound of ||[e; eta]|| after 5 s against the amplitude a of sin t (eps = 0.01, '
        '1 kHz): ' + ', '.join(f"a = {r['amplitude']:g}: {_g(r['ultimate_bound_after_5s'], 4)}"
                               for r in iss)
        + f' (gain {min(gains):.4g}..{max(gains):.4g}; closed form a for the two disturbed '
        "joints of eta' = -eta + e + a sin t); a = 0 is the transient left at 5 s",
        'nothing under sin t (H11 < 0)',
        ('holds on the tested amplitudes (a class-K gain, increasing)' if monotone
         else 'does not hold on the tested amplitudes') + ': measured on one initial state')]


def _row_channel_uncertainty(doc) -> tuple:
    cu = doc['guarantees']['channel_uncertainty']
    runs = {f"{r['eps']:g}": r for r in cu['runs']}
    sizes = ', '.join(f'{k}: {v:.3g}' for k, v in cu['H11_by_size'].items())
    bounded = not any(r['diverged'] for r in cu['runs'])
    return ("Model uncertainty in the paper's own channel (theta_un on q1*, q2*, eq. 139)",
            'tracking errors stay small', f"constant theta_un = {cu['theta_un']:g} rad/s on x1, "
            f"x3 (1 kHz, 10 s): abs(sigma - y) = {_e(runs['0.01']['sigma_final'])} (eps = 0.01),"
            f" {_e(runs['1']['sigma_final'])} (eps = 1), d / K with K the sigma gain; abs(theta -"
            f" y) = {_g(runs['0.01']['eta_final'], 4)}, {_g(runs['1']['eta_final'], 4)}: eta' = "
            "-eta + e + d leaves d; the package's scaled masses ('Robust to model uncertainty') "
            'enter on the acceleration rows instead',
            f'H11 by the size of theta_un: {sizes}: it depends on the channel, not the size '
            f"(on the acceleration rows: {cu['H11_acceleration_rows']:g}), so the requirement "
            "fails for every theta_un in the paper's own channel",
            ('holds for sigma (offset proportional to 1 / K), not for theta (offset d)'
             if bounded else 'does not hold: a run diverged'))


def _alone(typo: dict, equation: str) -> str:
    """Return what one typo alone leaves: sigma after 5 s without, then with sin t."""
    return f"{equation} alone: {_sigma(typo['only'])}"


def _sigma(cases: dict) -> str:
    """Return max abs(sigma - y) after 5 s without sin t, then with it (or 'diverges')."""
    def one(r):
        return 'diverges' if r['diverged'] else f"{_g(r['output_error_peak_after_5s'])} rad"
    return f"{one(cases['nominal'])}, {one(cases['disturbed'])} with sin t"


def _row_printed_model(doc) -> tuple:
    from flma_ros.tools.reproduce.printed_model import tracks, TYPO_EQUATIONS
    pm = doc['printed_model']
    whole = pm['whole']
    printed = {case: m['printed'] for case, m in whole['0.01'].items()}
    true = {case: m['true'] for case, m in whole['0.01'].items()}
    typos = pm['typos']
    harmless = [TYPO_EQUATIONS[t] for t, k in typos.items()
                if all(map(tracks, k['only'].values()))]
    harmful = [t for t in typos if not all(map(tracks, typos[t]['only'].values()))]
    rescue = ', '.join(TYPO_EQUATIONS[t] for t in pm['rescued_by_correcting'])
    printed_tracks = all(tracks(m['printed']) for cases in whole.values()
                         for m in cases.values())
    return ('The model of eqs. (26)-(96) as printed',
            "the FLMA's dynamics, the base of the design (eqs. 97-110)",
            'the law (eqs. 163-164) on the printed model, on the true arm (1 kHz): abs(sigma - '
            f'y) after 5 s = {_sigma(printed)} (eps = 0.01), against {_sigma(true)} on the true '
            f"model; peak torque {_e(max(r['torque_peak'] for r in printed.values()))} N m. "
            'The printed pitch block of D is indefinite on '
            f"{100 * pm['definiteness']['pitch_not_positive_definite_fraction']:.1f} % of "
            "configurations: there Delta1 (eq. 64) changes sign, and with it the law's joint-1"
            ' terms D11 / Delta1 (eqs. 65, 88, 164). Tracking kept with each alone: '
            f"{', '.join(harmless) or 'none'}; "
            + '; '.join(_alone(typos[t], TYPO_EQUATIONS[t]) for t in harmful)
            + (f'; correcting {rescue} alone restores tracking' if rescue else ''),
            NOT_THEOREM + ': it assumes the model is exact',
            ('holds as printed' if printed_tracks else
             'does not hold as printed: the controller built on it loses the arm')
            + (f'; {rescue} is the typo that matters' if rescue else ''))


AUDIT_GROUPS = (_row_printed_model, _row_channel_uncertainty, _row_noise_term, _row_rate,
                _row_delay_noise, _row_boundary, _row_effort, _rows_contributions)


def verdict_rows(doc: dict) -> list:
    """Return (claim, paper, observed, guaranteed by Theorem 1, verdict) for every row."""
    guaranteed = _guaranteed(doc)
    rows = []
    for claim, paper, measured, verdict in claims(doc):
        text = next((g for prefix, g in guaranteed.items() if claim.startswith(prefix)),
                    NOT_THEOREM if not claim.startswith(('Theorem 1', 'The printed', 'k(eps)'))
                    else 'the row is about the theorem itself')
        rows.append((claim, paper, measured, text, verdict))
    for group in AUDIT_GROUPS:
        out = group(doc)
        rows += out if isinstance(out, list) else [out]
    return rows
