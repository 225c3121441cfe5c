"""
Benchmark the closed-loop simulation and the controllers.

Prints, measured in one run: the Fig. 2 scenario (10 s at 1 kHz, one run),
1000 Monte Carlo runs of 10 s as one batch, their real-time factors, and
the cost of one controller step for each method.

Usage: python bench/bench_simulation.py [--runs N]
"""

import sys
import time
import timeit

from flma_ros.arm.flma import ArmModel
from flma_ros.control import make_controller, make_reference
from flma_ros.params import ControllerSettings
from flma_ros.sim.simulate import initial_state, simulate
from flma_ros.tools.cli import ArgumentParser
import numpy as np


def main(argv=None) -> int:
    """Run the benchmark and print the tables."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--runs', type=int, default=1000, help='Monte Carlo runs (default 1000)')
    args = parser.parse_args(argv)
    model = ArmModel.paper()
    settings = ControllerSettings.default()            # the paper's, from config/flma.yaml
    reference = make_reference(settings.reference, n_joints=4)
    controller = make_controller(settings, model, 1e-3)
    q0, qd0 = initial_state(n_joints=model.n_joints)

    started = time.perf_counter()
    simulate(controller, reference, q0, qd0, 10.0, 1e-3)
    fig2 = time.perf_counter() - started

    rng = np.random.default_rng(0)
    q_batch = rng.uniform(-np.pi, np.pi, (args.runs, 4))
    qd_batch = rng.uniform(-5.0, 5.0, (args.runs, 4))
    started = time.perf_counter()
    simulate(controller, reference, q_batch, qd_batch, 10.0, 1e-3, record_every=10000)
    monte_carlo = time.perf_counter() - started

    print('| run | wall time | real-time factor | target |')
    print('| --- | --- | --- | --- |')
    print(f'| Fig. 2 scenario, 10 s at 1 kHz | {fig2:.2f} s | {10.0 / fig2:.1f}x | < 1 s |')
    print(f'| {args.runs} Monte Carlo runs of 10 s (one batch) | {monte_carlo:.1f} s | '
          f'{10.0 * args.runs / monte_carlo:.0f}x | < 60 s |')
    print()
    ref = reference.sample(0.0)
    print('| controller | one 4-joint step |')
    print('| --- | --- |')
    for c in [make_controller(settings.replace(method=m), model, 1e-3) for m in
              ('feedback_linearization', 'fuzzy', 'lqr', 'pd')]:
        per_call = min(timeit.repeat(lambda: c.torque(0.0, q0, qd0, ref), number=2000,
                                     repeat=5)) / 2000
        print(f'| {c.method} | {per_call * 1e6:.1f} µs |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
