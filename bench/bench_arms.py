"""
Benchmark URDF arms: Pinocchio dynamics against the closed form, MuJoCo against the model engine.

Measures, side by side in one run: one step of the feedback-linearization
controller (eq. 163, exact sampled gain) with the FLMA's closed form and
with Pinocchio on urdf/flma.urdf; one plant period (RK4, 1 kHz) on the
``model`` engine and on ``mujoco``, for the FLMA and for arm7 (7 joints,
fingers locked). Prints a Markdown table with the ratios.

Then the lockstep steps/s of ``bringup`` (plant, controller and monitor
recording a bag, one process, localhost DDS on a private domain): the FLMA
on each engine and arm7 on each engine, the runs interleaved ``--bringup-repeat``
times; a second table gives the median, the range and the plant's command
timeouts, then the conditions (date, machine, load).

Usage: python bench/bench_arms.py [--repeat R] [--number N] [--bringup-seconds S]
       [--bringup-repeat K] [--no-bringup]
"""

import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import timeit

from flma_ros.arm.flma import ArmModel
from flma_ros.arm.urdf import ArmDescription
from flma_ros.arm.urdf_model import PinocchioModel
from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.params.files import share_directory
from flma_ros.sim import ModelEngine, MujocoEngine
from flma_ros.tools.cli import ArgumentParser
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


#: bringup runs: label -> extra ROS parameters (the arm7 ones as the README gives them)
ARM7_PARAMETERS = ('urdf_path:={share}/urdf/arm7.urdf',
                   'joint_names:=[joint1,joint2,joint3,joint4,joint5,joint6,joint7]')
BRINGUP_RUNS = {
    ('FLMA', 'model'): (),
    ('FLMA', 'mujoco'): ('engine:=mujoco',),
    ('arm7', 'model'): ARM7_PARAMETERS,
    ('arm7', 'mujoco'): ('engine:=mujoco',) + ARM7_PARAMETERS,
}


def _bringup_env(domain_id: int) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def bringup_lockstep(parameters, seconds: float, bag: str, env: dict) -> dict:
    """Run ``bringup`` in lockstep for ``seconds`` of simulation; return the plant's statistics."""
    share = share_directory()
    args = [sys.executable, '-m', 'flma_ros', 'bringup', '--ros-args', '-p', 'mode:=lockstep',
            '-p', f'duration:={seconds}', '-p', f'bag_path:={bag}']
    for parameter in parameters:
        args += ['-p', parameter.format(share=share)]
    done = subprocess.run(args, env=env, capture_output=True, text=True,
                          timeout=seconds * 20 + 120)
    if done.returncode != 0:
        raise RuntimeError(f'bringup {" ".join(parameters)} failed ({done.returncode}): '
                           f'{done.stderr.strip()[-2000:]}')
    summary = json.loads(done.stdout[done.stdout.index('{'):])
    if not summary['plant']['finished']:
        raise RuntimeError(f'bringup {" ".join(parameters)} did not finish: {summary["plant"]}')
    return summary['plant']


def _conditions() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo') as f:
            names = [line.split(':', 1)[1].strip() for line in f if line.startswith('model name')]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    import mujoco
    import pinocchio
    return {'date': datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC'),
            'cpu': cpu, 'cores': os.cpu_count(), 'load': os.getloadavg(),
            'python': platform.python_version(), 'mujoco': mujoco.__version__,
            'pinocchio': pinocchio.__version__,
            'rmw': os.environ.get('RMW_IMPLEMENTATION', 'the default (rmw_fastrtps_cpp)')}


def bringup_table(seconds: float, repeat: int, domain_id: int) -> list:
    """Run every bringup configuration ``repeat`` times, interleaved; return the table lines."""
    env = _bringup_env(domain_id)
    before = _conditions()
    results = {key: [] for key in BRINGUP_RUNS}
    loads = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeat):
            loads.append(os.getloadavg()[0])
            for key, parameters in BRINGUP_RUNS.items():
                bag = os.path.join(tmp, f'{key[0]}_{key[1]}_{r}')
                results[key].append(bringup_lockstep(parameters, seconds, bag, env))
    after = os.getloadavg()
    lines = ['| bringup, lockstep, monitor recording | engine | steps/s (median) | each run, '
             'in order | command timeouts (0.1 s each) | target |',
             '| --- | --- | --- | --- | --- | --- |']
    for (arm, engine), runs in results.items():
        rates = [run['steps_per_s'] for run in runs]
        timeouts = [run['command_timeouts'] for run in runs]
        lines.append(f'| {arm}{" (7 joints, fingers locked)" if arm == "arm7" else ""} | '
                     f'{engine} | {statistics.median(rates):.0f} | '
                     f'{", ".join(f"{x:.0f}" for x in rates)} | '
                     f'{", ".join(str(t) for t in timeouts)} | '
                     f'{">= 1500 steps/s" if arm == "FLMA" else ""} |')
    lines += ['', f"Conditions: {before['date']}, {before['cpu']}, {before['cores']} cores, load "
              f"average (1 min) {', '.join(f'{x:.2f}' for x in loads)} at the start of each "
              f'round, {after[0]:.2f} after; '
              f"Python {before['python']}, MuJoCo {before['mujoco']}, Pinocchio "
              f"{before['pinocchio']}, RMW {before['rmw']}; {repeat} interleaved runs of "
              f'{seconds:g} s of simulation each, ROS_DOMAIN_ID {domain_id}, localhost only.']
    return lines


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--number', type=int, default=2000)
    parser.add_argument('--bringup-seconds', type=float, default=10.0,
                        help='simulated seconds of each lockstep bringup run (default 10)')
    parser.add_argument('--bringup-repeat', type=int, default=3,
                        help='interleaved runs of each bringup configuration (default 3)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID of the bringup runs (default: 20 + pid % 80)')
    parser.add_argument('--no-bringup', action='store_true', help='skip the bringup runs')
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
    if not args.no_bringup:
        domain = args.domain_id if args.domain_id is not None else 20 + os.getpid() % 80
        print()
        print('\n'.join(bringup_table(args.bringup_seconds, args.bringup_repeat, domain)),
              flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
