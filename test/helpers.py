"""Helpers the node tests share: reading bags and outputs, the offline reference run."""

import json
import math
from pathlib import Path

from flma_ros.arm.flma import ArmModel
from flma_ros.control import ConstantReference, FeedbackLinearization
from flma_ros.params.files import share_directory
from flma_ros.sim.simulate import initial_state, simulate
import numpy as np
import pinocchio as pin
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
import yaml

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def read_bag(path):
    """Return {topic: [(receive_ns, message), ...]} and the bag's custom data."""
    out = {}
    with AnyReader([Path(path)], default_typestore=TYPESTORE) as reader:
        for connection, timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (timestamp, reader.deserialize(raw, connection.msgtype)))
    info = yaml.safe_load((Path(path) / 'metadata.yaml').read_text())
    return out, info['rosbag2_bagfile_information'].get('custom_data') or {}


def stamp(msg) -> int:
    """Return a message's header stamp in nanoseconds."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def last_json(text: str) -> dict:
    """Return the last JSON line a node printed."""
    lines = [line for line in text.splitlines() if line.startswith('{')]
    return json.loads(lines[-1])


def offline_fig2(duration: float, period: float = 1e-3, delay: int = 0, eps: float = 0.01):
    """Return the Fig. 2 scenario simulated offline (eps = 0.01, exact gain, x(0) of eq. 160)."""
    model = ArmModel.paper()
    q0, qd0 = initial_state(n_joints=model.n_joints)
    controller = FeedbackLinearization(model, eps, 50.0, 'exact', period=period, delay=delay)
    return simulate(controller, ConstantReference(math.pi / 6, n_joints=4), q0, qd0, duration,
                    period, delay=delay)


# -- independent references: Pinocchio on the packaged URDF, and a plain RK4 --------------

def pinocchio_arm(uncertainty: float = 0.0):
    """
    Return Pinocchio's model of urdf/flma.urdf (and its data), gravity 9.8 along -z.

    ``uncertainty`` scales every link's mass and rotational inertia by 1 + uncertainty,
    as the README says the plant's ``uncertainty`` does; the centres of mass stay.
    """
    model = pin.buildModelFromUrdf(str(share_directory() / 'urdf' / 'flma.urdf'))
    model.gravity.linear[:] = [0.0, 0.0, -9.8]
    factor = 1.0 + uncertainty
    for i in range(1, model.njoints):
        old = model.inertias[i]
        model.inertias[i] = pin.Inertia(old.mass * factor, old.lever, old.inertia * factor)
    return model, model.createData()


def pinocchio_period(arm, q, qd, tau, t, period, substeps=1, disturbance=None):
    """
    Advance the arm over one period with ``tau`` held: classic RK4, ``substeps`` steps.

    The accelerations are Pinocchio's ABA; ``disturbance(t)`` (optional) returns the
    rates added to [theta_1', theta_1'', theta_2', ...] (the paper's x', eqs. 111-112).
    Written here from the textbook, not from flma_ros.
    """
    model, data = arm
    n = len(q)

    def rhs(s, x):
        dx = np.empty(2 * n)
        dx[0::2] = x[1::2]
        dx[1::2] = pin.aba(model, data, x[0::2], x[1::2], np.asarray(tau, dtype=float))
        if disturbance is not None:
            dx += disturbance(s)
        return dx

    x = np.empty(2 * n)
    x[0::2], x[1::2] = q, qd
    h = period / substeps
    for i in range(substeps):
        s = t + i * h
        k1 = rhs(s, x)
        k2 = rhs(s + h / 2, x + h / 2 * k1)
        k3 = rhs(s + h / 2, x + h / 2 * k2)
        k4 = rhs(s + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[0::2], x[1::2]


def pinocchio_fl_torque(arm, q, qd, y, y_dot=0.0, gain=(1 - math.exp(-5.0)) / 1e-3):
    """
    Return the paper's feedback-linearization torque from Pinocchio's RNEA.

    tau = D (u_v - q') + C q' + g with u_v = y' - K (sigma - y), sigma = q + q'
    (eqs. 161-166); K = (1 - exp(-alpha T / eps)) / T, the exact sampled gain of the
    defaults (alpha 50, eps 0.01, T 1 ms). RNEA(q, q', a) is D a + C q' + g.
    """
    model, data = arm
    q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    u_v = y_dot - gain * (q + qd - y)
    return pin.rnea(model, data, q, qd, u_v - qd)


#: diagnostic_msgs/DiagnosticStatus levels as numbers (rclpy gives bytes, rosbags ints)
OK, WARN, ERROR = 0, 1, 2


def assert_reference_derivatives(reference, t: float, h: float = 1e-5):
    """Check a reference's velocity and acceleration at ``t`` by central differences."""
    plus, minus, mid = reference.sample(t + h), reference.sample(t - h), reference.sample(t)
    np.testing.assert_allclose((plus.position - minus.position) / (2 * h), mid.velocity,
                               rtol=1e-8)
    np.testing.assert_allclose((plus.velocity - minus.velocity) / (2 * h), mid.acceleration,
                               rtol=1e-7)


def level(status) -> int:
    """Return a DiagnosticStatus level as a number, from rclpy's message or rosbags'."""
    value = status.level
    return value[0] if isinstance(value, (bytes, bytearray)) else int(value)


def bag_statuses(messages, name=None):
    """Return [(log time ns, header stamp ns, status)] of a read_bag's /diagnostics."""
    out = []
    for log_time, msg in messages.get('/diagnostics', []):
        for status in msg.status:
            if name is None or status.name == name:
                out.append((log_time, stamp(msg), status))
    return out


#: the largest delay [periods] the exact sigma gain tolerates at 1 kHz, alpha = 50 (issue 21:
#: K T < 2 sin(pi / (2 (2d + 1))) with K T = 1 - exp(-alpha T / eps))
DELAY_LIMIT_1KHZ = {0.01: 1, 1.0: 31}


def check_safe_realtime_run(plant: dict, eps: float, rate: float = 1000.0, states=None):
    """
    Check a realtime run's safety and accounting from the plant's summary (and its states).

    It did not diverge; every period was integrated once, with a command within the
    controller's delay limit, or braked, or without a command; no refused command acted;
    the simulated arm never ran ahead of the clock. ``states``: JointState messages
    (a bag's), finite and within the FLMA's effort limit.
    """
    assert plant['diverged'] is False, f'diverged: {plant}'
    limit = DELAY_LIMIT_1KHZ.get(eps) if rate == 1000.0 else plant['max_delay_periods']
    # no command acted later than the law tolerates (a plant without residual delays in its
    # summary, the one before issue 21, applied every command with its whole delay)
    residuals = {int(k): v for k, v in plant.get('residual_delay_periods',
                                                 plant['delay_periods']).items()}
    assert max(residuals, default=0) <= limit, residuals
    assert plant['max_delay_periods'] == limit
    periods = sum(residuals.values()) + plant['periods_braked'] + plant['periods_without_command']
    # a run stopped early may have integrated the period of its last state already (its
    # command had come): the next state was not published yet
    published = plant['states_published']
    assert periods == published - 1 or not plant['finished'] and periods == published, plant
    assert plant['commands_too_old'] <= plant['periods_braked']
    assert plant['ticks_slipped'] >= 0 and plant['slipped_s'] >= 0.0
    period = 1.0 / rate
    assert (plant['states_published'] - 1) * period <= plant['wall_time_s'] + period
    for msg in states or ():
        assert np.isfinite(msg.position).all() and np.isfinite(msg.velocity).all()
        assert np.abs(msg.effort).max() <= 50000.0


def converged_states(states: dict, references: dict, plant: dict, since_ns: int) -> list:
    """
    Return the stamps from ``since_ns`` on with a reference and no braked state 100 ms before.

    On a busy machine a realtime plant brakes for a period whose command is older than
    the law tolerates (docs/reliability.md): that state's velocities are 0 and sigma - y
    jumps to theta - y, which the loop removes at alpha / eps = 50 1/s (eps = 1). The
    states of the 100 ms after a braked one are left out; that no more states look braked
    than the plant counted is checked here.
    """
    braked = [s for s in states if s > 0 and not np.any(states[s].velocity)]
    assert len(braked) <= plant['periods_braked']
    return [s for s in states if s >= since_ns and s in references
            and not any(0 <= s - b < 100_000_000 for b in braked)]


def run_analyze(capsys, *args):
    """Run analyze in this process; return (exit code, stdout, stderr)."""
    from flma_ros.tools import analyze
    try:
        code = analyze.main([str(a) for a in args])
    except SystemExit as exc:           # argparse's errors
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err
