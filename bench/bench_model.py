"""
Benchmark the FLMA model against Pinocchio on the package's URDF.

Measures, side by side in one run, one model evaluation (D, C q', g) and
forward dynamics, for one state and for a batch of 10,000 states (Pinocchio
looped over the batch). Prints a Markdown table and the ratios.

Usage: python bench/bench_model.py [--batch N] [--repeat R]
"""

import sys
import timeit

from flma_ros.arm.flma import ArmModel
from flma_ros.params.files import share_directory
from flma_ros.tools.cli import ArgumentParser
import numpy as np


def _best(fn, number, repeat):
    """Return the best time per call in seconds."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--batch', type=int, default=10_000)
    parser.add_argument('--repeat', type=int, default=5)
    args = parser.parse_args(argv)
    try:
        import pinocchio as pin
    except ImportError:
        print('bench_model: pinocchio is not installed (pip install pin)', file=sys.stderr)
        return 2

    model = ArmModel.paper()
    pm = pin.buildModelFromUrdf(str(share_directory() / 'urdf' / 'flma.urdf'))
    pm.gravity.linear[:] = [0.0, 0.0, -model.params.gravity]
    data = pm.createData()
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (args.batch, 4))
    qd = rng.uniform(-5.0, 5.0, (args.batch, 4))
    tau = rng.uniform(-50.0, 50.0, (args.batch, 4))
    q1, qd1, tau1 = q[0], qd[0], tau[0]

    def ours_terms():
        model.dynamics_terms(q1, qd1)

    def ours_separate():
        model.inertia(q1), model.bias(q1, qd1), model.gravity(q1)

    def pin_terms():
        pin.crba(pm, data, q1), pin.nonLinearEffects(pm, data, q1, qd1)
        pin.computeGeneralizedGravity(pm, data, q1)

    def ours_batch_terms():
        model.dynamics_terms(q, qd)

    def pin_batch_terms():
        for n in range(args.batch):
            pin.crba(pm, data, q[n]), pin.nonLinearEffects(pm, data, q[n], qd[n])
            pin.computeGeneralizedGravity(pm, data, q[n])

    def pin_batch_fd():
        for n in range(args.batch):
            pin.aba(pm, data, q[n], qd[n], tau[n])

    single_n = 2000
    rows = [
        ("D, C q', g: one state (dynamics_terms)", _best(ours_terms, single_n, args.repeat),
         _best(pin_terms, single_n, args.repeat), 1),
        ("D, C q' + g, g: one state (inertia, bias, gravity)",
         _best(ours_separate, single_n, args.repeat), _best(pin_terms, single_n, args.repeat), 1),
        ('forward dynamics: one state',
         _best(lambda: model.forward_dynamics(q1, qd1, tau1), single_n, args.repeat),
         _best(lambda: pin.aba(pm, data, q1, qd1, tau1), single_n, args.repeat), 1),
        (f"D, C q', g: batch of {args.batch}", _best(ours_batch_terms, 3, args.repeat),
         _best(pin_batch_terms, 1, args.repeat), args.batch),
        (f'forward dynamics: batch of {args.batch}',
         _best(lambda: model.forward_dynamics(q, qd, tau), 3, args.repeat),
         _best(pin_batch_fd, 1, args.repeat), args.batch),
    ]
    print('| evaluation | flma_ros | Pinocchio | flma_ros / Pinocchio time |')
    print('| --- | --- | --- | --- |')
    for name, ours, theirs, n in rows:
        unit = 'per state' if n > 1 else 'per call'
        print(f'| {name} | {ours / n * 1e6:.3f} µs {unit} | {theirs / n * 1e6:.3f} µs {unit} '
              f'| {ours / theirs:.2f} |')
    print()
    print('Targets: one state within 3x of Pinocchio (ratio <= 3); batch throughput at '
          "least 10x Pinocchio's (ratio <= 0.1).")
    return 0


if __name__ == '__main__':
    sys.exit(main())
