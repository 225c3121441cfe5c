"""
The delay each mode of the loop tolerates: computed, and measured offline by a sweep.

For eps in 0.01, 0.1, 1 (the exact sigma gain at 1 kHz, alpha = 50, the Fig. 2
scenario), every command reaching the plant d periods after its state
(``flma_ros.loop.delayed.run_delayed_loop``: the plant's own schedule and
refusal, the controller's own predictor), 2 s of simulated time:

- ``hold, no refusal``: the plant applies the newest command however old (the
  plant before issue 21): the classic delayed loop;
- ``hold, refusal``: the same, the plant braking for any period whose command
  is beyond the controller's delay limit (``max_delay_periods``);
- ``prediction h = d``: the controller predicts over exactly the delay;
- ``prediction auto``: the controller's ``Horizon('auto')``, from the lag the
  plant reports every 0.2 s (p99 of the last second) and the torques applied;
- ``auto, model 20 % off``: the same with the plant's masses and inertias 1.2
  times the controller's (the prediction is only as good as the model).

Each cell: the largest |sigma - y| over the last 0.5 s, 'diverged at t', or the
share of periods braked. Not a timing benchmark (offline, deterministic).
Usage: python bench/bench_delay.py [--duration S] [--delays 0,1,2,...] [--json FILE]
"""

import json
import math
from pathlib import Path
import sys

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from flma_ros.arm.flma import ArmModel  # noqa: E402
from flma_ros.control import ConstantReference, FeedbackLinearization  # noqa: E402
from flma_ros.control.prediction import Horizon  # noqa: E402
from flma_ros.control.sampling import sigma_loop_delay_limit  # noqa: E402
from flma_ros.loop.delayed import run_delayed_loop  # noqa: E402
from flma_ros.sim.simulate import initial_state  # noqa: E402
from flma_ros.tools.cli import ArgumentParser  # noqa: E402
import numpy as np  # noqa: E402

PERIOD = 1e-3
EPS = (0.01, 0.1, 1.0)
MODES = ('hold, no refusal', 'hold, refusal', 'prediction h = d', 'prediction auto',
         'auto, model 20 % off')


def run(eps: float, delay: int, mode: str, duration: float) -> dict:
    """Run one cell; return its outcome as plain data."""
    model = ArmModel.paper()
    controller = FeedbackLinearization(model, eps, 50.0, 'exact', period=PERIOD)
    limit = controller.delay_limit(PERIOD)
    q0, qd0 = initial_state(n_joints=model.n_joints)
    auto = Horizon('auto', 1000)
    options = {'hold, no refusal': {'horizon': 0, 'limit': None},
               'hold, refusal': {'horizon': 0, 'limit': limit},
               'prediction h = d': {'horizon': delay, 'limit': limit},
               'prediction auto': {'horizon': auto, 'limit': limit},
               'auto, model 20 % off': {'horizon': auto, 'limit': limit,
                                        'plant': model.scaled(0.2)}}[mode]
    result = run_delayed_loop(controller, ConstantReference(math.pi / 6, n_joints=4), q0, qd0,
                              duration, PERIOD, lags=delay, **options)
    run_, counts = result.result, result.counts
    error = np.abs(run_.output - run_.reference_position)
    tail = run_.t >= duration - 0.5
    return {'diverged': bool(run_.diverged), 't_end': float(run_.t[-1]),
            'error_tail': None if run_.diverged else float(error[tail].max()),
            'braked': counts.braked / max(counts.periods, 1),
            'residual_max': max(counts.residual_delays, default=None),
            'horizon_end': int(result.horizons[-1]) if len(result.horizons) else None}


def cell(outcome: dict) -> str:
    """Return one table cell."""
    if outcome['diverged']:
        return f"diverged at {outcome['t_end']:.3f} s"
    text = f"{outcome['error_tail']:.1e}"
    if outcome['braked'] > 0.0005:
        text += f", {100 * outcome['braked']:.0f} % braked"
    return text


def main(argv=None) -> int:
    """Sweep the delays, print the tables (markdown)."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--duration', type=float, default=2.0, help='simulated seconds (2)')
    parser.add_argument('--delays', default='0,1,2,3,5,10,20,31,32,50,100,300',
                        help='transport delays [periods], comma-separated')
    parser.add_argument('--json', metavar='FILE', help='also write every outcome to FILE')
    args = parser.parse_args(argv)
    delays = [int(d) for d in args.delays.split(',')]
    results = {}
    print('The delay limit of the law (max_delay_periods, K T < 2 sin(pi / (2 (2d + 1)))): '
          + ', '.join(f'eps {eps:g}: {sigma_loop_delay_limit(50.0, eps, PERIOD, "exact")}'
                      for eps in EPS))
    for eps in EPS:
        results[eps] = {mode: {d: run(eps, d, mode, args.duration) for d in delays}
                        for mode in MODES}
        print(f'\neps = {eps:g}, max |sigma - y| over the last 0.5 s of {args.duration:g} s:\n')
        print('| delay [periods] | ' + ' | '.join(MODES) + ' |')
        print('| --- |' + ' --- |' * len(MODES))
        for d in delays:
            print(f'| {d} | ' + ' | '.join(cell(results[eps][mode][d]) for mode in MODES)
                  + ' |', flush=True)
    if args.json:
        plain = {f'{eps:g}': {mode: {str(d): v for d, v in by_delay.items()}
                              for mode, by_delay in by_mode.items()}
                 for eps, by_mode in results.items()}
        Path(args.json).write_text(json.dumps(plain, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
