"""
A study's report: ``OUT/report.md`` and its figures under ``OUT/figures``.

Two grid axes (or ``report: {x: KEY, y: KEY}``): a map, the heat map of the metric
(``report.metric``, default the study's first; per cell the ``report.statistic`` over
its runs, default max: the worst run) with the divergence boundary (where half of a
cell's runs diverged) and, where the theory gives one, the theoretical boundary: for
the FLMA over eps (or alpha) and the delay, the largest delay each sigma loop tolerates
under zero-order hold (``sigma_delay_limit``: ``control.sampling``'s criterion). One
axis: curves of the metric's quantiles (5 %, 50 %, 95 %, max) over it. Always: the
worst runs with their settings, each to re-run alone with ``sweep STUDY --rerun ID``.
"""

import math
from pathlib import Path

from flma_ros.tools.sweep.dataset import load
from flma_ros.tools.sweep.study import Study
import numpy as np

QUANTILES = (0.05, 0.5, 0.95)
STATISTICS = ('max', 'median', 'mean', 'min')
WORST = 10


def _metric(study: Study) -> str:
    named = study.report.get('metric')
    if named:
        return named
    for name in study.metrics:
        if name not in ('diverged', 'diverged_at'):
            return name
    return 'diverged'


def _log_scale(values) -> bool:
    values = np.asarray(values, dtype=float)
    return bool(values.size > 2 and (values > 0).all() and values.max() / values.min() > 20)


def sigma_delay_limit(alpha: float, eps: float, period: float, discretization: str,
                      most: int = 1000):
    """
    Return the largest delay (periods) the sampled sigma loop of eq. (161) tolerates, or None.

    The criterion of ``control.sampling``: e[k+1] = e[k] - K T e[k-d] is stable iff
    K T < ``max_stable_loop_gain(d)``, which falls with d; the same numbers as
    ``sigma_loop_delay_limit`` (an eigenvalue problem of size 1000 per call) in microseconds.
    """
    from flma_ros.control.sampling import max_stable_loop_gain, sigma_gain
    loop_gain = sigma_gain(alpha, eps, period, discretization) * period
    if not loop_gain < max_stable_loop_gain(0):
        return None
    d = 0
    while d < most and loop_gain < max_stable_loop_gain(d + 1):
        d += 1
    return d


def theoretical_delay_limit(study: Study, key: str, values):
    """Return, per value of eps or alpha, the largest stable delay (None where none applies)."""
    if study.possible('controller.method') != ['feedback_linearization'] \
            or len(study.possible('loop.rate')) != 1 \
            or key not in ('controller.eps', 'controller.alpha'):
        return None
    period = 1.0 / float(study.possible('loop.rate')[0])
    discretization = study.possible('controller.discretization')
    if len(discretization) != 1:
        return None
    alpha = study.possible('controller.alpha')
    eps = study.possible('controller.eps')
    out = []
    for v in values:
        a = float(v) if key == 'controller.alpha' else float(np.min(alpha[0]))
        e = float(v) if key == 'controller.eps' else float(eps[0])
        limit = sigma_delay_limit(a, e, period, discretization[0])
        out.append(math.nan if limit is None else limit)
    return np.array(out)


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _cells(table, x: str, y: str, metric: str, statistic: str):
    xs, ys = sorted(set(table[x]), key=str if not _numeric(table[x]) else None), \
        sorted(set(table[y]), key=str if not _numeric(table[y]) else None)
    value = np.full((len(ys), len(xs)), math.nan)
    diverged = np.zeros_like(value)
    xi = {v: i for i, v in enumerate(xs)}
    yi = {v: i for i, v in enumerate(ys)}
    rows = {}
    for vx, vy, m, d in zip(table[x], table[y], table[metric], table['diverged']):
        rows.setdefault((yi[vy], xi[vx]), []).append((m, d))
    for (r, c), entries in rows.items():
        m = np.array([e[0] for e in entries], dtype=float)
        d = np.array([e[1] for e in entries], dtype=float)
        finite = m[np.isfinite(m)]
        if finite.size:
            value[r, c] = getattr(np, statistic)(finite)
        diverged[r, c] = d.mean()
    return xs, ys, value, diverged


def _map(study: Study, table, x: str, y: str, metric: str, statistic: str, folder: Path):
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.colors import LogNorm
    import matplotlib.pyplot as plt
    xs, ys, value, diverged = _cells(table, x, y, metric, statistic)
    labels = [None if _numeric(v) else [str(c) for c in v] for v in (xs, ys)]
    xs, ys = (list(range(len(v))) if labels[i] else v for i, v in enumerate((xs, ys)))
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    positive = value[np.isfinite(value)]
    norm = LogNorm() if positive.size and (positive > 0).all() and \
        positive.max() / positive.min() > 100 else None
    edges = [_edges(xs), _edges(ys)]
    mesh = ax.pcolormesh(edges[0], edges[1], np.ma.masked_invalid(value), norm=norm,
                         cmap='viridis', shading='flat')
    fig.colorbar(mesh, ax=ax, label=f'{metric} ({statistic} per cell)')
    ax.pcolormesh(edges[0], edges[1], np.ma.masked_less(diverged, 0.5), cmap='Greys',
                  vmin=0, vmax=3, shading='flat', alpha=0.9)
    if 0 < diverged.min() < 0.5 or diverged.max() >= 0.5 > diverged.min():
        ax.contour(xs, ys, diverged, levels=[0.5], colors='red', linewidths=2)
        ax.plot([], [], color='red', label='divergence boundary (half the runs diverge)')
    for keys, flip in (((x, y), False), ((y, x), True)):
        if keys[1] == 'loop.delay':
            grid = ys if flip else xs
            limit = theoretical_delay_limit(study, keys[0], grid)
            if limit is not None:
                line = np.asarray(limit) + 0.5
                if flip:
                    ax.step(line, grid, where='mid', color='white', ls='--', lw=2)
                else:
                    ax.step(grid, line, where='mid', color='white', ls='--', lw=2)
                ax.plot([], [], color='white', ls='--',
                        label='theory: largest stable delay (sampled sigma loop)')
    for axis, keys, values in ((ax.set_xscale, x, xs), (ax.set_yscale, y, ys)):
        if _log_scale(values):
            axis('log')
    ax.set_xlim(edges[0][0], edges[0][-1])
    ax.set_ylim(edges[1][0], edges[1][-1])
    if labels[0]:
        ax.set_xticks(xs, labels[0])
    if labels[1]:
        ax.set_yticks(ys, labels[1])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(f'{study.name}: {metric}; grey: diverged')
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc='upper left', fontsize=8, facecolor='0.6')
    path = folder / 'map.png'
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _edges(values):
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    if _log_scale(v):
        logs = np.log(v)
        mid = np.exp(0.5 * (logs[1:] + logs[:-1]))
        return np.concatenate([[v[0] ** 2 / mid[0]], mid, [v[-1] ** 2 / mid[-1]]])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _curves(study: Study, table, x: str, metric: str, folder: Path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    values = np.asarray(table[x], dtype=float)
    m = np.asarray(table[metric], dtype=float)
    if x in study.random:
        bins = np.unique(np.quantile(values, np.linspace(0, 1, 21)))
        where = np.clip(np.searchsorted(bins, values, side='right') - 1, 0, len(bins) - 2)
        xs = 0.5 * (bins[1:] + bins[:-1])
    else:
        xs = np.array(sorted(set(values.tolist())))
        where = np.searchsorted(xs, values)
    fig, ax = plt.subplots(figsize=(7.0, 4.5))
    stats = {q: [] for q in QUANTILES + (1.0,)}
    for i in range(len(xs)):
        sample = m[(where == i) & np.isfinite(m)]
        for q in stats:
            stats[q].append(np.quantile(sample, q) if sample.size else math.nan)
    for q, ys in stats.items():
        ax.plot(xs, ys, marker='.', label='max' if q == 1.0 else f'{q:.0%} quantile')
    if _log_scale(xs):
        ax.set_xscale('log')
    finite = m[np.isfinite(m)]
    if finite.size and (finite > 0).all() and finite.max() / finite.min() > 100:
        ax.set_yscale('log')
    ax.set_xlabel(x)
    ax.set_ylabel(metric)
    ax.set_title(f'{study.name}: {metric} over {x}')
    ax.legend(fontsize=8)
    path = folder / 'curves.png'
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _fmt(value) -> str:
    if isinstance(value, (float, np.floating)):
        return 'nan' if math.isnan(value) else f'{value:.4g}'
    if isinstance(value, (bool, np.bool_)):
        return 'yes' if value else 'no'
    return str(value)


def _worst(table, metric: str, count: int = WORST) -> np.ndarray:
    """Return the worst runs: the earliest to diverge (half), then the largest metric."""
    diverged = np.asarray(table['diverged'], dtype=bool)
    m = np.asarray(table[metric], dtype=float) if metric in table else np.zeros(diverged.size)
    at = np.asarray(table['diverged_at'], dtype=float)
    early = np.nonzero(diverged)[0]
    early = early[np.argsort(at[early], kind='stable')]
    finite = np.nonzero(~diverged)[0]
    largest = finite[np.argsort(-np.nan_to_num(m[finite], nan=-np.inf), kind='stable')]
    first = early[:max(count - largest.size, count // 2)]
    return np.concatenate([first, largest[:count - first.size]])


def _settings_lines(study: Study) -> list:
    lines = [f'- duration {study.duration:g} s, seed {study.seed}, late window from '
             f'{study.late:g} s; converged: at the end max abs(sigma - y) < '
             f"{study.converged['output_error']:g} and max abs(theta - y) < "
             f"{study.converged['position_error']:g}"]
    for key, values in study.grid.items():
        shown = ', '.join(_fmt(v) for v in values[:12]) + (', ...' if len(values) > 12 else '')
        lines.append(f'- grid `{key}`: {shown} ({len(values)} values)')
    for key, (form, args) in study.random.items():
        lines.append(f'- random `{key}`: {form} {args} ({study.draws} draws per grid point)')
    for key, value in study.fixed.items():
        lines.append(f'- fixed `{key}` = {_fmt(value)}')
    s = study.states
    lines.append(f"- initial states: {s.count} drawn in theta in {list(s.position)}, theta' in "
                 f'{list(s.velocity)} (seed {s.seed})' if s.position else
                 '- initial state: x(0) of config/flma.yaml (eq. 160)')
    return lines


def write_report(out, study: Study) -> Path:
    """Write OUT/report.md and its figures from the results in ``out``; return its path."""
    out = Path(out)
    table = load(out).to_pydict()
    folder = out / 'figures'
    folder.mkdir(parents=True, exist_ok=True)
    metric = _metric(study)
    statistic = study.report.get('statistic', 'max')
    n = len(table['run_id'])
    diverged = np.asarray(table['diverged'], dtype=bool)
    converged = np.asarray(table['converged'], dtype=bool)
    lines = [f'# Study {study.name}', '', study.description, '',
             f'{n} of {study.n_runs} runs finished: {converged.mean():.1%} converged, '
             f'{diverged.mean():.1%} diverged.', '', '## Settings', '',
             *_settings_lines(study), '']
    axes = [study.report.get('x'), study.report.get('y')]
    grid = list(study.grid)
    if not axes[0]:
        axes = (grid + list(study.random))[:2]
    figures = []
    if len(axes) == 2 and axes[1] and metric in table:
        figures.append(_map(study, table, axes[0], axes[1], metric, statistic, folder))
        lines += ['## Map', '', f'{metric} per ({axes[0]}, {axes[1]}) cell ({statistic} over '
                  "the cell's runs); grey cells: half of their runs or more diverged; red: the "
                  'divergence boundary; dashed white: the theoretical boundary where the '
                  'theory gives one.', '', f'![map](figures/{figures[-1].name})', '']
    elif axes and axes[0] and metric in table:
        figures.append(_curves(study, table, axes[0], metric, folder))
        lines += ['## Curves', '', f'{metric} over {axes[0]}: quantiles over the runs of each '
                  'value.', '', f'![curves](figures/{figures[-1].name})', '']
    keys = [k for k in study.varying if k in table]
    columns = ['run_id'] + keys + (['initial_state'] if 'initial_state' in table else []) \
        + [metric, 'diverged', 'diverged_at']
    lines += ['## Worst runs', '', f'The earliest to diverge, then the largest {metric}; re-run '
              'any one alone: '
              f'`sweep {study.source} --rerun ID` writes its time series.', '',
              '| ' + ' | '.join(columns) + ' |', '|' + ' --- |' * len(columns)]
    for i in _worst(table, metric):
        lines.append('| ' + ' | '.join(_fmt(table[c][i]) for c in columns) + ' |')
    lines += ['', '## The dataset', '', f'`{out}/runs/*.parquet`, one row per run: '
              '`pyarrow.parquet.read_table`, `pandas.read_parquet`, `polars.read_parquet`, '
              "duckdb's `read_parquet` (docs/sweep.md).", '']
    path = out / 'report.md'
    path.write_text('\n'.join(lines))
    return path
