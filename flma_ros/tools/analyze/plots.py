"""
The figures of ``analyze --plots``: one set per run, and an overlay when there are several.

Per run: the tracked output against its reference (one panel per joint), the
tracking error (log scale, every joint its own style), the torques when the
bag has them (one panel per joint, symmetric log scale), and the error
trajectory with the attractor (``_trajectory_figure``); with several runs, one comparison of the
tracking errors per common joint. matplotlib is imported only here, when
figures are written, with the Agg backend.
"""

from pathlib import Path
from typing import List

from flma_ros.tools.analyze.compute import Analysis, OUTPUT_NAMES
from flma_ros.tools.analyze.report import file_stems
import numpy as np


def _styles(n: int, samples: int) -> List[dict]:
    """Return line styles that keep every one of n coinciding curves visible."""
    dashes = ['-', '--', '-.', ':']
    markers = ['o', 's', '^', 'v', 'D', 'x', '+', '*']
    step = max(1, samples // 12)
    return [{'lw': 1.0 + 1.5 * (n - 1 - j) / max(n - 1, 1), 'ls': dashes[j % len(dashes)],
             'marker': markers[j % len(markers)], 'ms': 5, 'mfc': 'none',
             'markevery': (j * step // max(n, 1), step)} for j in range(n)]


def write_plots(results: List[Analysis], folder: Path) -> List[Path]:
    """Write the figures: outputs, errors, torques, error trajectory, and an overlay of runs."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    folder.mkdir(parents=True, exist_ok=True)
    files = []

    def save(fig, name):
        fig.tight_layout()
        path = folder / name
        fig.savefig(path, dpi=100)
        plt.close(fig)
        files.append(path)

    for stem, r in zip(file_stems(results), results):
        s = r.series
        names = [j.name for j in r.joints]
        styles = _styles(len(names), s.t.size)
        sigma = r.output == 'sigma'
        save(_outputs_figure(plt, r), f'{stem}_outputs.png')
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for j, name in enumerate(names):
            magnitude = np.abs(s.error[:, j])
            ax.semilogy(s.t, np.where(magnitude > 0, magnitude, np.nan), label=name, **styles[j])
        ax.set_title(f'tracking error |{"sigma" if sigma else "theta"} - y| (log scale): '
                     f'{r.label}', fontsize=9)
        ax.set_xlabel('t [s] (from the first state)')
        ax.set_ylabel(f'|sigma - y| [{SIGMA_UNIT}]' if sigma else '|theta - y| [rad]')
        ax.legend(fontsize=7)
        save(fig, f'{stem}_errors.png')
        if r.torque_source is not None and s.torque_values.size:
            save(_torques_figure(plt, r), f'{stem}_torques.png')
        save(_trajectory_figure(plt, r), f'{stem}_trajectory.png')
    if len(results) > 1:
        common = [j.name for j in results[0].joints
                  if all(j.name in [k.name for k in r.joints] for r in results)]
        for name in common:
            fig, ax = plt.subplots(figsize=(8, 4.5))
            styles = _styles(len(results), results[0].series.t.size)
            for n, r in enumerate(results):
                j = [k.name for k in r.joints].index(name)
                magnitude = np.abs(r.series.error[:, j])
                ax.semilogy(r.series.t, np.where(magnitude > 0, magnitude, np.nan),
                            label=f'{r.label}: {r.output}', **styles[n])
            ax.set_title(f'comparison: tracking error of {name} (log scale)', fontsize=9)
            ax.set_xlabel('t [s] (from the first state)')
            ax.set_ylabel('|output - y| [rad]')
            ax.legend(fontsize=7)
            save(fig, f'compare_{name}.png')
    return files


#: the unit of sigma = theta + theta_dot as it is: a sum of an angle and a rate (eq. 113)
SIGMA_UNIT = 'rad + rad/s'


def _panels(plt, n: int, title: str):
    """Return a figure with one panel per joint, one above the other, sharing t."""
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.2 + 1.8 * n), sharex=True, squeeze=False)
    fig.suptitle(title, fontsize=9)
    return fig, axes[:, 0]


def _outputs_figure(plt, r: Analysis):
    """Return the tracked output and its reference, one panel per joint."""
    s = r.series
    sigma = r.output == 'sigma'
    output = s.q + s.qd if sigma else s.q
    fig, axes = _panels(plt, len(r.joints), f'tracked output {OUTPUT_NAMES[r.output]} and '
                                            f'reference: {r.label}')
    for j, (ax, joint) in enumerate(zip(axes, r.joints)):
        ax.plot(s.t, output[:, j], label=f'{r.output} {joint.name}', lw=1.2)
        ax.plot(s.t, s.y[:, j], color='k', lw=0.8, ls=(0, (1, 2)),
                label=f'reference y {joint.name}')
        ax.set_ylabel(f'{joint.name}\n' + (f'sigma [{SIGMA_UNIT}]' if sigma else 'theta [rad]'),
                      fontsize=8)
        ax.legend(fontsize=7, loc='upper right')
    for ax in axes:
        ax.set_xlabel('t [s] (from the first state)', fontsize=7)
    return fig


def _torques_figure(plt, r: Analysis):
    """
    Return the torques, one panel per joint, on a symmetric log scale.

    Linear within the largest |torque| after the first 10 % of the record (the
    steady level), logarithmic beyond: a -6000 N m spike of the first
    millisecond and a 1 N m steady torque are both readable.
    """
    s = r.series
    fig, axes = _panels(plt, len(r.joints), f'torques ({r.torque_source}, symmetric log scale: '
                                            f'linear near 0): {r.label}')
    late = s.torque_t >= s.torque_t[0] + 0.1 * (s.torque_t[-1] - s.torque_t[0])
    for j, (ax, joint) in enumerate(zip(axes, r.joints)):
        values = s.torque_values[:, j]
        steady = np.abs(values[late & np.isfinite(values)])
        linear = float(steady.max()) if steady.size and steady.max() > 0 else 1.0
        ax.plot(s.torque_t, values, lw=1.0, label=joint.name)
        ax.set_yscale('symlog', linthresh=linear, linscale=2.0)
        ax.axhspan(-linear, linear, color='0.93', lw=0)
        ax.set_ylabel(f'{joint.name}\ntorque [N m]', fontsize=8)
        ax.set_title(f'{joint.name}: linear within +-{linear:.3g} N m', fontsize=8)
    for ax in axes:
        ax.set_xlabel('t [s] (from the first state)', fontsize=7)
    return fig


def _trajectory_figure(plt, r: Analysis):
    """Return the figure of the norm and of the error trajectory in 3-D (or 2-D)."""
    s, a = r.series, r.attractor
    ball = a.radius is not None and a.radius > 0
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1)
    norm_name = '||[e; eta]||' if r.output == 'sigma' else '||theta - y||'
    ax.semilogy(s.t, np.where(s.norm > 0, s.norm, np.nan), label=norm_name)
    if ball:
        ax.axhline(a.radius, color='k', ls='--', lw=0.8, label=f'radius {a.radius:.3g}')
    if a.membership_radius is not None and a.tolerance > (a.radius or 0.0):
        ax.axhline(a.tolerance, color='grey', ls=':', lw=0.8,
                   label=f'tolerance {a.tolerance:.3g} (counted as inside)')
    if a.entry_time is not None:
        ax.axvline(a.entry_time, color='g', ls=':', lw=0.8, label=f'entry {a.entry_time:.3f} s')
    ax.set_xlabel('t [s] (from the first state)')
    ax.set_ylabel(f'{norm_name} [{SIGMA_UNIT if r.output == "sigma" else "rad"}]')
    ax.legend(fontsize=7)
    n = s.eta.shape[1]
    if n >= 3:
        ax3 = fig.add_subplot(1, 2, 2, projection='3d')
        ax3.plot(s.eta[:, 0], s.eta[:, 1], s.eta[:, 2], lw=0.8)
        if ball:
            u, v = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
            ax3.plot_wireframe(a.radius * np.cos(u) * np.sin(v), a.radius * np.sin(u) * np.sin(v),
                               a.radius * np.cos(v), color='grey', lw=0.3)
        for setter, k in ((ax3.set_xlabel, 0), (ax3.set_ylabel, 1), (ax3.set_zlabel, 2)):
            setter(f'theta - y, {r.joints[k].name} [rad]', fontsize=7)
        shown = 'theta - y' + (f' (first 3 of {n} joints)' if n > 3 else '')
    else:
        ax2 = fig.add_subplot(1, 2, 2)
        if n == 2:
            ax2.plot(s.eta[:, 0], s.eta[:, 1], lw=0.8)
            ax2.set_xlabel(f'theta - y, {r.joints[0].name} [rad]')
            ax2.set_ylabel(f'theta - y, {r.joints[1].name} [rad]')
        else:
            ax2.plot(s.eta[:, 0], s.norm, lw=0.8)
            ax2.set_xlabel(f'theta - y, {r.joints[0].name} [rad]')
            ax2.set_ylabel(f'{norm_name} [{SIGMA_UNIT if r.output == "sigma" else "rad"}]')
        if ball and n == 2:
            angle = np.linspace(0, 2 * np.pi, 200)
            ax2.plot(a.radius * np.cos(angle), a.radius * np.sin(angle), 'k--', lw=0.8)
        ax2.set_aspect('equal', adjustable='datalim') if n == 2 else None
        shown = 'theta - y'
    title = f'error trajectory, {shown}'
    if ball:
        title += f', and the attractor of radius {a.radius:.3g}'
    fig.suptitle(f'{title}: {r.label}', fontsize=10)
    return fig
