"""
The PNG figures of ``reproduce``: one function per figure, ``write_figures`` runs them.

Each figure function draws one figure (or one family, Figs. 11-14) from the raw runs and
saves it through the driver, which knows the folder and collects the file names.
"""

import math
from pathlib import Path

from flma_ros import metrics
from flma_ros.theory.theorem1 import appendix_bounds, flma_lyapunov
from flma_ros.tools.reproduce.report import SCENARIO_LABELS
from flma_ros.tools.reproduce.scenarios import SCENARIOS
from flma_ros.tools.reproduce.unknown_plants import (ARM7_JOINTS, MUJOCO_EFFORT_LIMIT,
                                                     MUJOCO_PLANTS, MUJOCO_SCENARIOS)
import numpy as np


#: Line styles that keep coinciding joints visible: wide translucent under narrow dashed.
JOINT_STYLES = ({'ls': '-', 'lw': 3.2, 'alpha': 0.45}, {'ls': '--', 'lw': 2.0},
                {'ls': '-.', 'lw': 1.4}, {'ls': ':', 'lw': 1.4})
JOINT_COLORS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:red')


def _coincide_note(values) -> str:
    """Return which joints' curves coincide (to 1e-9), for a title."""
    groups, seen = [], set()
    for i in range(values.shape[1]):
        if i in seen:
            continue
        same = [j for j in range(values.shape[1])
                if np.max(np.abs(values[:, j] - values[:, i])) < 1e-9]
        seen.update(same)
        if len(same) > 1:
            groups.append(', '.join(str(j + 1) for j in same))
    return f"joints {'; '.join(groups)} coincide" if groups else ''


def _figure_outputs(plt, save, scenarios, fig_name, names, early):
    """Write Fig. 2 or 3: joint angles and outputs of one eps, without and with sin t."""
    y_label = r'$y_{track} = \pi/6$'
    eps = SCENARIOS[names[0]][1]
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5))
    for row, name in enumerate(names):
        res_c, res_s = scenarios[name][0]['continuous'], scenarios[name][0]['sampled']
        ax_q, ax_s = axes[row]
        for j in range(4):
            style = dict(JOINT_STYLES[j], color=JOINT_COLORS[j])
            ax_q.plot(res_c.t, res_c.q[:, j], label=fr'$\theta_{j + 1}$, continuous', **style)
            ax_q.plot(res_s.t, res_s.q[:, j], color='k', lw=0.6, ls=(0, (1, 3)),
                      label='1 kHz (all joints)' if j == 0 else None)
            window = res_c.t <= early
            ax_s.plot(res_c.t[window] * 1e3, res_c.output[window, j],
                      label=fr'$\sigma_{j + 1}$, continuous', **style)
            window = res_s.t <= early
            every = max(1, int(window.sum()) // 25)
            shown = f' (every {every}th shown)' if every > 1 else ''
            ax_s.plot(res_s.t[window] * 1e3, res_s.output[window, j], 'k.', ms=3,
                      markevery=every, label=None if j else '1 kHz samples' + shown)
        for ax in (ax_q, ax_s):
            ax.axhline(math.pi / 6, color='k', ls='-.', lw=0.8, label=y_label)
            ax.set_ylabel('[rad]' if ax is ax_q else r'$\sigma = \theta + \dot\theta$ '
                          '[rad + rad/s]')
            ax.grid(alpha=0.3)
        ax_q.set_xlabel('t [s]')
        ax_s.set_xlabel('t [ms]')
        tag = 'under sin t (eqs. 111-112)' if SCENARIOS[name][2] else 'no disturbance'
        ax_q.set_title(f'joint angles, eps = {eps:g}, {tag}\n({_coincide_note(res_c.q)})',
                       fontsize=9)
        ax_s.set_title(f'outputs sigma_i, first {early * 1e3:g} ms, eps = {eps:g}, {tag}\n'
                       f'({_coincide_note(res_c.output[res_c.t <= early])})', fontsize=9)
    legend = {}
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.legend(legend.values(), legend.keys(), loc='lower center', ncol=6, fontsize=8,
               bbox_to_anchor=(0.5, -0.05))
    fig.suptitle(f'Fig. {2 if eps == 0.01 else 3} reproduced: outputs of the proposed '
                 f'controller (eq. 163), eps = {eps:g}, x(0) of eq. (160)')
    fig.tight_layout()
    save(fig, fig_name)


def _figure_attractor(plt, save, scenarios, doc, radius_name):
    """Write Figs. 4-6: the errors in the attractor's space and the balls of eqs. (262), (A.26)."""
    s = doc['scenarios'][radius_name]
    r262, r26 = s['attractor_radius'], s['attractor_radius_A26']
    res = scenarios[radius_name][0]['continuous']
    e = metrics.output_error(res.q, res.qd, res.reference_position)
    eta = metrics.position_error(res.q, res.reference_position)
    ne, neta = np.linalg.norm(e, axis=1), np.linalg.norm(eta, axis=1)
    enter = metrics.entry_time(res.t, np.hypot(ne, neta), r262)
    enter = enter if math.isfinite(enter) else 1.0
    phases = ((res.t < enter, f'before entering (t < {enter:.2f} s)', 'tab:red'),
              ((res.t >= enter) & (res.t < enter + 0.5), 'on entering (next 0.5 s)',
               'tab:orange'),
              (res.t >= enter + 0.5, 'after first entering: the run leaves the ball again '
               f"(inside {100 * s['inside_attractor_fraction_after_5s']:.0f} % of t > 5 s)",
               'tab:blue'))
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.8))
    for ax, log in zip(axes, (False, True)):
        x = np.geomspace(1e-6, 1.0, 400) if log else np.linspace(0.0, 1.0, 400)
        for radius, label, ls in ((r262, f'ball of eq. (262), r = sqrt(T1 / (T T2)) = {r262:.3f}'
                                         ' (printed T = 2, T2 = 1)', '--'),
                                  (r26, 'ball of eq. (A.26), r sqrt(Dmax/Dmin) = '
                                        f'{r26:.3f}', ':')):
            ax.plot(radius * x, radius * np.sqrt(1.0 - x * x), 'k', ls=ls, label=label)
        for mask, label, color in phases:
            ax.plot(np.maximum(ne[mask], 1e-6), neta[mask], '.', ms=2, color=color,
                    label=label)
        ax.plot(ne[0], neta[0], 'ks', ms=6, label='x(0) of eq. (160)')
        ax.set_xlabel(r'$\|\bar e_{track}\| = \|\sigma - y\|$ [rad + rad/s]'
                      + (' (log scale)' if log else ''))
        ax.set_ylabel(r'$\|\eta\| = \|\theta - y\|$ [rad]')
        ax.set_ylim(0.0, 1.7)
        ax.grid(alpha=0.3, which='both')
        if log:
            ax.set_xscale('log')
            ax.set_xlim(1e-6, 2.0)
            ax.set_title('the same with a log scale on ||e||, to show the motion\n'
                         'after the 1 ms sigma transient (same ball boundaries)', fontsize=9)
        else:
            ax.set_aspect('equal')
            ax.set_xlim(0.0, 1.7)
            ax.set_title("Figs. 4-6 in the attractor's space (eq. A.23): balls\n"
                         '||e||^2 + ||eta||^2 <= r^2; eps = 0.01, sin t, continuous',
                         fontsize=9)
    legend = axes[1].legend(fontsize=8, loc='center left', bbox_to_anchor=(1.01, 0.5))
    for handle in getattr(legend, 'legend_handles', None) or legend.legendHandles:
        if hasattr(handle, 'set_markersize'):
            handle.set_markersize(6)
    fig.tight_layout()
    save(fig, 'fig4_6_attractor.png')


def _figure_attractor_norm(plt, save, scenarios, doc, radius_name):
    """Write the distance to the attractor centre against the radii of eqs. (262) and (A.26)."""
    s = doc['scenarios'][radius_name]
    r262, r26 = s['attractor_radius'], s['attractor_radius_A26']
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, color in (('fig2', 'tab:green'), (radius_name, 'tab:blue')):
        for block, style in (('sampled', {'lw': 4.0, 'alpha': 0.35}),
                             ('continuous', {'lw': 1.2})):
            res = scenarios[name][0][block]
            norm = metrics.error_norm(
                metrics.output_error(res.q, res.qd, res.reference_position),
                metrics.position_error(res.q, res.reference_position))
            ax.semilogy(res.t, norm, color=color, **style,
                        label=f'{SCENARIO_LABELS[name]}, '
                              f"{'continuous' if block == 'continuous' else '1 kHz (wide)'}")
    ax.axhline(r262, color='k', ls='--', lw=0.8, label=f'radius of eq. (262): {r262:.3f}')
    ax.axhline(r26, color='k', ls=':', lw=0.8, label=f'radius of eq. (A.26): {r26:.3f}')
    ax.set_xlabel('t [s]')
    ax.set_ylabel(r'$\|[\sigma - y;\ \theta - y]\|$ (rad and rad/s, mixed as in eq. A.23)',
                  fontsize=8)
    ax.set_title('Distance to the attractor centre (eq. A.23), eps = 0.01\n'
                 '(continuous and 1 kHz coincide at this scale)', fontsize=10)
    ax.grid(alpha=0.3, which='both')
    ax.legend(fontsize=7, loc='center left', bbox_to_anchor=(1.01, 0.5))
    save(fig, 'attractor_norm.png')


def _figures_error_outputs(plt, save, scenarios):
    """Write Figs. 11-14: the output tracking error of each output, every controller."""
    compare = [('sliding_mode', 'sampled', 'sliding mode, 1 kHz (drawn first, translucent)',
                'tab:cyan', '-', 0.6),
               ('fig2', 'continuous', 'proposed (eq. 163), continuous', 'k', '-', 1.2),
               ('fig2', 'sampled', 'proposed (eq. 163), 1 kHz', 'tab:gray', '--', 1.5),
               ('fuzzy_paper', 'continuous', 'fuzzy, Section 5 (no g(q))', 'tab:red', '-', 1.5),
               ('fuzzy', 'continuous', 'fuzzy + g(q) (package)', 'tab:orange', '-.', 1.2),
               ('lqr', 'continuous', 'LQR (package)', 'tab:green', '-', 1.0),
               ('pd', 'continuous', 'computed-torque PD (package)', 'tab:purple', ':', 1.2)]
    for j in range(4):
        fig, axes = plt.subplots(1, 2, figsize=(15, 4.5), sharey=True)
        for ax, suffix in zip(axes, ('', '_disturbed')):
            for name, block, label, color, ls, lw in compare:
                if name + suffix not in scenarios:
                    continue
                res = scenarios[name + suffix][0][block]
                err = np.abs(res.output[:, j] - res.reference_position[:, j])
                ax.semilogy(res.t, np.maximum(err, 1e-17), color=color, ls=ls, lw=lw,
                            alpha=0.45 if name == 'sliding_mode' else 1.0, label=label,
                            zorder=1 if name == 'sliding_mode' else 2)
            ax.set_ylim(1e-17, 10.0)
            ax.set_xlabel('t [s]')
            ax.grid(alpha=0.3, which='both')
            ax.set_title('no disturbance' if not suffix else "the paper's sin t on x1, x3 "
                         '(eqs. 111-112; PD and LQR have no disturbed run)', fontsize=9)
        axes[0].set_ylabel(fr'$|\sigma_{j + 1} - y_{j + 1}|$ [rad + rad/s] (floor 1e-17)')
        fig.suptitle(f'Fig. {11 + j} reproduced: output tracking error of output {j + 1} (the '
                     "continuous proposed loop reaches the integrator's noise floor, 1e-16 to "
                     '1e-12, within 10 ms)', fontsize=9)
        axes[1].legend(fontsize=7, loc='center left', bbox_to_anchor=(1.01, 0.5))
        fig.tight_layout()
        save(fig, f'fig{11 + j}_error_output{j + 1}.png')


def _figure_chattering(plt, save, scenarios, doc):
    """Write the chattering figure: joint 2's torque over 20 ms and both measures of every run."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    for name, block, label, color in (
            ('sliding_mode', 'continuous', 'sliding mode, ZOH 0.1 ms', 'tab:cyan'),
            ('sliding_mode', 'sampled', 'sliding mode, 1 kHz', 'tab:blue'),
            ('fig2', 'continuous', 'proposed, continuous', 'k'),
            ('fig2', 'sampled', 'proposed, 1 kHz (coincides)', 'tab:gray')):
        res = scenarios[name][0][block]
        window = (res.t >= 5.0) & (res.t <= 5.02)
        ax.step(res.t[window] * 1e3 - 5000.0, res.tau[window, 1], where='post', color=color,
                lw=2.5 if label.endswith('continuous') else 0.9,
                ls='--' if 'coincides' in label else '-', label=label)
    ax.set_xlabel('t - 5 s [ms]')
    ax.set_ylabel(r'$\tau_2$ [N m]')
    ax.set_title('joint-2 torque over 20 ms (no disturbance)', fontsize=9)
    ax.legend(fontsize=7, loc='upper center', bbox_to_anchor=(0.5, -0.3), ncol=2)
    ax.grid(alpha=0.3)
    names = [n for n in SCENARIOS if n in doc['scenarios']]
    x = np.arange(len(names))
    for ax, key, ylabel in ((axes[1], 'hf_rms', 'torque above 50 Hz after 1 s [N m RMS]'),
                            (axes[2], 'reversals_per_s', 'torque reversals after 1 s [1/s]')):
        for offset, block, color in ((-0.2, 'continuous', 'tab:blue'),
                                     (0.2, 'sampled', 'tab:orange')):
            values = [max(doc['scenarios'][n][block]['chattering'][key], 1e-14)
                      for n in names]
            ax.bar(x + offset, values, width=0.4, color=color,
                   label='continuous (sliding mode: ZOH 0.1 ms)' if block == 'continuous'
                   else '1 kHz')
        ax.set_yscale('log')
        ax.set_xticks(x)
        ax.set_xticklabels([SCENARIO_LABELS[n] for n in names], rotation=70, ha='right',
                           fontsize=7)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3, axis='y')
        ax.legend(fontsize=7)
    axes[1].set_title('chattering: high-frequency torque (worst joint; 1e-14 = none)',
                      fontsize=9)
    axes[2].set_title('chattering: sign changes of the torque increments', fontsize=9)
    fig.tight_layout()
    save(fig, 'chattering.png')


def _figure_uncertainty(plt, save, scenarios, uncertainty):
    """Write the model-uncertainty figure: the errors with plant masses and inertias scaled."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    runs = [('1', scenarios['fig2'][0])]
    runs += [(f, entry['nominal'][0]) for f, (_, entry) in uncertainty.items()]
    colors = {'1': 'k', '0.8': 'tab:green', '1.2': 'tab:purple'}
    widths = {'1': 1.0, '0.8': 3.5, '1.2': 1.2}
    for factor, results in runs:
        for block, ls in (('continuous', '-'), ('sampled', '--')):
            res = results[block]
            e = np.abs(res.output - res.reference_position).max(axis=1)
            eta = np.abs(res.q - res.reference_position).max(axis=1)
            label = f"masses x{float(factor):g}, {'continuous' if ls == '-' else '1 kHz'}"
            style = {'ls': ls, 'color': colors[factor], 'lw': widths[factor],
                     'alpha': 0.5 if factor == '0.8' else 1.0, 'label': label}
            axes[0].semilogy(res.t, np.maximum(e, 1e-17), **style)
            axes[1].semilogy(res.t, np.maximum(eta, 1e-17), **style)
    for ax, what in ((axes[0], r'$\max_i |\sigma_i - y_i|$ [rad + rad/s]'),
                     (axes[1], r'$\max_i |\theta_i - y_i|$ [rad]')):
        ax.set_xlabel('t [s]')
        ax.set_ylabel(what)
        ax.grid(alpha=0.3, which='both')
    axes[0].set_ylim(1e-17, 10.0)
    axes[1].legend(fontsize=7, loc='center left', bbox_to_anchor=(1.01, 0.5))
    fig.suptitle('Model uncertainty theta_un: plant masses and inertias scaled, controller '
                 'nominal (eps = 0.01, no disturbance)\nx0.8 (wide) and x1.2 nearly '
                 'coincide: offsets of equal size and opposite sign', fontsize=10)
    fig.tight_layout()
    save(fig, 'uncertainty.png')


#: bounds.png's panels: (measured, bound names, y label); one unit per panel
BOUND_PANELS = (
    ('pointwise', ('pointwise_A20',), r'$\max_i|\sigma_i - y_i|$ [rad + rad/s]'),
    ('integral', ('integral_A5',), r'$\max_i\int(\sigma_i - y_i)^2 dt$ [(rad + rad/s)$^2$ s]'),
    ('norm', ('norm_A26',), r'$\|[e;\ \eta]\|$ [rad, rad + rad/s]'),
    ('J', ('lyapunov_A19', 'lyapunov_216'), r'$J_{lin+non}$ [(rad + rad/s)$^2$]'))


def _bound_panels(res, c, alpha, disturbed: bool):
    """Return {panel: (measured, {bound: curve})} of one run, each in its panel's unit."""
    e = metrics.output_error(res.q, res.qd, res.reference_position)
    eta = metrics.position_error(res.q, res.reference_position)
    j = flma_lyapunov(e, eta, c.k, alpha)
    norm = metrics.error_norm(e, eta)
    noise = (res.t - 0.5 * np.sin(2.0 * res.t)) if disturbed else None   # int 2 sin^2
    rhs = appendix_bounds(c, res.t, float(j[0]), float(norm[0] ** 2), noise)
    rhs['norm_A26'] = np.sqrt(rhs['norm_A26'])                           # the norm, not its square
    integral = np.concatenate([np.zeros((1, e.shape[1])), np.cumsum(
        0.5 * (e[1:] ** 2 + e[:-1] ** 2) * np.diff(res.t)[:, None], axis=0)]).max(axis=1)
    measured = {'pointwise': np.abs(e).max(axis=1), 'integral': integral, 'norm': norm, 'J': j}
    return {panel: (measured[panel], {b: rhs[b] for b in names})
            for panel, names, _ in BOUND_PANELS}


def _figure_bounds(plt, save, scenarios, doc):
    """Write the bounds figure: each of the five bounds of Theorem 1's proof against its run."""
    from flma_ros.theory.theorem1 import BoundConstants as _BC
    from flma_ros.tools.reproduce.claims import BOUND_LABELS
    fig, axes = plt.subplots(2, 4, figsize=(18, 7.5))
    for row, name in zip(axes, ('fig2', 'fig2_disturbed')):
        res = scenarios[name][0]['continuous']
        c = _BC(**doc['bounds'][name]['continuous']['constants'])
        panels = _bound_panels(res, c, doc['alpha'], SCENARIOS[name][2])
        for ax, (panel, _, ylabel) in zip(row, BOUND_PANELS):
            measured, bounds = panels[panel]
            ax.semilogy(res.t, np.maximum(measured, 1e-18), 'k', label='measured')
            for (bound, curve), ls in zip(bounds.items(), ('--', ':')):
                ax.semilogy(res.t, curve, color='tab:red', ls=ls, label=BOUND_LABELS[bound])
            ax.set_xlabel('t [s]')
            ax.set_ylabel(ylabel, fontsize=8)
            ax.set_ylim(1e-18, 1e3)
            ax.grid(alpha=0.3, which='both')
            ax.legend(fontsize=7, loc='lower left')
        row[0].set_title(f'{SCENARIO_LABELS[name]}, continuous; constants: {c.source}',
                         fontsize=9, loc='left')
    fig.suptitle("The five bounds of Theorem 1's proof as functions of time (eps = 0.01)",
                 fontsize=10)
    fig.tight_layout()
    save(fig, 'bounds.png')


def _figure_example2(plt, save, ex2, ex2_family):
    """Write Fig. 15: Example 2's output and the tracking error of its eps family."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    axes[0].plot(ex2.t, ex2.x[:, 0], label=r'$y = x_1$, eq. (266)')
    axes[0].plot(ex2.t, ex2.reference, 'k--', label=r'$y_{track} = \sin t$')
    axes[0].set_xlabel('t [s]')
    axes[0].set_ylabel('[rad]')
    axes[0].set_title('Fig. 15 reproduced: Example 2, w = 0.1 sin t, x(0) = 0', fontsize=9)
    axes[0].legend(fontsize=8)
    axes[0].grid(alpha=0.3)
    for eps, run in (ex2_family or {}).items():
        later = run.t > 0.0            # x(0) = 0 = sin 0: the error is 0 at t = 0 only
        axes[1].semilogy(run.t[later], np.abs(run.tracking_error[later]),
                         label=f'eps = {eps:g}' + (' (eq. 266)' if eps == 1.0 else ''))
    axes[1].set_xlabel('t [s]')
    axes[1].set_ylabel(r'$|x_1 - \sin t|$')
    axes[1].set_title("tracking error of eq. (248)'s family, k1 = 52/eps^2, k2 = 52/eps",
                      fontsize=9)
    axes[1].grid(alpha=0.3, which='both')
    if ex2_family:
        axes[1].legend(fontsize=8)
    fig.tight_layout()
    save(fig, 'fig15_example2.png')


def _mujoco_lines(scenarios: dict, mujoco: dict):
    """Return the line style of each plant and the runs, {plant: {scenario: result}}."""
    styles = {'model': ('model plant (1 kHz)', 'k', '-', 4.0, 0.3),
              'plain': (MUJOCO_PLANTS['plain'][0] + ' (coincides)', 'tab:gray', '--', 1.2, 1),
              'limit': (MUJOCO_PLANTS['limit'][0], 'tab:blue', '-', 1.0, 1),
              'effects': (MUJOCO_PLANTS['effects'][0], 'tab:orange', '-', 2.5, 0.6),
              'effects_limit': (MUJOCO_PLANTS['effects_limit'][0], 'tab:red', ':', 1.6, 1)}
    runs = {plant: {name: res for name, (res, _) in entry.items()}
            for plant, entry in mujoco.items()}
    runs['model'] = {name: entry[0]['sampled'] for name, entry in scenarios.items()
                     if name in MUJOCO_SCENARIOS}
    return styles, runs


def _figure_mujoco_flma(plt, save, styles, runs):
    """Write the MuJoCo FLMA figure: the output errors of every plant, scenario by scenario."""
    fig, axes = plt.subplots(2, 2, figsize=(13, 8), sharex=True)
    for ax, name in zip(axes.flat, MUJOCO_SCENARIOS):
        for plant in ('model', *MUJOCO_PLANTS):
            res = runs.get(plant, {}).get(name)
            if res is None:
                continue
            label, color, ls, lw, alpha = styles[plant]
            err = np.abs(res.output - res.reference_position).max(axis=1)
            ax.semilogy(res.t, np.maximum(err, 1e-17), color=color, ls=ls, lw=lw,
                        alpha=alpha, label=label)
        ax.set_ylim(1e-13, 10.0)
        ax.set_title(SCENARIO_LABELS[name], fontsize=9)
        ax.set_ylabel(r'$\max_i |\sigma_i - y_i|$ [rad + rad/s]', fontsize=8)
        ax.grid(alpha=0.3, which='both')
    for ax in axes[1]:
        ax.set_xlabel('t [s]')
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc='lower center', ncol=3, fontsize=8,
               bbox_to_anchor=(0.5, -0.04))
    fig.suptitle('The proposed controller (exact gain, 1 kHz) against MuJoCo: damping 0.5, '
                 'friction 0.5 N m, armature 0.05, torques capped at 100 N m', fontsize=10)
    fig.tight_layout()
    save(fig, 'mujoco_flma.png')


def _figure_mujoco_torque(plt, save, styles, runs, mujoco):
    """Write the MuJoCo torque figure: the applied torque under the cap, and theta - y."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, name in zip(axes[:2], ('fig2', 'fig3')):
        res = runs.get('effects_limit', {}).get(name)
        if res is None:
            continue
        window = res.t <= (0.1 if name == 'fig2' else 0.2)
        summary = mujoco['effects_limit'][name][1]
        for j in range(4):
            ax.step(res.t[window] * 1e3, res.tau[window, j], where='post',
                    color=JOINT_COLORS[j], label=fr'$\tau_{j + 1}$ applied (requested peak '
                    f"{summary['requested_torque_peak_per_joint'][j]:.4g})")
        ax.axhline(MUJOCO_EFFORT_LIMIT, color='k', ls='--', lw=0.8, label='limit')
        ax.axhline(-MUJOCO_EFFORT_LIMIT, color='k', ls='--', lw=0.8)
        ax.set_xlabel('t [ms]')
        ax.set_ylabel('[N m]')
        ax.set_title(f'{SCENARIO_LABELS[name]}: applied torque, effects + limit', fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc='center right')
    ax = axes[2]
    for plant in ('model', 'effects', 'effects_limit'):
        for name, ls in (('fig2', '-'), ('fig3', '--')):
            res = runs.get(plant, {}).get(name)
            if res is None:
                continue
            label, color, _, lw, alpha = styles[plant]
            eta = np.abs(res.q - res.reference_position).max(axis=1)
            ax.semilogy(res.t, np.maximum(eta, 1e-17), color=color, ls=ls,
                        lw=min(lw, 2.0), alpha=alpha,
                        label=f'{label}, eps = {SCENARIOS[name][1]:g}')
    ax.set_xlabel('t [s]')
    ax.set_ylabel(r'$\max_i |\theta_i - y_i|$ [rad]')
    ax.set_title('no disturbance: friction holds theta off y (eps = 1 most)', fontsize=9)
    ax.grid(alpha=0.3, which='both')
    ax.legend(fontsize=6)
    fig.tight_layout()
    save(fig, 'mujoco_flma_torque.png')


def _figure_arm7(plt, save, arm7):
    """Write the arm7 figure: each joint's reference and angle, and abs(theta - y) on MuJoCo."""
    names = ARM7_JOINTS
    fig, axes = plt.subplots(2, 4, figsize=(16, 7.5))
    lines = (('mujoco', '0.01', 'MuJoCo, eps = 0.01', 'tab:red', '-', 1.4),
             ('mujoco', '1', 'MuJoCo, eps = 1', 'tab:blue', '-', 1.0),
             ('model', '0.01', 'model engine, eps = 0.01', 'tab:gray', '--', 1.0))
    for j, ax in enumerate(axes.flat[:len(names)]):
        shown = False
        for plant, eps, label, color, ls, lw in lines:
            if eps not in arm7.get(plant, {}):
                continue
            res = arm7[plant][eps][0]
            if not shown:
                ax.plot(res.t, res.reference_position[:, j], 'k', lw=3.5, alpha=0.25,
                        label='reference y')
                shown = True
            ax.plot(res.t, res.q[:, j], color=color, ls=ls, lw=lw, label=label)
        ax.set_title(names[j], fontsize=9)
        ax.set_xlabel('t [s]')
        ax.set_ylabel('[m]' if j == 1 else '[rad]')
        ax.grid(alpha=0.3)
    ax = axes.flat[len(names)]
    if '0.01' in arm7.get('mujoco', {}):
        res = arm7['mujoco']['0.01'][0]
        for j in range(len(names)):
            ax.semilogy(res.t, np.maximum(np.abs(res.q[:, j] - res.reference_position[:, j]),
                                          1e-12), lw=0.9, label=names[j])
        ax.set_ylim(1e-7, 1.0)
        ax.set_title('MuJoCo, eps = 0.01: abs(theta - y)', fontsize=9)
        ax.set_xlabel('t [s]')
        ax.grid(alpha=0.3, which='both')
        ax.legend(fontsize=6, ncol=2)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc='lower center', ncol=4, fontsize=8,
               bbox_to_anchor=(0.5, -0.03))
    fig.suptitle("arm7 (7 joints, fingers locked) on MuJoCo with the URDF's damping and "
                 "friction: the proposed law on Pinocchio's model, target position, exact "
                 'gain at 1 kHz', fontsize=10)
    fig.tight_layout()
    save(fig, 'mujoco_arm7.png')


def write_figures(out: Path, scenarios: dict, ex2, radius_name='fig2_disturbed', doc=None,
                  uncertainty=None, ex2_family=None, mujoco=None, arm7=None):
    """Write the PNG figures of the scenarios given; return their file names."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    files = []

    def save(fig, name, **kwargs):
        fig.savefig(out / name, dpi=110, bbox_inches='tight', **kwargs)
        plt.close(fig)
        files.append(name)

    def have(*names):
        return all(n in scenarios for n in names)

    for fig_name, names, early in (('fig2_outputs_eps0.01.png', ('fig2', 'fig2_disturbed'), 0.02),
                                   ('fig3_outputs_eps1.png', ('fig3', 'fig3_disturbed'), 0.5)):
        if not have(*names):
            continue
        _figure_outputs(plt, save, scenarios, fig_name, names, early)
    if have('fig2', radius_name) and doc is not None:
        _figure_attractor(plt, save, scenarios, doc, radius_name)
        _figure_attractor_norm(plt, save, scenarios, doc, radius_name)
    if have('fig2'):
        _figures_error_outputs(plt, save, scenarios)
    if have('fig2', 'sliding_mode') and doc is not None:
        _figure_chattering(plt, save, scenarios, doc)
    if uncertainty is not None and have('fig2'):
        _figure_uncertainty(plt, save, scenarios, uncertainty)
    if have('fig2', 'fig2_disturbed') and doc is not None:
        _figure_bounds(plt, save, scenarios, doc)
    _figure_example2(plt, save, ex2, ex2_family)
    if mujoco:
        styles, runs = _mujoco_lines(scenarios, mujoco)
        _figure_mujoco_flma(plt, save, styles, runs)
        _figure_mujoco_torque(plt, save, styles, runs, mujoco)
    if arm7:
        _figure_arm7(plt, save, arm7)
    return files
