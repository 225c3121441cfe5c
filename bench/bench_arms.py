"""
Benchmark URDF arms: Pinocchio dynamics against the closed form, MuJoCo against the model engine.

Measures, side by side in one run: one step of the feedback-linearization
controller (eq. 163, exact sampled gain) with the FLMA's closed form and
with Pinocchio on urdf/flma.urdf; one plant period (RK4, 1 kHz) on the
``model`` engine and on ``mujoco``, for the FLMA and for arm7 (7 joints,
fingers locked). Prints a Markdown table with the ratios.

Usage: python bench/bench_arms.py [--repeat R] [--number N]
"""

import sys
import timeit

from flma_ros.cli import ArgumentParser
from flma_ros.config import share_directory
from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.engines import ModelEngine, MujocoEngine
from flma_ros.model import ArmModel
from flma_ros.pinocchio_model import PinocchioModel
from flma_ros.urdf import ArmDescription
import numpy as np

GRAVITY = 9.8
PERIOD = 1e-3


def _best(fn, number, repeat):
    """Return the best time per call in seconds."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def _torque(model):
    """Return one step of the paper's controller (eps 0.01, alpha 50, exact gain) on model."""
    controller = FeedbackLinearization(model, 0.01, 50.0, 'exact', period=PERIOD)
    sample = ConstantReference(0.5, n_joints=model.n_joints).sample(0.0)
    return lambda q, qd: controller.torque(0.0, q, qd, sample)


def _stepper(engine, q, qd, tau):
    """Return one plant period under a held torque; the state restarts every 100 periods."""
    state = {'k': 0}

    def step():
        if state['k'] % 100 == 0:
            engine.reset(q, qd)
        engine.step(state['k'] * PERIOD, tau, PERIOD)
        state['k'] += 1
    return step


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--number', type=int, default=2000)
    args = parser.parse_args(argv)
    flma = ArmModel.paper()
    flma_urdf = ArmDescription.load()
    pinocchio_flma = PinocchioModel(flma_urdf, GRAVITY)
    arm7 = ArmDescription.from_file(share_directory() / 'urdf' / 'arm7.urdf',
                                    [f'joint{i}' for i in range(1, 8)])
    pinocchio_arm7 = PinocchioModel(arm7, GRAVITY, [0.02, 0.02])
    rng = np.random.default_rng(0)
    q4, qd4 = rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 4)
    q7, qd7 = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7)
    q7[1] = 0.2
    tau4, tau7 = flma.gravity(q4), pinocchio_arm7.gravity(q7)

    def mujoco(description, locked=None):
        return MujocoEngine(description, gravity=GRAVITY, period=PERIOD, substeps=1,
                            integrator='RK4', joint_limits=False, damping=0.0, friction=0.0,
                            locked_positions=locked)

    closed_torque, pin_torque = _torque(flma), _torque(pinocchio_flma)
    arm7_torque = _torque(pinocchio_arm7)
    n, r = args.number, args.repeat
    rows = [
        ('FLMA controller step (feedback linearization)', 'closed form', 'Pinocchio (flma.urdf)',
         _best(lambda: closed_torque(q4, qd4), n, r),
         _best(lambda: pin_torque(q4, qd4), n, r)),
        ('FLMA plant period (RK4, 1 substep)', 'model engine (closed form)', 'mujoco',
         _best(_stepper(ModelEngine(flma, 1), q4, qd4, tau4), n, r),
         _best(_stepper(mujoco(flma_urdf), q4, qd4, tau4), n, r)),
        ('FLMA plant period (RK4, 1 substep)', 'model engine (Pinocchio)', 'mujoco',
         _best(_stepper(ModelEngine(pinocchio_flma, 1), q4, qd4, tau4), n, r),
         _best(_stepper(mujoco(flma_urdf), q4, qd4, tau4), n, r)),
        ('arm7 plant period (RK4, 1 substep)', 'model engine (Pinocchio, locks frozen)', 'mujoco',
         _best(_stepper(ModelEngine(pinocchio_arm7.frozen(), 1), q7, qd7, tau7), n, r),
         _best(_stepper(mujoco(arm7, [0.02, 0.02]), q7, qd7, tau7), n, r)),
    ]
    arm7_cost = _best(lambda: arm7_torque(q7, qd7), n, r)
    print('| evaluation | A | B | A | B | B / A time |')
    print('| --- | --- | --- | --- | --- | --- |')
    for name, a_name, b_name, a, b in rows:
        print(f'| {name} | {a_name} | {b_name} | {a * 1e6:.1f} µs | {b * 1e6:.1f} µs '
              f'| {b / a:.2f} |')
    print(f'| arm7 controller step (feedback linearization) | Pinocchio (arm7.urdf) | | '
          f'{arm7_cost * 1e6:.1f} µs | | |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
