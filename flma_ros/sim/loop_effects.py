"""
What the loop does to a run besides the plant: sensor noise, quantisation, delay jitter.

Owns the per-run random streams and the meaning of a jittered delay; ``simulate``
(one run) and ``flma_ros.sim.batch`` (many runs) both take their effects from here.

Random numbers are *counter-based*: the value a run sees at period k on channel c is
a hash of (the run's key, k, c) (splitmix64), so a run draws the same noise and the
same delays whether it is simulated alone, in a batch of ten thousand or on another
machine, and ``sweep --rerun ID`` repeats it exactly. A run's key comes from the
study's seed and the run's id (``run_keys``).

The sensor: the controller sees ``quantize(q + n_q)`` and ``quantize(qd + n_qd)``,
n ~ N(0, std^2) independent per period and joint, ``quantize(x) = step round(x / step)``
(step 0: none); the plant and every metric use the true state.

A jittered delay: the command computed at period j acts from period j + d_j on, with
d_j = delay + J_j and J_j drawn per command (``uniform``: an integer in 0..jitter, each
equally likely; ``bernoulli``: jitter with probability p, else 0). At period k the
torque held is the newest command that has arrived (the largest j with j + d_j <= k):
a command overtaken by a newer one is never applied, as a subscriber that keeps the
latest message by its stamp does; before the first arrival the torque is zero.
Without jitter this is the fixed delay of ``simulate(delay=d)``.
"""


import numpy as np

JITTER_DISTRIBUTIONS = ('uniform', 'bernoulli')
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
#: stream offsets: one counter space per use, so that no two uses share a value
_STREAM_JITTER = 0
_STREAM_NOISE = 1 << 20
_CHANNELS = 1 << 10            # counters per period and stream (2 n channels, two uniforms)


def _mix(x: np.ndarray) -> np.ndarray:
    """Return splitmix64's finalizer of uint64 values (wrapping arithmetic)."""
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def run_keys(seed: int, run_ids) -> np.ndarray:
    """Return the random keys (uint64) of the runs ``run_ids`` of a study seeded with ``seed``."""
    ids = np.asarray(run_ids, dtype=np.uint64)
    with np.errstate(over='ignore'):
        base = _mix(np.uint64(int(seed) % (1 << 64)) * _GOLDEN + _GOLDEN)
        return _mix(base ^ (ids * _GOLDEN))


def uniform(keys: np.ndarray, counters) -> np.ndarray:
    """
    Return uniform numbers in [0, 1) for each key (last axis) and counter (leading axes).

    ``counters`` is an int or an int array of shape (m,); the result is (N,) or (m, N).
    """
    c = np.asarray(counters, dtype=np.uint64)
    with np.errstate(over='ignore'):
        x = _mix(keys + _mix(c[..., None] * _GOLDEN if c.ndim else c * _GOLDEN))
    return (x >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def normal(keys: np.ndarray, counters: np.ndarray) -> np.ndarray:
    """Return standard normal numbers, shape (m, N), by Box-Muller from two uniforms each."""
    u1 = 1.0 - uniform(keys, 2 * counters)            # (0, 1]: the log is finite
    u2 = uniform(keys, 2 * counters + 1)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def _per_run(name: str, value, n_runs: int, integer: bool = False) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(0 if value is None else value,
                                     dtype=np.int64 if integer else float), (n_runs,))
    if not integer and not np.isfinite(arr).all():
        raise ValueError(f'{name} must be finite')
    if (arr < 0).any():
        raise ValueError(f'{name} must be >= 0, got {arr.min()}')
    return np.ascontiguousarray(arr)


class LoopEffects:
    """
    The sensor and the delays of N runs (arrays with runs last, as the batch holds them).

    Parameters
    ----------
    keys : array of uint64, shape (N,)
        The runs' random keys (``run_keys``).
    n_joints : int
    delay : int or array (N,)
        Whole periods between sampling and acting.
    jitter : int or array (N,)
        Largest extra delay [periods]; 0: none.
    jitter_distribution : {'uniform', 'bernoulli'}
    jitter_probability : float or array (N,)
        p of ``bernoulli``.
    position_noise, velocity_noise : float or array (N,)
        Standard deviation of the noise on q [rad] and q' [rad/s] the controller sees.
    position_step, velocity_step : float or array (N,)
        Quantisation steps (0: none).

    """

    def __init__(self, keys, n_joints: int, delay=0, jitter=0,
                 jitter_distribution: str = 'uniform', jitter_probability=0.0,
                 position_noise=0.0, velocity_noise=0.0, position_step=0.0,
                 velocity_step=0.0):
        self.keys = np.ascontiguousarray(keys, dtype=np.uint64).reshape(-1)
        n = self.n_runs = self.keys.size
        self.n_joints = int(n_joints)
        if jitter_distribution not in JITTER_DISTRIBUTIONS:
            raise ValueError(f'unknown jitter distribution {jitter_distribution!r}; use one of '
                             f'{", ".join(JITTER_DISTRIBUTIONS)}')
        self.delay = _per_run('delay', delay, n, integer=True)
        self.jitter = _per_run('jitter', jitter, n, integer=True)
        self.jitter_distribution = jitter_distribution
        self.jitter_probability = _per_run('jitter probability', jitter_probability, n)
        if (self.jitter_probability > 1.0).any():
            raise ValueError('jitter probability must be at most 1')
        self.noise = (_per_run('position noise', position_noise, n)[None, :],
                      _per_run('velocity noise', velocity_noise, n)[None, :])
        self.step = (_per_run('position quantisation', position_step, n)[None, :],
                     _per_run('velocity quantisation', velocity_step, n)[None, :])
        self.noisy = tuple(bool(s.any()) for s in self.noise)
        self.quantized = tuple(bool(s.any()) for s in self.step)
        self.jittered = bool(self.jitter.any())
        self.max_delay = int((self.delay + self.jitter).max()) if n else 0
        self._channels = np.arange(2 * self.n_joints, dtype=np.uint64)

    def lane(self, index: slice) -> 'LoopEffects':
        """Return the effects of the runs ``index``."""
        out = object.__new__(LoopEffects)
        out.__dict__.update(self.__dict__)
        out.keys = self.keys[index]
        out.n_runs = out.keys.size
        for name in ('delay', 'jitter', 'jitter_probability'):
            setattr(out, name, getattr(self, name)[index])
        out.noise = tuple(s[:, index] for s in self.noise)
        out.step = tuple(s[:, index] for s in self.step)
        return out

    @property
    def affects_sensor(self) -> bool:
        """Return whether the controller sees anything but the true state."""
        return any(self.noisy) or any(self.quantized)

    def command_delays(self, k: int) -> np.ndarray:
        """Return d_k (N,): the periods the command computed at period k waits."""
        if not self.jittered:
            return self.delay
        u = uniform(self.keys, np.uint64(_STREAM_JITTER + k))
        if self.jitter_distribution == 'uniform':
            extra = np.minimum(np.floor(u * (self.jitter + 1)), self.jitter).astype(np.int64)
        else:
            extra = np.where(u < self.jitter_probability, self.jitter, 0)
        return self.delay + extra

    def sense(self, k: int, q: np.ndarray, qd: np.ndarray):
        """
        Return what the controller sees of (q, qd), arrays (n, N), at period k.

        Returns the inputs themselves when nothing is added.
        """
        if not self.affects_sensor:
            return q, qd
        out = []
        noise = None
        if any(self.noisy):
            counters = (np.uint64(_STREAM_NOISE) + np.uint64(k) * np.uint64(_CHANNELS)
                        + self._channels)
            noise = normal(self.keys, counters)                       # (2 n, N)
        n = self.n_joints
        for which, x in enumerate((q, qd)):
            if self.noisy[which]:
                x = x + self.noise[which] * noise[which * n:(which + 1) * n]
            if self.quantized[which]:
                step = self.step[which]
                x = np.where(step > 0.0, np.round(x / np.where(step > 0.0, step, 1.0)) * step, x)
            out.append(x)
        return out[0], out[1]


def single_run(effects: LoopEffects, run: int = 0):
    """
    Return ``simulate``'s hooks for one run of ``effects``: (sensor, delays).

    ``sensor(k, q, qd)`` takes and returns (n,) arrays; ``delays(k)`` is an int.
    """
    one = effects.lane(slice(run, run + 1))

    def sensor(k, q, qd):
        seen_q, seen_qd = one.sense(k, np.asarray(q)[:, None], np.asarray(qd)[:, None])
        return seen_q[:, 0], seen_qd[:, 0]

    def delays(k):
        return int(one.command_delays(k)[0])

    return (sensor if one.affects_sensor else None), delays
