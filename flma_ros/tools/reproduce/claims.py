"""
The verdicts: one row (claim, paper, measured, verdict) per claim of the paper.

Each claim group is one function of the JSON document that returns its row or rows;
``claims`` concatenates them in the order of REPORT.md. Every verdict is computed from
the numbers in the document. Also the number formats the report uses.
"""

import math

from flma_ros import metrics
from flma_ros.theory.theorem1 import PAPER_SECTION_4
from flma_ros.tools.reproduce.unknown_plants import MUJOCO_SCENARIOS


# -- verdicts -------------------------------------------------------------------------------------

def _verdict(ok):
    return 'holds' if ok else 'does not hold'


def _g(value, digits=3):
    """Format a number with ``digits`` significant digits, None as n/a."""
    if value is None:
        return 'n/a'
    return f'{value:.{digits}g}'


def _e(value, digits=2):
    return 'n/a' if value is None else f'{value:.{digits}e}'


def _ms(value):
    if value is None:
        return 'never'
    return f'{value:.3g} s' if value >= 1.0 else f'{value * 1e3:.3g} ms'


#: Relative agreement of a printed constant with its formula: the paper prints 1-3 digits.
PRINTED_TOLERANCE = 0.01
#: The constants Section 4 prints, compared with the formulas.
PRINTED_KEYS = ('H11', 'H12', 'H22', 'alpha_s', 'T', 'T2')


def printed_differences(theorem: dict) -> list:
    """Return the printed Section 4 constants the formulas do not reproduce (to 1 %)."""
    return [key for key in PRINTED_KEYS
            if abs(theorem[key] - PAPER_SECTION_4[key]) > PRINTED_TOLERANCE
            * abs(PAPER_SECTION_4[key])]


def _converges(block: dict) -> bool:
    """Return whether theta - y and ||[e; eta]|| decay at a fitted exponential rate > 0."""
    rates = (block['eta_rate_fit'], block['norm_rate_fit'])
    return not block['diverged'] and all(r is not None and r > 0.0 for r in rates)


BOUND_LABELS = {'pointwise_A20': 'pointwise (A.20-21)', 'integral_A5': 'integral (A.5-6)',
                'norm_A26': 'norm (A.26)', 'lyapunov_A19': 'J (A.19)', 'lyapunov_216': 'J (216)'}


def _bound_summary(entry: dict, names=('pointwise_A20', 'integral_A5', 'norm_A26',
                                       'lyapunov_A19', 'lyapunov_216')) -> str:
    ratios = entry['max_ratio']
    return ', '.join(f'{BOUND_LABELS[n]} {_g(ratios[n], 2)}' for n in names)


# -- the claims, group by group ----------------------------------------------------------------

def _claim_theorem_1(doc: dict) -> list:
    """Return the row of Theorem 1 under the disturbance, for both k."""
    th = doc['theorem']
    pk, s4 = th['paper_k'], th['section4_k']
    pkd, s4d = pk['paper_disturbance'], s4['paper_disturbance']
    printed = PAPER_SECTION_4
    return [(
        "Theorem 1 holds for eps = 0.01 under the paper's disturbance (Section 4)",
        f"H11 = {printed['H11']:g}, H12 = {printed['H12']:.3g}, H22 = {printed['H22']:g}, "
        f"T = {printed['T']:g}, T2 = {printed['T2']:g}",
        f'eqs. (213)-(220) with phi built from q1*, q2* (eqs. 111-112): ||phi_eta|| = '
        f"{pkd['phi_eta_norm']:g}, so H11 = 2 - (121/22)*4*1 = {pkd['H11']:.3g} for any k; "
        f"k = 20000 sqrt(eps): H12 = {pkd['H12']:.3g}, H22 = {pkd['H22']:.5g}, min eig(H) = "
        f"{pkd['H_min_eigenvalue']:.3g}; k = 2000 sqrt(eps): H12 = {s4d['H12']:.3g}, "
        f"H22 = {s4d['H22']:.5g}",
        f"{_verdict(pkd['conditions_met'] or s4d['conditions_met'])} (for either k)")]


def _claims_printed_constants(doc: dict) -> list:
    """Return the rows of the printed constants and k(eps)."""
    th = doc['theorem']
    pk, s4 = th['paper_k'], th['section4_k']
    s4d = s4['paper_disturbance']
    rows = []
    diff_pk, diff_s4 = (printed_differences(pk['no_disturbance']),
                        printed_differences(s4['no_disturbance']))
    p0 = pk['no_disturbance']
    rows.append((
        'The printed constants follow from the formulas (no disturbance)',
        'as above, with "k(eps) = 2000 sqrt(eps)"',
        f"k = 20000 sqrt(eps) (eq. 203): H11 = {p0['H11']:.4g}, H12 = {p0['H12']:.4g}, "
        f"H22 = {p0['H22']:.5g}, alpha_s = {p0['alpha_s']:.4g}, T = {p0['T']:.4g}, "
        f"T2 = {p0['T2']:.4g}: "
        + ('all agree' if not diff_pk else f"{', '.join(diff_pk)} differ")
        + "; k = 2000 sqrt(eps) (Section 4's text): "
        + ('all agree' if not diff_s4 else ', '.join(
            f"{key} = {s4['no_disturbance'][key]:.4g}" for key in diff_s4)),
        ("holds with eq. (203)'s k = 20000 sqrt(eps)" if not diff_pk else
         f"does not hold with k = 20000 sqrt(eps) ({', '.join(diff_pk)})")
        + ('' if not diff_s4 else f"; not with 2000 sqrt(eps) ({', '.join(diff_s4)})")))
    rows.append((
        'k(eps)', 'eq. (203): 20000 sqrt(eps); Section 4: 2000 sqrt(eps)',
        'eq. (214): H12 = -omega3 M / sqrt(2 k omega1 gamma) = -2 / sqrt(0.02 K) eps^(-1/4) '
        'for k = K sqrt(eps), which is the printed -0.1 eps^(-1/4) only for K = 20000; '
        f"used: k_gain = {doc['k_gain']:g} (config/flma.yaml)",
        "the paper prints two values; Section 4's 2000 is the typo"))
    s40 = s4['no_disturbance']
    rows.append((
        "Theorem 1 with Section 4's k = 2000 sqrt(eps) (the other k)", 'as above',
        f"no disturbance: H12 = {s40['H12']:.3g}, Dmax = {s40['delta_max']:g}, rate (260) = "
        f"{s40['rate']:.3g} (k = 20000 sqrt(eps): Dmax = {p0['delta_max']:g}, rate "
        f"{p0['rate']:.3g}); under sin t: H11 = {s4d['H11']:.3g}",
        f"conditions {'hold' if s40['conditions_met'] else 'fail'} without disturbance, "
        f"{'hold' if s4d['conditions_met'] else 'fail'} with it; H12 not reproduced"))
    return rows


def _claim_tracking(doc: dict) -> list:
    """Return the row of tracking (Fig. 2)."""
    s = doc['scenarios']
    c, d = 'continuous', 'sampled'
    f2 = s['fig2']
    return [(
        'Outputs track pi/6 (Fig. 2, eps = 0.01)', 'errors converge',
        f"continuous: abs(sigma - y) at 10 s = {_e(f2[c]['output_error_final'])}, theta - y "
        f"decays at rate {_g(f2[c]['eta_rate_fit'])} 1/s (eta' = -eta), "
        f"{_e(f2[c]['eta_peak_after_5s'])} after 5 s; 1 kHz: {_e(f2[d]['output_error_final'])}, "
        f"rate {_g(f2[d]['eta_rate_fit'])} 1/s",
        _verdict(_converges(f2[c]) and _converges(f2[d])) + ' (continuous and sampled)')]


def _claim_smaller_eps(doc: dict) -> list:
    """Return the row of smaller eps faster."""
    s = doc['scenarios']
    c, d = 'continuous', 'sampled'
    f2 = s['fig2']
    f3 = s['fig3']
    cv = doc['convergence']
    sigma_faster = all(f2[b]['settling_time'] < f3[b]['settling_time'] for b in (c, d))
    # faster at the reported precision (3 significant digits)
    norm_faster = float(_g(f2[c]['norm_rate_fit'])) > float(_g(f3[c]['norm_rate_fit']))
    return [(
        'Smaller eps converges faster (Figs. 2-3, eqs. 260-261)', 'eps = 0.01 faster than eps = 1',
        f"2 % settling of sigma: {_ms(f2[c]['settling_time'])} vs {_ms(f3[c]['settling_time'])} "
        f"(continuous), {_ms(f2[d]['settling_time'])} vs {_ms(f3[d]['settling_time'])} (1 kHz); "
        f"rate of ||[e; eta]||: {_g(f2[c]['norm_rate_fit'])} vs {_g(f3[c]['norm_rate_fit'])} 1/s "
        f"(eq. 260 predicts {_g(cv['fig2']['paper_k']['rate_260'], 2)} vs "
        f"{_g(cv['fig3']['paper_k']['rate_260'], 2)} for J)",
        f'{_verdict(sigma_faster)} for sigma, {_verdict(norm_faster)} for theta and the error '
        'norm')]


def _claim_rate_formula(doc: dict) -> list:
    """Return the row of the rate formula."""
    c, d = 'continuous', 'sampled'
    cv = doc['convergence']
    r2 = cv['fig2']
    lower = all(r2['measured_norm_rate'][b] >= r2['paper_k']['norm_rate'] for b in (c, d))
    return [(
        'Convergence rate formula T T2 / Dmax (eq. 260)',
        'the rate of the tracking errors',
        f"eq. (260) is the rate of J (A.18-A.19); the error norm's is half of it (A.26): "
        f"k = 20000 sqrt(eps): {_g(r2['paper_k']['rate_260'], 2)} for J, "
        f"{_g(r2['paper_k']['norm_rate'], 2)} for the norm; k = 2000 sqrt(eps): "
        f"{_g(r2['section4_k']['rate_260'], 2)}, {_g(r2['section4_k']['norm_rate'], 2)}; "
        f"measured rate of ||[e; eta]||: {_g(r2['measured_norm_rate'][c])} (continuous), "
        f"{_g(r2['measured_norm_rate'][d])} (1 kHz), the rate of eta' = -eta for every eps",
        f"{'holds' if lower else 'does not hold'} as a lower bound "
        f"({_g(r2['measured_norm_rate'][c] / r2['paper_k']['norm_rate'], 2)} times below the "
        'measured rate with k = 20000 sqrt(eps)); not a prediction')]


def _claim_decoupling(doc: dict) -> list:
    """Return the row of almost disturbance decoupling."""
    s = doc['scenarios']
    c, d = 'continuous', 'sampled'
    f2d, f3d = s['fig2_disturbed'], s['fig3_disturbed']
    sig_ratio = f2d[c]['output_error_peak_after_5s'] / f3d[c]['output_error_peak_after_5s']
    eta_ratio = f2d[c]['eta_peak_after_5s'] / f3d[c]['eta_peak_after_5s']
    eps_ratio = 0.01 / 1.0
    # the effect scales as eps^p; "almost" decoupled (it vanishes as eps -> 0) iff p > 0 at the
    # reported precision (2 decimals)
    p_sig, p_eta = (math.log(r) / math.log(eps_ratio) for r in (sig_ratio, eta_ratio))
    floor = doc['period'] / (1.0 - math.exp(-doc['alpha'] * doc['period'] / 0.01))
    return [(
        'Almost disturbance decoupling under sin t (eqs. 111-112, Definition 2)',
        "the noise's effect on the outputs vanishes as eps -> 0",
        f"max abs(sigma - y) after 5 s: {_e(f3d[c]['output_error_peak_after_5s'])} (eps = 1) -> "
        f"{_e(f2d[c]['output_error_peak_after_5s'])} (eps = 0.01) in continuous time: "
        f'proportional to eps^{p_sig:.2f}; at 1 kHz '
        f"{_e(f3d[d]['output_error_peak_after_5s'])} -> {_e(f2d[d]['output_error_peak_after_5s'])}"
        f' (the sampling floor T / (1 - exp(-alpha T / eps)) = {_e(floor)}); max abs(theta - y) '
        f"after 5 s: {_g(f3d[c]['eta_peak_after_5s'])} -> {_g(f2d[c]['eta_peak_after_5s'])} rad,"
        f" eps^{p_eta:.2f} (eta' = -eta + e + sin t: 1/sqrt(2) as eps -> 0)",
        f'{_verdict(round(p_sig, 2) > 0.0)} for sigma, {_verdict(round(p_eta, 2) > 0.0)} for '
        'theta')]


def _claim_bounds(doc: dict) -> list:
    """Return the row of the bounds."""
    c, d = 'continuous', 'sampled'
    b = doc['bounds']
    undisturbed = [b[n][blk] for n in ('fig2', 'fig3') for blk in (c, d)]
    ok0 = all(all(x['holds'].values()) for x in undisturbed)
    bd = b['fig2_disturbed']
    failing = sorted({name for blk in (c, d) for name, ok in bd[blk]['holds'].items() if not ok})
    return [(
        "Bounds of Theorem 1's proof (eqs. 186-187 via A.5-A.6, A.19-A.21, A.26; eq. 216)",
        'the measured errors stay below them at all times',
        f'largest measured/bound over t > 0, eps = 0.01 without disturbance (constants from the '
        f"formulas): {_bound_summary(b['fig2'][c])} (continuous); under sin t with the printed "
        f'T = 2, T2 = 1 (the conditions fail): {_bound_summary(bd[c])} (continuous), '
        f'{_bound_summary(bd[d])} (1 kHz)',
        f"{'hold' if ok0 else 'do not all hold'} without disturbance (eps = 0.01 and 1, "
        'continuous and sampled); under sin t '
        + ('all hold' if not failing else
           f"all hold except {', '.join(BOUND_LABELS[n] for n in failing)}"))]


def _claim_attractor(doc: dict) -> list:
    """Return the row of the attractor."""
    s = doc['scenarios']
    c, d = 'continuous', 'sampled'
    f2d = s['fig2_disturbed']
    pkd = doc['theorem']['paper_k']['paper_disturbance']
    return [(
        'Errors enter the global attractor and stay (Figs. 4-6, eq. 262)',
        f"radius z = sqrt(T1 / (T T2)) = {f2d[d]['attractor_radius']:.3f} (printed T = 2, T2 = 1)",
        f"ultimate bound of ||[e; eta]|| after 5 s: {f2d[c]['ultimate_bound_after_5s']:.4f} "
        f"(continuous), {f2d[d]['ultimate_bound_after_5s']:.4f} (1 kHz); inside z "
        f"{f2d[c]['inside_attractor_fraction_after_5s'] * 100:.0f} % of the time after 5 s; "
        f"eq. (A.26) gives the radius z sqrt(Dmax / Dmin) = {f2d[c]['attractor_radius_A26']:.3f}"
        ' (the level set of J that the proof makes invariant); the conditions fail '
        f"(H11 = {pkd['H11']:.3g}), so neither radius is guaranteed",
        f"{_verdict(f2d[c]['ultimate_bound_after_5s'] <= f2d[c]['attractor_radius'])} for "
        f"eq. (262)'s radius, "
        f"{_verdict(f2d[c]['ultimate_bound_after_5s'] <= f2d[c]['attractor_radius_A26'])} for "
        "eq. (A.26)'s")]


def _claim_uncertainty(doc: dict) -> list:
    """Return the row of model uncertainty."""
    th = doc['theorem']
    c, d = 'continuous', 'sampled'
    b = doc['bounds']
    u = doc['uncertainty']
    lo, hi = u['0.8'], u['1.2']
    ub = b['uncertainty_1.2_nominal'][c]
    th_un = th['acceleration_channels']
    bounded = all(not u[f][case][blk]['diverged'] for f in ('0.8', '1.2')
                  for case in ('nominal', 'disturbed') for blk in (c, d))
    return [(
        'Robust to model uncertainty theta_un (plant masses and inertias 20 % off)',
        'tracking errors stay small',
        f'continuous: sigma - y and theta - y settle to an offset of '
        f"{_e(lo['nominal'][c]['output_error_final'])} (x0.8) and "
        f"{_e(hi['nominal'][c]['output_error_final'])} (x1.2); 1 kHz: "
        f"{_e(lo['nominal'][d]['output_error_final'])}, "
        f"{_e(hi['nominal'][d]['output_error_final'])} (equilibrium (c - 1) D^-1 g / K, K the "
        f"sigma gain); with sin t: sigma {_e(hi['disturbed'][c]['output_error_peak_after_5s'])},"
        f" theta {_g(hi['disturbed'][c]['eta_peak_after_5s'])} rad (x1.2). Theorem 1 with "
        f"theta_un on the acceleration rows: conditions hold (H11 = {th_un['H11']:g}, H22 = "
        f"{th_un['H22']:.4g}), but sup ||theta_un|| = {_g(ub['theta_sup'], 4)} along the run "
        f"(the initial torque meets the inertia error): T1 = {ub['constants']['T1']:.3g}, the "
        'bounds hold and are vacuous',
        f"{'holds' if bounded else 'does not hold'}: bounded offset proportional to eps / alpha;"
        " the theorem's bound says nothing here")]


def _claim_unmodelled_dynamics(doc: dict) -> list:
    """
    Return the row of decoupling on a plant the controller does not know.

    Almost disturbance decoupling against a plant the controller does not know (issue 12).
    """
    s = doc['scenarios']
    d = 'sampled'
    eps_ratio = 0.01 / 1.0
    mj = doc['mujoco']['flma']
    ml = mj['runs']['effects_limit']

    def exponent(runs, name_small, name_large, key):
        """Return p of amplitude ~ eps^p from eps = 1 (name_large) to eps = 0.01 (name_small)."""
        return math.log(runs[name_small][key] / runs[name_large][key]) / math.log(eps_ratio)

    model_d = {name: s[name][d] for name in MUJOCO_SCENARIOS}
    sig_key, eta_key = 'output_error_peak_after_5s', 'eta_peak_after_5s'
    p_mj_sig, p_mj_eta, p_mj_free = (
        exponent(ml, 'fig2_disturbed', 'fig3_disturbed', sig_key),
        exponent(ml, 'fig2_disturbed', 'fig3_disturbed', eta_key),
        exponent(ml, 'fig2', 'fig3', sig_key))
    p_md_sig, p_md_eta = (exponent(model_d, 'fig2_disturbed', 'fig3_disturbed', sig_key),
                          exponent(model_d, 'fig2_disturbed', 'fig3_disturbed', eta_key))
    survives = (round(p_mj_sig, 2) > 0.0, round(p_mj_eta, 2) > 0.0)
    on_model = (round(p_md_sig, 2) > 0.0, round(p_md_eta, 2) > 0.0)
    s2, s1 = ml['fig2'], ml['fig3']
    return [(
        'Unmodelled dynamics: almost disturbance decoupling survives them (MuJoCo FLMA: damping'
        f" {mj['effects']['damping']:g} N m s/rad, friction {mj['effects']['friction']:g} N m, "
        f"armature {mj['effects']['armature']:g} kg m^2, torques capped at "
        f"{mj['effort_limit']:g} N m)",
        "the noise's effect on the outputs vanishes as eps -> 0 (Definition 2; the paper "
        'derives it on its own model)',
        f'the model-plant measure on the 1 kHz loop (MuJoCo steps under zero-order hold): max '
        f"abs(sigma - y) after 5 s under sin t: {_e(ml['fig3_disturbed'][sig_key])} (eps = 1) "
        f"-> {_e(ml['fig2_disturbed'][sig_key])} (eps = 0.01), proportional to "
        f"eps^{p_mj_sig:.2f}; model plant at 1 kHz {_e(model_d['fig3_disturbed'][sig_key])} -> "
        f"{_e(model_d['fig2_disturbed'][sig_key])}, eps^{p_md_sig:.2f}; without sin t the "
        f'unmodelled effects alone leave {_e(s1[sig_key])} -> {_e(s2[sig_key])} '
        f"(eps^{p_mj_free:.2f}; model plant {_e(model_d['fig3'][sig_key])}, "
        f"{_e(model_d['fig2'][sig_key])}); max abs(theta - y) after 5 s: "
        f"{_g(ml['fig3_disturbed'][eta_key])} -> {_g(ml['fig2_disturbed'][eta_key])} rad, "
        f'eps^{p_mj_eta:.2f} (model plant eps^{p_md_eta:.2f}). Saturation is part of the run: '
        f"eps = 0.01 asks {s2['requested_torque_peak']:.4g} N m at t = 0, capped at "
        f"{mj['effort_limit']:g} N m until t = {_ms(s2['last_saturated_s'])} "
        f"({s2['saturated_fraction'] * 100:.2g} % of the run); eps = 1 asks "
        f"{s1['requested_torque_peak']:.4g} N m, capped until {_ms(s1['last_saturated_s'])}",
        f'{_verdict(survives[0])} for sigma, {_verdict(survives[1])} for theta'
        + (' (as on the model plant)' if survives == on_model else
           f' (model plant at 1 kHz: {_verdict(on_model[0])} for sigma, '
           f'{_verdict(on_model[1])} for theta)'))]


def _claim_fuzzy(doc: dict) -> list:
    """Return the row of the comparison with fuzzy."""
    s = doc['scenarios']
    c = 'continuous'
    f2 = s['fig2']
    fp, fg = s['fuzzy_paper'], s['fuzzy']
    faster = (fp[c]['settling_time'] is None
              or f2[c]['settling_time'] < fp[c]['settling_time'])
    return [(
        'Proposed converges faster than fuzzy (Figs. 11-14; fuzzy as in Section 5)', 'faster',
        f"2 % settling of sigma: {_ms(f2[c]['settling_time'])} (proposed, continuous) vs "
        f"{_ms(fp[c]['settling_time'])} for the Section 5 fuzzy controller (it keeps "
        f"abs(theta - y) = {_g(fp[c]['eta_final'])} rad at 10 s: no gravity term); fuzzy + g(q) "
        f"(the package's addition): {_ms(fg[c]['settling_time'])}; max abs(theta - y) after 5 s:"
        f" {_e(f2[c]['eta_peak_after_5s'])} vs {_e(fp[c]['eta_peak_after_5s'])} vs "
        f"{_e(fg[c]['eta_peak_after_5s'])} (fuzzy + g(q))",
        f'{_verdict(faster)} against the Section 5 fuzzy; against fuzzy + g(q): '
        f"{_verdict(f2[c]['settling_time'] < fg[c]['settling_time'])} for sigma, "
        f"{_verdict(f2[c]['eta_peak_after_5s'] < fg[c]['eta_peak_after_5s'])} for theta")]


def _claim_chattering(doc: dict) -> list:
    """Return the row of chattering."""
    s = doc['scenarios']
    c, d = 'continuous', 'sampled'
    f2 = s['fig2']
    sm = s['sliding_mode']
    proposed = ('fig2', 'fig2_disturbed')
    quieter = all(s[n][blk]['chattering']['hf_rms'] < sm[blk]['chattering']['hf_rms']
                  and s[n][blk]['chattering']['reversals_per_s']
                  < sm[blk]['chattering']['reversals_per_s'] for n in proposed for blk in (c, d))
    ch = {(n, blk): s[n][blk]['chattering'] for n in proposed + ('sliding_mode',)
          for blk in (c, d)}
    return [(
        'Avoids torque chattering', 'smooth torques',
        f'torque content above {metrics.CHATTER_CUTOFF_HZ:g} Hz after 1 s (RMS, worst joint): '
        f"proposed {_e(ch['fig2', c]['hf_rms'])} N m (continuous), {_e(ch['fig2', d]['hf_rms'])}"
        f' (1 kHz): integration and rounding noise; under sin t '
        f"{_e(ch['fig2_disturbed', c]['hf_rms'])}, "
        f"{_e(ch['fig2_disturbed', d]['hf_rms'])}; the sliding-mode reference "
        f"{_g(ch['sliding_mode', c]['hf_rms'])} N m (ZOH 0.1 ms), "
        f"{_g(ch['sliding_mode', d]['hf_rms'])} N m (1 kHz). Torque reversals per second: "
        f"proposed {_g(ch['fig2', c]['reversals_per_s'])}, {_g(ch['fig2', d]['reversals_per_s'])}"
        f" ({_g(ch['fig2_disturbed', c]['reversals_per_s'], 2)} under sin t: its extrema), "
        f"sliding mode {_g(ch['sliding_mode', c]['reversals_per_s'], 4)}, "
        f"{_g(ch['sliding_mode', d]['reversals_per_s'], 4)}. Peak torque: proposed "
        f"{f2[c]['torque_peak']:.5g} N m (continuous), {f2[d]['torque_peak']:.4g} N m (1 kHz); "
        f"sliding mode {sm[d]['torque_peak']:.3g} N m",
        f'{_verdict(quieter)}: below the sliding-mode reference on both measures, continuous '
        'and sampled')]


def _claim_globally(doc: dict) -> list:
    """Return the row of "globally"."""
    mc, mcl, mcc = doc['monte_carlo'], doc['monte_carlo_lqr'], doc['monte_carlo_continuous']
    box = mc['box']
    return [(
        '"Globally" valid (abstract, Theorem 1)', 'global',
        f"{mc['converged_fraction'] * 100:.1f} % of {mc['n']} uniform initial states in the box "
        f"theta in [{box['theta'][0]:.3g}, {box['theta'][1]:.3g}]^4 rad, theta' in "
        f"[{box['theta_dot'][0]:g}, {box['theta_dot'][1]:g}]^4 rad/s converged at 1 kHz "
        f"({mc['criterion']}; {mc['diverged']} diverged), "
        f"{_g((mcc['converged_fraction'] or 0) * 100)} % of the first {mcc['n']} in continuous "
        f"time; LQR: {mcl['converged_fraction'] * 100:.1f} %. For the nominal model the "
        "continuous loop gives e' = -(alpha/eps) e and eta' = -eta + e at every state (D(q) is "
        'nonsingular everywhere), so it converges from every state; model error, torque limits '
        'and sampling are outside that argument',
        'the nominal continuous loop: global (proven, see guaranteed); the sampled loop: '
        + ('every sampled state in the box converged' if mc['converged_fraction'] == 1.0
           and mcc['converged_fraction'] == 1.0 else 'not every sampled state converged')
        + ' (a box, not "global")')]


def _claim_sampled_data(doc: dict) -> list:
    """Return the row of sampled data."""
    s = doc['scenarios']
    c, d = 'continuous', 'sampled'
    f2, f2d = s['fig2'], s['fig2_disturbed']
    sd = doc['sampled_data']
    probes = sd['probes_at_limit']
    return [(
        'eps = 0.01 with the printed gain alpha/eps under zero-order hold',
        'no sampling rate named',
        f"stable only for T < 2 eps / alpha = {sd['max_stable_period'] * 1e3:.3g} ms "
        f"({sd['max_stable_period_one_delay'] * 1e3:.3g} ms with one period of delay); simulated:"
        f" bounded at T = {probes['0.9']['period'] * 1e3:.3g} ms, x100 within "
        f"{_ms(probes['1.1']['error_x100_after_s'])} at {probes['1.1']['period'] * 1e3:.3g} ms "
        f"and within {_ms(sd['continuous_error_x100_after_s'])} at "
        f"{sd['period'] * 1e3:g} ms. The exact gain (1 - exp(-alpha T / eps)) / T = "
        f"{sd['exact']['gain']:.4g} 1/s ({sd['exact_gain_over_printed']:.3g} alpha/eps) gives "
        f"the sampled pole exp(-alpha T / eps) = {sd['exact']['spectral_radius']:.3g}, the "
        'continuous decay at the sampling instants; it lowers the peak torque to '
        f"{f2[d]['torque_peak']:.4g} N m (continuous {f2[c]['torque_peak']:.5g}) and raises the "
        f"sigma floor under sin t to {_e(f2d[d]['output_error_peak_after_5s'])} (continuous "
        f"{_e(f2d[c]['output_error_peak_after_5s'])})",
        f"fact: as printed the law needs a rate above {1e-3 / sd['max_stable_period']:.3g} kHz")]


def _claim_example_2(doc: dict) -> list:
    """Return the row of Example 2."""
    ex2 = doc['example2']
    fam = {f"{x['eps']:g}": x['amplitude_after_10s'] for x in ex2['eps_family']}
    p_ex2 = math.log(fam['0.01'] / fam['1']) / math.log(0.01)
    passed = ex2['tracking_error_peak_after_5s'] / ex2['noise_amplitude'] * 100
    return [(
        'Example 2: y tracks sin t with almost disturbance decoupling (Fig. 15)',
        'tracks, w = 0.1 sin t decoupled',
        f'eq. (266) (= eq. 248 with eps = 1, alpha1 = alpha2 = 52), x(0) = 0: abs(x1 - sin t) '
        f"peak after 5 s = {ex2['tracking_error_peak_after_5s']:.3g} "
        f"({ex2['tracking_error_peak_after_5s'] / ex2['noise_amplitude'] * 100:.0f} % of w's "
        f"amplitude); eq. (248)'s family: {_g(fam['0.1'])} (eps = 0.1), {_g(fam['0.01'])} "
        f'(eps = 0.01): proportional to eps^{p_ex2:.2f}',
        f"tracks: {_verdict(ex2['tracking_error_peak_after_5s'] < ex2['noise_amplitude'])}; "
        f'eq. (266) alone passes {passed:.0f} % of w (one eps cannot show "almost"); the eps '
        f'family: decoupling {_verdict(round(p_ex2, 2) > 0.0)}')]


def _claims_abstract(doc: dict) -> list:
    """Return the rows of the abstract's comparisons."""
    s = doc['scenarios']
    c = 'continuous'
    mcl = doc['monte_carlo_lqr']
    rows = []
    rows.append((
        'Superior to the singular perturbation approach (abstract, Section 5)', 'superior',
        'the paper gives no singular-perturbation controller for either example, only the '
        'statement that the sufficient condition of its refs. [37, 38] fails for eq. (263); '
        'there is nothing to simulate against',
        'out of reach'))
    lq = s['lqr']
    rows.append((
        'Takes the place of LQR "without trial and error" (abstract)', 'no trial and error',
        'a statement about the design process, not a measurable property; the proposed design '
        'has free parameters too (eps, alpha, k) for which the paper states no procedure. For '
        "reference, the LQR baseline (Q = diag(100 I, 10 I), R = I: the package's choice): max "
        f"abs(theta - y) after 5 s = {_e(lq[c]['eta_peak_after_5s'])}, "
        f"{mcl['converged_fraction'] * 100:.1f} % of the Monte Carlo box",
        'cannot be tested'))
    rows.append((
        'Takes the place of the posture-energy approach in the swing-up space (abstract)',
        'replaces it',
        'the FLMA is fully actuated (4 torques, 4 joints): swing-up is a problem of '
        'underactuated arms; the paper runs no swing-up scenario and gives no posture-energy '
        'controller. (The Monte Carlo box includes hanging configurations.)',
        'out of reach'))
    return rows


#: The claim groups in the order of their rows in REPORT.md.
CLAIM_GROUPS = (
    _claim_theorem_1,
    _claims_printed_constants,
    _claim_tracking,
    _claim_smaller_eps,
    _claim_rate_formula,
    _claim_decoupling,
    _claim_bounds,
    _claim_attractor,
    _claim_uncertainty,
    _claim_unmodelled_dynamics,
    _claim_fuzzy,
    _claim_chattering,
    _claim_globally,
    _claim_sampled_data,
    _claim_example_2,
    _claims_abstract,
)


def claims(doc: dict) -> list:
    """Return rows (claim, paper, measured, verdict) for REPORT.md, verdicts from the numbers."""
    rows = []
    for group in CLAIM_GROUPS:
        rows += group(doc)
    return rows
