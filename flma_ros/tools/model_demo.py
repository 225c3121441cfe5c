"""
``model_demo``: evaluate the FLMA model at the paper's initial state and swing it freely.

Prints D, C q' and g at x(0) (eq. 160), then integrates the unactuated arm
(tau = 0) and reports how well total energy is conserved: a quick check that
the model on this machine is the verified one.
"""

import sys

from flma_ros.arm.flma import ArmModel
from flma_ros.params import node_settings
from flma_ros.params.files import default_config_path
from flma_ros.sim.simulate import initial_state
from flma_ros.tools.cli import ArgumentParser, quiet_on_a_closed_pipe
import numpy as np
from scipy.integrate import solve_ivp


def free_swing(model: ArmModel, q0, qd0, duration: float, rtol: float = 1e-12):
    """Integrate the unactuated arm; return times, positions, velocities and energy."""
    def rhs(_t, x):
        return np.concatenate([x[4:], model.forward_dynamics(x[:4], x[4:], np.zeros(4))])

    sol = solve_ivp(rhs, (0.0, duration), np.concatenate([q0, qd0]), method='DOP853',
                    rtol=rtol, atol=rtol, dense_output=False,
                    t_eval=np.linspace(0.0, duration, 201))
    if not sol.success:
        raise RuntimeError(f'integration failed: {sol.message}')
    q, qd = sol.y[:4].T, sol.y[4:].T
    return sol.t, q, qd, model.energy(q, qd)


def _parser():
    parser = ArgumentParser(prog='model_demo', description=__doc__.splitlines()[0])
    parser.add_argument('--params-file', default=None,
                        help=f'parameter file (default: {default_config_path()})')
    parser.add_argument('--duration', type=float, default=10.0,
                        help='free-swing simulation time in seconds (default: 10)')
    return parser


@quiet_on_a_closed_pipe
def main(argv=None) -> int:
    """Run the model demo."""
    args = _parser().parse_args(argv)
    try:
        if not (args.duration > 0.0 and np.isfinite(args.duration)):
            raise ValueError(f'--duration must be a positive number of seconds, '
                             f'got {args.duration}')
        files = [args.params_file] if args.params_file else []
        model = ArmModel(node_settings('plant', *files).arm)
    except ValueError as exc:
        print(f'model_demo: {exc}', file=sys.stderr)
        return 2
    q0, qd0 = initial_state(n_joints=model.n_joints)  # eq. (160)
    np.set_printoptions(precision=4, suppress=True)
    print('FLMA model at x(0) = [1 0 1 0 1 0 1 0] (eq. 160)')
    print('inertia D(q):\n', model.inertia(q0))
    print('gravity g(q):', model.gravity(q0))
    print('C(q, qd) qd at qd = [1 1 1 1]:', model.bias(q0, np.ones(4)) - model.gravity(q0))
    t, _, _, energy = free_swing(model, q0, qd0, args.duration)
    drift = np.max(np.abs(energy - energy[0])) / abs(energy[0])
    print(f'free swing, tau = 0, {t[-1]:.1f} s: E(0) = {energy[0]:.6f} J, '
          f'max relative energy drift = {drift:.2e}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
