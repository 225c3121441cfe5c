"""
Benchmark public arm descriptions: what the URDF states, in the controller's model (issue 22).

The arms are URDFs of ``example-robot-data`` (PyPI; a benchmark dependency, not
a test one: ``pip install -r bench/requirements-bench.txt``, which installs
example-robot-data 6.0.0 and its URDFs under
``<site-packages>/cmeel.prefix/share/example-robot-data/robots``). Seven arms:
Panda (a gripper whose second finger is a <mimic> joint), UR5, Kinova Jaco 2,
SO-100, Unitree Z1, xArm 7, TALOS' left arm; the last three state
``<dynamics damping friction>``.

Per arm, feedback linearization (eps = 0.1, alpha = 50, exact gain at 1 kHz,
the arm's Pinocchio model, the effort limits of its URDF met by scaling the
virtual input) drives the arm on MuJoCo (the URDF's damping and friction
simulated) from rest at a reachable start to a reachable set point: the
issue's 0.2 -> 0.4 rad on every joint whose <limit> contains both, elsewhere
0.4 and 0.6 of the joint's range. Four laws: the model's terms off and on,
each without and with the offset term (integral rate 5 1/s). Reported:
max |sigma - y| over the joints at 3 s (and 5 s), the peak torque over its
limit, the periods the limits reduced the torque, and those where no scale
could (clipped).

Then (``--bringup``) the node-level check: ``bringup`` in lockstep, engine
mujoco, eps 0.1, 3 s, the same start and set point, default joint_names,
for every arm: |sigma - y| at 3 s from the monitor's summary, and the
controller's last /diagnostics values from the bag.

Usage: python bench/bench_arm_effects.py [--integrator RK4|implicitfast] [--bringup]
       [--arms panda,ur5,...]
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import sysconfig
import tempfile

from flma_ros.arm.friction import JointFriction
from flma_ros.arm.urdf import ArmDescription
from flma_ros.arm.urdf_model import PinocchioModel
from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.sim import effort_limits, MujocoEngine
from flma_ros.sim.simulate import simulate
from flma_ros.tools.cli import ArgumentParser
import numpy as np

ROBOTS = Path(sysconfig.get_paths()['purelib']) / 'cmeel.prefix/share/example-robot-data/robots'
ARMS = {'panda': 'panda_description/urdf/panda.urdf',
        'ur5': 'ur_description/urdf/ur5_robot.urdf',
        'kinova': 'kinova_description/robots/kinova.urdf',
        'so100': 'so_arm_description/urdf/so100.urdf',
        'z1': 'z1_description/urdf/z1.urdf',
        'xarm7': 'xarm_description/urdf/xarm7.urdf',
        'talos_left_arm': 'talos_data/robots/talos_left_arm.urdf'}
EPS, ALPHA, PERIOD, GRAVITY = 0.1, 50.0, 1e-3, 9.8     # arm.gravity of the nodes
OFFSET_RATE = 5.0
LAWS = (('terms off', False, 0.0), ('terms on', True, 0.0),
        ('terms off + offset term', False, OFFSET_RATE),
        ('terms on + offset term', True, OFFSET_RATE))


def reachable(description):
    """Return (start, set point): 0.2 -> 0.4 where the joint's range allows, else inside it."""
    lower, upper = description.position_limits()
    inside = (lower <= 0.2) & (upper >= 0.4)
    span = np.where(np.isfinite(upper - lower), upper - lower, 0.0)
    start = np.where(inside, 0.2, lower + 0.4 * span)
    goal = np.where(inside, 0.4, lower + 0.6 * span)
    return start, goal


def run_law(description, model_terms: bool, rate: float, integrator: str, seconds: float):
    """Return the metrics of one law on the arm's MuJoCo plant."""
    n = description.n_joints
    friction = JointFriction.from_description(description, model_terms, model_terms)
    model = PinocchioModel(description, GRAVITY, friction=friction)
    caps = effort_limits(n, None, description.effort_limits())
    law = FeedbackLinearization(model, EPS, ALPHA, 'exact', PERIOD, effort_limit=caps,
                                integral_rate=rate)
    plant = MujocoEngine(description, gravity=GRAVITY, period=PERIOD, substeps=1,
                         integrator=integrator, joint_limits=False, effort_limit=caps)
    start, goal = reachable(description)
    result = simulate(law, ConstantReference(goal, n), start, np.zeros(n), seconds, PERIOD,
                      plant=plant)
    error = np.abs(result.output - result.reference_position).max(axis=-1)

    def at(t):
        return float(error[min(int(round(t / PERIOD)), error.size - 1)])

    return {'error_3s': at(3.0), 'error_5s': at(5.0), 'diverged': bool(result.diverged),
            'torque_over_limit': float(np.max(np.abs(result.tau) / caps)),
            'limited': law.limited_periods, 'clipped': law.clipped_periods}


def core_table(arms, integrator: str) -> list:
    """Return the Markdown table of the four laws per arm."""
    lines = ['| arm | joints (mimic) | law | abs(sigma - y) at 3 s | at 5 s | peak torque / limit '
             '| limited periods | clipped |', '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for arm in arms:
        description = ArmDescription.from_file(ROBOTS / ARMS[arm])
        joints = f'{description.n_joints} ({len(description.mimic_joint_names)})'
        for i, (label, terms, rate) in enumerate(LAWS):
            m = run_law(description, terms, rate, integrator, 5.0)
            lines.append(f"| {arm if i == 0 else ''} | {joints if i == 0 else ''} | {label} | "
                         f"{m['error_3s']:.2e}{' (diverged)' if m['diverged'] else ''} | "
                         f"{m['error_5s']:.2e} | {m['torque_over_limit']:.2f} | {m['limited']} | "
                         f"{m['clipped']} |")
            print(lines[-1], file=sys.stderr, flush=True)
    return lines


def bringup(arm: str, integrator: str, extra=()) -> dict:
    """Run ``bringup`` on one arm as in the issue (lockstep, mujoco, eps 0.1, 3 s)."""
    description = ArmDescription.from_file(ROBOTS / ARMS[arm])
    start, goal = reachable(description)
    env = dict(os.environ, ROS_DOMAIN_ID=str(30 + os.getpid() % 60),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    with tempfile.TemporaryDirectory() as tmp:
        bag = os.path.join(tmp, 'bag')
        args = [sys.executable, '-m', 'flma_ros', 'bringup', '--ros-args',
                '-p', f'urdf_path:={ROBOTS / ARMS[arm]}', '-p', 'engine:=mujoco',
                '-p', 'mode:=lockstep', '-p', f'controller.eps:={EPS}', '-p', 'duration:=3.0',
                '-p', f'mujoco.integrator:={integrator}', '-p', f'bag_path:={bag}',
                '-p', f'initial_position:={json.dumps(start.tolist())}',
                '-p', f'controller.reference.value:={json.dumps(goal.tolist())}']
        for parameter in extra:
            args += ['-p', parameter]
        done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=900)
        if done.returncode != 0:
            return {'exit': done.returncode, 'error': done.stderr.strip().splitlines()[-1:]}
        summary = json.loads(done.stdout[done.stdout.index('{'):])
        return {'exit': 0, 'error_3s': summary['output_error_final'],
                'states': summary['messages'].get('/joint_states'),
                'controller': _controller_diagnostics(bag)}


def _controller_diagnostics(bag: str) -> dict:
    """Return the controller's last /diagnostics values recorded in the bag."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    last = {}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        connections = [c for c in reader.connections if c.topic == '/diagnostics']
        for connection, _, raw in reader.messages(connections=connections):
            for status in reader.deserialize(raw, connection.msgtype).status:
                if status.name == 'flma_ros/controller':
                    last = {kv.key: kv.value for kv in status.values}
                    last['level_message'] = status.message
    return last


def bringup_table(arms, integrator: str) -> list:
    """Return the node-level table: one bringup per arm, the default joint_names."""
    lines = ['| arm | exit | abs(sigma - y) at 3 s | states | limited periods | clipped | '
             "controller's message |", '| --- | --- | --- | --- | --- | --- | --- |']
    for arm in arms:
        r = bringup(arm, integrator)
        c = r.get('controller', {})
        lines.append(f"| {arm} | {r['exit']} | "
                     + (f"{r['error_3s']:.2e} | {r['states']} | "
                        f"{c.get('torque_limited_periods', '')} | "
                        f"{c.get('torque_clipped_periods', '')} | {c.get('level_message', '')} |"
                        if r['exit'] == 0 else f"{' '.join(r['error'])} | | | | |"))
        print(lines[-1], file=sys.stderr, flush=True)
    return lines


def main(argv=None) -> int:
    """Run the benchmark and print the tables."""
    parser = ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--integrator', default='implicitfast', choices=('RK4', 'implicitfast'))
    parser.add_argument('--arms', default=','.join(ARMS))
    parser.add_argument('--bringup', action='store_true', help='also run bringup per arm')
    parser.add_argument('--no-core', action='store_true', help='skip the four-law table')
    args = parser.parse_args(argv)
    if not ROBOTS.is_dir():
        print('bench_arm_effects: example-robot-data is not installed: '
              'pip install -r bench/requirements-bench.txt', file=sys.stderr)
        return 2
    arms = args.arms.split(',')
    unknown = [a for a in arms if a not in ARMS]
    if unknown:
        print(f'bench_arm_effects: unknown arm(s) {", ".join(unknown)}; use {", ".join(ARMS)}',
              file=sys.stderr)
        return 2
    print(f'MuJoCo integrator {args.integrator}, eps {EPS:g}, alpha {ALPHA:g}, 1 kHz\n')
    if not args.no_core:
        print('\n'.join(core_table(arms, args.integrator)), flush=True)
    if args.bringup:
        print()
        print('\n'.join(bringup_table(arms, args.integrator)), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
