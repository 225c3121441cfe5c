"""
``reproduce``: regenerate the paper's results and check each of its claims.

Runs the scenarios of Figs. 2-6 and 11-14 (10 s, x(0) of eq. 160, the
controller sampled at the configured rate with zero-order hold), Example 2
(Fig. 15), a Monte Carlo test of the "global" claim and Theorem 1 from its
formulas; writes PNG figures and REPORT.md ("paper claims vs measured") to
``--out``, and with ``--json`` prints one JSON document to stdout.
"""

import json
import math
from pathlib import Path
import sys
import time

from flma_ros import example2, metrics
from flma_ros.cli import ArgumentParser
from flma_ros.control import make_controller, make_reference
from flma_ros.control.sampling import stability_margin
from flma_ros.disturbance import Disturbance
from flma_ros.model import ArmModel
from flma_ros.settings import node_settings
from flma_ros.simulation import initial_state, simulate
from flma_ros.theory import attractor_radius, flma_theorem, PAPER_SECTION_4
import numpy as np

DURATION = 10.0
#: name -> (controller method, eps or None, disturbed)
SCENARIOS = {
    'fig2': ('feedback_linearization', 0.01, False),
    'fig2_disturbed': ('feedback_linearization', 0.01, True),
    'fig3': ('feedback_linearization', 1.0, False),
    'fig3_disturbed': ('feedback_linearization', 1.0, True),
    'fuzzy': ('fuzzy', None, False),
    'fuzzy_disturbed': ('fuzzy', None, True),
    'lqr': ('lqr', None, False),
    'pd': ('pd', None, False),
}


class Setup:
    """The configuration every scenario starts from (config/flma.yaml, then ``params_file``)."""

    def __init__(self, params_file=None):
        files = [params_file] if params_file else []
        plant = node_settings('plant', *files)
        controller = node_settings('controller', *files)
        self.model = ArmModel(controller.arm)
        self.controller = controller.controller
        self.period = 1.0 / controller.loop.rate
        self.substeps = plant.plant.substeps
        self.q0, self.qd0 = initial_state(plant.plant.initial_position,
                                          plant.plant.initial_velocity)
        self.reference = make_reference(self.controller.reference)
        self.k_gain = self.controller.k_gain
        self.alpha = float(min(self.controller.alpha))

    def controller_for(self, method, eps=None):
        settings = self.controller.replace(method=method,
                                           eps=self.controller.eps if eps is None else eps)
        return make_controller(settings, self.model, self.period)


def scenario_metrics(result, eps_for_radius: float, disturbed: bool, setup: Setup) -> dict:
    """Return the per-scenario numbers of the JSON document."""
    t = result.t
    y = result.reference_position
    e = metrics.output_error(result.q, result.qd, y)
    eta = metrics.position_error(result.q, y)
    norm = metrics.error_norm(e, eta)
    radius, source = attractor_radius(eps_for_radius, setup.alpha, setup.k_gain,
                                      Disturbance.paper() if disturbed else None)
    settling = metrics.settling_time(t, e)
    return {
        'output_error_final': float(np.max(np.abs(e[-1]))),
        'output_error_peak_after_1s': metrics.peak_after(t, e, 1.0),
        'eta_peak_after_5s': metrics.peak_after(t, eta, 5.0),
        'settling_time': float(np.max(settling)) if np.all(np.isfinite(settling)) else None,
        'torque_total_variation': metrics.total_variation(result.tau),
        'torque_peak': float(np.max(np.abs(result.tau))),
        'inside_attractor_fraction_after_5s': metrics.inside_fraction(t, norm, radius, 5.0),
        'attractor_radius': radius,
        'attractor_radius_source': source,
        'ultimate_bound_after_5s': metrics.ultimate_bound(t, norm, 5.0),
        'eta_rate_fit': _finite_min(metrics.fitted_rate(t, eta)),
        'diverged': bool(result.diverged),
    }


def _finite_min(values):
    values = np.asarray(values)[np.isfinite(values)]
    return float(values.min()) if values.size else None


def run_scenarios(setup: Setup):
    """Simulate every scenario; return {name: (result, metrics)}."""
    out = {}
    for name, (method, eps, disturbed) in SCENARIOS.items():
        controller = setup.controller_for(method, eps)
        result = simulate(controller, setup.reference, setup.q0, setup.qd0, DURATION,
                          setup.period, plant=setup.model, substeps=setup.substeps,
                          disturbance=Disturbance.paper() if disturbed else None)
        summary = {'controller': method,
                   'eps': eps if eps is not None else None,
                   'disturbance': disturbed}
        summary.update(scenario_metrics(result, eps if eps is not None else 0.01, disturbed,
                                        setup))
        out[name] = (result, summary)
    return out


def monte_carlo(setup: Setup, method: str, n: int, seed: int, tolerance: float = 1e-3):
    """Simulate n initial states theta in [-pi, pi], theta' in [-5, 5] at once."""
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-math.pi, math.pi, (n, 4))
    qd0 = rng.uniform(-5.0, 5.0, (n, 4))
    controller = setup.controller_for(method, 0.01 if method == 'feedback_linearization' else None)
    started = time.perf_counter()
    result = simulate(controller, setup.reference, q0, qd0, DURATION, setup.period,
                      plant=setup.model, substeps=setup.substeps,
                      record_every=int(round(DURATION / setup.period)))
    elapsed = time.perf_counter() - started
    y = result.reference_position[-1]
    e = np.abs(metrics.output_error(result.q[-1], result.qd[-1], y)).max(axis=-1)
    eta = np.abs(metrics.position_error(result.q[-1], y)).max(axis=-1)
    e = np.where(result.diverged, np.inf, e)
    converged = (e < tolerance) & (eta < 10.0 * tolerance) & ~result.diverged
    return {'controller': method, 'n': n, 'seed': seed, 'tolerance': tolerance,
            'converged_fraction': float(np.mean(converged)),
            'diverged': int(np.sum(result.diverged)),
            'worst_output_error_final': float(np.max(e)) if np.all(np.isfinite(e)) else None,
            'worst_eta_final': float(np.max(eta)),
            'wall_time_s': elapsed}


def sampled_data_check(setup: Setup) -> dict:
    """Show that the printed continuous gain diverges at the configured rate."""
    from flma_ros.control.feedback_linearization import FeedbackLinearization
    naive = FeedbackLinearization(setup.model, 0.01, setup.alpha, 'continuous')
    result = simulate(naive, setup.reference, setup.q0, setup.qd0, 0.05, setup.period,
                      plant=setup.model)
    e = np.abs(metrics.output_error(result.q, result.qd, result.reference_position)).max(axis=1)
    grows = np.nonzero(e > 100.0 * e[0])[0]
    return {
        'period': setup.period,
        'continuous': stability_margin(setup.alpha, 0.01, setup.period)._asdict(),
        'exact': stability_margin(setup.alpha, 0.01, setup.period, 0, 'exact')._asdict(),
        'continuous_diverged': bool(result.diverged),
        'continuous_error_x100_after_s': float(result.t[grows[0]]) if grows.size else None,
    }


def _verdict(ok):
    return 'holds' if ok else 'does not hold'


#: Thresholds of the verdicts below.
SMALL_ERROR = 1e-2        # "small" tracking error [rad], 1 % of the disturbance amplitude
CHATTER_RATIO = 10.0      # torque total variation / peak above which a torque chatters
PRINTED_TOLERANCE = 0.01  # relative agreement of a printed constant with its formula


def claims(doc: dict) -> list:
    """Return rows (claim, paper, measured, verdict) for REPORT.md, verdicts from the numbers."""
    s = doc['scenarios']
    th_d, th_0 = doc['theorem']['paper_disturbance'], doc['theorem']['no_disturbance']
    mc, mc_lqr = doc['monte_carlo'], doc['monte_carlo_lqr']
    printed = PAPER_SECTION_4
    rows = [(
        'Theorem 1 holds for eps = 0.01 under the disturbance (Section 4)',
        f"H11 = {printed['H11']:g}, H12 = {printed['H12']:.3g}, H22 = {printed['H22']:g}, "
        f"T = {printed['T']:g}, T2 = {printed['T2']:g}",
        f"eqs. (213)-(220) with phi from q*: H11 = {th_d['H11']:.4g}, H12 = {th_d['H12']:.4g}, "
        f"H22 = {th_d['H22']:.5g}, min eig(H) = {th_d['H_min_eigenvalue']:.4g}",
        _verdict(th_d['conditions_met']))]
    differ = [key for key in ('H11', 'H12', 'H22', 'T', 'T2', 'alpha_s')
              if abs(th_0[key] - printed[key]) > PRINTED_TOLERANCE * abs(printed[key])]
    rows.append((
        'The printed constants follow from the formulas (without disturbance)', 'as above',
        ', '.join(f'{key} = {th_0[key]:.4g}' for key in ('H11', 'H12', 'H22', 'T', 'T2')),
        'holds' if not differ else f"does not hold for {', '.join(differ)}"))
    rows.append((
        'Outputs track pi/6 (Fig. 2, eps = 0.01)', 'errors converge',
        f"max abs(sigma - y) at 10 s = {s['fig2']['output_error_final']:.2e}, "
        f"max abs(theta - y) after 5 s = {s['fig2']['eta_peak_after_5s']:.2e}",
        _verdict(s['fig2']['output_error_final'] < SMALL_ERROR
                 and s['fig2']['eta_peak_after_5s'] < SMALL_ERROR)))
    sigma_faster = s['fig2']['settling_time'] < s['fig3']['settling_time']
    theta_faster = s['fig2']['eta_rate_fit'] > 1.5 * s['fig3']['eta_rate_fit']
    rows.append((
        'Smaller eps converges faster (Figs. 2-3)', 'eps = 0.01 faster than eps = 1',
        f"2 % settling of sigma: {s['fig2']['settling_time']:.3g} s vs "
        f"{s['fig3']['settling_time']:.3g} s; fitted rate of theta - y: "
        f"{s['fig2']['eta_rate_fit']:.3g} vs {s['fig3']['eta_rate_fit']:.3g} 1/s",
        f'{_verdict(sigma_faster)} for sigma, {_verdict(theta_faster)} for theta'))
    d = s['fig2_disturbed']
    rows.append((
        'Almost disturbance decoupling under sin t (eqs. 111-112)', 'tracking errors stay small',
        f"max abs(sigma - y) after 1 s = {d['output_error_peak_after_1s']:.2e}; "
        f"max abs(theta - y) after 5 s = {d['eta_peak_after_5s']:.3f} rad",
        f"{_verdict(d['output_error_peak_after_1s'] < SMALL_ERROR)} for sigma, "
        f"{_verdict(d['eta_peak_after_5s'] < SMALL_ERROR)} for theta"))
    rows.append((
        'Errors enter the global attractor and stay (Figs. 4-6)',
        f"radius {d['attractor_radius']:.3f} ({d['attractor_radius_source']})",
        f"ultimate bound of the error norm after 5 s = {d['ultimate_bound_after_5s']:.3f}; "
        f"fraction of time inside after 5 s = {d['inside_attractor_fraction_after_5s']:.2f}",
        _verdict(d['ultimate_bound_after_5s'] <= d['attractor_radius'])))
    rows.append((
        'Proposed converges faster than fuzzy (Figs. 11-14)', 'faster',
        f"sigma settling {s['fig2']['settling_time']:.3g} s vs "
        f"{s['fuzzy']['settling_time']:.3g} s;"
        f" max abs(theta - y) after 5 s {s['fig2']['eta_peak_after_5s']:.2e} vs "
        f"{s['fuzzy']['eta_peak_after_5s']:.2e}",
        f"{_verdict(s['fig2']['settling_time'] < s['fuzzy']['settling_time'])} for sigma, "
        f"{_verdict(s['fig2']['eta_peak_after_5s'] < s['fuzzy']['eta_peak_after_5s'])} "
        'for theta'))
    ratio = s['fig2']['torque_total_variation'] / s['fig2']['torque_peak']
    peak_ratio = s['fig2']['torque_peak'] / s['fuzzy']['torque_peak']
    rows.append((
        'Avoids torque chattering', 'smooth torques',
        f'total variation / peak = {ratio:.3g} (chattering above {CHATTER_RATIO:g}); peak '
        f"{s['fig2']['torque_peak']:.4g} N m, {peak_ratio:.3g} times the fuzzy baseline's",
        _verdict(ratio < CHATTER_RATIO)))
    rows.append((
        '"Globally" valid (Monte Carlo, nominal plant)', 'global',
        f"{mc['converged_fraction'] * 100:.1f} % of {mc['n']} states converged, "
        f"{mc['diverged']} diverged; LQR: {mc_lqr['converged_fraction'] * 100:.1f} %",
        _verdict(mc['converged_fraction'] == 1.0)))
    sd = doc['sampled_data']
    rows.append((
        'eps = 0.01 as printed (continuous gain alpha/eps)', 'implementable',
        f"at T = {sd['period'] * 1e3:g} ms gain*T = {sd['continuous']['loop_gain']:g} "
        f"(stable below {sd['continuous']['max_stable_loop_gain']:g}), simulated: "
        f"{'diverged' if sd['continuous_diverged'] else 'bounded'}; exact discretization "
        f"gain*T = {sd['exact']['loop_gain']:.3g}",
        _verdict(sd['continuous']['stable'] and not sd['continuous_diverged'])))
    ex2 = doc['example2']
    rows.append((
        'Example 2: y tracks sin t with almost disturbance decoupling (Fig. 15)',
        'tracks, w = 0.1 sin t decoupled',
        f"abs(x1 - sin t) at 10 s = {ex2['tracking_error_final']:.3g}, peak after 5 s = "
        f"{ex2['tracking_error_peak_after_5s']:.3g} (w's amplitude 0.1)",
        f"tracks: {_verdict(ex2['tracking_error_peak_after_5s'] < 0.1)}; decoupled: "
        f"{_verdict(ex2['tracking_error_peak_after_5s'] < SMALL_ERROR)}"))
    rows.append((
        'k(eps)', 'eq. (203): 20000 sqrt(eps); Section 4: 2000 sqrt(eps)',
        f"k_gain = {doc['k_gain']:g} used (Section 4)", 'the paper prints two values'))
    return rows


def write_figures(out: Path, scenarios: dict, ex2, radius_name='fig2_disturbed'):
    """Write the PNG figures; return their file names."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    files = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)

    for fig_name, names in (('fig2_outputs_eps0.01.png', ('fig2', 'fig2_disturbed')),
                            ('fig3_outputs_eps1.png', ('fig3', 'fig3_disturbed'))):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        for ax, name in zip(axes, names):
            result = scenarios[name][0]
            for j in range(4):
                ax.plot(result.t, result.q[:, j], label=f'theta{j + 1}')
                ax.plot(result.t, result.output[:, j], '--', lw=0.8, label=f'sigma{j + 1}')
            ax.plot(result.t, result.reference_position[:, 0], 'k:', label='y = pi/6')
            ax.set_title(f'{name}: outputs')
            ax.set_xlabel('t [s]')
            ax.set_ylim(-1.0, 2.0)
        axes[0].set_ylabel('[rad]')
        axes[1].legend(fontsize=7, ncol=3)
        save(fig, fig_name)

    result, summary = scenarios[radius_name]
    e = metrics.output_error(result.q, result.qd, result.reference_position)
    eta = metrics.position_error(result.q, result.reference_position)
    norm = metrics.error_norm(e, eta)
    radius = summary['attractor_radius']
    enter = metrics.entry_time(result.t, norm, radius)
    windows = (('before entering', result.t < (enter if math.isfinite(enter) else 1.0)),
               ('on entering', np.abs(result.t - (enter if math.isfinite(enter) else 1.0)) < 0.5),
               ('after entering', result.t > (enter if math.isfinite(enter) else 1.0) + 0.5))
    fig = plt.figure(figsize=(14, 4.5))
    u, v = np.mgrid[0:2 * np.pi:30j, 0:np.pi:15j]
    for i, (title, mask) in enumerate(windows):
        ax = fig.add_subplot(1, 3, i + 1, projection='3d')
        ax.plot(eta[mask, 0], eta[mask, 2], eta[mask, 3], lw=1)
        ax.plot_wireframe(radius * np.cos(u) * np.sin(v), radius * np.sin(u) * np.sin(v),
                          radius * np.cos(v), color='grey', lw=0.3)
        ax.set_xlabel('eta1 (= eta2)')
        ax.set_ylabel('eta3')
        ax.set_zlabel('eta4')
        ax.set_box_aspect((1, 1, 1))
        for axis in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
            axis(-0.8, 0.8)
        ax.set_title(f'{title} (r = {radius:.3f})')
    save(fig, 'fig4_6_attractor.png')

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(result.t, norm, label='||[e; eta]||, eps 0.01, disturbed')
    ax.axhline(radius, color='k', ls='--', label=f'radius {radius:.3f}')
    ax.set_xlabel('t [s]')
    ax.legend()
    save(fig, 'attractor_norm.png')

    for j in range(4):
        fig, ax = plt.subplots(figsize=(7, 4))
        for name in ('fig2', 'fuzzy', 'lqr', 'pd'):
            res = scenarios[name][0]
            ax.plot(res.t, res.q[:, j] - res.reference_position[:, j], label=name)
        ax.set_title(f'output {j + 1}: tracking error theta{j + 1} - y{j + 1}')
        ax.set_xlabel('t [s]')
        ax.set_ylabel('[rad]')
        ax.legend()
        save(fig, f'fig{11 + j}_error_output{j + 1}.png')

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(ex2.t, ex2.x[:, 0], label='y = x1')
    ax.plot(ex2.t, ex2.reference, 'k--', label='sin t')
    ax.set_xlabel('t [s]')
    ax.legend()
    ax.set_title('Example 2 (eq. 266), w = 0.1 sin t')
    save(fig, 'fig15_example2.png')
    return files


def write_report(out: Path, doc: dict, files: list):
    """Write REPORT.md."""
    lines = ["# flma_ros: the paper's claims, measured", '',
             'Generated by `python -m flma_ros reproduce`. Scenarios: 10 s from x(0) of '
             f'eq. (160), controller sampled every {doc["period"] * 1e3:g} ms with zero-order '
             'hold, the feedback-linearization gain in its exact sampled-data form '
             '(the printed continuous gain diverges at this rate, see the last rows).', '',
             '| claim | paper | measured | verdict |', '| --- | --- | --- | --- |']
    lines += [f'| {a} | {b} | {c} | {d} |' for a, b, c, d in claims(doc)]
    lines += ['', '## Scenarios', '',
              '| scenario | final max abs(sigma - y) | peak after 1 s | max abs(theta - y) '
              'after 5 s | settling [s] | torque TV [N m] | torque peak [N m] '
              '| inside after 5 s |',
              '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for name, s in doc['scenarios'].items():
        settling = 'n/a' if s['settling_time'] is None else f"{s['settling_time']:.3g}"
        lines.append(f"| {name} | {s['output_error_final']:.2e} | "
                     f"{s['output_error_peak_after_1s']:.2e} | {s['eta_peak_after_5s']:.2e} | "
                     f"{settling} | {s['torque_total_variation']:.4g} | "
                     f"{s['torque_peak']:.4g} | {s['inside_attractor_fraction_after_5s']:.2f} |")
    lines += ['', "Without disturbance the theorem's radius is 0 (T1 = 0): no trajectory is "
              "inside it in finite time, so the undisturbed scenarios' inside fractions are 0 "
              "by definition. With the disturbance the radius is the one the paper's printed "
              'constants imply, since the conditions fail.', '', '## Theorem 1', '']
    for key, th in doc['theorem'].items():
        lines.append(f"- {key}: {th['verdict']}")
    lines += ['', '## Figures', ''] + [f'![{f}]({f})' for f in files]
    (out / 'REPORT.md').write_text('\n'.join(lines) + '\n')


def build(setup: Setup, n_monte_carlo: int, seed: int):
    """Run everything; return the JSON document and the raw results."""
    scenarios = run_scenarios(setup)
    ex2 = example2.simulate(DURATION)
    doc = {
        'period': setup.period,
        'k_gain': setup.k_gain,
        'theorem': {
            'paper_disturbance': flma_theorem(0.01, setup.alpha, setup.k_gain,
                                              Disturbance.paper()).as_dict(),
            'no_disturbance': flma_theorem(0.01, setup.alpha, setup.k_gain).as_dict(),
            'eps_1_no_disturbance': flma_theorem(1.0, setup.alpha, setup.k_gain).as_dict(),
        },
        'scenarios': {name: summary for name, (_, summary) in scenarios.items()},
        'monte_carlo': monte_carlo(setup, 'feedback_linearization', n_monte_carlo, seed),
        'monte_carlo_lqr': monte_carlo(setup, 'lqr', n_monte_carlo, seed),
        'sampled_data': sampled_data_check(setup),
        'example2': {
            'tracking_error_final': float(abs(ex2.tracking_error[-1])),
            'tracking_error_peak_after_5s': metrics.peak_after(ex2.t, ex2.tracking_error[:, None],
                                                               5.0),
            'initial_state': [0.0, 0.0], 'gains': list(example2.GAINS_EQ_266),
        },
    }
    return doc, scenarios, ex2


def _parser():
    parser = ArgumentParser(prog='reproduce', description=__doc__.strip().splitlines()[0])
    parser.add_argument('--json', action='store_true', help='print one JSON document to stdout')
    parser.add_argument('--out', default='reproduce_out',
                        help='folder for the figures and REPORT.md (default: reproduce_out)')
    parser.add_argument('--params-file', default=None, help='parameter file (default: packaged)')
    parser.add_argument('--monte-carlo', type=int, default=1000, metavar='N',
                        help='initial states for the Monte Carlo test (default: 1000)')
    parser.add_argument('--seed', type=int, default=2026, help='Monte Carlo seed (default: 2026)')
    parser.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    return parser


def main(argv=None) -> int:
    """Run ``reproduce``."""
    args = _parser().parse_args(argv)
    try:
        if args.monte_carlo < 1:
            raise ValueError(f'--monte-carlo must be at least 1, got {args.monte_carlo}')
        setup = Setup(args.params_file)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f'reproduce: {exc}', file=sys.stderr)
        return 2
    doc, scenarios, ex2 = build(setup, args.monte_carlo, args.seed)
    files = [] if args.no_figures else write_figures(out, scenarios, ex2)
    write_report(out, doc, files)
    (out / 'results.json').write_text(json.dumps(doc, indent=2) + '\n')
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        for claim, _, measured, verdict in claims(doc):
            print(f'- {claim}: {verdict} ({measured})')
        print(f'report: {out / "REPORT.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
