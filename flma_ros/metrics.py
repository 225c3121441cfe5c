"""
Tracking metrics, shared by the monitor node, the bag analysis and ``reproduce``.

Arrays have time first: ``t`` shape (K,), per-joint signals (K, 4).
"""

import math

import numpy as np

# numpy >= 2 names it trapezoid; Ubuntu 24.04's numpy 1.26 only has trapz.
_trapezoid = getattr(np, 'trapezoid', None) or np.trapz


def output_error(q, qd, y) -> np.ndarray:
    """Return e = sigma - y with sigma = theta + theta' (eqs. 113-116, 171)."""
    return np.asarray(q) + np.asarray(qd) - np.asarray(y)


def position_error(q, y) -> np.ndarray:
    """Return eta = theta - y (eqs. 135-138)."""
    return np.asarray(q) - np.asarray(y)


def error_norm(e, eta) -> np.ndarray:
    """Return ||[e; eta]||, the distance to the attractor's centre (eq. A.23)."""
    return np.sqrt(np.sum(np.square(e), axis=-1) + np.sum(np.square(eta), axis=-1))


def membership_radius(radius: float, tolerance: float) -> float:
    """
    Return the radius within which ||[e; eta]|| counts as inside the attractor.

    max(radius, tolerance): without disturbance the theorem's radius is 0,
    which no trajectory reaches in finite time; the tolerance makes "inside"
    mean "within the tolerance of the centre" then.
    """
    return max(float(radius), float(tolerance))


def inside(norm, radius: float) -> np.ndarray:
    """Return whether ||[e; eta]|| <= radius (attractor membership, eq. A.23)."""
    return np.asarray(norm) <= radius


def _check_time(t, signal):
    t = np.asarray(t, dtype=float)
    signal = np.asarray(signal, dtype=float)
    if t.ndim != 1 or signal.shape[0] != t.size:
        raise ValueError(f'time {t.shape} and signal {signal.shape} do not match')
    return t, signal


def integral_abs_error(t, error) -> np.ndarray:
    """Return IAE = int |e| dt per joint (trapezoidal)."""
    t, error = _check_time(t, error)
    return _trapezoid(np.abs(error), t, axis=0)


def integral_square_error(t, error) -> np.ndarray:
    """Return ISE = int e^2 dt per joint (trapezoidal)."""
    t, error = _check_time(t, error)
    return _trapezoid(np.square(error), t, axis=0)


def peak_after(t, error, start: float) -> float:
    """Return max |e| over joints and over t >= start (nan if no sample)."""
    t, error = _check_time(t, error)
    window = np.abs(error[t >= start])
    return float(window.max()) if window.size else math.nan


def settling_time(t, error, band: float = 0.02, hold: float = 0.0) -> np.ndarray:
    """
    Return, per joint, the time after which |e| stays within band * |e(t0)|.

    A joint whose error starts at 0 has settling time t0; one that never
    settles within the record gets nan, and so does one that is outside the
    band within the last ``hold`` (a fraction of the record's duration) of
    the record: a last sample that happens to be inside proves nothing.
    """
    t, error = _check_time(t, error)
    error = error.reshape(t.size, -1)
    limit = band * np.abs(error[0])
    latest = t[-1] - hold * (t[-1] - t[0])
    result = np.empty(error.shape[1])
    for j in range(error.shape[1]):
        outside = np.nonzero(np.abs(error[:, j]) > limit[j])[0]
        if outside.size == 0:
            result[j] = t[0]
        elif outside[-1] == t.size - 1 or (hold > 0.0 and t[outside[-1] + 1] > latest):
            result[j] = math.nan
        else:
            result[j] = t[outside[-1] + 1]
    return result


def total_variation(signal) -> float:
    """Return sum_k sum_j |u[k+1] - u[k]|, the chattering measure of a torque record."""
    signal = np.asarray(signal, dtype=float)
    return float(np.sum(np.abs(np.diff(signal, axis=0))))


def entry_time(t, norm, radius: float) -> float:
    """Return the first time with ||[e; eta]|| <= radius (nan if never)."""
    t, norm = _check_time(t, norm)
    hits = np.nonzero(norm <= radius)[0]
    return float(t[hits[0]]) if hits.size else math.nan


def inside_fraction(t, norm, radius: float, start: float = 0.0) -> float:
    """Return the fraction of samples with t >= start inside the ball of ``radius``."""
    t, norm = _check_time(t, norm)
    window = norm[t >= start]
    return float(np.mean(window <= radius)) if window.size else math.nan


def ultimate_bound(t, norm, start: float) -> float:
    """Return max ||[e; eta]|| over t >= start, the bound the trajectory actually reaches."""
    return peak_after(t, norm[:, None] if np.ndim(norm) == 1 else norm, start)


def position_norm(eta) -> np.ndarray:
    """Return ||theta - y||, the distance to the reference when the position is tracked."""
    return np.sqrt(np.sum(np.square(eta), axis=-1))


def membership_report(radius: float, tolerance: float, entry_time=None) -> str:
    """
    Return how attractor membership went, worded alike wherever it is reported.

    ``radius 0, inside within 0.001 (the tolerance): entered at t = 6.860 s``,
    or ``... never entered`` when ``entry_time`` is None or nan.
    """
    within = membership_radius(radius, tolerance)
    which = ' (the tolerance)' if tolerance > radius else ''
    entered = entry_time is not None and math.isfinite(entry_time)
    return (f'radius {radius:.3g}, inside within {within:.3g}{which}: '
            + (f'entered at t = {entry_time:.3f} s' if entered else 'never entered'))


def fitted_rate(t, error, floor: float = 1e-9, robust: bool = False) -> np.ndarray:
    """
    Return, per joint, the exponential rate lambda of |e| ~ c exp(-lambda t).

    From the first time |e| falls below half its initial value, a least-squares
    line through log |e| up to the last time |e| is above ``max(floor, 10 *
    final |e|)`` (to the end of the record if the error is still decreasing
    there and that level is not below 5 % of the initial error): what
    ``reproduce`` reports.

    ``robust`` (what ``analyze`` reports): where |e| is not non-increasing from
    there (a decay with an oscillation or a residual that does not decay), the
    upper envelope E(t) = max |e(s)| over s >= t (non-increasing, it touches
    the peaks) is fitted with c exp(-lambda t) + r, r >= 0 the residual level,
    by least squares on log E (each decade weighs the same) over the samples
    with E > ``floor``, then refined by a weighted line through log(E - r)
    where E > 4 r. A 2 mrad oscillation on a 0.5 exp(-1.5 t) decay moves the
    rate by less than 4 % (tested; the line gave 0.36-0.51 there). A residual
    that is slow beside the decay (the paper's sin t disturbance on eta) is not
    a residual level: there the envelope fit is poor (0.07 against the line's
    1.00 on Fig. 2's disturbed eta), and the line is the better estimate.

    nan where fewer than 3 samples qualify. No sample of value 0 reaches a
    logarithm.
    """
    t, error = _check_time(t, error)
    error = np.abs(error.reshape(t.size, -1))
    rates = np.full(error.shape[1], math.nan)
    for j in range(error.shape[1]):
        e = error[:, j]
        if e[0] <= floor:
            continue
        start = int(np.argmax(e <= 0.5 * e[0]))
        if e[start] > 0.5 * e[0]:
            continue
        monotone = bool(np.all(np.diff(e[start:]) <= 0.0))
        if robust and not monotone:
            rates[j] = _envelope_rate(t[start:], e[start:], floor)
        else:
            rates[j] = _line_rate(t, e, start, floor, monotone)
    return rates


def _line_rate(t, e, start: int, floor: float, monotone: bool) -> float:
    """Return the rate of a line through log |e| (fitted_rate's line)."""
    level = max(floor, 10.0 * e[-1])
    if level >= 0.05 * e[0] and monotone:
        stop = e.size                          # still decaying at the end: fit to the end
    else:
        above = np.nonzero(e > level)[0]
        stop = above[-1] + 1 if above.size else 0
    if stop - start < 3 or np.any(e[start:stop] <= 0.0):
        return math.nan
    return -float(np.polyfit(t[start:stop], np.log(e[start:stop]), 1)[0])


#: the envelope fit uses at most this many samples, evenly spaced (the fit's cost)
ENVELOPE_SAMPLES = 2000


def _envelope_rate(t, e, floor: float) -> float:
    """Return lambda of c exp(-lambda t) + r fitted to log of the upper envelope of |e|."""
    from scipy.optimize import least_squares
    envelope = np.maximum.accumulate(e[::-1])[::-1]
    keep = np.nonzero(envelope > floor)[0]
    if keep.size < 3:
        return math.nan
    keep = keep[np.unique(np.linspace(0, keep.size - 1, ENVELOPE_SAMPLES).astype(int))]
    tt, log_e = t[keep] - t[keep[0]], np.log(envelope[keep])
    guess = max(-float(np.polyfit(tt, log_e, 1)[0]), 1e-6 / max(tt[-1], 1e-12))
    top = float(envelope[keep[0]])

    def residuals(p):
        log_c, rate, r = p
        return np.log(np.exp(log_c - rate * tt) + r) - log_e

    fit = least_squares(residuals, [math.log(top), guess, 0.0],
                        bounds=([-np.inf, -np.inf, 0.0], [np.inf, np.inf, top]),
                        x_scale=[1.0, guess, top])
    if not fit.success:
        return math.nan
    # refined where the decay stands out of the residual (the envelope is a staircase where
    # they meet): a line through log(E - r), each sample weighted by how far it stands out
    # (full weight from 1000 r on, none below 3 r)
    r = float(fit.x[2])
    excess = envelope[keep] - r
    use = excess > 3.0 * r
    if r <= 0.0:
        return float(fit.x[1])
    if use.sum() < 3:                   # no decay stands out of the residual: none to fit
        return math.nan
    with np.errstate(over='ignore'):              # r may be as small as a float goes
        weight = np.minimum(1.0, excess[use] / (1000.0 * r))
    return -float(np.polyfit(tt[use], np.log(excess[use]), 1, w=weight)[0])


#: Chattering measures: the torque's content above this frequency [Hz] (see ``chattering``).
CHATTER_CUTOFF_HZ = 50.0
#: ... counted from this time on [s], after the transients of the paper's scenarios.
CHATTER_START_S = 1.0


def _uniform_step(t) -> float:
    dt = np.diff(t)
    if dt.size == 0 or not np.allclose(dt, dt[0], rtol=1e-6, atol=0.0):
        raise ValueError('the record must be sampled uniformly')
    return float(dt[0])


def high_frequency_rms(t, signal, cutoff: float, start: float = 0.0, order: int = 4) -> np.ndarray:
    """
    Return, per joint, the RMS over t >= start of the signal's part above ``cutoff`` [Hz].

    The part above the cutoff is the output of a zero-phase Butterworth
    high-pass of the given order (``scipy.signal.sosfiltfilt``) applied to the
    whole record, so that a window edge adds no spectral leakage. This is
    the averaged power of the high-frequency oscillation (its square), the
    chattering measure of Boiko and Fridman (IEEE TAC 50(9), 2005), applied
    to the control signal.
    """
    from scipy.signal import butter, sosfiltfilt
    t, signal = _check_time(t, signal)
    signal = signal.reshape(t.size, -1)
    dt = _uniform_step(t)
    nyquist = 0.5 / dt
    if not 0.0 < cutoff < nyquist:
        raise ValueError(f'cutoff must lie between 0 and the Nyquist frequency {nyquist:g} Hz, '
                         f'got {cutoff}')
    sos = butter(order, cutoff, btype='highpass', fs=1.0 / dt, output='sos')
    high = sosfiltfilt(sos, signal, axis=0)
    window = high[t >= start]
    if not window.size:
        return np.full(signal.shape[1], math.nan)
    return np.sqrt(np.mean(np.square(window), axis=0))


def reversals_per_second(t, signal, start: float = 0.0, resolution: float = 0.0) -> np.ndarray:
    """
    Return, per joint, how often per second the signal's increments change sign (t >= start).

    A torque that chatters reverses its direction of change at every switching;
    a smooth torque reverses only at its extrema. Increments whose magnitude
    is at most ``resolution`` are skipped, so that rounding noise of a
    converged signal is not counted.
    """
    t, signal = _check_time(t, signal)
    signal = signal.reshape(t.size, -1)
    keep = t >= start
    duration = t[keep][-1] - t[keep][0] if keep.sum() > 1 else 0.0
    if duration <= 0.0:
        return np.full(signal.shape[1], math.nan)
    steps = np.diff(signal[keep], axis=0)
    rates = np.empty(signal.shape[1])
    for j in range(signal.shape[1]):
        d = steps[:, j]
        signs = np.sign(d[np.abs(d) > resolution])
        rates[j] = np.count_nonzero(signs[1:] != signs[:-1]) / duration
    return rates


#: Torque increments below this fraction of the window's peak torque are not counted as
#: reversals: the records' rounding and integration noise (the counts are the same for any
#: value between 1e-12 and 1e-8).
CHATTER_RESOLUTION = 1e-9


def chattering(t, tau) -> dict:
    """Return the chattering measures of a torque record (K, n) over t >= ``CHATTER_START_S``."""
    t, tau = _check_time(t, tau)
    hf = high_frequency_rms(t, tau, CHATTER_CUTOFF_HZ, CHATTER_START_S)
    peak = float(np.max(np.abs(tau[t >= CHATTER_START_S])))
    reversals = reversals_per_second(t, tau, CHATTER_START_S, CHATTER_RESOLUTION * peak)
    return {'hf_rms': float(np.max(hf)), 'hf_rms_per_joint': hf.tolist(),
            'reversals_per_s': float(np.max(reversals)),
            'reversals_per_joint': reversals.tolist(),
            'cutoff_hz': CHATTER_CUTOFF_HZ, 'start_s': CHATTER_START_S,
            'resolution': CHATTER_RESOLUTION * peak}
